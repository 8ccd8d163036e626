"""The myRIO agent over loopback, against peers that behave, flood, stall, lie, replay,
disconnect mid-frame, try to take over, and nest 4000 ``[``.

Timing: bounds here are loose (< 1 s) on purpose; the measured watchdog figure comes from
``test_watchdog_closes_within_a_loose_bound_of_the_last_valid_frame`` (printed with ``-s``).
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import socket
import statistics
import struct
import subprocess
import sys
import threading
import time

import pytest

from fusion_svc.actuator.myrio_agent import parse_listen
from fusion_svc.actuator.myrio_wire import HOST_TO_AGENT, TAG_LEN, AgentLimits, seal
from fusion_svc.errors import ConfigError

LOOSE_S = 1.0  # a bound that only a missing watchdog misses, on a loaded 2-core machine


def _first_write_at_or_after(agent, t, pred):
    return next((w for w in agent.outputs.writes if w[0] >= t and pred(w)), None)


# ------------------------------------------------------------------ the good path


def test_a_valid_command_is_applied_and_acknowledged(run_agent, peer):
    a = run_agent()
    p = peer(a.port)
    ack = p.cmd(80.0, 0.0)
    assert ack["ok"] is True and ack["seq"] == 1 and ack["ctl"] is True
    assert (ack["ao0_mA"], ack["ao1_mA"]) == (80.0, 0.0)
    assert a.last()[1:] == (80.0, 0.0)
    assert a.outputs.writes[0][1:] == (0.0, 0.0)  # safe at start


# ------------------------------------------------------------------ liars


def test_a_frame_signed_with_another_key_is_refused_and_the_peer_dropped(run_agent, peer):
    a = run_agent()
    p = peer(a.port)
    p.send_raw(p.frame({"type": "cmd", "ao0_mA": 190.0, "ao1_mA": 0.0}, key=b"x" * 64))
    assert p.closed_by_agent()
    assert a.agent.stats["refused.auth"] == 1
    assert all(w[1:] == (0.0, 0.0) for w in a.outputs.writes)


def test_a_bad_tag_on_the_controllers_link_closes_the_valves_at_once(run_agent, peer):
    a = run_agent(watchdog_s=1.0)  # the watchdog cannot be what closes them
    p = peer(a.port)
    p.cmd(100.0)
    frame = bytearray(p.frame({"type": "cmd", "ao0_mA": 100.0, "ao1_mA": 0.0}))
    frame[-1] ^= 1  # one flipped bit in the body
    t = time.monotonic()
    p.send_raw(bytes(frame))
    assert p.closed_by_agent()
    assert a.wait_for(lambda: a.last()[1:] == (0.0, 0.0), 0.5)
    assert a.last()[0] - t < 0.5 and a.agent.stats["watchdog_trips"] == 0


@pytest.mark.parametrize(
    "over",
    [{"seq": None}, {"sid": None}, {"echo": None}, {"seq": "7"}, {"seq": True}],
    ids=["no-seq", "no-sid", "no-echo", "seq-str", "seq-bool"],
)
def test_a_frame_missing_its_replay_fields_is_refused(run_agent, peer, over):
    a = run_agent()
    p = peer(a.port)
    p.send_raw(p.frame({"type": "cmd", "ao0_mA": 190.0, "ao1_mA": 0.0}, **over))
    ack = p.recv()
    assert ack["ok"] is False and (ack["ao0_mA"], ack["ao1_mA"]) == (0.0, 0.0)
    assert all(w[1:] == (0.0, 0.0) for w in a.outputs.writes)


def test_the_issues_bare_command_is_refused(run_agent, peer, key):
    """Finding 1's ``{"ao0_mA": 190, "ao1_mA": 0}``, even correctly signed, has no session."""
    a = run_agent()
    p = peer(a.port)
    p.send_raw(seal(key, HOST_TO_AGENT, {"ao0_mA": 190, "ao1_mA": 0}))
    assert p.recv()["ok"] is False
    assert all(w[1:] == (0.0, 0.0) for w in a.outputs.writes)


