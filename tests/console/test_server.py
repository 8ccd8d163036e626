"""The console's HTTP side in-process (aiohttp's test server on loopback): access rules,
actions through the CLI, the stream, taps opened only while watched, /metrics, /healthz."""

from __future__ import annotations

import asyncio
import errno
import json
import os
import time

import pytest

pytest.importorskip("aiohttp", reason="the console extra (aiohttp) is not installed")
pytest.importorskip("prometheus_client", reason="the console extra is not installed")

from aiohttp.test_utils import TestClient, TestServer  # noqa: E402
from prometheus_client.parser import text_string_to_metric_families  # noqa: E402

from fusion_svc.console.access import COOKIE, Access  # noqa: E402
from fusion_svc.console.server import Console  # noqa: E402
from fusion_svc.pipes import TapWriter, ensure_fifo, tap_path  # noqa: E402

TOKEN = "t0ken-for-the-tests-0123456789"


def _console(fifo_dir, *, loopback: bool = True) -> Console:
    return Console(
        fifo_dir=str(fifo_dir),
        config=None,
        access=Access(token=TOKEN, loopback=loopback),
        rate_hz=20.0,
        history_s=60.0,
        tolerance_mm=1.0,
        group=None,
    )


def _run(console: Console, body) -> None:
    async def main():
        async with TestClient(TestServer(console.app(), host="127.0.0.1")) as client:
            await body(client)

    asyncio.run(main())


def _tap_has_reader(fifo_dir, name: str) -> bool:
    """Whether someone holds the tap open for reading (a writer's open succeeds)."""
    try:
        fd = os.open(tap_path(fifo_dir, name), os.O_WRONLY | os.O_NONBLOCK)
    except OSError as exc:
        assert exc.errno == errno.ENXIO
        return False
    os.close(fd)
    return True


def _command(seq: int, t: float, *, hold: bool = False) -> dict:
    return {
        "v": 1,
        "type": "command",
        "src": "central",
        "seq": seq,
        "t_send": t,
        "t_capture": t - 0.03,
        "u_mA": 12.5,
        "mode": "track",
        "beam_hold": hold,
        "ref_mm": 700.0,
        "est_mm": 700.4,
    }


def test_actions_need_the_token_and_run_the_cli(fifo_dir):
    console = _console(fifo_dir)

    async def body(client):
        r = await client.post("/api/action/setpoint", json={"by": 2})
        assert r.status == 401
        r = await client.post(
            "/api/action/setpoint", json={"by": 2}, headers={"Authorization": "Bearer nope" * 4}
        )
        assert r.status == 403
        # a cookie is not a token for actions (another page could send it)
        client.session.cookie_jar.update_cookies({COOKIE: TOKEN})
        r = await client.post("/api/action/estop", json={})
        assert r.status == 401
        auth = {"Authorization": f"Bearer {TOKEN}"}
        r = await client.post("/api/action/setpoint", json={"by": 2, "mm": 700}, headers=auth)
        assert r.status == 400 and "both" in (await r.json())["error"]
        r = await client.post("/api/action/launch", json={}, headers=auth)
        assert r.status == 400 and "expected one of" in (await r.json())["error"]
        # the real command, with no central behind the pipe directory: its error, shown
        r = await client.post("/api/action/setpoint", json={"by": 2}, headers=auth)
        doc = await r.json()
        assert r.status == 200 and doc["rc"] == 1 and not doc["ok"], doc
        assert "no such pipe" in doc["stderr"]
        assert doc["command"] == f"fusion-svc setpoint --by +2 --fifo-dir {fifo_dir}"
        r = await client.post(
            "/api/action/setpoint", json={"by": 2}, headers={"X-Console-Token": TOKEN}
        )
        assert (await r.json())["rc"] == 1  # the other header form counts too

    _run(console, body)
    refused = [e["text"] for e in console.feed.events.items if "refused" in e["text"]]
    assert len(refused) == 3 and all("127.0.0.1" in t for t in refused)


