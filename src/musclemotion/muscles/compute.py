"""Muscle states from anatomical bone frames: paths, lengths, shapes, activation, every
frame at once (loops run over muscles and segments only).

The anatomy object (``musclemotion.anatomy.AnatomyPoses``, or
:class:`~musclemotion.muscles.reference.ReferenceArm`) must offer
``to_world(side, bone, points[P, 3]) -> [F, P, 3]`` (world metres of points given in the
right-side Holzbaur frame of ``bone``, mirrored for the left side) and ``n_frames``; its
``times_s``, ``frame_numbers`` and ``fps`` are used when present.

Per row (side, muscle, segment):

1. path = origin, via points and wrap arcs, insertion (cones: origin, control points on
   the chest, insertion); ``length_m`` = its polyline length; rest length from the
   anatomical rest pose; ``strain = length / rest - 1``.
2. size: ``s = rest length / the same path's length on the Holzbaur model at rest``;
   volume ``v = table volume * s^3``; tendon length = ``tendon_fraction * rest length``.
3. belly length = length - tendon length (at least ``min_belly_fraction`` of its rest
   value); fusiform / deltoid: ellipsoid semi-axes from :mod:`.fusiform` with the
   activation bulge; cones: :mod:`.multi_attachment`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from . import fusiform, multi_attachment, multi_belly
from .activation import apply_overrides, estimate_activation
from .reference import ReferenceArm
from .states import Key, MuscleStates
from .table import BONES, MuscleSpec, MuscleTable, SegmentSpec, load_muscle_table
from .wrapping import cumulative_length, points_at, wrap_cylinder, wrap_sphere

SIDES = ("right", "left")
Id = tuple[str, int]


class _Compiled:
    """The table's points gathered per bone, so each (side, bone) needs one to_world call."""

    def __init__(self, table: MuscleTable) -> None:
        bank: dict[str, list[np.ndarray]] = {b: [] for b in BONES}

        def reg(bone: str, p: np.ndarray | list[float]) -> Id:
            bank[bone].append(np.asarray(p, dtype=float))
            return bone, len(bank[bone]) - 1

        self.table = table
        self.surfaces = {}
        for name, s in table.surfaces.items():
            c = reg(s.bone, s.centre)
            ends = tuple(reg(s.bone, s.centre + s.axes[:, j] * s.radii_m[j]) for j in range(3))
            self.surfaces[name] = (s, c, ends)
        self.gh = reg("humerus", [0.0, 0.0, 0.0])
        self.ac = reg("scapula", [0.0, 0.0, 0.0])
        self.outward: dict[str, tuple[Id, Id]] = {}
        self.rows: list[tuple[MuscleSpec, SegmentSpec, list[Id]]] = []
        for m in table.muscles:
            self.outward[m.name] = (reg(m.outward_bone, [0.0, 0.0, 0.0]),
                                    reg(m.outward_bone, m.outward_vector))
            for sg in m.segments:
                self.rows.append((m, sg, [reg(p.bone, p.at) for p in sg.points]))
        self.bank = {b: np.array(v) for b, v in bank.items() if v}
        self._model_rest: np.ndarray | None = None

    def world(self, anatomy: Any, side: str) -> dict[str, np.ndarray]:
        return {b: np.asarray(anatomy.to_world(side, b, pts), dtype=float)
                for b, pts in self.bank.items()}

    def model_rest_lengths(self) -> np.ndarray:
        """``[R]`` each row's path length on the Holzbaur model at rest (metres)."""
        if self._model_rest is None:
            geo = _side_geometry(self, ReferenceArm(), "right")
            self._model_rest = np.array([g["length"][0] for g in geo["rows"]])
        return self._model_rest


_CACHE: dict[int, _Compiled] = {}


def _compiled(table: MuscleTable) -> _Compiled:
    c = _CACHE.get(id(table))
    if c is None or c.table is not table:
        c = _CACHE[id(table)] = _Compiled(table)
    return c


