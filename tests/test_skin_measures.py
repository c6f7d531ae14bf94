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


def test_clearance_at_bind_reaches_2_mm(sample, binding):
    """Measure 3 on the sample: 2.50 mm (CACHE_VERSION 18; 0.50 mm, 4 points under 2 mm on
    15-17, at the left forefoot, where a toe's wall swept over the toe bones stopped
    beside them, its exit 39-41 mm away along its face's normal, until its corners'
    normals were tried too; 0.12 mm, 10 points under 2 mm before the fold exits, while
    the exact passes left alone the walls of toes that overlap one another round the toe
    bones)."""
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
    "measured: worst frame 98.818% inside, 16.2 mm outside (every 8th frame of the "
    "sample; frame 78: deltoid segments 7, 6, 2, 0 and 1 out under the humerus and "
    "clavicle skin, on the CACHE_VERSION 18 bind, whose neck and shoulder skin lies closer "
    "over the serratus anterior's first slip, now no wider than long; 99.065% / 16.02 mm "
    "at frame 76 on v17; "
    "99.048% / 15.63 mm on v15; deltoid and gluteal segments anchored like fusiform "
    "bellies with the carried frames: 99.232% / 13.43 mm but 4.30x LBS's popping; "
    "99.066% / 14.53 mm at frame 75 with the seed's frames, with "
    "the humeral-head sphere wrap eased; before it 98.969% / 14.60 mm at frame 601, arms "
    "raised 120 deg: deltoid segments, scapulae, trapezius out "
    "under the humerus and clavicle skin, 34 of the 729 points out under an inverted face: "
    "the LBS shoulder sinks, it does not fold; 99.92% / 7.3 mm already at frame 1, the ASF "
    "T-pose; 96.151% / 27.81 mm before fast's volume step; 99.909% / 3.9 mm with the "
    "opt-in enclose=True (frame 76: trapezius 1 cones, 24 points each side, under "
    "clavicle skin their cones may not push, scapulae; it pushes last, after the volume "
    "step, bone spheres push faces and the skin of their children, a face's plane is "
    "pushed clear, KAPPA 6; 99.670% / 10.0 mm before, 99.508% / 12.8 mm before it "
    "pushed faces), which costs about 11x fast's CPU a frame (53 against 4.9 ms at load "
    "14) and glTF plays without it; tried and left out: dual quaternions 99.06% / "
    "27.8 mm, blended vertices kept at their rest distance from the parent-child "
    "pivot 98.68% / 16.8 mm, deltoid and "
    "gluteal segments anchored like fusiform bellies 99.27% / 13.5 mm but 4.26x LBS's "
    "popping; the right posterior deltoid's centre jumped 36 mm at frame 579, 5x any "
    "joint, as its humeral-head sphere wrap flipped side, now eased: 3.5 mm); "
    "target >= 99.9%, <= 2 mm"))
def test_enclosure_per_frame_on_the_sample(binding, take):
    scene, out = take
    worst_in, worst_out = 1.0, 0.0
    worst_t = 0
    for t in range(out.n_frames):
        q = inner_points(scene, t)
        w = winding(out.vertices_m[t], out.faces, q)
        inside = float(np.mean(w >= 0.5))
        outside = q[w < 0.5]
        far = depth_mm(out.vertices_m[t], out.faces, outside).min() if len(outside) else 0.0
        if inside < worst_in:
            worst_t = t
        worst_in, worst_out = min(worst_in, inside), max(worst_out, -far)
    print(f"\nmeasure 2 per frame: worst frame {100 * worst_in:.3f}% inside, "
          f"farthest outside {worst_out:.2f} mm; {outside_breakdown(scene, out, binding, worst_t)}")
    assert worst_in >= 0.999
    assert worst_out <= 2.0


