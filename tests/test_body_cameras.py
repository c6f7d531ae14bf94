"""The render's leg cameras (``legs``, ``left-leg``, ``right-leg``) on a real skeleton:
they frame the legs, from the stated side, closer than the whole-body camera."""

from __future__ import annotations

import numpy as np
import pytest

from musclemotion.acclaim import read_amc, read_asf
from musclemotion.errors import MusclemotionError
from musclemotion.geometry.build import build_scene
from musclemotion.render.camera import CAMERAS, camera_path
from musclemotion.sample import sample_paths

LEG = ("femur", "tibia", "foot", "toes")


def _pixel(point, eye, target, fov_y_deg, width=1280, height=720):
    """Pixel (column, row) of ``point`` seen by a pinhole camera at ``eye``."""
    f = target - eye
    f = f / np.linalg.norm(f)
    r = np.cross(f, [0.0, 1.0, 0.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = point - eye
    t = np.tan(np.radians(fov_y_deg) / 2)
    x, y, z = d @ r, d @ u, d @ f
    return (x / (z * t * width / height) + 1) / 2 * width, (1 - y / (z * t)) / 2 * height


@pytest.fixture(scope="module")
def scene():
    asf, amc = sample_paths()
    sk = read_asf(asf)
    return build_scene(sk, read_amc(amc, sk), layers=("skeleton",), frames=slice(0, 240, 4))


def test_leg_presets_are_cameras():
    assert {"legs", "left-leg", "right-leg"} <= set(CAMERAS)


@pytest.mark.parametrize("side", ["left", "right"])
def test_leg_camera_frames_its_leg_from_its_side(scene, side):
    cam = camera_path(scene, f"{side}-leg")
    body = camera_path(scene, "front")
    p = side[0]
    j = [scene.joint_names.index(p + b) for b in LEG]
    hip = scene.joint_starts[:, j[0]]
    leg = np.concatenate([hip[:, None], scene.joint_positions[:, j]], axis=1)   # [F, 5, 3]
    assert np.linalg.norm(cam.target - leg.mean(axis=1), axis=-1).max() < 0.1
    # the subject's left is +x in the sample's rest pose; the eye is on the leg's side
    left = scene.joint_starts[:, scene.joint_names.index("lfemur")] - \
        scene.joint_starts[:, scene.joint_names.index("rfemur")]
    sign = 1.0 if side == "left" else -1.0
    assert np.all(sign * np.einsum("fi,fi->f", cam.eye - cam.target, left) > 0)
    assert (np.linalg.norm(cam.eye - cam.target, axis=-1).max()
            < 0.9 * np.linalg.norm(body.eye - body.target, axis=-1).min())
    for k in range(0, scene.n_frames, 10):
        for q in leg[k]:
            c, r = _pixel(q, cam.eye[k], cam.target[k], cam.fov_y_deg)
            assert 0 < c < 1280 and 0 < r < 720


def test_legs_camera_sees_both_legs_from_the_front(scene):
    cam = camera_path(scene, "legs")
    feet = [scene.joint_names.index(n) for n in ("ltoes", "rtoes", "lfemur", "rfemur")]
    for k in range(0, scene.n_frames, 10):
        for j in feet:
            c, r = _pixel(scene.joint_positions[k, j], cam.eye[k], cam.target[k],
                          cam.fov_y_deg)
            assert 0 < c < 1280 and 0 < r < 720
    # the head is not what it frames: it sits above the target by more than the knees do
    head = scene.joint_positions[:, scene.joint_names.index("head")]
    assert np.all(head[:, 1] - cam.target[:, 1] > 0.6)


def test_leg_camera_without_legs_is_a_clear_error(scene):
    from dataclasses import replace
    names = tuple(n if "femur" not in n else n.replace("femur", "thigh")
                  for n in scene.joint_names)
    with pytest.raises(MusclemotionError, match="left-leg camera needs"):
        camera_path(replace(scene, joint_names=names, parts=()), "left-leg")
