"""The published LQG: gains against python-control, filter vs predictor form, tracking."""

from __future__ import annotations

import control
import numpy as np
import pytest

from fusion_svc.central.control.lqg import LQGController, LQGState, load_controller_model
from fusion_svc.errors import ConfigError
from fusion_svc.model import PUBLISHED, LinearModel

M_ = PUBLISHED


def test_lqr_gain_is_control_dlqr():
    c = LQGController()
    K, _, E = control.dlqr(M_.A, M_.B, 1.0566 * np.eye(2), 0.058006)
    np.testing.assert_allclose(c.K, K, rtol=1e-12)
    np.testing.assert_allclose(np.sort_complex(c.closed_loop_poles), np.sort_complex(E))
    np.testing.assert_allclose(c.closed_loop_poles, np.linalg.eigvals(M_.A - M_.B @ c.K))


def test_published_design_barely_moves_the_poles():
    # documents the published weights (y in metres): the LQR gain is tiny
    c = LQGController()
    assert np.max(np.abs(c.K)) < 1.0  # mA per metre
    np.testing.assert_allclose(
        np.abs(c.closed_loop_poles), np.abs(np.linalg.eigvals(M_.A)), atol=1e-6
    )


def test_filter_gain_and_dlqe_predictor_gain():
    c = LQGController()
    L, P, E = control.dlqe(M_.A, np.eye(2), M_.C, 0.4511 * np.eye(2), 0.01)
    np.testing.assert_allclose(c.P_pred, P)
    M_hand = P @ M_.C.T / ((M_.C @ P @ M_.C.T).item() + 0.01)
    np.testing.assert_allclose(c.M, M_hand)
    np.testing.assert_allclose(M_.A @ c.M, L, rtol=1e-10)  # dlqe's gain is the predictor A·M
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(M_.A - L @ M_.C)), np.sort_complex(c.estimator_poles)
    )
    # P is the a-priori covariance: it solves P = A (P − M C P) Aᵀ + Qe
    Pf = P - c.M @ M_.C @ P
    np.testing.assert_allclose(M_.A @ Pf @ M_.A.T + 0.4511 * np.eye(2), P, rtol=1e-9)


def test_depth_offset_from_the_operating_point():
    c = LQGController(op_depth_mm=700.0, op_current_mA=100.0)
    assert c.y0_mm == pytest.approx(700.0 - 1000.0 * M_.dc_gain_m_per_mA * 100.0)
    x_ss, u_ss = c.target(700.0)
    assert u_ss == pytest.approx(100.0)
    np.testing.assert_allclose(M_.A @ x_ss + M_.B[:, 0] * u_ss, x_ss, atol=1e-15)
    assert c.y0_mm + 1000 * (M_.C @ x_ss).item() == pytest.approx(700.0)


def test_first_step_is_bumpless_and_needs_a_measurement():
    c = LQGController()
    with pytest.raises(ValueError, match="first LQG step"):
        c.step(c.initial_state(), None, 700.0)
    out = c.step(c.initial_state(), 700.0, 700.0)
    assert out.u_mA == pytest.approx(100.0)
    assert out.y_hat_mm == pytest.approx(700.0)


def _closed_loop(c: LQGController, ref_mm: float, steps: int, y_start_mm: float = 700.0):
    """The LQG on the exact linear plant; returns the depth trajectory, mm."""
    _, u0 = c.target(y_start_mm)
    xp = M_.steady_state(u0)
    st = c.initial_state()
    depth = []
    for _ in range(steps):
        y_mm = c.y0_mm + 1000.0 * (M_.C @ xp).item()
        depth.append(y_mm)
        out = c.step(st, y_mm, ref_mm)
        st = out.state
        xp = M_.A @ xp + M_.B[:, 0] * out.u_mA
    return np.array(depth)


def test_tracks_a_reference_on_the_linear_plant():
    c = LQGController()
    d = _closed_loop(c, 690.0, 2500)  # 120 s, ~15 open-loop time constants
    assert abs(d[-1] - 690.0) < 0.01
    assert np.max(np.abs(d[-200:] - 690.0)) < 0.02


def test_hold_runs_the_estimator_with_the_valves_closed():
    c = LQGController()
    st = c.step(c.initial_state(), 700.0, 700.0).state
    held = c.hold(st)
    np.testing.assert_allclose(held.x_pred, M_.A @ st.x_pred)
    assert held.u_prev_mA == 0.0
    assert c.hold(LQGState()) == LQGState()


def test_command_is_clipped_to_the_limits():
    c = LQGController(u_min_mA=-50.0, u_max_mA=150.0)
    out = c.step(c.initial_state(), 700.0, 600.0)  # 100 mm raise: u_ss ≈ 338 mA
    assert out.u_mA == 150.0
    assert out.state.u_prev_mA == 150.0


def test_model_from_a_file(tmp_path):
    from fusion_svc.model import save_model

    path = save_model(tmp_path / "model.toml", PUBLISHED)
    m = load_controller_model(str(path))
    np.testing.assert_allclose(LQGController(m).K, LQGController().K)
    assert load_controller_model("") is PUBLISHED


def test_model_identified_about_an_offset_uses_it():
    m = LinearModel(A=M_.A, B=M_.B, C=M_.C, ts=M_.ts, u_offset_mA=80.0, y_offset_m=0.69)
    c = LQGController(m)
    assert c.y0_mm == pytest.approx(690.0)
    assert c.step(c.initial_state(), 690.0, 690.0).u_mA == pytest.approx(80.0)


def test_bad_model_shapes_are_named():
    bad = LinearModel(A=np.eye(2), B=np.ones((3, 1)), C=np.ones((1, 2)), ts=0.048)
    with pytest.raises(ConfigError, match=r"B expected shape \(2, 1\), found \(3, 1\)"):
        LQGController(bad)
    with pytest.raises(ConfigError, match="lqr_r"):
        LQGController(lqr_r=0.0)


def test_central_designs_from_a_model_file(tmp_path):
    """`central --model model.toml` (issue #5): the file's model drives the LQG design."""
    import numpy as np

    from fusion_svc.central.loop import build_core
    from fusion_svc.config import Config
    from fusion_svc.model import PUBLISHED, save_model

    p = save_model(tmp_path / "model.toml", PUBLISHED)
    from_file = build_core(Config(), model_path=str(p), controller="paper-lqg").controller
    default = build_core(Config(), controller="paper-lqg").controller
    np.testing.assert_allclose(from_file.K, default.K, rtol=1e-12)
    np.testing.assert_allclose(from_file.M, default.M, rtol=1e-12)


def test_without_feedback_only_the_estimator_is_designed():
    """``feedback=False`` (what LQI uses) leaves out the LQR gain: on the published model with
    its time constants × 0.7 python-control's Riccati solver fails for the published weights,
    and a refit adopting that speed raised in central's tick (found on the bench's seed 104 of
    ``gain_x0.3_next``)."""
    from fusion_svc.model import slowed

    fast = slowed(M_, 0.7)  # (LQGController(fast) raises with python-control 0.10, no slycot)
    c = LQGController(fast, feedback=False)
    assert c.K is None and c.M.shape == (2, 1)
    assert c.describe()["K_mA_per_m"] is None
    with pytest.raises(ValueError, match="no control law"):
        c.step(c.initial_state(), 700.0, 700.0)
    from fusion_svc.central.control.lqi import LQIController

    assert LQIController(fast).K_z != 0.0  # LQI designs on it (its base without feedback)
