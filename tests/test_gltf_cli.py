"""``musclemotion convert ... -o OUT.glb|.gltf`` and the demo's glTF step."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from musclemotion.cli.main import main
from musclemotion.sample import sample_paths
from test_gltf import _check_round_trip, _validate
from test_gltf_helpers import GltfFile


@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
def test_convert_writes_gltf_of_selected_frames_and_layers(tmp_path, capsys, suffix):
    asf, amc = sample_paths()
    out = tmp_path / f"take{suffix}"
    rc = main(["convert", str(asf), str(amc), "-o", str(out), "--frames", "100:160",
               "--layers", "skeleton,muscles", "--fps", "60"])
    assert rc == 0, capsys.readouterr().err
    f = GltfFile(out)
    layers = {n.extras["layer"] for n in f.doc.nodes
              if isinstance(n.extras, dict) and "layer" in n.extras}
    assert layers == {"skeleton", "muscles"}
    times = f.accessor(f.doc.animations[0].samplers[0].input)[:, 0]
    np.testing.assert_allclose(times, np.arange(60) / 60.0, atol=1e-6)  # 60 frames at 60 fps
    assert f.doc.animations[0].name == amc.stem
    # the same frames built directly are what the file holds
    from musclemotion.acclaim import read_amc, read_asf
    from musclemotion.geometry.build import build_scene
    sk = read_asf(asf)
    motion = read_amc(amc, sk).with_fps(60.0)
    scene = build_scene(sk, motion, layers=("skeleton", "muscles"), frames=slice(100, 160))
    worst = _check_round_trip(out, scene)
    assert worst["verts"] < 1e-5 and worst["positions"] < 1e-5
    report = _validate(out)
    assert report["issues"]["numErrors"] == 0


def test_convert_gltf_bad_input_is_one_line_exit_2(tmp_path, capsys):
    asf, amc = sample_paths()
    rc = main(["convert", str(asf), str(amc), "-o", str(tmp_path / "x.glb"),
               "--layers", "hair"])
    err = capsys.readouterr().err
    assert rc == 2 and "unknown layer" in err and len(err.strip().splitlines()) == 1
    rc = main(["convert", str(asf), str(amc), "-o", str(tmp_path / "x.glb"), "--units", "asf"])
    err = capsys.readouterr().err
    assert rc == 2 and "metres" in err
    # never overwrites an input, even one named .glb
    fake = tmp_path / "in.glb"
    shutil.copy(amc, fake)
    rc = main(["convert", str(asf), str(fake), "-o", str(fake)])
    assert rc == 2 and "refusing" in capsys.readouterr().err
    assert fake.read_bytes() == amc.read_bytes()
    assert not list(tmp_path.glob("*.part*"))


def test_demo_gltf_step_writes_demo_glb(tmp_path):
    """The demo's glTF step (on the first 120 frames of the sample, to keep it quick;
    tests/test_cli.py runs the whole demo)."""
    from musclemotion.acclaim import read_amc, read_asf
    from musclemotion.cli.demo import STEPS, DemoContext, step_gltf

    assert ("gltf", step_gltf) in STEPS
    asf, amc = sample_paths()
    sk = read_asf(asf)
    ctx = DemoContext(tmp_path, asf, amc, sk, read_amc(amc, sk).select(slice(0, 120)))
    step_gltf(ctx)
    out = tmp_path / "demo.glb"
    assert ctx.written == [out]
    f = GltfFile(out)
    assert len(f.doc.skins[0].joints) >= len(sk.bones) + 1
    assert {n.extras["layer"] for n in f.doc.nodes
            if isinstance(n.extras, dict) and "layer" in n.extras} == {"bones", "muscles",
                                                                        "tendons"}
    assert _validate(out)["issues"]["numErrors"] == 0
