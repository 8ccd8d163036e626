"""``fusion-svc bench latency --json OUT``: camera capture → valve current applied, by stage.

The whole set on the simulated testbed at the cameras' 30 Hz, under the supervisor, for
``--duration`` s; central and the actuator run under :mod:`.probe`, which time-stamps every
frame their pipe readers return. Each ``track``-mode command that reached the actuator after the
``--warmup`` is followed back through the frame it names: its ``t_capture`` is the oldest camera
frame behind it, found among the frames central received. Its path splits into four stages,
which add up to the total:

- ``capture_to_track_sent``: tracker, frame captured → its track frame written (``t_send``);
- ``track_sent_to_central_received``: the FIFO and central's wake-up;
- ``central_received_to_command_sent``: central's wait for its tick plus the tick itself (the
  command goes out at central's fixed period; this stage is what a send-on-estimate design
  would remove);
- ``command_sent_to_applied``: the FIFO and the actuator's wake-up (the actuator applies a
  command in the loop pass that reads it).

``newest``: the same commands timed from the *newest* camera frame central had received when it
sent them (``t_recv`` ≤ the command's ``t_send``) — what the command's freshness is, where
``t_capture`` (the contract's oldest frame) is bounded below by the two unsynchronised cameras'
phase difference. ``variants`` (``--variants``): the same figures with central ticking on its
fixed grid (``central.align_wait_s = 0``), run after the default in the same bench.

``tracker``: capture → track sent over *every* track frame, per sensor (the tracker's own
critical path, periodic full searches included). ``actuator_status``: the actuator's own
capture → applied percentiles (its status file), a cross-check of the total. ``gc``: the
collections in central and the actuator (count, longest, ms; after ``gc.freeze()``).
"""

from __future__ import annotations

import argparse
import bisect
import os
import tempfile
from typing import Any

from .common import SetRun, machine, pct, positive, write_json

__all__ = ["add_arguments", "run", "STAGES", "breakdown"]

