"""BVH export: re-read with bvhio and with an independent float64 BVH evaluator.

The Blender import test runs only where Blender is available: either ``bpy`` importable
in this venv (``pip install bpy``) or a ``blender`` binary on PATH (e.g. Debian
``apt-get install blender``); then ``.venv/bin/pytest tests/test_bvh.py -k blender``.
"""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from conftest import skip_unless_required
from kin_reference import shared_pairs_if_present
from musclemotion.errors import MusclemotionError
from musclemotion.export.bvh import format_bvh, write_bvh
from musclemotion.kinematics import forward_kinematics
from musclemotion.skeleton import Skeleton, Units
from test_kinematics import random_motion, random_skeleton


# ------------------------------------------------ an independent float64 BVH evaluator
def _rot(axis, deg):
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    return {"X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def read_bvh(text):
    """Parse BVH text -> (joints, frame_time, data); joints: dicts in file order."""
    toks = text.split()
    pos = 0
    joints = []

    def joint(parent, name):
        nonlocal pos
        assert toks[pos] == "{"
        pos += 1
        j = {"name": name, "parent": parent, "channels": [], "end": None}
        idx = len(joints)
        joints.append(j)
        while toks[pos] != "}":
            t = toks[pos]
            if t == "OFFSET":
                j["offset"] = np.array([float(x) for x in toks[pos + 1:pos + 4]])
                pos += 4
            elif t == "CHANNELS":
                n = int(toks[pos + 1])
                j["channels"] = toks[pos + 2:pos + 2 + n]
                pos += 2 + n
            elif t == "JOINT":
                pos += 2
                joint(idx, toks[pos - 1])
            elif t == "End":
                assert toks[pos + 1] == "Site" and toks[pos + 2] == "{"
                assert toks[pos + 3] == "OFFSET"
                j["end"] = np.array([float(x) for x in toks[pos + 4:pos + 7]])
                assert toks[pos + 7] == "}"
                pos += 8
            else:
                raise AssertionError(f"unexpected token {t}")
        pos += 1

    assert toks[0] == "HIERARCHY" and toks[1] == "ROOT"
    pos = 3
    joint(-1, toks[2])
    assert toks[pos] == "MOTION" and toks[pos + 1] == "Frames:"
    n_frames = int(toks[pos + 2])
    assert toks[pos + 3:pos + 5] == ["Frame", "Time:"]
    frame_time = float(toks[pos + 5])
    data = np.array([float(x) for x in toks[pos + 6:]]).reshape(n_frames, -1)
    return joints, frame_time, data


def bvh_world(joints, data):
    """World positions of every joint (and End Site) per frame, BVH convention:
    world = world_parent @ T(offset + position channels) @ Rot(channels, first listed
    outermost)."""
    out = []
    for row in data:
        c = 0
        mats, posd, ends = [], {}, {}
        for j in joints:
            t = j["offset"].copy()
            r = np.eye(3)
            for ch in j["channels"]:
                v = row[c]
                c += 1
                if ch.endswith("position"):
                    t["XYZ".index(ch[0])] += v
                else:
                    r = r @ _rot(ch[0], v)
            if j["parent"] < 0:
                g_r, g_t = r, t
            else:
                pr, pt = mats[j["parent"]]
                g_r, g_t = pr @ r, pt + pr @ t
            mats.append((g_r, g_t))
            posd[j["name"]] = g_t
            if j["end"] is not None:
                ends[j["name"]] = g_t + g_r @ j["end"]
        out.append((posd, ends))
    return out


def assert_bvh_matches_fk(text, sk, mo, units, atol):
    joints, ft, data = read_bvh(text)
    p = forward_kinematics(sk, mo, units=units)
    assert ft == pytest.approx(1 / mo.fps, rel=1e-15)
    assert data.shape[0] == mo.n_frames
    names = [j["name"] for j in joints]
    assert set(sk.joint_names) <= set(names)
    world = bvh_world(joints, data)
    worst = 0.0
    for f, (posd, ends) in enumerate(world):
        for name, x in posd.items():
            want = (p.ends[f, p.index(name[:-4])] if name.endswith("_end")
                    else p.starts[f, p.index(name)])
            worst = max(worst, float(np.abs(x - want).max()))
        for name, x in ends.items():
            if name.endswith("_end"):
                name = name[:-4]
            worst = max(worst, float(np.abs(x - p.ends[f, p.index(name)]).max()))
    assert worst <= atol, worst
    return worst


# ------------------------------------------------ hand-made skeletons
@pytest.mark.parametrize("seed", range(4))
def test_bvh_reproduces_fk_float64(seed):
    rng = np.random.default_rng(seed)
    sk = random_skeleton(rng, n_bones=10, translations=seed % 2 == 1,
                         root_axis=("XYZ", "ZYX", "YZX", "XZY")[seed],
                         orientation=rng.uniform(-90, 90, 3))
    mo = random_motion(rng, sk, n_frames=12)
    text = format_bvh(sk, mo, units="asf")
    # 12 significant digits in the file: 1e-9 on values of a few units
    assert_bvh_matches_fk(text, sk, mo, "asf", atol=1e-9)


def test_bvh_frames_and_units(tmp_path):
    rng = np.random.default_rng(5)
    sk = random_skeleton(rng)
    sk = Skeleton(sk.name, sk.bones, sk.parents, root=sk.root, units=Units(length=0.45))
    mo = random_motion(rng, sk, n_frames=30)
    out = tmp_path / "x.bvh"
    write_bvh(sk, mo, out, frames=slice(3, 27, 4))
    text = out.read_text()
    joints, ft, data = read_bvh(text)
    assert ft == pytest.approx(4 / 120)
    sub = mo.select(slice(3, 27, 4))
    assert_bvh_matches_fk(text, sk, sub.with_fps(30), "m", atol=1e-9)
    assert not list(tmp_path.glob(".*part*")), "temporary file left behind"
    with pytest.raises(MusclemotionError):
        write_bvh(sk, mo, tmp_path / "y.bvh", frames=slice(5, 5))
    assert not (tmp_path / "y.bvh").exists()
    with pytest.raises(MusclemotionError):
        write_bvh(sk, mo, tmp_path / "y.bvh", units="cm")
    with pytest.raises(MusclemotionError):
        write_bvh(sk, mo, tmp_path / "y.bvh", frames=slice(None, None, -1))
    assert not (tmp_path / "y.bvh").exists()


def _bvhio_check(path, sk, mo, units, atol):
    bvhio = pytest.importorskip("bvhio")
    root = bvhio.readAsHierarchy(str(path))
    p = forward_kinematics(sk, mo, units=units)
    worst = 0.0
    layout = root.layout()
    seen = {j.Name for j, _, _ in layout}
    assert set(sk.joint_names) <= seen
    for f in range(mo.n_frames):
        root.loadPose(f)
        for joint, _, _ in layout:
            name = joint.Name
            want = (p.ends[f, p.index(name[:-4])] if name.endswith("_end")
                    else p.starts[f, p.index(name)])
            worst = max(worst, float(np.abs(np.array(joint.PositionWorld) - want).max()))
    assert worst <= atol, worst
    return worst


def test_bvhio_reads_hand_made(tmp_path):
    rng = np.random.default_rng(6)
    sk = random_skeleton(rng, n_bones=10, translations=True)
    sk = Skeleton(sk.name, sk.bones, sk.parents, root=sk.root, units=Units(length=0.45))
    mo = random_motion(rng, sk, n_frames=6)
    out = tmp_path / "h.bvh"
    write_bvh(sk, mo, out)
    # bvhio computes in float32 (PyGLM vec3/quat): ~1e-7 relative
    _bvhio_check(out, sk, mo, "m", atol=1e-6)


# ------------------------------------------------ shared files
PAIRS = shared_pairs_if_present()
#: a spread of skeleton kinds for the (slow, pure-Python) bvhio check
BVHIO_PICK = ("55_27", "02_01_walk", "HDM_bd_throwBasketball_001_120", "walking", "test",
              "135_06-martialArts", "01_01")


def _read(asf, amc):
    acclaim = pytest.importorskip("musclemotion.acclaim")
    sk = acclaim.read_asf(asf)
    return sk, acclaim.read_amc(amc, sk, allow_nan=True)


@pytest.mark.shared
@pytest.mark.parametrize("pair", PAIRS or [None],
                         ids=[f"{a.stem}+{b.stem}" for a, b in PAIRS] or ["no-shared-data"])
def test_bvh_float64_on_shared(pair, asfamc_dir):
    if pair is None:
        pytest.skip(f"no shared pairs under {asfamc_dir}")
    sk, mo = _read(*pair)
    n = mo.n_frames
    step = max(1, n // 40)
    sel = slice(0, n, step)
    sub = mo.select(sel).with_fps(mo.fps / step)
    finite = np.all(np.isfinite(sub.values), axis=1)
    if finite.all():
        text = format_bvh(sk, mo, units="m", frames=sel)
    else:                                   # the nan-carrying re-interpolated file
        with pytest.raises(MusclemotionError, match="not finite"):
            format_bvh(sk, mo, units="m", frames=sel)
        keep = np.flatnonzero(finite)
        sub = replace(sub, values=sub.values[keep], frame_numbers=sub.frame_numbers[keep])
        text = format_bvh(sk, sub, units="m")
    assert_bvh_matches_fk(text, sk, sub, "m", atol=1e-9)


@pytest.mark.shared
@pytest.mark.parametrize("pick", BVHIO_PICK)
def test_bvhio_on_shared(pick, asfamc_dir, tmp_path):
    pairs = [p for p in PAIRS if p[1].stem == pick]
    if not pairs:
        pytest.skip(f"{pick}.amc not in the shared set at {asfamc_dir}")
    sk, mo = _read(*pairs[0])
    n = mo.n_frames
    sel = slice(0, n, max(1, n // 15))
    out = tmp_path / "s.bvh"
    write_bvh(sk, mo, out, frames=sel)
    _bvhio_check(out, sk, mo.select(sel), "m", atol=1e-6)


# ------------------------------------------------ Blender (only where it is installed)
_BLENDER_SCRIPT = r"""
import sys, bpy
path = sys.argv[sys.argv.index("--") + 1]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_anim.bvh(filepath=path, global_scale=1.0, use_fps_scale=False,
                        update_scene_fps=False, update_scene_duration=True,
                        axis_forward="-Z", axis_up="Y")
arm = [o for o in bpy.data.objects if o.type == "ARMATURE"][0]
print("BONES", len(arm.data.bones), "FRAMES", int(bpy.context.scene.frame_end))
"""


def _blender_runner():
    try:
        import bpy  # noqa: F401
        return [sys.executable, "-c"]
    except ImportError:
        exe = shutil.which("blender")
        return [exe, "-b", "--python-expr"] if exe else None


def test_blender_imports_bvh(tmp_path):
    runner = _blender_runner()
    if runner is None:
        skip_unless_required("Blender not available: neither `import bpy` nor a `blender` "
                             "on PATH (run `make test-blender`)", "MUSCLEMOTION_REQUIRE_BLENDER")
    rng = np.random.default_rng(7)
    sk = random_skeleton(rng, n_bones=10)
    mo = random_motion(rng, sk, n_frames=9)
    out = tmp_path / "b.bvh"
    write_bvh(sk, mo, out)
    cmd = [*runner, _BLENDER_SCRIPT, "--", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    line = [ln for ln in res.stdout.splitlines() if ln.startswith("BONES")][-1].split()
    assert int(line[1]) == len(sk.bones) + 1 and int(line[3]) >= mo.n_frames


def test_bvhio_and_float64_on_shipped_sample(tmp_path):
    acclaim = pytest.importorskip("musclemotion.acclaim")
    from musclemotion.sample import sample_paths

    asf, amc = sample_paths()
    if not amc.is_file():
        pytest.skip(f"shipped sample not generated yet at {amc}")
    sk = acclaim.read_asf(asf)
    mo = acclaim.read_amc(amc, sk)
    out = tmp_path / "sample.bvh"
    write_bvh(sk, mo, out)
    assert_bvh_matches_fk(out.read_text(), sk, mo, "m", atol=1e-9)   # every frame
    sel = slice(0, mo.n_frames, max(1, mo.n_frames // 25))
    write_bvh(sk, mo, out, frames=sel)
    _bvhio_check(out, sk, mo.select(sel), "m", atol=1e-6)
