"""Forward kinematics and Euler helpers against an independent per-frame reference."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kin_reference import compose, reference_fk, shared_pairs_if_present
from musclemotion.errors import MusclemotionError
from musclemotion.kinematics import euler_matrices, forward_kinematics, rest_pose
from musclemotion.motion import Motion
from musclemotion.skeleton import AXIS_ORDERS, Bone, Root, Skeleton, Units, rest_end_points

ROOT_DOFS = ("tx", "ty", "tz", "rx", "ry", "rz")


# ---------------------------------------------------------------- euler_matrices
def test_euler_matches_scipy_extrinsic_for_all_orders():
    rng = np.random.default_rng(1)
    ang = rng.uniform(-4, 4, size=(7, 5, 3))
    for order in AXIS_ORDERS:
        ax = order.lower()
        got = euler_matrices(ang, ax)
        want = Rotation.from_euler(ax, ang.reshape(-1, 3)).as_matrix().reshape(7, 5, 3, 3)
        np.testing.assert_allclose(got, want, atol=1e-14)


def test_euler_repeats_and_lengths_match_explicit_product():
    rng = np.random.default_rng(2)
    for axes in ("", "x", "zy", "xx", "xyx", "zzyxz", "yxzyy"):
        ang = rng.uniform(-3, 3, size=(4, len(axes)))
        got = euler_matrices(ang, axes)
        assert got.shape == (4, 3, 3)
        for f in range(4):
            want = compose(list(zip(axes, ang[f], strict=True)))
            np.testing.assert_allclose(got[f], want, atol=1e-14)


def test_euler_first_listed_applied_first():
    # rotate x by +90 about z, then by +90 about x: x -> y -> z
    r = euler_matrices(np.deg2rad([90.0, 90.0]), "zx")
    np.testing.assert_allclose(r @ [1.0, 0, 0], [0, 0, 1.0], atol=1e-15)


def test_euler_rejects_bad_shapes():
    with pytest.raises(ValueError):
        euler_matrices(np.zeros((3, 2)), "xyz")
    with pytest.raises(ValueError):
        euler_matrices(np.zeros(1), "w")


# ---------------------------------------------------------------- hand-made skeletons
def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def random_skeleton(rng, n_bones=9, *, angle="deg", translations=False, zero_len=True,
                    root_order=ROOT_DOFS, root_axis="XYZ", orientation=(0, 0, 0)):
    """A random tree with every axis order, random dof subsets and orders."""
    bones, parents = [], []
    dof_choices = [(), ("rx",), ("rz", "rx"), ("ry", "rz"), ("rx", "ry", "rz"),
                   ("rz", "ry", "rx"), ("ry", "rx", "rz")]
    if translations:
        dof_choices += [("tx", "rx", "ty", "rz", "tz"), ("l", "ry"), ("rx", "ry", "rz", "l")]
    k = 1.0 if angle == "deg" else np.pi / 180
    for i in range(n_bones):
        length = 0.0 if (zero_len and i == 3) else float(rng.uniform(0.5, 3))
        bones.append(Bone(
            name=f"b{i}", direction=_unit(rng.normal(size=3)), length=length,
            axis=rng.uniform(-180, 180, 3) * k, axis_order=AXIS_ORDERS[i % 6],
            dof=dof_choices[int(rng.integers(len(dof_choices)))]))
        parents.append(-1 if i < 2 else int(rng.integers(0, i)))
    root = Root(order=tuple(d.upper() for d in root_order), axis=root_axis,
                position=rng.normal(size=3), orientation=np.asarray(orientation) * k)
    return Skeleton("rand", tuple(bones), np.array(parents), root=root,
                    units=Units(angle=angle))


def random_motion(rng, sk, n_frames=17, *, angle="deg", scale=200.0):
    channels = [("root", d.lower()) for d in sk.root.order]
    for b in sk.bones:
        channels += [(b.name, d) for d in b.dof]
    vals = rng.uniform(-scale, scale, size=(n_frames, len(channels)))
    if angle == "rad":
        vals = np.deg2rad(vals)
    for c, (_, d) in enumerate(channels):
        if d[0] in "tl":
            vals[:, c] = rng.normal(size=n_frames)
    return Motion(vals, tuple(channels), np.arange(1, n_frames + 1), angle_unit=angle)


def assert_matches_reference(sk, mo, frames=None, atol=1e-9):
    p = forward_kinematics(sk, mo)
    rr, rs, re = reference_fk(sk, mo, frames)
    sel = slice(None) if frames is None else np.asarray(list(frames))
    np.testing.assert_allclose(p.rotations[sel], rr, atol=1e-12)
    np.testing.assert_allclose(p.starts[sel], rs, atol=atol, rtol=0)
    np.testing.assert_allclose(p.ends[sel], re, atol=atol, rtol=0)
    np.testing.assert_allclose(p.axes, p.rotations @ _axis_c(sk)[None], atol=1e-12)
    return p


def _axis_c(sk):
    k = np.pi / 180 if sk.units.angle == "deg" else 1.0
    cs = [np.eye(3)] + [compose([(a.lower(), b.axis["XYZ".index(a)] * k)
                                 for a in b.axis_order]) for b in sk.bones]
    # root's axes are its rotation
    return np.array(cs)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("angle", ["deg", "rad"])
def test_fk_matches_reference_random(seed, angle):
    rng = np.random.default_rng(seed)
    root_order = tuple(rng.permutation(ROOT_DOFS))
    sk = random_skeleton(rng, angle=angle, translations=seed % 2 == 1,
                         root_order=root_order, root_axis=AXIS_ORDERS[seed],
                         orientation=rng.uniform(-90, 90, 3))
    mo = random_motion(rng, sk, angle=angle)
    assert_matches_reference(sk, mo)


def test_fk_units_metres():
    rng = np.random.default_rng(7)
    sk = random_skeleton(rng)
    sk = Skeleton(sk.name, sk.bones, sk.parents, root=sk.root, units=Units(length=0.45))
    mo = random_motion(rng, sk)
    pa = forward_kinematics(sk, mo, units="asf")
    pm = forward_kinematics(sk, mo, units="m")
    k = 0.0254 / 0.45
    assert pm.units == "m" and pa.units == "asf" and pm.scale_used == pytest.approx(k)
    np.testing.assert_allclose(pm.ends, pa.ends * k, rtol=1e-15, atol=0)
    np.testing.assert_allclose(pm.rotations, pa.rotations)
    np.testing.assert_allclose(pa.in_metres().starts, pm.starts, rtol=1e-15)
    with pytest.raises(MusclemotionError):
        forward_kinematics(sk, mo, units="cm")


def test_bone_lengths_preserved():
    rng = np.random.default_rng(8)
    sk = random_skeleton(rng, n_bones=12)
    p = forward_kinematics(sk, random_motion(rng, sk, n_frames=40))
    lengths = np.linalg.norm(p.ends - p.starts, axis=-1)
    want = np.array([0.0] + [b.length for b in sk.bones])
    np.testing.assert_allclose(lengths, np.broadcast_to(want, lengths.shape), atol=1e-12)


def test_zero_motion_is_rest_chain():
    rng = np.random.default_rng(9)
    sk = random_skeleton(rng, n_bones=12)
    chain = rest_end_points(sk) + sk.root.position          # independent: skeleton.py
    p = rest_pose(sk)
    assert p.n_frames == 1
    np.testing.assert_allclose(p.ends[0, 1:], chain, atol=1e-12)
    np.testing.assert_allclose(p.rotations[0], np.broadcast_to(np.eye(3), (13, 3, 3)),
                               atol=1e-15)
    # all-zero channels give the same as no channels
    mo = random_motion(rng, sk, n_frames=3)
    z = Motion(np.zeros_like(mo.values), mo.channels, mo.frame_numbers)
    np.testing.assert_allclose(forward_kinematics(sk, z).ends[2], p.ends[0], atol=1e-12)


def test_dof_reordering_with_equivalent_angles_same_positions():
    rng = np.random.default_rng(10)
    sk = random_skeleton(rng, n_bones=8, zero_len=False)
    sk = Skeleton(sk.name, tuple(Bone(b.name, b.direction, b.length, b.axis, b.axis_order,
                                      ("rx", "ry", "rz")) for b in sk.bones),
                  sk.parents, root=sk.root, units=sk.units)
    mo = random_motion(rng, sk, n_frames=11, scale=80)
    base = forward_kinematics(sk, mo)
    for order in ("zyx", "yxz", "zxy"):
        bones = tuple(Bone(b.name, b.direction, b.length, b.axis, b.axis_order,
                           tuple("r" + a for a in order)) for b in sk.bones)
        sk2 = Skeleton(sk.name, bones, sk.parents, root=sk.root, units=sk.units)
        vals = mo.values.copy()
        channels = list(mo.channels)
        for b in sk.bones:
            cols = mo.columns(b.name)
            q = Rotation.from_euler("xyz", mo.values[:, cols], degrees=True)
            vals[:, cols] = q.as_euler(order, degrees=True)
            for c, a in zip(cols, order, strict=True):
                channels[c] = (b.name, "r" + a)
        p = forward_kinematics(sk2, Motion(vals, tuple(channels), mo.frame_numbers))
        np.testing.assert_allclose(p.ends, base.ends, atol=1e-9)
        np.testing.assert_allclose(p.rotations, base.rotations, atol=1e-12)


def test_axis_reordering_with_equivalent_angles_same_positions():
    rng = np.random.default_rng(11)
    sk = random_skeleton(rng, n_bones=8)
    mo = random_motion(rng, sk, n_frames=9)
    base = forward_kinematics(sk, mo)
    for order in AXIS_ORDERS:
        bones = []
        for b in sk.bones:
            c = Rotation.from_euler(b.axis_order.lower(), [b.axis["XYZ".index(a)]
                                                           for a in b.axis_order], degrees=True)
            a_ord = c.as_euler(order.lower(), degrees=True)
            xyz = np.array([a_ord[order.index(a)] for a in "XYZ"])
            bones.append(Bone(b.name, b.direction, b.length, xyz, order, b.dof))
        sk2 = Skeleton(sk.name, tuple(bones), sk.parents, root=sk.root, units=sk.units)
        p = forward_kinematics(sk2, mo)
        np.testing.assert_allclose(p.ends, base.ends, atol=1e-9)
        np.testing.assert_allclose(p.starts, base.starts, atol=1e-9)


def test_root_translation_moves_everything_rigidly():
    rng = np.random.default_rng(12)
    sk = random_skeleton(rng, translations=True)
    mo = random_motion(rng, sk, n_frames=8)
    delta = rng.normal(size=(8, 3)) * 10
    vals = mo.values.copy()
    for k, d in enumerate(("tx", "ty", "tz")):
        vals[:, mo.channels.index(("root", d))] += delta[:, k]
    a = forward_kinematics(sk, mo)
    b = forward_kinematics(sk, Motion(vals, mo.channels, mo.frame_numbers))
    np.testing.assert_allclose(b.ends, a.ends + delta[:, None], atol=1e-9)
    np.testing.assert_allclose(b.starts, a.starts + delta[:, None], atol=1e-9)
    np.testing.assert_allclose(b.rotations, a.rotations, atol=0)


def test_permuted_root_order_independent_of_listing():
    rng = np.random.default_rng(13)
    sk = random_skeleton(rng)
    mo = random_motion(rng, sk, n_frames=5)
    base = forward_kinematics(sk, mo).ends
    for perm in itertools.islice(itertools.permutations(range(6)), 0, 720, 97):
        cols = [mo.channels.index(("root", ROOT_DOFS[i])) for i in perm]
        rest = [c for c in range(len(mo.channels)) if c not in cols]
        new = cols + rest
        root = Root(order=tuple(ROOT_DOFS[i].upper() for i in perm), axis=sk.root.axis,
                    position=sk.root.position, orientation=sk.root.orientation)
        sk2 = Skeleton(sk.name, sk.bones, sk.parents, root=root, units=sk.units)
        mo2 = Motion(mo.values[:, new], tuple(mo.channels[c] for c in new), mo.frame_numbers)
        np.testing.assert_allclose(forward_kinematics(sk2, mo2).ends, base, atol=1e-12)


def test_unknown_bone_in_motion_is_an_error():
    rng = np.random.default_rng(14)
    sk = random_skeleton(rng)
    mo = Motion(np.zeros((2, 1)), (("nosuch", "rx"),), np.array([1, 2]), source="x.amc")
    with pytest.raises(MusclemotionError, match="nosuch"):
        forward_kinematics(sk, mo)



# ---------------------------------------------------------------- :FORCE-ALL-JOINTS-BE-3DOF
FORCED_ASF = """\
:version 1.10
:name forced
:units
  mass 1.0
  length 1.0
  angle deg
