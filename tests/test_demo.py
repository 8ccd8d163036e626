"""The demo's arguments to central (the demo itself runs in tests/integration)."""

import pytest

from fusion_svc.cli import build_parser
from fusion_svc.demo import central_args, reference_script


def _central(extra):
    argv = ["central", *extra]
    return build_parser(argv).parse_args(argv)


def test_the_demo_passes_its_reference_and_controller_to_central():
    a = _central(central_args(700.0, 60.0, controller="paper-lqg"))
    assert a.controller == "paper-lqg" and a.ref_mm == 700.0
    assert a.ref_script == reference_script(60.0) == "20.0:-10,40.0:0"
    # without --controller central keeps its configuration's (central.controller)
    assert _central(central_args(700.0, 60.0)).controller is None


def test_the_demo_refuses_an_unknown_controller(capsys):
    argv = ["demo", "--out", "x", "--controller", "pid"]
    with pytest.raises(SystemExit) as e:
        build_parser(argv).parse_args(argv)
    assert e.value.code == 2 and "paper-lqg" in capsys.readouterr().err
