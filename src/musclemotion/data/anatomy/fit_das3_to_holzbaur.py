"""Refit ``das3_to_holzbaur.json`` from the shared anatomy data (a maintenance script, not
imported by the library).

Usage: ``python fit_das3_to_holzbaur.py SHARED/data/anatomy [OUT.json]`` (prints the maps and
the attachment distances; writes OUT.json, default: print only).

Per bone, a map ``p_ours = matrix @ p_das3 + t`` starting from the documented axis change
of the DAS3 thorax (x_ours = -z, y = y, z_ours = x) is fitted by least squares so that
(1) the arm26 and TSM2019 origins/insertions of the elbow muscles, deltoid and pectoralis
major on that bone lie within 2 mm of the DAS3 bone surface (point-to-triangle) and
(2) the joint centres of the two models agree (weights below).  Humerus, ulna, radius:
rotation + translation + isotropic scale.  Clavicle: rotation + translation + separate
axial/transverse scales, its lateral end at our AC.  Scapula: rotation fixed at the
anatomical estimate (scapular plane 35 deg from the frontal plane), translation + scale.
Thorax: rotation fixed (the documented axis change), lateral translation 0.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from musclemotion.anatomy import model as M
from musclemotion.anatomy.das3 import DAS3_MESHES
from musclemotion.geometry.bones import surface_distance
from musclemotion.geometry.obj import load_obj

P = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
RAD_D = np.array([0.0171, -0.0133, -0.0163])          # DAS3 radius origin in ulna_r
HAND_D = np.array([0.0169, -0.2251, -0.0712])         # DAS3 hand in radius_r
JOINTS = {   # (DAS3 point, our point, weight)
    "humerus": [(np.zeros(3), np.zeros(3), 1.0),
                (np.array([0.0058, -0.2907, 0.0049]), M.elbow_in_humerus(), 1.0)],
    "ulna": [(np.zeros(3), np.zeros(3), 1.0), (RAD_D, M.radius_in_ulna(), 1.0),
             (RAD_D + HAND_D, M.wrist_in_ulna(), 0.3)],
    "radius": [(np.zeros(3), np.zeros(3), 0.5), (HAND_D, M.wrist_in_radius(), 0.3)],
    "scapula": [(np.zeros(3), np.zeros(3), 1.0),
                (np.array([0.002, -0.023, -0.0439]), M.gh_in_scapula(), 1.0)],
}


def holzbaur_points(anatomy_dir: Path) -> dict[str, np.ndarray]:
    """arm26/TSM2019 origins and insertions of the seed's muscles per bone, our frames."""
    out: dict[str, list[np.ndarray]] = {b: [] for b in M.BONES}
    keep = ("biceps", "triceps", "brachialis", "deltoid", "pectoralis")
    with open(anatomy_dir / "muscle_path_points.csv", newline="") as fh:
        for r in csv.DictReader(fh):
            if r["source_model"] not in ("arm26", "TSM2019") or r["path_kind"] == "via":
                continue
            if not r["muscle_key"].startswith(keep):
                continue
            p = np.array([float(r["x_m"]), float(r["y_m"]), float(r["z_m"])])
            body, p = M.holzbaur_point(r["body"], r["muscle_key"], p)
            out[body].append(p)
    return {b: np.array(v) for b, v in out.items()}


def _ry(deg: float) -> np.ndarray:
    t = np.radians(deg)
    return np.array([[np.cos(t), 0, np.sin(t)], [0, 1, 0], [-np.sin(t), 0, np.cos(t)]])


def fit_bone(anatomy_dir: Path, bone: str, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(matrix, translation) of one bone (see the module docstring)."""
    mesh = load_obj(anatomy_dir / "bones" / DAS3_MESHES[bone])
    v, f = mesh.vertices, mesh.faces
    joints = JOINTS.get(bone, [])

    def dist(mat: np.ndarray, t: np.ndarray) -> np.ndarray:
        from musclemotion.geometry.scene import Mesh
        return surface_distance(pts, Mesh(v @ mat.T + t, f, v))

    if bone in ("humerus", "ulna", "radius", "clavicle"):
        end = v[np.argmax(v[:, 0])]             # clavicle: DAS3 x runs along the bone

        def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            r = Rotation.from_rotvec(x[:3]).as_matrix() @ P
            if bone == "clavicle":
                return r @ np.diag([np.exp(x[6]), np.exp(x[7]), np.exp(x[7])]), x[3:6]
            return np.exp(x[6]) * r, x[3:6]

        def res(x: np.ndarray) -> np.ndarray:
            mat, t = unpack(x)
            r = list(np.maximum(dist(mat, t) - 0.002, 0.0))
            for a, b, w in joints:
                r += list(w * (mat @ a + t - b))
            if bone == "clavicle":
                r += list(t) + list(0.5 * (mat @ end + t - M.ac_in_clavicle()))
                r += [0.03 * (x[7] - x[6])]
            else:
                r += [0.02 * x[6]]
            return np.array(r + list(0.003 * x[:3]))

        x0 = np.zeros(8 if bone == "clavicle" else 7)
        sol = least_squares(res, x0, diff_step=1e-4)
        return unpack(sol.x)

    r0 = _ry(35.0) @ P if bone == "scapula" else P

    def unpack2(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.array([x[0], x[1], x[2] if bone == "scapula" else 0.0])
        return np.exp(x[3]) * r0, t

    def res2(x: np.ndarray) -> np.ndarray:
        mat, t = unpack2(x)
        r = list(np.maximum(dist(mat, t) - 0.002, 0.0))
        for a, b, w in joints:
            r += list(w * (mat @ a + t - b))
        if bone == "thorax":      # the jugular notch on the surface
            from musclemotion.geometry.scene import Mesh
            r += [0.7 * surface_distance(np.zeros((1, 3)), Mesh(v @ mat.T + t, f, v))[0]]
        return np.array(r + [(0.02 if bone == "scapula" else 0.1) * x[3]])

    sol = least_squares(res2, np.zeros(4), diff_step=1e-4)
    return unpack2(sol.x)


def main(argv: list[str]) -> int:
    anatomy_dir = Path(argv[0])
    pts = holzbaur_points(anatomy_dir)
    here = Path(__file__).with_name("das3_to_holzbaur.json")
    table = json.loads(here.read_text())
    for bone in M.BONES:
        mat, t = fit_bone(anatomy_dir, bone, pts[bone])
        table["bones"][bone] = {"matrix": np.round(mat, 6).tolist(),
                                "translation_m": np.round(t, 6).tolist()}
        print(bone, np.round(mat, 4).tolist(), np.round(t, 4).tolist())
    if len(argv) > 1:
        Path(argv[1]).write_text(json.dumps(table, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
