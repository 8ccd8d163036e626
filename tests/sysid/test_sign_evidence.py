"""The sign evidence of the closed-loop runs: synthetic, and on the real runs (skips without)."""

from __future__ import annotations

import numpy as np

from fusion_svc.sysid.multirun import Run
from fusion_svc.sysid.runs_io import load_closed_loop
from fusion_svc.sysid.sign_evidence import sign_evidence
from tests.conftest import shared_data


def _run(gain: float) -> Run:
    t = np.arange(600) / 6.0
    u = np.where(t < 5.0, 0.0, 170.0)
    y = 680.0 + gain * u * (1 - np.exp(-np.clip(t - 5.0, 0, None) / 8.0))
    y = y + 0.1 * np.sin(t)  # something for the steady-state correlation
    return Run(f"g{gain}", u + 0.01 * np.cos(t), y, 1 / 6)


def test_start_gain_has_the_plants_sign() -> None:
    ev = sign_evidence([_run(0.08), _run(-0.4)])
    assert ev["runs"]["g0.08"]["start_gain_mm_per_mA"] > 0
    assert ev["runs"]["g-0.4"]["start_gain_mm_per_mA"] < 0
    assert ev["positive_start_gain_runs"] == 1


def test_real_runs_say_positive() -> None:
    runs = load_closed_loop(shared_data("closed_loop"))
    assert len(runs) == 8 and all(r.u[0] <= 60.0 for r in runs)  # row 0 dropped
    ev = sign_evidence(runs)
    assert ev["positive_start_gain_runs"] == 8
    assert ev["median"]["steady_du_dy_mA_per_mm"] < 0
