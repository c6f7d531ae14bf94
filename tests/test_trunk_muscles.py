"""Trunk muscles (issue 11): the shipped table's trunk section is what the generator makes
of the shared model data; the fans and trunk lines on generated and real motion; the
gait2392 lines carried into our pelvis/thorax reproduce gait2392's lumbar sweeps."""

from __future__ import annotations

import csv
import importlib.util
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from musclemotion.acclaim import read_amc, read_asf
from musclemotion.muscles import compute_muscle_states, load_muscle_table, muscle_states
from musclemotion.muscles.reference import MIRROR
from musclemotion.muscles.table import DEFAULT_TABLE
from musclemotion.sample import sample_paths

FANS = {"trapezius": 4, "latissimus_dorsi": 3, "serratus_anterior": 3}
LINES = ("erector_spinae", "external_oblique", "internal_oblique", "rectus_abdominis")


def _generator():
    path = resources.files("musclemotion").joinpath("data/muscles/trunk_from_models.py")
    spec = importlib.util.spec_from_file_location("trunk_from_models", str(path))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_shipped_trunk_section_is_the_generators_output(anatomy_dir):
    gen = _generator()
    text = DEFAULT_TABLE.read_text(encoding="utf-8")
    assert gen.shipped_section(text) == gen.trunk_section(anatomy_dir)
    # and the generator's replacement leaves the rest of the table alone
    assert gen.replace_section(text, gen.trunk_section(anatomy_dir)) == text


def test_trunk_muscles_in_the_table():
    table = load_muscle_table()
    for name, n in FANS.items():
        m = table.muscle(name)
        assert m.kind == "multi_attachment" and m.region == "trunk"
        assert len(m.segments) >= n
        assert m.control_surface == "thorax_ellipsoid" and m.control_points >= 2
        assert all(sg.points[0].bone == "thorax" for sg in m.segments)
    for name in LINES:
        m = table.muscle(name)
        assert m.kind == "fusiform" and m.region == "trunk"
        want = {"pelvis", "thorax" if name == "rectus_abdominis" else "torso"}
        assert {p.bone for p in m.segments[0].points} == want
    ra = table.muscle("rectus_abdominis")
    assert "ESTIMATE" in ra.source and "ESTIMATE" in ra.note
    assert table.muscle("biceps_long").region == "arms"


# ------------------------------------------------------------------ gait2392 lumbar sweeps
def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


class _Lumbar:
    """Our pelvis fixed at the world origin; our torso turned about its origin (gait2392's
    lumbar joint, ``model.lumbar_in_pelvis()``) by ``rot[F]`` (the back joint's body-fixed
    rotation)."""

    def __init__(self, rot: np.ndarray) -> None:
        from musclemotion.anatomy import model

        self.n_frames = len(rot)
        self.fps = 120.0
        self.rot = rot
        self.origin = model.lumbar_in_pelvis()

    def to_world(self, side, bone, points):
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        if side == "left" and bone not in ("thorax", "pelvis", "torso"):
            pts = pts @ MIRROR
        if bone == "torso":
            return np.einsum("fij,pj->fpi", self.rot, pts) + self.origin
        # the pelvis, and other bones (the table's wrap surfaces on the arm, unused here)
        return np.broadcast_to(pts, (self.n_frames, *pts.shape)).copy()


def _lumbar_reference(anatomy_dir):
    out: dict[tuple[str, str], dict[float, float]] = {}
    path = anatomy_dir / "reference" / "trunk_lumbar_sweeps.csv"
    with open(path, newline="", encoding="utf-8") as fh:
        for r in csv.DictReader(line for line in fh if not line.startswith("#")):
            out.setdefault((r["coordinate"], r["muscle_key"]), {})[float(r["angle_deg"])] = \
                float(r["length_ratio_to_0deg"])
    return out


def test_shipped_lumbar_joint_is_the_fit(anatomy_dir):
    from musclemotion.anatomy import model

    gen = _generator()
    k, t, _ = gen.pelvis_fit(anatomy_dir)
    np.testing.assert_array_equal(model.lumbar_in_pelvis(), gen.lumbar_in_pelvis(k, t))
    np.testing.assert_array_equal(model.lumbar_in_pelvis(), gen.shipped_lumbar_in_pelvis())


@pytest.mark.parametrize("coordinate", ["lumbar_extension", "lumbar_bending",
                                        "lumbar_rotation"])
