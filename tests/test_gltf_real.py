"""glTF export of real takes: the shipped sample and a shared CMU take, built by
geometry.build_scene, checked frame by frame with the independent evaluator, the Khronos
validator and the 8 MB budget (issue 11) for 1000 frames of the full body with muscles."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import pytest

from musclemotion.export.gltf import write_gltf
from test_gltf import TOL_M, _check_round_trip, _report_summary, _validate
from test_gltf_helpers import GltfFile

CMU_ASF = "cmu-via-cyrochak-CSCI-4611/05.asf"
CMU_AMC = "cmu-via-cyrochak-CSCI-4611/05_02.amc"  # 1123 frames, dance with expressive arms


def _build(asf: Path, amc: Path, frames: slice | None = None):
    from musclemotion.acclaim import read_amc, read_asf
    from musclemotion.geometry.build import build_scene
    from musclemotion.geometry.scene import DEFAULT_LAYERS
    sk = read_asf(asf)
    return build_scene(sk, read_amc(amc, sk), frames=frames, layers=DEFAULT_LAYERS)


def _sample_paths() -> tuple[Path, Path]:
    data = resources.files("musclemotion") / "data" / "sample"
    return Path(str(data / "skeleton.asf")), Path(str(data / "motion.amc"))


def test_sample_take_round_trip_every_frame(tmp_path):
    asf, amc = _sample_paths()
    scene = _build(asf, amc, frames=slice(0, 240))
    out = tmp_path / "sample.glb"
    write_gltf(scene, out)
    worst = _check_round_trip(out, scene)
    print(f"{len(scene.parts)} parts, {scene.n_frames} frames:",
          {k: f"{v:.1e}" for k, v in worst.items()})
    for key in ("starts", "positions", "centres", "axes", "verts"):
        assert worst[key] < TOL_M, (key, worst[key])
    report = _validate(out)
    print(_report_summary(report))
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"][:10]


@pytest.fixture(scope="module")
def cmu_thousand(asfamc_dir, tmp_path_factory):
    """1000 frames of a CMU dance, the full body with muscles (bones, muscles, tendons: the
    layers the commands export by default), written once: ``(scene, path)``."""
    asf, amc = asfamc_dir / CMU_ASF, asfamc_dir / CMU_AMC
    if not (asf.is_file() and amc.is_file()):
        pytest.skip(f"{CMU_ASF} / {CMU_AMC} not in the shared data set")
    scene = _build(asf, amc, frames=slice(0, 1000))
    assert scene.n_frames == 1000
    out = tmp_path_factory.mktemp("cmu") / "cmu.glb"
    write_gltf(scene, out)
    return scene, out


@pytest.mark.shared
def test_cmu_thousand_frames_full_body(cmu_thousand):
    """Every frame of the whole body reproduced within TOL_M, validator clean."""
    scene, out = cmu_thousand
    layers = sorted({p.layer for p in scene.parts})
    print(f"CMU 05_02, 1000 frames, {len(scene.parts)} parts {layers}: "
          f"{out.stat().st_size / 1e6:.2f} MB")
    worst = _check_round_trip(out, scene)
    print({k: f"{v:.1e}" for k, v in worst.items()})
    for key in ("starts", "positions", "centres", "axes", "verts"):
        assert worst[key] < TOL_M, (key, worst[key])
    report = _validate(out)
    print(_report_summary(report))
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"][:10]
    assert {"bones", "muscles", "tendons"} <= set(layers)


@pytest.mark.shared
def test_cmu_thousand_frames_within_8_mb(cmu_thousand):
    """Issue 11's budget: a 1000-frame glTF with every layer <= 8 MB."""
    _, out = cmu_thousand
    f = GltfFile(out)
    anim = f.doc.animations[0]
    views = {f.doc.accessors[s.output].bufferView for s in anim.samplers}
    anim_mb = sum(f.doc.bufferViews[v].byteLength for v in views) / 1e6
    size = out.stat().st_size
    print(f"CMU 05_02, 1000 frames: {size / 1e6:.3f} MB ({anim_mb:.2f} MB of animation, "
          f"{len(anim.channels)} tracks)")
    assert size <= 8e6, (f"{size / 1e6:.2f} MB ({anim_mb:.2f} MB of animation, "
                        f"{len(anim.channels)} tracks)")
