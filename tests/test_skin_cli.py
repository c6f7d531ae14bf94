"""``musclemotion skin``: OBJ, PLY and NPZ outputs equal the library's skin; bad input is
one line and exit 2."""

from __future__ import annotations

import numpy as np
import pytest

from musclemotion.cli.main import main
from musclemotion.geometry.build import layered_muscle_states
from musclemotion.kinematics import forward_kinematics
from musclemotion.sample import sample_paths
from musclemotion.skin import bind_skin, deform_skin

ASF, AMC = (str(p) for p in sample_paths())


@pytest.fixture(scope="module")
def reference():
    """The library's skin of frames 10..13 (muscle states over the whole take, as the
    command computes them)."""
    from skin_poses import sample_take
    sk, motion = sample_take()
    poses = forward_kinematics(sk, motion, units="m")
    states = layered_muscle_states(sk, poses, poses.times_s)
    keep = np.arange(10, 14)
    return deform_skin(bind_skin(sk), poses.select(keep), states=states.select(keep))


def _read_obj(path):
    v, f = [], []
    for line in open(path, encoding="ascii"):
        if line.startswith("v "):
            v.append([float(x) for x in line.split()[1:]])
        elif line.startswith("f "):
            f.append([int(t.split("//")[0]) - 1 for t in line.split()[1:]])
    return np.array(v), np.array(f)


def test_obj_is_the_library_skin(tmp_path, reference, capsys):
    out = tmp_path / "skin.obj"
    assert main(["skin", ASF, AMC, "-o", str(out), "--frame", "12"]) == 0
    assert "wrote" in capsys.readouterr().out
    v, f = _read_obj(out)
    np.testing.assert_allclose(v, reference.vertices_m[2], atol=2e-6)
    np.testing.assert_array_equal(f, reference.faces)


def test_ply_and_npz(tmp_path, reference):
    ply = tmp_path / "skin.ply"
    assert main(["skin", ASF, AMC, "-o", str(ply), "--frame", "10"]) == 0
    data = ply.read_bytes()
    head, body = data.split(b"end_header\n", 1)
    n_v = reference.vertices_m.shape[1]
    assert f"element vertex {n_v}".encode() in head
    verts = np.frombuffer(body[:n_v * 24], dtype="<f4").reshape(n_v, 6)
    np.testing.assert_allclose(verts[:, :3], reference.vertices_m[0], atol=1e-6)
    npz = tmp_path / "skin.npz"
    assert main(["skin", ASF, AMC, "-o", str(npz), "--frames", "10:14"]) == 0
    # --frames selects the take first: the activation is estimated over those frames
    from skin_poses import sample_take
    sk, motion = sample_take()
    poses = forward_kinematics(sk, motion.select(slice(10, 14)), units="m")
    ref = deform_skin(bind_skin(sk), poses,
                      states=layered_muscle_states(sk, poses, poses.times_s))
    with np.load(npz) as d:
        np.testing.assert_allclose(d["vertices_m"], ref.vertices_m, atol=1e-6)
        np.testing.assert_allclose(d["lbs_vertices_m"], reference.lbs_vertices_m, atol=1e-6)
        np.testing.assert_allclose(d["correction_mm"], ref.correction_mm, atol=1e-3)
        assert d["frame_numbers"].tolist() == [11, 12, 13, 14]


@pytest.mark.parametrize("extra, message", [
    (["-o", "x.stl"], "must end in"),
    (["-o", "x.obj", "--frames", "0:5"], "holds one frame"),
    (["-o", "x.obj", "--frame", "99999"], "outside the motion"),
    (["-o", "x.obj", "--frame", "1", "--frames", "0:1"], "not both"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, extra, message):
    extra = [str(tmp_path / e) if e.startswith("x.") else e for e in extra]
    assert main(["skin", ASF, AMC, *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err
