"""The viewer's model (numpy only): instance transforms against the parts they come from,
quaternions against scipy, curves against per-row sums, cameras and projection against
closed forms.  The server and the command line: test_view_server.py."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from musclemotion.view.model import (
    CAMERA_PRESETS,
    STRAIN_FULL_SCALE,
    arm_of,
    body_frame,
    camera_preset,
    curves_from_scene,
    group_parts,
    matrices_to_wxyz,
    muscle_curves,
    plot_indices,
    project_points,
    value_colours,
)
from musclemotion.view.synthetic import synthetic_scene


def _quat_matrix(wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices from (w, x, y, z) by scipy (scalar-last input)."""
    return Rotation.from_quat(np.roll(wxyz.reshape(-1, 4), -1, axis=-1)).as_matrix()


# ------------------------------------------------------------------ model (numpy only)

def test_quaternions_match_scipy_including_half_turns():
    rng = np.random.default_rng(1)
    r = Rotation.random(500, random_state=rng)
    half = Rotation.from_rotvec(np.pi * np.eye(3))          # exactly 180 degrees
    near = Rotation.from_rotvec((np.pi - 1e-7) * np.array([[0.6, 0.0, 0.8]]))
    mats = np.concatenate([r.as_matrix(), half.as_matrix(), near.as_matrix(),
                           np.eye(3)[None]])
    q = matrices_to_wxyz(mats)
    ref = np.roll(Rotation.from_matrix(mats).as_quat(), 1, axis=-1)   # to (w, x, y, z)
    # q and -q are the same rotation: compare up to sign
    sign = np.where(np.sum(q * ref, axis=-1) < 0, -1.0, 1.0)[:, None]
    np.testing.assert_allclose(q, ref * sign, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    assert np.all(q[:, 0] >= 0)


def test_instances_reproduce_every_part_world_vertices():
    scene, _ = synthetic_scene(n_frames=20)
    groups = group_parts(scene)
    assert sum(len(g.parts) for g in groups) == len(scene.parts)
    for g in groups:
        assert len({id(p.mesh) for p in g.parts}) == 1
        assert {(p.layer, arm_of(p)) for p in g.parts} == {(g.layer, g.side)}
        for frame in (0, 7, 19):
            rot = _quat_matrix(g.wxyzs[frame].astype(float))
            for i, part in enumerate(g.parts):
                v = part.mesh.vertices * g.scales[frame, i]
                world = v @ rot[i].T + g.positions[frame, i]
                np.testing.assert_allclose(world, part.world_vertices(frame), atol=2e-5)


def test_arm_toggles_cover_arms_not_legs():
    from musclemotion.geometry.primitives import unit_cylinder

    scene, _ = synthetic_scene(n_frames=3)
    names = {p.name: arm_of(p) for p in scene.parts}
    assert names["stick/lhumerus"] == "left" and names["bone/rradius"] == "right"
    assert names["muscle/left/biceps_long/0"] == "left" and names["stick/thorax"] == ""
    base = scene.parts[0]
    for name, joint, side, want in (("stick/lfemur", "lfemur", "left", ""),
                                    ("stick/rhand", "rhand", "right", "right"),
                                    ("stick/lclavicle", "lclavicle", "left", "left"),
                                    ("bone/right/scapula", "", "right", "right"),
                                    ("stick/lowerback", "lowerback", "", "")):
        from dataclasses import replace
        p = replace(base, name=name, joint=joint, side=side, mesh=unit_cylinder())
        assert arm_of(p) == want, name


def test_rigid_groups_send_no_scales():
    scene, _ = synthetic_scene(n_frames=20)
    for g in group_parts(scene):
        # judged on what is sent (float32): float64 noise in a stick's length is no change
        changing = any(np.ptp(p.scale.astype(np.float32), axis=0).max() > 0 for p in g.parts)
        assert g.animated_scale == changing
    # the bellies change shape (volume kept), the bones do not
    kinds = {g.layer: g.animated_scale for g in group_parts(scene)}
    assert kinds["muscles"] is True and kinds["bones"] is False


def test_muscle_curves_average_the_segments_of_each_muscle():
    rng = np.random.default_rng(2)
    keys = (("left", "deltoid", 0), ("left", "deltoid", 1), ("left", "deltoid", 2),
            ("right", "biceps_long", 0))
    f, k = 11, len(keys)
    states = SimpleNamespace(keys=keys, length_m=rng.random((f, k)),
                             strain=rng.random((f, k)), activation=rng.random((f, k)))
    curves = muscle_curves(states)
    assert list(curves) == [("left", "deltoid"), ("right", "biceps_long")]
    d = curves[("left", "deltoid")]
    assert d.segments == 3 and d.label == "left deltoid"
    for t in range(f):
        assert d.length_m[t] == pytest.approx(sum(states.length_m[t, :3]) / 3)
        assert d.strain[t] == pytest.approx(sum(states.strain[t, :3]) / 3)
        assert d.activation[t] == pytest.approx(sum(states.activation[t, :3]) / 3)
    np.testing.assert_array_equal(curves[("right", "biceps_long")].length_m,
                                  states.length_m[:, 3])


def test_curves_from_scene_use_part_values_and_have_no_length():
    scene, curves = synthetic_scene(n_frames=15)
    from_parts = curves_from_scene(scene)
    assert set(from_parts) == set(curves)
    for key, c in from_parts.items():
        np.testing.assert_allclose(c.strain, curves[key].strain)
        np.testing.assert_allclose(c.activation, curves[key].activation)
        assert np.isnan(c.length_m).all()


def test_value_colours_activation_and_strain_maps():
    a = value_colours(np.linspace(0.0, 1.0, 11), "activation").astype(int)
    # pale to deep red: every channel falls, green and blue most, red stays on top
    assert np.all(np.diff(a, axis=0) <= 0) and np.all(a[:, 0] > a[:, 1])
    assert a[0].min() > 180 and a[-1, 1] < 30
    np.testing.assert_array_equal(value_colours(np.array([-1.0, 2.0]), "activation"),
                                  a[[0, -1]])                       # clipped to 0..1
    k = STRAIN_FULL_SCALE
    st = value_colours(np.array([-2 * k, -k, -k / 2, 0.0, k / 2, k, 2 * k]), "strain")
    st = st.astype(int)
    assert np.all(st[:3, 2] > st[:3, 0])      # shortened: blue over red
    assert np.all(st[4:, 0] > st[4:, 2])      # stretched: red over blue
    assert abs(st[3, 0] - st[3, 2]) < 20 and st[3].min() > 200   # rest length: near white
    np.testing.assert_array_equal(st[0], st[1])   # saturates at full scale
    np.testing.assert_array_equal(st[5], st[6])
    # half way is half way between rest and full colour
    np.testing.assert_allclose(st[2], (st[1] + st[3]) / 2, atol=1)
    np.testing.assert_allclose(st[4], (st[5] + st[3]) / 2, atol=1)
    grey = value_colours(np.array([np.nan]), "strain")[0]
    assert grey[0] == grey[1] == grey[2]
    with pytest.raises(ValueError):
        value_colours(np.zeros(2), "speed")


def test_plot_indices_cover_the_take():
    np.testing.assert_array_equal(plot_indices(50, 600), np.arange(50))
    idx = plot_indices(10_000, 600)
    assert idx[0] == 0 and idx[-1] == 9_999 and len(idx) == 600
    assert np.all(np.diff(idx) > 0) and np.diff(idx).max() <= 17


def test_camera_presets_look_at_the_body_from_the_right_places():
    scene, _ = synthetic_scene(n_frames=10)
    centre, forward, left, height = body_frame(scene, 0)
    # the synthetic body's left arm is at +x, so it faces +z (forward = left x up)
    np.testing.assert_allclose(left, [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(forward, [0, 0, 1], atol=1e-12)
    assert height == pytest.approx(max(np.ptp(scene.joint_positions[..., 1]), 0.5))
    for preset in CAMERA_PRESETS:
        pos, look = camera_preset(scene, 0, preset)
        assert np.linalg.norm(pos - look) > 0.3
    pos, look = camera_preset(scene, 0, "front")
    assert (pos - centre) @ forward > 0.5 and abs((pos - centre) @ left) < 1e-9
    pos, look = camera_preset(scene, 0, "side")
    assert (pos - centre) @ left < -0.5  # from the body's right
    for side, sign in (("left", 1), ("right", -1)):
        pos, look = camera_preset(scene, 0, f"{side} arm")
        elbow = scene.joint_positions[0, scene.joint_names.index(f"{side[0]}humerus")]
        np.testing.assert_allclose(look, elbow)
        assert sign * (pos - elbow) @ left > 0 and (pos - elbow) @ forward > 0
    with pytest.raises(ValueError):
        camera_preset(scene, 0, "top")


def test_projection_is_a_pinhole_in_opencv_convention():
    # camera at (0, 1, 3) looking along world -z, up +y: in OpenCV terms camera x = world x,
    # camera y (down) = world -y, camera z (forward) = world -z: 180 degrees about x
    pos = np.array([0.0, 1.0, 3.0])
    wxyz = np.array([0.0, 1.0, 0.0, 0.0])
    fov, aspect = np.deg2rad(60.0), 16 / 9
    pts = np.array([[0.0, 1.0, 0.0], [0.5, 1.0, 0.0], [0.0, 1.5, 1.0], [0.0, 1.0, 4.0]])
    uv = project_points(pts, pos, wxyz, fov, aspect)
    f = 0.5 / np.tan(fov / 2)
    np.testing.assert_allclose(uv[0], [0.5, 0.5])
    np.testing.assert_allclose(uv[1], [0.5 + f * 0.5 / 3 / aspect, 0.5])   # right
    np.testing.assert_allclose(uv[2], [0.5, 0.5 - f * 0.5 / 2])            # up = smaller v
    assert np.isnan(uv[3]).all()                                            # behind


def _real_scene(asfamc_dir, amc: str, asf: str, frames: slice):
    from musclemotion.acclaim import read_amc, read_asf
    from musclemotion.geometry.build import build_scene

    skeleton = read_asf(asfamc_dir / asf)
    motion = read_amc(asfamc_dir / amc, skeleton).select(frames)
    return skeleton, motion, build_scene(skeleton, motion)


@pytest.mark.shared
def test_instances_reproduce_a_real_take(asfamc_dir):
    """CMU 01_01 (jumps, root moving) through the real pipeline: every instance transform
    gives its part's world vertices, wherever the part's rotation is a rotation."""
    _, _, scene = _real_scene(asfamc_dir, "cmu-via-fairmotion/01_01.amc",
                              "cmu-via-fairmotion/01.asf", slice(0, 2751, 50))
    groups = group_parts(scene)
    assert {g.layer for g in groups} >= {"skeleton", "muscles", "tendons"}
    checked = 0
    for g in groups:
        for frame in (0, scene.n_frames // 2, scene.n_frames - 1):
            rot = _quat_matrix(g.wxyzs[frame].astype(float))
            for i, part in enumerate(g.parts):
                r = part.rotation[frame]
                if abs(np.linalg.det(r) - 1.0) > 1e-6:  # (a zero-length tendon piece)
                    continue
                world = part.mesh.vertices * g.scales[frame, i] @ rot[i].T \
                    + g.positions[frame, i]
                np.testing.assert_allclose(world, part.world_vertices(frame), atol=5e-5)
                checked += 1
    assert checked > 0.75 * 3 * len(scene.parts)


@pytest.mark.shared
def test_real_take_cameras_face_the_subject(asfamc_dir):
    """The front preset looks at the subject's front: the left hip projects to the right
    half of the picture (a subject facing the camera), the right hip to the left, at
    every sampled frame of a walk."""
    _, _, scene = _real_scene(asfamc_dir, "cmu-via-Visdoom-mocapPlayer/07_01-walk.amc",
                              "cmu-via-Visdoom-mocapPlayer/07-walk.asf", slice(0, None, 40))
    lf, rf = scene.joint_names.index("lfemur"), scene.joint_names.index("rfemur")
    for frame in range(scene.n_frames):
        pos, look = camera_preset(scene, frame, "front")
        # an OpenCV camera at pos looking at look with world +y up
        z = (look - pos) / np.linalg.norm(look - pos)
        x = np.cross(z, [0.0, 1.0, 0.0])  # right = forward x up
        x /= np.linalg.norm(x)
        y = np.cross(z, x)  # down
        wxyz = matrices_to_wxyz(np.column_stack([x, y, z]))
        pts = scene.joint_starts[frame, [lf, rf]]
        uv = project_points(pts, pos, wxyz, np.deg2rad(45), 16 / 9)
        assert uv[0, 0] > 0.5 > uv[1, 0], frame


def _leg_tagged(scene, muscle="triceps_long"):
    """The synthetic scene with ``muscle``'s parts moved to the legs region."""
    from dataclasses import replace
    parts = tuple(replace(p, region="legs") if p.muscle == muscle else
                  replace(p, region="arms") if p.muscle else p for p in scene.parts)
    return replace(scene, parts=parts)


def test_groups_split_by_region_and_arm_toggles_spare_the_legs():
    scene = _leg_tagged(synthetic_scene(n_frames=4)[0])
    groups = group_parts(scene)
    for g in groups:
        assert len({p.region for p in g.parts}) == 1 and g.region == g.parts[0].region
    legs = [g for g in groups if g.region == "legs"]
    assert legs and {p.muscle for g in legs for p in g.parts} == {"triceps_long"}
    # leg muscles belong to no arm: the arm toggles do not hide them
    assert all(g.side == "" for g in legs)
    assert any(g.side == "left" and g.region == "arms" for g in groups)
    # every part is in exactly one group
    assert sorted(p.name for g in groups for p in g.parts) == sorted(p.name for p in scene.parts)


def test_leg_camera_presets_look_at_the_knees():
    from musclemotion.acclaim import read_amc, read_asf
    from musclemotion.geometry.build import build_scene
    from musclemotion.sample import sample_paths

    asf, amc = sample_paths()
    sk = read_asf(asf)
    scene = build_scene(sk, read_amc(amc, sk), layers=("skeleton",), frames=slice(0, 3))
    centre, forward, left, height = body_frame(scene, 0)
    for side, sign in (("left", 1), ("right", -1)):
        pos, look = camera_preset(scene, 0, f"{side} leg")
        knee = scene.joint_positions[0, scene.joint_names.index(f"{side[0]}femur")]
        np.testing.assert_allclose(look, knee)
        assert sign * (pos - knee) @ left > 0 and (pos - knee) @ forward > 0
    pos, look = camera_preset(scene, 0, "legs")
    knees = scene.joint_positions[0, [scene.joint_names.index(n) for n in ("lfemur", "rfemur")]]
    np.testing.assert_allclose(look, knees.mean(axis=0))
    assert (pos - look) @ forward > 0.5 * height
    # without named leg joints: a point below the body's centre, still in front
    from dataclasses import replace
    bare = replace(scene, joint_names=tuple(n.replace("femur", "thigh")
                                            for n in scene.joint_names))
    pos, look = camera_preset(bare, 0, "legs")
    assert look[1] < centre[1] and (pos - look) @ forward > 0.5 * height
