"""Plausible bodies: bellies that stay out of the bones; on every shared real take no NaN,
constant volumes and fewer than 1% of sampled belly surface points deeper than 5 mm inside a
bone mesh (issue 11; the 2 cm length-jump check is in test_muscle_validation.test_real_trial).

The inside test (generalised winding number, depth = distance to the part's surface) is
checked against closed forms on spheres first; ``belly_offset`` (the belly off its path) is
checked against the same table with every offset zeroed.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from musclemotion.acclaim import read_amc, read_asf
from musclemotion.anatomy import anatomical_rest_pose, calibrate, pose_anatomy
from musclemotion.errors import MusclemotionError
from musclemotion.geometry.bones import (
    bone_meshes,
    closed_parts,
    depth_inside,
    ellipsoid_mesh,
    merge_meshes,
    winding_numbers,
)
from musclemotion.kinematics import forward_kinematics
from musclemotion.muscles import compute_muscle_states, load_muscle_table
from musclemotion.muscles.reference import ReferenceLeg
from musclemotion.muscles.table import parse_muscle_table
from shared_pairs import amc_pairs_if_present

PAIRS = amc_pairs_if_present()
ARM_BONES = {"thorax", "lclavicle", "rclavicle", "lhumerus", "rhumerus", "lradius", "rradius"}
DEEP_M = 0.005            # a belly point deeper than this inside a bone counts as sunk
MAX_DEEP = 0.01           # ... and fewer than this fraction of the points may be
N_FRAMES = 3              # frames sampled per take for the bone test
RNG = np.random.default_rng(11)


def _sphere_dirs(n: int = 64) -> np.ndarray:
    """``[n, 3]`` unit vectors spread evenly over the sphere (Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (1.0 + 5.0 ** 0.5) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def belly_surface_points(st, frame: int, rows: list[int], n: int = 64) -> np.ndarray:
    """``[len(rows), n, 3]`` world points on the belly ellipsoids of ``rows`` at ``frame``
    (semi-axes b, a, c along the frame's x, y, z columns)."""
    ax = np.stack([st.radius_b_m[frame, rows], st.radius_a_m[frame, rows],
                   st.half_length_m[frame, rows]], axis=-1)                  # [K, 3]
    local = _sphere_dirs(n)[None] * ax[:, None]                              # [K, n, 3]
    return st.centre[frame, rows][:, None] + np.einsum("kij,knj->kni",
                                                       st.rotation[frame, rows], local)


def bone_depths(anat, meshes: dict, frame: int, points: np.ndarray) -> np.ndarray:
    """How deep (metres) each world point lies inside any posed bone mesh at ``frame``
    (``meshes``: (side, bone) -> its closed parts in the bone's frame)."""
    q = points.reshape(-1, 3)
    depth = np.zeros(len(q))
    for (side, bone), parts in meshes.items():
        o, r = anat.origin(side, bone)[frame], anat.rotation(side, bone)[frame]
        depth = np.maximum(depth, depth_inside((q - o) @ r, parts))   # into the bone frame
    return depth.reshape(points.shape[:-1])


# ------------------------------------------------------------------ the inside test
def test_winding_numbers_and_depth_on_spheres_match_closed_forms():
    r1, r2, c2 = 0.05, 0.03, np.array([0.06, 0.0, 0.0])        # two overlapping spheres
    mesh = merge_meshes([ellipsoid_mesh(np.zeros(3), np.eye(3) * r1, 48, 96),
                         ellipsoid_mesh(c2, np.eye(3) * r2, 48, 96)])
    parts = closed_parts(mesh)
    assert len(parts) == 2
    p = RNG.uniform(-0.08, 0.1, (4000, 3))
    d1, d2 = r1 - np.linalg.norm(p, axis=1), r2 - np.linalg.norm(p - c2, axis=1)
    clear = (np.abs(d1) > 1e-3) & (np.abs(d2) > 1e-3)         # away from the facets
    w = winding_numbers(p[clear], mesh)
    np.testing.assert_allclose(w, (d1[clear] > 0) * 1.0 + (d2[clear] > 0) * 1.0, atol=1e-6)
    want = np.maximum(np.maximum(d1, d2), 0.0)
    got = depth_inside(p, parts)
    # facets lie inside the sphere by at most r (1 - cos(pi / 48)) ~ 1.1e-4 m
    np.testing.assert_allclose(got[clear], want[clear], atol=1.5e-4)
    assert np.all(got[(d1 < -1e-3) & (d2 < -1e-3)] == 0.0)


# ------------------------------------------------------------------ belly_offset
def _zeroed(table):
    return dataclasses.replace(table, muscles=tuple(
        dataclasses.replace(m, belly_offset=0.0) for m in table.muscles))


def test_belly_offset_moves_belly_and_tendon_ends_but_not_lengths():
    table = load_muscle_table()
    shifted = [m.name for m in table.muscles if m.belly_offset]
    assert "tibialis_posterior" in shifted and "deltoid" in shifted
    t = np.linspace(0.0, 2 * np.pi, 40)
    leg = ReferenceLeg(hip_flexion_deg=40 * np.sin(t), knee_deg=50 * (1 - np.cos(t)),
                       ankle_deg=20 * np.sin(t))
    rest = ReferenceLeg()
    legs = table.only(table.region("legs"))
    a = compute_muscle_states(leg, rest, legs)
    b = compute_muscle_states(leg, rest, _zeroed(legs))
    for name in ("length_m", "strain", "belly_length_m", "radius_a_m", "radius_b_m",
                 "half_length_m", "volume_m3", "activation"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_array_equal(a.rotation, b.rotation)
    moved = 0
    for k, (side, muscle, seg) in enumerate(a.keys):
        off = legs.muscle(muscle).belly_offset
        shift = off * a.radius_a_m[:, k, None] * a.rotation[:, k, :, 1]
        np.testing.assert_allclose(a.centre[:, k], b.centre[:, k] + shift, atol=1e-12)
        np.testing.assert_array_equal(a.paths[(side, muscle, seg)],
                                      b.paths[(side, muscle, seg)])
        (pa, da), (pb, db) = a.tendons[(side, muscle, seg)], b.tendons[(side, muscle, seg)]
        # the tendons' belly ends move with the belly; their bone ends stay on the path
        np.testing.assert_allclose(pa[:, -1], pb[:, -1] + shift, atol=1e-12)
        np.testing.assert_allclose(da[:, 0], db[:, 0] + shift, atol=1e-12)
        np.testing.assert_array_equal(pa[:, 0], pb[:, 0])
        np.testing.assert_array_equal(da[:, -1], db[:, -1])
        moved += bool(off)
    assert moved >= 10


@pytest.mark.parametrize("entry, msg", [
    ('belly_offset = "one"', "belly_offset must be a number"),
    ("belly_offset = 5.0", "belly_offset must be a number"),
])
def test_bad_belly_offset_is_an_error(entry, msg):
    text = ('[[muscle]]\nname = "brachialis"\nkind = "fusiform"\n' + entry + "\n"
            '[[muscle.segment]]\nvolume_m3 = 1e-4\ntendon_fraction = 0.3\n'
            'points = [{ bone = "humerus", at = [0, 0, 0] }, '
            '{ bone = "ulna", at = [0, -0.1, 0] }]\n')
    with pytest.raises(MusclemotionError, match=msg):
        parse_muscle_table(text, "t.toml")


def test_belly_offset_lifts_the_shipped_bellies_out_of_the_bones(subject_skeleton_and_motion):
    """On the shipped sample: the bellies with an offset sink into bone (> 5 mm) in fewer
    sampled points than the same bellies on their paths (the offset is what moves them)."""
    sk, mo = subject_skeleton_and_motion
    anat, rest, meshes, frames = _posed(sk, mo)
    table = load_muscle_table()
    a = compute_muscle_states(anat, rest, table)
    b = compute_muscle_states(anat, rest, _zeroed(table))
    rows = [k for k, (_, m, _) in enumerate(a.keys) if table.muscle(m).belly_offset]
    deep_a = deep_b = 0
    for f in frames:
        deep_a += (bone_depths(anat, meshes, f, belly_surface_points(a, f, rows)) > DEEP_M).sum()
        deep_b += (bone_depths(anat, meshes, f, belly_surface_points(b, f, rows)) > DEEP_M).sum()
    assert deep_a < 0.5 * deep_b, (deep_a, deep_b)


@pytest.fixture(scope="module")
def subject_skeleton_and_motion():
    from musclemotion.sample import sample_paths

    asf, amc = sample_paths()[:2]
    sk = read_asf(asf)
    return sk, read_amc(amc, sk)


def _posed(sk, mo):
    poses = forward_kinematics(sk, mo, units="m")
    cal = calibrate(sk)
    anat = pose_anatomy(sk, poses, cal)
    rest = anatomical_rest_pose(sk, cal)
    meshes = {key: closed_parts(m) for key, m in bone_meshes(cal).items()}
    good = np.flatnonzero(np.all(np.isfinite(mo.values), axis=1))
    frames = good[np.linspace(0, len(good) - 1, N_FRAMES).round().astype(int)]
    return anat, rest, meshes, frames


# ------------------------------------------------------------------ every shared real take
def _states(pair):
    sk = read_asf(pair.asf)
    if not ARM_BONES <= {b.name.lower() for b in sk.bones}:
        pytest.skip("no CMU arm bones: no muscles (test_muscle_validation checks the error)")
    mo = read_amc(pair.amc, sk, allow_nan=pair.has_nan)
    return sk, mo


@pytest.mark.shared
@pytest.mark.parametrize("pair", PAIRS, ids=[p.id for p in PAIRS])
def test_bellies_out_of_bones_on_real_take(pair):
    """No NaN, volume constant to 1e-9, fewer than 1 % of the sampled belly surface points
    (64 per belly, every fusiform and multi-belly row, both sides, 3 frames) deeper than
    5 mm inside a posed bone mesh (geometry.bones.bone_meshes: arms, thorax, pelvis, legs)."""
    sk, mo = _states(pair)
    anat, rest, meshes, frames = _posed(sk, mo)
    st = compute_muscle_states(anat, rest, fps=mo.fps)
    good = np.all(np.isfinite(mo.values), axis=1)
    for name in ("length_m", "radius_a_m", "radius_b_m", "half_length_m", "volume_m3"):
        assert np.all(np.isfinite(getattr(st, name)[good])), name
    assert np.all(np.isfinite(st.centre[good])) and np.all(np.isfinite(st.rotation[good]))
    v = st.volume_m3[good]
    assert np.max(np.abs(v / v[0] - 1.0)) < 1e-9
    ell = [k for k, kind in enumerate(st.kinds) if kind != "multi_attachment"]
    deep = np.zeros(len(ell))
    n_pts = 0
    for f in frames:
        d = bone_depths(anat, meshes, f, belly_surface_points(st, f, ell))
        deep += (d > DEEP_M).sum(axis=1)
        n_pts += d.shape[1]
    per_row = {st.keys[k]: deep[j] / n_pts for j, k in enumerate(ell)}
    worst = sorted(per_row.items(), key=lambda kv: -kv[1])[:6]
    total = deep.sum() / (n_pts * len(ell))
    print(f"{pair.id}: {100 * total:.2f} % of belly points > 5 mm in bone; worst "
          + ", ".join(f"{s} {m}[{g}] {100 * x:.1f} %" for (s, m, g), x in worst))
    assert total < MAX_DEEP, worst
