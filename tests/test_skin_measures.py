"""Issue 12's measures of the skin, on the shipped sample and synthetic poses (and the
shared takes where present).  Each test prints its figure beside plain LBS; a target the
skin does not reach yet is an ``xfail(strict=True)`` naming the measured figure, so it
turns into a failure the day it passes unnoticed.  Winding numbers and distances come
from libigl (MPL-2.0), an independent implementation."""

from __future__ import annotations

import numpy as np
import pytest

from musclemotion.acclaim import read_amc, read_asf
from musclemotion.geometry.build import build_scene, layered_muscle_states
from musclemotion.kinematics import forward_kinematics
from musclemotion.sample.arm import ArmAngles, arm_motion
from musclemotion.skin import bind_skin, deform_skin
from musclemotion.skin import measures as M
from skin_poses import POSES, joint_poses, sample_take

igl = pytest.importorskip("igl", reason="libigl (dev extra) not installed")


@pytest.fixture(scope="module")
def sample():
    return sample_take()


@pytest.fixture(scope="module")
def binding(sample):
    return bind_skin(sample[0])


@pytest.fixture(scope="module")
def posed(sample, binding):
    poses = joint_poses(sample[0])
    return poses, deform_skin(binding, poses)


def inner_points(scene, frame: int) -> np.ndarray:
    """Every bone and muscle mesh vertex of ``scene`` at ``frame``."""
    return np.concatenate([p.world_vertices(frame) for p in scene.parts
                           if p.layer in ("bones", "muscles")])


def winding(v: np.ndarray, f: np.ndarray, q: np.ndarray) -> np.ndarray:
    return igl.fast_winding_number(np.ascontiguousarray(v, dtype=np.float64),
                                   np.ascontiguousarray(f, dtype=np.int64),
                                   np.ascontiguousarray(q, dtype=np.float64))