:root
  order TX TY TZ RX RY RZ
  axis XYZ
  position 0 0 0
  orientation 0 0 0
:bonedata
  begin
    name femur
    direction 0 -1 0
    length 4
    axis 0 0 20 XYZ
    dof rx ry rz
  end
  begin
    name foot
    direction 0.3 -0.2 0.9
    length 2
    axis -10 25 5 XYZ
    dof rx rz
  end
  begin
    name toes
    direction 0 0 1
    length 1
    axis 0 0 0 XYZ
    dof rx
  end
  begin
    name clavicle
    direction 1 0 0
    length 2
    axis 0 0 -30 XYZ
    dof ry rz
  end
  begin
    name hand
    direction 1 0.5 0
    length 1
    axis 15 0 0 XYZ
    dof rz rx
  end
:hierarchy
  begin
    root femur clavicle
    femur foot
    foot toes
    clavicle hand
  end
"""


def test_force_all_3dof_file_poses_as_mocapplayer():
    """A file written with :FORCE-ALL-JOINTS-BE-3DOF (as mocapPlayer writes it: each bone's
    dof tokens, then its missing rotations) is posed as mocapPlayer poses it: the values
    named rx, ry, rz composed Rz Ry Rx, whatever their order in the file.  Checked per
    frame and bone against scipy and the slow reference; the rotations are large enough
    that composing in the file's order (``rx rz ry`` -> Ry Rz Rx) is far off."""
    from musclemotion.acclaim import parse_amc, parse_asf

    sk = parse_asf(FORCED_ASF, source="forced.asf")
    rng = np.random.default_rng(31)
    layout = {"femur": "rx ry rz", "foot": "rx rz ry", "toes": "rx ry rz",
              "clavicle": "ry rz rx", "hand": "rz rx ry"}
    n_frames = 6
    vals = {b: rng.uniform(-70, 70, size=(n_frames, 3)) for b in layout}
    root = rng.uniform(-40, 40, size=(n_frames, 6))
    lines = [":FULLY-SPECIFIED", ":FORCE-ALL-JOINTS-BE-3DOF", ":DEGREES"]
    for f in range(n_frames):
        lines.append(str(f + 1))
        lines.append("root " + " ".join(map(repr, root[f].tolist())))
        lines += [f"{b} " + " ".join(map(repr, vals[b][f].tolist())) for b in layout]
    mo = parse_amc("\n".join(lines) + "\n", sk, source="forced.amc")
    assert mo.force_all_3dof
    assert mo.dofs("foot") == ("rx", "rz", "ry") and mo.dofs("hand") == ("rz", "rx", "ry")
    p = forward_kinematics(sk, mo)
    ref_r, ref_s, ref_e = reference_fk(sk, mo)
    np.testing.assert_allclose(p.rotations, ref_r, atol=1e-12)
    np.testing.assert_allclose(p.ends, ref_e, atol=1e-9)
    np.testing.assert_allclose(p.starts, ref_s, atol=1e-9)
    # each bone's own rotation M = C^T R_parent^T R C is scipy's extrinsic x, y, z rotation
    # of the values the file gives for rx, ry, rz (mocapPlayer: p[0], p[1], p[2])
    names = list(sk.bone_names)
    cmat = {b.name: compose([(a.lower(), np.deg2rad(b.axis["XYZ".index(a)]))
                             for a in b.axis_order]) for b in sk.bones}
    worst_listed = 0.0
    for b, dofs in layout.items():
        j = names.index(b) + 1
        pj = int(sk.parents[j - 1]) + 1
        order = dofs.split()
        xyz = vals[b][:, [order.index(r) for r in ("rx", "ry", "rz")]]
        want = Rotation.from_euler("xyz", xyz, degrees=True).as_matrix()
        c = cmat[b]
        got = c.T @ np.swapaxes(p.rotations[:, pj], -1, -2) @ p.rotations[:, j] @ c
        np.testing.assert_allclose(got, want, atol=1e-12, err_msg=b)
        listed = Rotation.from_euler("".join(r[1] for r in order), vals[b],
                                     degrees=True).as_matrix()
        worst_listed = max(worst_listed, float(np.abs(listed - want).max()))
    assert worst_listed > 0.3  # the two readings differ: the test can tell them apart
    # the same numbers without the keyword keep the listed order (first listed first)
    plain = Motion(mo.values, mo.channels, mo.frame_numbers)
    r_plain = forward_kinematics(sk, plain).rotations
    j = names.index("foot") + 1
    pj = names.index("femur") + 1
    got = cmat["foot"].T @ np.swapaxes(r_plain[:, pj], -1, -2) @ r_plain[:, j] @ cmat["foot"]
    np.testing.assert_allclose(got, Rotation.from_euler("xzy", vals["foot"], degrees=True)
                               .as_matrix(), atol=1e-12)


