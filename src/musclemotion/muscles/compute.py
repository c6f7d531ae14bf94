"""Muscle states from anatomical bone frames: paths, lengths, shapes, activation, every
frame at once (loops run over muscles and segments only).

The anatomy object (``musclemotion.anatomy.AnatomyPoses``, or
:class:`~musclemotion.muscles.reference.ReferenceArm` /
:class:`~musclemotion.muscles.reference.ReferenceLeg`) must offer
``to_world(side, bone, points[P, 3]) -> [F, P, 3]`` (world metres of points given in the
right-side model frame of ``bone``: Holzbaur for the arm, LaiUhlrich2022 for the leg,
mirrored for the left side; the mid-line bones, thorax and pelvis, are asked for as side
``""``, one frame for both sides, and left-side points on them are mirrored here) and
``n_frames``; its ``times_s``, ``frame_numbers`` and ``fps`` are used when present.  Only
the muscles whose bones the anatomy poses get rows (:func:`posed_bones`).  The tibial
points and surfaces of a muscle that does not cross the knee are asked for on the frame
``shank`` (:func:`~musclemotion.muscles.table.frame_of`: the tibia without the walker
knee's coupling), on the tibia's where the anatomy has no such frame.

Per row (side, muscle, segment):

1. path = origin, via points and wrap arcs, insertion (cones: origin, control points on
   the chest, insertion); ``length_m`` = its polyline length; rest length from the
   anatomical rest pose; ``strain = length / rest - 1``.
2. size: ``s = rest length / the same path's length on the model at rest`` (Holzbaur arm,
   LaiUhlrich2022 leg: :class:`~musclemotion.muscles.reference.ReferenceBody`);
   volume ``v = table volume * s^3``; tendon length = ``tendon_fraction * rest length``.
3. belly length = length - tendon length (at least ``min_belly_fraction`` of its rest
   value); fusiform / deltoid: ellipsoid semi-axes from :mod:`.fusiform` with the
   activation bulge; cones: :mod:`.multi_attachment`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from ..errors import MusclemotionError
from . import fusiform, multi_attachment, multi_belly
from .activation import apply_overrides, estimate_activation, locomotion_activation
from .reference import MIRROR, ReferenceBody
from .states import Key, LazyTendons, MuscleStates
from .table import (
    BONES,
    FRAME_BONE,
    MIDLINE_BONES,
    MuscleSpec,
    MuscleTable,
    SegmentSpec,
    Wrap,
    frame_of,
    load_muscle_table,
)
from .wrapping import dot, path_lengths, points_along, wrap_cylinder, wrap_sphere

SIDES = ("right", "left")
_BASIS = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
Id = tuple[str, int]


class _Compiled:
    """The table's points gathered per bone, so each (side, bone) needs one to_world call."""

    def __init__(self, table: MuscleTable) -> None:
        bank: dict[str, list[np.ndarray]] = {b: [] for b in BONES}
        seen: dict[tuple[str, bytes], Id] = {}

        def reg(bone: str, p: np.ndarray | list[float]) -> Id:
            """Bank a point (a point given twice on one frame is banked once)."""
            p = np.asarray(p, dtype=float).reshape(3)
            key = (bone, (p + 0.0).tobytes())          # + 0.0: -0.0 and 0.0 alike
            if key not in seen:
                bank.setdefault(bone, []).append(p)
                seen[key] = bone, len(bank[bone]) - 1
            return seen[key]

        self.table = table
        # each muscle's points and surfaces ride on the frames frame_of gives (the tibia's
        # of a muscle crossing only the ankle on the shank); a surface on another frame
        # than its bone's is a surface of its own, "name@frame"
        path_bones = {m.name: table.path_bones(m.name) for m in table.muscles}

        def fr_of(m: MuscleSpec, bone: str) -> str:
            return frame_of(bone, path_bones[m.name])

        def on_frame(m: MuscleSpec, name: str) -> str:
            f = fr_of(m, table.surfaces[name].bone)
            return name if f == table.surfaces[name].bone else f"{name}@{f}"

        self.surfaces = {}
        #: every surface by name (the table's and those on a second frame): its spec
        self.specs: dict[str, Any] = dict(table.surfaces)
        used = {on_frame(m, w.surface): w.surface for m in table.muscles
                for sg in m.segments for w in sg.wraps}
        used |= {on_frame(m, m.control_surface): m.control_surface for m in table.muscles
                 if m.control_surface}
        for name, s in table.surfaces.items():
            for qual in sorted(q for q, n in used.items() if n == name):
                sq = s if qual == name else replace(s, name=qual, bone=qual.split("@")[1])
                c = reg(sq.bone, s.centre)
                ends = tuple(reg(sq.bone, s.centre + s.axes[:, j] * s.radii_m[j])
                             for j in range(3))
                self.surfaces[qual] = (sq, c, ends)
                self.specs[qual] = sq
        # the GH and AC centres orient the cones (arm bones: only when there are cones)
        cones = any(m.kind == "multi_attachment" for m in table.muscles)
        self.gh = reg("humerus", [0.0, 0.0, 0.0]) if cones else None
        self.ac = reg("scapula", [0.0, 0.0, 0.0]) if cones else None
        #: per multi-belly muscle, the point its segments' height axes point away from
        self.inner = {m.name: reg(fr_of(m, m.inner_bone), m.inner_point)
                      for m in table.muscles if m.kind == "multi_belly"}
        self.outward: dict[str, tuple[Id, Id]] = {}
        #: per row, its muscle, its segment (wraps naming the surfaces on its frames) and
        #: its points' banked ids
        self.rows: list[tuple[MuscleSpec, SegmentSpec, list[Id]]] = []
        for m in table.muscles:
            ob = fr_of(m, m.outward_bone)
            if m.kind == "fusiform":
                self.outward[m.name] = (reg(ob, [0.0, 0.0, 0.0]), reg(ob, m.outward_vector))
            for sg in m.segments:
                wraps = tuple(replace(w, surface=on_frame(m, w.surface)) for w in sg.wraps)
                sg_f = sg if wraps == sg.wraps else replace(sg, wraps=wraps)
                self.rows.append((m, sg_f, [reg(fr_of(m, p.bone), p.at) for p in sg.points]))
        self.bank = {b: np.array(v) for b, v in bank.items() if v}
        #: per bone, its points with a fourth coordinate 1 (for the affine map)
        self.homogeneous = {b: np.hstack([v, np.ones((len(v), 1))])
                            for b, v in self.bank.items()}
        offset, start = 0, {}
        for b, v in self.bank.items():
            start[b] = offset
            offset += len(v)
        self.start = start
        #: (muscle, [row indices]) in table order
        self.groups: list[tuple[MuscleSpec, list[int]]] = []
        for i, (m, _, _) in enumerate(self.rows):
            if not self.groups or self.groups[-1][0] is not m:
                self.groups.append((m, []))
            self.groups[-1][1].append(i)
        #: per group, the global bank index of each segment's points, [S, n], and per
        #: point column the bone and its segments' points there (a slice when they run
        #: consecutively), or the (bone, index) of each segment's point when they lie on
        #: different bones
        self.group_index: list[tuple[np.ndarray, list[tuple | list[Id]]]] = []
        for _, segs in self.groups:
            ids = [self.rows[r][2] for r in segs]
            idx = np.array([[self.index(i) for i in row] for row in ids])
            takes: list[tuple | list[Id]] = []
            for col in zip(*ids, strict=True):
                if len({b for b, _ in col}) > 1:
                    takes.append(list(col))
                    continue
                loc = np.array([i for _, i in col])
                run = np.array_equal(loc, np.arange(loc[0], loc[0] + len(loc)))
                takes.append((col[0][0], slice(int(loc[0]), int(loc[0]) + len(loc)) if run
                              else loc))
            self.group_index.append((idx, takes))
        self._model_rest: np.ndarray | None = None
        self._rest: dict[tuple, dict] = {}

    def maps(self, anatomy: Any, side: str) -> _World:
        """The bones' maps to world on ``side`` (:class:`_World`), which places banked
        points on demand, straight into the caller's buffers.

        ``to_world`` is affine (rotation, mirror, uniform scale, translation) once a tapered
        bone's points are shaped (``calibration.mounts[...].shape``), so it is asked
        only for the bone origin and the three unit points; the map is then applied to a
        bone's points with one 2-D product of homogeneous points ``[n, 4]`` and the
        map's rows ``[4, F * 3]``.  The product is an einsum, not ``matmul``: with a
        3-long inner axis BLAS gains nothing, and its threads cost 2-3 times the CPU time
        on a shared machine."""
        cal = getattr(anatomy, "calibration", None)
        per_bone = {}
        for b, pts in self.homogeneous.items():
            o, cols = _affine(anatomy, side, b)     # [F, 3], [3, F, 3]: image of unit j
            bone = FRAME_BONE.get(b, b)              # a second frame takes its bone's shape
            mount = getattr(cal, "mounts", {}).get(("", bone) if bone in MIDLINE_BONES
                                                   else (side, bone))
            if mount is not None and mount.shaped:   # a tapered or spread bone
                pts = np.hstack([mount.shape(pts[:, :3]), pts[:, 3:]])
            f = o.shape[0]
            rows = np.empty((4, f, 3))
            rows[:3] = cols
            rows[3] = o
            per_bone[b] = (pts, rows.reshape(4, f * 3))
        return _World(per_bone, f)

    def index(self, i: Id) -> int:
        """Global index of a banked point."""
        return self.start[i[0]] + i[1]

    def rest_geometry(self, anatomy: Any, side: str, wrap_samples: int) -> dict:
        """:func:`_side_geometry` of a rest pose (a few frames), remembered by the bytes of
        its bone maps: they alone decide the geometry, and the same subject's rest pose
        is asked for with every take.  The result is shared: read it, never write it."""
        maps = [_affine(anatomy, side, b) for b in self.bank]
        if maps[0][0].shape[0] > 4:                   # not a rest pose: no memory
            return _side_geometry(self, anatomy, side, wrap_samples)
        key = (side, wrap_samples, b"".join(np.ascontiguousarray(a, dtype=float).tobytes()
                                            for m in maps for a in m))
        geo = self._rest.get(key)
        if geo is None:
            if len(self._rest) > 16:
                self._rest.clear()
            geo = self._rest[key] = _side_geometry(self, anatomy, side, wrap_samples)
        return geo

    def model_rest_lengths(self) -> np.ndarray:
        """``[R]`` each row's path length on the model at rest (metres): the Holzbaur arm,
        the LaiUhlrich2022 leg (:class:`~.reference.ReferenceBody`)."""
        if self._model_rest is None:
            geo = _side_geometry(self, ReferenceBody(), "right")
            self._model_rest = np.concatenate([g["length"][0] for g in geo["muscles"]])
        return self._model_rest


