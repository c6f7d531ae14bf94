"""Locomotion cues for activation: foot contact (stance/swing), gait-cycle phase, and the
muscles' activity windows over the gait cycle (data: ``data/muscles/gait.toml``).

All frames at once; no loop over frames.

**Foot contact.** Each foot is a few world points ``[F, P, 3]`` (metres, Y up): from the
mocap, the ankle (the tibia's end), the ball (the foot's end) and the toe tip (the toes'
end).  The take's floor is measured per point: its resting height = the median of its
heights over the frames in which it moves slower than :data:`CONTACT_SPEED_MPS` (the
ankle rests ~8 cm up, the ball ~2 cm; speed from the positions smoothed by a 20 ms
Gaussian), so no absolute floor height or marker offset is assumed (a level floor is).
A point touches the ground in a frame when it is slow and less than
:data:`CONTACT_HEIGHT_M` above its resting height; the foot is in **stance** when any
of its points touches (heel strike: the ankle comes down; push-off: the ball stays), else
in **swing**.  Stance or
swing runs shorter than :data:`MIN_RUN_S` are merged into their neighbours.

**Gait cycle.** A foot strike is the first frame of a stance run.  Between two strikes
of the same foot that are 0.4 to 2.5 s apart and whose stance takes 30-85 % of the time
(a walk or a run; not a shuffle, a hop in place or a dance step), the phase runs
linearly from 0 to 1 (0 = foot strike, as gait analysis counts it); elsewhere it is NaN
(no gait).  The stride speed (the foot's horizontal travel between the two strikes /
their interval, m/s) sets how strongly the muscles work (:func:`gait_level`).

**Activity windows** (``gait.toml``): per muscle, the parts of the gait cycle (fractions
from foot strike) in which its EMG is on in healthy level walking, after the timing
charts of Perry & Burnfield (Gait Analysis, 2nd ed., 2010) and the EMG profiles of
Winter (Biomechanics and Motor Control of Human Gait, 2nd ed., 1991), rounded to
5 %; each window rises and falls over :data:`RAMP` of the cycle (a raised cosine).
This is a timing pattern, not an estimate of force: it says *when* a muscle usually
works during a walk, scaled by the stride speed.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import MusclemotionError

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

#: a point this close (metres) above its resting height may touch the ground ...
CONTACT_HEIGHT_M = 0.02
#: ... if it moves slower than this (m/s)
CONTACT_SPEED_MPS = 1.0
#: resting height of a point: this percentile (the median) of its heights while slow ...
REST_PERCENTILE = 50.0
#: ... or, if it is never slow, this percentile of all its heights
FLOOR_PERCENTILE = 2.0
#: stance or swing runs shorter than this (seconds) are noise
MIN_RUN_S = 0.06
#: smoothing of the foot positions before differentiating (Gaussian sigma, seconds)
SMOOTH_S = 0.02
#: a gait cycle lasts between these (seconds) ...
CYCLE_S = (0.4, 2.5)
#: ... with stance taking this fraction of it
STANCE_FRACTION = (0.3, 0.85)
#: width of the raised-cosine edges of an activity window (fraction of the cycle)
RAMP = 0.05
#: mocap joints whose ends stand for a foot (CMU/HDM05 names; "l"/"r" prefix)
FOOT_JOINTS = ("tibia", "foot", "toes")
SIDE_PREFIX = {"left": "l", "right": "r"}

GAIT_TABLE = Path(__file__).resolve().parents[1] / "data" / "muscles" / "gait.toml"


@dataclass(frozen=True)
class Gait:
    """One foot's gait over a take.

    ``stance`` ``[F]`` bool; ``phase`` ``[F]`` in [0, 1) from foot strike, NaN outside
    gait cycles; ``speed_mps`` ``[F]`` the stride speed of the cycle a frame lies in (NaN
    outside); ``strikes`` frame indices of the foot strikes."""

    stance: np.ndarray
    phase: np.ndarray
    speed_mps: np.ndarray
    strikes: np.ndarray


def _smooth(a: np.ndarray, sigma: float) -> np.ndarray:
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(a, sigma, axis=0, mode="nearest") if sigma > 0 else a


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Starts and lengths of the runs of equal values in ``mask`` [F]."""
    edges = np.flatnonzero(np.diff(mask.astype(np.int8))) + 1
    starts = np.concatenate([[0], edges])
    return starts, np.diff(np.concatenate([starts, [len(mask)]]))


