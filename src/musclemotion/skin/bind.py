"""Binding the template body to one subject: proportions, bind pose, weights, push-out.

Bind pose ("the template's A-pose in ASF terms").  Every ASF bone j corresponds to a
template segment: from the template point of its start (the template end of its ASF
parent; the pelvis, ``Hips`` head, for children of the root) to the tail of its rig bone.
Its bind rotation swings the parent's: ``R_j = Rmin(R_parent d_j -> u_j) @ R_parent``
(``d_j`` its ASF rest direction, ``u_j`` the template segment's direction, ``Rmin`` the
smallest rotation), so a hinge keeps its parent's twist and the template's elbow and knee
bend in the plane they bend in; the root's is the identity (the template faces +Z with its
left at +X, as the CMU rest frame).  Starts chain the subject's bone lengths from the root,
placed at the template's pelvis.

Proportions.  A template vertex ``v`` with weights ``w_k`` on bones ``j_k`` goes to
``sum_k w_k f_j(v)``, where ``f_j`` maps bone j's template segment onto its bind segment:
along the axis, the part of ``v - head`` inside the segment is scaled by
``k_j = L_asf / L_template`` (outside it by the girth factor; bones without a child in
the skin, whose ends are arbitrary, use the girth factor too), across the axis by the
girth factor ``g``, the ratio of the subject's and the template's leg-spine-head chain
(CMU spines and forearms are divided unlike the template's, so a bone's own length ratio
is no measure of its girth); the root scales by ``g`` about the pelvis.  Each joint's end
points map to the same place from both of its bones, so the fitted surface stays
continuous.

Girth fit (:func:`musclemotion.skin.fit.girth_fit`): each part's cross-sections scaled
about its bone's axis to hold its bones and muscles, before the push-out.

Push-out (:func:`musclemotion.skin.fit.push_out_skin`): the bone and muscle meshes are posed
at the bind pose;
skin vertices closer than ``clearance_m`` (+ a margin) to them, or with them outside,
move out along their normals by a smoothed amount until every inner point is at least
``clearance_m`` inside (measured to the skin's surface, not just its vertices).  Moved
vertices take the weights of the inner part that pushed them, blended by how far they
moved.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..anatomy.calibration import minimal_rotation
from ..kinematics.forward import axis_matrices, rest_pose
from ..kinematics.poses import Poses
from ..skeleton import Skeleton, scale_to_metres
from .template import Template, load_template, template_path

#: bones whose lengths give the girth factor (template vs subject)
_HEIGHT_CHAIN = ("lfemur", "ltibia", "lowerback", "upperback", "thorax", "lowerneck",
                 "upperneck", "head")


@dataclass(frozen=True)
class SkinBinding:
    """The skin fitted to one subject, at its bind pose (the contract for every output).

    Attributes:
        joint_names: ``J`` ASF joint names (as in ``Poses.joint_names``) the skin uses.
        joint_index: ``[J]`` int, index of each into ``Poses.joint_names``.
        joints: ``[V, 4]`` uint16, indices into ``joint_names``.
        weights: ``[V, 4]`` float32, rows summing to 1.
        bind_vertices_m: ``[V, 3]`` float64 world metres at the bind pose.
        faces: ``[T, 3]`` int32, counter-clockwise seen from outside.
        uvs: ``[V, 2]`` float32 texture coordinates, or ``None`` (the template's UVs are
            per face corner, so none are given).
        bind_globals: ``[J, 4, 4]`` each joint's global transform at bind: rotation =
            ``Poses.rotations[:, j]``, translation = ``Poses.starts[:, j]`` (metres).
        inverse_bind: ``[J, 4, 4]`` ``inv(bind_globals)``.
        bind_poses: the bind pose as one-frame :class:`Poses` of the skeleton (metres).
        skeleton: the subject's skeleton.
        anchors: the muscle anchors (:class:`MuscleAnchors`) or ``None``.
        pushed_mm: ``[V]`` how far the push-out moved each vertex, millimetres.
        info: figures of the fit (``girth``, ``min_clearance_mm``, ...).
    """

    joint_names: tuple[str, ...]
    joint_index: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    bind_vertices_m: np.ndarray
    faces: np.ndarray
    uvs: np.ndarray | None
    bind_globals: np.ndarray
    inverse_bind: np.ndarray
    bind_poses: Poses
    skeleton: Skeleton
    anchors: Any = None
    pushed_mm: np.ndarray | None = None
    table: Any = None
    calibration: Any = None
    info: dict = field(default_factory=dict)

    @property
    def n_vertices(self) -> int:
        """Number of skin vertices V."""
        return int(self.bind_vertices_m.shape[0])

    def skinning_matrices(self, poses: Poses) -> np.ndarray:
        """``[F, J, 3, 4]`` ``G_j(t) @ inverse_bind_j`` (top three rows) for ``poses``."""
        poses = poses.in_metres()
        rot = poses.rotations[:, self.joint_index]
        tr = poses.starts[:, self.joint_index]
        inv = self.inverse_bind
        out = np.empty((poses.n_frames, len(self.joint_names), 3, 4))
        out[..., :3] = rot @ inv[:, :3, :3]
        out[..., 3] = np.einsum("fjab,jb->fja", rot, inv[:, :3, 3]) + tr
        return out


def _segments(tpl: Template, names_all: tuple[str, ...], parents: np.ndarray,
              names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Template start and end ``[J, 3]`` of each skin joint ``names`` (a subset of the
    skeleton's joints ``names_all`` with joint ``parents``): a bone starts at the template
    end of its nearest ancestor the skin has (the pelvis for the root)."""
    pelvis = tpl.bone_heads_m[tpl.bone("root")]
    start = np.empty((len(names), 3))
    end = np.empty((len(names), 3))
    for i, n in enumerate(names):
        if n == "root":
            start[i] = end[i] = pelvis
            continue
        p = int(parents[names_all.index(n)])
        while names_all[p] not in names:
            p = int(parents[p])
        start[i] = end[names.index(names_all[p])]
        end[i] = tpl.bone_tails_m[tpl.bone(n)]
    return start, end


