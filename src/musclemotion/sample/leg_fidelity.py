"""The leg muscles on a mocap skeleton against OpenSim (LaiUhlrich2022): the issue's
sweeps made by :func:`~musclemotion.sample.leg_motion`, the muscle states on the subject's
anatomy, and the reference lengths and moment arms of
``shared/data/anatomy/reference/lower_limb_*.csv`` (computed by OpenSim 4.6 on the model).

Changes are relative to the sweep's 0 deg (the knee sweep at hip 90: to knee 0 at hip 90),
to each end of the sweep, as the model-space comparison (``docs/leg_muscles_model_space.md``)
gives them; -dL/dtheta by central differences of +-0.5 deg at a quarter, half and three
quarters of the sweep.  A maintenance/report module: ``python -m
musclemotion.sample.leg_fidelity SHARED [ASF ...]`` prints the summary, the changes off
by more than +-10% and the whole table (markdown).
"""

from __future__ import annotations

import csv
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..skeleton import Skeleton
from .legs import LegAngles, leg_motion

#: sweep -> (LegAngles of the swept angle in degrees, the reference file's name)
SWEEPS = {"hip_flexion": lambda a: LegAngles(hip_flexion_deg=a),
          "hip_abduction": lambda a: LegAngles(hip_abduction_deg=a),
          "knee_flexion": lambda a: LegAngles(knee_flexion_deg=a),
          "knee_flexion_hip90": lambda a: LegAngles(knee_flexion_deg=a, hip_flexion_deg=90.0),
          "ankle_dorsiflexion": lambda a: LegAngles(ankle_dorsiflexion_deg=a)}
#: our multi-belly leg muscles: their LaiUhlrich2022 parts, segment by segment
PARTS = {"gluteus_maximus": ("gluteus_maximus_1", "gluteus_maximus_2", "gluteus_maximus_3"),
         "gluteus_medius": ("gluteus_medius_1", "gluteus_medius_2", "gluteus_medius_3"),
         "adductor_magnus": ("adductor_magnus_proximal", "adductor_magnus_middle",
                             "adductor_magnus_distal", "adductor_magnus_ischial")}
#: a reference change smaller than this (relative) is not compared
MIN_CHANGE = 0.03
#: a reference -dL/dtheta smaller than this (metres) is compared absolutely
MIN_ARM_M = 5e-3


@dataclass(frozen=True)
class Reference:
    """One reference sweep: ``angles_deg`` [A]; per muscle key, ``length_m`` [A] and
    ``minus_dl_m`` [A] (OpenSim ``minus_dL_dtheta_m``) and ``moment_arm_m`` [A]."""

    angles_deg: np.ndarray
    length_m: dict[str, np.ndarray]
    minus_dl_m: dict[str, np.ndarray]
    moment_arm_m: dict[str, np.ndarray]

    @property
    def zero(self) -> int:
        """Index of the sweep's 0 deg (the knee sweep at hip 90: its first angle)."""
        return int(np.argmin(np.abs(self.angles_deg)))


def read_reference(anatomy_dir: Path, sweep: str, model: str = "laiuhlrich2022") -> Reference:
    """The reference sweep ``sweep`` (a key of :data:`SWEEPS`) of ``model``."""
    path = Path(anatomy_dir) / "reference" / f"lower_limb_{sweep}.csv"
    with open(path, newline="") as fh:
        rows = [r for r in csv.DictReader(line for line in fh if not line.startswith("#"))
                if r["source_model"] == model]
    col = next(k for k in rows[0] if k.endswith("_deg"))
    ang = np.array(sorted({float(r[col]) for r in rows}))
    idx = {a: i for i, a in enumerate(ang)}
    out: tuple[dict, dict, dict] = ({}, {}, {})
    for r in rows:
        for d, name in zip(out, ("mt_length_m", "minus_dL_dtheta_m", "moment_arm_m"),
                           strict=True):
            d.setdefault(r["muscle_key"], np.full(len(ang), np.nan))[idx[float(r[col])]] = \
                float(r[name])
    return Reference(ang, *out)


def rows_of(table: object) -> list[tuple[str, int, str, str]]:
    """``(muscle, segment, reference key, kind)`` of every leg row of ``table``."""
    out = []
    for m in table.muscles:
        if getattr(m, "region", "") != "legs":
            continue
        for seg in range(len(m.segments)):
            out.append((m.name, seg, PARTS.get(m.name, (m.name,))[seg], m.kind))
    return out


