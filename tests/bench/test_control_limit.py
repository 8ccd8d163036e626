"""``bench control-design --limit``: the PID loop, the recovery time, the searches' bounds."""

from __future__ import annotations

import numpy as np
import pytest

from fusion_svc.bench import control_limit as cl
from fusion_svc.bench.control_design_page import design_markdown
from fusion_svc.bench.control_linear import Loop, loop_matrices, lqi_from_config
from fusion_svc.bench.plants import make_plant
from fusion_svc.config import load_config

CFG = load_config(None)
TS = CFG.central.ts_s


def _simulated_recovery(loop: Loop, frac: float, horizon_s: float) -> float:
    """recovery_s by stepping the loop one period at a time (the reference)."""
    s, last = np.zeros(loop.A.shape[0]), 0.0
    for k in range(int(horizon_s / TS) + 1):
        if abs(float(loop.c_y @ s) + 1.0) > frac:
            last = (k + 1) * TS
        s = loop.A @ s + loop.b
    return round(last, 3)


def test_recovery_in_closed_form_equals_stepping_the_loop():
    for plant in ("nominal", "gain_x3"):
        loop = loop_matrices(lqi_from_config(CFG), make_plant(plant).model, None)
        for frac in (1 / 6, 1 / 70):
            assert cl.recovery_s(loop, TS, frac, 60.0) == _simulated_recovery(loop, frac, 60.0)


def test_a_pid_with_no_gain_is_the_plant_alone_and_never_recovers():
    plant = make_plant("nominal").model
    loop = cl.pid_loop(plant, (0.0, 0.0, 0.0, 0.3), TS, None)
    poles = np.linalg.eigvals(loop.A)
    for p in np.linalg.eigvals(plant.A):  # the plant's own poles are the loop's
        assert np.min(np.abs(poles - p)) < 1e-9
    # no command: the head's own move stays whole until the horizon
    assert cl.recovery_s(loop, TS, 0.5, 30.0) == pytest.approx(30.0, abs=TS)
    assert loop.d_u == 0.0  # no gain: noise never reaches the command


def test_a_pid_with_gain_corrects_the_heads_own_move():
    plant = make_plant("nominal").model
    loop = cl.pid_loop(plant, (1.0, 0.7, 15.0, 2.5), TS, None)
    assert max(abs(np.linalg.eigvals(loop.A))) < 1.0
    t6 = cl.recovery_s(loop, TS, 1 / 6)
    assert 0.0 < t6 < cl.recovery_s(loop, TS, 1 / 70) < cl.HORIZON_S
    # the proportional term acts at once: the first command is K_p per mm of noise
    assert loop.d_u == pytest.approx(1.0 + 0.7 * TS + 15.0 / (2.5 + TS))


def test_the_lqi_search_keeps_its_noise_bounds(monkeypatch):
    monkeypatch.setattr(
        cl, "LQI_GRID", {"r_u_mA2": (1.0, 0.01), "q_z_mm2s2": (0.1,), "kf_q_mm2": (1e-4,)}
    )
    row = cl.lqi_limit(CFG, "lag-free", noise_mm=0.3, noise_mA=20.0)
    assert row["found"] and row["tried"] == 4
    assert row["noise_rms_true_mm"] <= 0.3 and row["noise_rms_mA"] <= 20.0
    assert row["worst_ratio"] > 0 and set(row["per_plant"]) == {
        "nominal",
        "gain_x0.3",
        "gain_x3",
        "slow_x2",
    }
    assert "shift_s" in row["per_plant"]["nominal"]
    none = cl.lqi_limit(CFG, "lag-free", noise_mm=1e-6, noise_mA=20.0)
    assert none == {"family": "lqi", "fused": "lag-free", "tried": 4, "found": False}


def test_the_pid_search_keeps_its_noise_bounds_and_the_page_shows_it(monkeypatch):
    monkeypatch.setattr(cl, "PID_STARTS", ((1.0, 0.5, 5.0, 0.3),))
    monkeypatch.setattr(
        cl, "LQI_GRID", {"r_u_mA2": (1.0,), "q_z_mm2s2": (0.1,), "kf_q_mm2": (1e-4,)}
    )
    lim = cl.limit(CFG, bounds=((0.3, 20.0), (0.5, 80.0)))
    assert [(r["noise_bound"], r["family"], r["fused"]) for r in lim["rows"]] == [
        ([b, a], f, u)
        for b, a in ((0.3, 20.0), (0.5, 80.0))
        for f in ("lqi", "pid")
        for u in ("lag-free", "at rest")
    ]
    for r in lim["rows"]:
        mm, ma = r["noise_bound"]
        if r["found"]:
            assert r["noise_rms_true_mm"] <= mm * 1.001 and r["noise_rms_mA"] <= ma * 1.001
    assert lim["needed"]["gain_x0.3"]["within_s"] == 20.0
    doc = {
        "settings": {
            "plants": ["nominal", "gain_x0.3", "gain_x3", "slow_x2"],
            "fusion_q_mm2_s3": {"quiet": 0.02, "move": 30.0},
            "r_eff_mm2": 5.3,
            "cases": [],
        },
        "reachable": {},
        "rows": [],
        "limit": lim,
    }
    page = design_markdown(doc, source="x.json")
    assert "## The limit: the fastest feedback found" in page
    assert page.count(" | lqi | ") == 4 and page.count(" | pid | ") == 4
    assert "| 0.5 / 80 | pid | lag-free |" in page
