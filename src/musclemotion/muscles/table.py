"""The muscle table: which muscles exist, where they attach and how big they are (data,
not code; the file is ``musclemotion/data/muscles/muscles.toml``).

Every point is in the right-side anatomical frame of its bone, metres: the Holzbaur frames
for the arm bones, the LaiUhlrich2022 body frames for the leg bones; the left side is the
mirror image (the anatomy layer's ``to_world`` mirrors it).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the tomli backport (a dependency there)
    import tomli as tomllib  # type: ignore[no-redef]

from ..errors import MusclemotionError
from .states import KINDS, MUSCLE_NAMES

#: arm bones (Holzbaur frames) and leg bones (LaiUhlrich2022 body frames)
ARM_BONES = ("thorax", "clavicle", "scapula", "humerus", "ulna", "radius")
LEG_BONES = ("pelvis", "femur", "patella", "tibia", "talus", "calcaneus", "toes")
#: trunk bones: the torso (gait2392's lumbar body, riding on CMU lowerback)
TRUNK_BONES = ("torso",)
#: bones a point may be attached to
BONES = ARM_BONES + LEG_BONES + TRUNK_BONES
#: bones on the mid-sagittal plane: one frame for both sides (side ``""``); left-side points
#: on them are mirrored (z -> -z) in that one frame
MIDLINE_BONES = ("thorax", "pelvis", "torso")
#: body regions a muscle belongs to (``region`` in the table; the shoulder muscles, deltoid
#: and pectoralis major included, count as "arms"); filters for ``plot``/``muscles`` and
#: the viewer's toggles
REGIONS = ("arms", "legs", "trunk")
#: bones that make a muscle without an explicit ``region`` a leg muscle (the pelvis does
#: not: the trunk muscles attach to it too) ...
REGION_LEG_BONES = ("femur", "patella", "tibia", "talus", "calcaneus", "toes")
#: ... or an arm muscle; a muscle touching neither is a trunk muscle
REGION_ARM_BONES = ("humerus", "ulna", "radius")
#: the tibia and the bones below it: a muscle whose path (points and wrap surfaces) lies
#: on these alone crosses the ankle (and the foot's joints), not the knee
BELOW_KNEE = ("tibia", "talus", "calcaneus", "toes")
#: the frame the tibia's points and surfaces of such a muscle ride on: the anatomy's
#: ``shank``, the tibia as the mocap shank carries it (the ``tibia`` frame takes the
#: walker knee's coupled rotation and translation, which only the knee's geometry needs;
#: an anatomy without a ``shank`` frame gives the tibia's)
SHANK = "shank"
#: second frames of a bone, and the bone each one carries
FRAME_BONE = {SHANK: "tibia"}


def frame_of(bone: str, path_bones: set[str] | frozenset[str]) -> str:
    """The frame a muscle's point (or surface) on ``bone`` rides on, given the bones of the
    muscle's path (:meth:`MuscleTable.path_bones`): :data:`SHANK` for the tibia of a muscle
    that does not cross the knee (every path bone in :data:`BELOW_KNEE`), else ``bone``."""
    if bone == "tibia" and set(path_bones) <= set(BELOW_KNEE):
        return SHANK
    return bone


def infer_region(bones: set[str] | frozenset[str]) -> str:
    """The region of a muscle whose table entry gives none, from the bones its points lie
    on: "legs" if any is a :data:`REGION_LEG_BONES`, else "arms" if any is one of
    :data:`REGION_ARM_BONES`, else "trunk"."""
    if bones & set(REGION_LEG_BONES):
        return "legs"
    if bones & set(REGION_ARM_BONES):
        return "arms"
    return "trunk"
#: OpenSim wrap-cylinder quadrants: the local axis and the side the path must wrap on
QUADRANTS = {"+x": (0, 1), "-x": (0, -1), "+y": (1, 1), "-y": (1, -1)}
#: wrap surface types
SURFACE_TYPES = ("cylinder", "sphere", "ellipsoid")

DEFAULT_TABLE = Path(__file__).resolve().parents[1] / "data" / "muscles" / "muscles.toml"


def rotation_xyz_body(angles_rad: np.ndarray) -> np.ndarray:
    """OpenSim ``xyz_body_rotation``: ``Rx(a) @ Ry(b) @ Rz(c)`` (body-fixed X, then Y, then Z);
    columns are the surface's local axes in the bone frame."""
    a, b, c = (float(v) for v in angles_rad)
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), \
        math.cos(c), math.sin(c)
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rz = np.array([[cc, -sc, 0], [sc, cc, 0], [0, 0, 1]])
    return rx @ ry @ rz


