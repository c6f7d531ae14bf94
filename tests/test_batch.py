"""`musclemotion batch` on a real Dask LocalCluster (and a separately started scheduler
and worker): the shared CMU takes into one hive-partitioned dataset, read back with
pandas and DuckDB and compared with the single-take commands' output."""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
duckdb = pytest.importorskip("duckdb")
distributed = pytest.importorskip("distributed")

from cmu_tree import CMU_TREE, VIS, build_cmu_tree  # noqa: E402
from musclemotion.batch import BatchOptions, collect_takes, run_batch  # noqa: E402
from musclemotion.cli.main import main  # noqa: E402

TAKES = sorted(Path(r).stem for r in CMU_TREE if r.endswith(".amc"))


@pytest.fixture(scope="module")
def tree(asfamc_dir: Path, tmp_path_factory) -> Path:
    return build_cmu_tree(asfamc_dir, tmp_path_factory.mktemp("cmu"))


@pytest.fixture(scope="module")
def client():
    from musclemotion.batch import start_client

    c = start_client(2)
    yield c
    c.close()
    c.cluster.close()


@pytest.fixture(scope="module")
def single(tree: Path, tmp_path_factory) -> dict[str, tuple[object, object]]:
    """Each take through the single-take commands: (`muscles` table, `convert` npz)."""
    out = tmp_path_factory.mktemp("single")
    res = {}
    for take in TAKES:
        s = take.split("_")[0]
        asf, amc = tree / f"subjects/{s}/{s}.asf", tree / f"subjects/{s}/{take}.amc"
        assert main(["muscles", str(asf), str(amc), "-o", str(out / f"{take}.parquet")]) == 0
        assert main(["convert", str(asf), str(amc), "-o", str(out / f"{take}.npz")]) == 0
        res[take] = (pd.read_parquet(out / f"{take}.parquet"), np.load(out / f"{take}.npz"))
    return res


def files_in(ds: Path) -> dict[str, int]:
    return {p.relative_to(ds).as_posix(): p.stat().st_mtime_ns for p in ds.rglob("*")
            if p.is_file()}


def check_dataset(ds: Path, single, takes=TAKES) -> None:
    """The dataset holds exactly ``takes``, each equal to the single-take output."""
    parts = sorted(p.relative_to(ds).as_posix() for p in ds.rglob("*") if p.is_file())
    expect = sorted([f"{k}/subject={int(t.split('_')[0])}/{t}.parquet" for t in takes
                     for k in ("muscles", "joints")] + ["takes.parquet", "manifest.json"])
    assert parts == expect                                   # nothing else in the folders
    assert not (ds.parent / f".{ds.name}.tmp").exists()
    muscles = pd.read_parquet(ds / "muscles")                 # pandas: one table
    joints = pd.read_parquet(ds / "joints")
    for take in takes:
        table, npz = single[take]
        got = muscles[muscles["take"] == take]
        assert set(got["subject"].astype(int)) == {int(take.split("_")[0])}
        got = got.drop(columns=["take", "subject"]).reset_index(drop=True)
        pd.testing.assert_frame_equal(got, table, check_exact=True)
        j = joints[joints["take"] == take].reset_index(drop=True)
        pos = npz["positions"]
        assert len(j) == pos.shape[0] * pos.shape[1]
        np.testing.assert_array_equal(j[["x_m", "y_m", "z_m"]].to_numpy(),
                                      pos.reshape(-1, 3))
        assert list(j["joint"][:pos.shape[1]]) == list(npz["joint_names"])
        np.testing.assert_array_equal(j["frame"].to_numpy()[::pos.shape[1]],
                                      npz["frame_numbers"])


