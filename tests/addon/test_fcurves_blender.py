"""The numpy F-curves (motionmae_core.motion.fcurves) against Blender's own."""

from __future__ import annotations

import numpy as np
import pytest

from motionmae_core.motion import fcurves


@pytest.fixture
def blender_bezier(empty_blend):
    from blender_addon import bezier_baseline

    action = empty_blend.data.actions.new("fcurves test")
    try:
        curves = bezier_baseline._fcurve_collection(action)
        yield lambda values, keyed: bezier_baseline._bezier_curves(values, keyed, curves)
    finally:
        empty_blend.data.actions.remove(action)


def test_auto_clamped_bezier_matches_blenders_on_mocap_like_curves(blender_bezier):
    generator = np.random.default_rng(5)
    frames = np.arange(90)
    # smooth swings, a plateau (flat keys), a sharp dip and noise: every branch of the handles' clamping
    values = np.stack(
        [
            np.sin(frames / 7.0) + 0.05 * generator.standard_normal(90),
            np.where(frames < 40, 0.3, 0.3 + 0.01 * np.maximum(frames - 40, 0) ** 1.5),
            np.abs(frames - 45) / 45.0 + 0.2 * np.cos(frames / 3.0),
        ],
        axis=-1,
    )
    for keyed in (frames % 5 == 0, frames % 10 == 3, np.isin(frames, [2, 3, 9, 30, 31, 60, 88])):
        expected = blender_bezier(values, keyed)
        actual = fcurves.bezier_through_keys(values, keyed)
        # Blender keeps its curves in 32-bit floats
        np.testing.assert_allclose(actual, expected, atol=2e-5 * np.abs(values).max())


def test_a_single_key_holds_its_value(blender_bezier):
    values = np.linspace(0.0, 1.0, 12)[:, None]
    keyed = np.arange(12) == 4
    np.testing.assert_allclose(fcurves.bezier_through_keys(values, keyed), blender_bezier(values, keyed), atol=1e-6)
    np.testing.assert_allclose(fcurves.bezier_through_keys(values, keyed), np.full((12, 1), values[4, 0]))
