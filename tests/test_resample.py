"""Resampling poses at arbitrary times: slerp of rotations, linear positions, clamping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from musclemotion.errors import MusclemotionError
from musclemotion.kinematics import Poses, forward_kinematics, resample
from test_kinematics import random_motion, random_skeleton


def rodrigues(axis, angle):
    """Rotation about a unit axis (closed form), independent of the code under test."""
    x, y, z = axis
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def _unit(v):
    return v / np.linalg.norm(v)


def two_frame_poses(rng, n_joints=4, fps=10.0):
    """Frame 1 = frame 0 rotated by a known angle about a known axis, per joint."""
    r0 = np.stack([rodrigues(_unit(rng.normal(size=3)), rng.uniform(0, 3))
                   for _ in range(n_joints)])
    axes_ = [_unit(rng.normal(size=3)) for _ in range(n_joints)]
    angles = rng.uniform(0.1, 3.0, n_joints)
    angles[:3] = [1e-7, math.pi - 1e-6, 2.5]             # tiny and nearly half-turn arcs
    r1 = np.stack([r0[j] @ rodrigues(axes_[j], angles[j]) for j in range(n_joints)])
    c = np.stack([rodrigues(_unit(rng.normal(size=3)), rng.uniform(0, 3))
                  for _ in range(n_joints)])
    rot = np.stack([r0, r1])
    pos = rng.normal(size=(2, n_joints, 3))
    p = Poses(tuple(f"j{j}" for j in range(n_joints)), np.arange(-1, n_joints - 1), rot,
              rot @ c[None], pos, pos + 1.0, np.array([5, 6]), fps, "m", 1.0)
    return p, axes_, angles, c


def test_slerp_midpoints_closed_form():
    rng = np.random.default_rng(0)
    p, axes_, angles, c = two_frame_poses(rng)
    alphas = np.array([0.0, 0.25, 0.5, 0.9, 1.0])
    out = resample(p, alphas / p.fps)
    for t, a in enumerate(alphas):
        for j in range(len(axes_)):
            want = p.rotations[0, j] @ rodrigues(axes_[j], a * angles[j])
            np.testing.assert_allclose(out.rotations[t, j], want, atol=1e-12)
            np.testing.assert_allclose(out.axes[t, j], want @ c[j], atol=1e-12)
        np.testing.assert_allclose(out.ends[t], (1 - a) * p.ends[0] + a * p.ends[1],
                                   atol=1e-15)
        np.testing.assert_allclose(out.starts[t], (1 - a) * p.starts[0] + a * p.starts[1],
                                   atol=1e-15)
    np.testing.assert_array_equal(out.frame_numbers, [5, 5, 6, 6, 6])
    assert out.fps == p.fps                              # uneven times: source fps


def test_clamps_outside_the_take():
    rng = np.random.default_rng(1)
    p, *_ = two_frame_poses(rng)
    out = resample(p, np.array([-5.0, -1e-9, 10.0]))
    np.testing.assert_allclose(out.rotations[0], p.rotations[0], atol=1e-14)
    np.testing.assert_allclose(out.rotations[1], p.rotations[0], atol=1e-14)
    np.testing.assert_allclose(out.rotations[2], p.rotations[1], atol=1e-14)
    np.testing.assert_allclose(out.ends[2], p.ends[1], atol=0)


def test_frame_times_reproduce_frames_and_subsample():
    rng = np.random.default_rng(2)
    sk = random_skeleton(rng)
    mo = random_motion(rng, sk, n_frames=61, scale=60)
    p = forward_kinematics(sk, mo)
    out = resample(p, np.arange(0, 61, 4) / mo.fps)     # 120 fps -> 30 fps
    sub = p.select(slice(0, 61, 4))
    np.testing.assert_allclose(out.rotations, sub.rotations, atol=1e-12)
    np.testing.assert_allclose(out.axes, sub.axes, atol=1e-12)
    np.testing.assert_allclose(out.ends, sub.ends, atol=1e-12)
    np.testing.assert_array_equal(out.frame_numbers, sub.frame_numbers)
    assert out.fps == pytest.approx(30.0)


def test_in_between_rotations_orthonormal_and_single_frame():
    rng = np.random.default_rng(3)
    sk = random_skeleton(rng)
    p = forward_kinematics(sk, random_motion(rng, sk, n_frames=20, scale=180))
    out = resample(p, rng.uniform(-0.01, 0.2, 50))
    rtr = np.swapaxes(out.rotations, -1, -2) @ out.rotations
    np.testing.assert_allclose(rtr, np.broadcast_to(np.eye(3), rtr.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(out.rotations), 1.0, atol=1e-12)
    one = resample(p.select(slice(3, 4)), np.array([0.0, 1.0]))
    np.testing.assert_allclose(one.ends, np.repeat(p.ends[3:4], 2, axis=0))


def test_bad_times():
    rng = np.random.default_rng(4)
    p, *_ = two_frame_poses(rng)
    with pytest.raises(MusclemotionError):
        resample(p, np.zeros((2, 2)))
    with pytest.raises(MusclemotionError):
        resample(p, np.array([np.nan]))
