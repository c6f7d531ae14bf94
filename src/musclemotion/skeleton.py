"""The Acclaim skeleton (what an ASF file describes), as plain data.

Numbers are kept exactly as the file gives them ("ASF units"): lengths and positions in
the file's length unit (multiply by :attr:`Skeleton.scale_to_metres` for metres), angles
in the file's angle unit (:attr:`Units.angle`, ``"deg"`` or ``"rad"``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Rotation and translation channel names a ``dof`` line may use (``l`` = along the bone).
DOF_CHANNELS = ("rx", "ry", "rz", "tx", "ty", "tz", "l")
#: The six axis orders.
AXIS_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")

#: The CMU / HDM05 convention: ``length 0.45`` means file value / 0.45 = inches.
CMU_LENGTH_UNIT = 0.45
INCH_IN_METRES = 0.0254


@dataclass(frozen=True)
class Units:
    """The ``:units`` section. ``mass`` and ``length`` are multipliers, ``angle`` deg|rad."""

    mass: float = 1.0
    length: float = 1.0
    angle: str = "deg"
    #: extra unit keys a file may carry, in file order, kept for writing back
    extra: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class Root:
    """The ``:root`` section.

    ``order``: channel order of root values in the AMC (upper-case, e.g. ``("TX", ..., "RZ")``).
    ``axis``: rotation order for the root's rotation channels and orientation, e.g. ``"XYZ"``.
    ``position`` (ASF length units) and ``orientation`` (ASF angle units): offsets.
    """

    order: tuple[str, ...] = ("TX", "TY", "TZ", "RX", "RY", "RZ")
    axis: str = "XYZ"
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    orientation: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass(frozen=True)
class Bone:
    """One ``begin ... end`` block of ``:bonedata``.

    Attributes:
        name: bone name as written (matching is case-sensitive on output, see
            :meth:`Skeleton.index`).
        id: the optional numeric id (``None`` when absent).
        direction: unit direction of the bone in the global rest frame.
        direction_as_written: the direction numbers exactly as in the file (the spec says
            unit length, but some exporters write any length; it is normalised above).
        length: bone length, ASF length units.
        axis: the axis offset angles (x, y, z), ASF angle units.
        axis_order: order of the axis rotation, e.g. ``"XYZ"`` (about X first).
        dof: channel names in file order, lower-case, e.g. ``("rx", "ry", "rz")``.
        limits: ``[len(dof), 2]`` lower/upper limits, ``±inf`` allowed (ASF units).
        bodymass, cofmass: optional vendor values, ``None`` when absent.
        line: 1-based line of the ``begin`` in the source file (0 when built in code).
    """

    name: str
    direction: np.ndarray
    length: float
    axis: np.ndarray
    axis_order: str = "XYZ"
    dof: tuple[str, ...] = ()
    limits: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    id: int | None = None
    direction_as_written: np.ndarray | None = None
    bodymass: float | None = None
    cofmass: float | None = None
    line: int = 0


@dataclass(frozen=True)
class Skeleton:
    """A whole ASF skeleton.

    ``bones`` are in breadth-first order from the root (parents before children, siblings
    in hierarchy-line order); ``parents[i]`` is the index of bone i's parent in ``bones``,
    or -1 for a child of the root.  Joint index j in poses is ``0`` for the root and
    ``i + 1`` for ``bones[i]``.
    """

    name: str
    bones: tuple[Bone, ...]
    parents: np.ndarray
    root: Root = field(default_factory=Root)
    units: Units = field(default_factory=Units)
    version: str = "1.10"
    documentation: str = ""
    skin: tuple[str, ...] = ()
    #: hierarchy lines as (parent, children) in file order, kept for writing back
    hierarchy: tuple[tuple[str, tuple[str, ...]], ...] = ()
    source: str | None = None
    #: override of the scale to metres; ``None`` = use :func:`musclemotion.units.scale_to_metres`
    metres_per_unit: float | None = None

    @property
    def bone_names(self) -> tuple[str, ...]:
        """Bone names in breadth-first order."""
        return tuple(b.name for b in self.bones)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """``("root", *bone_names)``: the joint axis of every pose array."""
        return ("root", *self.bone_names)

    def index(self, name: str) -> int:
        """Index of a bone in :attr:`bones` by name (exact match, then case-insensitive)."""
        names = self.bone_names
        if name in names:
            return names.index(name)
        lowered = [n.lower() for n in names]
        if name.lower() in lowered:
            return lowered.index(name.lower())
        raise KeyError(name)

    def bone(self, name: str) -> Bone:
        """The bone called ``name``."""
        return self.bones[self.index(name)]


def rest_offsets(skeleton: Skeleton) -> np.ndarray:
    """Each bone's rest-pose vector ``direction * length``, ``[B, 3]`` ASF units."""
    if not skeleton.bones:
        return np.zeros((0, 3))
    return np.stack([b.direction * b.length for b in skeleton.bones])


def rest_end_points(skeleton: Skeleton) -> np.ndarray:
    """Each bone's end point in the rest pose, relative to the root, ``[B, 3]`` ASF units."""
    offsets = rest_offsets(skeleton)
    ends = np.zeros_like(offsets)
    for i, p in enumerate(skeleton.parents):  # bones are breadth-first: parents come first
        ends[i] = offsets[i] + (ends[p] if p >= 0 else 0.0)
    return ends


def scale_to_metres(skeleton: Skeleton) -> tuple[float, str]:
    """Metres per ASF length unit for this skeleton, and the rule that chose it.

    Rules, in order:

    1. ``skeleton.metres_per_unit`` if set (the user's override, ``--scale``).
    2. ``:units length 0.45`` (CMU, HDM05): metres = value / 0.45 * 0.0254.
    3. otherwise the power of ten (1, 0.1, 0.01, 0.001) that makes the rest-pose height
       (vertical extent of the joints, y up) lie between 0.3 m and 3 m; 1 if none does.
    """
    if skeleton.metres_per_unit is not None:
        return float(skeleton.metres_per_unit), "given by the user"
    if abs(skeleton.units.length - CMU_LENGTH_UNIT) < 1e-12:
        return INCH_IN_METRES / CMU_LENGTH_UNIT, "CMU convention: length 0.45 = inches x 0.45"
    ends = rest_end_points(skeleton)
    pts = np.vstack([np.zeros((1, 3)), ends])
    height = float(np.ptp(pts[:, 1])) if len(pts) else 0.0
    for k in (1.0, 0.1, 0.01, 0.001):
        if 0.3 <= height * k <= 3.0:
            return k, f"estimated from the rest-pose height ({height:g} units = {height * k:.2f} m)"
    return 1.0, "assumed metres (rest-pose height gave no plausible scale)"
