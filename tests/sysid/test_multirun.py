"""Several-run identification: offsets per run, closed-loop consistency, leave-one-run-out."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_svc.errors import ConfigError
from fusion_svc.model import DeadBandSaturation
from fusion_svc.sysid.multirun import Run, fit_runs, leave_one_out, simulate_run

#: a slow plant like the testbed's: y = o + B/A v,  DC gain +0.08 mm/mA
A = np.array([1.0, -1.4, 0.49])  # poles 0.7 (double)
B = np.array([0.0, 0.0072])
GAIN = float(B.sum() / A.sum())


def _closed_loop(seed: int, offset: float, *, n: int = 1500, noise: float = 0.05) -> Run:
    """The plant under a proportional controller (u depends on the noisy y: feedback), a
    moving set-point (the external excitation) and ARMAX noise ``C/A e``, C = 1 + 0.9 q⁻¹
    (coloured: what least squares mistakes for dynamics)."""
    rng = np.random.default_rng(seed)
    e = noise * rng.standard_normal(n)
    r = np.repeat(rng.uniform(-3, 3, n // 50 + 1), 50)[:n]
    d = np.zeros(n)  # y − offset
    u = np.zeros(n)
    for k in range(n):
        if k >= 2:
            d[k] = -A[1] * d[k - 1] - A[2] * d[k - 2] + B[1] * u[k - 1] + e[k] + 0.9 * e[k - 1]
        u[k] = 100.0 + 30.0 * r[k] - 5.0 * (d[k] - GAIN * 100.0)
    return Run(f"run{seed}", u, offset + d, 1 / 6)


@pytest.fixture(scope="module")
def runs() -> list[Run]:
    return [_closed_loop(s, 680.0 + 3 * s) for s in range(4)]


def test_offsets_are_per_run(runs: list[Run]) -> None:
    m = fit_runs(runs, 2, structure="armax", input_order=1)
    for i, r in enumerate(runs):
        assert m.offsets_mm[r.name] == pytest.approx(680.0 + 3 * i, abs=1.0)


def test_pem_is_consistent_in_closed_loop_where_arx_is_biased(runs: list[Run]) -> None:
    true = np.r_[A[1:], B[1]]

    def error(m) -> float:  # the parameters' error, b₁ scaled to the a's size
        return float(np.linalg.norm((np.r_[m.a[1:], m.b[1]] - true) / [1, 1, B[1]]))

    arx = fit_runs(runs, 2, structure="arx", input_order=1)
    pem = fit_runs(runs, 2, structure="armax", input_order=1)
    assert error(pem) < 0.03
    assert error(arx) > 3 * error(pem)


def test_leave_one_out_simulates_the_run_left_out(runs: list[Run]) -> None:
    scores = leave_one_out(runs, 2, structure="armax", input_order=1, init_s=None)
    assert [s.run for s in scores] == [r.name for r in runs]
    assert all(s.fit_sim > 65.0 for s in scores), [s.fit_sim for s in scores]


def test_simulate_run_fits_the_offset_only_on_its_start(runs: list[Run]) -> None:
    m = fit_runs(runs, 2, structure="oe", input_order=1)
    y_whole, m0 = simulate_run(m, runs[0], init_s=None)
    y_start, m5 = simulate_run(m, runs[0], init_s=5.0)
    assert (m0, m5) == (0, 30)
    shifted = Run("shifted", runs[0].u, runs[0].y + np.r_[np.zeros(30), np.full(1470, 5.0)], 1 / 6)
    y_shift, _ = simulate_run(m, shifted, init_s=5.0)
    np.testing.assert_allclose(y_shift, y_start)  # nothing after the first 5 s moves it


def test_hammerstein_input_map_is_applied(runs: list[Run]) -> None:
    nl = DeadBandSaturation(20.0, 400.0, 1.0)  # v = u - 20 above 20 mA: a shift only
    m = fit_runs(runs, 2, structure="oe", input_order=1, nonlinearity=nl)
    assert m.nonlinearity == nl
    np.testing.assert_allclose(m.input_of(np.array([10.0, 120.0])), [0.0, 100.0])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"structure": "bj"}, "structure: expected one of arx, armax, oe, found 'bj'"),
        ({"input_order": 3}, "input_order: expected 1..2, found 3"),
    ],
    ids=["structure", "input-order"],
)
def test_bad_arguments(runs: list[Run], kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        fit_runs(runs, 2, **kwargs)


def test_bad_runs() -> None:
    with pytest.raises(ConfigError, match="expected as many input as output samples"):
        Run("x", np.zeros(60), np.zeros(61), 0.1)
    with pytest.raises(ConfigError, match="expected finite samples"):
        Run("x", np.zeros(60), np.r_[np.zeros(59), np.nan], 0.1)
    r = _closed_loop(0, 680.0, n=200)
    with pytest.raises(ConfigError, match="expected at least 2 runs, found 1"):
        leave_one_out([r], 1)