class _World:
    """Banked points in world metres on one side, computed when asked for: ``point`` gives
    one point ``[F, 3]`` (remembered), ``column_into`` writes one point of every segment of
    a muscle into a row ``[S * F, 3]`` of its path buffer (no array of all the points)."""

    def __init__(self, per_bone: dict[str, tuple[np.ndarray, np.ndarray]], f: int) -> None:
        self.per_bone = per_bone                  # bone -> (points [n, 4], map [4, F * 3])
        self.f = f
        self._memo: dict[Id, np.ndarray] = {}

    def point(self, i: Id) -> np.ndarray:
        """``[F, 3]`` world metres of banked point ``i`` (read it, never write it)."""
        got = self._memo.get(i)
        if got is None:
            pts, rows = self.per_bone[i[0]]
            got = self._memo[i] = np.einsum("j,jn->n", pts[i[1]], rows).reshape(self.f, 3)
        return got

    def column_into(self, take: tuple | list[Id], out: np.ndarray) -> np.ndarray:
        """Write one point of each of S segments (``take``: see
        :attr:`_Compiled.group_index`) into ``out`` [S * F, 3], segment-major; returns it."""
        f = self.f
        if isinstance(take, list):                # the segments' points on several bones
            for s, i in enumerate(take):
                pts, rows = self.per_bone[i[0]]
                np.einsum("j,jn->n", pts[i[1]], rows, out=out[s * f:(s + 1) * f].reshape(-1))
            return out
        pts, rows = self.per_bone[take[0]]
        sel = pts[take[1]]
        np.einsum("pj,jn->pn", sel, rows, out=out.reshape(len(sel), f * 3))
        return out


