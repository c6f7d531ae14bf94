"""A slow, independent forward-kinematics reference written from the Acclaim spec.

Plain Python loops over frames and bones, its own elementary rotation matrices, and a
breadth-first traversal of the hierarchy built from ``skeleton.parents``.  It shares no
code with :mod:`musclemotion.kinematics`; tests compare the fast code against it.  A bone's
rotation channels are composed in their listed order, except under
``:FORCE-ALL-JOINTS-BE-3DOF`` (``motion.force_all_3dof``), where, as in mocapPlayer's
drawing code, it is ``Rz @ Ry @ Rx`` of the values named rx, ry, rz.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np


def rot(axis: str, angle_rad: float) -> np.ndarray:
    """Right-handed rotation about a coordinate axis, for column vectors."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    if axis == "x":
        return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])
    if axis == "z":
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    raise ValueError(axis)


def compose(pairs: list[tuple[str, float]]) -> np.ndarray:
    """First pair applied first: ``R = R_last ... R_first``."""
    m = np.eye(3)
    for axis, ang in pairs:
        m = rot(axis, ang) @ m
    return m


def reference_fk(skeleton, motion, frames=None):
    """Per-frame FK; returns (rotations, starts, ends) lists indexed [frame][joint]."""
    k_sk = math.pi / 180 if skeleton.units.angle.lower().startswith("deg") else 1.0
    k_mo = math.pi / 180 if motion.angle_unit.lower().startswith("deg") else 1.0
    names = [b.name for b in skeleton.bones]
    children: dict[int, list[int]] = {-1: []}
    for i, p in enumerate(skeleton.parents):
        children.setdefault(int(p), []).append(i)
    frames = range(motion.values.shape[0]) if frames is None else frames
    out_r, out_s, out_e = [], [], []
    for f in frames:
        row = motion.values[f]
        ch: dict[str, list[tuple[str, float]]] = {}
        for c, (bone, dof) in enumerate(motion.channels):
            ch.setdefault(bone, []).append((dof.lower(), float(row[c])))
        root = skeleton.root
        rvals = dict(ch.get("root", []))
        pos = np.array([float(root.position[k]) + rvals.get(t, 0.0)
                        for k, t in enumerate(("tx", "ty", "tz"))])
        order = root.axis.lower()
        orient = compose([(a, float(root.orientation["xyz".index(a)]) * k_sk) for a in order])
        rr = orient @ compose([(a, rvals.get("r" + a, 0.0) * k_mo) for a in order])
        n = len(skeleton.bones) + 1
        R = [None] * n
        S = [None] * n
        E = [None] * n
        R[0], S[0], E[0] = rr, pos, pos
        queue = deque(children.get(-1, []))
        while queue:
            i = queue.popleft()
            b = skeleton.bones[i]
            p = int(skeleton.parents[i]) + 1
            cm = compose([(a.lower(), float(b.axis["xyz".index(a.lower())]) * k_sk)
                          for a in b.axis_order])
            rot_pairs, t, stretch = [], np.zeros(3), 0.0
            for dof, v in ch.get(names[i], []):
                if dof in ("rx", "ry", "rz"):
                    rot_pairs.append((dof[1], v * k_mo))
                elif dof == "l":
                    stretch += v
                else:
                    t["xyz".index(dof[1])] += v
            if getattr(motion, "force_all_3dof", False):
                # mocapPlayer: the values go to rx, ry, rz by name, then Rz Ry Rx
                by_axis = dict(rot_pairs)
                m = (rot("z", by_axis.get("z", 0.0)) @ rot("y", by_axis.get("y", 0.0))
                     @ rot("x", by_axis.get("x", 0.0)))
            else:
                m = compose(rot_pairs)
            r = R[p] @ cm @ m @ cm.T
            d = np.asarray(b.direction, dtype=float)
            S[i + 1] = E[p]
            E[i + 1] = E[p] + r @ (d * (b.length + stretch)) + R[p] @ cm @ t
            R[i + 1] = r
            queue.extend(children.get(i, []))
        out_r.append(R)
        out_s.append(S)
        out_e.append(E)
    return np.array(out_r), np.array(out_s), np.array(out_e)


def shared_pairs(asfamc_dir) -> list[tuple[object, object]]:
    """(ASF path, AMC path) for every AMC in the shared set.

    Uses the project's table ``tests/shared_pairs.py`` when present; otherwise pairs via
    MANIFEST.tsv (:func:`manifest_pairs`).
    """
    from pathlib import Path

    try:
        from shared_pairs import amc_pairs
    except ImportError:
        return manifest_pairs(asfamc_dir)
    return [(p.asf, p.amc) for p in amc_pairs(Path(asfamc_dir))]


def shared_pairs_if_present() -> list[tuple[object, object]]:
    """:func:`shared_pairs` of the shared data set (``conftest.shared_root()``), or ``[]``
    when it is absent (for parametrising at import time)."""
    from conftest import shared_root

    d = shared_root() / "data" / "asfamc"
    return shared_pairs(d) if (d / "MANIFEST.tsv").is_file() else []


def manifest_pairs(asfamc_dir) -> list[tuple[object, object]]:
    """(ASF path, AMC path) for every AMC in the shared set, paired via MANIFEST.tsv.

    An AMC pairs with the ASF of the same subject in its own folder (or the folder's only
    ASF); failing that, with a full skeleton of the same subject from another folder.
    """
    import csv
    from pathlib import Path

    root = Path(asfamc_dir)
    with open(root / "MANIFEST.tsv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh, delimiter="\t"))
    asfs = [r for r in rows if r["file"].lower().endswith(".asf")]
    pairs = []
    for r in rows:
        if not r["file"].lower().endswith(".amc"):
            continue
        folder = r["file"].split("/")[0]
        here = [a for a in asfs if a["file"].split("/")[0] == folder]
        same = [a for a in here if a["subject"] == r["subject"]]
        if not same and len(here) == 1:
            same = here
        if not same:
            same = [a for a in asfs if a["subject"] == r["subject"]
                    and "subset" not in a["motion"]]
        if len(same) != 1:
            raise LookupError(f"cannot pair {r['file']}: candidates {[a['file'] for a in same]}")
        pairs.append((root / same[0]["file"], root / r["file"]))
    return pairs
