"""The viewer's server without a browser: its state after API calls (instance transforms
sent, visibility, highlight, plot data with the time cursor), playback timing, shutdown,
the port checks and the ``musclemotion view`` command line."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request

import numpy as np
import pytest

from musclemotion.errors import MusclemotionError
from musclemotion.view.model import HIGHLIGHT_COLOUR
from musclemotion.view.synthetic import synthetic_scene

# ------------------------------------------------------------------ the server (no browser)

viser = pytest.importorskip("viser", reason="viser is not installed (pip install -e '.[view]')")


@contextlib.contextmanager
def _listening():
    """A socket listening on a free 127.0.0.1 port (the port in use)."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    try:
        yield s.getsockname()[1]
    finally:
        s.close()


@pytest.fixture()
def viewer():
    from musclemotion.view.server import Viewer

    scene, curves = synthetic_scene(n_frames=60, fps=30.0)
    v = Viewer(scene, curves=curves, port=0)
    try:
        yield v
    finally:
        v.stop()


def test_frame_changes_send_the_part_transforms(viewer):
    for frame in (17, 0, 59):
        viewer.set_frame(frame)
        assert viewer.frame == frame
        for g, h in zip(viewer.groups, viewer._handles, strict=True):
            np.testing.assert_array_equal(h.batched_positions, g.positions[frame])
            np.testing.assert_array_equal(h.batched_wxyzs, g.wxyzs[frame])
            if g.animated_scale:
                np.testing.assert_array_equal(h.batched_scales, g.scales[frame])
        assert f"Frame {frame + 1} / 60" in viewer._readout.content
        assert f"Time {frame / 30:.3f} s" in viewer._readout.content
        assert viewer._slider.value == frame
    viewer.set_frame(1000)
    assert viewer.frame == 59


def test_hidden_groups_catch_up_when_shown(viewer):
    viewer.set_frame(3)
    viewer.set_layer_visible("muscles", False)
    viewer.set_frame(40)
    muscles = [(g, h) for g, h in zip(viewer.groups, viewer._handles, strict=True)
               if g.layer == "muscles"]
    assert muscles and all(not h.visible for _, h in muscles)
    viewer.set_layer_visible("muscles", True)
    for g, h in muscles:
        assert h.visible
        np.testing.assert_array_equal(h.batched_positions, g.positions[40])
    viewer._side_boxes["left"].value = False
    viewer._update_visibility()
    for g, h in zip(viewer.groups, viewer._handles, strict=True):
        assert h.visible == (g.side != "left")


def test_selection_highlights_its_parts_and_plots_its_curves(viewer):
    key = ("right", "triceps_long")
    viewer.set_frame(21)
    viewer.select(key)
    assert viewer.selected == key and viewer._muscle_dropdown.value == "right triceps_long"
    n_high = 0
    for g, h in zip(viewer.groups, viewer._handles, strict=True):
        for i, p in enumerate(g.parts):
            if not p.muscle:
                continue
            want = HIGHLIGHT_COLOUR if (p.side, p.muscle) == key else g.colours[i]
            assert tuple(h.batched_colors[i]) == tuple(want)
            n_high += (p.side, p.muscle) == key
    assert n_high == 3  # the belly and its two tendons
    assert viewer._plot.visible
    t, length_cm, strain, act, cursor = viewer._plot.data
    curve = viewer.curves[key]
    tc = 21 / 30
    # the cursor: two samples at the current time, from 0 to 1 on its own scale
    j = np.flatnonzero(np.isfinite(cursor))
    assert len(j) == 2 and j[1] == j[0] + 1
    np.testing.assert_allclose(t[j], tc)
    np.testing.assert_array_equal(cursor[j], [0.0, 1.0])
    keep = np.ones(len(t), bool)
    keep[j] = False
    np.testing.assert_allclose(t[keep], np.arange(60) / 30)
    np.testing.assert_allclose(length_cm[keep], curve.length_m * 100)
    np.testing.assert_allclose(strain[keep], curve.strain)
    np.testing.assert_allclose(act[keep], curve.activation)
    np.testing.assert_allclose(length_cm[j], curve.length_m[21] * 100)  # frame time exactly
    viewer.select(None)
    assert not viewer._plot.visible
    assert all(tuple(c) != HIGHLIGHT_COLOUR for h in viewer._handles
               for c in np.atleast_2d(h.batched_colors))
    with pytest.raises(MusclemotionError):
        viewer.select(("left", "no_such_muscle"))