def _drop_short_runs(mask: np.ndarray, min_len: int) -> np.ndarray:
    """``mask`` [F] with short runs removed: first runs of False shorter than ``min_len``
    frames between two True runs become True (a blip of swing in a stance), then short
    True runs become False; runs touching the take's ends are kept."""
    out = np.asarray(mask, bool).copy()
    if min_len <= 1 or len(out) < 3:
        return out
    for value in (False, True):
        starts, lengths = _runs(out)
        inner = np.ones(len(starts), bool)
        inner[[0, -1]] = False
        flip = inner & (lengths < min_len) & (out[starts] == value)
        out[np.repeat(flip, lengths)] = not value
    return out


def foot_contact(points_m: np.ndarray, fps: float, *,
                 height_m: float = CONTACT_HEIGHT_M,
                 speed_mps: float = CONTACT_SPEED_MPS) -> np.ndarray:
    """``[F]`` True where the foot given by ``points_m`` ``[F, P, 3]`` (world metres, Y up,
    sampled at ``fps``) is on the ground (see the module docstring)."""
    pts = np.asarray(points_m, dtype=float)
    if pts.ndim != 3 or pts.shape[2] != 3:
        raise MusclemotionError(f"foot points must be [F, P, 3], got {pts.shape}")
    f = pts.shape[0]
    if f < 3:
        return np.ones(f, bool)
    smooth = _smooth(pts, SMOOTH_S * fps)
    speed = np.linalg.norm(np.gradient(smooth, 1.0 / fps, axis=0), axis=-1)     # [F, P]
    slow = speed < speed_mps
    height = smooth[..., 1]
    rest = (np.nanpercentile(np.where(slow, height, np.nan), REST_PERCENTILE, axis=0)
            if slow.any(axis=0).all() else
            np.percentile(height, FLOOR_PERCENTILE, axis=0))                    # [P]
    touch = (height - rest < height_m) & slow
    return _drop_short_runs(touch.any(axis=1), int(round(MIN_RUN_S * fps)))


def gait_cycles(stance: np.ndarray, points_m: np.ndarray, fps: float) -> Gait:
    """Phase and stride speed from a foot's ``stance`` ``[F]`` and its points
    ``[F, P, 3]`` (for the stride length), sampled at ``fps`` (module docstring)."""
    stance = np.asarray(stance, bool)
    f = len(stance)
    phase = np.full(f, np.nan)
    speed = np.full(f, np.nan)
    strikes = np.flatnonzero(np.diff(stance.astype(np.int8)) == 1) + 1
    if len(strikes) < 2:
        return Gait(stance, phase, speed, strikes)
    a, b = strikes[:-1], strikes[1:]
    dur = (b - a) / fps
    csum = np.concatenate([[0], np.cumsum(stance)])
    frac = (csum[b] - csum[a]) / (b - a)
    centre = np.asarray(points_m, dtype=float).mean(axis=1)[:, [0, 2]]          # [F, 2]
    stride = np.linalg.norm(centre[b] - centre[a], axis=-1)
    ok = ((dur >= CYCLE_S[0]) & (dur <= CYCLE_S[1]) & (frac >= STANCE_FRACTION[0])
          & (frac <= STANCE_FRACTION[1]))
    idx = np.arange(f)
    c = np.searchsorted(strikes, idx, side="right") - 1        # the cycle a frame starts in
    inside = (c >= 0) & (c < len(a))
    cc = np.where(inside, c, 0)
    inside &= ok[cc]
    phase[inside] = (idx[inside] - a[cc[inside]]) / (b - a)[cc[inside]]
    speed[inside] = (stride / dur)[cc[inside]]
    return Gait(stance, phase, speed, strikes)


def gait_of(points_m: np.ndarray, fps: float) -> Gait:
    """:func:`foot_contact` then :func:`gait_cycles` of one foot."""
    return gait_cycles(foot_contact(points_m, fps), points_m, fps)


def feet_from_poses(poses: object) -> dict[str, np.ndarray]:
    """Per side, the foot points ``[F, 3, 3]`` (ankle, ball, toe tip: the ends of the
    ``?tibia``, ``?foot``, ``?toes`` bones; world metres) of a
    :class:`~musclemotion.kinematics.poses.Poses`; sides lacking a bone are left out."""
    p = poses.in_metres()  # type: ignore[attr-defined]
    names = tuple(p.joint_names)
    out = {}
    for side, pre in SIDE_PREFIX.items():
        j = [names.index(pre + b) for b in FOOT_JOINTS if pre + b in names]
        if len(j) == len(FOOT_JOINTS):
            out[side] = p.ends[:, j]
    return out


@dataclass(frozen=True)
class GaitWindows:
    """Muscles' activity windows: ``windows[muscle]`` = ((start, end), ...) fractions of
    the gait cycle from foot strike (end may pass 1: the window wraps), ``peak[muscle]``
    the window's height (0..1, default 1)."""

    windows: dict[str, tuple[tuple[float, float], ...]]
    peak: dict[str, float]
    source: str = ""


