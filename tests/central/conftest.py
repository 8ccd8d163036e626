"""Shared fixtures of the central tests: a factory of track frames with fixed values."""

from __future__ import annotations

from typing import Callable

import pytest

from fusion_svc.wire import TrackFrame


def _make(
    sensor: str = "kinect_v2",
    t: float = 100.0,
    x=(700.0, 0.0),
    P=((4.0, 0.0), (0.0, 1.0)),
    *,
    z: float | None = 700.0,
    R: float = 60.0,
    K=(0.1, 0.2),
    state: str = "tracking",
    seq: int = 0,
) -> TrackFrame:
    return TrackFrame(
        src=f"tracker.{sensor}",
        seq=seq,
        t_send=t + 0.01,
        sensor=sensor,
        t_capture=t,
        x=tuple(x),
        P=tuple(tuple(r) for r in P),
        z=z,
        R=R,
        K=None if K is None else tuple(K),
        state=state,
        face=(10, 10, 50, 50),
        fps=30.0,
        detector="cpu",
    )


@pytest.fixture
def track() -> Callable[..., TrackFrame]:
    """``track(sensor, t, x, P, z=, R=, K=, state=, seq=)`` → a valid TrackFrame."""
    return _make