def _surface_world(comp: _Compiled, name: str, get) -> tuple[np.ndarray, np.ndarray,
                                                              np.ndarray]:
    _, c, ends = comp.surfaces[name]
    cw = get(c)
    vecs = np.stack([get(e) - cw for e in ends], axis=-1)      # [F, 3, 3] columns
    radii = np.linalg.norm(vecs, axis=1)                         # [F, 3]
    return cw, vecs / np.maximum(radii[:, None, :], 1e-12), radii


def _side_geometry(comp: _Compiled, anatomy: Any, side: str, wrap_samples: int = 9) -> dict:
    """World paths of every row of one side (``rows``: list of dicts), plus joints."""
    w = comp.world(anatomy, side)

    def get(i: Id) -> np.ndarray:
        return w[i[0]][:, i[1]]

    rows = []
    for m, sg, ids in comp.rows:
        pts = [get(i) for i in ids]
        pieces: list[np.ndarray] = [pts[0][:, None]]
        wraps = {wr.leg: wr for wr in sg.wraps}
        if m.kind == "multi_attachment" and m.control_points > 0:
            c, ax, radii = _surface_world(comp, m.control_surface, get)
            pieces.append(multi_attachment.control_points(pts[0], pts[-1], m.control_points,
                                                          c, ax, radii))
            pieces.append(pts[-1][:, None])
        else:
            for leg in range(len(pts) - 1):
                wr = wraps.get(leg)
                if wr is not None:
                    surf = comp.surfaces[wr.surface][0]
                    c, ax, radii = _surface_world(comp, wr.surface, get)
                    if surf.type == "cylinder":
                        pieces.append(wrap_cylinder(pts[leg], pts[leg + 1], c, ax[..., 0],
                                                    ax[..., 1], ax[..., 2],
                                                    0.5 * (radii[:, 0] + radii[:, 1]),
                                                    wr.direction, wrap_samples))
                    elif surf.type == "sphere":
                        pieces.append(wrap_sphere(pts[leg], pts[leg + 1], c, radii.mean(axis=1),
                                                  wrap_samples))
                    else:  # an ellipsoid used on a leg: push the leg's midpoint out of it
                        mid = multi_attachment.control_points(pts[leg], pts[leg + 1], 1, c, ax,
                                                              radii)
                        pieces.append(mid)
                pieces.append(pts[leg + 1][:, None])
        path = np.concatenate(pieces, axis=1)
        cum = cumulative_length(path)
        rows.append({"muscle": m, "segment": sg, "path": path, "cum": cum,
                     "length": cum[:, -1], "first": pts[0], "second": pts[-1]})
    outward = {name: get(b) - get(a) for name, (a, b) in comp.outward.items()}
    return {"rows": rows, "gh": get(comp.gh), "ac": get(comp.ac), "outward": outward}