def bind_pose(skeleton: Skeleton, template: Template | None = None
              ) -> tuple[Poses, np.ndarray, np.ndarray, tuple[str, ...]]:
    """The bind pose of ``skeleton``: one-frame :class:`Poses` in metres, the template
    segment starts and ends ``[J, 3]`` of the skin joints, and their names.

    See the module docstring for the rule."""
    tpl = template or load_template()
    rest = rest_pose(skeleton, units="m")
    names_all = tuple(rest.joint_names)
    names = tuple(n for n in names_all if n in tpl.asf_names)
    t_start, t_end = _segments(tpl, names_all, rest.parents, names)
    n_j = len(names_all)
    rot = np.tile(np.eye(3), (n_j, 1, 1))
    starts = np.zeros((n_j, 3))
    ends = np.zeros((n_j, 3))
    starts[0] = ends[0] = tpl.bone_heads_m[tpl.bone("root")]
    lengths = np.linalg.norm(rest.ends[0] - rest.starts[0], axis=1)
    dirs = rest.ends[0] - rest.starts[0]
    for j in range(1, n_j):
        p = int(rest.parents[j])
        d = dirs[j]
        rp = rot[p]
        if names_all[j] in names and lengths[j] > 0:
            i = names.index(names_all[j])
            u = t_end[i] - t_start[i]
            rot[j] = minimal_rotation(rp @ d, u) @ rp if np.linalg.norm(u) > 1e-9 else rp
        else:
            rot[j] = rp
        starts[j] = ends[p]
        ends[j] = starts[j] + rot[j] @ d
    cmat = np.concatenate([np.eye(3)[None], axis_matrices(skeleton)])
    scale, rule = scale_to_metres(skeleton)
    poses = Poses(joint_names=names_all, parents=rest.parents, rotations=rot[None],
                  axes=(rot @ cmat)[None], starts=starts[None], ends=ends[None],
                  frame_numbers=np.array([1], dtype=np.int64), fps=120.0, units="m",
                  scale_used=float(scale), scale_rule=rule)
    return poses, t_start, t_end, names