def test_trunk_lines_reproduce_gait2392_lumbar_sweeps(coordinate, anatomy_dir):
    """In model space (pelvis still, torso turned about the lumbar joint as gait2392's
    back joint turns it) our erector spinae and obliques change length as gait2392's:
    the points are gait2392's carried by one similarity (and the lumbar joint's z set to
    the midline, 0.9 mm: 1.5e-3 in bending), so the ratios agree to 2e-3."""
    ref = _lumbar_reference(anatomy_dir)
    angles = sorted(ref[(coordinate, "erector_spinae")])
    axis = {"lumbar_extension": _rz, "lumbar_bending": _rx, "lumbar_rotation": _ry}[coordinate]
    rot = np.stack([axis(np.deg2rad(a)) for a in angles])
    table = load_muscle_table().only(["erector_spinae", "external_oblique", "internal_oblique"])
    st = compute_muscle_states(_Lumbar(rot), _Lumbar(np.eye(3)[None]), table, sides=("right",))
    i0 = angles.index(0.0)
    for m in ("erector_spinae", "external_oblique", "internal_oblique"):
        L = st.length_m[:, st.row("right", m, 0)]
        want = np.array([ref[(coordinate, m)][a] for a in angles])
        np.testing.assert_allclose(L / L[i0], want, atol=2e-3, err_msg=m)


# ------------------------------------------------------------------ on motion
def _inside_depth(points, centre, axes, radii):
    """Approximate depth (m) of points inside an ellipsoid (0 outside): (1 - rho) x the
    smallest semi-axis, rho = the normalised radius."""
    loc = np.einsum("...i,...ij->...j", points - centre, axes) / radii
    rho = np.linalg.norm(loc, axis=-1)
    return np.maximum(1.0 - rho, 0.0) * radii.min()


def _dense(path, n=8):
    """``[F, n (P - 1), 3]`` points at n steps along every leg of polylines [F, P, 3]."""
    t = np.linspace(0.0, 1.0, n, endpoint=False)[None, None, :, None]
    a, b = path[:, :-1, None], path[:, 1:, None]
    return (a + t * (b - a)).reshape(path.shape[0], -1, 3)


def _check_motion(sk, mo, max_step_m):
    from musclemotion.anatomy import calibrate, pose_anatomy
    from musclemotion.kinematics import forward_kinematics

    st = muscle_states(sk, mo)
    anat = pose_anatomy(sk, forward_kinematics(sk, mo, units="m"), calibrate(sk))
    table = load_muscle_table()
    surf = table.surfaces["thorax_ellipsoid"]
    deep = []
    for side in ("right", "left"):
        d = MIRROR if side == "left" else np.eye(3)
        c = anat.to_world("", "thorax", d @ surf.centre)                       # [F, 3]
        tips = anat.to_world("", "thorax", (surf.centre + (surf.axes * surf.radii_m).T) @ d)
        vec = tips - c[:, None]
        radii = np.linalg.norm(vec, axis=-1)                                   # [F, 3]
        axes = np.swapaxes(vec / radii[..., None], 1, 2)                       # columns
        for name in (*FANS, *LINES):
            for sg in table.muscle(name).segments:
                k = st.row(side, name, sg.index)
                L = st.length_m[:, k]
                assert np.all(np.isfinite(L)) and np.all(L > 0)
                np.testing.assert_allclose(st.volume_m3[:, k], st.volume_m3[0, k], rtol=1e-9)
                assert np.abs(np.diff(L)).max() < max_step_m, (side, name, sg.index)
                if name in FANS:
                    pts = np.swapaxes(_dense(st.paths[(side, name, sg.index)]), 0, 1)
                    depth = _inside_depth(pts, c[None], axes[None], radii[None])
                    deep.append((depth > 0.005).mean())
    return st, float(np.mean(deep))


def test_trunk_muscles_on_the_sample():
    sk = read_asf(sample_paths()[0])
    mo = read_amc(sample_paths()[1], sk)
    st, deep = _check_motion(sk, mo, 0.02)
    assert deep < 0.01, f"{deep:.1%} of fan path points > 5 mm inside the thorax ellipsoid"
    # the latissimus stretches when the arm is raised (shoulder flexion at 5 s)
    k = st.row("right", "latissimus_dorsi", 1)
    assert st.length_m[:, k].max() > 1.1 * st.rest_length_m[k]


