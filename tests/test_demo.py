"""The demo's arguments to central (the demo itself runs in tests/integration)."""

import pytest

from fusion_svc.cli import build_parser
from fusion_svc.demo import central_args, reference_script, warm_up_s


def _central(extra):
    argv = ["central", *extra]
    return build_parser(argv).parse_args(argv)


def test_the_demo_passes_its_reference_and_controller_to_central():
    a = _central(central_args(700.0, 60.0, controller="paper-lqg"))
    assert a.controller == "paper-lqg" and a.ref_mm == 700.0
    assert a.ref_script == reference_script(60.0) == "20.0:-10,40.0:0"
    # with the cameras' warm-up: the raise after it, the return half-way to the end
    assert _central(central_args(700.0, 60.0, warm_s=30.0)).ref_script == "30.0:-10,45.0:0"
    # without --controller central keeps its configuration's (central.controller)
    assert _central(central_args(700.0, 60.0)).controller is None


def test_the_demo_refuses_an_unknown_controller(capsys):
    argv = ["demo", "--out", "x", "--controller", "pid"]
    with pytest.raises(SystemExit) as e:
        build_parser(argv).parse_args(argv)
    assert e.value.code == 2 and "paper-lqg" in capsys.readouterr().err


def test_the_raise_waits_for_the_simulated_cameras_warm_up():
    # 3 time constants of the drift when there is one, none without
    assert warm_up_s(3.0, 10.0) == 30.0 and warm_up_s(0.0, 10.0) == 0.0
    # a third of the run when that is later; half the run at the latest (a short run)
    assert reference_script(120.0, warm_s=30.0) == "40.0:-10,80.0:0"
    assert reference_script(20.0, warm_s=30.0) == "10.0:-10,15.0:0"