def _girth(skeleton: Skeleton, tpl: Template, t_start: np.ndarray, t_end: np.ndarray,
           names: tuple[str, ...], bind: Poses) -> float:
    """Subject / template length of the leg-spine-head chain (1 if a bone is missing)."""
    sub = tem = 0.0
    for n in _HEIGHT_CHAIN:
        if n not in names:
            return 1.0
        i = names.index(n)
        j = bind.index(n)
        sub += float(np.linalg.norm(bind.ends[0, j] - bind.starts[0, j]))
        tem += float(np.linalg.norm(t_end[i] - t_start[i]))
    return sub / tem if tem > 0 else 1.0


def fit_vertices(skeleton: Skeleton, template: Template | None = None) -> dict:
    """The template fitted to ``skeleton`` at its bind pose, before the push-out.

    Returns ``{"vertices_m" [V, 3], "joints" [V, 4] (into names), "weights" [V, 4],
    "names", "bind" (Poses), "girth"}``."""
    tpl = template or load_template()
    bind, t_start, t_end, names = bind_pose(skeleton, tpl)
    g = _girth(skeleton, tpl, t_start, t_end, names, bind)
    # rig bone -> skin joint: its ASF bone, or the nearest rig ancestor the skeleton has
    rig_to_joint = np.empty(len(tpl.bone_names), dtype=np.int64)
    for b in range(len(tpl.bone_names)):
        k = b
        while tpl.asf_names[k] not in names:
            k = int(tpl.bone_parents[k])
        rig_to_joint[b] = names.index(tpl.asf_names[k])
    v = np.asarray(tpl.vertices_m, dtype=float)
    jt = rig_to_joint[np.asarray(tpl.joints, dtype=np.int64)]                   # [V, 4]
    w = np.asarray(tpl.weights, dtype=float)
    ji = np.array([bind.index(n) for n in names])
    b_start = bind.starts[0, ji]
    b_end = bind.ends[0, ji]
    t_len = np.linalg.norm(t_end - t_start, axis=1)
    b_len = np.linalg.norm(b_end - b_start, axis=1)
    u = (t_end - t_start) / np.where(t_len > 1e-9, t_len, 1.0)[:, None]
    k_ax = np.where(t_len > 1e-9, b_len / np.where(t_len > 1e-9, t_len, 1.0), g)
    # a bone with no child in the skin (head, toes, fingers) ends nowhere in particular:
    # its length is no measure of the body part, so it scales by the girth factor
    has_child = np.zeros(len(names), dtype=bool)
    for n in names:
        p = int(bind.parents[bind.index(n)])
        if p >= 0 and bind.joint_names[p] in names:
            has_child[names.index(bind.joint_names[p])] = True
    k_ax[~has_child] = g
    g_j = np.full(len(names), g)
    is_root = np.array([n == "root" for n in names])
    out = np.zeros_like(v)
    for k in range(4):
        j = jt[:, k]
        p = v - t_start[j]
        a = np.einsum("vi,vi->v", p, u[j])
        r = p - a[:, None] * u[j]
        ln = t_len[j]
        inside = np.clip(a, 0.0, ln)
        a_new = inside * k_ax[j] + (a - inside) * g_j[j]
        f = b_start[j] + a_new[:, None] * u[j] + g_j[j][:, None] * r
        f[is_root[j]] = (b_start[j] + g * p)[is_root[j]]
        out += w[:, k:k + 1] * f
    return {"vertices_m": out, "joints": jt, "weights": w, "names": names, "bind": bind,
            "girth": g}


def _skeleton_key(skeleton: Skeleton, extra: str = "") -> str:
    """A digest of what the binding depends on (bone names, directions, lengths, axes)."""
    h = hashlib.sha256(extra.encode())
    for b in skeleton.bones:
        h.update(b.name.encode())
        h.update(np.asarray(b.direction, dtype=float).tobytes())
        h.update(np.float64(b.length).tobytes())
        h.update(np.asarray(b.axis, dtype=float).tobytes())
    h.update(np.float64(scale_to_metres(skeleton)[0]).tobytes())
    return h.hexdigest()


