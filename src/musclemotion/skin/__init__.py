"""The skin: a body surface over the bones and muscles that bulges as they contract.

The layer sits above ``muscles`` and ``geometry`` and below the outputs (render, export,
view); it imports none of them.  The contract for every output::

    from musclemotion.skin import bind_skin, deform_skin, SkinBinding, SkinFrames

* ``bind_skin(skeleton, *, table=None, calibration=None) -> SkinBinding``: the MakeHuman
  base body (CC0 1.0, ``data/skin/NOTICE.md``) fitted to the subject's ASF bone lengths at
  its bind pose (the template's A-pose in ASF terms) and pushed out over its bones and
  muscles (>= 2 mm clearance).  Fields: ``joint_names`` (J ASF joint names, as in
  ``Poses.joint_names``), ``joint_index [J]`` (into ``Poses.joint_names``), ``joints
  [V, 4] uint16`` (into ``joint_names``), ``weights [V, 4] float32`` (rows sum to 1),
  ``bind_vertices_m [V, 3] float64`` (world metres at bind), ``faces [T, 3] int32``
  (counter-clockwise outward), ``uvs [V, 2] float32 | None``, ``bind_globals [J, 4, 4]``
  (each joint's global transform at bind: rotation = ``Poses.rotations[:, j]``,
  translation = ``Poses.starts[:, j]``, metres), ``inverse_bind [J, 4, 4]``
  (= ``inv(bind_globals)``).
* ``deform_skin(binding, poses, *, anatomy=None, states=None, quality="fast"|"high")
  -> SkinFrames``.  LBS is exactly ``x_lbs = sum_k w_k G_jk(t) @ inverse_bind_jk @ x_bind``
  with ``G_j(t) = [poses.rotations[:, j] | poses.starts[:, j]]`` in metres (what glTF
  plays), then the muscle-driven correction, then (``"high"``) the joint correction.
  ``SkinFrames``: ``vertices_m [F, V, 3] float32`` (final), ``lbs_vertices_m [F, V, 3]
  float32``, ``normals [F, V, 3] float32``, ``faces [T, 3] int32`` and the property
  ``correction_mm [F, V]`` (signed normal component of final - LBS, millimetres).
"""

from .bind import SkinBinding, bind_pose, bind_skin, fit_vertices
from .deform import QUALITIES, SkinFrames, deform_skin, lbs, vertex_normals
from .template import Template, load_template

__all__ = ["QUALITIES", "SkinBinding", "SkinFrames", "Template", "bind_pose", "bind_skin",
           "deform_skin", "fit_vertices", "lbs", "load_template", "vertex_normals"]