def test_colour_by_activation_follows_the_frame(viewer):
    from musclemotion.view.model import value_colours

    viewer._colour_by.value = "activation"
    key = ("left", "biceps_long")
    viewer.select(key)
    for frame in (5, 12):
        viewer.set_frame(frame)
        n = 0
        for g, h in zip(viewer.groups, viewer._handles, strict=True):
            for i, p in enumerate(g.parts):
                if not p.muscle:
                    continue
                if (p.side, p.muscle) == key:
                    want = HIGHLIGHT_COLOUR
                elif p.layer == "tendons":  # tendons keep the tendon colour
                    want = g.colours[i]
                else:
                    want = value_colours(np.array([p.values["activation"][frame]]),
                                         "activation")[0]
                    n += 1
                assert tuple(h.batched_colors[i]) == tuple(want), (p.name, frame)
        assert n > 0
    colours12 = [h.batched_colors.copy() for h in viewer._handles]
    viewer._colour_by.value = "tissue"
    viewer._send_colours(viewer.frame)
    for g, h, before in zip(viewer.groups, viewer._handles, colours12, strict=True):
        if any(p.muscle for p in g.parts):
            mine = [k == key for k in g.muscle_keys()]
            np.testing.assert_array_equal(np.asarray(h.batched_colors)[~np.array(mine)],
                                          g.colours[~np.array(mine)])
            if g.layer == "muscles" and not all(mine):
                assert not np.array_equal(h.batched_colors, before)


def test_playback_follows_the_clock_and_speed(viewer):
    viewer.set_frame(0)
    viewer._speed.value = 2.0
    t0 = time.monotonic()
    viewer.play()
    time.sleep(0.6)
    viewer.pause()
    elapsed = time.monotonic() - t0
    assert not viewer.playing
    # 2x speed at 30 fps: about 60 frames a second (the loop ticks at 30 Hz; allow slack
    # for a busy machine, but it must have moved and not beyond the wall clock)
    assert 5 <= viewer.frame <= int(elapsed * 2 * 30) + 2
    # without loop, playback stops at the last frame
    viewer._loop.value = False
    viewer._speed.value = 4.0
    viewer.set_frame(50)
    viewer.play()
    end = time.monotonic() + 10
    while viewer.playing and time.monotonic() < end:
        time.sleep(0.05)
    assert not viewer.playing and viewer.frame == 59


def test_stop_frees_the_port_and_threads():
    from musclemotion.view.server import Viewer

    scene, curves = synthetic_scene(n_frames=5)
    before = {t.ident for t in threading.enumerate()}
    v = Viewer(scene, curves=curves, port=0)
    port = v.port
    assert v.url == f"http://127.0.0.1:{port}/"
    with urllib.request.urlopen(v.url, timeout=10) as r:
        assert r.status == 200 and b"<html" in r.read(2000).lower()
    v.stop()
    v.stop()  # twice is fine
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))
    time.sleep(0.5)
    left = [t for t in threading.enumerate() if t.ident not in before and t.is_alive()]
    assert not left, [t.name for t in left]


def test_a_port_in_use_is_a_clear_error():
    from musclemotion.view.server import Viewer, check_port_free

    scene, curves = synthetic_scene(n_frames=5)
    with _listening() as port:
        with pytest.raises(MusclemotionError, match=f"port {port} on 127.0.0.1 is already in use"):
            check_port_free("127.0.0.1", port)
        with pytest.raises(MusclemotionError, match="already in use"):
            Viewer(scene, curves=curves, port=port)
    with pytest.raises(MusclemotionError, match="out of range"):
        check_port_free("127.0.0.1", 70000)


# ------------------------------------------------------------------ command line

def _sample():
    from musclemotion.sample import sample_paths
    return [str(p) for p in sample_paths()]


def test_cli_port_in_use_exits_2_with_one_line(capsys):
    from musclemotion.cli.main import main

    with _listening() as port:
        status = main(["view", *_sample(), "--port", str(port)])
    err = capsys.readouterr().err
    assert status == 2
    assert err.strip().count("\n") == 0 and "Traceback" not in err
    assert f"port {port} on 127.0.0.1 is already in use" in err