@pytest.mark.parametrize(
    "ao0, ao1, match",
    [
        (191.0, 0.0, "ao0_mA: expected 0..190"),
        (0.0, 500.0, "ao1_mA: expected 0..190"),
        (-5.0, 0.0, "ao0_mA: expected 0..190"),
        (50.0, 50.0, "both open"),
        (float("nan"), 0.0, "finite"),
        ("100", 0.0, "finite"),
    ],
    ids=["inlet-over", "outlet-over", "negative", "both-open", "nan", "string"],
)
def test_agent_refuses_bad_command_and_closes_valves(run_agent, peer, ao0, ao1, match):
    """Finding 9: the valves were open (100 mA) before the bad command, the watchdog is long,
    so only the refusal itself can have closed them; the ack says what the outputs hold."""
    a = run_agent(watchdog_s=1.0)
    p = peer(a.port)
    assert p.cmd(100.0)["ao0_mA"] == 100.0
    n = len(a.outputs.writes)
    ack = p.cmd(ao0, ao1)
    assert ack["ok"] is False and match in ack["error"]
    assert (ack["ao0_mA"], ack["ao1_mA"]) == (0.0, 0.0)
    assert [w[1:] for w in a.outputs.writes[n - 1 :]] == [(100.0, 0.0), (0.0, 0.0)]
    assert a.agent.stats["watchdog_trips"] == 0


def test_the_agents_slew_limit_holds_back_a_jump(run_agent, peer):
    a = run_agent(limits=AgentLimits(190.0, 190.0, 500.0))
    p = peer(a.port)
    ack = p.cmd(190.0)
    assert ack["ok"] is True and 0.0 <= ack["ao0_mA"] <= 500.0 * 0.05 + 1e-9  # ≤ rate × 50 ms
    time.sleep(0.05)
    assert p.cmd(190.0)["ao0_mA"] < 190.0


# ------------------------------------------------------------------ replays


def test_an_old_seq_is_refused(run_agent, peer):
    a = run_agent(watchdog_s=1.0)
    p = peer(a.port)
    assert p.cmd(60.0)["ok"] is True
    assert p.cmd(70.0, seq=1)["ok"] is False  # seq 1 again
    p.seq = 1
    ack = p.cmd(120.0)  # seq 2: fine again, the refused one did not advance it
    assert ack["ok"] is True and ack["ao0_mA"] > 0


def test_a_frame_replayed_byte_for_byte_is_refused(run_agent, peer):
    a = run_agent(watchdog_s=1.0)
    p = peer(a.port)
    p.cmd(60.0)
    p.cmd(0.0)
    p.send_raw(p.sent[0])  # the 60 mA frame again
    ack = p.recv()
    assert ack["ok"] is False and "seq: expected > 2, found 1" in ack["error"]
    assert a.last()[1:] == (0.0, 0.0)


def test_a_frame_of_an_earlier_session_is_refused(run_agent, peer):
    a = run_agent()
    old = peer(a.port)
    old.cmd(60.0)
    recorded = old.sent[0]
    old.close()
    assert a.wait_for(lambda: a.agent.controller is None)
    new = peer(a.port)
    new.send_raw(recorded)
    ack = new.recv()
    assert ack["ok"] is False and "another session" in ack["error"]
    assert a.last()[1:] == (0.0, 0.0)


def test_a_frame_held_back_past_the_window_is_refused(run_agent, peer):
    a = run_agent(window_s=0.1, watchdog_s=1.0)
    p = peer(a.port)
    assert p.cmd(60.0)["ok"] is True
    held = p.frame({"type": "cmd", "ao0_mA": 150.0, "ao1_mA": 0.0})  # made now, sent late
    time.sleep(0.25)
    p.send_raw(held)
    ack = p.recv()
    assert ack["ok"] is False and "echo: expected agent time within the last 100 ms" in ack["error"]
    assert a.last()[1:] == (0.0, 0.0)
    assert p.cmd(150.0)["ok"] is True  # a fresh one (its echo from that ack) is fine


# ------------------------------------------------------------------ the watchdog