def outside_breakdown(scene, out, binding, frame: int, top: int = 6) -> str:
    """Which parts are outside the skin at ``frame`` (their vertices outside, by part)
    and the skin they poke through (its nearest faces' first corners, by dominant joint),
    largest first: what to look at when measure 2 fails."""
    parts = [p for p in scene.parts if p.layer in ("bones", "muscles")]
    names = np.concatenate([[p.name] * len(p.world_vertices(frame)) for p in parts])
    q = inner_points(scene, frame)
    v = np.ascontiguousarray(out.vertices_m[frame], dtype=np.float64)
    f = np.ascontiguousarray(out.faces, dtype=np.int64)
    o = winding(v, f, q) < 0.5
    if not o.any():
        return "none outside"
    face = igl.signed_distance(q[o], v, f)[1]
    corner = binding.faces[face, 0]
    dom = binding.joints[corner, np.argmax(binding.weights[corner], axis=1)]
    joints = np.array(binding.joint_names)[dom]

    def count(x: np.ndarray) -> str:
        u, c = np.unique(x, return_counts=True)
        return ", ".join(f"{u[i]} {c[i]}" for i in np.argsort(-c)[:top])
    return f"frame {frame}: parts out: {count(names[o])}; under skin of: {count(joints)}"


def worst_enclosure(scene, out) -> tuple[float, float]:
    """Measure 2 per frame: (worst frame's share of inner points inside, farthest outside
    mm)."""
    worst_in, worst_out = 1.0, 0.0
    for t in range(out.n_frames):
        q = inner_points(scene, t)
        w = winding(out.vertices_m[t], out.faces, q)
        outside = q[w < 0.5]
        far = depth_mm(out.vertices_m[t], out.faces, outside).min() if len(outside) else 0.0
        worst_in, worst_out = min(worst_in, float(np.mean(w >= 0.5))), max(worst_out, -far)
    return worst_in, worst_out


@pytest.fixture(scope="module")
def enclosed_take(sample, binding, take):
    """The sample take (every 8th frame) with the enclosure push (``enclose=True``)."""
    sk, motion = sample
    scene, _ = take
    m = motion.select(np.arange(0, motion.n_frames, 8))
    poses = forward_kinematics(sk, m, units="m")
    return deform_skin(binding, poses, states=scene.muscle_states, enclose=True)


def test_enclosure_push_lets_fewer_parts_out(take, enclosed_take):
    """``enclose=True`` (fast): the worst frame of the sample has more of its bone and
    muscle vertices inside than without it, and none as far out (measured 99.065% ->
    99.909%, 16.0 -> 3.9 mm with the push after the volume step, bone faces and planes
    pushed clear, measured before skin.untangle, with which the push alone gave 99.620%,
    9.2 mm; 99.066% -> 99.670%, 14.5 -> 10.0 mm before them; 99.508%, 12.8 mm
    while it pushed vertices alone and only those riding the muscle's own part; 98.97%
    -> 99.40%, 14.6 -> 12.8 mm before the sphere wrap's ease; before fast had its volume
    step, 96.15% -> 98.00%, 27.8 -> 20.7 mm; the rest: the trapezius cones under
    clavicle skin they may not push, and where the LBS shoulder sinks by more than a push
    may move without popping, KAPPA times the skin's depth in the proxy, saturating at
    25 mm)."""
    scene, plain = take
    before = worst_enclosure(scene, plain)
    after = worst_enclosure(scene, enclosed_take)
    print(f"\nmeasure 2 per frame, enclose=True: worst frame {100 * after[0]:.3f}% inside, "
          f"farthest outside {after[1]:.2f} mm (without: {100 * before[0]:.3f}%, "
          f"{before[1]:.2f} mm)")
    assert after[0] >= before[0] + 0.003 and after[0] >= 0.9985
    assert after[1] < before[1] - 1.0 and after[1] <= 6.0


def test_enclosure_face_prefilter_drops_no_face(binding, sample):
    """The face pushes' prefilter (corners within the longest edge over the smallest
    semi-axis of the unit sphere) drops no face that meets its proxy: the same pushes
    as testing every face, over 24 frames of the sample with the arms raised."""
    from musclemotion.anatomy import pose_anatomy
    from musclemotion.skin.deform import vertex_normals
    from musclemotion.skin.enclose import enclosure_proxies, face_pushes
    sk, motion = sample
    poses = forward_kinematics(sk, motion, units="m").select(slice(580, 628, 2))
    states = layered_muscle_states(sk, poses, poses.times_s)
    anat = pose_anatomy(sk, poses, binding.calibration)
    x = deform_skin(binding, poses, states=states).vertices_m
    n = vertex_normals(binding, x, only=enclosure_proxies(binding).vertices)
    got = face_pushes(binding, poses, states, anat, x, n)
    every = face_pushes(binding, poses, states, anat, x, n, prefilter=False)
    assert len(every[0]) > 100                       # faces do meet their proxies here
    key = lambda r: np.lexsort((r[1], r[0]))         # noqa: E731
    a, b = key(got), key(every)
    assert np.array_equal(got[0][a], every[0][b]) and np.array_equal(got[1][a], every[1][b])
    assert np.array_equal(got[2][a], every[2][b])