def sweep_states(skeleton: Skeleton, angles_deg: np.ndarray, sweep: str,
                 table: object | None = None) -> object:
    """Muscle states of ``skeleton`` (both legs) over ``angles_deg`` of ``sweep``."""
    from ..anatomy import anatomical_rest_pose, calibrate, pose_anatomy
    from ..kinematics import forward_kinematics
    from ..muscles import compute_muscle_states, load_muscle_table

    ang = SWEEPS[sweep](np.asarray(angles_deg, dtype=float))
    mo = leg_motion(skeleton, right=ang, left=ang)
    cal = calibrate(skeleton)
    anat = pose_anatomy(skeleton, forward_kinematics(skeleton, mo, units="m"), cal)
    table = table if table is not None else load_muscle_table()
    return compute_muscle_states(anat, anatomical_rest_pose(skeleton, cal), table,
                                 wrap_samples=12)


@dataclass(frozen=True)
class Comparison:
    """One (muscle row, sweep) on one skeleton: ``changes`` = ((ours, OpenSim) to the
    sweep's first angle, (ours, OpenSim) to its last), ``arms`` = ((angle, ours, OpenSim)
    -dL/dtheta in metres at three angles), ``size`` = the row's subject rest length over
    its model rest length (moment arms scale with it)."""

    muscle: str
    segment: int
    key: str
    sweep: str
    changes: tuple[tuple[float, float], tuple[float, float]]
    arms: tuple[tuple[float, float, float], ...]
    size: float = 1.0