def test_watchdog_closes_within_a_loose_bound_of_the_last_valid_frame(run_agent, peer):
    """A controller that goes quiet with the connection open: the outputs go to 0 from the
    watchdog (not a drop). Measured over several trials: printed, not asserted tightly. (A
    long replay window: this peer sends no keep-alives between trials.)"""
    a = run_agent(watchdog_s=0.25, window_s=5.0)
    p = peer(a.port)
    delays = []
    for _ in range(5):
        p.cmd(120.0)
        t_last = a.last()[0]  # when the agent applied the last valid frame
        assert a.wait_for(lambda: a.last()[1:] == (0.0, 0.0), LOOSE_S + 0.5)
        delays.append(a.last()[0] - t_last)
    assert a.agent.stats["watchdog_trips"] == 5
    assert max(delays) < LOOSE_S and min(delays) >= 0.25
    print(
        f"agent watchdog: last valid frame → 0 mA, ms: median "
        f"{statistics.median(delays) * 1e3:.1f}, max {max(delays) * 1e3:.1f} (n={len(delays)})"
    )


def test_watchdog_trips_while_a_stalled_peer_never_reads(run_agent, peer):
    """Finding 1's freeze: the controller sends, never reads its acks, then goes quiet."""
    a = run_agent(watchdog_s=0.25, window_s=5.0, max_out=1 << 20)
    a.srv.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)  # inherited by the accepted one
    p = peer(a.port, rcvbuf=2048)
    n = 3000  # ~400 kB of acks: far more than the kernel's buffers hold
    for _ in range(n):
        p.send_raw(p.frame({"type": "cmd", "ao0_mA": 190.0, "ao1_mA": 0.0}))
    assert a.wait_for(lambda: a.agent.stats["applied"] == n, 5.0)
    # the peer's socket is full: acks wait in the agent (where `sendall` used to block it)
    assert sum(len(q.out) for q in a.agent._peers.values()) > 100_000
    t_last = max(w[0] for w in a.outputs.writes if w[1] > 0)
    assert a.wait_for(lambda: a.last()[1:] == (0.0, 0.0), LOOSE_S)
    assert a.last()[0] - t_last < LOOSE_S
    assert a.agent.stats["watchdog_trips"] == 1 and a.agent.stats["dropped"] == 0


def test_a_peer_that_floods_without_reading_is_disconnected(run_agent, peer):
    a = run_agent(max_out=1024, window_s=5.0)
    a.srv.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)  # inherited by the accepted one
    p = peer(a.port, rcvbuf=2048)
    p.sock.settimeout(0.5)
    end = time.monotonic() + 20
    while time.monotonic() < end and a.agent.stats["refused.not_reading"] == 0:
        try:
            p.send_raw(p.frame({"type": "cmd", "ao0_mA": 10.0, "ao1_mA": 0.0}))
        except TimeoutError:  # a loaded machine: keep at it
            continue
        except (BrokenPipeError, ConnectionResetError):
            break
    assert a.wait_for(lambda: a.agent.stats["refused.not_reading"] >= 1)
    assert a.wait_for(lambda: a.last()[1:] == (0.0, 0.0))
    assert peer(a.port).cmd(20.0)["ok"] is True  # the agent serves the next one


def test_watchdog_holds_under_a_flood_of_garbage_and_connections(run_agent, peer):
    a = run_agent(watchdog_s=0.25)
    stop = threading.Event()

    def flood() -> None:
        while not stop.is_set():
            try:
                s = socket.create_connection(("127.0.0.1", a.port), timeout=0.5)
                s.sendall(b"[" * 4000 + bytes(range(256)) * 8)
                s.close()
            except OSError:
                pass

    threads = [threading.Thread(target=flood, daemon=True) for _ in range(3)]
    for th in threads:
        th.start()
    try:
        for _ in range(50):  # as the client does: retry (a flood can evict a new connection)
            try:
                p = peer(a.port)
                assert p.cmd(100.0)["ok"] is True
                break
            except (ConnectionError, TimeoutError):
                time.sleep(0.01)
        for _ in range(10):
            assert p.cmd(100.0)["ok"] is True
            time.sleep(0.02)
        t_last = a.last()[0]
        assert a.wait_for(lambda: a.last()[1:] == (0.0, 0.0), LOOSE_S)
        assert a.last()[0] - t_last < LOOSE_S
    finally:
        stop.set()
        for th in threads:
            th.join(timeout=2)
    assert a.agent.stats["refused.size"] > 0