def _affine(anatomy: Any, side: str, bone: str) -> tuple[np.ndarray, np.ndarray]:
    """Origin ``[F, 3]`` and the images of the three unit vectors ``[3, F, 3]`` of the
    (affine) map from ``bone``'s right-side model frame to world on ``side``.  Uses the
    frames an :class:`~musclemotion.anatomy.AnatomyPoses` carries (``origins``,
    ``rotations``, ``scales``) when present, else four ``to_world`` points."""
    key = ("", bone) if bone in MIDLINE_BONES else (side, bone)
    mirror = side == "left"
    dicts = [getattr(anatomy, a, None) for a in ("origins", "rotations", "scales")]
    if bone in FRAME_BONE and not _has_frame(anatomy, key, dicts):
        return _affine(anatomy, side, FRAME_BONE[bone])   # no second frame: its bone's
    if all(isinstance(d, dict) and key in d for d in dicts):
        o = np.asarray(dicts[0][key], dtype=float)
        r = np.asarray(dicts[1][key], dtype=float) * float(dicts[2][key])
        cols = np.moveaxis(r, 2, 0)                         # [3, F, 3]: columns of s R
        if mirror:                                          # s R diag(1, 1, -1)
            cols = cols * np.array([1.0, 1.0, -1.0])[:, None, None]
        return o, cols
    try:
        if bone in MIDLINE_BONES:   # one thorax/pelvis for both sides: mirror left points
            four = np.asarray(anatomy.to_world("", bone, _BASIS @ MIRROR if mirror
                                               else _BASIS), dtype=float)
        else:
            four = np.asarray(anatomy.to_world(side, bone, _BASIS), dtype=float)  # [F, 4, 3]
    except KeyError:
        raise MusclemotionError(f"the anatomy has no {bone} frame, which the muscle table "
                                f"needs (a skeleton without CMU-style legs has no pelvis "
                                f"or leg frames)") from None
    o = four[:, 0]
    return o, np.moveaxis(four[:, 1:] - o[:, None, :], 1, 0)


def _has_frame(anatomy: Any, key: tuple[str, str], dicts: list) -> bool:
    """Whether ``anatomy`` poses the frame ``key``: in its ``origins``/``rotations``/
    ``scales`` (an AnatomyPoses) or its ``rotation`` mapping (the reference models)."""
    if all(isinstance(d, dict) for d in dicts):
        return all(key in d for d in dicts)
    rot = getattr(anatomy, "rotation", None)
    return isinstance(rot, dict) and key in rot


_CACHE: dict[int, _Compiled] = {}
_DEFAULT: list[MuscleTable] = []


def _default_table() -> MuscleTable:
    if not _DEFAULT:
        _DEFAULT.append(load_muscle_table())
    return _DEFAULT[0]


def _compiled(table: MuscleTable) -> _Compiled:
    c = _CACHE.get(id(table))
    if c is None or c.table is not table:
        if len(_CACHE) > 16:
            _CACHE.clear()
        c = _CACHE[id(table)] = _Compiled(table)
    return c


