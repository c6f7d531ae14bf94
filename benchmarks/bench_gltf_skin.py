"""glTF with the skin (issue 12, measure 12): file size for 1000 frames with skeleton,
muscles and skin, in both skin qualities, and where the skin's bytes go.

Takes: the shipped sample resampled to 1000 frames and, when the shared data set is
there, the first 1000 frames of CMU 05_02.  Rows: the file's size (target <= 10 MB), the
skin's morph targets (count, bytes, int8 / int16, sparse / dense), its weights track's
keys, what the file reports of the truncation and storing error (rest space, mm), and
the export's CPU time.  The played-back error is tested in ``tests/test_gltf_skin.py``.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time

import numpy as np

from common import SUBDIR, shared_dir
from musclemotion.acclaim import read_amc, read_asf
from musclemotion.export.gltf import write_gltf
from musclemotion.geometry.build import build_scene
from musclemotion.geometry.scene import DEFAULT_LAYERS
from musclemotion.sample import sample_paths


def _skin_bytes(path: str) -> str:
    import pygltflib
    doc = pygltflib.GLTF2().load(path)
    node = next(n for n in doc.nodes if n.name == "skin")
    prim = doc.meshes[node.mesh].primitives[0]
    kinds: dict[str, int] = {}
    total = 0
    for t in prim.targets or []:
        acc = doc.accessors[t["POSITION"] if isinstance(t, dict) else t.POSITION]
        kind = ({5120: "int8", 5122: "int16"}.get(acc.componentType, "float")
                + (" sparse" if acc.sparse is not None else " dense"))
        kinds[kind] = kinds.get(kind, 0) + 1
        views = ([acc.sparse.indices.bufferView, acc.sparse.values.bufferView]
                 if acc.sparse is not None else [acc.bufferView])
        total += sum(doc.bufferViews[v].byteLength for v in views)
    keys = 0
    skin = doc.nodes.index(node)
    for anim in doc.animations:
        for ch in anim.channels:
            if ch.target.node == skin:
                keys = doc.accessors[anim.samplers[ch.sampler].input].count
    return (f"targets {total / 1e6:.2f} MB ({', '.join(f'{v} {k}' for k, v in kinds.items())}), "
            f"weights keys {keys}; {node.extras}")


def main() -> int:
    takes = [("sample", *sample_paths(), None)]
    shared = shared_dir() / SUBDIR
    if (shared / "05_02.amc").is_file():
        takes.append(("05_02", shared / "05.asf", shared / "05_02.amc", slice(0, 1000)))
    qualities = os.environ.get("BENCH_SKIN_QUALITIES", "fast,high").split(",")
    with tempfile.TemporaryDirectory() as tmp:
        for name, asf, amc, frames in takes:
            sk = read_asf(asf)
            mo = read_amc(amc, sk)
            times = (np.linspace(0.0, (mo.n_frames - 1) / mo.fps, 1000) if frames is None
                     else None)
            for quality in qualities:
                scene = build_scene(sk, mo, frames=frames, times_s=times,
                                    layers=(*DEFAULT_LAYERS, "skin"), skin_quality=quality)
                out = os.path.join(tmp, f"{name}-{quality}.glb")
                t0 = time.process_time()
                write_gltf(scene, out)
                cpu = time.process_time() - t0
                print(f"{name} {quality}: {scene.n_frames} frames, "
                      f"{os.path.getsize(out) / 1e6:.2f} MB (target <= 10), export "
                      f"{cpu:.1f} s CPU; {_skin_bytes(out)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
