import numpy as np

from fusion_svc.sysid.armax import armax, hannan_rissanen

from .conftest import A_TRUE, B_TRUE, C_TRUE


def test_noise_free_recovery_is_exact(noise_free):
    u, y = noise_free
    m = armax(u, y, 2)
    np.testing.assert_allclose(m.a, A_TRUE, atol=1e-10)
    np.testing.assert_allclose(m.b, B_TRUE, atol=1e-10)


def test_noisy_recovery_within_bounds(armax_data):
    # N = 4000, σ_e = 0.3: the PEM estimate's standard deviation is ≈ 0.01 per coefficient
    u, y = armax_data
    m = armax(u, y, 2)
    np.testing.assert_allclose(m.a, A_TRUE, atol=0.03)
    np.testing.assert_allclose(m.b, B_TRUE, atol=0.03)
    np.testing.assert_allclose(m.c, C_TRUE, atol=0.06)
    assert abs(m.noise_var - 0.09) < 0.01
    assert np.all(np.abs(np.roots(m.c)) < 1.0)


def test_pem_improves_on_its_start(armax_data):
    u, y = armax_data
    theta0 = hannan_rissanen(u, y, 2)
    m = armax(u, y, 2)
    start = armax(u, y, 2, theta0=theta0, max_nfev=1)
    assert m.noise_var <= start.noise_var + 1e-15