@dataclass(frozen=True)
class PathPoint:
    """An attachment or via point: ``at`` ``[3]`` metres in ``bone``'s right-side frame;
    ``role`` "origin" | "via" | "insertion"."""

    bone: str
    at: np.ndarray
    role: str


@dataclass(frozen=True)
class Surface:
    """A wrap surface fixed to ``bone``: ``centre`` ``[3]`` m, ``axes`` ``[3, 3]`` (columns =
    local x, y, z in the bone frame), ``radii_m`` ``[3]`` (cylinder/sphere: all = radius);
    ``length_m``: a cylinder's length along its axis (wrapping stops when both tangent
    points lie beyond its ends, as OpenSim's WrapCylinder; ``inf`` = unbounded)."""

    name: str
    type: str
    bone: str
    centre: np.ndarray
    axes: np.ndarray
    radii_m: np.ndarray
    source: str = ""
    length_m: float = math.inf


@dataclass(frozen=True)
class Wrap:
    """Use of ``surface`` on leg ``leg`` (between points ``leg`` and ``leg + 1``);
    ``direction`` +1/-1 forces counter-clockwise/clockwise about a cylinder axis, 0 = shorter;
    ``quadrant`` (cylinders, instead of a direction): ``(axis, sign)`` of the cylinder's
    local x (0) or y (1) half the path must wrap over, as OpenSim's quadrant ``"-y"`` etc.
    Several wraps on one leg are taken in the order listed (origin to insertion)."""

    surface: str
    leg: int
    direction: int = 0
    quadrant: tuple[int, int] | None = None


@dataclass(frozen=True)
class SegmentSpec:
    """One row of a muscle (a fusiform belly, a deltoid segment or a pectoralis cone).

    ``volume_m3``: volume at the model's size (m^3); ``tendon_fraction``: tendon length /
    musculotendon length at rest (0 for cones)."""

    index: int
    points: tuple[PathPoint, ...]
    wraps: tuple[Wrap, ...]
    volume_m3: float
    tendon_fraction: float


@dataclass(frozen=True)
class MuscleSpec:
    """One muscle of the table (see the comments in ``muscles.toml``)."""

    name: str
    kind: str
    source: str
    segments: tuple[SegmentSpec, ...]
    height_to_width: float = 1.0
    proximal_tendon_share: float = 0.5
    outward_bone: str = "humerus"
    outward_vector: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    control_points: int = 0
    control_surface: str = ""
    max_isometric_force_N: float | None = None
    optimal_fibre_length_m: float | None = None
    note: str = ""
    region: str = "arms"
    control_push: str = "radial"
    inner_bone: str = "humerus"
    inner_point: np.ndarray = field(default_factory=lambda: np.zeros(3))
    #: the belly's centre off its path along its height axis (y, outward), in height
    #: semi-axes: 1 lays a belly whose path runs on a bone's surface onto that surface
    #: instead of half into the bone; its tendons end on the moved belly ends.  The path,
    #: so length and strain, is unchanged.  Fusiform and multi-belly rows only
    belly_offset: float = 0.0

    @property
    def bones(self) -> frozenset[str]:
        """Every bone the muscle's points and orientation (fusiform: outward vector;
        multi-belly: inner point; cones: GH and AC) need (not its wrap surfaces: see
        :meth:`MuscleTable.bones_of`)."""
        used = {self.outward_bone} if self.kind == "fusiform" else set()
        if self.kind == "multi_belly":
            used.add(self.inner_bone)
        if self.kind == "multi_attachment":     # cones are oriented by the GH and AC centres
            used |= {"humerus", "scapula"}
        return frozenset({p.bone for sg in self.segments for p in sg.points} | used)


