import numpy as np
import pytest

from fusion_svc.errors import ConfigError
from fusion_svc.sysid.arx import arx, lagged

from .conftest import A_TRUE, B_TRUE


def test_lagged_rows_are_past_values():
    x = np.arange(6.0)
    np.testing.assert_array_equal(lagged(x, 2, 2), [[1, 0], [2, 1], [3, 2], [4, 3]])


def test_noise_free_recovery_is_exact(noise_free):
    u, y = noise_free
    m = arx(u, y, 2)
    np.testing.assert_allclose(m.a, A_TRUE, atol=1e-12)
    np.testing.assert_allclose(m.b, B_TRUE, atol=1e-12)
    assert m.noise_var < 1e-25 and m.n_params == 4


def test_noisy_arx_recovery_within_bounds(arx_data):
    # equation-error noise: least squares is consistent; N = 4000, σ_e = 0.3 → σ(θ̂) ≈ 0.005
    u, y = arx_data
    m = arx(u, y, 2)
    np.testing.assert_allclose(m.a, A_TRUE, atol=0.02)
    np.testing.assert_allclose(m.b, B_TRUE, atol=0.02)
    assert m.noise_var == pytest.approx(0.09, rel=0.1)


def test_higher_order_contains_the_true_system(noise_free):
    u, y = noise_free
    m = arx(u, y, 4)
    # over-parameterised: the true poles are among the estimate's (the rest cancel with zeros)
    for p in np.roots(A_TRUE):
        assert np.min(np.abs(m.poles() - p)) < 1e-6
    assert m.dc_gain() == pytest.approx(B_TRUE.sum() / A_TRUE.sum(), rel=1e-9)


@pytest.mark.parametrize(
    "n, match", [(0, "order: expected an integer >= 1"), (400, "too few")], ids=["zero", "too-high"]
)
def test_bad_order(noise_free, n, match):
    u, y = noise_free
    with pytest.raises(ConfigError, match=match):
        arx(u[:1000], y[:1000], n)


def test_length_mismatch(noise_free):
    u, y = noise_free
    with pytest.raises(ConfigError, match="same length, found 4000 and 3999"):
        arx(u, y[:-1], 2)