@pytest.mark.shared
@pytest.mark.parametrize("take", ["cmu-via-Visdoom-mocapPlayer/07_01-walk.amc",
                                  "cmu-via-cyrochak-CSCI-4611/05_02.amc"])
def test_trunk_muscles_on_real_takes(take, asfamc_dir):
    from shared_pairs import PAIRS

    sk = read_asf(asfamc_dir / PAIRS[take])
    mo = read_amc(asfamc_dir / take, sk)
    st, deep = _check_motion(sk, mo, 0.02 * 120.0 / mo.fps)
    assert deep < 0.01, f"{deep:.1%} of fan path points > 5 mm inside the thorax ellipsoid"
    # the arms and the spine move: the latissimus and the trunk lines change length (the
    # trapezius and serratus do not: CMU clavicles never move in the shared takes, and
    # the scapulohumeral rhythm is off in muscle_states)
    for name in ("latissimus_dorsi", "erector_spinae", "external_oblique"):
        k = st.row("right", name, 0)
        assert np.ptp(st.length_m[:, k]) > 1e-3, name


def test_generator_is_not_imported_by_the_library():
    import musclemotion.muscles as mm

    src = Path(mm.__file__).resolve().parent
    for f in src.rglob("*.py"):
        assert "trunk_from_models" not in f.read_text(encoding="utf-8"), f


# ------------------------------------------------------------------ the girdle's sweeps
def _girdle(kind: str, angles_deg: np.ndarray):
    """The Holzbaur arm with its right shoulder girdle moved as our anatomy moves it: the
    clavicle, scapula and arm turned about the SC joint (the CMU clavicle's motion:
    ``elevation`` about -x, ``protraction`` about +y), or the scapula and arm turned
    upward about the axis through GH along the scapula's x (the scapulohumeral
    rhythm's ``upward`` rotation), by ``angles_deg`` [F]."""
    from musclemotion.anatomy.calibration import axis_angle
    from musclemotion.muscles.reference import SC, ReferenceArm

    arm = ReferenceArm(np.zeros(len(angles_deg)))
    a = np.deg2rad(angles_deg)
    if kind == "upward":
        r = axis_angle(np.array([1.0, 0.0, 0.0]), -a)
        pivot, bones = arm.origin[("right", "humerus")][0], ("scapula", "humerus", "ulna",
                                                              "radius")
    else:
        axis = {"elevation": [-1.0, 0.0, 0.0], "protraction": [0.0, 1.0, 0.0]}[kind]
        r = axis_angle(np.array(axis), a)
        pivot, bones = SC, ("clavicle", "scapula", "humerus", "ulna", "radius")
    for b in bones:
        key = ("right", b)
        arm.rotation[key] = r @ arm.rotation[key]
        arm.origin[key] = pivot + np.einsum("fij,fj->fi", r, arm.origin[key] - pivot)
    return arm


def test_fans_change_length_the_way_tsm2019_says(anatomy_dir):
    """TSM2019's scapulothoracic sweeps (reference/trunk_scapulothoracic_sweeps.csv,
    +-20 deg of scapula elevation, protraction (abduction) and upward rotation) against
    our girdle moved the way our anatomy moves it (:func:`_girdle`): TSM2019 slides the
    scapula over its thorax ellipsoid, ours turns about the SC joint or GH, so only the
    direction of each part's length change is compared -- it must agree for at least 80 %
    of the parts TSM2019 changes by more than 2 %."""
    from musclemotion.muscles.reference import ReferenceArm

    ref = {}
    path = anatomy_dir / "reference" / "trunk_scapulothoracic_sweeps.csv"
    with open(path, newline="", encoding="utf-8") as fh:
        for r in csv.DictReader(line for line in fh if not line.startswith("#")):
            ref[(r["coordinate"], float(r["offset_from_default_deg"]), r["muscle_key"])] = \
                float(r["length_ratio_to_default"])
    gen = _generator()
    parts = {name: [key for key, _ in keys] for name, _, keys in gen.FANS}
    table = load_muscle_table().only(list(parts))
    angles = np.array([0.0, -20.0, 20.0])
    agree, total = 0, 0
    for kind, coord in (("elevation", "scapula_elevation"), ("protraction", "scapula_abduction"),
                        ("upward", "scapula_upward_rot")):
        st = compute_muscle_states(_girdle(kind, angles), ReferenceArm(), table,
                                   sides=("right",))
        for name, keys in parts.items():
            for i, key in enumerate(keys):
                length = st.length_m[:, st.row("right", name, i)]
                for j, a in ((1, -20.0), (2, 20.0)):
                    want = ref[(coord, a, key)] - 1.0
                    if abs(want) <= 0.02:
                        continue
                    total += 1
                    agree += np.sign(length[j] / length[0] - 1.0) == np.sign(want)
    assert total >= 40
    assert agree >= 0.8 * total, f"{agree} of {total}"


