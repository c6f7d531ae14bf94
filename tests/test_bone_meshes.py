"""Bone meshes: OBJ reading, DAS3 meshes in our frames, procedural bones, and the lead's
requirement: every muscle attachment point lies within 1 cm of the surface of its bone.

Distances use a point-to-triangle routine written here from Ericson, "Real-Time Collision
Detection" 5.1.5 (Voronoi regions), independent of the library's own.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest

from musclemotion.anatomy import SIDES, calibrate, pose_anatomy
from musclemotion.anatomy import model as M
from musclemotion.anatomy.das3 import DAS3_BODIES, DAS3_MESHES, das3_to_holzbaur
from musclemotion.errors import MusclemotionError
from musclemotion.geometry.bones import (
    PROCEDURAL_BONES,
    bone_meshes,
    das3_bone_mesh,
    merge_meshes,
    mocap_bone_meshes,
    model_bone_mesh,
    surface_distance,
    vertebra_meshes,
)
from musclemotion.geometry.obj import load_obj, parse_obj, transform_mesh

TOL_M = 0.01


# ------------------------------------------------------------------ reference distance
def _closest_on_triangles(p, a, b, c):
    """Closest point to ``p`` [3] on each triangle (a, b, c) [T, 3] (Ericson 5.1.5)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(1), (ac * ap).sum(1)
    bp = p - b
    d3, d4 = (ab * bp).sum(1), (ac * bp).sum(1)
    cp = p - c
    d5, d6 = (ab * cp).sum(1), (ac * cp).sum(1)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    denom = va + vb + vc
    denom = np.where(denom == 0, 1e-300, denom)
    out = a + ab * (vb / denom)[:, None] + ac * (vc / denom)[:, None]       # inside
    # overrides from the lowest to the highest priority
    m = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
    w = (d4 - d3) / np.where(m, (d4 - d3) + (d5 - d6), 1.0)
    out[m] = (b + (c - b) * w[:, None])[m]
    m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    w = d2 / np.where(m, d2 - d6, 1.0)
    out[m] = (a + ac * w[:, None])[m]
    m = (d6 >= 0) & (d5 <= d6)
    out[m] = c[m]
    m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    v = d1 / np.where(m, d1 - d3, 1.0)
    out[m] = (a + ab * v[:, None])[m]
    m = (d3 >= 0) & (d4 <= d3)
    out[m] = b[m]
    m = (d1 <= 0) & (d2 <= 0)
    out[m] = a[m]
    return out


def ref_distance(points, mesh):
    v = np.asarray(mesh.vertices, dtype=float)
    f = np.asarray(mesh.faces)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return np.array([np.linalg.norm(_closest_on_triangles(p, a, b, c) - p, axis=1).min()
                     for p in np.atleast_2d(points)])


def test_reference_distance_closed_forms():
    tri = parse_obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    pts = np.array([[0.2, 0.2, 0.5], [-1.0, -1.0, 0.0], [2.0, 0.0, 0.0], [0.5, -1.0, 0.0],
                    [1.0, 1.0, 0.0], [0.1, 0.1, 0.0]])
    want = [0.5, np.sqrt(2), 1.0, 1.0, np.sqrt(0.5), 0.0]
    np.testing.assert_allclose(ref_distance(pts, tri), want, atol=1e-12)
    np.testing.assert_allclose(surface_distance(pts, tri), want, atol=1e-12)


# ------------------------------------------------------------------ OBJ
CUBE = """# a unit cube, quads, mixed corner syntax
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 0 0 1
v 1 0 1
v 1 1 1 1.0
v 0 1 1
vn 0 0 1
f 1 4 3 2
f 5/1 6/2 7/3 8/4
f 1//1 2//1 6//1 5//1
f 2/1/1 3/1/1 7/1/1 6/1/1
f -5 -1 -2 -6
f 4 1 5 8
"""


