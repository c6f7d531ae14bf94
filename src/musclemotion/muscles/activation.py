"""Muscle activation without EMG: a documented rule from the motion, and user overrides.

Rule (per row, per frame, all frames at once), from the musculotendon strain
``e = length / rest length - 1``:

* shortening ``s = max(0, -e)`` (a muscle pulled shorter than at rest is assumed to be
  working to get there),
* shortening speed ``u = max(0, -de/dt)`` (1/s; concentric work), from the strain smoothed by
  a Gaussian of ``smooth_s`` (50 ms) standard deviation,
* ``activation = clip(BASE + GAIN_SHORT * s + GAIN_SPEED * u, 0, 1)``, then smoothed by the
  same Gaussian (muscles do not switch instantly), with BASE = 0.05 (tone), GAIN_SHORT = 2
  (25 % shortening adds 0.5), GAIN_SPEED = 0.5 s (shortening at 1 /s adds 0.5).

This is the "activation from length and shortening speed" heuristic of animation tools
(e.g. Houdini and Unreal muscle systems drive tension from length change); it is a visual
cue, not a physiological estimate.  Users override it per muscle (a constant or an [F] array).

Locomotion (:func:`locomotion_activation`): the muscles that have activity windows over
the gait cycle (:mod:`.gait`, ``data/muscles/gait.toml``: the leg muscles and the erector
spinae) also work where their side's foot is in that part of a gait cycle found from foot
contact; a row's activation is the larger of the two rules.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from ..errors import MusclemotionError

BASE = 0.05
GAIN_SHORT = 2.0
GAIN_SPEED_S = 0.5
SMOOTH_S = 0.05
SIDES = ("left", "right")


def estimate_activation(strain: np.ndarray, fps: float, *, smooth_s: float = SMOOTH_S,
                        times_s: np.ndarray | None = None) -> np.ndarray:
    """``[F, K]`` activation in [0, 1] from ``strain`` [F, K] sampled at ``fps`` frames/s,
    or at the (increasing) times ``times_s`` [F] seconds when given (e.g. a take resampled
    for video): the smoothing then uses their median spacing and the speed their spacing."""
    from scipy.ndimage import gaussian_filter1d

    strain = np.asarray(strain, dtype=float)
    n = strain.shape[0]
    t = None
    if times_s is not None and n >= 2:
        t = np.asarray(times_s, dtype=float)
        dt = float(np.median(np.diff(t)))
        fps = 1.0 / dt if dt > 0 else fps
        if not np.all(np.diff(t) > 0):
            t = None
    sigma = max(smooth_s * float(fps), 0.0)
    known = np.isfinite(strain)

    def smooth(x: np.ndarray) -> np.ndarray:
        """Gaussian smoothing over frames that ignores missing (NaN) frames: the filtered
        values over the filtered weights, so a take's NaN frames do not spread into the
        frames beside them (every frame with a known neighbour gets a value)."""
        if sigma <= 0:
            return x
        if known.all():
            return gaussian_filter1d(x, sigma, axis=0, mode="nearest")
        w = gaussian_filter1d(known.astype(float), sigma, axis=0, mode="nearest")
        v = gaussian_filter1d(np.where(known, x, 0.0), sigma, axis=0, mode="nearest")
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(w > 1e-12, v / w, np.nan)

    if n >= 2:
        rate = np.gradient(smooth(strain), t if t is not None else 1.0 / float(fps), axis=0)
    else:
        rate = np.zeros_like(strain)
    act = BASE + GAIN_SHORT * np.maximum(0.0, -strain) + GAIN_SPEED_S * np.maximum(0.0, -rate)
    act = np.clip(act, 0.0, 1.0)
    if sigma > 0 and n >= 2:
        act = np.clip(smooth(act), 0.0, 1.0)
    return np.where(known, act, np.nan)


#: anatomical frames whose origins stand for a foot when no foot points are given
FOOT_BONES = ("talus", "calcaneus", "toes")


def _feet_of(anatomy: Any) -> dict[str, np.ndarray]:
    """Per side, ``[F, 3, 3]`` origins of the anatomy's foot frames (if it has them all)."""
    origins = getattr(anatomy, "origins", None)
    if not isinstance(origins, dict):
        return {}
    return {side: np.stack([origins[(side, b)] for b in FOOT_BONES], axis=1)
            for side in SIDES if all((side, b) in origins for b in FOOT_BONES)}


