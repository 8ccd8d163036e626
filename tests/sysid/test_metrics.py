import math

import numpy as np
import pytest

from fusion_svc.model import PUBLISHED
from fusion_svc.sysid.metrics import fit_percent, fpe, motion_agreement, mse, score
from fusion_svc.sysid.polymodel import PolyModel


def test_mse_hand_computed():
    assert mse([1, 2, 3, 4], [1, 2, 3, 5]) == 0.25


def test_fit_percent_hand_computed():
    # ‖y − ŷ‖ = 1, ‖y − ȳ‖ = √5  →  100 (1 − 1/√5) = 55.2786…
    assert fit_percent([1, 2, 3, 4], [1, 2, 3, 5]) == pytest.approx(100 * (1 - 1 / math.sqrt(5)))
    assert fit_percent([1, 2, 3], [1, 2, 3]) == 100.0
    assert fit_percent([1, 2, 3], [2, 2, 2]) == 0.0
    assert fit_percent([1, 2, 3], [np.nan, 2, 3]) == -math.inf


def test_fit_of_constant_output_is_refused():
    with pytest.raises(ValueError, match="y is constant"):
        fit_percent([2, 2, 2], [1, 2, 3])


def test_fpe_hand_computed():
    assert fpe(2.0, 2, 10) == pytest.approx(2.0 * 1.2 / 0.8)
    with pytest.raises(ValueError, match="expected 0 <= d < N, found d=10, N=10"):
        fpe(1.0, 10, 10)


def test_score_of_an_fir_model_by_hand():
    # y(k) = u(k−1) exactly; the model y = 0.5 u(k−1) errs by 0.5 u(k−1)
    u = np.array([1.0, -1.0, 2.0, 0.0, 1.0, -2.0])
    y = np.r_[0.0, u[:-1]]
    m = PolyModel(
        a=np.array([1.0, 0.0]),
        b=np.array([0.0, 0.5]),
        c=np.array([1.0, 0.0]),
        structure="arx",
        noise_var=0.0,
        n_params=1,
    )
    s, yp, ys = score(m, u, y, skip=1)
    e = y[1:] - 0.5 * u[:-1]
    assert s.mse == pytest.approx(np.mean(e**2))
    assert s.fit_1step == pytest.approx(
        100 * (1 - np.linalg.norm(e) / np.linalg.norm(y[1:] - y[1:].mean()))
    )
    assert s.fpe == pytest.approx(s.mse * (1 + 1 / 5) / (1 - 1 / 5))
    np.testing.assert_allclose(yp, ys)  # C = A = 1: prediction is simulation


def test_motion_agreement_of_the_plant_the_model_describes_is_perfect():
    """The simulated bladder (its own implementation of the published model, inside the
    valve's working band) against the model: the delay conventions agree."""
    from fusion_svc.sim.plant import BladderPlant, PlantState

    plant = BladderPlant()
    u = 100.0 + 40.0 * np.tile(np.r_[np.ones(300), -np.ones(300)], 7)  # mean exactly 100
    x0 = plant.model.steady_state(u[0])  # at rest with the first input
    s, depth = PlantState(x0, plant.depth(x0), u[0]), []
    for v in u:
        depth.append(s.depth_mm)
        s = plant.step(s, v)
    rows = motion_agreement(PUBLISHED, u, np.array(depth), horizons=(5, 42))
    assert [r["horizon_s"] for r in rows] == [0.24, 2.016]
    for r in rows:
        assert r["correlation"] == pytest.approx(1.0, abs=1e-9)
        assert r["std_ratio_model_vs_measured"] == pytest.approx(1.0, abs=1e-9)
    shifted = motion_agreement(PUBLISHED, u[1:], np.array(depth)[:-1], horizons=(5,))
    assert shifted[0]["correlation"] < 1.0 - 1e-6  # one sample off is seen (≈ 1 − 1e-4)


def test_motion_agreement_of_unrelated_motion_is_near_zero():
    rng = np.random.default_rng(3)
    u = 100.0 + 40.0 * np.sign(np.sin(np.arange(6000) / 300.0))
    y = 700.0 + np.cumsum(rng.standard_normal(6000)) * 0.05  # a wandering head, u ignored
    (r,) = motion_agreement(PUBLISHED, u, y, horizons=(21,), start=1000)
    assert abs(r["correlation"]) < 0.15


def test_motion_agreement_checks_its_input():
    with pytest.raises(ValueError, match="one length"):
        motion_agreement(PUBLISHED, np.zeros(10), np.zeros(11))
    with pytest.raises(ValueError, match="horizon 50 does not fit"):
        motion_agreement(PUBLISHED, np.zeros(40), np.zeros(40), horizons=(50,))
    with pytest.raises(ValueError, match="start must be in 0..39, found 40"):
        motion_agreement(PUBLISHED, np.zeros(40), np.zeros(40), start=40)
    from dataclasses import replace

    from fusion_svc.model import DeadBandSaturation

    hammerstein = replace(PUBLISHED, input_nonlinearity=DeadBandSaturation(60.0, 190.0, 0.0))
    with pytest.raises(ValueError, match="input nonlinearity"):
        motion_agreement(hammerstein, np.arange(40.0), np.arange(40.0), horizons=(5,))
    with pytest.raises(ValueError, match="the model does not move"):
        motion_agreement(PUBLISHED, np.zeros(40), np.arange(40.0), horizons=(5,))