def compare(skeleton: Skeleton, anatomy_dir: Path, table: object | None = None,
            side: str = "right") -> list[Comparison]:
    """Every leg row of ``table`` over the five sweeps on ``skeleton`` (see the module)."""
    from ..muscles import compute_muscle_states, load_muscle_table
    from ..muscles.reference import ReferenceLeg

    table = table if table is not None else load_muscle_table()
    rows = rows_of(table)
    model = compute_muscle_states(ReferenceLeg(), ReferenceLeg(), table, wrap_samples=12)
    out = []
    for sweep in SWEEPS:
        ref = read_reference(anatomy_dir, sweep)
        ang = ref.angles_deg
        i0 = ref.zero
        picks = [ang[len(ang) // 4], ang[len(ang) // 2], ang[3 * len(ang) // 4]]
        h = 0.5
        at = np.concatenate([ang, np.ravel([[a - h, a + h] for a in picks])])
        st = sweep_states(skeleton, at, sweep, table)
        n = len(ang)
        for m, seg, key, _ in rows:
            if key not in ref.length_m:
                continue
            ell = st.length_m[:, st.row(side, m, seg)]
            ours, theirs = ell[:n], ref.length_m[key]
            ch = tuple((float(ours[j] / ours[i0] - 1), float(theirs[j] / theirs[i0] - 1))
                       for j in (0, n - 1))
            pair = ell[n:].reshape(-1, 2)
            d_ours = -(pair[:, 1] - pair[:, 0]) / math.radians(2 * h)
            arms = tuple((float(a), float(o), _reference_arm(ref, key, a))
                         for a, o in zip(picks, d_ours, strict=True))
            k = st.row(side, m, seg)
            size = float(st.rest_length_m[k] / model.rest_length_m[model.row("right", m, seg)])
            out.append(Comparison(m, seg, key, sweep, ch, arms, size))
    return out


def _reference_arm(ref: Reference, key: str, angle: float) -> float:
    """OpenSim's -dL/dtheta of ``key`` at ``angle``, or its ``computeMomentArm`` where the
    two differ by more than 30% (over the gastrocnemii's double wrap the length derivative
    is irregular: reference README), metres."""
    i = int(np.argmin(np.abs(ref.angles_deg - angle)))
    t, arm = float(ref.minus_dl_m[key][i]), float(ref.moment_arm_m[key][i])
    return arm if abs(arm - t) > 0.3 * abs(arm) else t


def change_misses(c: Comparison, tol: float) -> list[tuple[float, float]]:
    """The (ours, OpenSim) changes of ``c`` off by more than ``tol`` (relative) where
    OpenSim's change is at least :data:`MIN_CHANGE`."""
    return [(o, t) for o, t in c.changes if abs(t) >= MIN_CHANGE and abs(o - t) > tol * abs(t)]


def arm_misses(c: Comparison, tol: float, *, sized: bool = True
               ) -> list[tuple[float, float, float]]:
    """The -dL/dtheta of ``c`` off by more than ``tol`` (relative; absolutely ``tol *``
    :data:`MIN_ARM_M` for smaller ones); ``sized``: ours divided by the row's size first
    (the moment arm the model would have at the subject's proportions)."""
    k = c.size if sized else 1.0
    return [(a, o, t) for a, o, t in c.arms
            if abs(o / k - t) > tol * max(abs(t), MIN_ARM_M)]


#: the multi-belly leg muscles (their segments are rows of their own)
MULTI = tuple(PARTS)


def summary(results: dict[str, list[Comparison]], min_change: float = 0.05) -> str:
    """Per sweep, how many changes (each end; OpenSim's at least ``min_change``) are within
    +-10% and +-30% of OpenSim's, on the first skeleton and on all, for the fusiform rows
    and the multi-belly segments (markdown)."""
    names = list(results)
    lines = [f"| sweep | rows | within ±10%: {names[0]} / all {len(names)} skeletons "
             f"| within ±30%: {names[0]} / all |", "| --- | --- | ---: | ---: |"]
    for sweep in SWEEPS:
        for label, multi in (("fusiform", False), ("multi-belly", True)):
            count = {n: [0, 0, 0] for n in names}
            for n in names:
                for c in results[n]:
                    if c.sweep != sweep or c.muscle.startswith(MULTI) != multi:
                        continue
                    for o, t in c.changes:
                        if abs(t) >= min_change:
                            k = count[n]
                            k[0] += 1
                            k[1] += abs(o - t) <= 0.10 * abs(t)
                            k[2] += abs(o - t) <= 0.30 * abs(t)
            tot = [sum(count[n][i] for n in names) for i in range(3)]
            if not tot[0]:
                continue
            f = count[names[0]]
            lines.append(f"| {sweep.replace('_', ' ')} | {label} | {f[1]}/{f[0]} / "
                         f"{tot[1]}/{tot[0]} | {f[2]}/{f[0]} / {tot[2]}/{tot[0]} |")
    return "\n".join(lines)


def misses(results: dict[str, list[Comparison]], tol: float = 0.10,
           min_change: float = 0.05) -> str:
    """Every change off OpenSim's by more than ``tol`` (OpenSim's at least
    ``min_change``): skeleton, sweep, row, end, ours / OpenSim (markdown)."""
    lines = ["| skeleton | sweep | row | to | ours / OpenSim |", "| --- | --- | --- | --- | ---: |"]
    for n, res in results.items():
        for c in res:
            for e, (o, t) in enumerate(c.changes):
                if abs(t) >= min_change and abs(o - t) > tol * abs(t):
                    lines.append(f"| {n} | {c.sweep.replace('_', ' ')} | {c.key} | "
                                 f"{'first' if e == 0 else 'last'} angle | "
                                 f"{100 * o:+.1f}% / {100 * t:+.1f}% |")
    return "\n".join(lines)


def markdown(results: dict[str, list[Comparison]]) -> str:
    """The whole table: per sweep, per row, ours / OpenSim change to each end on the first
    skeleton, and the range of ours over all skeletons; -dL/dtheta likewise."""
    names = list(results)
    first = results[names[0]]
    lines = []
    for sweep in SWEEPS:
        lines += [f"### {sweep.replace('_', ' ')}", "",
                  f"| muscle | change to first angle: {names[0]} / all skeletons / OpenSim "
                  f"| change to last angle: {names[0]} / all / OpenSim | -dL/dθ mm at three "
                  f"angles: {names[0]} / OpenSim | skeletons within ±10% |",
                  "| --- | ---: | ---: | ---: | :---: |"]
        for i, c in enumerate(first):
            if c.sweep != sweep or max(abs(t) for _, t in c.changes) < 0.01:
                continue
            cells = []
            for e in (0, 1):
                every = [results[n][i].changes[e][0] for n in names]
                cells.append(f"{100 * c.changes[e][0]:+.1f}% / {100 * min(every):+.1f}.."
                             f"{100 * max(every):+.1f}% / {100 * c.changes[e][1]:+.1f}%")
            arms = ", ".join(f"{a:g}°: {1000 * o:.1f} / {1000 * t:.1f}" for a, o, t in c.arms)
            n_ok = sum(not change_misses(results[n][i], 0.10) for n in names)
            lines.append(f"| {c.key} | {cells[0]} | {cells[1]} | {arms} | "
                         f"{n_ok}/{len(names)} |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    from .. import acclaim
    from . import sample_paths

    shared = Path(argv[0])
    asfs = [Path(a) for a in argv[1:]] or [sample_paths()[0],
                                           *sorted((shared / "data" / "asfamc").glob("*/*.asf"))]
    results = {}
    for asf in asfs:
        sk = acclaim.read_asf(asf)
        names = {b.lower() for b in sk.bone_names}
        if not {"thorax", "rhumerus", "rfemur", "rfoot"} <= names:
            continue
        name = "sample" if asf == sample_paths()[0] else asf.stem
        results[name] = compare(sk, shared / "data" / "anatomy")
    print(summary(results), "", "Changes off OpenSim's by more than ±10%:", "",
          misses(results), "", markdown(results), sep="\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
