"""`musclemotion fetch` against a local HTTP mirror (127.0.0.1, started here) built from
the shared CMU files, and against a zip built here: never the internet."""

from __future__ import annotations

import hashlib
import http.server
import json
import socket
import threading
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cmu_tree import CMU_TREE, build_cmu_tree
from musclemotion.cli.main import main
from musclemotion.fetch import CMU_ACKNOWLEDGEMENT, parse_id, user_cache_root
from musclemotion.fetch.ids import FetchId

SUBJECTS = ("02", "07")
MIRROR = [rel for rel in CMU_TREE if rel.split("/")[1] in SUBJECTS]


@pytest.fixture()
def mirror(asfamc_dir: Path, tmp_path: Path) -> Path:
    return build_cmu_tree(asfamc_dir, tmp_path / "mirror", link=False, only=SUBJECTS)


class Handler(http.server.SimpleHTTPRequestHandler):
    """Serves the mirror; ``server.faults[path]`` is a list of faults, one used per
    request: ``"drop"`` (half the body, then the connection closes), ``"corrupt"`` (a
    number replaced by junk), ``"404"``; ``server.no_listing`` answers 404 for folders."""

    protocol_version = "HTTP/1.1"

    def log_message(self, *args: object) -> None:  # quiet
        pass

    def do_GET(self) -> None:  # noqa: N802
        srv = self.server
        srv.log.append((self.path, self.headers.get("User-Agent", "")))
        srv.peers.append((self.client_address[1], time.monotonic()))
        fault = srv.faults.get(self.path, [None]).pop(0) if srv.faults.get(self.path) else None
        if fault == "404" or (srv.no_listing and self.path.endswith("/")):
            self.send_error(404)
            return
        if fault in ("drop", "corrupt"):
            body = (Path(srv.root) / self.path.lstrip("/")).read_bytes()
            if fault == "corrupt":
                mid = body.index(b"\n", len(body) // 2) + 1
                body = body[:mid] + b"lhumerus 1.5 x.y 0\n" + body[mid:]
            self.send_response(200)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body if fault == "corrupt" else body[:len(body) // 2])
            self.wfile.flush()
            self.close_connection = True
            return
        super().do_GET()


@pytest.fixture()
def server(mirror: Path):
    class Server(http.server.ThreadingHTTPServer):
        daemon_threads = True

    def handler(*a, **k):
        return Handler(*a, directory=str(mirror), **k)

    srv = Server(("127.0.0.1", 0), handler)
    srv.root, srv.faults, srv.log, srv.no_listing = str(mirror), {}, [], False
    srv.peers = []
    t = threading.Thread(target=srv.serve_forever, daemon=True)
    t.start()
    srv.url = f"http://127.0.0.1:{srv.server_address[1]}/"
    yield srv
    srv.shutdown()
    srv.server_close()


def run_fetch(server, cache: Path, *ids: str, extra: tuple[str, ...] = ()) -> int:
    return main(["fetch", *ids, "--to", str(cache), "--base-url", server.url, "--pause", "0",
                 "--backoff", "0.01", "--no-progress", *extra])


def leftovers(cache: Path) -> list[str]:
    return [p.name for p in cache.rglob("*") if ".part" in p.name]


def test_take_and_skeleton_then_cache_hits(server, mirror, tmp_path, capsys):
    cache = tmp_path / "cache"
    assert run_fetch(server, cache, "02_01") == 0
    out = capsys.readouterr().out
    assert CMU_ACKNOWLEDGEMENT in out
    for rel in ("subjects/02/02.asf", "subjects/02/02_01.amc"):
        assert (cache / rel).read_bytes() == (mirror / rel).read_bytes()
    index = json.loads((cache / "index.json").read_text())["files"]
    assert set(index) == {"subjects/02/02.asf", "subjects/02/02_01.amc"}
    for rel, entry in index.items():
        data = (mirror / rel).read_bytes()
        assert entry["sha256"] == hashlib.sha256(data).hexdigest()
        assert entry["size"] == len(data)
    assert len(server.log) == 2 and all("musclemotion" in ua for _, ua in server.log)
    # a second fetch asks the server nothing
    server.log.clear()
    assert run_fetch(server, cache, "2_1") == 0
    assert server.log == []
    assert "0 fetched, 2 already cached" in capsys.readouterr().out


def test_subject_from_the_index_page(server, mirror, tmp_path, capsys):
    cache = tmp_path / "cache"
    assert run_fetch(server, cache, "07") == 0
    got = sorted(p.relative_to(cache).as_posix() for p in cache.rglob("*.a*"))
    assert got == ["subjects/07/07.asf", "subjects/07/07_01.amc", "subjects/07/07_05.amc"]
    assert ("/subjects/07/", server.log[1][1]) in server.log   # the listing was asked
    assert "2 takes, 3 files" in capsys.readouterr().out
    server.log.clear()
    assert run_fetch(server, cache, "7") == 0 and server.log == []


def test_one_connection_and_a_pause_between_requests(server, tmp_path):
    cache = tmp_path / "cache"
    assert main(["fetch", "07", "--to", str(cache), "--base-url", server.url, "--pause",
                 "0.2", "--no-progress"]) == 0
    ports = {port for port, _ in server.peers}
    assert len(server.peers) == 4 and len(ports) == 1           # asf, listing, 2 takes
    times = [t for _, t in server.peers]
    assert min(np.diff(times)) >= 0.19


def test_subject_without_listing_tries_takes_in_turn(server, tmp_path):
    server.no_listing = True
    cache = tmp_path / "cache"
    assert run_fetch(server, cache, "02") == 0
    assert (cache / "subjects/02/02_01.amc").is_file()
    asked = [p for p, _ in server.log]
    assert asked == ["/subjects/02/02.asf", "/subjects/02/", "/subjects/02/02_01.amc",
                     "/subjects/02/02_02.amc"]               # stopped at the first 404
    assert not (cache / "subjects/02/02_02.amc").exists()


def test_dropped_connection_is_retried(server, mirror, tmp_path):
    server.faults["/subjects/02/02_01.amc"] = ["drop"]
    cache = tmp_path / "cache"
    assert run_fetch(server, cache, "02_01") == 0
    rel = "subjects/02/02_01.amc"
    assert (cache / rel).read_bytes() == (mirror / rel).read_bytes()
    assert [p for p, _ in server.log].count("/" + rel) == 2
    assert leftovers(cache) == []


def test_dropped_every_time_fails_in_one_line(server, tmp_path, capsys):
    server.faults["/subjects/02/02_01.amc"] = ["drop"] * 3
    cache = tmp_path / "cache"
    assert run_fetch(server, cache, "02_01", extra=("--retries", "2")) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no network" in err and "3 attempts" in err
    assert not (cache / "subjects/02/02_01.amc").exists() and leftovers(cache) == []


def test_unknown_take_404(server, tmp_path, capsys):
    cache = tmp_path / "cache"
    assert run_fetch(server, cache, "02_09") == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "unknown take 02_09" in err
    assert "Traceback" not in err
    assert not (cache / "subjects/02/02_09.amc").exists() and leftovers(cache) == []
    assert run_fetch(server, cache, "99") == 2
    assert "unknown subject 99" in capsys.readouterr().err


def test_corrupt_body_never_enters_the_cache(server, tmp_path, capsys):
    server.faults["/subjects/02/02_01.amc"] = ["corrupt"]
    cache = tmp_path / "cache"
    assert run_fetch(server, cache, "02_01") == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not a valid file, not kept" in err
    assert not (cache / "subjects/02/02_01.amc").exists() and leftovers(cache) == []
    index = json.loads((cache / "index.json").read_text())["files"]
    assert "subjects/02/02_01.amc" not in index
    # the next try gets the good file
    assert run_fetch(server, cache, "02_01") == 0


def test_checksum_changed_since_cached(server, tmp_path, capsys):
    cache = tmp_path / "cache"
    assert run_fetch(server, cache, "02_01") == 0
    p = cache / "subjects/02/02_01.amc"
    data = bytearray(p.read_bytes())
    data[-3] = ord("7") if data[-3] != ord("7") else ord("8")   # same size, other bytes
    p.write_bytes(bytes(data))
    capsys.readouterr()
    assert run_fetch(server, cache, "02_01") == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "checksum changed" in err


def test_no_network(tmp_path, capsys):
    with socket.socket() as s:                               # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code = main(["fetch", "02_01", "--to", str(tmp_path), "--base-url",
                 f"http://127.0.0.1:{port}/", "--retries", "1", "--backoff", "0.01",
                 "--no-progress"])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no network" in err