def test_dataset_equals_single_takes_then_resumes(tree, client, single, tmp_path):
    ds = tmp_path / "ds"
    takes = collect_takes([tree])
    assert sorted(t.take for t in takes) == TAKES and all(t.error is None for t in takes)
    result = run_batch(takes, ds, client=client, progress=False)
    assert result.count("ok") == len(TAKES) and result.count("failed") == 0
    check_dataset(ds, single)
    # DuckDB reads the hive partitions as one table; subject is a number (not '07')
    con = duckdb.connect()
    glob = f"{ds}/muscles/*/*.parquet"
    rows = con.execute(f"select subject, take, count(*) from read_parquet('{glob}', "
                       f"hive_partitioning=true) group by all order by take").fetchall()
    assert [(s, t) for s, t, _ in rows] == [(int(t.split("_")[0]), t) for t in TAKES]
    assert [n for *_, n in rows] == [len(single[t][0]) for t in TAKES]
    jn = con.execute(f"select count(*) from read_parquet('{ds}/joints/*/*.parquet', "
                     f"hive_partitioning=true) where subject = 7").fetchone()[0]
    assert jn == sum(single[t][1]["positions"].shape[0] * single[t][1]["positions"].shape[1]
                     for t in TAKES if t.startswith("07"))
    # polars (a dev dependency) too: the same rows per take and subject as DuckDB counts
    import polars as pl

    lf = pl.scan_parquet(f"{ds}/muscles/**/*.parquet", hive_partitioning=True)
    counts = lf.group_by("take").agg(pl.len(), pl.col("subject").first()).collect()
    assert {(r["take"], r["subject"], r["len"]) for r in counts.iter_rows(named=True)} \
        == {(t, s, n) for s, t, n in rows}
    # takes.parquet: one row per take, checksums of the real files
    tk = pd.read_parquet(ds / "takes.parquet").set_index("take")
    for t in TAKES:
        s = t.split("_")[0]
        amc = tree / f"subjects/{s}/{t}.amc"
        assert tk.loc[t, "amc_sha256"] == hashlib.sha256(amc.read_bytes()).hexdigest()
        assert tk.loc[t, "frames"] == single[t][1]["positions"].shape[0]
        assert tk.loc[t, "status"] == "ok" and tk.loc[t, "subject"] == int(s)
        assert tk.loc[t, "duration_s"] == pytest.approx(tk.loc[t, "frames"] / 120.0)
    manifest = json.loads((ds / "manifest.json").read_text())
    assert manifest["version"] == 1 and manifest["options"]["what"] == ["muscles", "joints"]
    for kind in ("muscles", "joints"):
        assert set(manifest["schema"][kind]) == set(pd.read_parquet(ds / kind).columns)
    assert set(manifest["schema"]["takes"]) == set(tk.columns) | {"take"}
    # a second run skips every take and touches no output
    before = files_in(ds)
    again = run_batch(collect_takes([tree]), ds, client=client, progress=False)
    assert again.count("skipped") == len(TAKES) and again.count("ok") == 0
    after = files_in(ds)
    assert {k: v for k, v in after.items() if "/" in k} == \
        {k: v for k, v in before.items() if "/" in k}
    # other options: the take is computed again
    third = run_batch(collect_takes([tree / "subjects/09"]), ds,
                      BatchOptions(frames=(0, 50)), client=client, progress=False)
    assert third.count("ok") == 1
    got = pd.read_parquet(ds / "muscles/subject=9/09_06.parquet")
    assert got["frame"].nunique() == 50


def test_worker_killed_mid_take_is_survived(tree, client, single, tmp_path):
    import cloudpickle

    import batch_helpers

    cloudpickle.register_pickle_by_value(batch_helpers)
    marker = tmp_path / "crashed"
    ds = tmp_path / "ds"
    task = functools.partial(batch_helpers.crash_once_take, marker=str(marker))
    result = run_batch(collect_takes([tree]), ds, client=client, progress=False, task=task)
    assert marker.exists()                                   # a worker really died
    assert result.count("ok") == len(TAKES), [r["error"] for r in result.rows]
    check_dataset(ds, single)


def test_corrupt_take_fails_alone(tree, asfamc_dir, tmp_path, capsys):
    src = tmp_path / "in"
    shutil.copytree(tree / "subjects/07", src / "07")
    shutil.copytree(tree / "subjects/09", src / "09")
    bad = src / "07" / "07_05.amc"
    lines = bad.read_text().splitlines(keepends=True)
    toks = lines[40].split()
    lines[40] = " ".join([toks[0], "banana", *toks[2:]]) + "\n"
    bad.write_text("".join(lines))
    ds = tmp_path / "ds"
    code = main(["batch", str(src), "-o", str(ds), "--workers", "2", "--no-progress"])
    assert code == 1
    out, err = capsys.readouterr()
    assert "3 takes: 2 ok, 1 failed, 0 skipped" in out
    assert err.strip().startswith(f"{bad}:41:")              # FILE:LINE: what is wrong
    tk = pd.read_parquet(ds / "takes.parquet").set_index("take")
    assert tk.loc["07_05", "status"] == "failed" and str(bad) in tk.loc["07_05", "error"]
    assert list(tk.loc[["07_01", "09_06"], "status"]) == ["ok", "ok"]
    assert not (ds / "muscles/subject=7/07_05.parquet").exists()
    assert (ds / "muscles/subject=7/07_01.parquet").exists()