@dataclass(frozen=True)
class MuscleTable:
    """All muscles, the wrap surfaces and the model constants."""

    muscles: tuple[MuscleSpec, ...]
    surfaces: dict[str, Surface]
    specific_tension_Pa: float
    activation_bulge: float
    min_belly_fraction: float
    source: str = ""

    @property
    def names(self) -> tuple[str, ...]:
        """Muscle names in table order."""
        return tuple(m.name for m in self.muscles)

    def muscle(self, name: str) -> MuscleSpec:
        """The muscle called ``name`` (``KeyError`` if absent)."""
        for m in self.muscles:
            if m.name == name:
                return m
        raise KeyError(name)

    def bones_of(self, name: str) -> frozenset[str]:
        """Every bone muscle ``name`` needs posed (points, wrap and control surfaces)."""
        m = self.muscle(name)
        surf = {w.surface for sg in m.segments for w in sg.wraps}
        if m.control_surface:
            surf.add(m.control_surface)
        return m.bones | {self.surfaces[s].bone for s in surf}

    def path_bones(self, name: str) -> frozenset[str]:
        """The bones muscle ``name``'s path runs over: its path points' and its wrap and
        control surfaces' (not the bones that only orient it)."""
        m = self.muscle(name)
        surf = {w.surface for sg in m.segments for w in sg.wraps}
        if m.control_surface:
            surf.add(m.control_surface)
        return frozenset({p.bone for sg in m.segments for p in sg.points}
                         | {self.surfaces[s].bone for s in surf})

    def region(self, region: str) -> tuple[str, ...]:
        """Names of the muscles of ``region`` (one of :data:`REGIONS`), in table order."""
        return tuple(m.name for m in self.muscles if m.region == region)

    def in_regions(self, regions: tuple[str, ...] | list[str]) -> tuple[str, ...]:
        """Names of the muscles in any of ``regions`` (of :data:`REGIONS`), table order."""
        unknown = set(regions) - set(REGIONS)
        if unknown:
            raise MusclemotionError(f"unknown region(s) {', '.join(sorted(unknown))}; "
                                    f"choose from {', '.join(REGIONS)}")
        return tuple(m.name for m in self.muscles if m.region in regions)

    def only(self, names: tuple[str, ...] | list[str]) -> MuscleTable:
        """A table with only the muscles ``names`` (in table order)."""
        unknown = set(names) - set(self.names)
        if unknown:
            raise MusclemotionError(f"unknown muscle(s) {', '.join(sorted(unknown))}; "
                                    f"choose from {', '.join(self.names)}")
        return MuscleTable(tuple(m for m in self.muscles if m.name in names), self.surfaces,
                           self.specific_tension_Pa, self.activation_bulge,
                           self.min_belly_fraction, self.source)


def _line_of(text: str, needle: str) -> int | None:
    for i, line in enumerate(text.splitlines(), 1):
        if needle in line:
            return i
    return None


def _vec(value: object, n: int, what: str, path: str, text: str, key: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float) if isinstance(value, list) else None
    if arr is None or arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise MusclemotionError(f"{what} must be a list of {n} finite numbers",
                                file=path, line=_line_of(text, key))
    return arr