STAGES = (
    "capture_to_track_sent",
    "track_sent_to_central_received",
    "central_received_to_command_sent",
    "command_sent_to_applied",
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", required=True, metavar="OUT", help="write the results here")
    p.add_argument("--config", default=None, help="TOML configuration file")
    p.add_argument("--duration", type=positive(float), default=40.0, help="run, s (40)")
    p.add_argument("--warmup", type=float, default=10.0, help="ignored start, s (10)")
    p.add_argument(
        "--variants",
        action="store_true",
        help="also run central on its fixed grid (central.align_wait_s = 0) for the same time "
        "and report it beside the default (built-in defaults only: not with --config)",
    )


def _ms(values: list[float]) -> dict[str, float | None]:
    return {"p50_ms": pct(values, 50, scale=1e3), "p99_ms": pct(values, 99, scale=1e3)}


def breakdown(
    central_reads: list[list[Any]], actuator_reads: list[list[Any]], *, t_from: float
) -> dict[str, Any]:
    """Stages of each applied ``track`` command received at or after ``t_from`` (s).

    ``*_reads`` are :mod:`.probe` rows ``[pipe, src, seq, t_send, t_capture, mode, t_recv]``.
    """
    by_capture: dict[float, tuple[float, float]] = {}
    tracker: dict[str, list[float]] = {}
    received: list[tuple[float, float]] = []  # (t_recv, t_capture) of every track frame
    for pipe, _src, _seq, t_send, t_cap, _mode, t_recv in central_reads:
        if not pipe.startswith("track.") or t_cap is None:
            continue
        by_capture[t_cap] = (t_send, t_recv)
        received.append((t_recv, t_cap))
        if t_recv >= t_from:
            tracker.setdefault(pipe.split(".", 1)[1], []).append(t_send - t_cap)
    received.sort()
    recv_t = [r for r, _ in received]
    newest_cap: list[float] = []  # running max of t_capture in receive order
    for _, c in received:
        newest_cap.append(c if not newest_cap else max(newest_cap[-1], c))
    stages: dict[str, list[float]] = {s: [] for s in STAGES}
    total: list[float] = []
    newest: list[float] = []
    unmatched = 0
    for pipe, _src, _seq, t_send, t_cap, mode, t_recv in actuator_reads:
        if pipe != "command" or mode != "track" or t_recv < t_from or t_cap is None:
            continue
        track = by_capture.get(t_cap)
        if track is None:
            unmatched += 1
            continue
        tr_send, tr_recv = track
        for s, v in zip(
            STAGES,
            (tr_send - t_cap, tr_recv - tr_send, t_send - tr_recv, t_recv - t_send),
            strict=True,
        ):
            stages[s].append(v)
        total.append(t_recv - t_cap)
        i = bisect.bisect_right(recv_t, t_send)  # the frames in before the command went out
        if i:
            newest.append(t_recv - newest_cap[i - 1])
    return {
        **_ms(total),
        "n": len(total),
        "newest": _ms(newest) | {"n": len(newest)},
        "stages": {s: _ms(v) for s, v in stages.items()},
        "tracker": {s: _ms(v) | {"n": len(v)} for s, v in sorted(tracker.items())},
        "unmatched_commands": unmatched,
    }


def _measure(config: str | None, duration: float, warmup: float) -> tuple[dict[str, Any], int]:
    """One run of the set: the breakdown document and the supervisor's exit code."""
    r = SetRun(duration, config=config, probe=True, tapped=()).run()
    central = r.probes.get("central", {})
    actuator = r.probes.get("actuator", {})
    doc = breakdown(
        central.get("reads", []), actuator.get("reads", []), t_from=r.since_ready(warmup)
    )
    lat = r.statuses.get("actuator", {}).get("latency_ms", {})
    doc["actuator_status"] = {"p50_ms": lat.get("p50"), "p99_ms": lat.get("p99")}
    doc["gc"] = {"central": central.get("gc"), "actuator": actuator.get("gc")}
    st = r.statuses.get("central", {})
    doc["central_ts_s"] = r.cfg.central.ts_s
    doc["central_align_wait_s"] = r.cfg.central.align_wait_s
    doc["tick_overruns"] = st.get("tick_overruns")
    ticks, on_frame = st.get("ticks"), st.get("ticks_on_frame")
    doc["ticks_on_frame_fraction"] = (
        round(on_frame / ticks, 3)
        if isinstance(ticks, int) and ticks and on_frame is not None
        else None
    )
    doc["ready_after_s"] = None if r.t_ready is None else round(r.t_ready - r.t0, 1)
    doc["exit_code"] = r.exit_code
    return doc, r.exit_code


def _line(name: str, doc: dict[str, Any]) -> str:
    nw = doc["newest"]
    return (
        f"latency ({name}): p50 {doc['p50_ms']} ms, p99 {doc['p99_ms']} ms (n {doc['n']}); "
        f"from the newest frame {nw['p50_ms']}/{nw['p99_ms']} ms; "
        + "; ".join(f"{s} {v['p50_ms']}/{v['p99_ms']}" for s, v in doc["stages"].items())
    )


def run(args: argparse.Namespace) -> int:
    from ..errors import ConfigError

    if not 0 <= args.warmup < args.duration:
        raise ConfigError(
            f"--warmup: expected 0 <= warmup < duration ({args.duration} s), found {args.warmup}"
        )
    if args.variants and args.config is not None:
        raise ConfigError("--variants: runs on the built-in defaults only; drop --config")
    print(f"bench latency: the sim set for {args.duration:g} s ...", flush=True)
    doc, rc = _measure(args.config, args.duration, args.warmup)
    print(_line("default", doc), flush=True)
    ok = rc == 0 and doc["n"] > 0
    if args.variants:
        print(f"bench latency: the fixed grid (align_wait_s 0) for {args.duration:g} s ...")
        fd, path = tempfile.mkstemp(prefix="fusion-svc-latency-", suffix=".toml")
        try:
            with os.fdopen(fd, "w") as f:
                f.write("[central]\nalign_wait_s = 0.0\n")
            fixed, rc2 = _measure(path, args.duration, args.warmup)
        finally:
            os.unlink(path)
        print(_line("fixed grid", fixed), flush=True)
        doc["variants"] = {"fixed_grid": fixed}
        ok = ok and rc2 == 0 and fixed["n"] > 0
    doc["settings"] = {"duration_s": args.duration, "warmup_s": args.warmup}
    doc["machine"] = machine()
    write_json(args.json, doc)
    return 0 if ok else 1
