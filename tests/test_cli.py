"""The command line as a user runs it: ``python -m musclemotion.cli.main ...`` in a
subprocess.  Expected numbers come from the files themselves (frame lines counted in the
text), from the Python API, or from the selection asked for."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from musclemotion.sample import sample_paths

SAMPLE_ASF, SAMPLE_AMC = (str(p) for p in sample_paths())
ONE_LINE_ERROR = re.compile(r"^[^\n]+?(:\d+)?: [^\n]+\n$")


def run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.run([sys.executable, "-m", "musclemotion.cli.main", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, env=env, timeout=300)


def frame_count(amc: str | Path) -> int:
    """Frames in an AMC file, counted independently: lines holding only an integer."""
    text = Path(amc).read_bytes().decode("latin-1")
    return sum(1 for line in text.splitlines() if line.strip().isdigit())


def assert_bad_input(proc: subprocess.CompletedProcess, file: str | Path,
                     line: bool = False) -> None:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert ONE_LINE_ERROR.match(proc.stderr), repr(proc.stderr)
    assert proc.stderr.startswith(f"{file}:"), proc.stderr
    if line:
        assert re.match(rf"^{re.escape(str(file))}:\d+: ", proc.stderr), proc.stderr


# ---------------------------------------------------------------- info


def test_info_on_the_sample() -> None:
    proc = run("info", SAMPLE_ASF, SAMPLE_AMC, "--json")
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    sk, mo = info["skeleton"], info["motion"]
    assert sk["n_bones"] == 30 and sk["n_joints"] == 31
    assert sk["units"] == {"mass": 1.0, "length": 0.45, "angle": "deg"}
    assert sk["metres_per_unit"] == pytest.approx(0.0254 / 0.45)
    assert {b["name"]: b["dof"] for b in sk["bones"]}["rradius"] == ["rx"]
    assert mo["frames"] == frame_count(SAMPLE_AMC) == 960
    assert mo["fps"] == 120.0 and mo["duration_s"] == pytest.approx(8.0)
    assert info["warnings"] == []               # the sample stays inside its limits
    text = run("info", SAMPLE_ASF, SAMPLE_AMC)
    assert text.returncode == 0
    assert "960" in text.stdout and "CMU convention" in text.stdout


def test_info_options_fps_and_scale() -> None:
    proc = run("info", SAMPLE_ASF, SAMPLE_AMC, "--json", "--fps", "60", "--scale", "0.01")
    info = json.loads(proc.stdout)
    assert info["motion"]["fps"] == 60.0
    assert info["motion"]["duration_s"] == pytest.approx(960 / 60)
    assert info["skeleton"]["metres_per_unit"] == 0.01
    assert "user" in info["skeleton"]["scale_rule"]
    only_skeleton = json.loads(run("info", SAMPLE_ASF, "--json").stdout)
    assert only_skeleton["motion"] is None


@pytest.mark.parametrize("asf,amc", [
    ("cmu-via-fairmotion/01.asf", "cmu-via-fairmotion/01_01.amc"),
    ("hdm05-via-zhangchi8620-JointLearning-HDM05/HDM_bd.asf",
     "hdm05-via-zhangchi8620-JointLearning-HDM05/HDM_bd_grabHighR_001_120.amc"),
    ("nonstd-endorphin-via-zumpchke-amcparser/skeleton.asf",
     "nonstd-endorphin-via-zumpchke-amcparser/walking.amc"),
])
def test_info_on_shared_files(asfamc_dir: Path, asf: str, amc: str) -> None:
    proc = run("info", asfamc_dir / asf, asfamc_dir / amc, "--json")
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert info["motion"]["frames"] == frame_count(asfamc_dir / amc)
    n_begin = (asfamc_dir / asf).read_bytes().lower().count(b"begin")
    assert info["skeleton"]["n_bones"] == n_begin - 1          # the hierarchy's begin
    assert 0.3 < info["skeleton"]["rest_height_m"] < 3.0


def test_info_reports_limits_as_warnings(asfamc_dir: Path) -> None:
    """CMU 01_01 moves lwrist ry outside the ASF limits (-180 0): a warning, not an error;
    the count is checked against the numbers in the file."""
    asf = asfamc_dir / "cmu-via-fairmotion/01.asf"
    amc = asfamc_dir / "cmu-via-fairmotion/01_01.amc"
    proc = run("info", asf, amc, "--json")
    assert proc.returncode == 0
    text = amc.read_bytes().decode("latin-1").splitlines()
    wrist = np.array([float(t.split()[1]) for t in text if t.startswith("lwrist ")])
    outside = int(np.sum((wrist < -180) | (wrist > 0)))
    assert outside > 0
    w = [x for x in json.loads(proc.stdout)["warnings"] if "lwrist ry" in x]
    assert len(w) == 1 and f"{outside} of {len(wrist)} frames" in w[0], w


# ---------------------------------------------------------------- convert


def api_poses(frames: slice = slice(None), units: str = "m"):
    from musclemotion.acclaim import read_amc, read_asf
    from musclemotion.kinematics import forward_kinematics

    sk = read_asf(SAMPLE_ASF)
    return forward_kinematics(sk, read_amc(SAMPLE_AMC, sk).select(frames), units=units)


@pytest.mark.parametrize("frames,sl", [("10:20", slice(10, 20)), (":5", slice(None, 5)),
                                       ("950:", slice(950, None)), ("0:", slice(0, None)),
                                       ("955:5000", slice(955, 5000))])
def test_convert_npz_frames(tmp_path: Path, frames: str, sl: slice) -> None:
    pytest.importorskip("musclemotion.export.positions", reason="positions writer not built")
    out = tmp_path / "p.npz"
    proc = run("convert", SAMPLE_ASF, SAMPLE_AMC, "-o", out, "--frames", frames)
    assert proc.returncode == 0, proc.stderr
    assert str(out) in proc.stdout
    want_idx = np.arange(960)[sl]
    with np.load(out) as z:
        assert z["positions"].shape == (len(want_idx), 31, 3)
        np.testing.assert_array_equal(z["frame_numbers"], want_idx + 1)   # file numbers 1..
        want = api_poses(sl)
        np.testing.assert_allclose(z["positions"], want.positions, atol=1e-12)
        np.testing.assert_allclose(z["rotations"], want.rotations, atol=1e-12)
        assert list(z["joint_names"]) == list(want.joint_names)
        assert str(z["units"]) == "m"


def test_convert_npz_asf_units(tmp_path: Path) -> None:
    pytest.importorskip("musclemotion.export.positions", reason="positions writer not built")
    m, a = tmp_path / "m.npz", tmp_path / "a.npz"
    assert run("convert", SAMPLE_ASF, SAMPLE_AMC, "-o", m, "--frames", ":50").returncode == 0
    assert run("convert", SAMPLE_ASF, SAMPLE_AMC, "-o", a, "--frames", ":50",
               "--units", "asf").returncode == 0
    with np.load(m) as zm, np.load(a) as za:
        assert str(za["units"]) == "asf"
        np.testing.assert_allclose(zm["positions"], za["positions"] * 0.0254 / 0.45,
                                   atol=1e-12)


def test_convert_bvh_frames_and_fps(tmp_path: Path) -> None:
    bvh = tmp_path / "x.bvh"
    proc = run("convert", SAMPLE_ASF, SAMPLE_AMC, "-o", bvh, "--frames", "100:340",
               "--fps", "60")
    assert proc.returncode == 0, proc.stderr
    text = bvh.read_text()
    assert re.search(r"^Frames:\s+240$", text, re.M)
    ft = float(re.search(r"^Frame Time:\s+(\S+)$", text, re.M).group(1))
    assert ft == pytest.approx(1 / 60)


def test_convert_csv_frames(tmp_path: Path) -> None:
    pytest.importorskip("musclemotion.export.positions", reason="positions writer not built")
    full, part = tmp_path / "full.csv", tmp_path / "part.csv"
    assert run("convert", SAMPLE_ASF, SAMPLE_AMC, "-o", full).returncode == 0
    assert run("convert", SAMPLE_ASF, SAMPLE_AMC, "-o", part,
               "--frames", "100:340").returncode == 0
    n_full = len(full.read_text().splitlines())
    n_part = len(part.read_text().splitlines())
    assert n_full - n_part == 960 - 240


def test_convert_asf_and_amc_round_trip(tmp_path: Path) -> None:
    from musclemotion.acclaim import read_amc, read_asf

    asf, amc = tmp_path / "s.asf", tmp_path / "m.amc"
    assert run("convert", SAMPLE_ASF, SAMPLE_AMC, "-o", asf).returncode == 0
    proc = run("convert", SAMPLE_ASF, SAMPLE_AMC, "-o", amc, "--frames", "480:")
    assert proc.returncode == 0, proc.stderr
    orig_sk = read_asf(SAMPLE_ASF)
    sk = read_asf(asf)
    assert sk.bone_names == orig_sk.bone_names
    mo = read_amc(amc, sk)
    orig = read_amc(SAMPLE_AMC, orig_sk)
    assert frame_count(amc) == 480
    np.testing.assert_array_equal(mo.values, orig.values[480:])


def test_convert_a_shared_file(asfamc_dir: Path, tmp_path: Path) -> None:
    asf = asfamc_dir / "cmu-via-fairmotion/01.asf"
    amc = asfamc_dir / "cmu-via-fairmotion/01_01.amc"
    out = tmp_path / "01.bvh"
    proc = run("convert", asf, amc, "-o", out, "--frames", ":600")
    assert proc.returncode == 0, proc.stderr
    assert re.search(r"^Frames:\s+600$", out.read_text(), re.M)


# ---------------------------------------------------------------- bad input


def write(path: Path, text: str | bytes) -> Path:
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


def broken_inputs(tmp: Path) -> list[tuple[str, Path, Path, bool]]:
    """(case, skeleton, motion, error has a line number) for every class of bad input."""
    asf_text = Path(SAMPLE_ASF).read_text()
    amc_lines = Path(SAMPLE_AMC).read_text().splitlines(keepends=True)
    good_asf = write(tmp / "good.asf", asf_text)
    cases = [
        ("asf bone never closed", write(tmp / "open.asf", asf_text.replace(
            "  end\n  begin\n     id 2", "  begin\n     id 2", 1)), Path(SAMPLE_AMC), True),
        ("asf hierarchy names an unknown bone", write(tmp / "hier.asf", asf_text.replace(
            "lhumerus lradius", "lhumerus nosuchbone")), Path(SAMPLE_AMC), True),
        ("asf non-number", write(tmp / "nan.asf", asf_text.replace(
            "length 7.79528", "length seven")), Path(SAMPLE_AMC), True),
        ("asf empty", write(tmp / "empty.asf", ""), Path(SAMPLE_AMC), False),
        ("asf binary", write(tmp / "bin.asf", bytes(range(256)) * 4), Path(SAMPLE_AMC),
         False),
        ("asf missing", tmp / "missing.asf", Path(SAMPLE_AMC), False),
        ("amc unknown bone", good_asf, write(tmp / "bone.amc", "".join(amc_lines).replace(
            "lfingers 0\n", "lfingerz 0\n", 1)), True),
        ("amc non-number", good_asf, write(tmp / "num.amc", "".join(amc_lines).replace(
            "rradius 0\n", "rradius x\n", 1)), True),
        ("amc too many values", good_asf, write(tmp / "many.amc", "".join(amc_lines).replace(
            "rradius 0\n", "rradius 0 0\n", 1)), True),
        ("amc frame numbers go down", good_asf, write(tmp / "order.amc", "".join(
            amc_lines[:3 + 30 * 2]) + "".join(amc_lines[3:3 + 30])), True),
        ("amc no frames", good_asf, write(tmp / "none.amc", ":FULLY-SPECIFIED\n:DEGREES\n"),
         False),
        ("amc missing", good_asf, tmp / "missing.amc", False),
    ]
    return cases


def test_every_bad_input_is_one_line_exit_2_and_no_output(tmp_path: Path) -> None:
    inputs = tmp_path / "in"
    inputs.mkdir()
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    for case, asf, amc, has_line in broken_inputs(inputs):
        bad = amc if case.startswith("amc") else asf
        proc = run("convert", asf, amc, "-o", out_dir / "o.bvh")
        try:
            assert_bad_input(proc, bad, line=has_line)
        except AssertionError as exc:
            raise AssertionError(f"{case}: {exc}") from None
        assert list(out_dir.iterdir()) == [], case     # not even a temporary file
        proc = run("info", asf, amc)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, (case, proc.stderr)
        assert ONE_LINE_ERROR.match(proc.stderr), (case, proc.stderr)


def test_bad_frame_selection(tmp_path: Path) -> None:
    out = tmp_path / "o.bvh"
    proc = run("convert", SAMPLE_ASF, SAMPLE_AMC, "-o", out, "--frames", "960:")
    assert_bad_input(proc, SAMPLE_AMC)
    assert "selects no frames" in proc.stderr
    assert not out.exists()
    for bad in ("5", "a:b", "-3:", "10:5", "1:2:3"):
        proc = run("convert", SAMPLE_ASF, SAMPLE_AMC, "-o", out, "--frames", bad)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, bad
        assert "--frames" in proc.stderr, bad
        assert not out.exists()


def test_bad_output(tmp_path: Path) -> None:
    proc = run("convert", SAMPLE_ASF, SAMPLE_AMC, "-o", tmp_path / "o.xyz")
    assert_bad_input(proc, tmp_path / "o.xyz")
    assert "unknown output kind" in proc.stderr
    proc = run("convert", SAMPLE_ASF, SAMPLE_AMC, "-o", tmp_path / "no" / "o.bvh")
    assert_bad_input(proc, tmp_path / "no" / "o.bvh")
    assert list(tmp_path.iterdir()) == []


def test_refuses_to_overwrite_an_input(tmp_path: Path) -> None:
    asf = write(tmp_path / "s.asf", Path(SAMPLE_ASF).read_bytes())
    amc = write(tmp_path / "m.amc", Path(SAMPLE_AMC).read_bytes())
    before = (asf.read_bytes(), amc.read_bytes())
    for target in (amc, asf, tmp_path / "." / "m.amc"):
        proc = run("convert", asf, amc, "-o", target)
        assert_bad_input(proc, target)
        assert "refusing to overwrite" in proc.stderr
    # through another name for the same file (a hard link)
    link = tmp_path / "link.amc"
    os.link(amc, link)
    proc = run("convert", asf, amc, "-o", link)
    assert proc.returncode == 2 and "refusing to overwrite" in proc.stderr
    assert (asf.read_bytes(), amc.read_bytes()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.amc", "m.amc", "s.asf"]


# ---------------------------------------------------------------- demo


def test_demo_writes_its_files(tmp_path: Path) -> None:
    out = tmp_path / "demo-out"
    proc = run("demo", "-o", out)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    expected = ["info.json", "demo.bvh"]
    try:
        import musclemotion.export.positions  # noqa: F401
        expected += ["demo_positions.npz", "demo_positions.csv"]
    except ImportError:
        assert "skipped positions" in proc.stdout
    for name in expected:
        assert (out / name).is_file(), name
        assert f"wrote {out / name}" in proc.stdout, name
    from musclemotion.muscles import load_muscle_table
    table = load_muscle_table()
    if "demo.png" in proc.stdout:                         # rendering available
        assert (out / "demo_legs.png").is_file()
    for region in ("legs", "trunk"):                     # a plot per region the table has
        assert (out / f"demo_muscles_{region}.png").is_file() == bool(
            table.in_regions([region]))
    info = json.loads((out / "info.json").read_text())
    assert info["motion"]["frames"] == 960
    assert re.search(r"^Frames:\s+960$", (out / "demo.bvh").read_text(), re.M)
    # every file the demo says it wrote exists; nothing else (no temporary leftovers)
    said = {Path(m) for m in re.findall(r"^wrote (\S+)", proc.stdout, re.M)}
    assert said == set(out.iterdir())


def test_demo_default_folder_is_out(tmp_path: Path) -> None:
    proc = run("demo", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "out" / "info.json").is_file()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    proc = run("demo", "-o", blocker)
    assert_bad_input(proc, blocker)


# ---------------------------------------------------------------- shared pieces


def test_parse_frames_is_a_python_slice() -> None:
    from musclemotion.cli.common import parse_frame, parse_frames

    items = list(range(10))
    for text, want in (("2:5", items[2:5]), (":3", items[:3]), ("7:", items[7:]),
                       (":", items[:]), (" 1 : 4 ", items[1:4]), ("8:100", items[8:100])):
        assert items[parse_frames(text)] == want, text
    for bad in ("", "3", "a:", "-1:", "1:-1", "5:5", "6:2", "1:2:3", "1.5:3"):
        with pytest.raises(ValueError):
            parse_frames(bad)
    assert parse_frame("0") == 0 and parse_frame("17") == 17
    for bad in ("-1", "x", "1.0", ""):
        with pytest.raises(ValueError):
            parse_frame(bad)


def test_info_warns_about_frame_gaps_and_skipped_bones(tmp_path: Path) -> None:
    lines = Path(SAMPLE_AMC).read_text().splitlines(keepends=True)
    per_frame = 30                                   # number line + root + 28 bones
    assert lines[3].strip() == "1" and lines[3 + per_frame].strip() == "2"
    head, frames = lines[:3], lines[3:]
    gap = write(tmp_path / "gap.amc", "".join(head + frames[:per_frame * 5]
                                              + frames[per_frame * 7:per_frame * 9]))
    proc = run("info", SAMPLE_ASF, gap, "--json")
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert info["motion"]["frames"] == 7
    assert any("gap" in w and "5 -> 8" in w for w in info["warnings"]), info["warnings"]
    unknown = write(tmp_path / "unknown.amc", "".join(head + frames[:per_frame * 3]).replace(
        "lthumb 0 0\n", "lthumb 0 0\nextrabone 1 2\n"))
    proc = run("info", SAMPLE_ASF, unknown)
    assert_bad_input(proc, unknown, line=True)
    proc = run("info", SAMPLE_ASF, unknown, "--json", "--skip-unknown-bones")
    assert proc.returncode == 0, proc.stderr
    assert any("extrabone" in w for w in json.loads(proc.stdout)["warnings"])


def test_allow_nan_lets_the_nan_take_through(asfamc_dir, tmp_path):
    """The shared take with `nan` is refused by default (one line naming the line) and
    converts with --allow-nan, its NaN kept in the positions of the frames it touches."""
    import numpy as np

    asf = asfamc_dir / "cmu-via-Visdoom-mocapPlayer" / "131-dance.asf"
    amc = asfamc_dir / "cmu-via-shreyabhaumik-CSCI520" / "131_04-dance-bq-N20.amc"
    out = tmp_path / "nan.npz"
    refused = run("convert", asf, amc, "-o", out)
    assert refused.returncode == 2 and ONE_LINE_ERROR.match(refused.stderr)
    assert refused.stderr.startswith(f"{amc}:55:") and "NaN" in refused.stderr
    assert not out.exists()
    ok = run("convert", asf, amc, "-o", out, "--allow-nan")
    assert ok.returncode == 0, ok.stderr
    pos = np.load(out)["positions"]
    bad = np.isnan(pos).any(axis=(1, 2))
    assert bad.any() and not bad.all()
