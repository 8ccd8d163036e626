"""What the runs allow: in-sample bounds, the late wander, the noise floor; the --doc part."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from fusion_svc.errors import ConfigError
from fusion_svc.sysid.fit_limits import camera_mean_std, fir_fit, fit_limits
from fusion_svc.sysid.multi_cli import DOC_BEGIN, DOC_END, replace_section
from fusion_svc.sysid.multirun import Run, fit_runs, simulate_run

A = np.array([1.0, -0.8])
B = np.array([0.0, 0.02])  # DC gain +0.1 mm/mA


def _run(seed: int, *, wander_mm: float = 0.0, n: int = 600) -> Run:
    """Steps of the current through y = 680 + B/A u, plus a slow wander the current does not
    cause (a random walk, ``wander_mm`` per √sample) and a little white noise."""
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(60, 160, n // 30), 30)
    y = 680.0 + lfilter(B, A, np.r_[np.full(200, u[0]), u])[200:]
    y += wander_mm * np.cumsum(rng.standard_normal(n)) + 0.01 * rng.standard_normal(n)
    return Run(f"run{seed}", u, y, 1 / 6)


def test_a_model_the_current_explains_scores_near_100() -> None:
    lim = fit_limits([_run(0), _run(1)], oe_orders=(1, 2), fir_s=5.0)
    for r in lim["per_run"].values():
        assert r["oe_in_sample"]["1"] > 90.0
        assert r["fir_in_sample"] > 90.0
        # the current moves all the run long here: an oracle that stops at late_s is no bound
        assert r["late_wander"] < r["best_in_sample"] - 30.0
        assert r["best_in_sample"] >= max(r["fir_in_sample"], *r["oe_in_sample"].values())
    assert lim["camera"] is None and "noise_floor" not in lim["median"]


def test_a_wander_the_current_does_not_cause_caps_every_bound() -> None:
    clean = fit_limits([_run(2)], oe_orders=(1,), fir_s=5.0)["median"]
    wander = fit_limits([_run(2, wander_mm=0.3)], oe_orders=(1,), fir_s=5.0)["median"]
    assert wander["best_in_sample"] < clean["best_in_sample"] - 20.0
    assert wander["fir_in_sample"] < clean["fir_in_sample"] - 20.0


def test_fir_fit_refuses_too_many_taps() -> None:
    with pytest.raises(ConfigError, match="expected 1..299 taps for run0, found 400"):
        fir_fit(_run(0), 400)


def test_camera_noise_floor_from_static_logs(tmp_path) -> None:
    rng = np.random.default_rng(5)
    np.savetxt(tmp_path / "xbox_raw_face_depth_mm.csv", 860 + 3.0 * rng.standard_normal(3000))
    np.savetxt(tmp_path / "v2_raw_face_depth_mm.csv", 651 + 3.0 * rng.standard_normal(3000))
    cam = camera_mean_std(tmp_path, 1.0 / 6.0)
    assert cam["width_samples"] == 5
    # white noise: a 5-sample mean has σ/√5; the Xbox's scaled by (690/860)², fused
    sx, sv = 3.0 * (690 / 860) ** 2 / np.sqrt(5), 3.0 / np.sqrt(5)
    want = (1 / (1 / sx**2 + 1 / sv**2)) ** 0.5
    assert abs(cam["fused_std_mm"] - want) < 0.15 * want
    lim = fit_limits([_run(0)], oe_orders=(1,), fir_s=5.0, static_logs=tmp_path, noise_avg_s=1 / 6)
    r = lim["per_run"]["run0"]
    assert r["noise_floor"] == pytest.approx(100 * (1 - cam["fused_std_mm"] / r["std_y_mm"]))
    assert camera_mean_std(tmp_path / "none", 1.0) is None


def test_simulate_run_with_a_given_offset_uses_nothing_of_the_run() -> None:
    run = _run(0)
    m = fit_runs([run], 1, structure="oe")
    ysim, m0 = simulate_run(m, run, offset_mm=600.0)
    yfree, _ = simulate_run(m, run, init_s=None)
    assert m0 == 0
    s = ysim - 600.0  # the model's own response: the whole-run offset is mean(y − s)
    assert np.allclose(yfree - s, np.mean(run.y - s))


def test_replace_section_keeps_the_page_and_refuses_missing_markers() -> None:
    page = f"# T\n\nbefore\n{DOC_BEGIN}\nold\n{DOC_END}\nafter\n"
    new = replace_section(page, "NEW TABLE\n")
    assert new.startswith("# T\n\nbefore\n") and new.endswith(f"{DOC_END}\nafter\n")
    assert "NEW TABLE" in new and "old" not in new
    assert replace_section(new, "NEW TABLE\n") == new  # idempotent
    with pytest.raises(ConfigError, match="expected one line"):
        replace_section("# T\nno markers\n", "x")
