"""The shipped sample (skeleton.asf + motion.amc) and the arm-angle helper arm_motion.

Expected values come from closed forms (unit vectors of the anatomical rotations written
out by hand below), from forward kinematics of the result, and from the shipped files.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from musclemotion.errors import MusclemotionError
from musclemotion.kinematics import forward_kinematics
from musclemotion.sample import ArmAngles, arm_motion, sample_paths
from musclemotion.sample.generate import (
    DURATION_S,
    FPS,
    generate,
    sample_motion,
    sample_skeleton,
)
from musclemotion.skeleton import scale_to_metres

try:
    from musclemotion.acclaim import read_asf
except ImportError:  # pragma: no cover - the reader lands separately
    read_asf = None
try:
    from musclemotion.acclaim.amc import read_amc
except ImportError:  # pragma: no cover
    read_amc = None

CMU_BONES = (
    "lhipjoint lfemur ltibia lfoot ltoes rhipjoint rfemur rtibia rfoot rtoes lowerback "
    "upperback thorax lowerneck upperneck head lclavicle lhumerus lradius lwrist lhand "
    "lfingers lthumb rclavicle rhumerus rradius rwrist rhand rfingers rthumb").split()
MIRROR = np.array([-1.0, 1.0, 1.0])


def need_reader(amc: bool = False) -> None:
    if read_asf is None or (amc and read_amc is None):
        pytest.skip("musclemotion.acclaim.read_asf/read_amc not available yet")


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    c = np.sum(unit(a) * unit(b), axis=-1)
    return np.rad2deg(np.arccos(np.clip(c, -1.0, 1.0)))


def arm_vectors(skeleton, motion) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """side -> (humerus vector, forearm vector = the radius bone), [F, 3] m."""
    p = forward_kinematics(skeleton, motion, units="m")
    out = {}
    for s in "lr":
        h, r = p.index(f"{s}humerus"), p.index(f"{s}radius")
        out[s] = (p.ends[:, h] - p.starts[:, h], p.ends[:, r] - p.starts[:, r])
    return out


# ---------------------------------------------------------------- the shipped files


def test_shipped_files_equal_a_fresh_generation(tmp_path: Path) -> None:
    asf, amc = generate(tmp_path)
    shipped_asf, shipped_amc = sample_paths()
    assert shipped_asf.read_bytes() == asf.read_bytes(), \
        "skeleton.asf is stale: run python -m musclemotion.sample.generate"
    assert shipped_amc.read_bytes() == amc.read_bytes(), \
        "motion.amc is stale: run python -m musclemotion.sample.generate"


def test_sample_is_small_and_cmu_named() -> None:
    asf, amc = sample_paths()
    assert amc.stat().st_size < 1_000_000
    sk = sample_skeleton()
    assert sorted(sk.bone_names) == sorted(CMU_BONES)
    assert len(sk.joint_names) == 31
    assert sk.units.length == 0.45


def test_shipped_skeleton_reads_back_as_designed() -> None:
    need_reader()
    asf, _ = sample_paths()
    got, want = read_asf(asf), sample_skeleton()
    assert got.bone_names == want.bone_names
    np.testing.assert_array_equal(got.parents, want.parents)
    for g, w in zip(got.bones, want.bones, strict=True):
        assert g.dof == w.dof, g.name
        np.testing.assert_allclose(g.direction, w.direction, atol=1e-12, err_msg=g.name)
        np.testing.assert_allclose(g.length, w.length, rtol=1e-12, err_msg=g.name)
        np.testing.assert_allclose(g.axis, w.axis, atol=1e-12, err_msg=g.name)
        np.testing.assert_allclose(g.limits, w.limits, atol=1e-12, err_msg=g.name)


def test_shipped_motion_reads_back_as_generated() -> None:
    need_reader(amc=True)
    asf, amc = sample_paths()
    sk = read_asf(asf)
    motion = read_amc(amc, sk)
    want = sample_motion(sample_skeleton())
    assert motion.n_frames == int(DURATION_S * FPS) == want.n_frames
    a = forward_kinematics(sk, motion, units="m").ends
    b = forward_kinematics(sample_skeleton(), want, units="m").ends
    np.testing.assert_allclose(a, b, atol=1e-9)


def test_dofs_match_a_real_cmu_skeleton(asfamc_dir: Path) -> None:
    need_reader()
    cmu = read_asf(asfamc_dir / "cmu-via-fairmotion" / "01.asf")
    ours = sample_skeleton()
    assert sorted(cmu.bone_names) == sorted(ours.bone_names)
    for b in cmu.bones:
        assert ours.bone(b.name).dof == b.dof, b.name
        assert ours.parents[ours.index(b.name)] == (
            -1 if cmu.parents[cmu.index(b.name)] < 0
            else ours.index(cmu.bones[cmu.parents[cmu.index(b.name)]].name)), b.name


def test_sample_body_is_a_plausible_adult() -> None:
    sk = sample_skeleton()
    k, rule = scale_to_metres(sk)
    assert "0.45" in rule
    np.testing.assert_allclose(sk.bone("lhumerus").length * k, 0.29, atol=1e-4)
    forearm = (sk.bone("lradius").length + sk.bone("lwrist").length) * k
    np.testing.assert_allclose(forearm, 0.26, atol=1e-4)
    motion = sample_motion(sk)
    p = forward_kinematics(sk, motion.select(slice(0, 1)), units="m")
    ends = p.ends[0]
    height = ends[p.index("head"), 1] - ends[:, 1].min()
    assert 1.5 < height < 1.8                     # head joint below the crown of 1.75 m
    # T-pose like CMU: left arm along +x, right along -x, legs down, spine up
    for s, sign in (("l", 1.0), ("r", -1.0)):
        np.testing.assert_allclose(sk.bone(f"{s}humerus").direction, [sign, 0, 0], atol=1e-9)
        assert sk.bone(f"{s}femur").direction[1] < -0.99
    assert sk.bone("lowerback").direction[1] > 0.99


def test_sample_motion_content() -> None:
    """Curls to ~130 deg, abduction and flexion to ~120 deg, both arms not in sync, walking
    forward with the feet on the floor -- measured on the posed skeleton."""
    sk = sample_skeleton()
    motion = sample_motion(sk)
    assert motion.fps == 120.0
    np.testing.assert_allclose(motion.duration_s, 8.0)
    v = arm_vectors(sk, motion)
    down = np.array([0.0, -1.0, 0.0])
    for s in "lr":
        hum, fore = v[s]
        elbow = angle_deg(hum, fore)
        assert 125 < elbow.max() < 135, s
        elevation = angle_deg(hum, down)
        assert elevation.max() > 115, s
        assert elevation[0] == pytest.approx(90.0, abs=1e-6)   # starts in the T-pose
        assert elevation.min() < 1.0                             # hangs at some point
        # elevated forward (flexion) at some time, sideways (abduction) at another
        d = unit(hum)
        assert d[:, 2].max() > 0.85 and abs(d[:, 0]).max() > 0.85
    el_r = angle_deg(*v["r"])
    el_l = angle_deg(*v["l"])
    assert np.abs(el_r - el_l).max() > 30              # not always in sync
    p = forward_kinematics(sk, motion, units="m")
    root = p.positions[:, 0]
    assert root[-1, 2] - root[0, 2] > 1.0              # walks forward more than a metre
    feet = [p.index(b) for b in ("lfoot", "ltoes", "rfoot", "rtoes")]
    np.testing.assert_allclose(p.ends[:, feet, 1].min(axis=1), 0.0, atol=1e-3)
    knee = angle_deg(p.ends[:, p.index("lfemur")] - p.starts[:, p.index("lfemur")],
                     p.ends[:, p.index("ltibia")] - p.starts[:, p.index("ltibia")])
    assert knee.max() > 40
    # continuous: no joint moves more than 5 cm between frames (6 m/s at 120 fps), no
    # channel jumps (e.g. an Euler angle wrapping by 360 deg) more than 5 deg
    assert np.linalg.norm(np.diff(p.ends, axis=0), axis=-1).max() < 0.05
    rot = [i for i, (b, d) in enumerate(motion.channels) if d.startswith("r")]
    assert np.abs(np.diff(motion.values[:, rot], axis=0)).max() < 5.0


# ---------------------------------------------------------------- arm_motion


def shared_skeletons(asfamc_dir: Path) -> list:
    need_reader()
    out = []
    for f in sorted(asfamc_dir.rglob("*.asf")):
        sk = read_asf(f)
        if all(n in sk.bone_names for n in ("lhumerus", "lradius", "rhumerus", "rradius")):
            out.append(sk)
    assert out, "no CMU-style skeleton in the shared data"
    return out


def closed_form_humerus(side: str, abd: np.ndarray, flex: np.ndarray) -> np.ndarray:
    """Unit humerus direction: hanging -y, abducted about +-z, then flexed about -x."""
    s = 1.0 if side == "l" else -1.0
    a, b = np.deg2rad(abd), np.deg2rad(flex)
    return np.stack([s * np.sin(a), -np.cos(a) * np.cos(b), np.cos(a) * np.sin(b)], axis=-1)


def rest_elbow_bend_deg(sk, side: str) -> float:
    """Angle between the rest directions of humerus and radius (real files bend the elbow
    a little in the rest pose: up to 1.1 deg in HDM05's HDM_mm.asf; ours is straight)."""
    return float(angle_deg(sk.bone(f"{side}humerus").direction,
                           sk.bone(f"{side}radius").direction))


def check_arm_helper(sk) -> None:
    """The forearm may be off its ideal direction by the skeleton's own rest elbow bend."""
    tol = max(rest_elbow_bend_deg(sk, "l"), rest_elbow_bend_deg(sk, "r")) + 1e-6
    name = sk.source or sk.name
    n = 7
    abd = np.array([0, 90, 0, 0, 0, 45, 30])
    flex = np.array([0, 0, 90, 0, 0, 90, 60])
    elbow = np.array([0, 0, 0, 90, 130, 60, 150])
    rot = np.array([0, 0, 0, 0, 0, 0, 40])
    angles = ArmAngles(abd, flex, elbow, rot)
    motion = arm_motion(sk, right=angles, left=angles)
    assert motion.n_frames == n
    v = arm_vectors(sk, motion)
    for s, lateral in (("l", 1.0), ("r", -1.0)):
        hum, fore = v[s]
        # hanging = straight down; abduction 90 = lateral; flexion 90 = forward
        assert angle_deg(hum[0], [0, -1, 0]) < 1e-6, name
        assert angle_deg(fore[0], [0, -1, 0]) < tol, name
        assert angle_deg(hum[1], [lateral, 0, 0]) < 1e-6, name
        assert angle_deg(hum[2], [0, 0, 1]) < 1e-6, name
        # elbow 90 with the arm hanging: forearm forward, perpendicular to the humerus
        assert angle_deg(fore[3], [0, 0, 1]) < tol, name
        # elbow 130: forward and up
        assert angle_deg(fore[4], [0, np.sin(np.deg2rad(40)), np.cos(np.deg2rad(40))]) < tol
        # every frame: the humerus on the closed form, the elbow angle as asked
        np.testing.assert_allclose(unit(hum), closed_form_humerus(s, abd, flex), atol=1e-9,
                                   err_msg=name)
        np.testing.assert_allclose(angle_deg(hum, fore), elbow, atol=tol, err_msg=name)
    # left mirrors right (directions: CMU subjects' two arms differ in length)
    np.testing.assert_allclose(unit(v["l"][0]), unit(v["r"][0]) * MIRROR, atol=1e-9,
                               err_msg=name)
    np.testing.assert_allclose(unit(v["l"][1]), unit(v["r"][1]) * MIRROR,
                               atol=np.deg2rad(2 * tol), err_msg=name)
    # elbow flexion is the radius's rx, positive, as CMU's limits (-10 170) expect
    for s in "lr":
        rx = motion.bone_values(f"{s}radius")[:, sk.bone(f"{s}radius").dof.index("rx")]
        if sk.units.angle.startswith("rad"):
            rx = np.rad2deg(rx)
        np.testing.assert_allclose(rx, elbow, atol=1e-6, err_msg=name)


def test_arm_helper_on_the_sample_skeleton() -> None:
    sk = sample_skeleton()
    assert rest_elbow_bend_deg(sk, "l") < 1e-9
    check_arm_helper(sk)


def test_arm_helper_on_shared_cmu_skeletons(asfamc_dir: Path) -> None:
    for sk in shared_skeletons(asfamc_dir):
        check_arm_helper(sk)


def test_humeral_rotation_is_internal_positive() -> None:
    """Arm hanging, elbow at 90 deg: internal rotation swings the hand towards the belly
    (medial), closed form (-s sin g, 0, cos g) for s = +1 left, -1 right."""
    sk = sample_skeleton()
    g = np.array([0.0, 30.0, 60.0, -45.0])
    a = ArmAngles(0.0, 0.0, 90.0, g)
    v = arm_vectors(sk, arm_motion(sk, right=a, left=a))
    for s, sign in (("l", 1.0), ("r", -1.0)):
        want = np.stack([-sign * np.sin(np.deg2rad(g)), 0 * g, np.cos(np.deg2rad(g))], -1)
        np.testing.assert_allclose(unit(v[s][1]), want, atol=1e-9)
        np.testing.assert_allclose(unit(v[s][0]), [[0, -1, 0]] * 4, atol=1e-9)


def test_arm_helper_inputs() -> None:
    sk = sample_skeleton()
    m = arm_motion(sk, fps=60.0, right=ArmAngles(elbow_flexion_deg=np.linspace(0, 90, 5)),
                   root_translation=np.tile([1.0, 2.0, 3.0], (5, 1)))
    assert m.n_frames == 5 and m.fps == 60.0
    np.testing.assert_array_equal(m.frame_numbers, np.arange(1, 6))
    p = forward_kinematics(sk, m)
    np.testing.assert_allclose(p.positions[:, 0], np.tile([1.0, 2.0, 3.0], (5, 1)))
    # every other channel zero: the left arm hangs, the spine stands as at rest
    rest = forward_kinematics(sk, dataclasses.replace(m, values=np.zeros_like(m.values)))
    j = p.index("head")
    np.testing.assert_allclose(p.ends[:, j] - p.positions[:, 0], rest.ends[:, j], atol=1e-12)
    with pytest.raises(ValueError):
        arm_motion(sk, right=ArmAngles(np.zeros(3)), left=ArmAngles(np.zeros(4)))
    no_arm = dataclasses.replace(
        sk, bones=tuple(dataclasses.replace(b, name="x" + b.name) for b in sk.bones))
    with pytest.raises(MusclemotionError):
        arm_motion(no_arm)


def test_arm_motion_writes_and_reads_back_as_amc(tmp_path: Path) -> None:
    need_reader(amc=True)
    from musclemotion.acclaim import write_amc

    sk = sample_skeleton()
    m = arm_motion(sk, right=ArmAngles(30.0, np.linspace(0, 90, 4), 45.0))
    out = tmp_path / "arm.amc"
    write_amc(m, sk, out)
    back = read_amc(out, sk)
    assert back.channels == m.channels
    np.testing.assert_array_equal(back.values, m.values)
