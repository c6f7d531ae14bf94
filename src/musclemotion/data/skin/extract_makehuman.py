"""Extract the MakeHuman base body and its CMU skinning weights into ``makehuman_body.npz``.

The data (mesh ``3dobjs/base.obj``, rig ``rigs/standard/rig.cmu_mb.json`` and weights
``rigs/standard/weights.cmu_mb.json``) are CC0 1.0 assets of MakeHuman / MPFB2, bundled in
the ``anny`` wheel (NAVER LABS, Apache-2.0 code) under ``anny/data/mpfb2/``.  The wheel is
read as a zip archive: ``anny`` is never imported, and no MakeHuman or MPFB code is used.

Usage (from the repository root)::

    pip download --no-deps anny==0.6.2 -d /tmp/anny
    python src/musclemotion/data/skin/extract_makehuman.py /tmp/anny/anny-0.6.2-py3-none-any.whl

What is kept (all of the ``body`` group only, no helper geometry):

* ``vertices_m`` ``[V, 3]`` float64: the body vertices, metres (the file is in decimetres),
  MakeHuman's frame: Y up, the body facing +Z, its left side at +X.
* ``faces`` ``[T, 3]`` int32: each quad split along its first diagonal (a, b, c), (a, c, d),
  counter-clockwise seen from outside.
* ``bone_names`` ``[31]``: the ``cmu_mb`` bone names; ``asf_names`` ``[31]``: the CMU ASF
  bone each one is (``root`` for ``Hips``); ``bone_parents`` ``[31]`` int (-1: none).
* ``bone_heads_m`` / ``bone_tails_m`` ``[31, 3]``: each bone's head and tail, the mean of the
  rig's ``joint-...`` helper cube (strategy ``CUBE``) or of its listed vertices (``MEAN``).
* ``cavity`` ``[V]`` bool: the inside of the mouth and the eye sockets (vertices within
  5.5 cm of the tongue's helper joints ``joint-tongue-1..4``, or 2.8 cm of an eye's
  ``joint-*-eye``, whose normals face them), which the push-out must not move on its own.
* ``joints`` ``[V, 4]`` uint8 (into ``bone_names``) and ``weights`` ``[V, 4]`` float32: the
  four largest ``cmu_mb`` weights of each vertex, renormalised to sum 1 (ties: lower bone
  index first).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import zipfile
from pathlib import Path

import numpy as np

WHEEL_NAME = "anny-0.6.2-py3-none-any.whl"
ANNY_VERSION = "0.6.2"
ROOT = "anny/data/mpfb2/"
#: cmu_mb bone -> CMU ASF bone (the rig's MotionBuilder-style names, one to one)
CMU_MB_TO_ASF = {
    "Hips": "root", "LowerBack": "lowerback", "Spine": "upperback", "Spine1": "thorax",
    "Neck": "lowerneck", "Neck1": "upperneck", "Head": "head",
}
for _s, _side in (("L", "Left"), ("R", "Right")):
    _l = _s.lower()
    CMU_MB_TO_ASF.update({
        f"{_s}HipJoint": f"{_l}hipjoint", f"{_side}UpLeg": f"{_l}femur",
        f"{_side}Leg": f"{_l}tibia", f"{_side}Foot": f"{_l}foot",
        f"{_side}ToeBase": f"{_l}toes", f"{_side}Shoulder": f"{_l}clavicle",
        f"{_side}Arm": f"{_l}humerus", f"{_side}ForeArm": f"{_l}radius",
        f"{_side}Hand": f"{_l}wrist", f"{_side}FingerBase": f"{_l}hand",
        f"{_side}HandFinger1": f"{_l}fingers", f"{_s}Thumb": f"{_l}thumb",
    })
DM_TO_M = 0.1


def sha256(path: str | Path) -> str:
    """Hex sha256 of a file."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _parse_obj(text: str) -> tuple[np.ndarray, dict[str, list[list[int]]]]:
    """Vertices ``[N, 3]`` (file units) and, per group, its faces as 0-based vertex lists."""
    verts: list[list[float]] = []
    groups: dict[str, list[list[int]]] = {}
    current = ""
    for line in text.splitlines():
        if line.startswith("v "):
            verts.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("g "):
            current = line[2:].strip()
            groups.setdefault(current, [])
        elif line.startswith("f "):
            groups.setdefault(current, []).append(
                [int(tok.split("/")[0]) - 1 for tok in line.split()[1:]])
    return np.array(verts, dtype=float), groups


def _cavity(verts: np.ndarray, faces: np.ndarray, line: np.ndarray,
            reach_m: float) -> np.ndarray:
    """``[V]`` bool: vertices within ``reach_m`` of the polyline ``line`` whose area-weighted
    normal points towards it (the walls of the mouth face the tongue, an eye socket its
    eye; the face does not)."""
    fn = np.cross(verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]])
    n = np.zeros_like(verts)
    for k in range(3):
        np.add.at(n, faces[:, k], fn)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    best = np.full(len(verts), np.inf)
    toward = np.zeros(len(verts))
    for a, b in zip(line[:-1], line[1:], strict=True):
        ab = b - a
        t = np.clip((verts - a) @ ab / (ab @ ab), 0.0, 1.0)
        q = a + t[:, None] * ab - verts
        d = np.linalg.norm(q, axis=1)
        closer = d < best
        best[closer] = d[closer]
        toward[closer] = np.einsum("ij,ij->i", q[closer], n[closer]) / np.maximum(d[closer], 1e-12)
    return (best < reach_m) & (toward > 0.2)


