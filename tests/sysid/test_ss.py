import numpy as np
import pytest

from fusion_svc.errors import ConfigError
from fusion_svc.sysid.polymodel import PolyModel, predict
from fusion_svc.sysid.ss import hankel_singular_values, n4sid, ss_pem, ss_to_poly, subspace_data

from .conftest import A_TRUE, B_TRUE, C_TRUE


def test_n4sid_noise_free_poles_and_gain_exact(noise_free):
    u, y = noise_free
    data = subspace_data(u, y, horizon=8)
    m = n4sid(data, 2)
    np.testing.assert_allclose(
        np.sort_complex(m.poles()), np.sort_complex(np.roots(A_TRUE)), atol=1e-10
    )
    np.testing.assert_allclose(m.b, B_TRUE, atol=1e-10)


def test_hankel_singular_values_drop_after_the_order(noise_free):
    u, y = noise_free
    sv = hankel_singular_values(subspace_data(u, y, horizon=8))
    assert sv[1] > 1.0 and sv[2] < 1e-9 * sv[0]


def test_ss_pem_noisy_recovery_within_bounds(armax_data):
    u, y = armax_data
    m = ss_pem(subspace_data(u, y, horizon=8), 2)
    np.testing.assert_allclose(m.a, A_TRUE, atol=0.03)
    np.testing.assert_allclose(m.b, B_TRUE, atol=0.03)
    np.testing.assert_allclose(m.c, C_TRUE, atol=0.06)
    A, B, C, K = m.ss
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(A)), np.sort_complex(m.poles()), atol=1e-12
    )


def test_observer_form_round_trip():
    m = PolyModel(a=A_TRUE, b=B_TRUE, c=C_TRUE, structure="armax", noise_var=1.0, n_params=6)
    a, b, c = ss_to_poly(*m.to_ss())
    np.testing.assert_allclose(a, A_TRUE, atol=1e-14)
    np.testing.assert_allclose(b, B_TRUE, atol=1e-14)
    np.testing.assert_allclose(c, C_TRUE, atol=1e-14)


def test_innovations_form_predicts_like_the_polynomials(armax_data):
    u, y = armax_data
    m = PolyModel(a=A_TRUE, b=B_TRUE, c=C_TRUE, structure="armax", noise_var=1.0, n_params=6)
    A, B, C, K = m.to_ss()
    x = np.zeros(2)
    yhat = np.empty(200)
    for k in range(200):  # x̂(k+1) = A x̂ + B u + K (y − C x̂)
        yhat[k] = C[0] @ x
        x = A @ x + B[:, 0] * u[k] + K[:, 0] * (y[k] - yhat[k])
    np.testing.assert_allclose(yhat, predict(m, u[:200], y[:200]), atol=1e-10)


def test_order_above_horizon_is_refused(noise_free):
    u, y = noise_free
    with pytest.raises(ConfigError, match="n4sid order 9: expected 1..8"):
        n4sid(subspace_data(u, y, horizon=8), 9)