def compute_muscle_states(anatomy: Any, rest_anatomy: Any, table: MuscleTable | None = None,
                          *, activation: Mapping[str, float | np.ndarray] | None = None,
                          sides: tuple[str, ...] = SIDES, fps: float | None = None,
                          times_s: np.ndarray | None = None,
                          frame_numbers: np.ndarray | None = None,
                          wrap_samples: int = 9) -> MuscleStates:
    """Muscle states of both arms over all frames of ``anatomy``.

    Args:
        anatomy: posed anatomical frames, F frames (see the module docstring).
        rest_anatomy: the same subject in the anatomical rest pose (arms hanging, elbows
            straight, palms forward), one frame: defines rest lengths, strain and sizes.
        table: the muscle table (default: the package's).
        activation: overrides, muscle name (both sides) or ``"side:muscle"`` -> a value in
            [0, 1] or an ``[F]`` array; other muscles follow
            :func:`~musclemotion.muscles.activation.estimate_activation`.
        sides: which arms, default both.
        fps, times_s, frame_numbers: timing, when ``anatomy`` does not carry it
            (default 120 fps, frames numbered from 1).
        wrap_samples: points per wrapped leg.
    Returns:
        :class:`MuscleStates`, rows ordered side, then table muscle, then segment.
    """
    table = table if table is not None else load_muscle_table()
    comp = _compiled(table)
    model_rest = comp.model_rest_lengths()
    fps = float(fps if fps is not None else getattr(anatomy, "fps", 120.0))
    keys: list[Key] = []
    kinds: list[str] = []
    per_side = {}
    for side in sides:
        geo = _side_geometry(comp, anatomy, side, wrap_samples)
        rest = _side_geometry(comp, rest_anatomy, side, wrap_samples)
        per_side[side] = (geo, rest)
        for g in geo["rows"]:
            keys.append((side, g["muscle"].name, g["segment"].index))
            kinds.append(g["muscle"].kind)
    f = per_side[sides[0]][0]["rows"][0]["length"].shape[0]
    k_all = len(keys)
    length = np.empty((f, k_all))
    rest_len = np.empty(k_all)
    k = 0
    for side in sides:
        geo, rest = per_side[side]
        for g, r in zip(geo["rows"], rest["rows"], strict=True):
            length[:, k] = g["length"]
            rest_len[k] = r["length"][0]
            k += 1
    strain = length / rest_len[None, :] - 1.0
    act = apply_overrides(estimate_activation(strain, fps), tuple(keys), activation)

    out = {name: np.empty((f, k_all)) for name in
           ("belly_length_m", "tendon_length_m", "radius_a_m", "radius_b_m",
            "half_length_m", "volume_m3")}
    centre = np.empty((f, k_all, 3))
    rotation = np.empty((f, k_all, 3, 3))
    tendons: dict[Key, tuple[np.ndarray, ...]] = {}
    paths: dict[Key, np.ndarray] = {}
    n_rows = len(comp.rows)
    for si, side in enumerate(sides):
        geo, rest = per_side[side]
        base = si * n_rows
        # group rows by muscle (deltoid frames need all its segments together)
        start = 0
        while start < n_rows:
            m = geo["rows"][start]["muscle"]
            stop = start
            while stop < n_rows and geo["rows"][stop]["muscle"] is m:
                stop += 1
            _muscle_rows(table, m, geo, rest, range(start, stop), base, model_rest, length,
                         rest_len, act, out, centre, rotation, tendons, paths, keys)
            start = stop

    if times_s is None:
        times_s = getattr(anatomy, "times_s", None)
    times = np.asarray(times_s, dtype=float) if times_s is not None else np.arange(f) / fps
    if frame_numbers is None:
        frame_numbers = getattr(anatomy, "frame_numbers", None)
    frames = (np.asarray(frame_numbers) if frame_numbers is not None
              else np.arange(1, f + 1, dtype=np.int64))
    return MuscleStates(keys=tuple(keys), kinds=tuple(kinds), times_s=times,
                        frame_numbers=frames, length_m=length, strain=strain,
                        activation=act, centre=centre, rotation=rotation,
                        rest_length_m=rest_len, tendons=tendons, paths=paths, **out)