def _surface_world(comp: _Compiled, name: str, get) -> tuple[np.ndarray, np.ndarray,
                                                              np.ndarray]:
    """World centre [F, 3], unit axes [F, 3, 3] (columns) and semi-axes [F, 3] (metres) of
    a table surface, from its banked centre and axis end points (one axis at a time)."""
    _, c, ends = comp.surfaces[name]
    cw = get(c)
    axes = np.empty((cw.shape[0], 3, 3))
    radii = np.empty((cw.shape[0], 3))
    for j, e in enumerate(ends):
        v = get(e) - cw
        r = radii[:, j]
        dot(v, v, out=r)
        np.sqrt(r, out=r)
        np.divide(v, np.maximum(r, 1e-12)[:, None], out=axes[:, :, j])
    return cw, axes, radii


def _tile(a: np.ndarray, s: int) -> np.ndarray:
    """``[F, ...]`` -> ``[S * F, ...]`` (segment-major: the frames repeated for each segment)."""
    if s == 1:
        return a
    return np.broadcast_to(a[None], (s, *a.shape)).reshape(s * a.shape[0], *a.shape[1:])


def _side_geometry(comp: _Compiled, anatomy: Any, side: str, wrap_samples: int = 6) -> dict:
    """World paths of one side, per muscle.  Batches are point-major over segment-major
    polylines: ``path`` [P, S * F, 3] (each path point of every segment and frame one
    contiguous block, so the wraps write their samples straight into it), ``cum``
    [P, S * F]; ``length`` [F, S], ``first``/``second`` [F, S, 3] (views); plus the GH and
    AC centres and each muscle's outward vector, [F, 3]."""
    world = comp.maps(anatomy, side)
    get = world.point
    muscles = []
    f = world.f
    surf_cache: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def surface(name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if name not in surf_cache:
            surf_cache[name] = _surface_world(comp, name, get)
        return surf_cache[name]

    tiled: dict[tuple, tuple[np.ndarray, ...]] = {}

    def surface_tiled(name: str, s_n: int) -> tuple[np.ndarray | None, ...]:
        if (name, s_n) not in tiled:
            c, ax, radii = surface(name)
            if comp.surfaces[name][0].type == "sphere":   # only the centre and mean radius
                tiled[(name, s_n)] = (_tile(c, s_n), None,
                                      _tile(radii.mean(axis=1, keepdims=True), s_n))
            else:
                tiled[(name, s_n)] = tuple(_tile(a, s_n) for a in (c, ax, radii))
        return tiled[(name, s_n)]

    # legs between the same two banked points over the same surface (the three triceps
    # heads share their distal leg over the elbow) are wrapped once
    legs: dict[tuple, np.ndarray | None] = {}
    for (m, segs), (idx, takes) in zip(comp.groups, comp.group_index, strict=True):
        s_n = len(segs)
        sg0 = comp.rows[segs[0]][1]
        cones = m.kind == "multi_attachment" and m.control_points > 0
        seg_specs = [comp.rows[r][1] for r in segs]
        # chains[leg][k]: the k-th wrap of this leg, one Wrap per segment
        chains = [[tuple(sg.wraps[i] for sg in seg_specs)
                   for i, wr in enumerate(sg0.wraps) if wr.leg == leg]
                  for leg in range(len(takes) - 1)]
        p_max = (m.control_points + 2 if cones else
                 len(takes) + sum(_leg_points(comp, ch[0], wrap_samples)
                                  for chain in chains for ch in chain))
        # at most p_max points; a leg that wraps in no frame adds none, and the leading
        # rows of a point-major buffer are a contiguous view.  The table points are placed
        # straight into their rows (each row: point j of every segment, segment-major).
        path = np.empty((p_max, s_n * f, 3))
        world.column_into(takes[0], path[0])
        j = 1
        if cones:
            c, ax, radii = surface(m.control_surface)       # [F, ...], shared by segments
            n_c = m.control_points
            world.column_into(takes[-1], path[1 + n_c])
            multi_attachment.control_points(
                path[0].reshape(s_n, f, 3), path[1 + n_c].reshape(s_n, f, 3), n_c, c, ax,
                radii, m.control_push, out=path[1:1 + n_c].reshape(n_c, s_n, f, 3))
            j = n_c + 2
        else:
            for leg, chain in enumerate(chains):
                # the leg's end goes where it lands if every wrap of the leg has points
                n_w = sum(_leg_points(comp, ch[0], wrap_samples) for ch in chain)
                q_row = j + n_w
                q = world.column_into(takes[leg + 1], path[q_row])
                if len(chain) == 1 and len(set(chain[0])) == 1:
                    wr = chain[0][0]
                    leg_key = (wr, tuple(idx[:, leg]), tuple(idx[:, leg + 1]))
                    if leg_key not in legs:
                        # legs that wrap in no frame of this take get no points between
                        legs[leg_key] = _wrap_leg(comp, wr, surface_tiled(wr.surface, s_n),
                                                  path[j - 1], q, wrap_samples, lazy=True,
                                                  out=path[j:q_row])
                    elif legs[leg_key] is not None:
                        path[j:q_row] = legs[leg_key]
                    if legs[leg_key] is None:               # no points: the end moves up
                        path[j] = q
                        q_row = j
                elif chain:
                    _wrap_chain(comp, chain, surface, surface_tiled, path[j - 1], q, f,
                                wrap_samples, path, j)
                j = q_row + 1
        path = path[:j]
        cum = path_lengths(path)
        muscles.append({"muscle": m, "rows": segs, "path": path, "cum": cum,
                        "length": cum[-1].reshape(s_n, f).T,
                        "first": path[0].reshape(s_n, f, 3).transpose(1, 0, 2),
                        "second": path[-1].reshape(s_n, f, 3).transpose(1, 0, 2)})
    outward = {name: get(b) - get(a) for name, (a, b) in comp.outward.items()}
    # per multi-belly muscle, its inner bone's unit vectors' images [3, F, 3] (the linear
    # rows of the bone's map), which carry its segments' height axes
    carrier = {name: world.per_bone[i[0]][1].reshape(4, f, 3)[:3]
               for name, i in comp.inner.items()}
    return {"muscles": muscles, "gh": None if comp.gh is None else get(comp.gh),
            "ac": None if comp.ac is None else get(comp.ac), "outward": outward,
            "carrier": carrier,
            "inner": {name: get(i) for name, i in comp.inner.items()}}


#: passes over a leg wrapped by several surfaces (the gastrocnemii: 1 pass leaves 0.008 mm,
#: 2 passes 0.0003 mm from the converged length over knee and ankle sweeps)
_CHAIN_ITERATIONS = 1
_POSED: dict[tuple[int, frozenset[str]], tuple[MuscleTable, MuscleTable]] = {}


def posed_bones(anatomy: Any) -> frozenset[str] | None:
    """The bones an anatomy poses: its ``bones`` attribute when it has one, else the bones
    named in the keys of its ``origins`` (:class:`~musclemotion.anatomy.AnatomyPoses`) or
    ``rotation`` (the reference models) mapping; ``None`` = unknown (assume all)."""
    given = getattr(anatomy, "bones", None)
    if given is not None and not callable(given):
        return frozenset(given)
    for attr in ("origins", "rotation"):
        d = getattr(anatomy, attr, None)
        if isinstance(d, dict):
            return frozenset(k[1] if isinstance(k, tuple) else k for k in d)
    return None


def _posed_part(table: MuscleTable, *anatomies: Any) -> MuscleTable:
    """``table`` restricted to the muscles every one of ``anatomies`` can pose (the same
    table object when that is all of them; restricted tables are remembered)."""
    have = None
    for a in anatomies:
        b = posed_bones(a)
        if b is not None:
            have = b if have is None else have & b
    if have is None:
        return table
    key = (id(table), have)
    hit = _POSED.get(key)
    if hit is None or hit[0] is not table:
        keep = tuple(n for n in table.names if table.bones_of(n) <= have)
        if not keep:
            raise MusclemotionError("the anatomy poses none of the bones the muscle table "
                                    f"needs (it has {', '.join(sorted(have)) or 'none'})")
        if len(_POSED) > 16:
            _POSED.clear()
        part = table if len(keep) == len(table.names) else table.only(keep)
        hit = _POSED[key] = (table, part)
    return hit[1]


def _leg_points(comp: _Compiled, wr: Wrap, wrap_samples: int) -> int:
    """How many points :func:`_wrap_leg` puts between the ends of a leg over ``wr``."""
    kind = comp.specs[wr.surface].type
    return wrap_samples if kind == "cylinder" else max(wrap_samples - 2, 3) \
        if kind == "sphere" else 1


def _wrap_leg(comp: _Compiled, wr: Wrap, surf: tuple[np.ndarray | None, ...], p: np.ndarray,
              q: np.ndarray, wrap_samples: int, *, lazy: bool, out: np.ndarray
              ) -> np.ndarray | None:
    """The points between ``p`` and ``q`` [N, 3] of one leg over the surface of ``wr``
    (``surf`` = its world centre [N, 3], unit axes [N, 3, 3] and radii [N, 3]), written
    sample-major into ``out`` [n, N, 3] (n = :func:`_leg_points`) and returned; ``None``
    (``out`` untouched) when ``lazy`` and the leg wraps in no frame."""
    s = comp.specs[wr.surface]
    c, ax, radii = surf
    if s.type == "cylinder":
        return wrap_cylinder(p, q, c, ax[..., 0], ax[..., 1], ax[..., 2],
                             0.5 * (radii[:, 0] + radii[:, 1]), wr.direction, wrap_samples,
                             lazy=lazy, quadrant=wr.quadrant,
                             length_m=s.length_m * float(np.mean(radii[:, 0]))
                             / max(float(s.radii_m[0]), 1e-12), out=out)
    if s.type == "sphere":          # needs only the centre and mean radius (ax may be None)
        return wrap_sphere(p, q, c, radii.mean(axis=1), max(wrap_samples - 2, 3), lazy=lazy,
                           out=out)
    # an ellipsoid on a leg: push the leg's midpoint out of it
    return multi_attachment.control_points(p, q, 1, c, ax, radii, out=out)


def _wrap_chain(comp: _Compiled, chain: list[tuple[Wrap, ...]], surface, surface_tiled,
                p: np.ndarray, q: np.ndarray, f: int, wrap_samples: int, path: np.ndarray,
                j: int) -> int:
    """A leg from ``p`` to ``q`` [S * F, 3] (segment-major) over several surfaces in turn,
    or over surfaces that differ between the segments: ``chain[k]`` = the k-th wrap, one
    per segment.  Each wrap runs between the end of the previous one and the start of the
    next (ends of the leg at either end), repeated a fixed number of times (as OpenSim
    re-wraps each object on the path the others left); every piece has the same points in
    every frame (straight samples where it does not wrap).  ``surface(name)``: a surface's
    world centre, axes and radii [F, ...]; ``surface_tiled(name, S)``: the same tiled
    segment-major [S * F, ...] (both remembered per side).  The pieces are written into
    the point-major ``path`` [P, S * F, 3] from row ``j`` on; returns the row after them."""
    s_n = len(chain[0])
    arcs: list[np.ndarray] = []
    for wraps in chain:                                 # each piece's rows of the buffer
        n_w = _leg_points(comp, wraps[0], wrap_samples)
        arcs.append(path[j:j + n_w])
        j += n_w

    def one(k: int, start: np.ndarray, end: np.ndarray) -> None:
        wraps, out = chain[k], arcs[k]
        if len(set(wraps)) == 1:
            _wrap_leg(comp, wraps[0], surface_tiled(wraps[0].surface, s_n), start, end,
                      wrap_samples, lazy=False, out=out)
            return
        for i, wr in enumerate(wraps):                   # segments over different surfaces
            _wrap_leg(comp, wr, surface(wr.surface), start[i * f:(i + 1) * f],
                      end[i * f:(i + 1) * f], wrap_samples, lazy=False,
                      out=out[:, i * f:(i + 1) * f])

    # each surface but the first alone on the straight leg (the first pass starts with the
    # first between the leg's start and the second), then each between its neighbours;
    # a piece is written over in place (its neighbours' rows are the only ones read)
    for k in range(1, len(chain)):
        one(k, p, q)
    for _ in range(_CHAIN_ITERATIONS if len(chain) > 1 else 1):
        for k in range(len(chain)):
            one(k, p if k == 0 else arcs[k - 1][-1], q if k + 1 == len(chain) else arcs[k + 1][0])
    return j


def compute_muscle_states(anatomy: Any, rest_anatomy: Any, table: MuscleTable | None = None,
                          *, activation: Mapping[str, float | np.ndarray] | None = None,
                          sides: tuple[str, ...] = SIDES, fps: float | None = None,
                          times_s: np.ndarray | None = None,
                          frame_numbers: np.ndarray | None = None,
                          wrap_samples: int = 6,
                          feet: Mapping[str, np.ndarray] | None = None) -> MuscleStates:
    """Muscle states of both sides over all frames of ``anatomy``.

    Args:
        anatomy: posed anatomical frames, F frames (see the module docstring).
        rest_anatomy: the same subject in the anatomical rest pose (arms hanging, elbows
            straight, palms forward), one frame: defines rest lengths, strain and sizes.
        table: the muscle table (default: the package's).
        activation: overrides, muscle name (both sides) or ``"side:muscle"`` -> a value in
            [0, 1] or an ``[F]`` array; other muscles follow
            :func:`~musclemotion.muscles.activation.estimate_activation` (per row).
        sides: which sides, default both.
        fps, times_s, frame_numbers: timing, when ``anatomy`` does not carry it
            (default 120 fps, frames numbered from 1); the activation rule uses
            ``times_s`` when given (frames need not be evenly spaced at ``fps``).
        wrap_samples: points per wrapped leg.
        feet: per side, world points of the foot ``[F, P, 3]`` (metres, e.g.
            :func:`~musclemotion.muscles.gait.feet_from_poses`); default: the origins of
            the anatomy's ``talus``, ``calcaneus`` and ``toes`` frames when it has them.
            Muscles with gait windows then also work in their parts of the gait cycle
            (:func:`~musclemotion.muscles.activation.locomotion_activation`).
    Returns:
        :class:`MuscleStates`, rows ordered side, then table muscle, then segment; only
        the muscles whose bones both anatomies pose (an anatomy of the arms alone gives the
        arm muscles; see :func:`posed_bones`).
    """
    table = _posed_part(table if table is not None else _default_table(), anatomy,
                        rest_anatomy)
    comp = _compiled(table)
    model_rest = comp.model_rest_lengths()
    fps = float(fps if fps is not None else getattr(anatomy, "fps", 120.0))
    n_rows = len(comp.rows)
    keys: list[Key] = [(side, m.name, sg.index) for side in sides for m, sg, _ in comp.rows]
    kinds = [m.kind for _ in sides for m, _, _ in comp.rows]
    regions = tuple(m.region for _ in sides for m, _, _ in comp.rows)
    per_side = {side: (_side_geometry(comp, anatomy, side, wrap_samples),
                       comp.rest_geometry(rest_anatomy, side, wrap_samples))
                for side in sides}
    f = per_side[sides[0]][0]["muscles"][0]["length"].shape[0]
    k_all = len(keys)
    length = np.empty((f, k_all))
    chord = np.empty((f, k_all))       # origin to insertion, straight (metres)
    rest_len = np.empty(k_all)
    for si, side in enumerate(sides):
        geo, rest = per_side[side]
        for g, r in zip(geo["muscles"], rest["muscles"], strict=True):
            cols = [si * n_rows + i for i in g["rows"]]
            length[:, cols] = g["length"]
            chord[:, cols] = np.linalg.norm(g["second"] - g["first"], axis=-1)
            rest_len[cols] = r["length"][0]
    strain = length / rest_len[None, :] - 1.0
    if times_s is None:
        times_s = getattr(anatomy, "times_s", None)
    if times_s is not None and len(times_s) != f:
        raise MusclemotionError(f"times_s has {len(times_s)} values for {f} frames")
    act = estimate_activation(strain, fps, times_s=times_s)
    act = apply_overrides(locomotion_activation(act, tuple(keys), anatomy, feet, fps, times_s),
                          tuple(keys), activation)

    out, tendon, belly_rest = _shapes(table, comp, sides, length, rest_len, act,
                                      np.tile(model_rest, len(sides)), chord)
    centre = np.empty((f, k_all, 3))
    rotation = np.empty((f, k_all, 3, 3))
    tendons: dict[Key, Any] = {}
    paths: dict[Key, np.ndarray] = {}
    for si, side in enumerate(sides):
        geo, rest = per_side[side]
        for g, r in zip(geo["muscles"], rest["muscles"], strict=True):
            c0 = si * n_rows + g["rows"][0]
            _muscle(g, r, geo, rest, slice(c0, c0 + len(g["rows"])), length, out, tendon,
                    belly_rest, centre, rotation, tendons, paths, keys)

    times = np.asarray(times_s, dtype=float) if times_s is not None else np.arange(f) / fps
    if frame_numbers is None:
        frame_numbers = getattr(anatomy, "frame_numbers", None)
    frames = (np.asarray(frame_numbers) if frame_numbers is not None
              else np.arange(1, f + 1, dtype=np.int64))
    return MuscleStates(keys=tuple(keys), kinds=tuple(kinds), times_s=times,
                        frame_numbers=frames, length_m=length, strain=strain,
                        activation=act, centre=centre, rotation=rotation,
                        rest_length_m=rest_len, tendons=LazyTendons(tendons), paths=paths,
                        regions=regions, **out)


def _shapes(table: MuscleTable, comp: _Compiled, sides: tuple[str, ...], length: np.ndarray,
            rest_len: np.ndarray, act: np.ndarray, model_rest: np.ndarray,
            chord: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """The ``[F, K]`` size columns of every row at once (each a few whole-array operations,
    not one per muscle): ``belly_length_m``, ``tendon_length_m``, ``radius_a_m``,
    ``radius_b_m``, ``half_length_m``, ``volume_m3`` (metres, cubic metres); plus each
    row's rest tendon length and rest belly length ``[K]`` (metres).

    ``model_rest`` [K]: each row's path length on the model at rest; the row's size
    factor is ``rest_len / model_rest`` (see the module docstring).  ``chord`` [F, K]:
    each row's straight distance from its origin to its insertion (metres), a cone's
    drawn length."""
    rows = [(m, sg) for _ in sides for m, sg, _ in comp.rows]
    cone = np.flatnonzero([m.kind == "multi_attachment" for m, _ in rows])
    scale = rest_len / model_rest                                             # [K]
    vol = np.array([sg.volume_m3 for _, sg in rows]) * scale ** 3            # [K]
    tendon = np.array([sg.tendon_fraction for _, sg in rows]) * rest_len     # [K]
    tendon[cone] = 0.0
    belly_rest = rest_len - tendon
    # ellipsoid bellies (fusiform muscles, deltoid segments) on every column; the cone
    # columns are overwritten below
    belly = np.maximum(length - tendon[None, :], table.min_belly_fraction * belly_rest[None, :])
    t_len = length - belly
    ratio = fusiform.bulge_ratio(np.array([m.height_to_width for m, _ in rows]), act,
                                 table.activation_bulge)
    a, b, c = fusiform.semi_axes(vol[None, :], ratio, belly)
    volume = 4.0 / 3.0 * np.pi * a * b * c
    if len(cone):
        # a cone is drawn straight from its origin to its insertion, so its length is the
        # chord, not the path round the chest (drawn with the path's length, the serratus
        # anterior's tips overshot their insertions by 53-71 mm, behind the back on CMU
        # 61); its radius keeps the volume, up to half its length
        # (:data:`~.multi_attachment.MAX_RADIUS_PER_LENGTH`)
        ell = length[:, cone]
        chord = np.maximum(chord[:, cone], 1e-6)
        rad = multi_attachment.cone_radius(vol[None, cone], chord)
        belly[:, cone] = ell
        t_len[:, cone] = 0.0
        a[:, cone] = rad
        b[:, cone] = rad
        c[:, cone] = 0.5 * chord
        volume[:, cone] = np.pi * rad ** 2 * chord / 3.0
    out = {"belly_length_m": belly, "tendon_length_m": t_len, "radius_a_m": a,
           "radius_b_m": b, "half_length_m": c, "volume_m3": volume}
    return out, tendon, belly_rest


def _muscle(g: dict, r: dict, geo: dict, rest: dict, cols: slice, length: np.ndarray,
            out: dict[str, np.ndarray], tendon_rest: np.ndarray, belly_rest: np.ndarray,
            centre: np.ndarray, rotation: np.ndarray, tendons: dict, paths: dict,
            keys: list[Key]) -> None:
    """Fill the centre and rotation columns ``cols`` (its S segments) of one muscle on one
    side, and its paths and (lazy) tendon polylines."""
    m: MuscleSpec = g["muscle"]
    f, s_n = g["length"].shape
    ks = range(cols.start, cols.stop)
    for j, k in enumerate(ks):              # [F, P, 3] views of the point-major buffer
        paths[keys[k]] = g["path"][:, j * f:(j + 1) * f].transpose(1, 0, 2)
    if m.kind == "multi_attachment":
        centre[:, cols] = g["first"]
        multi_attachment.cone_frames(g["first"], g["second"], geo["gh"], geo["ac"],
                                     out=rotation[:, cols])
        none = {keys[k]: () for k in ks}
        for k in ks:
            tendons[keys[k]] = lambda none=none: none
        return
    ell = length[:, cols]                                             # [F, S]
    belly = out["belly_length_m"][:, cols]
    t_len = out["tendon_length_m"][:, cols]
    prox = m.proximal_tendon_share * t_len
    dist = t_len - prox
    path, cum = g["path"], g["cum"]              # [P, S * F, 3], [P, S * F]: point-major
    marks = np.empty((3, s_n, f))
    marks[0] = prox.T
    marks[1] = (prox + 0.5 * belly).T
    marks[2] = (ell - dist).T
    e0, mid, e1 = points_along(path, cum, marks.reshape(3, s_n * f))  # [S * F, 3] each
    if m.kind == "multi_belly":
        tp_rest = m.proximal_tendon_share * tendon_rest[cols]
        fr = r["length"].shape[0]                # frame 0 of each segment at rest
        rest_mid = points_along(r["path"][:, ::fr], r["cum"][:, ::fr],
                                (tp_rest + 0.5 * belly_rest[cols])[None, :])[0]     # [S, 3]
        sign = multi_belly.outward_signs(r["first"], r["second"], rest_mid[None],
                                         rest["inner"][m.name])
        multi_belly.segment_frames(g["first"], g["second"], r["first"][0], r["second"][0],
                                   sign, geo["carrier"][m.name],
                                   rest["carrier"][m.name][:, 0], out=rotation[:, cols])
    else:
        z_dir = (e1 - e0).reshape(s_n, f, 3).transpose(1, 0, 2)
        outward = np.broadcast_to(geo["outward"][m.name][:, None, :], (f, s_n, 3))
        fusiform.belly_frame(z_dir, outward, out=rotation[:, cols])
    centre[:, cols] = mid.reshape(s_n, f, 3).transpose(1, 0, 2)
    if m.belly_offset:      # the belly (and its tendons' belly ends) off the path
        shift = (m.belly_offset * out["radius_a_m"][:, cols, None]) * rotation[:, cols, :, 1]
        centre[:, cols] += shift
        shift = shift.transpose(1, 0, 2).reshape(s_n * f, 3)
        e0, e1 = e0 + shift, e1 + shift
    row_keys = [keys[k] for k in ks]

    prox_flat, split_flat = prox.T.reshape(-1), (ell - dist).T.reshape(-1)

    def make() -> dict[Key, tuple[np.ndarray, ...]]:
        prox_t = _tendon_part(path, cum, prox_flat, e0, proximal=True).reshape(s_n, f, -1, 3)
        dist_t = _tendon_part(path, cum, split_flat, e1, proximal=False).reshape(s_n, f, -1, 3)
        return {key: (prox_t[j], dist_t[j]) for j, key in enumerate(row_keys)}

    for key in row_keys:
        tendons[key] = make


def _tendon_part(path: np.ndarray, cum: np.ndarray, split: np.ndarray, split_point: np.ndarray,
                 *, proximal: bool) -> np.ndarray:
    """The path (point-major, ``path`` [P, N, 3], ``cum`` [P, N]) from its start to arc
    length ``split`` [N] (proximal) or from ``split`` to its end (distal), ``[N, n, 3]``:
    path vertices on the tendon's side of the split, the others collapsed onto the split
    point [N, 3]; vertices never on that side are dropped."""
    inside = cum < split[None, :] if proximal else cum > split[None, :]
    keep = np.flatnonzero(inside.any(axis=1))
    if len(keep) and keep[-1] - keep[0] + 1 == len(keep):    # a run of vertices: a view
        keep = slice(int(keep[0]), int(keep[-1]) + 1)
    pts = np.empty((path.shape[1], len(range(path.shape[0])[keep]) + 1, 3))
    body = pts[:, :-1] if proximal else pts[:, 1:]
    body[...] = path[keep].transpose(1, 0, 2)
    outside = inside[keep].T                          # a view or a copy: inside unused after
    np.logical_not(outside, out=outside)
    np.copyto(body, split_point[:, None, :], where=outside[:, :, None])
    if proximal:
        pts[:, -1] = split_point
    else:
        pts[:, 0] = split_point
    return pts