def test_enclosure_push_moves_nothing_at_bind(binding):
    """The proxies' rooms are their bind clearances: the bind pose is not moved."""
    out = deform_skin(binding, binding.bind_poses, enclose=True)
    plain = deform_skin(binding, binding.bind_poses)
    assert np.abs(out.vertices_m - plain.vertices_m).max() < 1e-6


def test_no_popping_with_the_enclosure_push(binding, sample):
    """Measure 10 for ``enclose=True``: its pushes are continuous in the pose and
    saturate, so no vertex jumps more than 3x plain LBS's largest second difference."""
    sk, motion = sample
    out = deform_skin(binding, forward_kinematics(sk, motion, units="m"), enclose=True)
    skin = M.max_second_difference(out.vertices_m)
    lbs = M.max_second_difference(out.lbs_vertices_m)
    print(f"\nmeasure 10 (enclose=True): largest second difference {1000 * skin:.2f} mm, "
          f"LBS {1000 * lbs:.2f} mm ({skin / lbs:.2f}x)")
    assert skin <= 3.0 * lbs


def test_body_volume_within_one_percent_of_bind(binding, take, posed):
    """Measure 4 (fast, the default): every frame of the sample (every 8th) and every
    test pose within 1% of bind, where plain LBS of the same skin misses (checked)."""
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
    assert np.abs(np.concatenate(lbs)).max() > 0.01
    assert np.abs(r).max() <= 0.01                  # every frame of the take, every pose


def test_high_quality_keeps_body_volume_at_the_test_poses(sample, binding, posed):
    """quality="high" restores the joint regions' and the body's volume: within 1% of
    bind at every test pose (plain LBS misses it: checked in the same test)."""
    poses = posed[0]
    out = deform_skin(binding, poses, quality="high")
    f = binding.faces
    v0 = M.mesh_volume(binding.bind_vertices_m, f)
    r = M.mesh_volume(out.vertices_m.astype(float), f) / v0 - 1
    r_lbs = M.mesh_volume(out.lbs_vertices_m.astype(float), f) / v0 - 1
    print(f"\nmeasure 4 (high) at the test poses: {np.round(100 * r, 2)}% of bind (LBS "
          f"{np.round(100 * r_lbs, 2)}%)")
    assert np.abs(r_lbs).max() > 0.01
    assert np.abs(r).max() <= 0.01


def test_no_popping(binding, sample):
    sk, motion = sample
    out = deform_skin(binding, forward_kinematics(sk, motion, units="m"))
    skin = M.max_second_difference(out.vertices_m)
    lbs = M.max_second_difference(out.lbs_vertices_m)
    print(f"\nmeasure 10: largest second difference {1000 * skin:.2f} mm, LBS {1000 * lbs:.2f} mm "
          f"({skin / lbs:.2f}x)")
    assert skin <= 3.0 * lbs


def test_no_popping_high_quality(binding, sample):
    """Measure 10 for quality "high": its relaxation and volume steps are smooth in the
    pose, so no vertex jumps more than 3x plain LBS's largest second difference."""
    sk, motion = sample
    out = deform_skin(binding, forward_kinematics(sk, motion, units="m"), quality="high")
    skin = M.max_second_difference(out.vertices_m)
    lbs = M.max_second_difference(out.lbs_vertices_m)
    print(f"\nmeasure 10 (high): largest second difference {1000 * skin:.2f} mm, LBS "
          f"{1000 * lbs:.2f} mm ({skin / lbs:.2f}x)")
    assert skin <= 3.0 * lbs