@lru_cache(maxsize=1)
def _template_digest() -> str:
    """sha256 of the shipped template file (part of the disk cache key)."""
    return hashlib.sha256(template_path().read_bytes()).hexdigest()


@lru_cache(maxsize=1)
def inputs_digest() -> str:
    """sha256 of everything else a default binding is computed from: the package's data
    files (the muscle table, the anatomy tables, the template) and its Python sources
    (:func:`tree_digest` of the installed package).  Part of the disk cache key, so a
    binding cached before the muscle table grew (the leg and trunk muscles) or the code
    changed is never read back: the push-out must enclose the muscles there are now."""
    return tree_digest(Path(__file__).resolve().parents[1])


def tree_digest(base: Path) -> str:
    """sha256 of the names and contents of the source and data files under ``base``."""
    h = hashlib.sha256()
    files = sorted(q for q in base.rglob("*") if q.is_file() and "__pycache__" not in q.parts
                   and q.suffix in (".py", ".toml", ".json", ".npz", ".md", ".asf", ".amc"))
    for q in files:
        h.update(str(q.relative_to(base)).encode())
        h.update(hashlib.sha256(q.read_bytes()).digest())
    return h.hexdigest()


def compact_joints(joints: np.ndarray, weights: np.ndarray, n_joints: int
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Merge repeated joint indices in each row, keep the four largest, renormalise:
    ``joints [V, 4]`` uint16 and ``weights [V, 4]`` float32 (unused slots weight 0)."""
    n_v = joints.shape[0]
    dense = np.zeros((n_v, n_joints))
    np.add.at(dense, (np.repeat(np.arange(n_v), joints.shape[1]), joints.reshape(-1)),
              weights.reshape(-1))
    order = np.argsort(-dense, axis=1, kind="stable")[:, :4]
    w = np.take_along_axis(dense, order, axis=1)
    w /= w.sum(axis=1, keepdims=True)
    return order.astype(np.uint16), w.astype(np.float32)


def reference_poses(skeleton: Skeleton) -> list[Poses]:
    """Poses (one frame each, metres) the push-out encloses besides the bind pose: the ASF
    rest pose.  (Arms hanging as well made the push-out diverge on the sample: a later
    step.)"""
    return [rest_pose(skeleton, units="m")]


def _skin_parents(bind: Poses, names: tuple[str, ...]) -> np.ndarray:
    """``[J]`` each skin joint's nearest ancestor among the skin joints (-1 for none)."""
    out = np.full(len(names), -1, dtype=np.int64)
    for i, n in enumerate(names):
        p = int(bind.parents[bind.index(n)])
        while p >= 0 and bind.joint_names[p] not in names:
            p = int(bind.parents[p])
        if p >= 0:
            out[i] = names.index(bind.joint_names[p])
    return out


#: skin joints the girth fit treats as one part (the trunk), on one axis from the first's
#: start to the last's end
GIRTH_TRUNK = ("lowerback", "upperback", "thorax")


def girth_parts(bind: Poses, names: tuple[str, ...]
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The girth fit's parts: segment starts and ends ``[J, 3]`` (world metres at bind)
    and ``group [J]`` each skin joint's part (itself, or the first of
    :data:`GIRTH_TRUNK` for the trunk's joints)."""
    ji = np.array([bind.index(n) for n in names], dtype=np.int64)
    starts, ends = bind.starts[0, ji].copy(), bind.ends[0, ji].copy()
    group = np.arange(len(names))
    trunk = [names.index(n) for n in GIRTH_TRUNK if n in names]
    if len(trunk) > 1:
        group[trunk] = trunk[0]
        ends[trunk[0]] = ends[trunk[-1]]
    return starts, ends, group


def _transforms(rot: np.ndarray, trans: np.ndarray) -> np.ndarray:
    out = np.zeros((len(rot), 4, 4))
    out[:, :3, :3] = rot
    out[:, :3, 3] = trans
    out[:, 3, 3] = 1.0
    return out


#: the girth fit leaves this much more than the clearance (the push-out evens it out)
GIRTH_MARGIN_M = 0.004

#: bump when the binding's computation changes (invalidates the disk cache); 15: the
#: multi-belly segments' frames at bind are carried from the rest pose,
#: which moves the deltoid, gluteal and adductor magnus bellies the skin encloses by up to
#: 19 mm at bind; 16: with it, buried sheets pulled back at the push cap, by a muscle's
#: points of their own part and the mouth's and eyes' sockets; 17: the
#: cones drawn from origin to insertion (their chord's length, not their path's); 18: a
#: cone's radius at most half its length, and the exact passes ask a point outside the
#: skin by its winding number where its nearest face's plane alone says inside; 19: a
#: folded sheet's exit also sought along its face's corners' normals (the sample's left
#: forefoot, a toe's wall stopped 0.5 mm from the toe bones)
CACHE_VERSION = "19"


def cache_dir() -> Path | None:
    """Where bindings are kept between runs: ``$MUSCLEMOTION_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/musclemotion/skin`` (``~/.cache``); ``None`` when
    ``MUSCLEMOTION_CACHE_DIR`` is empty or ``off``."""
    env = os.environ.get("MUSCLEMOTION_CACHE_DIR")
    if env is not None:
        return None if env in ("", "off", "0") else Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "musclemotion" / "skin"


def _load_cached(path: Path) -> dict | None:
    try:
        with np.load(path, allow_pickle=False) as d:
            return {k: d[k] for k in d.files}
    except (OSError, ValueError, KeyError):
        return None


def _save_cached(path: Path, arrays: dict) -> None:
    """Best effort: a cache that cannot be written is no error."""
    from ..atomic import atomic_path
    from ..errors import MusclemotionError
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)
    except (OSError, MusclemotionError):
        pass


def bind_skin(skeleton: Skeleton, *, table: Any = None, calibration: Any = None,
              push_out: bool = True, clearance_m: float = 0.002) -> SkinBinding:
    """The skin of ``skeleton``: the template fitted to its proportions at the bind pose,
    pushed out over its bones and muscles (``table``: the muscle table, default the
    shipped one; ``calibration``: the anatomy calibration, default ``calibrate``), with
    muscle anchors for the bulge.

    Cached per skeleton (same bones, directions, lengths and axes): in this process for
    any table/calibration (by identity), and on disk (:func:`cache_dir`) for the default
    ones (keyed also by :func:`inputs_digest`: the muscle table, anatomy data and code).
    A cold bind takes several seconds (the push-out), a cached one milliseconds."""
    key = _skeleton_key(skeleton, f"{id(table)}/{id(calibration)}/{push_out}/{clearance_m}")
    hit = _CACHE.get(key)
    if hit is not None:
        return hit
    disk = None
    if table is None and calibration is None and cache_dir() is not None:
        digest = _skeleton_key(skeleton, f"v{CACHE_VERSION}/{push_out}/{clearance_m}/"
                                         f"{_template_digest()}/{inputs_digest()}")
        disk = cache_dir() / f"bind-{digest[:32]}.npz"
    fit = fit_vertices(skeleton)
    names = fit["names"]
    bind: Poses = fit["bind"]
    joints, weights = compact_joints(fit["joints"], fit["weights"], len(names))
    ji = np.array([bind.index(n) for n in names], dtype=np.int64)
    globals_ = _transforms(bind.rotations[0, ji], bind.starts[0, ji])
    tpl = load_template()
    verts = fit["vertices_m"]
    info: dict = {"girth": fit["girth"]}
    anchors = None
    pushed = np.zeros(len(verts))
    cached = _load_cached(disk) if disk is not None and disk.exists() else None
    if cached is not None:
        from .fit import MuscleAnchors
        verts = cached["vertices_m"]
        joints, weights = cached["joints"], cached["weights"]
        pushed = cached["pushed_m"]
        info.update(json.loads(str(cached["info"])))
        if "anchor_vertex" in cached:
            keys = tuple((str(a), str(b), int(c)) for a, b, c in cached["anchor_keys"])
            anchors = MuscleAnchors(vertex=cached["anchor_vertex"], key=cached["anchor_key"],
                                    keys=keys, direction=cached["anchor_direction"],
                                    point_m=cached["anchor_point_m"],
                                    alpha=cached["anchor_alpha"])
    elif push_out:
        from .fit import (
            Reach,
            anchor_muscles,
            centre_trunk,
            girth_fit,
            home_joints,
            inner_parts,
            merged,
            pulled_back,
            push_out_skin,
            reach_mask,
        )
        inner = inner_parts(skeleton, bind, table=table, calibration=calibration)
        verts, stats = centre_trunk(verts, joints, weights, names, inner)
        info.update(stats)
        # also enclose the bones and muscles as they are, skinned, in the mocap's rest pose
        # (the clavicles, scapulae and shoulder muscles sit differently there than at the
        # A-pose bind)
        provisional = SkinBinding(
            joint_names=names, joint_index=ji, joints=joints, weights=weights,
            bind_vertices_m=verts, faces=np.ascontiguousarray(tpl.faces, dtype=np.int32),
            uvs=None, bind_globals=globals_, inverse_bind=np.linalg.inv(globals_),
            bind_poses=bind, skeleton=skeleton)
        extra = [pulled_back(skeleton, provisional, verts, p, table=table,
                             calibration=calibration) for p in reference_poses(skeleton)]
        both = merged(inner, *extra)
        g_start, g_end, group = girth_parts(bind, names)
        parents = _skin_parents(bind, names)
        # each inner point's rigid bone as a skin joint (-1: a muscle, or not a skin joint)
        to_skin = np.array([-1] + [names.index(n) if n in names else -1
                                   for n in both.joint_name])
        rigid = to_skin[both.joint + 1]
        home = home_joints(both.points, verts, joints, weights, g_start, g_end, group,
                           rigid=rigid, parents=parents)
        verts, stats = girth_fit(verts, np.asarray(tpl.faces), joints, weights, g_start,
                                 g_end, both.points, clearance_m + GIRTH_MARGIN_M, group,
                                 home=home)
        info.update(stats)
        verts, joints, weights, pushed, stats = push_out_skin(
            verts, np.asarray(tpl.faces), joints, weights, names, both, clearance_m,
            cavity=tpl.cavity, exact=inner,
            reach=Reach(home=home, ok=reach_mask(joints, weights, parents, group),
                        own=reach_mask(joints, weights, parents, group, min_weight=0.5)))
        info.update(stats)
        anchors = anchor_muscles(verts, np.asarray(tpl.faces), inner)
    if disk is not None and cached is None:
        arrays = {"vertices_m": verts, "joints": joints, "weights": weights,
                  "pushed_m": pushed, "info": json.dumps(info)}
        if anchors is not None:
            arrays.update(anchor_vertex=anchors.vertex, anchor_key=anchors.key,
                          anchor_keys=np.array([(a, b, str(c)) for a, b, c in anchors.keys]),
                          anchor_direction=anchors.direction, anchor_point_m=anchors.point_m,
                          anchor_alpha=anchors.alpha)
        _save_cached(disk, arrays)
    binding = SkinBinding(
        joint_names=names, joint_index=ji, joints=joints, weights=weights,
        bind_vertices_m=verts, faces=np.ascontiguousarray(tpl.faces, dtype=np.int32),
        uvs=None, bind_globals=globals_, inverse_bind=np.linalg.inv(globals_),
        bind_poses=bind, skeleton=skeleton, anchors=anchors, pushed_mm=pushed * 1000.0,
        table=table, calibration=calibration, info=info)
    _CACHE[key] = binding
    return binding


_CACHE: dict[str, SkinBinding] = {}