# ------------------------------------------------------------------ disconnects


def test_disconnect_mid_frame_closes_the_valves_and_frees_the_agent(run_agent, peer):
    a = run_agent(watchdog_s=1.0)
    p = peer(a.port)
    p.cmd(100.0)
    frame = p.frame({"type": "cmd", "ao0_mA": 100.0, "ao1_mA": 0.0})
    p.send_raw(frame[:20])
    time.sleep(0.02)
    t = time.monotonic()
    p.close()
    assert a.wait_for(lambda: a.last()[1:] == (0.0, 0.0), 0.5)
    assert a.last()[0] - t < 0.5 and a.agent.stats["watchdog_trips"] == 0
    assert peer(a.port).cmd(30.0)["ok"] is True


def test_agent_survives_a_reset_client_and_takes_the_next(run_agent, peer):
    a = run_agent()
    p = peer(a.port)
    p.cmd(80.0)
    p.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    p.close()  # RST, not FIN
    assert a.wait_for(lambda: a.last()[1:] == (0.0, 0.0))
    assert peer(a.port).cmd(120.0)["ao0_mA"] > 0


# ------------------------------------------------------------------ takeover


def test_a_second_controller_is_refused_while_the_first_is_active(run_agent, peer):
    a = run_agent(takeover_s=5.0)
    first, second = peer(a.port), peer(a.port)
    first.cmd(100.0)
    ack = second.cmd(10.0)
    assert ack["ok"] is False and "another controller" in ack["error"]
    assert second.closed_by_agent()
    assert a.last()[1:] == (100.0, 0.0)  # the first still controls
    assert first.cmd(110.0)["ok"] is True


def test_takeover_after_an_explicit_release(run_agent, peer):
    a = run_agent(takeover_s=60.0)
    first, second = peer(a.port), peer(a.port)
    first.cmd(100.0)
    first.send_raw(first.frame({"type": "release"}))
    assert first.recv()["ok"] is True
    assert a.last()[1:] == (0.0, 0.0)
    ack = second.cmd(40.0)
    assert ack["ok"] is True and ack["ctl"] is True


def test_takeover_after_a_long_silence_is_logged_with_the_address(run_agent, peer, caplog):
    a = run_agent(takeover_s=1.0, auth_timeout_s=5.0, window_s=5.0)
    first = peer(a.port)
    first.cmd(100.0)
    second = peer(a.port)
    time.sleep(0.6)
    assert second.cmd(10.0)["ok"] is False  # 0.6 s is not long
    third = peer(a.port)
    time.sleep(0.5)
    with caplog.at_level(logging.WARNING, logger="fusion_svc.actuator.myrio_agent_loop"):
        ack = third.cmd(10.0)
    assert ack["ok"] is True and ack["ctl"] is True
    assert first.closed_by_agent()
    port = third.sock.getsockname()[1]
    assert any("takeover" in r.message and f"127.0.0.1:{port}" in r.message for r in caplog.records)
    assert a.agent.stats["takeovers"] == 1


# ------------------------------------------------------------------ the parser bound


def test_4000_nested_brackets_do_not_kill_the_agent(run_agent, peer):
    """From a peer without the key: an impossible length, dropped before any parsing."""
    a = run_agent()
    raw = socket.create_connection(("127.0.0.1", a.port), timeout=2)
    raw.sendall(b"[" * 4000)
    assert raw.recv(4096) and raw.recv(4096) == b""  # the hello, then closed by the agent
    raw.close()
    assert a.agent.stats["refused.size"] == 1
    assert a.alive and peer(a.port).cmd(50.0)["ok"] is True


def test_4000_nested_containers_in_a_signed_frame_are_refused(run_agent, peer):
    """From a key holder, with the frame-size bound lifted so they reach the parser."""
    a = run_agent(max_frame=65535)
    p = peer(a.port)  # bodies nesting 4000 deep: msgpack arrays, then JSON-style brackets
    for body in (b"\x91" * 4000 + b"\xc0", b"[" * 4000):
        head = struct.pack(">H", TAG_LEN + len(body))
        tag = hmac.new(p.key, HOST_TO_AGENT + head + body, hashlib.sha256).digest()
        p.send_raw(head + tag + body)
        ack = p.recv()
        assert ack["ok"] is False and "not one bounded msgpack map" in ack["error"]
    assert a.alive and p.cmd(50.0)["ok"] is True
    assert a.agent.stats["refused.parse"] == 2


