"""The layered body as renderable, exportable parts: the contract between the model
layers (kinematics, anatomy, muscles) and every output (render, export, view).

Every part is a fixed local triangle mesh moved per frame by translation, rotation and
per-axis scale only (world vertex = R @ (s * v) + t), so glTF node TRS tracks reproduce it
exactly and a renderer can draw it with one model matrix per part per frame.
World frame: metres, Y up (as CMU ASF data), right-handed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..muscles.states import MuscleStates

#: layer names, as ``--layers`` takes them
LAYERS = ("skeleton", "bones", "muscles", "tendons")
#: what the commands draw and export unless told otherwise: the layered body (the stick
#: skeleton is there when asked for)
DEFAULT_LAYERS = ("bones", "muscles", "tendons")
#: tissue names, which choose a material/colour
TISSUES = ("stick", "bone", "muscle", "tendon")


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh in its local frame.

    ``vertices`` ``[V, 3]`` float (metres, or unit size for primitives scaled per frame),
    ``faces`` ``[T, 3]`` int32 (counter-clockwise seen from outside),
    ``normals`` ``[V, 3]`` unit vertex normals (smooth).
    """

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray


@dataclass(frozen=True)
class Part:
    """One mesh of the layered body and its motion over all F frames.

    Attributes:
        name: unique, path-like: ``"bone/rhumerus"``, ``"muscle/right/biceps_long/0"``,
            ``"tendon/right/triceps_long/distal/2"``, ``"stick/lfemur"``.
        layer: one of :data:`LAYERS`.
        tissue: one of :data:`TISSUES`.
        mesh: the local mesh.
        translation: ``[F, 3]`` metres.
        rotation: ``[F, 3, 3]`` rotation matrices (local -> world).
        scale: ``[F, 3]`` per-axis scale of the local mesh (1 for rigid bones).
        side: ``"left"``, ``"right"`` or ``""``.
        joint: for rigid parts (bones, sticks), the mocap joint (``Scene.joint_names``)
            whose global transform the part follows rigidly; ``""`` for deforming parts.
        muscle: muscle name for muscle and tendon parts (``""`` otherwise).
        segment: segment number within the muscle (0 for fusiform muscles).
        region: body region of a muscle or tendon part (``"arms"``, ``"legs"``,
            ``"trunk"``: its muscle's ``region`` in the muscle table), ``""`` otherwise.
        values: optional per-frame scalars for colouring, e.g. ``{"activation": [F],
            "strain": [F]}``.
    """

    name: str
    layer: str
    tissue: str
    mesh: Mesh
    translation: np.ndarray
    rotation: np.ndarray
    scale: np.ndarray
    side: str = ""
    joint: str = ""
    muscle: str = ""
    segment: int = 0
    values: dict[str, np.ndarray] = field(default_factory=dict)
    region: str = ""

    def world_vertices(self, frame: int) -> np.ndarray:
        """``[V, 3]`` world positions of the mesh vertices at frame index ``frame``."""
        v = self.mesh.vertices * self.scale[frame]
        return v @ self.rotation[frame].T + self.translation[frame]


@dataclass(frozen=True)
class Scene:
    """All parts over all frames, plus the stick skeleton and timing.

    ``times_s`` ``[F]`` seconds; ``fps`` frames per second of the source motion;
    ``joint_positions`` ``[F, J, 3]`` metres (each bone's end, the root's position),
    ``joint_starts`` ``[F, J, 3]`` metres (each bone's start), ``joint_rotations``
    ``[F, J, 3, 3]`` global rotations (as :class:`~musclemotion.kinematics.poses.Poses`)
    and ``joint_parents`` ``[J]`` for a stick figure or a glTF skin;
    ``frame_numbers`` ``[F]`` mocap frame numbers (float when resampled);
    ``title`` names the take (for overlays); ``muscle_states`` are the
    :class:`~musclemotion.muscles.states.MuscleStates` behind the muscle parts (for plots).
    """

    parts: tuple[Part, ...]
    times_s: np.ndarray
    fps: float
    joint_names: tuple[str, ...]
    joint_parents: np.ndarray
    joint_positions: np.ndarray
    joint_starts: np.ndarray
    joint_rotations: np.ndarray
    frame_numbers: np.ndarray
    title: str = ""
    #: the muscle states the muscle and tendon parts were made from (``None`` without them)
    muscle_states: MuscleStates | None = None

    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return int(self.times_s.shape[0])

    def joint_index(self, *names: str) -> int | None:
        """Index in :attr:`joint_names` of the first of ``names`` present (matched
        case-insensitively), or ``None`` if none is."""
        lowered = [n.lower() for n in self.joint_names]
        for n in names:
            if n.lower() in lowered:
                return lowered.index(n.lower())
        return None

    def layer(self, *layers: str) -> tuple[Part, ...]:
        """The parts on any of ``layers``."""
        return tuple(p for p in self.parts if p.layer in layers)



def instances(parts: tuple[Part, ...] | list[Part]) -> list[tuple[Mesh, list[Part]]]:
    """The parts grouped by the mesh they share (same object), in first-seen order: one
    group is one instanced draw or one batched vertex computation."""
    groups: dict[int, tuple[Mesh, list[Part]]] = {}
    for p in parts:
        groups.setdefault(id(p.mesh), (p.mesh, []))[1].append(p)
    return list(groups.values())


@dataclass(frozen=True)
class InstanceBatch:
    """Parts sharing one mesh, their transforms stacked once for all frames:
    ``translation`` ``[F, P, 3]``, ``linear`` ``[F, P, 3, 3]`` (= R @ diag(s))."""

    mesh: Mesh
    parts: tuple[Part, ...]
    translation: np.ndarray
    linear: np.ndarray

    @classmethod
    def stack(cls, mesh: Mesh, parts: list[Part] | tuple[Part, ...]) -> InstanceBatch:
        """Stack the transforms of ``parts`` (all using ``mesh``)."""
        trans = np.stack([p.translation for p in parts], axis=1)
        rot = np.stack([p.rotation for p in parts], axis=1)
        scale = np.stack([p.scale for p in parts], axis=1)
        return cls(mesh, tuple(parts), trans, rot * scale[:, :, None, :])

    def vertices(self, frame: int) -> np.ndarray:
        """``[P, V, 3]`` world vertices (metres) of every part at frame index ``frame``."""
        local = self.mesh.vertices.T.astype(float)                   # [3, V]
        return np.matmul(self.linear[frame], local).transpose(0, 2, 1) + \
            self.translation[frame][:, None, :]


def instance_batches(parts: tuple[Part, ...] | list[Part]) -> list[InstanceBatch]:
    """One :class:`InstanceBatch` per shared mesh (stack once, then index per frame)."""
    return [InstanceBatch.stack(mesh, group) for mesh, group in instances(parts)]