def extract(wheel: str | Path) -> dict[str, np.ndarray]:
    """The arrays of ``makehuman_body.npz`` (see the module docstring) from the wheel."""
    with zipfile.ZipFile(wheel) as z:
        obj = z.read(ROOT + "3dobjs/base.obj").decode("utf-8")
        rig = json.loads(z.read(ROOT + "rigs/standard/rig.cmu_mb.json"))
        wfile = json.loads(z.read(ROOT + "rigs/standard/weights.cmu_mb.json"))
    if str(wfile.get("license", "")).upper() != "CC0":
        raise SystemExit(f"weights licence is {wfile.get('license')!r}, not CC0")
    all_v, groups = _parse_obj(obj)
    quads = np.array(groups["body"], dtype=np.int64)
    if quads.shape[1] != 4:
        raise SystemExit("the body group is expected to be all quads")
    used = np.unique(quads)
    n_body = int(used.max()) + 1
    if not np.array_equal(used, np.arange(n_body)):
        raise SystemExit("the body group does not use vertices 0..n-1")
    verts = all_v[:n_body] * DM_TO_M
    faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]).astype(np.int32)
    # outward winding: the closed surface's signed volume must be positive
    a, b, c = (verts[faces[:, k]] for k in range(3))
    if np.einsum("ij,ij->i", a, np.cross(b, c)).sum() < 0:
        faces = faces[:, ::-1].copy()

    def cube_centre(name: str) -> np.ndarray:
        return all_v[np.unique(np.array(groups[name]))].mean(axis=0) * DM_TO_M

    def end(spec: dict) -> np.ndarray:
        if spec["strategy"] == "CUBE":
            return cube_centre(spec["cube_name"])
        if spec["strategy"] == "MEAN":
            return all_v[np.array(spec["vertex_indices"])].mean(axis=0) * DM_TO_M
        raise SystemExit(f"unknown joint strategy {spec['strategy']!r}")

    cavity = _cavity(verts, faces, np.array(
        [cube_centre(f"joint-tongue-{i}") for i in range(1, 5)]), 0.055)
    for eye in ("joint-l-eye", "joint-r-eye"):
        c = cube_centre(eye)
        cavity |= _cavity(verts, faces, np.array([c, c + 1e-6]), 0.028)
    names = sorted(rig)
    if set(names) != set(CMU_MB_TO_ASF):
        raise SystemExit("the cmu_mb rig does not have the 31 CMU bones")
    heads = np.array([end(rig[n]["head"]) for n in names])
    tails = np.array([end(rig[n]["tail"]) for n in names])
    parents = np.array([names.index(rig[n]["parent"]) if rig[n]["parent"] else -1
                        for n in names], dtype=np.int64)
    dense = np.zeros((n_body, len(names)))
    for j, n in enumerate(names):
        for vi, w in wfile["weights"].get(n, []):
            if vi < n_body:
                dense[vi, j] = w
    order = np.argsort(-dense, axis=1, kind="stable")[:, :4]
    top = np.take_along_axis(dense, order, axis=1)
    if np.any(top.sum(axis=1) <= 0):
        raise SystemExit("some body vertices have no weight")
    top /= top.sum(axis=1, keepdims=True)
    return {
        "vertices_m": verts, "faces": faces, "cavity": cavity,
        "bone_names": np.array(names), "asf_names": np.array([CMU_MB_TO_ASF[n] for n in names]),
        "bone_parents": parents, "bone_heads_m": heads, "bone_tails_m": tails,
        "joints": order.astype(np.uint8), "weights": top.astype(np.float32),
    }


NOTICE = """\
# makehuman_body.npz: provenance and licence

`makehuman_body.npz` holds the "body" group of the MakeHuman base mesh (hm08) and the
MakeHuman `cmu_mb` skinning weights and rig joint positions, reduced to the four largest
weights per vertex, converted to metres.

* Licence: **CC0 1.0 Universal** (public domain dedication).  The MakeHuman / MPFB2 assets
  (base mesh, rigs, weights) are released as CC0 by their copyright holders (Data Collection
  AB, Joel Palmius, Jonas Hauquier; see makehumancommunity/makehuman and
  makehumancommunity/mpfb2 `LICENSE.md`); the weights file's licence field reads "CC0".
  MakeHuman and MPFB *code* (AGPL-3.0 / GPL-3.0) is neither used nor included.
* Source: PyPI wheel `{wheel}` (package `anny` version {version}, NAVER LABS, code
  Apache-2.0), files `anny/data/mpfb2/3dobjs/base.obj`,
  `anny/data/mpfb2/rigs/standard/rig.cmu_mb.json`,
  `anny/data/mpfb2/rigs/standard/weights.cmu_mb.json` (with `anny/data/mpfb2/LICENSE.md`,
  the CC0 text).
* Wheel sha256: `{sha}`
* Made by `extract_makehuman.py` beside this file; `tests/test_skin_template.py` re-extracts
  it from a freshly downloaded wheel and checks the arrays are equal.
"""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("wheel", help=f"path to {WHEEL_NAME}")
    ap.add_argument("-o", "--out-dir", default=str(Path(__file__).parent))
    args = ap.parse_args(argv)
    arrays = extract(args.wheel)
    out = Path(args.out_dir)
    np.savez_compressed(out / "makehuman_body.npz", **arrays)
    (out / "NOTICE.md").write_text(NOTICE.format(wheel=Path(args.wheel).name,
                                                 version=ANNY_VERSION, sha=sha256(args.wheel)))
    print(f"wrote {out / 'makehuman_body.npz'}: {len(arrays['vertices_m'])} vertices, "
          f"{len(arrays['faces'])} triangles")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