def test_a_connection_that_never_authenticates_is_dropped(run_agent):
    a = run_agent(auth_timeout_s=0.2)
    s = socket.create_connection(("127.0.0.1", a.port), timeout=2)
    t = time.monotonic()
    while s.recv(4096):
        pass
    assert time.monotonic() - t < LOOSE_S
    s.close()


def test_connections_beyond_max_clients_are_turned_away(run_agent, peer):
    a = run_agent(max_clients=2)
    for p in (peer(a.port), peer(a.port)):
        p.send_raw(p.frame({"type": "release"}))  # authenticated: kept
        p.recv()
    s = socket.create_connection(("127.0.0.1", a.port), timeout=2)
    assert s.recv(4096) == b""
    s.close()
    assert a.agent.stats["turned_away"] == 1


def test_unauthenticated_connections_make_room_for_a_new_one(run_agent, peer):
    a = run_agent(max_clients=2)
    idle = [socket.create_connection(("127.0.0.1", a.port), timeout=2) for _ in range(2)]
    for s in idle:
        assert s.recv(4096)  # its hello
    assert peer(a.port).cmd(40.0)["ok"] is True
    assert idle[0].recv(4096) == b""  # the oldest made room
    assert a.agent.stats["evicted"] == 1 and a.agent.stats["turned_away"] == 0
    for s in idle:
        s.close()


# ------------------------------------------------------------------ the command line


@pytest.mark.parametrize(
    "text",
    ["", ":5005", "5005", "host:", "host:0", "host:70000", "[]:5005"],
    ids=["empty", "no-host", "no-colon", "no-port", "port-0", "port-big", "empty-v6"],
)
def test_listen_needs_an_explicit_address(text):
    with pytest.raises(ConfigError, match="--listen: expected HOST:PORT"):
        parse_listen(text)


def test_listen_parses_v4_and_v6():
    assert parse_listen("192.168.1.20:5005") == ("192.168.1.20", 5005)
    assert parse_listen("[::1]:6000") == ("::1", 6000)


def test_the_agent_has_a_help_and_refuses_to_start_without_listen_or_key(tmp_path, key_file):
    run = [sys.executable, "-m", "fusion_svc.actuator.myrio_agent"]
    out = subprocess.run([*run, "--help"], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0
    for opt in ("--listen", "--key-file", "--watchdog-ms", "--takeover-s", "--window-ms"):
        assert opt in out.stdout
    missing = subprocess.run(
        [*run, "--key-file", str(key_file)], capture_output=True, text=True, timeout=30
    )
    assert missing.returncode == 2 and "--listen" in missing.stderr
    key_file.chmod(0o640)
    bad = subprocess.run(
        [*run, "--listen", "127.0.0.1:1", "--key-file", str(key_file), "--dry-run"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert bad.returncode == 78 and str(key_file) in bad.stderr and "0640" in bad.stderr


def test_the_agent_process_serves_a_client_and_stops_on_sigterm(key_file):
    """The entry point end to end: --dry-run outputs, a real client, SIGTERM."""
    from fusion_svc.actuator.myrio import MyRioClient
    from fusion_svc.actuator.valves import ValveCurrents

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "fusion_svc.actuator.myrio_agent",
            "--listen",
            f"127.0.0.1:{port}",
            "--key-file",
            str(key_file),
            "--dry-run",
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        c = MyRioClient("127.0.0.1", port, key_file=str(key_file))
        end = time.monotonic() + 10
        while time.monotonic() < end and c.applied != ValveCurrents(30.0, 0.0):
            c.set_valves(ValveCurrents(30.0, 0.0), time.monotonic())
            time.sleep(0.02)
        assert c.applied == ValveCurrents(30.0, 0.0) and c.fault is None
        c.close()
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0
    assert "AO0 30.0 mA" in err and err.rstrip().endswith("AO0 0.0 mA, AO1 0.0 mA")
