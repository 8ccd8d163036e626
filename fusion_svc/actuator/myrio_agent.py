"""The agent that runs on the myRIO: TCP JSON lines in, analog outputs C/AO0 and C/AO1 out.

Run on the myRIO (Python 3 + ``nifpga``)::

    python3 -m fusion_svc.actuator.myrio_agent --bitfile myrio.lvbitx --resource RIO0

Protocol: see :mod:`fusion_svc.actuator.myrio`. Safety: both outputs go to 0 (valves closed)
at start, when a client disconnects, when no command arrives for ``--watchdog`` seconds, on a
malformed line, and on exit.

STATUS: tested over loopback with a stand-in FPGA session; not yet run on a myRIO.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import selectors
import socket
import time

from .valves import CLOSED, ValveCurrents

__all__ = ["serve", "main"]

log = logging.getLogger(__name__)


def _parse(line: bytes, max_mA: float) -> tuple[int, ValveCurrents]:
    msg = json.loads(line)
    if not isinstance(msg, dict):
        raise ValueError("expected a JSON object")
    seq = msg.get("seq")
    vals = [msg.get("ao0_mA"), msg.get("ao1_mA")]
    for name, v in zip(("ao0_mA", "ao1_mA"), vals, strict=True):
        if (
            isinstance(v, bool)
            or not isinstance(v, (int, float))
            or not math.isfinite(v)
            or not 0 <= v <= max_mA
        ):
            raise ValueError(f"{name}: expected a number in [0, {max_mA}] mA, found {v!r}")
    if vals[0] > 0 and vals[1] > 0:
        raise ValueError("inlet and outlet both open: refused")
    return int(seq) if isinstance(seq, int) else -1, ValveCurrents(float(vals[0]), float(vals[1]))


def serve(
    outputs,
    sock: socket.socket,
    *,
    watchdog_s: float = 0.25,
    max_mA: float = 190.0,
    max_line: int = 4096,
    should_stop=lambda: False,
) -> None:
    """Serve one controller at a time on the listening ``sock`` until ``should_stop()``.

    A new connection replaces a client that has been silent past the watchdog (a host that
    crashed leaves a half-open socket); otherwise it is refused. Any socket error, an overlong
    line or a malformed command closes the valves; socket errors also drop the client.
    """
    outputs.write(CLOSED)
    sel = selectors.DefaultSelector()
    sel.register(sock, selectors.EVENT_READ)
    client: socket.socket | None = None
    buf = b""
    last = time.monotonic()

    def drop() -> None:
        nonlocal client, buf
        outputs.write(CLOSED)
        if client is not None:
            sel.unregister(client)
            client.close()
        client, buf = None, b""

    try:
        while not should_stop():
            for key, _ in sel.select(timeout=watchdog_s / 2):
                if key.fileobj is sock:
                    conn, _addr = sock.accept()
                    if client is not None and time.monotonic() - last <= watchdog_s:
                        conn.close()  # one live controller at a time
                        continue
                    if client is not None:
                        log.warning("replacing a client silent for %.1f s", time.monotonic() - last)
                        drop()
                    client, buf, last = conn, b"", time.monotonic()
                    sel.register(client, selectors.EVENT_READ)
                    continue
                if client is None:
                    continue
                try:
                    data = client.recv(4096)
                    if not data:
                        drop()
                        continue
                    buf += data
                    if len(buf) > max_line and b"\n" not in buf:
                        log.warning("client sent %d bytes without a newline: dropping it", len(buf))
                        drop()
                        continue
                    while b"\n" in buf:
                        line, buf = buf.split(b"\n", 1)
                        try:
                            seq, currents = _parse(line, max_mA)
                        except ValueError as exc:
                            outputs.write(CLOSED)
                            client.sendall(
                                (json.dumps({"ok": False, "error": str(exc)}) + "\n").encode()
                            )
                            continue
                        outputs.write(currents)
                        last = time.monotonic()
                        client.sendall((json.dumps({"seq": seq, "ok": True}) + "\n").encode())
                except OSError as exc:  # reset, broken pipe, timeout: the link is gone
                    log.warning("client link lost (%s)", exc)
                    drop()
            if time.monotonic() - last > watchdog_s:
                outputs.write(CLOSED)
    finally:
        outputs.write(CLOSED)
        if client is not None:
            client.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="fusion-svc valve agent for the NI myRIO")
    ap.add_argument("--bitfile", required=True, help="FPGA personality (.lvbitx)")
    ap.add_argument("--resource", default="RIO0", help="NI-RIO resource name")
    ap.add_argument("--port", type=int, default=5005)
    ap.add_argument("--bind", default="0.0.0.0")
    ap.add_argument(
        "--watchdog",
        type=float,
        default=0.25,
        help="seconds without a command before both valves close",
    )
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    try:
        import nifpga  # type: ignore[import-not-found]
    except ImportError:
        log.error("nifpga is not installed: pip install 'fusion-svc[myrio]' on the myRIO")
        return 1
    from .myrio import NiFpgaOutputs

    with nifpga.Session(args.bitfile, args.resource) as session:
        srv = socket.create_server((args.bind, args.port))
        serve(NiFpgaOutputs(session), srv, watchdog_s=args.watchdog)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
