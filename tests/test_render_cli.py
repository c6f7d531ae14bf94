"""``musclemotion render`` end to end: videos last as long as the take, stills, errors."""

from __future__ import annotations

import numpy as np
import pytest

from musclemotion.cli.main import main
from musclemotion.render.gl import GL_PACKAGES
from musclemotion.sample import sample_paths


def decode(path):
    import imageio.v2 as iio
    reader = iio.get_reader(path, format="ffmpeg")
    meta = reader.get_meta_data()
    frames = [f for f in reader]
    reader.close()
    return meta, frames


@pytest.mark.parametrize(("frames", "fps", "expected"), [("0:120", 10, 10), ("30:120", 20, 15)])
def test_video_lasts_as_long_as_the_take(tmp_path, capsys, frames, fps, expected):
    # the sample is 120 frames/s: A:B covers (B - A) / 120 s, sampled at fps frames/s
    asf, amc = sample_paths()
    out = tmp_path / "take.mp4"
    rc = main(["render", str(asf), str(amc), "-o", str(out), "--frames", frames,
               "--fps", str(fps), "--width", "160", "--height", "96", "--quiet"])
    assert rc == 0
    captured = capsys.readouterr()
    assert captured.err == ""                           # --quiet: no progress bar
    a, b = (int(x) for x in frames.split(":"))
    assert expected == round((b - a) / 120 * fps)
    meta, decoded = decode(out)
    assert len(decoded) == expected
    assert decoded[0].shape == (96, 160, 3)
    assert meta["fps"] == pytest.approx(fps)
    assert meta["duration"] == pytest.approx((b - a) / 120, abs=1.0 / fps)


def test_progress_bar_on_stderr(tmp_path, capsys):
    asf, amc = sample_paths()
    out = tmp_path / "p.mp4"
    assert main(["render", str(asf), str(amc), "-o", str(out), "--frames", "0:60",
                 "--width", "64", "--height", "48"]) == 0
    err = capsys.readouterr().err
    assert "15/15 frames" in err


def test_still_png(tmp_path):
    from PIL import Image
    asf, amc = sample_paths()
    out = tmp_path / "still.png"
    assert main(["render", str(asf), str(amc), "-o", str(out), "--frame", "300",
                 "--width", "200", "--height", "150", "--camera", "front"]) == 0
    img = np.asarray(Image.open(out).convert("RGB")).astype(int)
    assert img.shape == (150, 200, 3)
    # something other than sky and floor in the middle column band (the body)
    mid = img[20:130, 80:120]
    assert (np.abs(mid - mid.reshape(-1, 3).mean(axis=0)).max(axis=-1) > 60).sum() > 30


def test_egl_missing_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("MUSCLEMOTION_GL_BACKEND", "broken")
    asf, amc = sample_paths()
    out = tmp_path / "x.png"
    assert main(["render", str(asf), str(amc), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and GL_PACKAGES in err and "Traceback" not in err
    assert not out.exists() and not list(tmp_path.iterdir())


@pytest.mark.parametrize(("extra", "needle"), [
    (["-o", "{tmp}/x.gif"], "must end in .mp4"),
    (["-o", "{tmp}/x.mp4", "--frame", "3"], "--frame N is for a .png"),
    (["-o", "{tmp}/x.png", "--frame", "99999"], "outside the motion"),
    (["-o", "{tmp}/x.mp4", "--width", "161"], "must be even"),
])
def test_bad_requests_exit_2(tmp_path, capsys, extra, needle):
    asf, amc = sample_paths()
    args = [a.replace("{tmp}", str(tmp_path)) for a in extra]
    assert main(["render", str(asf), str(amc), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err
    assert not list(tmp_path.iterdir())


def test_cmu_walk_video(asfamc_dir, tmp_path):
    """A real CMU walk (07_01): the follow camera keeps the walker in frame."""
    d = asfamc_dir / "cmu-via-Visdoom-mocapPlayer"
    asf, amc = d / "07-walk.asf", d / "07_01-walk.amc"
    if not asf.exists() or not amc.exists():
        pytest.skip(f"{asf} / {amc} not in the shared data set")
    out = tmp_path / "walk.mp4"
    assert main(["render", str(asf), str(amc), "-o", str(out), "--frames", "0:240",
                 "--fps", "15", "--width", "160", "--height", "96", "--quiet",
                 "--no-overlay"]) == 0
    meta, frames = decode(out)
    assert len(frames) == 30
    for f in (frames[0], frames[-1]):
        img = f.astype(int)
        # the (blue stick / ivory / red) body lies well inside the frame, not at the edges
        sky = np.array([219, 224, 232])
        body = np.abs(img - sky).max(axis=-1) > 0
        body &= (img[..., 2] - img[..., 0] > 25) | (img[..., 0] - img[..., 2] > 45)
        rows, cols = np.nonzero(body)
        assert len(rows) > 20
        assert cols.min() > 10 and cols.max() < 150


def test_layers_choose_what_is_drawn(tmp_path):
    """--layers skeleton: slate-blue sticks, no muscle red; --layers muscles: the reverse."""
    from PIL import Image
    asf, amc = sample_paths()

    def still(layers: str):
        out = tmp_path / f"{layers.replace(',', '_')}.png"
        assert main(["render", str(asf), str(amc), "-o", str(out), "--frame", "240",
                     "--width", "320", "--height", "180", "--layers", layers,
                     "--no-overlay", "--camera", "front"]) == 0
        return np.asarray(Image.open(out).convert("RGB")).astype(int)

    def counts(img):
        r, g, b = img[..., 0], img[..., 1], img[..., 2]
        red = (r > 90) & (r > 1.8 * g) & (r > 1.8 * b)
        blue = (b > r + 30) & (b > g + 10)           # the sticks; the sky is far greyer
        return int(red.sum()), int(blue.sum())

    red_s, blue_s = counts(still("skeleton"))
    red_m, blue_m = counts(still("muscles"))
    assert blue_s > 100 and red_s == 0
    assert red_m > 100 and blue_m == 0