# ---------------------------------------------------------------- every shared pair
PAIRS = shared_pairs_if_present()


def _read_pair(asf, amc):
    acclaim = pytest.importorskip("musclemotion.acclaim")
    sk = acclaim.read_asf(asf)
    mo = acclaim.read_amc(amc, sk, allow_nan=True)   # one shared file carries nan frames
    return sk, mo


@pytest.mark.shared
@pytest.mark.parametrize("pair", PAIRS or [None],
                         ids=[f"{a.stem}+{b.stem}" for a, b in PAIRS] or ["no-shared-data"])
def test_fk_matches_reference_on_shared_pair(pair, asfamc_dir):
    if pair is None:
        pytest.skip(f"no shared ASF/AMC pairs under {asfamc_dir}")
    sk, mo = _read_pair(*pair)
    n = mo.n_frames
    frames = sorted(set(np.linspace(0, n - 1, min(n, 25)).round().astype(int).tolist()))
    p = assert_matches_reference(sk, mo, frames, atol=1e-9)
    # invariants over every frame: lengths preserved (no translation dofs in these files)
    lengths = np.linalg.norm(p.ends - p.starts, axis=-1)
    want = np.array([0.0] + [b.length for b in sk.bones])
    ok = np.all(np.isfinite(lengths), axis=1)
    np.testing.assert_allclose(lengths[ok], np.broadcast_to(want, lengths[ok].shape),
                               atol=1e-9)
    rest = rest_pose(sk)
    root = np.asarray(sk.root.position)
    if np.allclose(sk.root.orientation, 0):
        np.testing.assert_allclose(rest.ends[0, 1:], rest_end_points(sk) + root, atol=1e-9)
    pm = forward_kinematics(sk, mo, units="m")
    np.testing.assert_allclose(pm.ends[ok], p.ends[ok] * pm.scale_used, rtol=1e-12,
                               atol=1e-12)


def test_manifest_pairing_agrees_with_project_table(asfamc_dir):
    table = pytest.importorskip("shared_pairs")
    from kin_reference import manifest_pairs

    ours = sorted((str(a), str(b)) for a, b in manifest_pairs(asfamc_dir))
    theirs = sorted((str(p.asf), str(p.amc)) for p in table.amc_pairs(asfamc_dir))
    assert ours == theirs and len(ours) >= 30