def test_loopback_view_open_but_host_must_be_loopback(fifo_dir):
    async def body(client):
        r = await client.get("/")
        assert r.status == 200 and "fusion-svc console" in await r.text()
        r = await client.get("/static/vendor/uplot/uPlot.iife.min.js")
        assert r.status == 200 and len(await r.read()) > 40_000
        r = await client.get("/static/vendor/uplot/LICENSE")
        assert "MIT" in await r.text()
        r = await client.get("/", headers={"Host": "evil.example:8800"})
        assert r.status == 421  # DNS rebinding: a foreign name for our loopback address
        r = await client.get("/healthz")
        assert r.status == 200 and (await r.json())["ok"] is True

    _run(_console(fifo_dir), body)


def test_off_loopback_viewing_needs_the_token(fifo_dir):
    async def body(client):
        for path in ("/", "/api/snapshot", "/metrics", "/api/stream"):
            r = await client.get(path)
            assert r.status == 401, path
        r = await client.get("/healthz")
        assert r.status == 200
        r = await client.get("/api/snapshot", headers={"Authorization": f"Bearer {TOKEN}"})
        assert r.status == 200
        r = await client.get(f"/?token={TOKEN}", allow_redirects=False)
        assert r.status == 302 and COOKIE in r.cookies
        r = await client.get("/")  # the cookie set above
        assert r.status == 200

    # loopback=False: the rules of a console bound to another interface (the server itself
    # still listens on 127.0.0.1 here)
    _run(_console(fifo_dir, loopback=False), body)


def test_taps_open_only_while_watched_and_the_stream_updates(fifo_dir):
    for name in ("track.xbox360", "track.kinect_v2", "command"):
        ensure_fifo(tap_path(fifo_dir, name))
    console = _console(fifo_dir)

    async def body(client):
        await asyncio.sleep(0.3)
        assert not _tap_has_reader(fifo_dir, "command"), "a tap open with nobody watching"
        resp = await client.get("/api/stream")
        assert resp.status == 200
        writer = TapWriter(tap_path(fifo_dir, "command"))
        events, t0, seq = [], time.monotonic(), 0
        buf = b""
        while time.monotonic() - t0 < 1.5:
            seq += 1
            writer.write(_command(seq, time.monotonic()))
            chunk = await asyncio.wait_for(resp.content.readany(), 2.0)
            buf += chunk
            *done, buf = buf.split(b"\n\n")
            events += done
        writer.close()
        hello = [e for e in events if e.startswith(b"event: hello")]
        updates = [json.loads(e[6:]) for e in events if e.startswith(b"data: ")]
        assert len(hello) == 1
        assert len(updates) >= 15, f"{len(updates)} updates in 1.5 s"
        cmd = [u["s"]["cmd"] for u in updates if "cmd" in u["s"]]
        assert cmd and cmd[-1][1][-1] == 700.0 and cmd[-1][2][-1] == 700.4
        permit = updates[-1]["permit"]
        assert permit["source"] == "command" and permit["permit"] is True
        assert _tap_has_reader(fifo_dir, "command")
        resp.close()
        deadline = time.monotonic() + 3
        while console.feed.watching and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        assert not console.feed.watching
        assert not _tap_has_reader(fifo_dir, "command"), "the tap stayed open after the page left"
        assert console.feed.tap_state["command"] == "closed"
        assert console.feed.tap_state["beam"] == "absent"  # never there: not created by us
        assert not tap_path(fifo_dir, "beam").exists()

    _run(console, body)


def test_a_replaced_tap_is_reopened(fifo_dir):
    ensure_fifo(tap_path(fifo_dir, "command"))
    console = _console(fifo_dir)
    console.feed.start(time.monotonic())
    try:
        assert console.feed.tap_state["command"] == "open"
        os.unlink(tap_path(fifo_dir, "command"))
        ensure_fifo(tap_path(fifo_dir, "command"))  # the pipe directory made anew
        console.feed._next_slow = 0.0
        console.feed.tick(time.monotonic(), last_event=0)
        assert _tap_has_reader(fifo_dir, "command")
        assert any("replaced" in e["text"] for e in console.feed.events.items)
    finally:
        console.feed.stop()


