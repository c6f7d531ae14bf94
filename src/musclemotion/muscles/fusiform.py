"""Fusiform muscles (Scheepers et al. 1997): a belly ellipsoid between two tendons.

At rest ``a = height/2``, ``b = width/2``, ``c = length/2``, ``v = 4/3 pi a b c`` and
``r = a/b``.  When the belly length changes to ``length'``: ``c' = length'/2``,
``b' = sqrt(3 v / (4 pi r c'))``, ``a' = b' r``, so the volume stays ``v`` exactly.
Activation raises ``r`` (an isometric bulge) at the same volume.  Lengths in metres.
"""

from __future__ import annotations

import numpy as np

from .wrapping import orthonormal_frame


def rest_semi_axes(volume_m3: float, height_to_width: float,
                   rest_belly_length_m: float) -> tuple[float, float, float]:
    """``(a, b, c)`` metres of a rest belly of the given volume, ratio ``a/b`` and length."""
    a, b, c = semi_axes(np.array(volume_m3), np.array(height_to_width),
                        np.array(rest_belly_length_m))
    return float(a), float(b), float(c)


def semi_axes(volume_m3: np.ndarray, ratio: np.ndarray,
              belly_length_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Volume-preserving semi-axes (broadcasting arrays): height ``a``, width ``b`` and half
    length ``c`` (metres) of an ellipsoid of volume ``volume_m3`` with ``a/b = ratio`` and
    length ``belly_length_m``: ``c = L/2``, ``b = sqrt(3 v / (4 pi r c))``, ``a = r b``."""
    c = 0.5 * np.asarray(belly_length_m, dtype=float)
    b = np.sqrt(3.0 * volume_m3 / (4.0 * np.pi * ratio * c))
    return ratio * b, b, c


def bulge_ratio(rest_ratio: float | np.ndarray, activation: np.ndarray,
                bulge: float) -> np.ndarray:
    """Height-to-width ratio under ``activation`` in [0, 1]: ``r (1 + bulge * activation)``."""
    return np.asarray(rest_ratio) * (1.0 + bulge * np.asarray(activation))


def belly_frame(z_dir: np.ndarray, outward: np.ndarray, *,
                out: np.ndarray | None = None) -> np.ndarray:
    """``[..., 3, 3]`` rotations (columns x, y, z) of bellies along ``z_dir`` [..., 3] whose
    height axis y is the part of the bone-fixed vector ``outward`` [..., 3] perpendicular to
    z; x = y x z (right-handed).  Since ``outward`` is fixed in a bone, y never flips while
    the belly stays away from parallel to it.  ``out``: an array to write the frames into
    (e.g. a view of a larger one)."""
    return orthonormal_frame(z_dir, outward, out)