def parse_muscle_table(text: str, path: str = "<string>") -> MuscleTable:
    """Parse the TOML text of a muscle table; raises :class:`MusclemotionError` on bad input."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        line = None
        msg = str(exc)
        if "(at line" in msg:
            try:
                line = int(msg.split("(at line")[1].split(",")[0])
            except ValueError:
                line = None
        raise MusclemotionError(f"not valid TOML: {msg}", file=path, line=line) from None
    model = data.get("model", {})
    surfaces: dict[str, Surface] = {}
    for name, s in data.get("surface", {}).items():
        where = f"[surface.{name}]"
        stype = s.get("type")
        if stype not in SURFACE_TYPES:
            raise MusclemotionError(f"surface {name}: type must be one of "
                                    f"{', '.join(SURFACE_TYPES)}", file=path,
                                    line=_line_of(text, where))
        if s.get("bone") not in BONES:
            raise MusclemotionError(f"surface {name}: bone must be one of {', '.join(BONES)}",
                                    file=path, line=_line_of(text, where))
        centre = _vec(s.get("centre"), 3, f"surface {name} centre", path, text, where)
        axes = rotation_xyz_body(_vec(s.get("rotation_xyz_rad", [0.0, 0.0, 0.0]), 3,
                                      f"surface {name} rotation", path, text, where))
        length = s.get("length_m", math.inf)
        if not isinstance(length, int | float) or not length > 0:
            raise MusclemotionError(f"surface {name}: length_m must be a positive number",
                                    file=path, line=_line_of(text, where))
        if stype == "ellipsoid":
            radii = _vec(s.get("radii_m"), 3, f"surface {name} radii_m", path, text, where)
        else:
            r = s.get("radius_m")
            if not isinstance(r, int | float) or r <= 0:
                raise MusclemotionError(f"surface {name}: radius_m must be a positive number",
                                        file=path, line=_line_of(text, where))
            radii = np.full(3, float(r))
        surfaces[name] = Surface(name, stype, s["bone"], centre, axes, radii,
                                 s.get("source", ""), float(length))
    muscles: list[MuscleSpec] = []
    for m in data.get("muscle", []):
        name = m.get("name", "")
        where = f'name = "{name}"'
        line = _line_of(text, where)
        if name not in MUSCLE_NAMES:
            raise MusclemotionError(f"unknown muscle name {name!r}; expected one of "
                                    f"{', '.join(MUSCLE_NAMES)}", file=path, line=line)
        kind = m.get("kind")
        if kind not in KINDS:
            raise MusclemotionError(f"muscle {name}: kind must be one of {', '.join(KINDS)}",
                                    file=path, line=line)
        segs: list[SegmentSpec] = []
        for i, sg in enumerate(m.get("segment", [])):
            points = []
            for p in sg.get("points", []):
                if p.get("bone") not in BONES:
                    raise MusclemotionError(f"muscle {name} segment {i}: bone must be one of "
                                            f"{', '.join(BONES)}", file=path, line=line)
                points.append(PathPoint(p["bone"], _vec(p.get("at"), 3,
                                        f"muscle {name} point", path, text, where),
                                        p.get("role", "via")))
            if len(points) < 2:
                raise MusclemotionError(f"muscle {name} segment {i}: needs at least an origin "
                                        "and an insertion", file=path, line=line)
            wraps = []
            for w in sg.get("wraps", []):
                if w.get("surface") not in surfaces:
                    raise MusclemotionError(f"muscle {name}: unknown wrap surface "
                                            f"{w.get('surface')!r}", file=path, line=line)
                leg = int(w.get("leg", 0))
                if not 0 <= leg < len(points) - 1:
                    raise MusclemotionError(f"muscle {name}: wrap leg {leg} out of range",
                                            file=path, line=line)
                quad = w.get("quadrant")
                if quad is not None and (quad not in QUADRANTS
                                         or surfaces[w["surface"]].type != "cylinder"):
                    raise MusclemotionError(f"muscle {name}: quadrant must be one of "
                                            f"{', '.join(QUADRANTS)} on a cylinder",
                                            file=path, line=line)
                wraps.append(Wrap(w["surface"], leg, int(w.get("direction", 0)),
                                  QUADRANTS[quad] if quad is not None else None))
            vol = float(sg.get("volume_m3", 0.0))
            tfrac = float(sg.get("tendon_fraction", 0.0))
            if not vol > 0 or not 0 <= tfrac < 1:
                raise MusclemotionError(f"muscle {name} segment {i}: volume_m3 must be > 0 and "
                                        "0 <= tendon_fraction < 1", file=path, line=line)
            segs.append(SegmentSpec(i, tuple(points), tuple(wraps), vol, tfrac))
        if not segs:
            raise MusclemotionError(f"muscle {name}: no [[muscle.segment]]", file=path,
                                    line=line)
        shape0 = (len(segs[0].points), [w.leg for w in segs[0].wraps])
        for sg in segs[1:]:
            if (len(sg.points), [w.leg for w in sg.wraps]) != shape0:
                raise MusclemotionError(f"muscle {name}: every segment must have the same "
                                        "number of points and wraps on the same legs",
                                        file=path, line=line)
        outward = m.get("outward", {"bone": "humerus", "vector": [1.0, 0.0, 0.0]})
        if outward.get("bone", "humerus") not in BONES:
            raise MusclemotionError(f"muscle {name}: outward bone must be one of "
                                    f"{', '.join(BONES)}", file=path, line=line)
        cs = m.get("control_surface", "")
        if cs and (cs not in surfaces or surfaces[cs].type != "ellipsoid"):
            raise MusclemotionError(f"muscle {name}: control_surface {cs!r} must name an "
                                    "ellipsoid [surface.*]", file=path, line=line)
        push = m.get("control_push", "radial")
        if push not in ("radial", "side"):
            raise MusclemotionError(f"muscle {name}: control_push must be radial or side",
                                    file=path, line=line)
        if int(m.get("control_points", 0)) > 0 and not cs:
            raise MusclemotionError(f"muscle {name}: control_points needs a control_surface",
                                    file=path, line=line)
        region = m.get("region")
        if region is None:
            region = infer_region({p.get("bone") for sg in m.get("segment", [])
                                   for p in sg.get("points", [])})
        if region not in REGIONS:
            raise MusclemotionError(f"muscle {name}: region must be one of "
                                    f"{', '.join(REGIONS)}", file=path, line=line)
        inner = m.get("inner", {"bone": "humerus", "at": [0.0, 0.0, 0.0]})
        if inner.get("bone") not in BONES:
            raise MusclemotionError(f"muscle {name}: inner bone must be one of "
                                    f"{', '.join(BONES)}", file=path, line=line)
        offset = m.get("belly_offset", 0.0)
        if (not isinstance(offset, (int, float)) or isinstance(offset, bool)
                or not -3.0 <= offset <= 3.0 or (offset and kind == "multi_attachment")):
            raise MusclemotionError(f"muscle {name}: belly_offset must be a number in "
                                    "[-3, 3] (height semi-axes; not for cones)", file=path,
                                    line=line)
        muscles.append(MuscleSpec(
            name=name, kind=kind, source=m.get("source", ""), segments=tuple(segs),
            height_to_width=float(m.get("height_to_width", 1.0)),
            proximal_tendon_share=float(m.get("proximal_tendon_share", 0.5)),
            outward_bone=outward.get("bone", "humerus"),
            outward_vector=_vec(outward.get("vector"), 3, f"muscle {name} outward", path,
                                text, where),
            control_points=int(m.get("control_points", 0)), control_surface=cs,
            max_isometric_force_N=m.get("max_isometric_force_N"),
            optimal_fibre_length_m=m.get("optimal_fibre_length_m"), note=m.get("note", ""),
            region=region, control_push=push, inner_bone=inner["bone"],
            inner_point=_vec(inner.get("at"), 3, f"muscle {name} inner", path, text, where),
            belly_offset=float(offset)))
    if not muscles:
        raise MusclemotionError("no [[muscle]] in the table", file=path)
    return MuscleTable(tuple(muscles), surfaces,
                       float(model.get("specific_tension_Pa", 6.0e5)),
                       float(model.get("activation_bulge", 0.5)),
                       float(model.get("min_belly_fraction", 0.15)), path)


def load_muscle_table(path: str | os.PathLike[str] | None = None) -> MuscleTable:
    """Read a muscle table (TOML); ``None`` = the table shipped with the package."""
    p = Path(path) if path is not None else DEFAULT_TABLE
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MusclemotionError("no such muscle table", file=p) from None
    except UnicodeDecodeError:
        raise MusclemotionError("muscle table is not UTF-8 text", file=p) from None
    return parse_muscle_table(text, str(p))