def test_metrics_parse_and_carry_the_listed_families(fifo_dir):
    st = fifo_dir / "status"
    st.mkdir()
    now = time.time()
    common = {"pid": os.getpid(), "wall": now, "t_mono": time.monotonic()}
    (st / "central.json").write_text(
        json.dumps(
            common
            | {
                "state": "track",
                "ticks": 100,
                "fused": {"x": [700, 0], "P": [[0.25, 0], [0, 1]]},
                "commands_dropped": 2,
                "rejected": {"track.xbox360": 3, "setpoint": 0},
            }
        )
    )
    (st / "tracker.xbox360.json").write_text(
        json.dumps(common | {"state": "tracking", "sensor": "xbox360", "fps": 29.5, "dropped": 4})
    )
    (st / "actuator.json").write_text(
        json.dumps(common | {"state": "track", "latency_ms": {"p50": 40.0, "p99": 80.0}})
    )
    (st / "supervisor.json").write_text(json.dumps({"restarts": {"central": 1}}))
    console = _console(fifo_dir)
    console.latency.observe(0.04)

    async def body(client):
        r = await client.get("/metrics")
        assert r.status == 200
        text = await r.text()
        fams = {f.name: f for f in text_string_to_metric_families(text)}
        for name in (
            "fusion_svc_process_up",
            "fusion_svc_process_fps",
            "fusion_svc_process_cpu_percent",
            "fusion_svc_process_rss_bytes",
            "fusion_svc_process_restarts",
            "fusion_svc_frames_dropped",
            "fusion_svc_frames_refused",
            "fusion_svc_command_latency_seconds",
            "fusion_svc_actuator_latency_seconds",
            "fusion_svc_beam_held_seconds",
            "fusion_svc_fused_std_mm",
        ):
            assert name in fams, f"{name} missing from /metrics"

        samples = [x for f in fams.values() for x in f.samples]

        def value(name, **labels):
            for x in samples:
                if x.name == name and all(x.labels.get(k) == v for k, v in labels.items()):
                    return x.value
            raise AssertionError(f"{name}{labels} not in /metrics")

        assert value("fusion_svc_fused_std_mm") == pytest.approx(0.5)
        assert value("fusion_svc_process_fps", process="tracker.xbox360") == 29.5
        assert value("fusion_svc_process_restarts_total", process="central") == 1
        assert value("fusion_svc_frames_dropped_total", process="central", pipe="command") == 2
        refused = value("fusion_svc_frames_refused_total", process="central", reason="rejected")
        assert refused == 3
        assert value("fusion_svc_actuator_latency_seconds", quantile="0.99") == 0.08
        assert value("fusion_svc_command_latency_seconds_count") == 1
        assert value("fusion_svc_process_up", process="central") == 1
        assert value("fusion_svc_process_up", process="tracker.kinect_v2") == 0
        assert value("fusion_svc_process_rss_bytes", process="central") > 1e6
        # a scrape keeps the taps open for a while (the counters stay continuous)
        assert console.feed.watching

    _run(console, body)


def test_a_restarted_writer_carries_on_into_the_open_tap(fifo_dir):
    ensure_fifo(tap_path(fifo_dir, "command"))
    console = _console(fifo_dir)
    feed = console.feed
    feed.start(time.monotonic())
    try:
        w1 = TapWriter(tap_path(fifo_dir, "command"))
        w1.write(_command(1, time.monotonic()))
        feed.pump(time.monotonic())
        w1.close()  # central died
        feed.pump(time.monotonic())
        w2 = TapWriter(tap_path(fifo_dir, "command"))  # and came back
        w2.write(_command(0, time.monotonic()))
        feed.pump(time.monotonic())
        w2.close()
        assert len(feed.model.history["cmd"]) == 2
    finally:
        feed.stop()


def test_the_estop_flag_is_shown_and_its_changes_are_events(fifo_dir):
    console = _console(fifo_dir)
    feed = console.feed
    feed.start(time.monotonic())
    try:
        assert feed.hello(time.monotonic())["estop"] is False
        (fifo_dir / "estop").write_text("")
        feed._next_slow = 0.0
        assert feed.tick(time.monotonic(), last_event=0)["estop"] is True
        (fifo_dir / "estop").unlink()
        feed._next_slow = 0.0
        assert feed.tick(time.monotonic(), last_event=0)["estop"] is False
        texts = [e["text"] for e in feed.events.items]
        assert "e-stop set" in texts and "e-stop cleared" in texts
    finally:
        feed.stop()
