"""Write the shipped sample: ``data/sample/skeleton.asf`` and ``data/sample/motion.amc``.

Run ``python -m musclemotion.sample.generate [-o DIR]`` (default: the package's
``data/sample``).  The output is deterministic; a test checks the shipped files equal a
fresh generation.

The skeleton is the project's own design, CMU-compatible: the 31 CMU bone names and
hierarchy, CMU's dofs per bone, ``:units length 0.45`` (file value / 0.45 = inches),
a T-pose rest (x = subject's left, y up, z forward) with the palms facing forward, and
the bone lengths of a 1.75 m adult chosen here (humerus 0.29 m, forearm 0.26 m =
``radius`` 0.173 m + ``wrist`` 0.087 m, as CMU splits the forearm in two bones, femur
0.44 m, tibia 0.43 m).  Each arm bone's local axes are ``axis 0 0 -90`` (left) /
``0 0 90`` (right): local x vertical in the T-pose, so ``radius rx`` is elbow flexion
(positive = flexion), local y along the bone (``wrist ry`` = the forearm twist:
pronation is ``-ry`` on the right, ``+ry`` on the left), local z forward.

The motion (8 s at 120 fps, frames numbered from 1, angles in degrees):

* 0.0-1.0 s   arms lowered from the T-pose to hanging (left a little later),
* 1.0-3.25 s  two elbow curls per arm to 130 deg, left 0.25 s behind: the first palms
  up, the second a reverse curl (the forearm pronated 80 deg, palm down, from 2.0 s,
  back by 3.0 s; the twist is on ``wrist ry``),
* 3.0-4.5 s   shoulder abduction to 120 deg (left 0.3 s behind),
* 4.4-5.8 s   shoulder flexion to 120 deg (left 0.2 s behind),
* 5.8-8.0 s   a little walking forward (hips, knees, ankles, arm swing; root moving
  forward at about 1 m/s and kept on the floor).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..atomic import atomic_open
from ..motion import Motion
from ..skeleton import CMU_LENGTH_UNIT, INCH_IN_METRES, Bone, Root, Skeleton, Units
from .arm import ArmAngles, arm_motion

FPS = 120.0
DURATION_S = 8.0
#: ASF length units per metre (CMU: inches x 0.45)
UNITS_PER_M = CMU_LENGTH_UNIT / INCH_IN_METRES

# name, vector (metres, left side / centre; its direction and length), axis (deg), dofs,
# limits (deg, left side).  Right-side bones mirror the left: x -> -x, axis (a, -b, -c),
# ry/rz limits (lo, hi) -> (-hi, -lo).
_S4, _C4 = np.sin(np.deg2rad(4.0)), np.cos(np.deg2rad(4.0))
_LEFT: tuple[tuple[str, tuple[float, float, float], tuple[float, float, float], str,
                   tuple[tuple[float, float], ...]], ...] = (
    ("hipjoint", (0.085, -0.070, 0.020), (0, 0, 0), "", ()),
    ("femur", (0.44 * _S4, -0.44 * _C4, 0.0), (0, 0, 4), "rx ry rz",
     ((-160, 20), (-70, 70), (-60, 70))),
    ("tibia", (0.43 * _S4, -0.43 * _C4, 0.0), (0, 0, 4), "rx", ((-10, 170),)),
    ("foot", (0.004, -0.065, 0.130), (0, 0, 4), "rx rz", ((-45, 90), (-70, 20))),
    ("toes", (0.0, 0.0, 0.055), (0, 0, 4), "rx", ((-90, 20),)),
    ("clavicle", (0.180, 0.055, -0.030), (0, 0, 0), "ry rz", ((-20, 10), (0, 20))),
    ("humerus", (0.290, 0.0, 0.0), (0, 0, -90), "rx ry rz",
     ((-90, 150), (-90, 90), (-120, 90))),
    ("radius", (0.173, 0.0, 0.0), (0, 0, -90), "rx", ((-10, 170),)),
    ("wrist", (0.087, 0.0, 0.0), (0, 0, -90), "ry", ((-20, 160),)),
    ("hand", (0.045, 0.0, 0.0), (0, 0, -90), "rx rz", ((-90, 90), (-45, 45))),
    ("fingers", (0.035, 0.0, 0.0), (0, 0, -90), "rx", ((0, 90),)),
    ("thumb", (0.032, 0.032, 0.0), (0, 0, -45), "rx rz", ((-45, 45), (-45, 45))),
)
_SPINE_LIMITS = ((-20, 45), (-30, 30), (-30, 30))
_CENTRE = (
    ("lowerback", (0.0, 0.115, -0.004)),
    ("upperback", (0.0, 0.115, 0.0)),
    ("thorax", (0.0, 0.115, 0.003)),
    ("lowerneck", (0.0, 0.090, 0.008)),
    ("upperneck", (0.0, 0.090, 0.0)),
    ("head", (0.0, 0.110, 0.004)),
)
#: bones in ASF file order (CMU's ids 1..30)
FILE_ORDER = (
    "lhipjoint", "lfemur", "ltibia", "lfoot", "ltoes",
    "rhipjoint", "rfemur", "rtibia", "rfoot", "rtoes",
    "lowerback", "upperback", "thorax", "lowerneck", "upperneck", "head",
    "lclavicle", "lhumerus", "lradius", "lwrist", "lhand", "lfingers", "lthumb",
    "rclavicle", "rhumerus", "rradius", "rwrist", "rhand", "rfingers", "rthumb",
)
HIERARCHY = (
    ("root", ("lhipjoint", "rhipjoint", "lowerback")),
    ("lhipjoint", ("lfemur",)), ("lfemur", ("ltibia",)), ("ltibia", ("lfoot",)),
    ("lfoot", ("ltoes",)),
    ("rhipjoint", ("rfemur",)), ("rfemur", ("rtibia",)), ("rtibia", ("rfoot",)),
    ("rfoot", ("rtoes",)),
    ("lowerback", ("upperback",)), ("upperback", ("thorax",)),
    ("thorax", ("lowerneck", "lclavicle", "rclavicle")),
    ("lowerneck", ("upperneck",)), ("upperneck", ("head",)),
    ("lclavicle", ("lhumerus",)), ("lhumerus", ("lradius",)), ("lradius", ("lwrist",)),
    ("lwrist", ("lhand", "lthumb")), ("lhand", ("lfingers",)),
    ("rclavicle", ("rhumerus",)), ("rhumerus", ("rradius",)), ("rradius", ("rwrist",)),
    ("rwrist", ("rhand", "rthumb")), ("rhand", ("rfingers",)),
)
#: bone order of each AMC frame (as CMU writes it)
AMC_ORDER = (
    "lowerback", "upperback", "thorax", "lowerneck", "upperneck", "head",
    "rclavicle", "rhumerus", "rradius", "rwrist", "rhand", "rfingers", "rthumb",
    "lclavicle", "lhumerus", "lradius", "lwrist", "lhand", "lfingers", "lthumb",
    "rfemur", "rtibia", "rfoot", "rtoes", "lfemur", "ltibia", "lfoot", "ltoes",
)
DOCUMENTATION = (
    "musclemotion sample skeleton: written by the musclemotion project (not measured),",
    "a CMU-compatible 1.75 m adult in a T-pose with the palms forward.",
    "Lengths: length 0.45 = inches x 0.45 (humerus 0.29 m, forearm radius+wrist 0.26 m).",
    "Regenerate with: python -m musclemotion.sample.generate",
)


def _bone_table() -> dict[str, tuple[np.ndarray, float, tuple[float, ...], tuple[str, ...],
                                     np.ndarray]]:
    """name -> (direction as written, length in ASF units, axis, dofs, limits), rounded."""
    rows: dict[str, tuple] = {}

    def add(name: str, vec_m: Sequence[float], axis: Sequence[float], dof: str,
            limits: Sequence[Sequence[float]]) -> None:
        v = np.asarray(vec_m, dtype=float)
        length = round(float(np.linalg.norm(v)) * UNITS_PER_M, 5)
        d = np.round(v / np.linalg.norm(v), 6) + 0.0
        rows[name] = (d, length, tuple(float(a) + 0.0 for a in axis), tuple(dof.split()),
                      np.asarray(limits, dtype=float).reshape(-1, 2))

    for name, vec in _CENTRE:
        add(name, vec, (0, 0, 0), "rx ry rz", _SPINE_LIMITS)
    for name, vec, axis, dof, limits in _LEFT:
        add("l" + name, vec, axis, dof, limits)
        mirrored = []
        for d, (lo, hi) in zip(dof.split(), limits, strict=True):
            mirrored.append((lo, hi) if d == "rx" else (-hi, -lo))
        add("r" + name, (-vec[0], vec[1], vec[2]), (axis[0], -axis[1], -axis[2]), dof,
            mirrored)
    return rows


def sample_skeleton() -> Skeleton:
    """The sample skeleton as a :class:`Skeleton` (the numbers the ASF file holds)."""
    rows = _bone_table()
    children = dict(HIERARCHY)
    order: list[str] = []
    parent_of: dict[str, str] = {}
    queue = ["root"]
    while queue:  # breadth-first, siblings in hierarchy order
        p = queue.pop(0)
        for c in children.get(p, ()):
            order.append(c)
            parent_of[c] = p
            queue.append(c)
    bones = []
    for name in order:
        d, length, axis, dof, limits = rows[name]
        bones.append(Bone(name=name, direction=d / np.linalg.norm(d), length=length,
                          axis=np.asarray(axis), axis_order="XYZ", dof=dof, limits=limits,
                          id=FILE_ORDER.index(name) + 1, direction_as_written=d))
    parents = np.array([-1 if parent_of[n] == "root" else order.index(parent_of[n])
                        for n in order], dtype=np.int64)
    return Skeleton(name="musclemotion-sample", bones=tuple(bones), parents=parents,
                    root=Root(), units=Units(mass=1.0, length=CMU_LENGTH_UNIT, angle="deg"),
                    version="1.10", documentation="\n".join(DOCUMENTATION),
                    hierarchy=HIERARCHY)


def _num(x: float) -> str:
    """A number as the sample files write it: up to 6 decimals, no trailing zeros."""
    s = f"{round(float(x), 6) + 0.0:.6f}".rstrip("0").rstrip(".")
    return "0" if s in ("", "-0") else s


def format_sample_asf(skeleton: Skeleton) -> str:
    """The ASF text of the sample skeleton (CMU layout, LF line ends)."""
    lines = [
        "# musclemotion sample skeleton (generated by python -m musclemotion.sample.generate)",
        f":version {skeleton.version}", f":name {skeleton.name}", ":units",
        f"  mass {_num(skeleton.units.mass)}", f"  length {_num(skeleton.units.length)}",
        f"  angle {skeleton.units.angle}", ":documentation",
        *("   " + t for t in skeleton.documentation.splitlines()),
        ":root", "   order " + " ".join(skeleton.root.order), f"   axis {skeleton.root.axis}",
        "   position 0 0 0", "   orientation 0 0 0", ":bonedata",
    ]
    for name in FILE_ORDER:
        b = skeleton.bone(name)
        lines += ["  begin", f"     id {b.id}", f"     name {b.name}",
                  "     direction " + " ".join(_num(v) for v in b.direction_as_written),
                  f"     length {_num(b.length)}",
                  "     axis " + " ".join(_num(v) for v in b.axis) + f"  {b.axis_order}"]
        if b.dof:
            lines.append("    dof " + " ".join(b.dof))
            for k, (lo, hi) in enumerate(b.limits):
                lead = "    limits " if k == 0 else "           "
                lines.append(f"{lead}({_num(lo)} {_num(hi)})")
        lines.append("  end")
    lines += [":hierarchy", "  begin"]
    lines += ["    " + " ".join((p, *c)) for p, c in skeleton.hierarchy]
    lines += ["  end", ""]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- motion


def _keyed(t: np.ndarray, keys: Sequence[tuple[float, float]]) -> np.ndarray:
    """Smooth (C1, smoothstep) interpolation of ``(time_s, value)`` keys at times ``t``;
    constant before the first and after the last key."""
    kt = np.array([k[0] for k in keys], dtype=float)
    kv = np.array([k[1] for k in keys], dtype=float)
    i = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, len(kt) - 2)
    u = np.clip((t - kt[i]) / (kt[i + 1] - kt[i]), 0.0, 1.0)
    s = u * u * (3.0 - 2.0 * u)
    return kv[i] + (kv[i + 1] - kv[i]) * s


def _shift(keys: Sequence[tuple[float, float]], dt: float) -> list[tuple[float, float]]:
    return [(t + dt, v) for t, v in keys]


WALK_START_S = 5.8
_GAIT_PERIOD_S = 1.1
_WALK_SPEED_M_S = 1.0


def _walk_weight(t: np.ndarray) -> np.ndarray:
    """0 before the walk, rising smoothly to 1 over 0.5 s."""
    return _keyed(t, [(WALK_START_S, 0.0), (WALK_START_S + 0.5, 1.0)])


def sample_arm_angles(t: np.ndarray) -> tuple[ArmAngles, ArmAngles]:
    """``(right, left)`` anatomical arm angles (degrees) at times ``t`` (seconds)."""
    w = _walk_weight(t)
    phase = 2.0 * np.pi * (t - WALK_START_S) / _GAIT_PERIOD_S
    abd_r = [(0.0, 90.0), (0.9, 0.0), (3.0, 0.0), (3.6, 120.0), (4.2, 0.0)]
    abd_l = [(0.1, 90.0), (1.0, 0.0), (3.3, 0.0), (3.9, 120.0), (4.5, 0.0)]
    curl = [(1.0, 0.0), (1.5, 130.0), (2.0, 0.0), (2.5, 130.0), (3.0, 0.0)]
    pron = [(1.9, 0.0), (2.2, 80.0), (2.7, 80.0), (3.0, 0.0)]       # the reverse curl
    flex_r = [(4.4, 0.0), (5.0, 120.0), (5.6, 0.0)]
    flex_l = _shift(flex_r, 0.2)
    # walking: each arm swings with the opposite leg (right arm with the left hip)
    swing_r = w * (5.0 + 15.0 * np.sin(phase))
    swing_l = w * (5.0 + 15.0 * np.sin(phase + np.pi))
    right = ArmAngles(shoulder_abduction_deg=_keyed(t, abd_r) + 8.0 * w,
                      shoulder_flexion_deg=_keyed(t, flex_r) + swing_r,
                      elbow_flexion_deg=_keyed(t, curl) + w * (20.0 + 10.0 * np.sin(phase)),
                      forearm_pronation_deg=_keyed(t, pron))
    left = ArmAngles(shoulder_abduction_deg=_keyed(t, abd_l) + 8.0 * w,
                     shoulder_flexion_deg=_keyed(t, flex_l) + swing_l,
                     elbow_flexion_deg=_keyed(t, _shift(curl, 0.25))
                     + w * (20.0 + 10.0 * np.sin(phase + np.pi)),
                     forearm_pronation_deg=_keyed(t, _shift(pron, 0.25)))
    return right, left


def _leg_channels(t: np.ndarray) -> dict[tuple[str, str], np.ndarray]:
    """Walking leg and spine channel values (degrees) at times ``t``."""
    w = _walk_weight(t)
    phase = 2.0 * np.pi * (t - WALK_START_S) / _GAIT_PERIOD_S
    out: dict[tuple[str, str], np.ndarray] = {}
    for side, ph in (("l", phase), ("r", phase + np.pi)):
        hip_flex = 7.5 + 17.5 * np.sin(ph)                  # deg, + = thigh forward
        knee = 5.0 + 55.0 * np.maximum(0.0, np.cos(ph - 0.3)) ** 2
        ankle = 8.0 * np.sin(ph - 0.8)                      # deg, + = toes up
        out[f"{side}femur", "rx"] = -w * hip_flex           # CMU: negative rx = flexion
        out[f"{side}tibia", "rx"] = w * knee
        out[f"{side}foot", "rx"] = -w * ankle
    out["lowerback", "ry"] = w * 4.0 * np.sin(phase)
    out["thorax", "ry"] = -w * 3.0 * np.sin(phase)
    return out


def sample_motion(skeleton: Skeleton | None = None) -> Motion:
    """The sample motion (8 s at 120 fps) for :func:`sample_skeleton` (or another
    CMU-style skeleton), angles in degrees; root kept on the floor (y = 0)."""
    from ..kinematics import forward_kinematics

    sk = skeleton or sample_skeleton()
    n = int(round(DURATION_S * FPS))
    t = np.arange(n) / FPS
    right, left = sample_arm_angles(t)
    # root forward (z) at the walking speed, ramped in; height fixed below
    speed = _WALK_SPEED_M_S * _walk_weight(t) * sk_units_per_m(sk)
    tz = np.concatenate([[0.0], np.cumsum((speed[1:] + speed[:-1]) / 2.0) / FPS])
    root = np.stack([np.zeros(n), np.zeros(n), tz], axis=1)
    motion = arm_motion(sk, fps=FPS, right=right, left=left, root_translation=root)
    col = {c: i for i, c in enumerate(motion.channels)}
    values = motion.values.copy()
    for key, v in _leg_channels(t).items():
        values[:, col[key]] = v
    # keep the lowest point of the feet on the floor: FK with the root at y = 0, then lift
    moved = replace(motion, values=values)
    ends = forward_kinematics(sk, moved).ends
    feet = [sk.index(b) + 1 for b in ("lfoot", "ltoes", "rfoot", "rtoes")]
    values[:, col["root", "ty"]] = -ends[:, feet, 1].min(axis=1)
    values = np.round(values, 4) + 0.0
    return replace(motion, values=values,
                   header=("musclemotion sample motion (generated by python -m "
                           "musclemotion.sample.generate)",))


def sk_units_per_m(skeleton: Skeleton) -> float:
    """ASF length units per metre for ``skeleton``."""
    from ..skeleton import scale_to_metres

    return 1.0 / scale_to_metres(skeleton)[0]


def format_sample_amc(skeleton: Skeleton, motion: Motion) -> str:
    """The AMC text of ``motion`` (CMU layout: header, then per frame its number and one
    line per bone in :data:`AMC_ORDER`, root first; numbers with up to 4 decimals)."""
    order = ["root", *[b for b in AMC_ORDER if skeleton.bone(b).dof]]
    cols_of: dict[str, list[int]] = {}
    for i, (b, _) in enumerate(motion.channels):
        cols_of.setdefault(b, []).append(i)
    vals = np.round(motion.values, 4) + 0.0
    text = np.char.mod("%.4f", vals)
    text = np.char.rstrip(np.char.rstrip(text, "0"), ".")
    text = np.where(text == "-0", "0", text)
    columns = [np.char.mod("%d", motion.frame_numbers)]
    for b in order:
        line = np.full(motion.n_frames, b, dtype=object)
        for c in cols_of[b]:
            line = line + " " + text[:, c].astype(object)
        columns.append(line.astype(str))
    table = np.stack(columns, axis=1)                       # [F, 1 + bones]
    head = [f"# {h}" for h in motion.header] + [":FULLY-SPECIFIED",
                                                ":DEGREES" if motion.angle_unit == "deg"
                                                else ":RADIANS"]
    return "\n".join([*head, *table.ravel().tolist()]) + "\n"


def generate(out_dir: str | Path | None = None) -> tuple[Path, Path]:
    """Write ``skeleton.asf`` and ``motion.amc`` into ``out_dir`` (default: the package's
    ``data/sample``); returns their paths."""
    from . import sample_dir

    out = Path(out_dir) if out_dir is not None else sample_dir()
    out.mkdir(parents=True, exist_ok=True)
    sk = sample_skeleton()
    motion = sample_motion(sk)
    asf, amc = out / "skeleton.asf", out / "motion.amc"
    with atomic_open(asf, "w", encoding="ascii", newline="\n") as fh:
        fh.write(format_sample_asf(sk))
    with atomic_open(amc, "w", encoding="ascii", newline="\n") as fh:
        fh.write(format_sample_amc(sk, motion))
    return asf, amc


def main(argv: Sequence[str] | None = None) -> int:
    """Command line of the generator."""
    p = argparse.ArgumentParser(prog="python -m musclemotion.sample.generate",
                                description="Write the musclemotion sample skeleton and motion.")
    p.add_argument("-o", "--out", default=None,
                   help="output folder (default: the package's data/sample)")
    args = p.parse_args(argv)
    for path in generate(args.out):
        print(f"wrote {path} ({path.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
