"""Muscle states for all frames at once: the contract between the muscle model and every
output (geometry, tables, plots).

Rows: one per (side, muscle, segment) in a fixed order (:attr:`MuscleStates.keys`).
Fusiform muscles have segment 0; the deltoid and the pectoralis major number their parts
0, 1, ...  Every array is frame-major: ``[F, K]`` scalars, ``[F, K, 3]`` points,
``[F, K, 3, 3]`` frames.  Lengths in metres, volumes in cubic metres, time in seconds.

Shapes per ``kinds[k]``:

* ``"fusiform"`` and ``"multi_belly"`` (deltoid segments): an ellipsoid belly centred at
  ``centre[:, k]`` with semi-axes ``radius_b_m`` (width, along the frame's x column),
  ``radius_a_m`` (height, along y, pointing anatomically outward from the bone) and
  ``half_length_m`` (along z, from the belly's first to its second end).
  ``volume_m3 = 4/3 pi a b c`` exactly.
* ``"multi_attachment"`` (pectoralis major segments): a cone whose base (radius
  ``radius_a_m == radius_b_m``) is centred at ``centre[:, k]`` (the origin on the thorax) and
  which narrows along z towards the humerus; its length is ``l = 2 * half_length_m`` (the
  chord from its origin to its insertion), ``volume_m3 = pi r^2 l / 3`` exactly (r at most
  l / 2: :data:`~.multi_attachment.MAX_RADIUS_PER_LENGTH`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np

#: muscle names as the tables and the command line spell them
ARM_MUSCLES = ("brachialis", "biceps_long", "biceps_short", "triceps_long",
               "triceps_lateral", "triceps_medial", "deltoid", "pectoralis_major")
LEG_MUSCLES = ("rectus_femoris", "vastus_lateralis", "vastus_medialis", "vastus_intermedius",
               "biceps_femoris_long", "biceps_femoris_short", "semitendinosus",
               "semimembranosus", "gastrocnemius_medial", "gastrocnemius_lateral", "soleus",
               "tibialis_anterior", "tibialis_posterior", "peroneus_longus", "sartorius",
               "gracilis", "iliacus", "psoas", "tensor_fasciae_latae", "adductor_longus",
               "adductor_brevis", "gluteus_maximus", "gluteus_medius", "adductor_magnus")
TRUNK_MUSCLES = ("trapezius", "latissimus_dorsi", "serratus_anterior", "erector_spinae",
                 "external_oblique", "internal_oblique", "rectus_abdominis")
MUSCLE_NAMES = ARM_MUSCLES + LEG_MUSCLES + TRUNK_MUSCLES
#: the row kinds
KINDS = ("fusiform", "multi_belly", "multi_attachment")
#: the columns of the muscle table (CSV/Parquet), in order
TABLE_COLUMNS = ("frame", "time_s", "side", "muscle", "region", "segment", "length_m",
                 "belly_length_m", "tendon_length_m", "strain", "radius_a_m", "radius_b_m",
                 "half_length_m", "volume_m3", "activation")

Key = tuple[str, str, int]


class LazyTendons(Mapping):
    """``{key: (proximal [F, n, 3], distal [F, m, 3])}`` computed on first access.

    Tendon polylines are only needed for drawing, so :func:`compute_muscle_states` leaves
    them to be built per muscle when first asked for (then cached).  ``makers[key]`` is a
    function returning ``{key: polylines}`` for that key's whole muscle."""

    def __init__(self, makers: dict[Key, Callable[[], dict[Key, tuple[np.ndarray, ...]]]],
                 frames: slice | np.ndarray | None = None,
                 parent: LazyTendons | None = None) -> None:
        self._makers = makers
        self._cache: dict[Key, tuple[np.ndarray, ...]] = {}
        self._frames = frames
        self._parent = parent

    def __getitem__(self, key: Key) -> tuple[np.ndarray, ...]:
        if key not in self._cache:
            if self._parent is not None:
                self._cache[key] = tuple(t[self._frames] for t in self._parent[key])
            elif key in self._makers:
                self._cache.update(self._makers[key]())
            else:
                raise KeyError(key)
        return self._cache[key]

    def __iter__(self) -> Iterator[Key]:
        return iter(self._parent if self._parent is not None else self._makers)

    def __len__(self) -> int:
        return len(self._parent) if self._parent is not None else len(self._makers)

    def select(self, frames: slice | np.ndarray) -> LazyTendons:
        """The same tendons restricted to ``frames``."""
        return LazyTendons({}, frames=frames, parent=self)


