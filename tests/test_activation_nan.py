"""Activation of a take with missing (NaN) frames: the gap does not spread."""

from __future__ import annotations

import numpy as np

from musclemotion.muscles.activation import estimate_activation


def test_nan_frames_stay_local():
    fps = 120.0
    t = np.arange(600) / fps
    strain = np.column_stack([0.1 * np.sin(2 * np.pi * 0.7 * t), -0.05 * np.cos(3.0 * t)])
    gap = np.zeros(len(t), bool)
    gap[300:306] = True
    holed = strain.copy()
    holed[gap] = np.nan
    clean = estimate_activation(strain, fps)
    act = estimate_activation(holed, fps)
    assert np.isnan(act[gap]).all()
    assert np.isfinite(act[~gap]).all()
    assert ((act[~gap] >= 0) & (act[~gap] <= 1)).all()
    # far from the gap (> 8 smoothing sigmas, 2 filters) nothing changes
    far = np.abs(np.arange(len(t)) - 302.5) > 8 * 0.05 * fps
    np.testing.assert_allclose(act[far], clean[far], atol=1e-9)
    # beside the gap the values stay close to the clean ones (no NaN, no jump)
    near = ~gap & ~far
    assert np.max(np.abs(act[near] - clean[near])) < 0.05
