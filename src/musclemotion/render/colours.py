"""Colours of the layered body: tissue colours, the activation and strain colour maps, and
the per-part, per-frame colours a renderer draws.

All colours are sRGB in [0, 1] (what a PNG stores); the renderer converts them to linear
light for shading.  Numbers are chosen, not measured: ivory bones, muscle red, white
tendons, slate-blue sticks.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import MusclemotionError
from ..geometry.scene import Part

#: ``--color-by`` choices (``skin-correction`` colours the skin by its muscle- and
#: joint-driven correction over plain linear blend skinning, mm along the normal)
COLOR_BY = ("anatomy", "activation", "strain", "skin-correction")

#: base colour of each tissue, sRGB
TISSUE_COLOURS: dict[str, tuple[float, float, float]] = {
    "bone": (0.91, 0.87, 0.76),     # ivory
    "muscle": (0.70, 0.17, 0.15),   # muscle red
    "tendon": (0.95, 0.94, 0.90),   # white
    "stick": (0.33, 0.42, 0.56),    # slate blue
    "skin": (0.87, 0.72, 0.62),     # a light skin tone
}
#: specular strength of each tissue (0 = matte): wet muscle and tendon shine, bone less
TISSUE_SPECULAR: dict[str, float] = {"bone": 0.18, "muscle": 0.35, "tendon": 0.45, "stick": 0.25,
                                     "skin": 0.15}
#: background (sky) and floor colours, sRGB
BACKGROUND = (0.86, 0.88, 0.91)
FLOOR = (0.74, 0.74, 0.72)

#: activation colour map, control points (value in [0, 1], sRGB): relaxed pale pink,
#: muscle red, fully active bright orange-yellow
ACTIVATION_MAP = (
    (0.0, (0.82, 0.66, 0.64)),
    (0.5, (0.74, 0.18, 0.14)),
    (1.0, (1.00, 0.78, 0.20)),
)
#: strain colour map on [-1, 1] (scaled by the strain range): shortened blue, rest
#: white, lengthened red
STRAIN_MAP = (
    (-1.0, (0.17, 0.35, 0.80)),
    (0.0, (0.94, 0.92, 0.90)),
    (1.0, (0.80, 0.12, 0.10)),
)

#: skin correction colour map on [-1, 1] (scaled by its range, mm): moved in (below plain
#: LBS) teal blue, none pale grey, moved out (a bulge) orange red; exactly three points
#: (the renderer's shader interpolates the same way)
SKIN_CORRECTION_MAP = (
    (-1.0, (0.10, 0.45, 0.75)),
    (0.0, (0.90, 0.88, 0.85)),
    (1.0, (0.90, 0.30, 0.08)),
)


def colour_map(points: Sequence[tuple[float, tuple[float, float, float]]],
               values: np.ndarray) -> np.ndarray:
    """Piecewise-linear colour map: ``values`` ``[...]`` -> sRGB ``[..., 3]``.

    ``points`` are (value, colour) pairs in increasing value; values outside are clamped.
    """
    xs = np.array([p[0] for p in points], dtype=float)
    cs = np.array([p[1] for p in points], dtype=float)
    v = np.asarray(values, dtype=float)
    return np.stack([np.interp(v, xs, cs[:, k]) for k in range(3)], axis=-1)


def strain_range(parts: Sequence[Part]) -> float:
    """Half-width of the strain colour scale (dimensionless strain): the 98th percentile
    of |strain| over every muscle part and frame, at least 0.05, rounded up to 0.05."""
    vals = [np.abs(p.values["strain"]) for p in parts if "strain" in p.values]
    if not vals:
        return 0.25
    hi = float(np.percentile(np.concatenate([np.ravel(v) for v in vals]), 98))
    return max(0.05, float(np.ceil(hi / 0.05 - 1e-9) * 0.05))


def correction_range_mm(correction_mm: np.ndarray) -> float:
    """Half-width of the skin-correction colour scale, mm: the 99th percentile of
    |correction| over every vertex and frame, at least 1 mm, rounded up to 1 mm."""
    c = np.abs(np.asarray(correction_mm, dtype=np.float32)).ravel()
    hi = float(np.percentile(c, 99)) if c.size else 0.0
    return max(1.0, float(np.ceil(hi - 1e-6)))


def part_colours(parts: Sequence[Part], n_frames: int, color_by: str = "anatomy",
                 strain_half_range: float | None = None) -> np.ndarray:
    """``[F, P, 4]`` float32 per-frame colours of ``parts``: sRGB in 0..2, specular in 3.

    ``anatomy`` uses :data:`TISSUE_COLOURS`; ``activation`` and ``strain`` colour muscle
    and tendon parts that carry that value (``Part.values``) with :data:`ACTIVATION_MAP`
    or :data:`STRAIN_MAP` (strain scaled by ``strain_half_range``, default
    :func:`strain_range`); other parts keep their tissue colour.  Tendons stay white
    under ``activation`` (tendons are passive).
    """
    if color_by not in COLOR_BY:  # skin-correction leaves the parts their tissue colour
        raise MusclemotionError(f"unknown --color-by {color_by!r}; choose from "
                                f"{', '.join(COLOR_BY)}")
    out = np.empty((n_frames, len(parts), 4), dtype=np.float32)
    if color_by == "strain" and strain_half_range is None:
        strain_half_range = strain_range(parts)
    for i, p in enumerate(parts):
        out[:, i, :3] = TISSUE_COLOURS.get(p.tissue, (0.6, 0.6, 0.6))
        out[:, i, 3] = TISSUE_SPECULAR.get(p.tissue, 0.2)
        if color_by == "activation" and p.tissue == "muscle" and "activation" in p.values:
            out[:, i, :3] = colour_map(ACTIVATION_MAP, np.asarray(p.values["activation"]))
        elif color_by == "strain" and p.tissue in ("muscle", "tendon") and "strain" in p.values:
            scaled = np.asarray(p.values["strain"], dtype=float) / float(strain_half_range)
            out[:, i, :3] = colour_map(STRAIN_MAP, scaled)
    return out


def srgb_bytes(colour: Sequence[float]) -> tuple[int, int, int]:
    """An sRGB colour in [0, 1] as 8-bit integers."""
    return tuple(int(round(255 * min(max(float(c), 0.0), 1.0))) for c in colour[:3])
