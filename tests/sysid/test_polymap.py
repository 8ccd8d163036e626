import numpy as np
import pytest
from scipy.signal import lfilter

from fusion_svc.errors import ConfigError
from fusion_svc.sysid.polymap import PolynomialMap, hammerstein_poly
from tests.sysid.conftest import A_TRUE, B_TRUE, C_TRUE

TRUE_MAP = PolynomialMap(
    alpha=(1.0, 0.3, -0.1), center_mA=100.0, scale_mA=50.0, range_mA=(50.0, 150.0)
)


def _data(noise: float, seed: int = 5) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.Generator(np.random.PCG64(seed))
    u = rng.uniform(50.0, 150.0, 4000)
    v = TRUE_MAP.apply(u)
    y = lfilter(B_TRUE, A_TRUE, v - v.mean()) + noise * lfilter(
        C_TRUE, A_TRUE, rng.standard_normal(u.size)
    )
    return u, y


def test_map_by_hand_and_its_inverse():
    # z = (u − 100)/50: u = 150 → z = 1, v = 100 + 50 (1 + 0.3 − 0.1) = 160; f' > 0 on z ∈ [−1, 1]
    assert TRUE_MAP.apply(150.0) == pytest.approx(160.0)
    assert TRUE_MAP.apply(100.0) == pytest.approx(100.0)
    assert TRUE_MAP.is_monotone()
    u = np.array([60.0, 99.0, 140.0])
    np.testing.assert_allclose(TRUE_MAP.inverse(TRUE_MAP.apply(u)), u, atol=1e-2)
    bent = PolynomialMap(alpha=(1.0, 0.0, -2.0), center_mA=100, scale_mA=50, range_mA=(50, 150))
    with pytest.raises(ValueError, match="not increasing"):
        bent.inverse(100.0)
    with pytest.raises(ConfigError, match="alpha"):
        PolynomialMap(alpha=(2.0,), center_mA=0, scale_mA=1, range_mA=(0, 1))


def test_noise_free_recovery_of_map_and_linear_part():
    u, y = _data(noise=0.0)
    m = hammerstein_poly(u - u.mean(), y, 2, u_offset=float(u.mean()), degree=3, sweeps=6)
    scale = m.nonlinearity.f.scale_mA
    # the fitted map is the true one re-expressed around the data's own centre and scale:
    # compare the maps themselves (up to the gain B carries, fixed by α_1 = 1 in both)
    grid = np.linspace(55.0, 145.0, 7)
    fit = m.nonlinearity.f.apply(grid)
    true = TRUE_MAP.apply(grid)
    slope_fit, slope_true = np.gradient(fit, grid), np.gradient(true, grid)
    np.testing.assert_allclose(slope_fit / slope_fit[3], slope_true / slope_true[3], rtol=1e-9)
    np.testing.assert_allclose(
        np.sort_complex(m.poles()), np.sort_complex(np.roots(A_TRUE)), rtol=1e-12
    )
    assert scale > 0 and m.n_params == 3 * 2 + 2


def test_noisy_recovery_within_bounds_and_degree_check():
    u, y = _data(noise=0.3)
    m = hammerstein_poly(u - u.mean(), y, 2, u_offset=float(u.mean()))
    grid = np.linspace(55.0, 145.0, 7)
    s_fit = np.gradient(m.nonlinearity.f.apply(grid), grid)
    s_true = np.gradient(TRUE_MAP.apply(grid), grid)
    np.testing.assert_allclose(s_fit / s_fit[3], s_true / s_true[3], rtol=0.05)
    np.testing.assert_allclose(
        np.sort_complex(m.poles()), np.sort_complex(np.roots(A_TRUE)), rtol=0.01
    )
    with pytest.raises(ConfigError, match="--poly-degree"):
        hammerstein_poly(u, y, 2, degree=9)


def test_fit_table_and_model_file_carry_the_polynomial_map(tmp_path):
    from fusion_svc.model import load_model
    from fusion_svc.sysid.fit import fit_table
    from fusion_svc.sysid.report import write_fit

    u, y = _data(noise=0.05)
    r = fit_table(u, y, ts=0.048, orders=[2], structures=["hammerstein-poly"], poly_degree=3)
    write_fit(tmp_path, r, y_unit="m", source="synthetic", plots=False)
    text = (tmp_path / "model.toml").read_text()
    assert 'input_map = "polynomial"' in text and "input_map_alpha = [1.0, " in text
    m = load_model(tmp_path / "model.toml")  # the linear part loads; the map is plain keys
    assert m.order == 2 and m.input_nonlinearity is None