def _muscle_rows(table: MuscleTable, m: MuscleSpec, geo: dict, rest: dict, rows: range,
                 base: int, model_rest: np.ndarray, length: np.ndarray, rest_len: np.ndarray,
                 act: np.ndarray, out: dict[str, np.ndarray], centre: np.ndarray,
                 rotation: np.ndarray, tendons: dict, paths: dict, keys: list[Key]) -> None:
    """Fill the output arrays for the rows of one muscle on one side."""
    cols = [base + i for i in rows]
    f = length.shape[0]
    if m.kind == "multi_attachment":
        first = np.stack([geo["rows"][i]["first"] for i in rows], axis=1)
        second = np.stack([geo["rows"][i]["second"] for i in rows], axis=1)
        rot = multi_attachment.cone_frames(first, second, geo["gh"], geo["ac"])
        for j, (i, k) in enumerate(zip(rows, cols, strict=True)):
            s = rest_len[k] / model_rest[i]
            vol = geo["rows"][i]["segment"].volume_m3 * s ** 3
            ell = length[:, k]
            r = multi_attachment.cone_radius(vol, ell)
            out["belly_length_m"][:, k] = ell
            out["tendon_length_m"][:, k] = 0.0
            out["radius_a_m"][:, k] = r
            out["radius_b_m"][:, k] = r
            out["half_length_m"][:, k] = 0.5 * ell
            out["volume_m3"][:, k] = np.pi * r ** 2 * ell / 3.0
            centre[:, k] = first[:, j]
            rotation[:, k] = rot[:, j]
            tendons[keys[k]] = ()
            paths[keys[k]] = geo["rows"][i]["path"]
        return
    belly_centres = []
    rest_centres = []
    z_dirs = []
    for i, k in zip(rows, cols, strict=True):
        g, gr = geo["rows"][i], rest["rows"][i]
        sg = g["segment"]
        s = rest_len[k] / model_rest[i]
        vol = sg.volume_m3 * s ** 3
        tendon = sg.tendon_fraction * rest_len[k]
        belly_rest = rest_len[k] - tendon
        ell = length[:, k]
        belly = np.maximum(ell - tendon, table.min_belly_fraction * belly_rest)
        t_len = ell - belly
        prox = m.proximal_tendon_share * t_len
        dist = t_len - prox
        ratio = fusiform.bulge_ratio(m.height_to_width, act[:, k], table.activation_bulge)
        a, b, c = fusiform.semi_axes(vol, ratio, belly)
        out["belly_length_m"][:, k] = belly
        out["tendon_length_m"][:, k] = t_len
        out["radius_a_m"][:, k] = a
        out["radius_b_m"][:, k] = b
        out["half_length_m"][:, k] = c
        out["volume_m3"][:, k] = 4.0 / 3.0 * np.pi * a * b * c
        path, cum = g["path"], g["cum"]
        marks = np.stack([prox, prox + 0.5 * belly, ell - dist], axis=1)
        e0, mid, e1 = np.moveaxis(points_at(path, cum, marks), 1, 0)
        centre[:, k] = mid
        belly_centres.append(mid)
        z_dirs.append(e1 - e0)
        tp_rest = m.proximal_tendon_share * tendon
        rest_mid = points_at(gr["path"], gr["cum"],
                             np.array([[tp_rest + 0.5 * belly_rest]]))[:, 0]
        rest_centres.append(rest_mid)
        tendons[keys[k]] = (_tendon_part(path, cum, prox, e0, proximal=True),
                            _tendon_part(path, cum, ell - dist, e1, proximal=False))
        paths[keys[k]] = path
    if m.kind == "multi_belly":
        first = np.stack([geo["rows"][i]["first"] for i in rows], axis=1)
        second = np.stack([geo["rows"][i]["second"] for i in rows], axis=1)
        rfirst = np.stack([rest["rows"][i]["first"] for i in rows], axis=1)
        rsecond = np.stack([rest["rows"][i]["second"] for i in rows], axis=1)
        sign = multi_belly.outward_signs(rfirst, rsecond, np.stack(rest_centres, axis=1),
                                         rest["gh"])
        rot = multi_belly.segment_frames(first, second, sign)
        for j, k in enumerate(cols):
            rotation[:, k] = rot[:, j]
    else:
        outward = np.broadcast_to(geo["outward"][m.name], (f, 3))
        for j, k in enumerate(cols):
            rotation[:, k] = fusiform.belly_frame(z_dirs[j], outward)


def _tendon_part(path: np.ndarray, cum: np.ndarray, split: np.ndarray, split_point: np.ndarray,
                 *, proximal: bool) -> np.ndarray:
    """The path from its start to arc length ``split`` (proximal) or from ``split`` to its
    end (distal), ``[F, n, 3]``: path vertices on the tendon's side of the split, the others
    collapsed onto the split point; vertices never on that side are dropped."""
    inside = cum < split[:, None] if proximal else cum > split[:, None]
    keep = np.flatnonzero(inside.any(axis=0))
    pts = np.where(inside[:, keep, None], path[:, keep], split_point[:, None, :])
    if proximal:
        return np.concatenate([pts, split_point[:, None, :]], axis=1)
    return np.concatenate([split_point[:, None, :], pts], axis=1)