def test_cli_bad_frames_and_port_are_usage_errors(capsys):
    from musclemotion.cli.main import main

    for args in (["--frames", "5:2"], ["--port", "http"], ["--port", "70000"]):
        assert main(["view", *_sample(), *args]) == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err


def test_cli_frames_outside_the_take_exit_2(capsys):
    from musclemotion.cli.main import main

    status = main(["view", *_sample(), "--frames", "100000:", "--port", "0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and "selects no frames" in err[0]


def test_cli_serves_the_sample_until_interrupted():
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "musclemotion.cli.main", "view", *_sample(), "--port", "0",
         "--frames", "0:60"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = ""
        end = time.monotonic() + 120
        while time.monotonic() < end:
            line = proc.stdout.readline()
            if "http://" in line or not line:
                break
        m = re.search(r"(http://127\.0\.0\.1:(\d+)/)", line)
        assert m, (line, proc.stderr.read() if proc.poll() is not None else "")
        assert "60 frames" in line
        with urllib.request.urlopen(m.group(1), timeout=10) as r:
            assert r.status == 200
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
        assert proc.returncode in (0, 130)
        with socket.socket() as s:  # the port is free again
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(("127.0.0.1", int(m.group(2))))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()


def test_follow_moves_each_camera_with_the_body_horizontally(monkeypatch):
    from dataclasses import replace
    from types import SimpleNamespace

    from musclemotion.view.server import Viewer

    scene, curves = synthetic_scene(n_frames=30)
    walk = np.arange(30)[:, None] * np.array([0.01, 0.02, -0.005])   # metres per frame
    scene = replace(scene, joint_positions=scene.joint_positions + walk[:, None],
                    joint_starts=scene.joint_starts + walk[:, None])
    v = Viewer(scene, curves=curves, port=0)
    try:
        cam = SimpleNamespace(_state=SimpleNamespace(update_timestamp=1.0),
                              position=np.array([1.0, 2.0, 3.0]))
        unknown = SimpleNamespace(_state=SimpleNamespace(update_timestamp=0.0),
                                  position=np.array([5.0, 5.0, 5.0]))
        monkeypatch.setattr(v.server, "get_clients", lambda: {
            1: SimpleNamespace(camera=cam), 2: SimpleNamespace(camera=unknown)})
        v.set_frame(10)
        np.testing.assert_allclose(cam.position, [1.0 + 0.1, 2.0, 3.0 - 0.05])  # no y
        np.testing.assert_allclose(unknown.position, [5.0, 5.0, 5.0])  # camera not known yet
        v.set_frame(4)
        np.testing.assert_allclose(cam.position, [1.0 + 0.04, 2.0, 3.0 - 0.02])
        v._follow.value = False
        v.set_frame(20)
        np.testing.assert_allclose(cam.position, [1.0 + 0.04, 2.0, 3.0 - 0.02])
    finally:
        v.stop()


def test_region_toggles_hide_only_their_muscles():
    from dataclasses import replace

    from musclemotion.view.server import Viewer

    scene, curves = synthetic_scene(n_frames=20, fps=30.0)
    parts = tuple(replace(p, region="legs") if p.muscle == "triceps_long" else
                  replace(p, region="arms") if p.muscle else p for p in scene.parts)
    v = Viewer(replace(scene, parts=parts), curves=curves, port=0)
    try:
        assert not v._region_boxes["legs"].disabled and v._region_boxes["trunk"].disabled
        v.set_region_visible("legs", False)
        for g, h in zip(v.groups, v._handles, strict=True):
            assert h.visible == (g.region != "legs"), g.name
        assert any(g.region == "legs" for g in v.groups)
        # the arm toggles leave the leg muscles alone
        v.set_region_visible("legs", True)
        v._side_boxes["left"].value = False
        v._update_visibility()
        for g, h in zip(v.groups, v._handles, strict=True):
            if g.region == "legs":
                assert h.visible
        # any muscle can be picked, from every region
        v.select(("left", "triceps_long"))
        assert v.selected == ("left", "triceps_long")
        with pytest.raises(MusclemotionError, match="unknown region"):
            v.set_region_visible("neck", False)
    finally:
        v.stop()
