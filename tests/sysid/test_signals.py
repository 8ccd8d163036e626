import numpy as np
import pytest

from fusion_svc.errors import ConfigError
from fusion_svc.sysid.signals import SignalSpec, crest_factor, design, power_spectrum


def test_uniform_is_reproducible_bounded_and_clipped():
    a = design(SignalSpec(kind="uniform", n=5000, mean=100, amplitude=50, seed=7))
    b = design(SignalSpec(kind="uniform", n=5000, mean=100, amplitude=50, seed=7))
    np.testing.assert_array_equal(a, b)
    assert 50 <= a.min() < 51 and 149 < a.max() <= 150
    assert crest_factor(a) == pytest.approx(np.sqrt(3), rel=0.02)
    c = design(SignalSpec(kind="uniform", n=5000, mean=100, amplitude=150, clip=(0, 190)))
    assert c.min() == 0.0 and c.max() == 190.0


def test_prbs_is_an_mls_with_hold():
    x = design(SignalSpec(kind="prbs", n=2 * 31 * 3, register=5, hold=3, mean=100, amplitude=40))
    assert set(np.unique(x)) == {60.0, 140.0}
    bits = x[::3]
    np.testing.assert_array_equal(bits[:31], bits[31:62])  # period 2⁵ − 1
    assert np.sum(bits[:31] == 140.0) == 16  # an MLS has one more 1 than 0
    assert np.all(x.reshape(-1, 3) == x.reshape(-1, 3)[:, :1])
    assert crest_factor(x) == pytest.approx((1 + 1 / 31) / np.sqrt(1 - 1 / 31**2), rel=1e-9)


def test_sawtooth_ramps_over_the_range():
    x = design(SignalSpec(kind="sawtooth", n=20, period=10, mean=100, amplitude=45))
    np.testing.assert_allclose(x[:10], np.linspace(55, 145, 10))
    np.testing.assert_allclose(x[10:], x[:10])


def test_band_limit_removes_high_frequencies_keeps_amplitude():
    white = SignalSpec(kind="gaussian", n=8192, mean=100, amplitude=30, seed=3)
    low = SignalSpec(kind="gaussian", n=8192, mean=100, amplitude=30, seed=3, band_hz=1.0)
    f, p_white = power_spectrum(design(white), 0.048)
    _, p_low = power_spectrum(design(low), 0.048)
    high = f > 3.0
    assert np.mean(p_low[high]) < 1e-3 * np.mean(p_white[high])
    x = design(low)
    assert np.max(np.abs(x - 100)) == pytest.approx(30, rel=0.01)


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(kind="chirp"), "--kind: expected one of"),
        (dict(kind="prbs", register=40), "--register: expected 2..32"),
        (dict(kind="uniform", band_hz=20.0), "Nyquist"),
        (dict(kind="uniform", clip=(5.0, 1.0)), "--clip: expected LOW < HIGH"),
    ],
    ids=["kind", "register", "band", "clip"],
)
def test_bad_specs(kw, match):
    with pytest.raises(ConfigError, match=match):
        SignalSpec(n=100, **kw)


def test_band_limited_signal_has_no_edge_transient():
    # a periodic PRBS, filtered: two periods must be identical (the filter saw the pattern's
    # continuation, not an edge); a random one must not start at an extreme
    spec = SignalSpec(
        kind="prbs", n=2 * 127 * 4, register=7, hold=4, mean=100, amplitude=40, band_hz=0.5
    )
    x = design(spec)
    np.testing.assert_allclose(x[:508], x[508:], rtol=0, atol=1e-3)  # mA; was ~10 mA
    u = design(SignalSpec(kind="uniform", n=3000, mean=127.5, amplitude=57.5, band_hz=0.5, seed=1))
    assert abs(u[0] - 127.5) < 0.5 * 57.5 and abs(u[-1] - 127.5) < 0.5 * 57.5
    assert np.max(np.abs(u - 127.5)) == pytest.approx(57.5, rel=0.05)
