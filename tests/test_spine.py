"""The smooth spine: a slow per-frame reference (scipy slerp + numerical integration), the
thorax kept as the mocap gives it, no kinks, continuity."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from musclemotion.anatomy import spine_frames
from musclemotion.anatomy.spine import NECK_BONES, SPINE_BONES, spine_heights
from musclemotion.errors import MusclemotionError
from musclemotion.kinematics import forward_kinematics, rest_pose

pytestmark = pytest.mark.shared


@pytest.fixture(scope="module")
def trial(asfamc_dir):
    acclaim = pytest.importorskip("musclemotion.acclaim")
    sk = acclaim.read_asf(asfamc_dir / "cmu-via-cyrochak-CSCI-4611/05.asf")
    mo = acclaim.read_amc(asfamc_dir / "cmu-via-cyrochak-CSCI-4611/05_02.amc", sk)
    return sk, mo, forward_kinematics(sk, mo, units="m")


def _reference(sk, poses, f, n_vert, bones=SPINE_BONES, n_fine=1500):
    """One frame, plain loops: slerp each segment's relative rotation, midpoint-rule
    integration of the rotated rest tangent, linear spread of the end error."""
    idx = [poses.index(b) for b in bones]
    base = poses.parents[idx[0]]
    lengths = np.array([sk.bone(b).length for b in bones]) * poses.scale_used
    bounds = np.concatenate([[0], np.cumsum(lengths)]) / lengths.sum()
    chain = [base, *idx]
    rel = [Rotation.from_matrix(poses.rotations[f, chain[k]].T @ poses.rotations[f, chain[k + 1]])
           for k in range(len(idx))]

    slerps = [Slerp([0.0, 1.0], Rotation.concatenate([Rotation.identity(), q])) for q in rel]

    def rot(u):
        r = Rotation.from_matrix(poses.rotations[f, base])
        for k in range(len(idx)):
            frac = min(max((u - bounds[k]) / (bounds[k + 1] - bounds[k]), 0.0), 1.0)
            r = r * slerps[k]([frac])[0]
        return r.as_matrix()

    def seg(u):
        for k in range(len(idx)):
            if u <= bounds[k + 1]:
                return k
        return len(idx) - 1

    us = np.linspace(0, 1, n_fine + 1)
    p = [poses.starts[f, idx[0]].copy()]
    for a, b in zip(us[:-1], us[1:], strict=True):
        m = 0.5 * (a + b)
        k = seg(m)
        t = np.asarray(sk.bone(bones[k]).direction) * lengths.sum()
        p.append(p[-1] + rot(m) @ t * (b - a))
    p = np.array(p)
    p += us[:, None] * (poses.ends[f, idx[-1]] - p[-1])
    uv = spine_heights(n_vert)
    pos = np.array([[np.interp(u, us, p[:, c]) for c in range(3)] for u in uv])
    rots = np.array([rot(u) for u in uv])
    return pos, rots


def test_matches_slow_reference(trial):
    sk, mo, poses = trial
    o, r = spine_frames(sk, poses, n_vertebrae=12)
    for f in (0, poses.n_frames // 2, poses.n_frames - 1):
        pos, rots = _reference(sk, poses, f, 12)
        np.testing.assert_allclose(r[f], rots, atol=1e-9)
        np.testing.assert_allclose(o[f], pos, atol=2e-5)


def test_top_is_the_mocap_thorax(trial):
    sk, mo, poses = trial
    o, r = spine_frames(sk, poses)
    j = poses.index("thorax")
    np.testing.assert_allclose(r[:, -1], poses.rotations[:, j], atol=1e-12)
    np.testing.assert_allclose(o[:, -1], poses.ends[:, j], atol=1e-12)
    # orthonormal frames everywhere
    np.testing.assert_allclose(np.swapaxes(r, -1, -2) @ r,
                               np.broadcast_to(np.eye(3), r.shape), atol=1e-9)


def test_no_kinks_and_continuous(trial):
    sk, mo, poses = trial
    n = 17
    o, r = spine_frames(sk, poses, n_vertebrae=n)
    step = np.swapaxes(r[:, :-1], -1, -2) @ r[:, 1:]
    ang = np.arccos(np.clip((np.trace(step, axis1=-2, axis2=-1) - 1) / 2, -1, 1))  # [F, V-1]
    # the mocap's own kinks: the rotation at each spine joint
    joints = [poses.index(b) for b in SPINE_BONES]
    chain = [poses.parents[joints[0]], *joints]
    kinks = np.stack([np.arccos(np.clip((np.trace(np.swapaxes(poses.rotations[:, a], -1, -2)
                                                  @ poses.rotations[:, b], axis1=-2,
                                                  axis2=-1) - 1) / 2, -1, 1))
                      for a, b in zip(chain[:-1], chain[1:], strict=True)], axis=1)
    total = kinks.sum(axis=1)
    moving = total > np.radians(5)
    assert moving.sum() > 10
    # each step between neighbours is a small share of the bend (no kink)
    assert np.all(ang[moving].max(axis=1) <= 0.2 * total[moving] + 1e-9)
    # the biggest CMU kink is spread: our largest step is well below it
    assert np.all(ang[moving].max(axis=1) < 0.5 * kinks[moving].max(axis=1))
    # positions continuous along the spine: spacing stays near the rest spacing
    lengths = sum(sk.bone(b).length for b in SPINE_BONES) * poses.scale_used
    gaps = np.linalg.norm(np.diff(o[:, :-1], axis=1), axis=-1)
    np.testing.assert_allclose(gaps, lengths / n, rtol=0.15)
    # and over time: no jump larger than the mocap joints make
    jump = np.linalg.norm(np.diff(o, axis=0), axis=-1).max()
    mocap = np.linalg.norm(np.diff(poses.ends[:, chain], axis=0), axis=-1).max()
    assert jump <= 1.05 * mocap + 1e-9


def test_rest_pose_is_the_straight_chain(trial):
    sk, _, _ = trial
    rest = rest_pose(sk, units="m")
    o, r = spine_frames(sk, rest, n_vertebrae=9)
    np.testing.assert_allclose(r[0], np.broadcast_to(np.eye(3), (9, 3, 3)), atol=1e-12)
    j = [rest.index(b) for b in SPINE_BONES]
    pts = np.concatenate([rest.starts[0, j[:1]], rest.ends[0, j]])
    cum = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    u = spine_heights(9) * cum[-1]
    want = np.stack([np.interp(u, cum, pts[:, c]) for c in range(3)], -1)
    np.testing.assert_allclose(o[0], want, atol=1e-12)


def test_neck_chain_and_errors(trial):
    sk, mo, poses = trial
    o, r = spine_frames(sk, poses, n_vertebrae=7, bones=NECK_BONES)
    j = poses.index("upperneck")
    np.testing.assert_allclose(r[:, -1], poses.rotations[:, j], atol=1e-12)
    with pytest.raises(MusclemotionError, match="not a parent-child chain"):
        spine_frames(sk, poses, bones=("lowerback", "thorax"))
    with pytest.raises(MusclemotionError, match="no bone"):
        spine_frames(sk, poses, bones=("lowerback", "tail"))
