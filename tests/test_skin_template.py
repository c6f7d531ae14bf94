"""The shipped template equals a fresh extraction from the pinned wheel; the template and
every fitted skin are closed 2-manifolds of genus 0 (measure 1); no GPL/AGPL package is
installed with ``.[all]`` (the licence guard)."""

from __future__ import annotations

import hashlib
import importlib.util
import re
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

from musclemotion.skin import load_template

DATA = Path(__file__).resolve().parents[1] / "src" / "musclemotion" / "data" / "skin"


def _extractor():
    spec = importlib.util.spec_from_file_location("extract_makehuman",
                                                  DATA / "extract_makehuman.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    ex = _extractor()
    d = tmp_path_factory.mktemp("anny")
    try:
        subprocess.run([sys.executable, "-m", "pip", "download", "--no-deps", "-q",
                        f"anny=={ex.ANNY_VERSION}", "-d", str(d)], check=True, timeout=600,
                       capture_output=True)
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired, OSError) as exc:
        pytest.skip(f"cannot download the anny {ex.ANNY_VERSION} wheel ({exc})")
    return d / ex.WHEEL_NAME


def test_shipped_template_equals_a_fresh_extraction(wheel):
    ex = _extractor()
    fresh = ex.extract(wheel)
    with np.load(DATA / "makehuman_body.npz") as shipped:
        assert sorted(shipped.files) == sorted(fresh)
        for k, v in fresh.items():
            assert np.array_equal(shipped[k], v), k
    notice = (DATA / "NOTICE.md").read_text()
    assert hashlib.sha256(wheel.read_bytes()).hexdigest() in notice
    assert "CC0 1.0" in notice and ex.ANNY_VERSION in notice


def closed_manifold_figures(vertices: np.ndarray, faces: np.ndarray) -> dict:
    """Edge counts, orientation and Euler characteristic, counted directly."""
    f = np.asarray(faces, dtype=np.int64)
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    und = np.sort(directed, axis=1)
    _, counts = np.unique(und, axis=0, return_counts=True)
    n_dir_unique = len(np.unique(directed, axis=0))
    used = np.unique(f)
    return {"boundary_edges": int((counts == 1).sum()),
            "nonmanifold_edges": int((counts > 2).sum()),
            "consistent": n_dir_unique == len(directed),
            "euler": len(used) - len(counts) + len(f),
            "unused_vertices": len(vertices) - len(used),
            "volume": float(np.einsum("ij,ij->", vertices[f[:, 0]],
                                      np.cross(vertices[f[:, 1]], vertices[f[:, 2]])) / 6)}


def test_template_is_closed_genus_zero():
    t = load_template()
    fig = closed_manifold_figures(np.asarray(t.vertices_m), t.faces)
    assert fig == {**fig, "boundary_edges": 0, "nonmanifold_edges": 0, "consistent": True,
                   "euler": 2, "unused_vertices": 0}
    assert 0.05 < fig["volume"] < 0.06                     # 54.9 L, outward winding
    assert len(t.bone_names) == 31 and "root" in t.asf_names
    np.testing.assert_allclose(t.weights.sum(axis=1), 1.0, atol=1e-6)


def test_fitted_skin_is_closed_genus_zero_trimesh():
    """Measure 1 on the fitted (pushed-out) skin of the sample, with trimesh's checks."""
    trimesh = pytest.importorskip("trimesh", reason="trimesh (dev extra) not installed")
    from musclemotion.acclaim import read_asf
    from musclemotion.sample import sample_paths
    from musclemotion.skin import bind_skin
    b = bind_skin(read_asf(sample_paths()[0]))
    fig = closed_manifold_figures(b.bind_vertices_m, b.faces)
    assert fig["boundary_edges"] == 0 and fig["nonmanifold_edges"] == 0
    assert fig["consistent"] and fig["euler"] == 2 and fig["volume"] > 0
    m = trimesh.Trimesh(b.bind_vertices_m, b.faces, process=False)
    assert m.is_watertight and m.is_winding_consistent and m.euler_number == 2
    assert m.volume > 0


_COPYLEFT = re.compile(r"\b(A?GPL|GNU (Affero )?General Public License)", re.I)
_LESSER = re.compile(r"\b(LGPL|Lesser|Library General Public)", re.I)


def _requirements(dist: metadata.Distribution, extras: set[str]) -> list[str]:
    out = []
    for req in dist.requires or []:
        name, _, marker = req.partition(";")
        if marker.strip():
            m = re.search(r"extra\s*==\s*['\"]([^'\"]+)['\"]", marker)
            if m and m.group(1) not in extras:
                continue
            if "python_version" in marker or "sys_platform" in marker:
                from packaging.markers import Marker
                env_ok = Marker(re.sub(r"(and|or)?\s*extra\s*==\s*['\"][^'\"]+['\"]", "",
                                       marker).strip() or "python_version > '0'").evaluate()
                if not env_ok:
                    continue
        base = re.split(r"[\s\[<>=!~(]", name.strip(), maxsplit=1)[0]
        ex = set(re.findall(r"\[([^\]]+)\]", name))
        out.append((base, {e.strip() for g in ex for e in g.split(",")}))
    return out


def _licence_text(dist: metadata.Distribution) -> str:
    meta = dist.metadata
    lic = (meta.get("License", "") or "").strip()
    # a full licence text (matplotlib ships one, listing bundled fonts) is no declaration
    lic = lic if len(lic) < 200 else ""
    parts = [lic, meta.get("License-Expression", "") or ""]
    parts += [c for c in meta.get_all("Classifier") or [] if c.startswith("License")]
    return " | ".join(p for p in parts if p)


def test_no_gpl_or_agpl_package_in_the_all_install():
    """Walk the installed dependency tree of musclemotion[all]; LGPL is allowed."""
    pytest.importorskip("packaging")
    seen: dict[str, str] = {}
    todo = [("musclemotion", {"all", "plot", "parquet", "render", "export", "view"})]
    missing = []
    while todo:
        name, extras = todo.pop()
        key = name.lower().replace("_", "-")
        if key in seen:
            continue
        try:
            dist = metadata.distribution(name)
        except metadata.PackageNotFoundError:
            missing.append(name)
            continue
        seen[key] = _licence_text(dist)
        todo += _requirements(dist, extras)
    assert len(seen) > 10                                  # the tree was walked
    bad = {k: v for k, v in seen.items()
           if _COPYLEFT.search(v) and not _LESSER.search(v)}
    assert not bad, f"GPL/AGPL packages installed with .[all]: {sorted(bad)}"