# ---------------------------------------------------------------- 5-8: joint poses
def region_changes(binding, poses, x: np.ndarray) -> dict[str, float]:
    """Measure 5: per test pose, the fan volume (design section 1) of the joint's own skin
    within r of its centre (:func:`measures.joint_region_faces`), relative to rest."""
    faces = binding.faces
    dom = M.dominant_face_joint(binding.joints.astype(np.int64), binding.weights, faces,
                                len(binding.joint_names))
    face_joint = binding.joint_index[dom]                        # Poses index of each face
    out = {}
    for name, (i, joint, r) in POSES.items():
        j = poses.index(joint)
        own = M.joint_segments(poses.parents, j)[face_joint]
        sel = M.joint_region_faces(x[0], faces, poses.starts[0, j], r, own)
        assert len(sel), f"{name}: no face of the joint's own skin within {r} m"
        v0 = M.fan_volume(x[0], faces, sel, poses.starts[0, j])
        out[name] = M.fan_volume(x[i], faces, sel, poses.starts[i, j]) / v0 - 1
    return out


def test_joint_region_is_the_joints_own_skin(binding):
    """The region of measure 5 keeps only faces on the joint's two sides: at the right
    shoulder, the right arm's and clavicle's, never the trunk's, neck's or left arm's."""
    poses = binding.bind_poses
    j = poses.index("rhumerus")
    side = M.joint_segments(poses.parents, j)
    names = {poses.joint_names[k] for k in np.flatnonzero(side)}
    assert {"rclavicle", "rhumerus", "rradius", "rwrist", "rhand"} <= names
    assert not names & {"thorax", "lowerneck", "lhumerus", "lclavicle", "root"}
    # the knee: femur above, tibia and foot below, nothing of the other leg
    names = {poses.joint_names[k]
             for k in np.flatnonzero(M.joint_segments(poses.parents, poses.index("rtibia")))}
    assert {"rfemur", "rtibia", "rfoot"} <= names and not any(n[0] == "l" for n in names)


def test_no_joint_collapse(binding, posed):
    """Measure 5 (fast, the default): every joint region within 10% of rest, where
    plain LBS of the same skin misses (checked too)."""
    poses, out = posed
    skin = region_changes(binding, poses, out.vertices_m.astype(float))
    lbs = region_changes(binding, poses, out.lbs_vertices_m.astype(float))
    print("\nmeasure 5: " + ", ".join(f"{k} {100 * v:+.1f}% (LBS {100 * lbs[k]:+.1f}%)"
                                      for k, v in skin.items()))
    assert max(abs(v) for v in lbs.values()) > 0.10
    assert all(abs(v) <= 0.10 for v in skin.values())


def test_no_joint_collapse_high_quality(binding, posed):
    """Measure 5 with quality="high" (fast: see the xfail above): every joint region
    within 10% of rest, where plain LBS of the same skin misses (checked too)."""
    poses, _ = posed
    out = deform_skin(binding, poses, quality="high")
    skin = region_changes(binding, poses, out.vertices_m.astype(float))
    lbs = region_changes(binding, poses, out.lbs_vertices_m.astype(float))
    print("\nmeasure 5 (high): " + ", ".join(f"{k} {100 * v:+.1f}% (LBS {100 * lbs[k]:+.1f}%)"
                                             for k, v in skin.items()))
    assert max(abs(v) for v in lbs.values()) > 0.10
    assert all(abs(v) <= 0.10 for v in skin.values())


def test_high_quality_brings_joint_regions_near_bind_volume(binding, posed):
    """What "high" does reach: every region within 12% of rest, and each closer to it
    than plain LBS is (fails if the correction is switched off)."""
    poses, out_fast = posed
    out = deform_skin(binding, poses, quality="high")
    skin = region_changes(binding, poses, out.vertices_m.astype(float))
    lbs = region_changes(binding, poses, out_fast.lbs_vertices_m.astype(float))
    print("\nmeasure 5 (high) vs LBS: " + ", ".join(f"{k} {100 * v:+.1f}% (LBS "
                                                   f"{100 * lbs[k]:+.1f}%)"
                                                   for k, v in skin.items()))
    assert all(abs(v) <= 0.12 for v in skin.values()), skin
    assert all(abs(skin[k]) < abs(lbs[k]) for k in skin), (skin, lbs)