@dataclass(frozen=True)
class MuscleStates:
    """Every muscle row in every frame.

    Attributes:
        keys: ``K`` rows ``(side, muscle, segment)``; side ``"left"``/``"right"``.
        kinds: ``K`` kinds, one of :data:`KINDS`.
        times_s: ``[F]`` seconds from the first frame.
        frame_numbers: ``[F]`` mocap frame numbers.
        length_m: ``[F, K]`` whole musculotendon path length (tendons + belly), metres.
        belly_length_m: ``[F, K]`` belly length = length - tendon length (cones: l).
        tendon_length_m: ``[F, K]`` total tendon length (constant over frames; 0 for cones).
        strain: ``[F, K]`` ``length / rest_length - 1`` (rest = anatomical rest pose).
        radius_a_m: ``[F, K]`` height semi-axis a (cones: base radius).
        radius_b_m: ``[F, K]`` width semi-axis b (cones: base radius).
        half_length_m: ``[F, K]`` c = belly length / 2 (cones: l / 2).
        volume_m3: ``[F, K]`` volume (constant over frames by construction, but while a
            cone is at its width bound, :data:`~.multi_attachment.MAX_RADIUS_PER_LENGTH`).
        activation: ``[F, K]`` in [0, 1].
        centre: ``[F, K, 3]`` world metres: belly centre (cones: base centre).
        rotation: ``[F, K, 3, 3]`` columns x (width), y (height, outward), z (along the
            belly, first end to second end), local -> world.
        rest_length_m: ``[K]`` musculotendon length in the anatomical rest pose.
        tendons: per key, the tendon polylines ``[F, n, 3]`` world metres (proximal first,
            then distal; each includes its wrap/via points); empty tuple for none.  A
            mapping (computed lazily by :func:`compute_muscle_states`).
        paths: per key, the full musculotendon path ``[F, P, 3]`` world metres, from the
            origin through via/wrap points to the insertion.
    """

    keys: tuple[Key, ...]
    kinds: tuple[str, ...]
    times_s: np.ndarray
    frame_numbers: np.ndarray
    length_m: np.ndarray
    belly_length_m: np.ndarray
    tendon_length_m: np.ndarray
    strain: np.ndarray
    radius_a_m: np.ndarray
    radius_b_m: np.ndarray
    half_length_m: np.ndarray
    volume_m3: np.ndarray
    activation: np.ndarray
    centre: np.ndarray
    rotation: np.ndarray
    rest_length_m: np.ndarray
    tendons: Mapping[Key, tuple[np.ndarray, ...]] = field(default_factory=dict)
    paths: dict[Key, np.ndarray] = field(default_factory=dict)
    regions: tuple[str, ...] = ()

    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return int(self.times_s.shape[0])

    @property
    def n_rows(self) -> int:
        """Number of rows K."""
        return len(self.keys)

    def row(self, side: str, muscle: str, segment: int = 0) -> int:
        """Row index of ``(side, muscle, segment)``; ``KeyError`` if there is none."""
        try:
            return self.keys.index((side, muscle, int(segment)))
        except ValueError:
            raise KeyError((side, muscle, segment)) from None

    @property
    def row_regions(self) -> tuple[str, ...]:
        """``K`` regions, one per row (``"arms"`` for states made without them)."""
        return self.regions if self.regions else ("arms",) * len(self.keys)

    def rows(self, side: str | None = None, muscle: str | None = None,
             region: str | None = None) -> list[int]:
        """Row indices matching ``side``, ``muscle`` and/or ``region`` (None = any), in row
        order."""
        regions = self.row_regions
        return [k for k, (s, m, _) in enumerate(self.keys)
                if (side is None or s == side) and (muscle is None or m == muscle)
                and (region is None or regions[k] == region)]

    def muscles_in(self, *regions: str) -> tuple[str, ...]:
        """Muscle names present whose rows lie in any of ``regions``, in row order."""
        rr = self.row_regions
        return tuple(dict.fromkeys(m for k, (_, m, _) in enumerate(self.keys)
                                   if rr[k] in regions))

    @property
    def muscles(self) -> tuple[str, ...]:
        """Muscle names present, in row order, each once."""
        return tuple(dict.fromkeys(m for _, m, _ in self.keys))

    def to_columns(self) -> dict[str, np.ndarray]:
        """The muscle table as columns (:data:`TABLE_COLUMNS`), one row per frame x key,
        frame-major (all keys of frame 0, then frame 1, ...)."""
        f, k = self.length_m.shape
        side = np.array([s for s, _, _ in self.keys], dtype=object)
        muscle = np.array([m for _, m, _ in self.keys], dtype=object)
        segment = np.array([g for _, _, g in self.keys], dtype=np.int64)
        cols: dict[str, np.ndarray] = {
            "frame": np.repeat(np.asarray(self.frame_numbers, dtype=np.int64), k),
            "time_s": np.repeat(np.asarray(self.times_s, dtype=float), k),
            "side": np.tile(side, f),
            "muscle": np.tile(muscle, f),
            "region": np.tile(np.array(self.row_regions, dtype=object), f),
            "segment": np.tile(segment, f),
        }
        for name in TABLE_COLUMNS[6:]:
            cols[name] = np.asarray(getattr(self, name), dtype=float).reshape(-1)
        return cols

    def select(self, frames: slice | np.ndarray) -> MuscleStates:
        """The states of a subset of frames (slice or index array)."""
        def sub(a: np.ndarray) -> np.ndarray:
            return a[frames]
        return MuscleStates(
            keys=self.keys, kinds=self.kinds, times_s=sub(self.times_s),
            frame_numbers=sub(self.frame_numbers), length_m=sub(self.length_m),
            belly_length_m=sub(self.belly_length_m),
            tendon_length_m=sub(self.tendon_length_m), strain=sub(self.strain),
            radius_a_m=sub(self.radius_a_m), radius_b_m=sub(self.radius_b_m),
            half_length_m=sub(self.half_length_m), volume_m3=sub(self.volume_m3),
            activation=sub(self.activation), centre=sub(self.centre),
            rotation=sub(self.rotation), rest_length_m=self.rest_length_m,
            tendons=(self.tendons.select(frames) if isinstance(self.tendons, LazyTendons)
                     else {key: tuple(sub(t) for t in ts) for key, ts in self.tendons.items()}),
            paths={key: sub(p) for key, p in self.paths.items()}, regions=self.regions)