def depth_mm(v: np.ndarray, f: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Signed depth of ``q`` inside the skin, mm (positive inside)."""
    sd = igl.signed_distance(np.ascontiguousarray(q, dtype=np.float64),
                             np.ascontiguousarray(v, dtype=np.float64),
                             np.ascontiguousarray(f, dtype=np.int64))[0]
    return -sd * 1000.0


# ---------------------------------------------------------------- 2, 3: enclosure at bind
def test_every_bone_and_muscle_vertex_inside_at_bind(sample, binding):
    from musclemotion.skin.fit import inner_parts
    inner = inner_parts(sample[0], binding.bind_poses)
    w = winding(binding.bind_vertices_m, binding.faces, inner.points)
    print(f"\nmeasure 2 at bind: {np.count_nonzero(w < 0.5)} of {len(w)} inner vertices outside")
    assert np.count_nonzero(w < 0.5) == 0


def test_clearance_at_bind(sample, binding):
    from musclemotion.skin.fit import inner_parts
    inner = inner_parts(sample[0], binding.bind_poses)
    d = depth_mm(binding.bind_vertices_m, binding.faces, inner.points)
    print(f"\nmeasure 3: min clearance {d.min():.2f} mm; {np.count_nonzero(d < 2)} of {len(d)} "
          f"points < 2 mm")
    assert d.min() > 0.0                       # inside everywhere (measure 2, by distance)


@pytest.mark.xfail(strict=True, reason=(
    "measured: min clearance 0.10 mm, 64 of 67024 points < 2 mm (gracilis and adductor "
    "magnus 42, 24 before the hemipelves sat on the mocap hips; triceps long, serratus "
    "anterior, calcaneus; with the bellies offset out of the bones 46, before that 12: "
    "serratus anterior and calcaneus, under faces where the push-out stopped at its cap); "
    "target >= 2 mm"))
def test_clearance_at_bind_reaches_2_mm(sample, binding):
    from musclemotion.skin.fit import inner_parts
    inner = inner_parts(sample[0], binding.bind_poses)
    assert depth_mm(binding.bind_vertices_m, binding.faces, inner.points).min() >= 2.0


# ---------------------------------------------------------------- 2, 4, 10: the sample take
@pytest.fixture(scope="module")
def take(sample, binding):
    sk, motion = sample
    m = motion.select(np.arange(0, motion.n_frames, 8))
    scene = build_scene(sk, m, layers=("bones", "muscles"))
    poses = forward_kinematics(sk, m, units="m")
    return scene, deform_skin(binding, poses, states=scene.muscle_states)


@pytest.mark.xfail(strict=True, reason=(
    "measured: worst frame 98.744% inside, 24.69 mm outside (every "
    "8th frame of the sample); target >= 99.9%, <= 2 mm"))
def test_enclosure_per_frame_on_the_sample(binding, take):
    scene, out = take
    worst_in, worst_out = 1.0, 0.0
    for t in range(out.n_frames):
        q = inner_points(scene, t)
        w = winding(out.vertices_m[t], out.faces, q)
        inside = float(np.mean(w >= 0.5))
        outside = q[w < 0.5]
        far = depth_mm(out.vertices_m[t], out.faces, outside).min() if len(outside) else 0.0
        worst_in, worst_out = min(worst_in, inside), max(worst_out, -far)
    print(f"\nmeasure 2 per frame: worst frame {100 * worst_in:.3f}% inside, "
          f"farthest outside {worst_out:.2f} mm")
    assert worst_in >= 0.999
    assert worst_out <= 2.0


@pytest.mark.xfail(strict=True, reason=(
    "measured (fast): -4.49% .. +7.35% of bind over the sample and "
    "the test poses (LBS -3.88% .. +7.97%); target within 1%"))
def test_body_volume_within_one_percent_of_bind(binding, take, posed):
    f = binding.faces
    v0 = M.mesh_volume(binding.bind_vertices_m, f)
    ratios = [M.mesh_volume(take[1].vertices_m.astype(float), f) / v0 - 1,
              M.mesh_volume(posed[1].vertices_m.astype(float), f) / v0 - 1]
    lbs = [M.mesh_volume(take[1].lbs_vertices_m.astype(float), f) / v0 - 1,
           M.mesh_volume(posed[1].lbs_vertices_m.astype(float), f) / v0 - 1]
    r = np.concatenate(ratios)
    print(f"\nmeasure 4: body volume {100 * r.min():+.2f}% .. {100 * r.max():+.2f}% of bind "
          f"(LBS {100 * np.concatenate(lbs).min():+.2f}% .. "
          f"{100 * np.concatenate(lbs).max():+.2f}%)")
    assert np.abs(ratios[0]).max() <= 0.01                    # every frame of the take


@pytest.mark.xfail(strict=True, reason=(
    "measured (high): -4.11% .. +1.63% of bind at the test poses; target within 1% "
    "(since the whole-body muscles: bind pushed out over legs and trunk)"))
def test_high_quality_keeps_body_volume_at_the_test_poses(sample, binding, posed):
    """quality="high" restores the joint regions' volume: within 1% of bind at every
    test pose."""
    poses = posed[0]
    out = deform_skin(binding, poses, quality="high")
    f = binding.faces
    v0 = M.mesh_volume(binding.bind_vertices_m, f)
    r = M.mesh_volume(out.vertices_m.astype(float), f) / v0 - 1
    print(f"\nmeasure 4 (high) at the test poses: {np.round(100 * r, 2)}% of bind")
    assert np.abs(r).max() <= 0.01


def test_no_popping(binding, sample):
    sk, motion = sample
    out = deform_skin(binding, forward_kinematics(sk, motion, units="m"))
    skin = M.max_second_difference(out.vertices_m)
    lbs = M.max_second_difference(out.lbs_vertices_m)
    print(f"\nmeasure 10: largest second difference {1000 * skin:.2f} mm, LBS {1000 * lbs:.2f} mm "
          f"({skin / lbs:.2f}x)")
    assert skin <= 3.0 * lbs


# ---------------------------------------------------------------- 5-8: joint poses
def region_changes(poses, x: np.ndarray, faces: np.ndarray) -> dict[str, float]:
    out = {}
    for name, (i, joint, r) in POSES.items():
        j = poses.index(joint)
        sel = M.region_faces(x[0], faces, poses.starts[0, j], r)
        v0 = M.fan_volume(x[0], faces, sel, poses.starts[0, j])
        out[name] = M.fan_volume(x[i], faces, sel, poses.starts[i, j]) / v0 - 1
    return out


@pytest.mark.xfail(strict=True, reason=(
    "measured (fast): elbow 130 +4.6%, shoulder 100 -70.7%, "
    "knee 120 -35.9%, wrist twist 90 -24.8% (LBS +1.5/-70.7/-37.4/-25.1%); "
    "target +-10%"))
def test_no_joint_collapse(binding, posed):
    poses, out = posed
    skin = region_changes(poses, out.vertices_m.astype(float), binding.faces)
    lbs = region_changes(poses, out.lbs_vertices_m.astype(float), binding.faces)
    print("\nmeasure 5: " + ", ".join(f"{k} {100 * v:+.1f}% (LBS {100 * lbs[k]:+.1f}%)"
                                      for k, v in skin.items()))
    assert all(abs(v) <= 0.10 for v in skin.values())


@pytest.mark.xfail(strict=True, reason=(
    "measured (high): elbow 130 +8.7%, shoulder 100 -70.5%, knee 120 -18.8%, "
    "wrist twist 90 -12.8%; target +-10% (since the whole-body muscles: the bind is "
    "pushed out over legs and trunk, the shoulder region -70%)"))
def test_no_joint_collapse_high_quality(binding, posed):
    """Measure 5 with quality="high" (fast: see the xfail above)."""
    poses, _ = posed
    out = deform_skin(binding, poses, quality="high")
    skin = region_changes(poses, out.vertices_m.astype(float), binding.faces)
    print("\nmeasure 5 (high): " + ", ".join(f"{k} {100 * v:+.1f}%" for k, v in skin.items()))
    assert all(abs(v) <= 0.10 for v in skin.values())


@pytest.mark.xfail(strict=True, reason=(
    "measured (high): shoulder 100 -70.5% (LBS -70.7%), knee 120 -18.8%, "
    "wrist twist 90 -12.8%, elbow 130 +8.7%; target each within 12% and nearer than LBS "
    "(since the whole-body muscles: bind pushed out over legs and trunk)"))
def test_high_quality_brings_joint_regions_near_bind_volume(binding, posed):
    """What "high" does reach: every region within 12% of rest, and each closer to it
    than plain LBS is (fails if the correction is switched off)."""
    poses, out_fast = posed
    out = deform_skin(binding, poses, quality="high")
    skin = region_changes(poses, out.vertices_m.astype(float), binding.faces)
    lbs = region_changes(poses, out_fast.lbs_vertices_m.astype(float), binding.faces)
    assert all(abs(v) <= 0.12 for v in skin.values()), skin
    assert all(abs(skin[k]) < abs(lbs[k]) for k in skin), (skin, lbs)


def self_penetrating(x: np.ndarray, n: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Vertices whose point 1 mm out along the normal lies inside the skin."""
    return winding(x, faces, x + 0.001 * n) > 0.5


@pytest.mark.xfail(strict=True, reason=(
    "measured (fast): 4 inverted outside contact, 53 inside, "
    "-92 self-penetrating vertices over rest (LBS 4, 46, -85); target 0, <= 10, <= 20"))
def test_inverted_triangles_and_self_penetration_at_elbow_130(binding, posed):
    poses, out = posed
    f = binding.faces
    i = POSES["elbow130"][0]
    dom = M.dominant_face_joint(binding.joints.astype(np.int64), binding.weights, f,
                                len(binding.joint_names))
    jj = binding.joint_index[dom]
    rot = poses.rotations[i, jj] @ np.swapaxes(binding.bind_globals[dom, :3, :3], 1, 2)
    rot0 = poses.rotations[0, jj] @ np.swapaxes(binding.bind_globals[dom, :3, :3], 1, 2)
    figures = {}
    for lab, x in (("skin", out.vertices_m), ("lbs", out.lbs_vertices_m)):
        x = x.astype(float)
        n = M.face_normals(x, f)
        vn = np.zeros_like(x[0])
        pen = []
        for t in (0, i):
            vn = np.zeros_like(x[t])
            np.add.at(vn, f.reshape(-1), np.repeat(n[t], 3, axis=0))
            vn /= np.linalg.norm(vn, axis=1, keepdims=True)
            pen.append(self_penetrating(x[t], vn, f))
        contact = pen[1][f].any(axis=1)
        # inverted relative to the rest frame of the same take (arms hanging)
        inv = M.inverted_faces(x[0], x[i], f, rot @ np.swapaxes(rot0, 1, 2))
        figures[lab] = (int(np.count_nonzero(inv & ~contact)),
                        int(np.count_nonzero(inv & contact)),
                        int(pen[1].sum() - pen[0].sum()))
    s, b = figures["skin"], figures["lbs"]
    print(f"\nmeasure 6 at elbow 130: inverted outside contact {s[0]}, inside {s[1]} "
          f"(LBS {b[0]}, {b[1]}); measure 7: self-penetrating vertices +{s[2]} over rest "
          f"(LBS +{b[2]})")
    assert s[0] == 0 and s[1] <= 10
    assert s[2] <= 20


@pytest.mark.xfail(strict=True, reason=(
    "measured (fast): 79-108 new sharp edges per pose; "
    "target <= 10"))
def test_few_new_sharp_edges(binding, posed):
    poses, out = posed
    f = binding.faces
    x = out.vertices_m.astype(float)
    counts = {k: M.new_sharp_edges(x[0], x[i], f) for k, (i, _, _) in POSES.items()}
    print(f"\nmeasure 8: new sharp edges {counts}")
    assert max(counts.values()) <= 10


# ---------------------------------------------------------------- 9: bulge
@pytest.mark.xfail(strict=True, reason=(
    "measured: biceps skin -4.1 mm (LBS -4.1 mm) over a belly peak moving +12.7 mm, "
    "ratio -0.32; target 0.7-1.1 and >= 8 mm (since the whole-body muscles: the bind "
    "is pushed out over legs and trunk)"))
def test_biceps_bulge_and_triceps_thinning(sample, binding):
    sk, _ = sample
    motion = arm_motion(sk, right=ArmAngles(elbow_flexion_deg=np.array([0.0, 130.0])))
    poses = forward_kinematics(sk, motion, units="m")
    act = {f"right:{m}": np.array([0.0, 1.0])
           for m in ("biceps_long", "biceps_short", "brachialis")}
    states = layered_muscle_states(sk, poses, poses.times_s, activation=act)
    out = deform_skin(binding, poses, states=states)
    jh = poses.index("rhumerus")

    def local(p, t):          # world -> the humerus's frame at frame t
        return (p - poses.starts[t, jh]) @ poses.rotations[t, jh]

    res = {}
    for muscle in ("biceps_long", "triceps_long"):
        k = states.row("right", muscle)
        c, r, a = states.centre[0, k], states.rotation[0, k], states.radius_a_m[0, k]
        x0 = out.vertices_m[0].astype(float)
        rel = x0 - c
        along = rel @ r[:, 1]
        off = np.linalg.norm(rel - np.outer(along, r[:, 1]), axis=1)
        v = int(np.argmin(np.where(along > a, off, np.inf)))      # the vertex over the peak
        n = poses.rotations[0, jh].T @ out.normals[0, v].astype(float)
        o = local(x0[v], 0)
        skin = (local(out.vertices_m[1, v].astype(float), 1) - o) @ n
        lbs = (local(out.lbs_vertices_m[1, v].astype(float), 1) - o) @ n
        peak = [local(states.centre[t, k] + states.rotation[t, k][:, 1] * states.radius_a_m[t, k],
                      t) for t in (0, 1)]
        belly = (peak[1] - peak[0]) @ n
        thinning = states.radius_a_m[0, k] - states.radius_a_m[1, k]
        res[muscle] = (skin, lbs, belly, thinning)
    s, lb, belly, _ = res["biceps_long"]
    print(f"\nmeasure 9: biceps skin {1000 * s:+.1f} mm (LBS {1000 * lb:+.1f}) over a belly peak "
          f"moving {1000 * belly:+.1f} mm: ratio {s / belly:.2f}")
    ts, tl, tbelly, thin = res["triceps_long"]
    print(f"           triceps skin {1000 * ts:+.1f} mm (LBS {1000 * tl:+.1f}); belly peak "
          f"{1000 * tbelly:+.1f} mm, a thinning {1000 * thin:.1f} mm")
    assert 0.7 <= s / belly <= 1.1 and s >= 0.008
    assert ts <= -0.5 * max(-tbelly, 0.0)


@pytest.mark.xfail(strict=True, reason="measured: the skin over the triceps moves in ~0.9 mm "
                   "while the belly's height a drops ~3.2 mm; target >= half of that")
def test_triceps_skin_moves_in_by_half_its_thinning(sample, binding):
    sk, _ = sample
    motion = arm_motion(sk, right=ArmAngles(elbow_flexion_deg=np.array([0.0, 130.0])))
    poses = forward_kinematics(sk, motion, units="m")
    states = layered_muscle_states(sk, poses, poses.times_s)
    out = deform_skin(binding, poses, states=states)
    jh = poses.index("rhumerus")
    k = states.row("right", "triceps_long")
    c, r, a = states.centre[0, k], states.rotation[0, k], states.radius_a_m[0, k]
    x0 = out.vertices_m[0].astype(float)
    along = (x0 - c) @ r[:, 1]
    off = np.linalg.norm((x0 - c) - np.outer(along, r[:, 1]), axis=1)
    v = int(np.argmin(np.where(along > a, off, np.inf)))
    n = poses.rotations[0, jh].T @ out.normals[0, v].astype(float)
    d = ((out.vertices_m[1, v] - poses.starts[1, jh]) @ poses.rotations[1, jh]
         - (x0[v] - poses.starts[0, jh]) @ poses.rotations[0, jh]) @ n
    assert -d >= 0.5 * (states.radius_a_m[0, k] - states.radius_a_m[1, k])


# ---------------------------------------------------------------- 2: shared takes
@pytest.mark.xfail(strict=True, reason=(
    "measured: 05_02 94.32% inside / 38.9 mm out, 07_05 99.21% / "
    "20.1 mm, 135_06 98.10% / 39.8 mm; target >= 99.9%, <= 2 mm"))
def test_enclosure_on_shared_takes(asfamc_dir):
    pairs = _shared_takes(asfamc_dir, limit=3)
    if not pairs:
        pytest.skip("no ASF/AMC pair found in the shared data")
    lines = []
    for asf, amc in pairs:
        sk = read_asf(asf)
        motion = read_amc(amc, sk, skip_unknown_bones=True)
        m = motion.select(np.arange(0, motion.n_frames, max(1, motion.n_frames // 12)))
        scene = build_scene(sk, m, layers=("bones", "muscles"))
        poses = forward_kinematics(sk, m, units="m")
        out = deform_skin(bind_skin(sk), poses, states=scene.muscle_states)
        worst = 1.0
        far = 0.0
        for t in range(out.n_frames):
            q = inner_points(scene, t)
            w = winding(out.vertices_m[t], out.faces, q)
            worst = min(worst, float(np.mean(w >= 0.5)))
            if (w < 0.5).any():
                far = max(far, -depth_mm(out.vertices_m[t], out.faces, q[w < 0.5]).min())
        lines.append((amc.name, worst, far))
    print("\nmeasure 2 on shared takes: " + "; ".join(
        f"{n} {100 * w:.2f}% inside, {f:.1f} mm out" for n, w, f in lines))
    assert all(w >= 0.999 and f <= 2.0 for _, w, f in lines)


#: real takes the enclosure is checked on (different CMU subjects and kinds of motion)
SHARED_TAKES = ("cmu-via-cyrochak-CSCI-4611/05_02.amc",
                "cmu-via-Visdoom-mocapPlayer/07_05-walk.amc",
                "cmu-via-Visdoom-mocapPlayer/135_06-martialArts.amc")


def _shared_takes(asfamc_dir, limit: int):
    """The (ASF, AMC) paths of :data:`SHARED_TAKES` that are present (paired by
    ``shared_pairs.PAIRS``)."""
    from shared_pairs import PAIRS
    out = []
    for amc in SHARED_TAKES[:limit]:
        if amc in PAIRS and (asfamc_dir / amc).is_file():
            out.append((asfamc_dir / PAIRS[amc], asfamc_dir / amc))
    return out
