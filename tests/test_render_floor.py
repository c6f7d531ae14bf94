"""The floor: a grid that stays put in the world, fog towards the horizon, and a contact
shadow that only darkens the floor under the subject."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from musclemotion.acclaim import read_amc, read_asf
from musclemotion.geometry.build import build_scene
from musclemotion.render.gl import GLRenderer
from musclemotion.render.video import RenderOptions, SceneFrames
from musclemotion.sample import sample_paths

W, H = 320, 180


@pytest.fixture(scope="module")
def frames():
    asf, amc = sample_paths()
    sk = read_asf(asf)
    scene = build_scene(sk, read_amc(amc, sk).select(slice(0, 3)), layers=("bones",))
    return SceneFrames(scene, RenderOptions(width=W, height=H, aa="none", overlay=False))


def _draw(frames, **change) -> np.ndarray:
    r = GLRenderer(W, H, aa="none")
    try:
        r.load_meshes(frames.meshes)
        inp = dataclasses.replace(frames.frame(0), **change)
        return r.draw(inp).astype(int)
    finally:
        r.close()


def test_shadow_only_darkens_and_lies_under_the_subject(frames):
    lit = _draw(frames)
    no_shadow = _draw(frames, casters=np.zeros((0, 4)))
    diff = no_shadow.sum(-1) - lit.sum(-1)
    assert diff.min() >= -3                      # nothing brighter (rounding aside)
    dark = np.argwhere(diff > 15)
    assert len(dark) > 50                        # a visible shadow
    rows, cols = dark[:, 0], dark[:, 1]
    assert rows.min() > H * 0.5                  # on the floor, below the horizon
    assert abs(np.median(cols) - W / 2) < W * 0.2   # under the subject, who is centred


def test_grid_lines_and_fog(frames):
    empty = _draw(frames, instances=tuple(np.zeros((0, inst.shape[1]), np.float32)
                                           for inst in frames.frame(0).instances),
                  casters=np.zeros((0, 4)))
    row = empty[int(H * 0.85), :, :].sum(-1)     # a row of floor near the camera
    # grid lines crossing the row: separate runs of pixels darker than the floor
    dark = row < np.median(row) - 10
    crossings = np.count_nonzero(dark[1:] & ~dark[:-1]) + int(dark[0])
    assert crossings >= 3
    # anti-aliased: a line's edge pixels are partly covered, so the darkening takes many
    # levels (aliased one-pixel lines would give two: the minor and the major lines')
    levels = np.unique((np.median(row) - row)[dark])
    assert len(levels) >= 6
    # fog: the floor fades into the background towards the horizon
    bg = empty[2, W // 2].sum()
    near = np.median(empty[int(H * 0.9), :, :].sum(-1))
    far = np.median(empty[int(H * 0.5) + 3, :, :].sum(-1))
    assert abs(far - bg) < abs(near - bg)


def test_shadow_texels_equal_the_blobs_summed_texel_by_texel():
    """The separable product equals each caster's Gaussian evaluated at every texel centre
    over its square of reach and summed (an independent, direct [T, T, K] sum)."""
    from musclemotion.render.gl import SHADOW_MIN, shadow_reach, shadow_texels
    rng = np.random.default_rng(3)
    k = 31
    c = np.column_stack([rng.uniform(-0.8, 0.8, k), rng.uniform(0.0, 1.7, k),
                         rng.uniform(-0.5, 0.5, k), np.full(k, 0.07)]).astype(np.float32)
    c[0, 1] = 40.0                                 # too high to cast a visible shadow
    floor_y, t = 0.02, 64
    rect = (-1.2, -0.9, 1 / 2.4, 1 / 1.8)
    got = shadow_texels(c, floor_y, rect, texels=t)
    centre = (np.arange(t) + 0.5) / t
    x = rect[0] + centre / rect[2]
    z = rect[1] + centre / rect[3]
    X, Z = np.meshgrid(x, z)                       # [z, x], as the texture's rows
    h = np.maximum(c[:, 1].astype(float) - floor_y, 0.0)
    r = c[:, 3] + 0.25 * h
    strength = 0.3 * np.exp(-1.8 * h)
    reach = shadow_reach(c, floor_y)
    dx = X[..., None] - c[:, 0]
    dz = Z[..., None] - c[:, 2]
    inside = (np.abs(dx) < reach) & (np.abs(dz) < reach)
    want = (strength * np.exp(-(dx ** 2 + dz ** 2) / r ** 2) * inside).sum(-1)
    assert got.shape == (t, t) and got.dtype == np.float32
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6)
    assert want.max() > 0.2                        # the casters near the floor do show
    assert reach[0] == 0 and strength[0] < SHADOW_MIN
