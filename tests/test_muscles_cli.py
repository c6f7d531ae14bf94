"""The ``muscles`` and ``plot`` commands and the table writers, on the shipped sample."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from musclemotion.acclaim import read_amc, read_asf
from musclemotion.cli.main import main
from musclemotion.muscles import TABLE_COLUMNS, load_muscle_table, muscle_states
from musclemotion.muscles.states import ARM_MUSCLES, LEG_MUSCLES, TRUNK_MUSCLES
from musclemotion.sample import sample_paths

ASF, AMC = (str(p) for p in sample_paths())


def _sample():
    sk = read_asf(ASF)
    return sk, read_amc(AMC, sk)


@pytest.fixture(scope="module")
def sample():
    return _sample()


def _read_csv(path):
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def test_muscles_csv_matches_the_api(tmp_path, sample, capsys):
    sk, mo = sample
    out = tmp_path / "m.csv"
    assert main(["muscles", ASF, AMC, "-o", str(out), "--frames", "30:90"]) == 0
    assert "wrote" in capsys.readouterr().out
    header, rows = _read_csv(out)
    assert tuple(header) == TABLE_COLUMNS
    st = muscle_states(sk, mo, frames=slice(30, 90))
    assert len(rows) == 60 * len(st.keys)
    # frame numbers are the file's, times count from the take's first frame
    assert int(rows[0][0]) == int(mo.frame_numbers[30])
    assert float(rows[0][1]) == pytest.approx(30 / mo.fps, abs=1e-9)
    for r in (0, 17, len(rows) - 1):
        f, k = divmod(r, len(st.keys))
        side, muscle, seg = st.keys[k]
        assert rows[r][2:6] == [side, muscle, st.row_regions[k], str(seg)]
        for c, name in enumerate(TABLE_COLUMNS[6:], start=6):
            assert float(rows[r][c]) == pytest.approx(getattr(st, name)[f, k], rel=1e-9,
                                                      abs=1e-15)
    sides = {r[2] for r in rows}
    muscles = {r[3] for r in rows}
    assert sides == {"left", "right"}
    # the sample has CMU-style arms and legs: every muscle of the table
    assert muscles == set(load_muscle_table().names)
    assert {"brachialis", "deltoid", "rectus_femoris", "gluteus_maximus"} <= muscles
    assert muscles == set(ARM_MUSCLES) | set(LEG_MUSCLES) | set(TRUNK_MUSCLES)


def test_muscles_parquet_and_activation(tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    out = tmp_path / "m.parquet"
    assert main(["muscles", ASF, AMC, "-o", str(out), "--frames", "0:20",
                 "--activation", "biceps_long=0.7", "--activation", "left:deltoid=0.2"]) == 0
    t = pq.read_table(out).to_pydict()
    assert tuple(t) == TABLE_COLUMNS
    act = np.array(t["activation"])
    muscle = np.array(t["muscle"])
    side = np.array(t["side"])
    assert np.all(act[muscle == "biceps_long"] == 0.7)
    assert np.all(act[(muscle == "deltoid") & (side == "left")] == 0.2)
    assert not np.all(act[(muscle == "deltoid") & (side == "right")] == 0.2)
    rows = 2 * sum(len(m.segments) for m in load_muscle_table().muscles)   # both sides
    assert len(act) == 20 * rows


@pytest.mark.parametrize("args, needle", [
    (["-o", "{tmp}/m.txt"], "must end in .csv or .parquet"),
    (["-o", "{tmp}/input.csv"], None),
    (["-o", "{tmp}/m.csv", "--frames", "5000:"], "selects no frames"),
    (["-o", "{tmp}/m.csv", "--activation", "biceps=1"], "unknown muscle"),
    (["-o", "{tmp}/m.csv", "--activation", "biceps_long=1.5"], "[0, 1]"),
    (["-o", "{tmp}/nofolder/m.csv"], "does not exist"),
])
def test_muscles_bad_input_is_one_line_exit_2(tmp_path, capsys, args, needle):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    skeleton = ASF
    if needle is None:                      # an output that IS an input: refuse, keep it
        skeleton = str(tmp_path / "input.csv")
        (tmp_path / "input.csv").write_bytes(open(ASF, "rb").read())
        needle = "refusing to overwrite"
    assert main(["muscles", skeleton, AMC, *args]) == 2
    if skeleton != ASF:
        assert (tmp_path / "input.csv").read_bytes() == open(ASF, "rb").read()
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_plot_writes_a_figure(tmp_path, capsys):
    out = tmp_path / "p.png"
    assert main(["plot", ASF, AMC, "-o", str(out), "--frames", "0:240",
                 "--muscles", "biceps_long", "deltoid,triceps_long"]) == 0
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20000
    from matplotlib.image import imread

    img = imread(out)
    assert img.shape[0] > 500 and img.shape[1] > 800
    assert img[..., :3].std() > 0.05                   # not a blank canvas
    assert main(["plot", ASF, AMC, "-o", str(tmp_path / "p.svg"), "--frames", "0:50"]) == 0
    assert b"<svg" in (tmp_path / "p.svg").read_bytes()[:2000]


@pytest.mark.parametrize("args, needle", [
    (["-o", "{tmp}/p.gif"], "plot must end in"),
    (["-o", "{tmp}/p.png", "--muscles", "quadriceps"], "unknown muscle"),
])
def test_plot_bad_input(tmp_path, capsys, args, needle):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    assert main(["plot", ASF, AMC, *args]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1
    assert not any(tmp_path.iterdir())                 # nothing written, no temp files left
