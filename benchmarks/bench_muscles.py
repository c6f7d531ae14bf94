"""Benchmark: muscle states for all 5003 frames of CMU 55_27, the whole body (every row of
the shipped table: arms, legs and whatever else it holds) beside the arms alone (40 rows);
the targets: the whole body in at most 0.5 s, the arms under 0.2 s.

Prints one table of CPU seconds (best of a few runs; CPU rather than wall time because the
machine may be shared) and frames/s, beside baselines run here on the same take:

* forward kinematics and the anatomy frames (the steps before the muscles);
* a floor: straight-line lengths through every row's table points, one vectorised numpy
  expression per row (no wraps, no shapes) -- what a minimal model costs;
* a per-frame Python loop doing the same straight-line lengths (the naive way), timed on
  200 frames and scaled to 5003;
* the muscle states themselves, and the extra cost of building every tendon polyline
  (they are built lazily, on first access, for drawing).

The machine load (1-minute load average, before and after) and the BLAS/OpenMP thread
variables in force are printed with the figures: CPU seconds of a process grow when the
2 cores are shared, and a threaded BLAS call would count every thread's time (the muscle
code uses einsum, not BLAS, for its products with a 3-long inner axis).

Run: ``python benchmarks/bench_muscles.py``.
"""

from __future__ import annotations

import os
import sys

import numpy as np

from common import SUBDIR, best_time, cpu_times, shared_dir

TARGET_S = 0.5
TARGET_ARMS_S = 0.2




def _legs_in_model_space(f: int, table) -> tuple[float, int]:
    """CPU seconds of the leg muscles' states (both legs) on the LaiUhlrich2022 model posed
    over ``f`` frames of a walking-like sweep of hip, knee and ankle (until the mocap
    anatomy has leg frames), and the number of rows."""
    from musclemotion.muscles import compute_muscle_states
    from musclemotion.muscles.reference import ReferenceLeg

    t = np.linspace(0.0, 16 * np.pi, f)
    leg = ReferenceLeg(hip_flexion_deg=10 + 30 * np.sin(t), hip_adduction_deg=5 * np.sin(t),
                       knee_deg=35 * (1 - np.cos(t)), ankle_deg=15 * np.sin(t + 1))
    rest = ReferenceLeg()
    compute_muscle_states(leg, rest, table)                     # warm-up
    sec, st = best_time(lambda: compute_muscle_states(leg, rest, table), 5)
    return sec, len(st.keys)


def main() -> int:
    """Run the benchmark and print the table."""
    from musclemotion.acclaim import read_amc, read_asf
    from musclemotion.anatomy import anatomical_rest_pose, calibrate, pose_anatomy
    from musclemotion.kinematics import forward_kinematics
    from musclemotion.muscles import compute_muscle_states, load_muscle_table
    from musclemotion.muscles.reference import MIRROR

    d = shared_dir() / SUBDIR
    if not (d / "55_27.amc").is_file():
        print(f"skipped: {d / '55_27.amc'} not found (set MUSCLEMOTION_SHARED)")
        return 0
    load0 = os.getloadavg()[0]
    sk = read_asf(d / "55.asf")
    mo = read_amc(d / "55_27.amc", sk)
    f = mo.n_frames
    t_fk, poses = best_time(lambda: forward_kinematics(sk, mo, units="m"), 3)
    cal = calibrate(sk)
    t_an, anat = best_time(lambda: pose_anatomy(sk, poses, cal), 3)
    rest = anatomical_rest_pose(sk, cal)
    table = load_muscle_table()
    arms = table.only(table.region("arms"))
    compute_muscle_states(anat, rest, table)                      # warm-up (table compiled)
    compute_muscle_states(anat, rest, arms)
    all_mu, st = cpu_times(lambda: compute_muscle_states(anat, rest, table), 11)
    all_arms, st_arms = cpu_times(lambda: compute_muscle_states(anat, rest, arms), 11)
    t_mu, t_arms = all_mu[0], all_arms[0]

    def tendons() -> int:
        s = compute_muscle_states(anat, rest, table)
        return sum(len(s.tendons[k]) for k in s.keys)

    t_mt, _ = best_time(tendons, 3)

    rows = [(side, m, seg) for side in ("right", "left") for m in table.muscles
            if m.name in st.muscles for seg in m.segments]      # the muscles posed here

    def world(side, p):
        pts = np.asarray(p.at)[None]
        if p.bone in ("thorax", "pelvis"):            # midline: one frame for both sides
            return anat.to_world("", p.bone, pts @ MIRROR if side == "left" else pts)[:, 0]
        return anat.to_world(side, p.bone, pts)[:, 0]

    def floor() -> float:
        total = 0.0
        for side, _, seg in rows:
            pts = np.stack([world(side, p) for p in seg.points], axis=1)
            total += float(np.linalg.norm(np.diff(pts, axis=1), axis=-1).sum(axis=1)[-1])
        return total

    t_floor, _ = best_time(floor, 3)
    n_loop = 200
    per_point = {(side, id(p)): world(side, p)[:n_loop] for side, _, seg in rows
                 for p in seg.points}

    def loop() -> float:
        total = 0.0
        for i in range(n_loop):
            for side, _, seg in rows:
                pts = [per_point[(side, id(p))][i] for p in seg.points]
                total += sum(float(np.sqrt(((b - a) ** 2).sum())) for a, b in
                             zip(pts[:-1], pts[1:], strict=True))
        return total

    t_loop, _ = best_time(loop, 2)
    t_loop *= f / n_loop
    t_leg, n_leg = _legs_in_model_space(f, table)
    print(f"muscle states, CMU 55_27: {f} frames x {len(st.keys)} rows "
          f"(whole body, both sides, every segment; arms alone: {len(st_arms.keys)} rows); "
          f"CPU seconds, best of several runs")
    print(f"{'step':58s} {'seconds':>9s} {'frames/s':>10s}")
    for name, t in (("forward kinematics (baseline: step before)", t_fk),
                    ("anatomy frames (baseline: step before)", t_an),
                    ("floor: straight-line lengths, vectorised per row", t_floor),
                    (f"naive per-frame loop, straight lines ({n_loop} frames, scaled)", t_loop),
                    ("compute_muscle_states, arms only (baseline)", t_arms),
                    ("compute_muscle_states, whole body (tendon polylines lazy)", t_mu),
                    ("whole body + every tendon polyline", t_mt),
                    (f"legs in model space (ReferenceLeg, {n_leg} rows)", t_leg)):
        print(f"{name:58s} {t:9.3f} {f / t:10.0f}")
    threads = {k: os.environ[k] for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                          "OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")
               if k in os.environ}
    print(f"machine: {os.cpu_count()} cores, load average (1 min) {load0:.2f} before, "
          f"{os.getloadavg()[0]:.2f} after; thread variables: {threads or 'none set'}")
    print(f"median of 11: whole body {all_mu[5]:.3f} s, arms {all_arms[5]:.3f} s")
    verdict = "meets" if t_mu <= TARGET_S else "MISSES"
    print(f"target, whole body: at most {TARGET_S} s -> {verdict} ({t_mu:.3f} s, "
          f"{t_mu / t_arms:.2f} x the arms; with tendons {t_mt:.3f} s)")
    verdict = "meets" if t_arms < TARGET_ARMS_S else "MISSES"
    print(f"target, arms: under {TARGET_ARMS_S} s -> {verdict} ({t_arms:.3f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
