"""Body regions of the muscle table (``region``): parsing, inference, the states' and the
table's region column, and the ``--region`` filters of ``muscles`` and ``plot``."""

from __future__ import annotations

import csv
import re

import numpy as np
import pytest

from musclemotion.cli.main import main
from musclemotion.errors import MusclemotionError
from musclemotion.muscles import muscle_states
from musclemotion.muscles import table as table_mod
from musclemotion.muscles.table import (
    DEFAULT_TABLE,
    REGIONS,
    infer_region,
    load_muscle_table,
    parse_muscle_table,
)
from musclemotion.sample import sample_paths

ASF, AMC = (str(p) for p in sample_paths())


def _retagged(text: str, muscle: str, region: str | None) -> str:
    """The table text with ``muscle``'s ``region`` line replaced (``None``: removed)."""
    pattern = rf'(name = "{muscle}"\n)region = "[a-z]+"\n'
    assert re.search(pattern, text), muscle
    return re.sub(pattern, rf'\1region = "{region}"\n' if region else r"\1", text)


@pytest.fixture()
def trunk_pectoralis(tmp_path, monkeypatch):
    """The package's table with the pectoralis major moved to the trunk, installed as the
    default table (so the CLI uses it)."""
    path = tmp_path / "muscles.toml"
    path.write_text(_retagged(DEFAULT_TABLE.read_text(), "pectoralis_major", "trunk"))
    monkeypatch.setattr(table_mod, "DEFAULT_TABLE", path)
    return path


def test_shipped_arms_are_arms():
    t = load_muscle_table()
    assert {m.region for m in t.muscles} <= set(REGIONS)
    for name in ("deltoid", "pectoralis_major", "biceps_long"):
        assert t.muscle(name).region == "arms"
    assert t.in_regions(list(REGIONS)) == t.names
    assert t.in_regions(["arms"]) == tuple(m.name for m in t.muscles if m.region == "arms")
    assert t.in_regions(["legs", "trunk"]) == tuple(m.name for m in t.muscles
                                                    if m.region != "arms")
    # every leg muscle of the table lies on a leg bone (what the inference would say)
    for m in t.muscles:
        if m.region == "legs":
            assert infer_region({p.bone for sg in m.segments for p in sg.points}) == "legs"


def test_region_inferred_from_the_bones_when_absent():
    text = DEFAULT_TABLE.read_text()
    t = parse_muscle_table(_retagged(_retagged(text, "pectoralis_major", None), "deltoid",
                                     None))
    # both insert on the humerus: arms
    assert t.muscle("pectoralis_major").region == "arms" == t.muscle("deltoid").region
    assert infer_region({"pelvis", "femur"}) == "legs"
    assert infer_region({"pelvis", "thorax"}) == "trunk"
    assert infer_region({"thorax", "humerus"}) == "arms"
    assert infer_region({"tibia", "humerus"}) == "legs"


def test_bad_region_says_where():
    text = _retagged(DEFAULT_TABLE.read_text(), "deltoid", "neck")
    with pytest.raises(MusclemotionError) as exc:
        parse_muscle_table(text, "bad.toml")
    assert "region must be one of" in str(exc.value)
    assert exc.value.line is not None
    assert 'name = "deltoid"' in text.splitlines()[exc.value.line - 1]
    with pytest.raises(MusclemotionError, match="unknown region"):
        load_muscle_table().in_regions(["neck"])


def test_states_and_table_carry_the_region(trunk_pectoralis):
    from musclemotion.acclaim import read_amc, read_asf

    sk = read_asf(ASF)
    mo = read_amc(AMC, sk)
    table = load_muscle_table()                  # the retagged one
    st = muscle_states(sk, mo, frames=slice(0, 10), table=table)
    pec = [k for k, key in enumerate(st.keys) if key[1] == "pectoralis_major"]
    trunk = [k for k, key in enumerate(st.keys) if table.muscle(key[1]).region == "trunk"]
    assert set(pec) <= set(trunk)
    assert st.rows(region="trunk") == trunk
    assert st.rows(side="left", region="trunk") == [k for k in trunk
                                                    if st.keys[k][0] == "left"]
    assert st.muscles_in("trunk") == tuple(dict.fromkeys(st.keys[k][1] for k in trunk))
    assert "pectoralis_major" in st.muscles_in("trunk")
    assert "pectoralis_major" not in st.muscles_in("arms")
    cols = st.to_columns()
    region = cols["region"].reshape(10, -1)
    assert np.all(region[:, pec] == "trunk")
    want = np.array([table.muscle(m).region for _, m, _ in st.keys], dtype=object)
    np.testing.assert_array_equal(region, np.broadcast_to(want, region.shape))
    assert st.select(slice(2, 4)).regions == st.regions