def locomotion_activation(activation: np.ndarray, keys: tuple[tuple[str, str, int], ...],
                          anatomy: Any = None, feet: Mapping[str, np.ndarray] | None = None,
                          fps: float = 120.0, times_s: np.ndarray | None = None
                          ) -> np.ndarray:
    """``activation`` [F, K] raised, row by row, to the gait-cycle activity of rows whose
    muscle has gait windows (:func:`~.gait.gait_activation`), from the gait of each side's
    foot (``feet[side]`` ``[F, P, 3]`` world metres, default the anatomy's foot frames);
    unchanged when no row has windows or no foot is known.  ``times_s`` [F] (seconds)
    give the sampling rate when present (else ``fps``)."""
    from .gait import default_gait_windows, gait_activation, gait_of

    windows = default_gait_windows()
    if not any(m in windows.windows for _, m, _ in keys):
        return activation
    feet = dict(feet) if feet is not None else _feet_of(anatomy)
    if times_s is not None and len(times_s) >= 2:
        dt = float(np.median(np.diff(np.asarray(times_s, dtype=float))))
        fps = 1.0 / dt if dt > 0 else fps
    gaits = {side: gait_of(pts, fps) for side, pts in feet.items()
             if np.asarray(pts).shape[0] == activation.shape[0]}
    extra = gait_activation(keys, gaits, windows)
    return activation if extra is None else np.maximum(activation, extra)


def parse_activation_options(items: Iterable[str], muscles: Iterable[str],
                             option: str = "--activation") -> dict[str, float]:
    """``["biceps_long=0.8", "left:deltoid=0.3"]`` -> ``{"biceps_long": 0.8, ...}``.

    A key is a muscle name (both sides) or ``side:muscle``; values must lie in [0, 1]."""
    names = set(muscles)
    out: dict[str, float] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep:
            raise MusclemotionError(f"{option} {item!r}: expected MUSCLE=VALUE")
        muscle = key.split(":", 1)[1] if ":" in key else key
        side = key.split(":", 1)[0] if ":" in key else None
        if muscle not in names or (side is not None and side not in SIDES):
            raise MusclemotionError(f"{option} {item!r}: unknown muscle {key!r}; choose from "
                                    f"{', '.join(sorted(names))} (optionally left:/right:)")
        try:
            v = float(value)
        except ValueError:
            raise MusclemotionError(f"{option} {item!r}: {value!r} is not a number") from None
        if not 0.0 <= v <= 1.0:
            raise MusclemotionError(f"{option} {item!r}: activation must lie in [0, 1]")
        out[key] = v
    return out


def apply_overrides(activation: np.ndarray, keys: tuple[tuple[str, str, int], ...],
                    overrides: Mapping[str, float | np.ndarray] | None) -> np.ndarray:
    """``activation`` [F, K] with user overrides applied: key ``muscle`` (both sides) or
    ``side:muscle``; value a number or an ``[F]`` array in [0, 1]."""
    if not overrides:
        return activation
    out = activation.copy()
    known = {m for _, m, _ in keys}
    for key, value in overrides.items():
        side, muscle = key.split(":", 1) if ":" in key else (None, key)
        if muscle not in known or (side is not None and side not in SIDES):
            raise MusclemotionError(f"activation override for unknown muscle {key!r}")
        val = np.asarray(value, dtype=float)
        if val.ndim not in (0, 1) or (val.ndim == 1 and val.shape[0] != out.shape[0]):
            raise MusclemotionError(f"activation override {key!r}: give a number or one value "
                                    f"per frame ({out.shape[0]})")
        if np.any(~np.isfinite(val)) or np.any(val < 0) or np.any(val > 1):
            raise MusclemotionError(f"activation override {key!r} must lie in [0, 1]")
        cols = [k for k, (s, m, _) in enumerate(keys)
                if m == muscle and (side is None or s == side)]
        out[:, cols] = val[:, None] if val.ndim == 1 else val
    return out