def test_from_zip(mirror, tmp_path, capsys):
    z = tmp_path / "allasfamc.zip"
    with zipfile.ZipFile(z, "w") as zf:
        for rel in MIRROR:
            zf.write(mirror / rel, "all_asfamc/" + rel)
    cache = tmp_path / "cache"
    assert main(["fetch", "07", "02_01", "--to", str(cache), "--zip", str(z),
                 "--no-progress"]) == 0
    for rel in MIRROR:
        assert (cache / rel).read_bytes() == (mirror / rel).read_bytes()
    assert "3 takes, 5 files" in capsys.readouterr().out
    assert main(["fetch", "08", "--to", str(cache), "--zip", str(z), "--no-progress"]) == 2


def test_ids_and_cache_folder(monkeypatch, tmp_path, capsys):
    assert parse_id("02_01") == FetchId(2, 1) and parse_id("135_6") == FetchId(135, 6)
    assert parse_id("7") == FetchId(7) and str(parse_id("7")) == "07"
    assert str(parse_id("135_06")) == "135_06"
    assert main(["fetch", "walk", "--to", str(tmp_path)]) == 2
    assert "not a CMU id" in capsys.readouterr().err
    monkeypatch.delenv("MUSCLEMOTION_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    import sys
    if sys.platform.startswith("linux"):
        assert user_cache_root() == tmp_path / "xdg" / "musclemotion" / "cmu"
    monkeypatch.setenv("MUSCLEMOTION_CACHE", str(tmp_path / "mine"))
    assert user_cache_root() == tmp_path / "mine"