def test_inputs_pairing_and_list_files(tree, asfamc_dir, tmp_path, capsys):
    # folders of the shared set as they are: 07_01-walk.amc pairs with 07-walk.asf;
    # 02_01_walk.amc has no 02 skeleton among the four beside it
    vis = {t.take: t for t in collect_takes([asfamc_dir / VIS])}
    assert Path(vis["07_01-walk"].asf).name == "07-walk.asf"
    assert vis["07_01-walk"].subject == 7
    assert vis["02_01_walk"].asf is None and "4 .asf files" in vis["02_01_walk"].error
    hdm = "hdm05-via-zhangchi8620-JointLearning-HDM05"
    by_name = {t.take: t for t in collect_takes([asfamc_dir / hdm])}
    assert len(by_name) == 8 and all(t.error is None for t in by_name.values())
    for name, t in by_name.items():                          # HDM_bd_... -> HDM_bd.asf
        assert Path(t.asf).stem == name[:6] and t.subject == name[:6]
    lst = tmp_path / "takes.txt"
    lst.write_text(f"# a list\n\n{asfamc_dir / hdm / 'HDM_bd.asf'} "
                   f"{asfamc_dir / hdm / 'HDM_bd_hopBothLegs1hops_001_120.amc'}\n"
                   f"{tree / 'subjects/09/09_06.amc'}\n")
    got = collect_takes([lst])
    assert [(t.subject, t.take) for t in got] == [
        ("HDM_bd", "HDM_bd_hopBothLegs1hops_001_120"), (9, "09_06")]
    (tmp_path / "empty").mkdir()
    assert main(["batch", str(tmp_path / "empty"), "-o", str(tmp_path / "ds")]) == 2
    assert "no .amc files" in capsys.readouterr().err
    lst.write_text("one two three\n")
    assert main(["batch", str(lst), "-o", str(tmp_path / "ds")]) == 2
    assert capsys.readouterr().err.strip() == \
        f"{lst}:1: expected MOTION.amc or SKELETON.asf MOTION.amc"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_separately_started_scheduler(tree, single, tmp_path, capsys):
    dask = Path(sys.executable).parent / "dask"
    if not dask.exists():
        pytest.skip("the dask command is not installed beside this Python")
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    log = open(tmp_path / "dask.log", "wb")  # noqa: SIM115
    procs = [subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port",
                               str(port), "--no-dashboard"], stdout=log, stderr=log)]
    try:
        procs.append(subprocess.Popen([str(dask), "worker", addr, "--nworkers", "1",
                                       "--nthreads", "1", "--no-dashboard",
                                       "--host", "127.0.0.1"], stdout=log, stderr=log))
        ds = tmp_path / "ds"
        deadline = time.monotonic() + 60
        while True:                                          # the scheduler is up
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert time.monotonic() < deadline, (tmp_path / "dask.log").read_text()
                time.sleep(0.2)
        code = main(["batch", str(tree / "subjects/07"), str(tree / "subjects/09"),
                     "-o", str(ds), "--scheduler", addr, "--no-progress"])
        assert code == 0, capsys.readouterr()
        assert "3 takes: 3 ok, 0 failed" in capsys.readouterr().out
        check_dataset(ds, single, ["07_01", "07_05", "09_06"])
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        log.close()


def test_local_cluster_defaults(client):
    """`start_client(2)`: two worker processes of one thread each, without Dask's
    MALLOC_TRIM_THRESHOLD_ (see start_client)."""
    workers = client.scheduler_info()["workers"].values()
    assert [w["nthreads"] for w in workers] == [1, 1]
    pids = client.run(os.getpid)
    assert len(set(pids.values())) == 2 and os.getpid() not in pids.values()
    env = client.run(lambda: os.environ.get("MALLOC_TRIM_THRESHOLD_"))
    assert set(env.values()) == {None}
