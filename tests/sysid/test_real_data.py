"""The real 2015 testbed data (../shared/data/srs2015/ident); skipped when absent."""

import pytest

from fusion_svc.sysid.data import read_column
from fusion_svc.sysid.fit import fit_table
from tests.conftest import shared_data


@pytest.fixture(scope="module")
def fgwn():
    u_path = shared_data("ident", "fgwn_input_mA.csv")
    y_path = shared_data("ident", "fgwn_output_fused_mm.csv")
    return read_column(u_path), read_column(y_path)


def test_fgwn_order_2_table(fgwn):
    u, y = fgwn
    assert u.size == y.size == 19637
    r = fit_table(u, y, ts=0.048, orders=[2], split=0.6, structures=["ss", "arx"])
    assert r.n_train == 11782
    for row in r.rows:
        # the held, filtered camera output makes the one-step predictor look excellent ...
        assert row.test.fit_1step > 95.0
        # ... while the input explains little of it: the simulation fit stays low
        assert row.test.fit_sim < 30.0
        assert row.model.is_stable()
