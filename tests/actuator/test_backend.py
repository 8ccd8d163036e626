"""The valve backend Protocol and reading it defensively (fusion_svc/actuator/backend.py)."""

import pytest

from fusion_svc.actuator.backend import ValveBackend, backend_report
from fusion_svc.actuator.valves import CLOSED, ValveCurrents


class _Good:
    name = "good"
    next_tick = 0.0
    applied = CLOSED
    fault = None

    def start(self, t): ...
    def set_valves(self, currents, t): ...
    def tick(self, t):
        return 0

    def close(self): ...


class _Lacking:
    """A backend from before the Protocol had ``applied`` and ``fault``."""

    name = "old"
    next_tick = 0.0

    def start(self, t): ...
    def set_valves(self, currents, t): ...
    def tick(self, t):
        return 0

    def close(self): ...


class _Raising(_Good):
    name = "raising"

    @property
    def applied(self):
        raise ConnectionError("link gone")


class _Lying(_Good):
    name = "lying"
    applied = (190.0, 0.0)  # not ValveCurrents


def test_a_full_backend_is_one_and_reads_clean():
    assert isinstance(_Good(), ValveBackend)
    assert backend_report(_Good()) == (CLOSED, None)


@pytest.mark.parametrize(
    "backend,match",
    [
        (_Lacking(), "cannot report what it applies \\(AttributeError\\)"),
        (_Raising(), "cannot report what it applies \\(ConnectionError\\)"),
        (_Lying(), "reported applied = \\(190.0, 0.0\\), not currents"),
    ],
    ids=["lacking", "raising", "lying"],
)
def test_a_backend_that_cannot_say_what_it_applies_is_a_fault(backend, match):
    import re

    applied, fault = backend_report(backend)
    assert applied is None and re.search(match, fault)
    assert not isinstance(_Lacking(), ValveBackend)


def test_a_fault_with_currents_is_reported_as_both():
    class Faulty(_Good):
        fault = "agent refused"
        applied = ValveCurrents(0.0, 0.0)

    assert backend_report(Faulty()) == (CLOSED, "agent refused")