def parse_gait_windows(text: str, path: str = "<string>") -> GaitWindows:
    """Parse the TOML of an activity-window table (``[muscle.NAME] windows = [[a, b], ...]``,
    optional ``peak``); raises :class:`MusclemotionError` saying where on bad input."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MusclemotionError(f"not valid TOML: {exc}", file=path) from None
    windows: dict[str, tuple[tuple[float, float], ...]] = {}
    peak: dict[str, float] = {}
    lines = text.splitlines()
    for name, entry in data.get("muscle", {}).items():
        line = next((i for i, ln in enumerate(lines, 1) if ln.strip() == f"[muscle.{name}]"),
                    None)
        try:
            ws = tuple((float(a), float(b)) for a, b in entry.get("windows", []))
            pk = float(entry.get("peak", 1.0))
        except (TypeError, ValueError):
            raise MusclemotionError(f"muscle {name}: windows must be pairs of numbers",
                                    file=path, line=line) from None
        if not ws or any(not (0.0 <= a < b <= a + 1.0 and a < 1.0) for a, b in ws) \
                or not 0.0 <= pk <= 1.0:
            raise MusclemotionError(f"muscle {name}: each window [a, b] needs 0 <= a < 1, "
                                    "a < b <= a + 1; peak in [0, 1]", file=path, line=line)
        windows[name], peak[name] = ws, pk
    return GaitWindows(windows, peak, path)


@lru_cache(maxsize=1)
def default_gait_windows() -> GaitWindows:
    """The package's activity windows (``data/muscles/gait.toml``)."""
    return parse_gait_windows(GAIT_TABLE.read_text(encoding="utf-8"), str(GAIT_TABLE))


def window_profile(phase: np.ndarray, windows: tuple[tuple[float, float], ...],
                   ramp: float = RAMP) -> np.ndarray:
    """``[F]`` in [0, 1]: 1 inside any of ``windows`` (fractions of the cycle), 0 outside,
    a raised cosine of width ``ramp`` at each edge (centred on it); NaN phase -> 0."""
    ph = np.asarray(phase, dtype=float)
    valid = np.isfinite(ph)
    p = np.where(valid, ph, 0.0)
    # the raised cosine rises with w, so the largest of its values is its value at the
    # largest w: one cosine per call, not one per window and shift
    best = np.zeros(ph.shape)
    for a, b in windows:
        # distance into the window, unwrapped: the window and its copy one cycle on
        for shift in (-1.0, 0.0, 1.0):
            q = p + shift
            inside = np.minimum(q - a, b - q)              # > 0 inside, < 0 outside
            w = np.clip(0.5 + inside / ramp, 0.0, 1.0) if ramp > 0 else (inside >= 0) * 1.0
            np.maximum(best, w, out=best)
    out = 0.5 - 0.5 * np.cos(np.pi * best)
    return np.where(valid, out, 0.0)


def gait_level(speed_mps: np.ndarray) -> np.ndarray:
    """How strongly the gait muscles work at stride speed ``speed_mps`` (0..1): 0.15 + 0.3
    per m/s (a 1.3 m/s walk 0.54, a 2.8 m/s run or faster 1), a visual scale only."""
    return np.clip(0.15 + 0.3 * np.nan_to_num(np.asarray(speed_mps, float)), 0.0, 1.0)


def gait_activation(keys: tuple[tuple[str, str, int], ...], gaits: Mapping[str, Gait],
                    windows: GaitWindows | None = None) -> np.ndarray | None:
    """``[F, K]`` activation of each row ``(side, muscle, segment)`` from the gait of its
    side: ``gait_level(stride speed) * peak * window_profile(phase)``; 0 outside gait
    cycles and for muscles without windows.  ``None`` when no row has windows or no side
    has a gait (nothing to add)."""
    windows = windows if windows is not None else default_gait_windows()
    rows = [k for k, (side, muscle, _) in enumerate(keys)
            if muscle in windows.windows and side in gaits]
    if not rows or not gaits:
        return None
    f = len(next(iter(gaits.values())).phase)
    out = np.zeros((f, len(keys)))
    profiles: dict[tuple[str, str], np.ndarray] = {}
    for k in rows:
        side, muscle, _ = keys[k]
        if (side, muscle) not in profiles:
            g = gaits[side]
            profiles[(side, muscle)] = (gait_level(g.speed_mps) * windows.peak[muscle]
                                        * window_profile(g.phase, windows.windows[muscle]))
        out[:, k] = profiles[(side, muscle)]
    return out
