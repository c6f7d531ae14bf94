"""The layered-body scene: parts reproduce the kinematics and muscle states they came from."""

from __future__ import annotations

import numpy as np
import pytest

from musclemotion.acclaim import read_amc, read_asf
from musclemotion.errors import MusclemotionError
from musclemotion.geometry.build import build_scene, layered_muscle_states
from musclemotion.kinematics import forward_kinematics
from musclemotion.sample import sample_paths


@pytest.fixture(scope="module")
def sample():
    asf, amc = sample_paths()
    sk = read_asf(asf)
    mo = read_amc(amc, sk).select(slice(0, 240))
    return sk, mo


@pytest.fixture(scope="module")
def scene(sample):
    return build_scene(*sample)


def _mesh_volume(v: np.ndarray, f: np.ndarray) -> float:
    """Closed-mesh volume by the divergence theorem."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def test_sticks_run_from_bone_start_to_end(sample, scene):
    poses = forward_kinematics(*sample, units="m")
    sticks = scene.layer("skeleton")
    assert len(sticks) >= 25
    for p in sticks:
        j = poses.joint_names.index(p.joint)
        base = p.translation
        tip = np.einsum("fij,fj->fi", p.rotation, p.scale * [0.0, 0.0, 1.0]) + base
        np.testing.assert_allclose(base, poses.starts[:, j], atol=1e-12)
        np.testing.assert_allclose(tip, poses.ends[:, j], atol=1e-9)
        # rigid: rotation relative to the bone's axis frame is the same in every frame
        rel = np.einsum("fji,fjk->fik", poses.axes[:, j], p.rotation)
        np.testing.assert_allclose(rel, np.broadcast_to(rel[0], rel.shape), atol=1e-9)


def test_muscle_parts_reproduce_states(sample, scene):
    poses = forward_kinematics(*sample, units="m")
    states = layered_muscle_states(sample[0], poses, poses.times_s)
    bellies = scene.layer("muscles")
    assert len(bellies) == states.n_rows
    for p in bellies:
        k = states.row(p.side, p.muscle, p.segment)
        np.testing.assert_allclose(p.translation, states.centre[:, k])
        frame = 17
        world = p.world_vertices(frame)
        if states.kinds[k] == "multi_attachment":
            # the cone's apex lies l along z from the base centre
            apex = states.centre[frame, k] + states.rotation[frame, k][:, 2] * (
                2 * states.half_length_m[frame, k])
            assert np.min(np.linalg.norm(world - apex, axis=1)) < 1e-9
            r, half = states.radius_a_m[frame, k], states.half_length_m[frame, k]
            expected = np.pi * r**2 * 2 * half / 3
        else:
            c = states.half_length_m[frame, k]
            ends = states.centre[frame, k] + np.outer([1, -1], states.rotation[frame, k][:, 2] * c)
            assert np.min(np.linalg.norm(world - ends[0], axis=1)) < 1e-9
            assert np.min(np.linalg.norm(world - ends[1], axis=1)) < 1e-9
            expected = 4 / 3 * np.pi * states.radius_a_m[frame, k] * states.radius_b_m[frame, k] * c
        vol = _mesh_volume(world, p.mesh.faces)
        # the tessellated surface is inscribed: a few percent under the exact volume
        assert 0.9 * expected < vol <= expected * (1 + 1e-9)
        np.testing.assert_allclose(expected, states.volume_m3[frame, k], rtol=1e-9)


def test_tendons_follow_their_paths(sample, scene):
    poses = forward_kinematics(*sample, units="m")
    states = layered_muscle_states(sample[0], poses, poses.times_s)
    tendons = scene.layer("tendons")
    assert tendons
    for p in tendons[:40]:
        line = states.tendons[(p.side, p.muscle, p.segment)]
        pts = np.concatenate(line, axis=1)
        tip = np.einsum("fij,fj->fi", p.rotation, p.scale * [0.0, 0.0, 1.0]) + p.translation
        # both ends of every drawn piece are points of the tendon polylines
        for end in (p.translation, tip):
            d = np.linalg.norm(pts - end[:, None, :], axis=-1).min(axis=1)
            assert d.max() < 1e-9


def test_resampling_at_frame_times_gives_the_same_scene(sample, scene):
    sk, mo = sample
    times = mo.times_s[10:20]
    again = build_scene(sk, mo, times_s=times, layers=("skeleton",))
    sticks = {p.name: p for p in scene.layer("skeleton")}
    for p in again.parts:
        np.testing.assert_allclose(p.translation, sticks[p.name].translation[10:20], atol=1e-9)


def test_layers_are_chosen_and_checked(sample):
    sk, mo = sample
    only = build_scene(sk, mo, layers=("skeleton",), frames=slice(0, 5))
    assert {p.layer for p in only.parts} == {"skeleton"}
    assert only.n_frames == 5
    with pytest.raises(MusclemotionError, match="unknown layer"):
        build_scene(sk, mo, layers=("hair",))


def test_batched_frame_vertices_match_each_part(scene):
    from musclemotion.geometry.scene import instance_batches

    parts = scene.layer("muscles", "tendons")
    batches = instance_batches(parts)
    assert sum(len(b.parts) for b in batches) == len(parts)
    for batch in batches:
        for p, v in zip(batch.parts, batch.vertices(33), strict=True):
            np.testing.assert_allclose(v, p.world_vertices(33), atol=1e-12)


def test_tendon_pieces_are_proper_rotations_and_rigid_ones_ride_their_joint(sample, scene):
    poses = forward_kinematics(*sample, units="m")
    tendons = scene.layer("tendons")
    rigid = [p for p in tendons if p.joint]
    assert rigid, "some tendon pieces lie on one bone"
    for p in tendons:
        r = p.rotation
        np.testing.assert_allclose(np.einsum("fji,fjk->fik", r, r),
                                   np.broadcast_to(np.eye(3), r.shape), atol=1e-9)
        np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-9)
    for p in rigid:
        j = poses.joint_names.index(p.joint)
        rel = np.einsum("fji,fjk->fik", poses.rotations[:, j], p.rotation)
        np.testing.assert_allclose(rel, np.broadcast_to(rel[0], rel.shape), atol=1e-7)