def test_parse_obj_quads_negative_indices_and_normals():
    m = parse_obj(CUBE)
    assert m.vertices.shape == (8, 3) and m.faces.shape == (12, 3)
    assert m.faces.dtype == np.int32
    # closed, outward: signed volume of the unit cube is +1
    v, f = m.vertices, m.faces
    vol = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6
    assert vol == pytest.approx(1.0)
    # smooth normals point away from the centre, along the corner's diagonal
    d = v - 0.5
    np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1.0, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", m.normals, d) > 0.5)


@pytest.mark.parametrize("text, line, msg", [
    ("v 0 0 0\nv 1 0\nf 1 2 3\n", 2, "three finite"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", 4, "not yet defined"),
    ("v 0 0 0\nv 1 0 0\nf 1 2\n", 3, "fewer than 3"),
    ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", 4, "index 0"),
    ("v 0 0 0\nv x 0 0\n", 2, "bad vertex"),
    ("v 0 0 0\n", None, "no faces"),
])
def test_parse_obj_errors_name_the_line(text, line, msg):
    with pytest.raises(MusclemotionError, match=msg) as info:
        parse_obj(text, file="bone.obj")
    assert info.value.file == "bone.obj" and info.value.line == line


# ------------------------------------------------------------------ DAS3 meshes
def _csv_rows(anatomy_dir):
    with open(anatomy_dir / "muscle_path_points.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _xyz(r):
    return np.array([float(r["x_m"]), float(r["y_m"]), float(r["z_m"])])


@pytest.mark.shared
def test_load_das3_meshes_and_their_own_attachment_points(anatomy_dir):
    rows = _csv_rows(anatomy_dir)
    all_d, all_v = [], []
    for bone, body in DAS3_BODIES.items():
        path = anatomy_dir / "bones" / DAS3_MESHES[bone]
        m = load_obj(path)
        text = path.read_text().splitlines()
        assert len(m.vertices) == sum(1 for t in text if t.startswith("v "))
        assert len(m.faces) >= sum(1 for t in text if t.startswith("f "))
        np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1.0, atol=1e-9)
        pts = np.array([_xyz(r) for r in rows if r["source_model"] == "DAS3"
                        and r["body"] == body and r["path_kind"] != "via"])
        d = ref_distance(pts, m)
        dv = np.linalg.norm(pts[:, None] - m.vertices[None], axis=2).min(axis=1)
        assert np.all(d <= dv + 1e-12)            # a surface is at least as near as a corner
        all_d.append(d)
        all_v.append(dv)
    d, dv = np.concatenate(all_d), np.concatenate(all_v)
    # the shared README: DAS3 origins/insertions lie a median 6.3 mm from the nearest vertex
    assert np.median(dv) == pytest.approx(0.0063, abs=0.0006)
    assert np.median(d) < np.median(dv)


def _holzbaur_points(anatomy_dir):
    """arm26 / TSM2019 origins and insertions of the seed's muscles, in our frames:
    {bone: [(name, point)]}; arm26 base -> scapula frame, forearm -> ulna or radius."""
    out = {b: [] for b in M.BONES}
    keep = ("biceps", "triceps", "brachialis", "deltoid", "pectoralis")
    for r in _csv_rows(anatomy_dir):
        if r["source_model"] not in ("arm26", "TSM2019") or r["path_kind"] == "via":
            continue
        if not r["muscle_key"].startswith(keep):
            continue
        body, p = M.holzbaur_point(r["body"], r["muscle_key"], _xyz(r))
        out[body].append((f"{r['source_model']}:{r['muscle_key']}:{r['anatomical_role']}", p))
    return out


@pytest.mark.shared
def test_das3_meshes_in_our_frames_carry_the_holzbaur_attachments(anatomy_dir):
    pts = _holzbaur_points(anatomy_dir)
    for bone in ("humerus", "ulna", "radius", "clavicle", "thorax"):
        mesh = das3_bone_mesh(anatomy_dir, bone)
        p = np.array([q for _, q in pts[bone]])
        d = ref_distance(p, mesh)
        assert d.max() < TOL_M, (bone, d)
    # joint centres: GH inside the humeral head, about a head radius from its surface
    hum = das3_bone_mesh(anatomy_dir, "humerus")
    assert 0.012 < ref_distance(np.zeros(3), hum)[0] < 0.030
    # the elbow centre lies in the distal humerus, the olecranon behind and above it
    assert ref_distance(M.elbow_in_humerus(), hum)[0] < 0.015
    ulna = das3_bone_mesh(anatomy_dir, "ulna")
    top = ulna.vertices[np.argmax(ulna.vertices[:, 1])]
    assert top[1] > 0.015 and top[0] < 0.0
    # the affine maps points the same way as meshes
    np.testing.assert_allclose(das3_to_holzbaur("humerus", [0.0058, -0.2907, 0.0049]),
                               M.elbow_in_humerus(), atol=0.006)


# ------------------------------------------------------------------ the lead's test
def _table_points():
    """(muscle, segment, role, bone, point) of every origin/insertion of the arm and leg
    muscles in the muscle table (our frames) on a bone with a procedural mesh; arm26's
    forearm body is stored as 'ulna' and covers ulna + radius.  Not the trunk muscles:
    their spinal, costal-cartilage, pelvic and lumbar attachments lie on no procedural
    mesh (ribs and sternum only); nor the psoas origin, on the lumbar spine, which
    OpenSim's pelvis body carries."""
    from musclemotion.geometry.bones import has_model_mesh

    table = pytest.importorskip("musclemotion.muscles.table").load_muscle_table()
    out = []
    for m in table.muscles:
        if m.region == "trunk":
            continue
        for s in m.segments:
            for p in s.points:
                if (m.name, p.role) == ("psoas", "origin"):
                    continue
                if p.role in ("origin", "insertion") and has_model_mesh(p.bone):
                    out.append((m.name, s.index, p.role, p.bone, np.asarray(p.at, dtype=float)))
    return out


def _forearm(meshes, scale=1.0, mirror=None):
    mirror = np.eye(3) if mirror is None else mirror
    return merge_meshes([meshes["ulna"], transform_mesh(
        meshes["radius"], np.eye(3), scale * mirror @ M.radius_in_ulna())])


def test_every_table_attachment_point_within_1cm_of_its_procedural_bone():
    pts = _table_points()
    assert len(pts) >= 30
    meshes = {b: model_bone_mesh(b) for b in {bone for *_, bone, _ in pts} | {"radius"}}
    fore = _forearm(meshes)
    worst = 0.0
    for name, seg, role, bone, p in pts:
        mesh = fore if bone == "ulna" else meshes[bone]
        d = ref_distance(p, mesh)[0]
        worst = max(worst, d)
        assert d < TOL_M, f"{name} {seg} {role} on {bone}: {1000 * d:.1f} mm"
    assert worst > 0.0


@pytest.mark.shared
def test_holzbaur_attachment_points_within_1cm_of_procedural_bones(anatomy_dir):
    for bone, pts in _holzbaur_points(anatomy_dir).items():
        if not pts:
            continue
        mesh = model_bone_mesh(bone)
        d = ref_distance(np.array([p for _, p in pts]), mesh)
        bad = [(n, round(1000 * x, 1)) for (n, _), x in zip(pts, d, strict=True) if x >= TOL_M]
        assert not bad, (bone, bad)


@pytest.fixture(scope="module")
def subject(asfamc_dir):
    acclaim = pytest.importorskip("musclemotion.acclaim")
    sk = acclaim.read_asf(asfamc_dir / "cmu-via-cyrochak-CSCI-4611/55.asf")
    mo = acclaim.read_amc(asfamc_dir / "cmu-via-cyrochak-CSCI-4611/55_27.amc", sk)
    return sk, mo.select(slice(0, 5003, 250))


@pytest.mark.shared
def test_attachments_on_subject_sized_bones_in_every_frame(subject):
    """Sized to the subject, both sides, in posed frames: the attachment point (carried by
    AnatomyPoses) stays within 1 cm x scale of its bone's world surface."""
    from musclemotion.kinematics import forward_kinematics
    sk, mo = subject
    cal = calibrate(sk)
    anat = pose_anatomy(sk, forward_kinematics(sk, mo, units="m"), cal)
    meshes = bone_meshes(cal)
    pts = _table_points()
    frames = [0, anat.n_frames // 2, anat.n_frames - 1]
    for side in SIDES:
        mir = M.MIRROR if side == "left" else np.eye(3)
        local = {b: meshes[cal.key(side, b)] for b in M.BONES if cal.key(side, b) in meshes}
        local["forearm"] = _forearm(local, cal.scale(side, "ulna"), mir)
        for _, _, _, bone, p in pts:
            mesh = local["forearm" if bone == "ulna" else bone]
            w = anat.to_world(side, bone, p)                       # [F, 3]
            o, r = anat.origin(side, bone), anat.rotation(side, bone)
            d = []
            for f in frames:
                world = type(mesh)(mesh.vertices @ r[f].T + o[f], mesh.faces, mesh.normals)
                d.append(ref_distance(w[f], world)[0])
            assert max(d) < TOL_M * max(cal.scale(side, bone), 1.0)
            np.testing.assert_allclose(d, d[0], atol=1e-9)             # rigid
            # the mesh is the model mesh scaled (and mirrored on the left)
        hum = local["humerus"]
        ext = hum.vertices @ (mir @ np.array([0.0, 1.0, 0.0]))
        assert np.ptp(ext) == pytest.approx(cal.scale(side, "humerus") * np.ptp(
            model_bone_mesh("humerus").vertices[:, 1]), rel=1e-9)


# ------------------------------------------------------------------ shapes
def _signed_volume(m):
    v, f = np.asarray(m.vertices, dtype=float), np.asarray(m.faces)
    return np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6


@pytest.mark.parametrize("bone", PROCEDURAL_BONES)
def test_procedural_bones_are_closed_outward_smooth(bone):
    m = model_bone_mesh(bone)
    assert _signed_volume(m) > 0
    assert m.faces.min() >= 0 and m.faces.max() < len(m.vertices)
    np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1.0, atol=1e-9)


def test_recognisable_landmarks():
    hum = model_bone_mesh("humerus").vertices
    y = hum[:, 1]
    # head (a ball about the GH centre) much wider than the mid shaft; condyles at the elbow
    def width(lo, hi):
        sel = (y > lo) & (y < hi)
        return np.ptp(hum[sel][:, [0, 2]], axis=0).max()
    assert width(-0.03, 0.0) > 1.8 * width(-0.17, -0.13)
    assert width(-0.29, -0.26) > 2.0 * width(-0.17, -0.13)
    assert np.linalg.norm(hum - 0.0, axis=1).min() > 0.015          # GH inside the head
    ulna = model_bone_mesh("ulna").vertices
    top = ulna[np.argmax(ulna[:, 1])]
    assert top[1] > 0.015 and top[0] < -0.005                        # olecranon behind
    clav = model_bone_mesh("clavicle").vertices
    assert np.ptp(clav[:, 2]) == pytest.approx(0.1355, abs=0.02)     # SC to AC
    scap = model_bone_mesh("scapula").vertices
    assert scap[:, 0].max() > 0.005                                   # coracoid reaches forward
    assert scap[:, 1].min() < -0.14                                   # inferior angle
    ribs = model_bone_mesh("thorax").vertices
    assert np.ptp(ribs[:, 2]) > 0.2 and abs(ribs[:, 2].mean()) < 0.01  # symmetric rib cage


@pytest.mark.shared
def test_mocap_bone_meshes_follow_the_bones(subject):
    from musclemotion.kinematics import rest_pose
    sk, _ = subject
    meshes = mocap_bone_meshes(sk)
    for name in ("root", "lfemur", "rfemur", "ltibia", "rtibia", "lfoot", "rfoot", "head",
                 "lowerneck", "upperneck"):
        assert name in meshes
    rest = rest_pose(sk, units="m")
    for name in ("lfemur", "rtibia"):
        j = rest.index(name)
        world = meshes[name].vertices @ rest.axes[0, j].T + rest.starts[0, j]
        d = rest.ends[0, j] - rest.starts[0, j]
        proj = (world - rest.starts[0, j]) @ (d / np.linalg.norm(d))
        assert proj.max() == pytest.approx(np.linalg.norm(d), abs=0.04)
        assert proj.min() > -0.05
        assert _signed_volume(meshes[name]) > 0
    # the pelvis sits between the hip joints
    hips = [rest.ends[0, rest.index(n)] for n in ("lhipjoint", "rhipjoint")]
    pel = meshes["root"].vertices @ rest.axes[0, 0].T + rest.starts[0, 0]
    assert pel[:, 0].min() < min(h[0] for h in hips) and pel[:, 0].max() > max(h[0] for h in hips)
    verts = vertebra_meshes(sk, 17)
    assert len(verts) == 17 and all(_signed_volume(v) > 0 for v in verts)


@pytest.mark.shared
def test_bone_parts_follow_their_joints(subject):
    from musclemotion.geometry.bones import bone_parts
    from musclemotion.kinematics import forward_kinematics
    sk, mo = subject
    poses = forward_kinematics(sk, mo, units="m")
    parts = bone_parts(sk, poses)
    names = [p.name for p in parts]
    assert len(names) == len(set(names))
    assert {"bone/thorax", "bone/right/humerus", "bone/left/scapula", "bone/spine/0",
            "bone/spine/16"} <= set(names)
    cal = calibrate(sk)
    # an anatomical femur and pelvis (when the anatomy has them) replace the mocap ones
    for side, bone, mocap in (("left", "femur", "bone/lfemur"), ("", "pelvis", "bone/root")):
        if (side, bone) in cal.mounts:
            assert f"bone/{side}/{bone}".replace("//", "/") in names and mocap not in names
        else:
            assert mocap in names
    anat = pose_anatomy(sk, poses)
    for p in parts:
        assert p.layer == "bones" and p.tissue == "bone"
        assert p.translation.shape == (poses.n_frames, 3)
        if p.joint:
            j = poses.index(p.joint)
            # rigid on its joint: the part's pose relative to the joint never changes
            rel = np.swapaxes(poses.rotations[:, j], 1, 2) @ p.rotation
            np.testing.assert_allclose(rel, np.broadcast_to(rel[0], rel.shape), atol=1e-9)
            off = np.einsum("fji,fj->fi", poses.rotations[:, j],
                            p.translation - poses.starts[:, j])
            np.testing.assert_allclose(off, np.broadcast_to(off[0], off.shape), atol=1e-9)
    hum = parts[names.index("bone/right/humerus")]
    w = hum.world_vertices(3)
    want = hum.mesh.vertices @ anat.rotation("right", "humerus")[3].T + anat.origin(
        "right", "humerus")[3]
    np.testing.assert_allclose(w, want, atol=1e-12)


@pytest.mark.shared
@pytest.mark.parametrize("bone", ["radius", "humerus"])
def test_das3_table_is_what_the_fit_script_gives(anatomy_dir, bone):
    """``das3_to_holzbaur.json`` is reproducible from the shared data by its script."""
    import importlib.util
    from importlib import resources

    from musclemotion.anatomy.das3 import das3_affine
    path = resources.files("musclemotion").joinpath("data/anatomy/fit_das3_to_holzbaur.py")
    spec = importlib.util.spec_from_file_location("fit_das3", str(path))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mat, t = mod.fit_bone(anatomy_dir, bone, mod.holzbaur_points(anatomy_dir)[bone])
    want_m, want_t = das3_affine(bone)
    np.testing.assert_allclose(mat, want_m, atol=2e-4)
    np.testing.assert_allclose(t, want_t, atol=2e-4)


@pytest.mark.shared
def test_profile_table_is_what_the_measurement_gives(anatomy_dir):
    from musclemotion.geometry.bones import bone_profiles, measure_das3_profiles
    got = measure_das3_profiles(anatomy_dir)["bones"]
    assert set(got) <= set(bone_profiles()["bones"])
    for bone in got:                 # (the leg bones' "pieces" are not measured)
        prof = bone_profiles()["bones"][bone]
        np.testing.assert_allclose(got[bone]["radii_m"], prof["radii_m"], atol=2e-5)
        np.testing.assert_allclose(got[bone]["t_m"], prof["t_m"], atol=2e-5)


def test_scapula_lies_on_the_back_of_the_rib_cage():
    """At the model's rest pose the scapula rests on the rib cage, not inside it: no
    vertex deeper than 8 mm inside the rib-cage envelope (radius at its height and angle)."""
    from musclemotion.geometry.bones import _envelope, bone_profiles, scapula_mesh
    v = scapula_mesh().vertices + M.sc_in_thorax() + M.ac_in_clavicle()
    prof = bone_profiles()["bones"]["thorax"]
    c = np.array(prof["centres_m"])
    cen = np.column_stack([np.interp(v[:, 1], prof["t_m"], c[:, 0]),
                           -np.interp(v[:, 1], prof["t_m"], c[:, 1])])
    phi = np.arctan2(-(v[:, 2] - cen[:, 1]), v[:, 0] - cen[:, 0])
    env = _envelope(prof, v[:, 1], phi)
    depth = (np.linalg.norm(env[:, [0, 2]] - cen, axis=1)
             - np.linalg.norm(v[:, [0, 2]] - cen, axis=1))
    assert depth.max() < 0.008
    assert np.mean(v[:, 0]) < -0.03                      # on the back


# ------------------------------------------------------------------ leg bones, any new bone
LEG_BONES = ("pelvis", "femur", "patella", "tibia", "talus", "calcaneus", "toes")
#: LaiUhlrich2022 bodies and our bones
LAI_BODIES = {"pelvis": "pelvis", "femur_r": "femur", "patella_r": "patella",
              "tibia_r": "tibia", "talus_r": "talus", "calcn_r": "calcaneus", "toes_r": "toes"}


@pytest.mark.parametrize("bone", LEG_BONES)
def test_leg_bones_have_closed_outward_meshes(bone):
    from musclemotion.geometry.bones import has_model_mesh

    assert has_model_mesh(bone)
    m = model_bone_mesh(bone)
    assert _signed_volume(m) > 0 and len(m.faces) > 100
    assert m.faces.min() >= 0 and m.faces.max() < len(m.vertices)
    np.testing.assert_allclose(np.linalg.norm(m.normals, axis=1), 1.0, atol=1e-9)


def test_pelvis_is_whole_and_symmetric():
    v = model_bone_mesh("pelvis").vertices
    assert v[:, 2].max() > 0.1 and v[:, 2].min() < -0.1            # both iliac wings
    mirrored = v * np.array([1.0, 1.0, -1.0])
    d = surface_distance(mirrored[::7], model_bone_mesh("pelvis"))
    assert d.max() < 1e-9


@pytest.mark.shared
def test_leg_attachments_near_the_leg_bones(anatomy_dir):
    """LaiUhlrich2022's origins and insertions (its frames are the leg bones' frames)
    lie on or near our estimated bones: 90 % within 9 mm, all within 12 mm, except the
    psoas origin on the lumbar spine (on OpenSim's pelvis body, not the pelvic bone)."""
    meshes = {b: model_bone_mesh(b) for b in LEG_BONES}
    d = []
    with open(anatomy_dir / "lower_limb" / "muscle_path_points.csv", newline="") as fh:
        for r in csv.DictReader(fh):
            if r["source_model"] != "laiuhlrich2022" or r["path_kind"] not in (
                    "origin", "insertion") or (r["muscle_key"], r["path_kind"]) == (
                    "psoas", "origin"):
                continue
            p = np.array([float(r["x_m"]), float(r["y_m"]), float(r["z_m"])])
            d.append(ref_distance(p, meshes[LAI_BODIES[r["body"]]])[0])
    d = np.array(d)
    assert len(d) >= 70
    assert np.quantile(d, 0.9) < 0.009 and d.max() < 0.012


def _with_mounts(cal, extra):
    from dataclasses import replace
    return replace(cal, mounts={**cal.mounts, **extra})


def _mount_like(mount, joint, **kw):
    from dataclasses import replace
    return replace(mount, joint=joint, **kw)


def test_a_new_bone_gets_a_mesh_from_the_table(monkeypatch):
    """Data-driven: a bone only the profile table knows gets a mesh, sized and mirrored
    per side; a mounted bone without any mesh is left out."""
    import musclemotion.geometry.bones as B
    from musclemotion.acclaim import read_asf
    from musclemotion.sample import sample_paths

    table = B.bone_profiles()
    piece = {"type": "ellipsoid", "centre": [0.01, -0.05, 0.02],
             "axes_m": [[0.01, 0, 0], [0, 0.03, 0], [0, 0, 0.015]]}
    fake = {**table, "bones": {**table["bones"], "hyoid": {"pieces": [piece]}}}
    monkeypatch.setattr(B, "bone_profiles", lambda: fake)
    sk = read_asf(sample_paths()[0])
    cal = calibrate(sk)
    hum_r, hum_l = cal.mounts[("right", "humerus")], cal.mounts[("left", "humerus")]
    cal = _with_mounts(cal, {("right", "hyoid"): _mount_like(hum_r, hum_r.joint, scale=1.5),
                             ("left", "hyoid"): _mount_like(hum_l, hum_l.joint, scale=1.5),
                             ("right", "mystery"): hum_r})
    meshes = bone_meshes(cal)
    assert ("right", "mystery") not in meshes
    right, left = meshes[("right", "hyoid")], meshes[("left", "hyoid")]
    np.testing.assert_allclose(right.vertices.mean(0), 1.5 * np.array([0.01, -0.05, 0.02]),
                               atol=1e-4)
    np.testing.assert_allclose(left.vertices, right.vertices * [1.0, 1.0, -1.0], atol=1e-12)
    assert _signed_volume(left) > 0 and _signed_volume(right) > 0
    with pytest.raises(MusclemotionError, match="unknown type"):
        B.pieces_mesh([{"type": "cone"}])


def test_anatomical_leg_bones_replace_the_mocap_ones():
    """The leg frames' meshes are drawn, the mocap femur, tibia, foot, toes and pelvis
    (root) meshes are not; the skull (no anatomical bone) keeps its mocap mesh."""
    from musclemotion.acclaim import read_amc, read_asf
    from musclemotion.geometry.bones import bone_parts
    from musclemotion.kinematics import forward_kinematics
    from musclemotion.sample import sample_paths

    asf, amc = sample_paths()
    sk = read_asf(asf)
    poses = forward_kinematics(sk, read_amc(amc, sk).select(slice(0, 5)), units="m")
    cal = calibrate(sk)
    parts = bone_parts(sk, poses, pose_anatomy(sk, poses, cal))
    names = {p.name for p in parts}
    want = {"bone/pelvis"} | {f"bone/{s}/{b}" for s in ("left", "right")
                              for b in LEG_BONES if b != "pelvis"}
    assert want <= names and "bone/head" in names
    for mocap in ("root", "lfemur", "rfemur", "ltibia", "rtibia", "lfoot", "rfoot"):
        assert f"bone/{mocap}" not in names
    femur = next(p for p in parts if p.name == "bone/right/femur")
    assert femur.joint == "rfemur"
    np.testing.assert_allclose(femur.mesh.vertices,
                               model_bone_mesh("femur").vertices
                               * cal.mounts[("right", "femur")].scale, atol=1e-12)
