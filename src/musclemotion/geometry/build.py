"""Build the layered body (a :class:`~musclemotion.geometry.scene.Scene`) from a skeleton and
a motion: the one place that turns poses, anatomy and muscle states into parts.

Every output (render, export, view) starts from :func:`build_scene`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from ..anatomy import AnatomyPoses
from ..kinematics import forward_kinematics, resample
from ..kinematics.poses import Poses
from ..motion import Motion
from ..muscles.states import MuscleStates
from ..muscles.table import MuscleTable
from ..skeleton import Skeleton
from .primitives import frame_from_z, unit_cone, unit_cylinder, unit_sphere
from .scene import LAYERS, PART_LAYERS, Mesh, Part, Scene

#: radius of the stick-figure bones, metres
STICK_RADIUS_M = 0.012
#: radius drawn for tendons, metres
TENDON_RADIUS_M = 0.0035
#: at most this many straight pieces drawn per tendon polyline (wrap arcs are subsampled,
#: keeping both ends, so files and draw calls stay small)
MAX_TENDON_PIECES = 3
#: a tendon piece whose ends move less than this in a joint's frame rides on that joint
RIGID_TOLERANCE_M = 1e-9


def _constant(a: np.ndarray, n: int) -> np.ndarray:
    return np.broadcast_to(a, (n, *a.shape)).copy()


def stick_parts(poses: Poses) -> list[Part]:
    """One cylinder per bone of non-zero length, following the bone rigidly.

    The cylinder's rotation is the bone's axis frame (``poses.axes``) times a constant
    rotation taking z to the bone's direction in that frame, so it never flips between
    frames (TRS tracks interpolate cleanly); translation = the bone's start.
    """
    mesh = unit_cylinder()
    f = poses.n_frames
    parts = []
    for j in range(1, len(poses.joint_names)):
        vec = poses.ends[:, j] - poses.starts[:, j]
        length = np.linalg.norm(vec, axis=-1)
        if float(length.max(initial=0.0)) < 1e-6:
            continue
        k = int(np.argmax(length))
        local_dir = poses.axes[k, j].T @ (vec[k] / length[k])
        q = frame_from_z(local_dir)
        rot = poses.axes[:, j] @ q
        scale = np.column_stack([np.full(f, STICK_RADIUS_M), np.full(f, STICK_RADIUS_M), length])
        name = poses.joint_names[j]
        parts.append(Part(name=f"stick/{name}", layer="skeleton", tissue="stick", mesh=mesh,
                          translation=poses.starts[:, j].copy(), rotation=rot, scale=scale,
                          side=_side_of(name), joint=name))
    return parts


def _tendon_pieces(start: np.ndarray, end: np.ndarray, poses: Poses | None
                   ) -> list[tuple[np.ndarray, np.ndarray, str] | None]:
    """For each of K cylinders from ``start`` to ``end`` (``[F, K, 3]`` metres): rotation
    ``[F, 3, 3]``, length ``[F]`` and rigid joint ("" if none), or ``None`` if it never
    has any length.  Vectorised over frames and pieces.

    The cylinder's free twist is fixed in the frame of the joint its ends move least
    against, so a piece lying on one bone is exactly rigid on it (its glTF tracks are
    constant) and no piece flips.  In frames where the piece has no length (a wrap that
    is not touched) it keeps the direction of the nearest frame where it has one.
    """
    vec = end - start
    length = np.linalg.norm(vec, axis=-1)                          # [F, K]
    n, k = length.shape
    if k == 0:
        return []
    valid = length > 1e-12
    idx = np.maximum.accumulate(np.where(valid, np.arange(n)[:, None], 0), axis=0)
    idx = np.maximum(idx, np.argmax(valid, axis=0))   # frames before the first valid take it
    vec = np.take_along_axis(vec, idx[..., None], axis=0)
    alive = length.max(axis=0) >= 1e-6
    if poses is None:
        return [(frame_from_z(vec[:, q]), length[:, q], "") if alive[q] else None
                for q in range(k)]
    sample = np.unique(np.linspace(0, n - 1, min(n, 64)).astype(int))
    rot = poses.rotations[sample]                                  # [S, J, 3, 3]
    origin = poses.starts[sample]                                  # [S, J, 3]
    ends = np.concatenate([start[sample], end[sample]], axis=1)    # [S, 2K, 3]
    local = ends[:, None] @ rot                                    # [S, J, 2K, 3]: R^T p
    local -= origin[:, :, None] @ rot                              # R^T (p - o)
    local -= local[:1].copy()
    np.abs(local, out=local)
    spread = local.max(axis=(0, 3)).reshape(-1, 2, k).max(axis=1).T   # [K, J]
    joint = np.argmin(spread, axis=1)                              # [K]
    local_dir = np.einsum("sqji,sqj->qi", rot[:, joint], vec[sample]) / len(sample)
    hint_local = np.eye(3)[np.argmin(np.abs(local_dir), axis=1)]   # [K, 3]
    out: list[tuple[np.ndarray, np.ndarray, str] | None] = []
    for q in range(k):
        if not alive[q]:
            out.append(None)
            continue
        j = int(joint[q])
        hint = poses.rotations[:, j] @ hint_local[q]
        rigid = float(spread[q, j]) < RIGID_TOLERANCE_M
        out.append((frame_from_z(vec[:, q], hint), length[:, q],
                    poses.joint_names[j] if rigid else ""))
    return out


def muscle_parts(states: MuscleStates, layers: tuple[str, ...] = LAYERS,
                 poses: Poses | None = None) -> list[Part]:
    """Parts for every muscle row (layer "muscles") and tendon segment (layer "tendons").

    Bellies and deltoid segments are the unit sphere scaled by (b, a, c) = (width, height,
    half length) in the row's frame; pectoralis cones are the unit cone scaled by
    (r, r, l); each tendon polyline becomes up to :data:`MAX_TENDON_PIECES` cylinders
    (``poses``, the same frames in metres, let pieces lying on one bone ride on it).
    """
    rows: list[list[Part]] = [[] for _ in states.keys]   # each row's belly, then tendons
    pieces: list[tuple] = []         # (row, tendon, piece, polyline, the row's values)
    f = states.n_frames
    sphere, cone, tube = unit_sphere(), unit_cone(), unit_cylinder()
    regions = states.row_regions
    for k, (side, muscle, segment) in enumerate(states.keys):
        values = {"activation": states.activation[:, k], "strain": states.strain[:, k]}
        if "muscles" in layers:
            if states.kinds[k] == "multi_attachment":
                mesh = cone
                scale = np.column_stack([states.radius_b_m[:, k], states.radius_a_m[:, k],
                                         2.0 * states.half_length_m[:, k]])
            else:
                mesh = sphere
                scale = np.column_stack([states.radius_b_m[:, k], states.radius_a_m[:, k],
                                         states.half_length_m[:, k]])
            rows[k].append(Part(name=f"muscle/{side}/{muscle}/{segment}", layer="muscles",
                                tissue="muscle", mesh=mesh,
                                translation=states.centre[:, k].copy(),
                                rotation=states.rotation[:, k].copy(), scale=scale,
                                side=side, muscle=muscle, segment=segment, values=values,
                                region=regions[k]))
        if "tendons" not in layers:
            continue
        lines = states.tendons.get((side, muscle, segment), ())
        for t, line in enumerate(lines):
            if t == len(lines) - 1 and t > 0:
                # a distal tendon runs from the belly to the insertion: drawn from the
                # insertion, each piece starts at its end further from the sliding
                # belly junction, which is more often fixed on a bone (glTF: a constant
                # translation under that bone's joint)
                line = line[:, ::-1]
            if line.shape[1] > MAX_TENDON_PIECES + 1:
                keep = np.unique(np.round(np.linspace(0, line.shape[1] - 1,
                                                      MAX_TENDON_PIECES + 1)).astype(int))
                line = line[:, keep]
            pieces += [(k, t, i, line, values) for i in range(line.shape[1] - 1)]
    ends = np.zeros((f, 0, 2, 3))                          # [F, K, 2, 3]: every piece
    if pieces:
        ends = np.stack([line[:, i:i + 2] for _, _, i, line, _ in pieces], axis=1)
    found = _tendon_pieces(ends[:, :, 0], ends[:, :, 1], poses)
    for (k, t, i, line, values), piece in zip(pieces, found, strict=True):
        if piece is None:
            continue
        side, muscle, segment = states.keys[k]
        rotation, length, joint = piece
        scale = np.column_stack([np.full(f, TENDON_RADIUS_M), np.full(f, TENDON_RADIUS_M),
                                 length])
        rows[k].append(Part(name=f"tendon/{side}/{muscle}/{segment}/{t}/{i}",
                            layer="tendons", tissue="tendon", mesh=tube,
                            translation=line[:, i].copy(), rotation=rotation, scale=scale,
                            side=side, joint=joint, muscle=muscle, segment=segment,
                            values=values, region=regions[k]))
    return [p for row in rows for p in row]


def _side_of(bone: str) -> str:
    low = bone.lower()
    if low.startswith(("l", "left")) and not low.startswith(("low", "lowerback")):
        return "left"
    if low.startswith(("r", "right")) and not low.startswith("root"):
        return "right"
    return ""


def layered_muscle_states(skeleton: Skeleton, poses: Poses, times_s: np.ndarray, *,
                          activation: dict[str, float] | None = None,
                          anatomy: AnatomyPoses | None = None,
                          table: MuscleTable | None = None) -> MuscleStates:
    """Muscle states on already computed poses (metres): anatomy calibrated to the subject
    (``anatomy``, computed here when not given), its anatomical rest pose, then the muscle
    model (the poses' feet give the gait cues of the activation) with ``table`` (default:
    the package's muscle table)."""
    from ..anatomy import anatomical_rest_pose, pose_anatomy
    from ..muscles import compute_muscle_states
    from ..muscles.gait import feet_from_poses

    anatomy = anatomy if anatomy is not None else pose_anatomy(skeleton, poses)
    rest = anatomical_rest_pose(skeleton, anatomy.calibration)
    return compute_muscle_states(anatomy, rest, table, activation=activation, fps=poses.fps,
                                 times_s=times_s, frame_numbers=poses.frame_numbers,
                                 feet=feet_from_poses(poses))


def _skin(skeleton: Skeleton, poses: Poses, anatomy: AnatomyPoses, states: MuscleStates,
          muscles: MuscleTable | None, quality: str):
    """The subject's skin binding and its deformation over ``poses`` (metres)."""
    from ..skin import bind_skin, deform_skin
    # the anatomy used the default calibration, so the default-keyed binding (cached in
    # memory and on disk per subject) is the right one; a custom muscle table binds (and
    # caches in memory only) over that table
    binding = bind_skin(skeleton, table=muscles)
    return binding, deform_skin(binding, poses, anatomy=anatomy, states=states,
                                quality=quality)


def build_scene(skeleton: Skeleton, motion: Motion, *, layers: Iterable[str] = PART_LAYERS,
                frames: slice | None = None, times_s: np.ndarray | None = None,
                activation: dict[str, float] | None = None, title: str = "",
                bone_meshes: Mapping[str, Mesh] | None = None,
                skin_quality: str = "fast",
                muscles: MuscleTable | None = None) -> Scene:
    """The layered body for ``motion`` on ``skeleton``.

    Args:
        layers: which of :data:`~musclemotion.geometry.scene.LAYERS` to build (default:
            every part layer; the ``skin`` only when asked, it costs a bind and a
            deformation per frame).
        frames: 0-based half-open slice of mocap frames to keep (before resampling).
        times_s: if given, sample the (selected) take at these times, seconds from its first
            frame, by interpolating poses (e.g. a 30 fps video of a 120 fps take).
        activation: per-muscle activation overrides in [0, 1] (muscle name -> value).
        title: name of the take, for overlays.
        bone_meshes: external anatomical bone meshes (e.g. OBJ files read with
            :func:`~musclemotion.geometry.obj.load_obj`) by bone name, each the RIGHT bone at
            model size in its anatomical frame (see
            :func:`~musclemotion.geometry.bones.bone_meshes`); sized and mirrored per side.
        skin_quality: ``"fast"`` or ``"high"`` (joint and contact correction), for the
            ``skin`` layer (:func:`musclemotion.skin.deform_skin`).
        muscles: the muscle table (default the package's; e.g. ``table.only(
            table.in_regions(["legs"]))`` for the leg muscles alone).
    Returns:
        A :class:`Scene` in metres, Y up.
    """
    layers = tuple(layers)
    unknown = set(layers) - set(LAYERS)
    if unknown:
        from ..errors import MusclemotionError
        raise MusclemotionError(f"unknown layer(s) {', '.join(sorted(unknown))}; "
                                f"choose from {', '.join(LAYERS)}")
    if frames is not None:
        motion = motion.select(frames)
    poses = forward_kinematics(skeleton, motion, units="m")
    if times_s is not None:
        poses = resample(poses, np.asarray(times_s, dtype=float))
        times = np.asarray(times_s, dtype=float)
    else:
        times = poses.times_s
    parts: list[Part] = []
    if "skeleton" in layers:
        parts += stick_parts(poses)
    anatomy = None
    states = None
    if {"bones", "muscles", "tendons", "skin"} & set(layers):
        from ..anatomy import pose_anatomy
        anatomy = pose_anatomy(skeleton, poses)
    if {"muscles", "tendons", "skin"} & set(layers):   # the skin bulges with the muscles
        states = layered_muscle_states(skeleton, poses, times, activation=activation,
                                       anatomy=anatomy, table=muscles)
    skin_job = None
    if "skin" in layers:
        # the skin deforms in a second thread while the parts are made here: its big
        # array operations run without the GIL, so the two overlap on two cores
        from concurrent.futures import ThreadPoolExecutor
        pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="skin")
        skin_job = pool.submit(_skin, skeleton, poses, anatomy, states, muscles, skin_quality)
        pool.shutdown(wait=False)
    if "bones" in layers:
        from .bones import bone_parts
        parts += bone_parts(skeleton, poses, anatomy, model_meshes=bone_meshes)
    if states is not None:
        parts += muscle_parts(states, layers, poses)
    skin = binding = None
    if skin_job is not None:
        binding, skin = skin_job.result()
    return Scene(parts=tuple(parts), times_s=times, fps=motion.fps,
                 joint_names=poses.joint_names, joint_parents=poses.parents,
                 joint_positions=poses.ends, joint_starts=poses.starts,
                 joint_rotations=poses.rotations, frame_numbers=poses.frame_numbers,
                 title=title or (motion.source or ""), muscle_states=states,
                 skin=skin, skin_binding=binding)
