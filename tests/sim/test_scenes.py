"""Tests of the scripted sim sequences (fusion_svc/sim/scenes.py)."""

import numpy as np
import pytest

from fusion_svc.config import Config
from fusion_svc.sim.camera import SimCamera
from fusion_svc.sim.scenes import (
    HARD_SEQUENCES,
    SEQUENCES,
    Effects,
    apply_effects,
    render_sequence,
    sequence_step,
)

CFG = Config()


def test_every_hard_sequence_exists_and_hard_has_every_effect():
    assert set(HARD_SEQUENCES) <= set(SEQUENCES)
    steps = [sequence_step("hard", k) for k in range(300)]
    assert any(fx.frozen for _, fx in steps) and not all(fx.frozen for _, fx in steps)
    assert all(fx.blur_sigma_px > 0 and fx.noise_sigma > 0 and fx.occlusion > 0 for _, fx in steps)
    assert max(abs(p.roll_deg) for p, _ in steps) > 3.0
    assert max(abs(p.lateral_mm) for p, _ in steps) > 15.0
    assert np.ptp([fx.gain for _, fx in steps]) > 0.4
    with pytest.raises(ValueError, match="sequence: expected one of"):
        sequence_step("nope", 0)


def test_frozen_frames_repeat_the_previous_frame():
    cam = SimCamera("xbox360", CFG.tracker.sensors["xbox360"], CFG.sim)
    frames = list(render_sequence(cam, "frozen", 46, np.random.default_rng(0)))
    assert frames[40] is frames[39] and frames[44] is frames[39]
    assert frames[45] is not frames[44]
    assert not np.array_equal(frames[38].depth_mm, frames[39].depth_mm)


def test_effects_change_the_image_where_they_should():
    img = np.full((100, 100, 3), 100, np.uint8)
    rng = np.random.default_rng(0)
    assert apply_effects(img, (20, 20, 40, 40), Effects(), rng) is img
    lit = apply_effects(img, (20, 20, 40, 40), Effects(gain=1.5, bias=10), rng)
    assert lit[0, 0, 0] == 160 and img[0, 0, 0] == 100
    occ = apply_effects(img, (20, 20, 40, 40), Effects(occlusion=0.25), rng)
    assert occ[50, 25].tolist() != [100, 100, 100]  # lower left of the face: covered
    assert occ[25, 50].tolist() == [100, 100, 100]  # upper part (the eyes): untouched
    noisy = apply_effects(img, (20, 20, 40, 40), Effects(noise_sigma=8.0), rng)
    assert 6.0 < noisy.astype(float).std() < 10.0