def self_penetrating(x: np.ndarray, n: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Vertices whose point 1 mm out along the normal lies inside the skin."""
    return winding(x, faces, x + 0.001 * n) > 0.5


def contact_figures(binding, poses, out) -> dict[str, tuple[int, int, int]]:
    """Measures 6 and 7 at elbow 130 for the skin and for its LBS: (inverted triangles
    outside contact, inside contact, self-penetrating vertices over rest)."""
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
          f"(LBS {b[0]}, {b[1]}); measure 7: self-penetrating vertices {s[2]:+d} over rest "
          f"(LBS {b[2]:+d})")
    return figures


@pytest.mark.xfail(strict=True, reason=(
    "measured (fast): 4 inverted outside contact, 26 inside, -283 self-penetrating "
    "vertices over rest (LBS 9, 34, -324; 6, 45, -286 before skin.untangle smoothed the "
    "elbow's turned-over faces out; 6, 53, -303 before fast's volume step; 7, 28, -292 "
    "with the opt-in crease relaxation, skin.crease at 8 steps, off by default as it "
    "loses the triceps' thinning): three of the outside ones radius faces 37-42 mm from "
    "the elbow centre whose corners' weights jump from 0.6-0.8 humerus to 1.0 radius "
    "across one edge, one at 52 mm; target 0, <= 10, <= 20"))
def test_inverted_triangles_and_self_penetration_at_elbow_130(binding, posed):
    s = contact_figures(binding, *posed)["skin"]
    assert s[0] == 0 and s[1] <= 10
    assert s[2] <= 20


@pytest.mark.xfail(strict=True, reason=(
    "measured (high, relaxation to the rest Laplacians' normal part, volume, contact, "
    "new-crease relaxation, untangle, volume): 3 inverted outside contact, 9 inside, -301 "
    "self-penetrating vertices over rest (LBS 9, 34, -324; 3, 16, -302 before skin.untangle; "
    "4, 26, -281 before the contact step): the 3 are radius faces 26-34 mm from the elbow "
    "centre at the crease's apex whose corners' weights jump from 0.6-0.8 humerus to 1.0 "
    "radius across one edge, turned 43 deg already in the rest frame (arm straight, the "
    "bind's elbow bent 47 deg) and 50 deg the other way at 130 (within 60 deg of where "
    "their bones carry their bind normals, so the untangle leaves them); target 0, <= 10, "
    "<= 20 (measure 7 alone passes: the test below)"))
def test_inverted_triangles_and_self_penetration_at_elbow_130_high_quality(binding, posed):
    s = contact_figures(binding, posed[0], deform_skin(binding, posed[0],
                                                       quality="high"))["skin"]
    assert s[0] == 0 and s[1] <= 10
    assert s[2] <= 20


def test_self_penetration_at_elbow_130_high_quality(binding, posed):
    """Measure 7 alone with quality "high": at most 20 self-penetrating vertices more at
    elbow 130 than at rest (the winding number of the point 1 mm out along the normal)."""
    s = contact_figures(binding, posed[0], deform_skin(binding, posed[0],
                                                       quality="high"))["skin"]
    assert s[2] <= 20


def sharp_counts(x: np.ndarray, faces: np.ndarray) -> dict[str, int]:
    return {k: M.new_sharp_edges(x[0], x[i], faces) for k, (i, _, _) in POSES.items()}


@pytest.mark.xfail(strict=True, reason=(
    "measured (fast): 45-113 new sharp edges per pose (elbow 80, shoulder 45, knee 55, "
    "twist 113; LBS 65/38/62/96; 137/45/81/113 before skin.untangle smoothed the elbow's "
    "and knee's turned-over faces out; 37-120 before fast's volume step, which moves the "
    "crease along its own raw normals; normals smoothed over 1-4 one-ring means left 99-132; "
    "74/17/69/37 with the opt-in crease relaxation before it, skin.crease at 8 steps, off "
    "by default as it loses the triceps' thinning; 50/17/65/36 with the muscle correction "
    "relaxed too, which flattened the biceps bulge to 0.57); target <= 10"))
def test_few_new_sharp_edges(binding, posed):
    poses, out = posed
    counts = sharp_counts(out.vertices_m.astype(float), binding.faces)
    print(f"\nmeasure 8: new sharp edges {counts}")
    assert max(counts.values()) <= 10


@pytest.mark.xfail(strict=True, reason=(
    "measured (high, relaxation to the rest Laplacians' normal part, volume, contact, "
    "new-crease relaxation, untangle, volume): 11-40 new sharp edges per pose (elbow 31, "
    "shoulder 17, knee 40, twist 11; LBS 65/38/62/96; 30/17/39/11 before skin.untangle; "
    "38/14/53/11 before the contact step): most at the apex of the elbow's and the knee's "
    "crease, where the skin folds back on itself into a slit narrower than its 12-22 mm "
    "edges (a fold turning 130-180 deg needs a radius of about twice the edge to keep "
    "each edge under 30 deg; Laplacian filling of the apex, outward only, made 46-58 at "
    "the elbow), the shoulder's at slivers of the armpit (quality 0.01-0.5); "
    "target <= 10"))
def test_few_new_sharp_edges_high_quality(binding, posed):
    out = deform_skin(binding, posed[0], quality="high")
    counts = sharp_counts(out.vertices_m.astype(float), binding.faces)
    print(f"\nmeasure 8 (high): new sharp edges {counts} (LBS "
          f"{sharp_counts(out.lbs_vertices_m.astype(float), binding.faces)})")
    assert max(counts.values()) <= 10


# ---------------------------------------------------------------- 4, 5: the deformation side
@pytest.fixture(scope="module")
def unpushed(sample):
    """The template fitted to the sample's proportions without the push-out (no muscle
    anchors), and quality "high" at the test poses."""
    b = bind_skin(sample[0], push_out=False)
    poses = joint_poses(sample[0])
    return b, poses, deform_skin(b, poses, quality="high")


def test_high_quality_keeps_volume_on_the_fitted_template(unpushed):
    """The deformation side of measures 4 and 5, apart from the push-out: on the template
    fitted without it, quality "high" keeps the body within 1% of bind and every joint
    region within 10% of rest at the four test poses, where plain LBS misses both."""
    b, poses, out = unpushed
    f = b.faces
    v0 = M.mesh_volume(b.bind_vertices_m, f)
    body = M.mesh_volume(out.vertices_m.astype(float), f) / v0 - 1
    body_lbs = M.mesh_volume(out.lbs_vertices_m.astype(float), f) / v0 - 1
    skin = region_changes(b, poses, out.vertices_m.astype(float))
    lbs = region_changes(b, poses, out.lbs_vertices_m.astype(float))
    print(f"\nunpushed template, high: body {np.round(100 * body, 2)}% (LBS "
          f"{np.round(100 * body_lbs, 2)}%); regions " + ", ".join(
              f"{k} {100 * v:+.1f}% (LBS {100 * lbs[k]:+.1f}%)" for k, v in skin.items()))
    assert np.abs(body_lbs).max() > 0.01 and max(abs(v) for v in lbs.values()) > 0.10
    assert np.abs(body).max() <= 0.01
    assert all(abs(v) <= 0.10 for v in skin.values())


# ---------------------------------------------------------------- 9: bulge
def vertex_over_peak(x: np.ndarray, centre: np.ndarray, rotation: np.ndarray,
                     a: float) -> int:
    """The skin vertex over a belly's peak (``centre + a * y``, y its outward axis): the
    one nearest to that point among those beyond it along y.  (The vertex nearest to
    the y ray picked a lower-back vertex 7-10 cm away once the arm's skin lay a few mm
    off the ray.)"""
    peak = centre + rotation[:, 1] * a
    along = (x - centre) @ rotation[:, 1]
    return int(np.argmin(np.where(along > a, np.linalg.norm(x - peak, axis=1), np.inf)))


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
        v = vertex_over_peak(x0, c, r, a)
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
    v = vertex_over_peak(x0, c, r, a)
    n = poses.rotations[0, jh].T @ out.normals[0, v].astype(float)
    d = ((out.vertices_m[1, v] - poses.starts[1, jh]) @ poses.rotations[1, jh]
         - (x0[v] - poses.starts[0, jh]) @ poses.rotations[0, jh]) @ n
    assert -d >= 0.5 * (states.radius_a_m[0, k] - states.radius_a_m[1, k])


# ---------------------------------------------------------------- 2: shared takes
@pytest.mark.xfail(strict=True, reason=(
    "measured on the CACHE_VERSION 17 bind with the carried segment frames and "
    "skin.untangle: 05_02 98.10% "
    "/ 43.9 mm (the right radius, deltoid segments 0-2, ulna under the clavicle, radius "
    "and humerus skin), 07_05 99.19% / 19.0 mm, 135_06 98.09% / 34.0 mm (98.09 / 99.19 / "
    "98.11% before the untangle); before them: "
    "05_02 96.61% inside / 36.5 mm out on the CACHE_VERSION 15 bind (96.58% / "
    "36.3 mm on 14; its worst frame: the right radius and "
    "all eight right deltoid segments out under clavicle, humerus and forearm skin), "
    "07_05 99.11% / 18.1 mm (clavicle, deltoids, trapezius), 135_06 97.69% / 34.0 mm "
    "(tensor fasciae latae, deltoids, clavicle) (96.52 / 99.11 / 97.60% before the sphere "
    "wrap's ease; 96.57 / 99.11 / 97.62% on the skin bind before CACHE_VERSION 14; 93.50 "
    "/ 99.15 / 95.94% before fast's volume step); with the opt-in enclose=True (every "
    "n//40-th frame, benchmarks/measure_enclosure.py): 05_02 99.73% / 19.7 mm, 07_05 "
    "99.84% / 13.5 mm, 135_06 99.74% / 20.8 mm; target >= 99.9%, <= 2 mm"))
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
        b = bind_skin(sk)
        out = deform_skin(b, poses, states=scene.muscle_states)
        worst = 1.0
        far = 0.0
        worst_t = 0
        for t in range(out.n_frames):
            q = inner_points(scene, t)
            w = winding(out.vertices_m[t], out.faces, q)
            if float(np.mean(w >= 0.5)) < worst:
                worst_t = t
            worst = min(worst, float(np.mean(w >= 0.5)))
            if (w < 0.5).any():
                far = max(far, -depth_mm(out.vertices_m[t], out.faces, q[w < 0.5]).min())
        lines.append((amc.name, worst, far, outside_breakdown(scene, out, b, worst_t)))
    print("\nmeasure 2 on shared takes: " + "; ".join(
        f"{n} {100 * w:.2f}% inside, {f:.1f} mm out ({why})" for n, w, f, why in lines))
    assert all(w >= 0.999 and f <= 2.0 for _, w, f, _ in lines)


@pytest.mark.xfail(strict=True, reason=(
    "measured (CACHE_VERSION 19 bind: cones at most half as wide as long, folds leaving "
    "along their corners' normals too): 05 min 0.85 mm, 6 of 67024 points < 2 mm (2 at the "
    "right toes, inside overlapping toes, their faces at the 100 mm travel cap; 4 "
    "latissimus dorsi and triceps long in the armpits, where the A-pose arm's inner skin "
    "buried in the trunk passes through the latissimus's humeral end, its points 0.3-1.9 "
    "mm on one side and 2.1 mm on the other, and the trunk's side skin through the "
    "triceps long's origin: no 2 mm gap on either side to push or pull the sheet to), 07 "
    "min 2.49 mm, none, 135 min 2.50 mm, none; v17 (the carried segment frames and the "
    "cones ending at their insertions): 05 min 0.94 mm, 5 < 2 mm (the armpits), 07 and "
    "135 min 2.49 mm, none; on the v15 bind "
    "alone: 05 min 1.38 mm, 2 of 67024 points < 2 mm, both "
    "at the toes, inside overlapping toes by a toe's own wall (0.69 mm, 6, on the "
    "CACHE_VERSION 14 bind: 4 latissimus dorsi in the armpits under the A-pose arm's "
    "inner skin, pushed to the 100 mm cap or the point homed to the arm, now pulled "
    "back; 10 before the ray-crossing fold exits, min 0.07 mm); 07 min 2.49 mm, none; "
    "135 min 2.49 mm, none; target >= 2 mm"))
def test_clearance_at_bind_on_shared_subjects(asfamc_dir):
    """Measure 3 on the CMU subjects of :data:`SHARED_TAKES` (their bindings are the
    enclosure test's, cached)."""
    from musclemotion.skin.fit import inner_parts
    pairs = _shared_takes(asfamc_dir, limit=3)
    if not pairs:
        pytest.skip("no ASF/AMC pair found in the shared data")
    lines = []
    for asf, _ in pairs:
        sk = read_asf(asf)
        b = bind_skin(sk)
        d = depth_mm(b.bind_vertices_m, b.faces, inner_parts(sk, b.bind_poses).points)
        lines.append((asf.name, float(d.min()), int(np.count_nonzero(d < 2.0))))
    print("\nmeasure 3 on shared subjects: " + "; ".join(
        f"{n} min {m:.2f} mm, {k} < 2 mm" for n, m, k in lines))
    assert all(m >= 2.0 for _, m, _ in lines)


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
