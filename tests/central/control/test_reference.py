"""The reference depth and its script."""

from __future__ import annotations

import pytest

from fusion_svc.central.control.reference import Reference, parse_ref_script
from fusion_svc.errors import ConfigError


def test_script_offsets_relative_to_the_first_fused_depth():
    r = Reference(None, parse_ref_script("40:0, 20:-10"))
    assert r.current_mm == 0.0
    assert r.at(5.0, 701.5) == 701.5  # start: hold the first fused depth
    assert r.at(24.9, 650.0) == 701.5
    assert r.at(25.0, 650.0) == pytest.approx(691.5)
    assert r.at(45.0, 650.0) == pytest.approx(701.5)


def test_absolute_reference():
    r = Reference(690.0, parse_ref_script("1:5"))
    assert r.at(0.0, 720.0) == 690.0 and r.at(1.0, 720.0) == 695.0


@pytest.mark.parametrize(
    "spec",
    ["20", "a:1", "20:-10:3", "-1:5", "3:500"],
    ids=["no-colon", "not-a-number", "three-parts", "negative-time", "huge-offset"],
)
def test_bad_script_names_the_item(spec):
    with pytest.raises(ConfigError, match="--ref-script: item"):
        parse_ref_script(spec)


def test_empty_script():
    assert parse_ref_script("").steps == ()