def _csv(path):
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def test_muscles_region_filter_keeps_exactly_that_region(tmp_path, trunk_pectoralis):
    full, trunk = tmp_path / "all.csv", tmp_path / "trunk.csv"
    assert main(["muscles", ASF, AMC, "-o", str(full), "--frames", "0:20"]) == 0
    assert main(["muscles", ASF, AMC, "-o", str(trunk), "--frames", "0:20",
                 "--region", "trunk"]) == 0
    header, rows_all = _csv(full)
    _, rows_trunk = _csv(trunk)
    r = header.index("region")
    m = header.index("muscle")
    expected = [row for row in rows_all if row[r] == "trunk"]
    assert expected and {row[m] for row in expected} == set(
        load_muscle_table().in_regions(["trunk"])) and "pectoralis_major" in {
        row[m] for row in expected}
    assert rows_trunk == expected                   # same rows, same numbers
    both = tmp_path / "both.csv"
    assert main(["muscles", ASF, AMC, "-o", str(both), "--frames", "0:20",
                 "--region", "arms,trunk"]) == 0
    assert _csv(both)[1] == [row for row in rows_all if row[r] in ("arms", "trunk")]


def test_region_errors_are_one_line(tmp_path, capsys, trunk_pectoralis, monkeypatch):
    out = tmp_path / "m.csv"
    only_arms = tmp_path / "arms.toml"             # every muscle tagged "arms": no legs
    only_arms.write_text(re.sub(r'\nregion = "[a-z]+"\n', '\nregion = "arms"\n',
                                trunk_pectoralis.read_text()))
    monkeypatch.setattr(table_mod, "DEFAULT_TABLE", only_arms)
    assert main(["muscles", ASF, AMC, "-o", str(out), "--region", "legs"]) == 2
    err = capsys.readouterr().err.strip()
    assert "no muscle there" in err and len(err.splitlines()) == 1
    monkeypatch.setattr(table_mod, "DEFAULT_TABLE", trunk_pectoralis)
    assert main(["plot", ASF, AMC, "-o", str(tmp_path / "p.png"), "--region", "trunk",
                 "--muscles", "deltoid"]) == 2
    err = capsys.readouterr().err.strip()
    assert "unknown muscle(s) deltoid in region trunk" in err and len(err.splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arms.toml", "muscles.toml"]


def test_plot_region(tmp_path, trunk_pectoralis, monkeypatch):
    drawn = {}

    def fake_plot(states, path, *, muscles=None, title=""):
        drawn["muscles"] = states.muscles if muscles is None else tuple(muscles)
        open(path, "wb").close()

    import musclemotion.render.plot as plot_mod
    monkeypatch.setattr(plot_mod, "plot_muscles", fake_plot)
    assert main(["plot", ASF, AMC, "-o", str(tmp_path / "p.png"), "--frames", "0:20",
                 "--region", "trunk"]) == 0
    assert set(drawn["muscles"]) == set(load_muscle_table().in_regions(["trunk"]))
    assert "pectoralis_major" in drawn["muscles"]
    assert main(["plot", ASF, AMC, "-o", str(tmp_path / "p.png"), "--frames", "0:20",
                 "--region", "arms"]) == 0
    assert "pectoralis_major" not in drawn["muscles"] and "deltoid" in drawn["muscles"]
    assert set(drawn["muscles"]) == set(load_muscle_table().in_regions(["arms"]))