def test_side_push_goes_round_one_side():
    """A chord through the middle of a sphere: "side" puts every control point on the
    surface on one side (none inside, all within a half-space), "radial" scatters them."""
    from musclemotion.muscles.multi_attachment import control_points

    centre = np.zeros((1, 3))
    axes = np.eye(3)[None]
    radii = np.full((1, 3), 0.1)
    o = np.array([[-0.2, 0.001, 0.0]])
    q = np.array([[0.2, -0.001, 0.0]])
    side = control_points(o, q, 9, centre, axes, radii, "side")[0]
    np.testing.assert_allclose(np.linalg.norm(side, axis=1)[2:-2], 0.1, rtol=1e-9)
    assert np.all(np.sign(side[2:-2, 1]) == np.sign(side[4, 1]))     # the pushed ones

    def deepest(ctrl):
        path = np.vstack([o, ctrl, q])[None]
        return np.linalg.norm(_dense(path, 20)[0], axis=1).min()

    assert deepest(side) > 0.095                 # the polyline stays within 5 mm of outside
    radial = control_points(o, q, 9, centre, axes, radii, "radial")[0]
    assert deepest(radial) < 0.05                # radial pushing cuts through the middle


def _states_at(sk, poses):
    from musclemotion.anatomy import anatomical_rest_pose, calibrate, pose_anatomy
    cal = calibrate(sk)
    return compute_muscle_states(pose_anatomy(sk, poses, cal), anatomical_rest_pose(sk, cal),
                                 None, fps=poses.fps, times_s=poses.times_s,
                                 frame_numbers=poses.frame_numbers)


def test_cones_no_wider_than_long_and_only_the_shortened_bounded():
    """A cone's base radius is at most half its length
    (:data:`~musclemotion.muscles.multi_attachment.MAX_RADIUS_PER_LENGTH`).  At the ASF
    rest pose no cone is at that bound (its volume is the one it keeps in every pose); at
    the skin's A-pose bind, whose clavicles turn the scapulae down, the serratus
    anterior's superior slip is shortened and drawn at the bound, with that smaller
    cone's volume; the other cones keep theirs."""
    from musclemotion.kinematics import rest_pose
    from musclemotion.skin.bind import bind_pose

    sk = read_asf(sample_paths()[0])
    rest = _states_at(sk, rest_pose(sk, units="m"))
    bind = _states_at(sk, bind_pose(sk)[0])
    cone = np.flatnonzero([k == "multi_attachment" for k in rest.kinds])
    for st in (rest, bind):
        r, ell = st.radius_a_m[0, cone], 2.0 * st.half_length_m[0, cone]
        assert np.all(r <= 0.5 * ell * (1 + 1e-12))
        np.testing.assert_allclose(st.volume_m3[0, cone], np.pi * r ** 2 * ell / 3, rtol=1e-12)
    # at rest: the uncapped cone of its volume (v = pi r^2 l / 3 with r < l / 2)
    assert np.all(rest.radius_a_m[0, cone] < 0.5 * 2.0 * rest.half_length_m[0, cone])
    capped = []
    for side in ("right", "left"):
        k = rest.row(side, "serratus_anterior", 0)
        assert bind.half_length_m[0, k] < 0.8 * rest.half_length_m[0, k]
        assert bind.radius_a_m[0, k] == pytest.approx(bind.half_length_m[0, k], rel=1e-12)
        assert bind.volume_m3[0, k] < 0.5 * rest.volume_m3[0, k]
        capped.append(k)
    # (the sample: 61 % of its rest chord, 23 % of its volume); every other cone keeps its
    # volume and stays narrower (r / l at most 0.27)
    others = np.setdiff1d(cone, capped)
    assert np.all(bind.radius_a_m[0, others] < 0.3 * 2.0 * bind.half_length_m[0, others])
    np.testing.assert_allclose(bind.volume_m3[0, others], rest.volume_m3[0, others], rtol=1e-9)
