import numpy as np
import pytest

from fusion_svc.errors import ConfigError
from fusion_svc.model import PUBLISHED, DeadBandSaturation, LinearModel, load_model, save_model


def _same(a: LinearModel, b: LinearModel) -> None:
    for key in ("A", "B", "C", "K"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    assert (a.ts, a.D, a.noise_var, a.u_offset_mA, a.y_offset_m, a.source) == (
        b.ts,
        b.D,
        b.noise_var,
        b.u_offset_mA,
        b.y_offset_m,
        b.source,
    )
    assert a.input_nonlinearity == b.input_nonlinearity


def test_round_trip_is_exact(tmp_path):
    m = LinearModel(
        A=PUBLISHED.A,
        B=PUBLISHED.B,
        C=PUBLISHED.C,
        ts=0.048,
        K=PUBLISHED.K,
        noise_var=1.234567890123e-6,
        u_offset_mA=81.325080037684,
        y_offset_m=0.6923574790955848,
        source='fgwn "run", rows 0..11781',
        input_nonlinearity=DeadBandSaturation(59.99160441, 190.0, 0.0391),
    )
    _same(load_model(save_model(tmp_path / "m.toml", m, extra={"order": 2})), m)
    _same(load_model(save_model(tmp_path / "p.toml", PUBLISHED)), PUBLISHED)
    assert load_model(tmp_path / "p.toml").dc_gain_m_per_mA == PUBLISHED.dc_gain_m_per_mA


def test_millimetre_files_are_converted_to_metres(tmp_path):
    p = tmp_path / "mm.toml"
    p.write_text(
        "ts = 0.048\nA = [[0.5]]\nB = [[2.0]]\nC = [[1.0]]\nK = [[0.3]]\n"
        'noise_var = 4.0\ny_offset = 700.0\n[units]\ny = "mm"\n'
    )
    m = load_model(p)
    assert m.C[0, 0] == pytest.approx(1e-3) and m.K[0, 0] == pytest.approx(300.0)
    assert m.noise_var == pytest.approx(4e-6) and m.y_offset_m == pytest.approx(0.7)
    assert m.dc_gain_m_per_mA == pytest.approx(4e-3)


@pytest.mark.parametrize(
    "text, match",
    [
        ("ts = 0.048\nB = [[1.0]]\nC = [[1.0]]\n", "missing key 'A'"),
        ("ts = 0.048\nA = [[0.5, 0.1]]\nB = [[1.0]]\nC = [[1.0]]\n", "A: expected a square"),
        (
            "ts = 0.048\nA = [[0.5]]\nB = [[1.0], [2.0]]\nC = [[1.0]]\n",
            r"B: expected shape \(1, 1\)",
        ),
        ("ts = -1\nA = [[0.5]]\nB = [[1.0]]\nC = [[1.0]]\n", "ts: expected a sample period > 0"),
        ('ts = 0.048\nA = [[0.5]]\nB = [[1.0]]\nC = [[1.0]]\n[units]\ny = "in"\n', "units.y"),
        (
            "ts = 0.048\nA = [[0.5]]\nB = [[1.0]]\nC = [[1.0]]\n[input_nonlinearity]\n"
            'kind = "dead_band_saturation"\ndead_band_mA = 80.0\nsaturation_mA = 50.0\n',
            "saturation_mA: expected a number > dead_band_mA",
        ),
        ("ts = [", "not valid TOML"),
    ],
    ids=["missing", "square", "shape", "ts", "units", "map", "toml"],
)
def test_bad_files_name_the_key(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_model(p)


def test_dead_band_map_and_its_inverse():
    f = DeadBandSaturation(dead_band_mA=60.0, saturation_mA=190.0, jump=0.0)
    np.testing.assert_array_equal(
        f.apply([0.0, 59.9, 60.0, 120.0, 250.0, -300.0]), [0.0, 0.0, 60.0, 120.0, 190.0, -190.0]
    )
    v = np.array([70.0, 120.0, 189.0])
    np.testing.assert_allclose(f.apply(f.inverse(v)), v)
    assert f.inverse(10.0) == 60.0 and f.inverse(500.0) == 190.0 and f.inverse(0.0) == 0.0
    g = DeadBandSaturation(dead_band_mA=60.0, saturation_mA=190.0, jump=1.0)  # dead zone
    assert g.apply(100.0) == 40.0 and g.inverse(40.0) == 100.0
    v_pts, u_pts = g.inverse_breakpoints()
    assert np.interp(40.0, v_pts, u_pts) == 100.0


def test_the_fingerprint_changes_with_the_dynamics_and_the_input_map_only():
    import dataclasses

    fp = PUBLISHED.fingerprint()
    assert fp == dataclasses.replace(PUBLISHED, source="another text").fingerprint()
    other = [
        dataclasses.replace(PUBLISHED, C=PUBLISHED.C * 1.01),
        dataclasses.replace(PUBLISHED, ts=0.05),
        dataclasses.replace(PUBLISHED, u_offset_mA=1.0),
        dataclasses.replace(PUBLISHED, input_nonlinearity=DeadBandSaturation(60.0, 190.0)),
    ]
    prints = {m.fingerprint() for m in other}
    assert fp not in prints and len(prints) == len(other)
    with_map = dataclasses.replace(PUBLISHED, input_nonlinearity=DeadBandSaturation(50.0, 190.0))
    assert with_map.fingerprint() != other[-1].fingerprint()  # another dead band
