"""The agent that runs on the myRIO: its command line (the loop is
:mod:`~fusion_svc.actuator.myrio_agent_loop`, the frames :mod:`~fusion_svc.actuator.myrio_wire`,
the security contract ``docs/myrio-agent.md``).

Run on the myRIO (Python 3 + ``msgpack`` + ``nifpga``)::

    python3 -m fusion_svc.actuator.myrio_agent --new-key --key-file /etc/fusion-svc/myrio.key
    python3 -m fusion_svc.actuator.myrio_agent --listen 192.168.1.20:5005 \\
        --key-file /etc/fusion-svc/myrio.key --bitfile myrio.lvbitx

Exit codes: 0 on SIGTERM/SIGINT (outputs 0 mA), 78 for a bad command line, address or key
file (do not restart), 1 when ``nifpga`` is missing.

STATUS: tested over loopback with ``--dry-run`` outputs; not yet run on a myRIO.
"""

from __future__ import annotations

import argparse
import logging
import signal
import socket

from ..errors import EXIT_CONFIG, EXIT_FAILURE, ConfigError, DeviceError
from .myrio_agent_loop import Agent, AgentSettings, RecordingOutputs
from .myrio_wire import AgentLimits, load_key, write_new_key

__all__ = ["parse_listen", "main"]

log = logging.getLogger(__name__)


# ------------------------------------------------------------------ command line


def parse_listen(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[v6]:PORT`` for IPv6) → (host, port); the host is required."""
    host, sep, port = text.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(
            f"--listen: expected HOST:PORT with an explicit address (e.g. 192.168.1.20:5005; "
            f"there is no all-interfaces default), found {text!r}"
        )
    return host, int(port)


def _listen(host: str, port: int) -> socket.socket:
    if host in ("0.0.0.0", "::"):
        log.warning(
            "listening on every interface (%s): any host that reaches port %d may try "
            "to authenticate",
            host,
            port,
        )
    try:
        family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0][0]
        return socket.create_server((host, port), family=family, backlog=8)
    except OSError as exc:
        raise ConfigError(f"--listen {host}:{port}: cannot listen ({exc})") from None


def _arguments() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m fusion_svc.actuator.myrio_agent",
        description="fusion-svc valve agent for the NI myRIO: authenticated commands over TCP "
        "drive C/AO0 (inlet) and C/AO1 (outlet); see docs/myrio-agent.md",
    )
    ap.add_argument(
        "--listen",
        metavar="HOST:PORT",
        required=True,
        help="address to listen on (required; no all-interfaces default)",
    )
    ap.add_argument(
        "--key-file",
        required=True,
        help="shared key file (mode 0600, owned by this user); see --new-key",
    )
    ap.add_argument(
        "--new-key",
        action="store_true",
        help="create --key-file with a new random key (never overwrites) and exit",
    )
    ap.add_argument(
        "--watchdog-ms",
        type=float,
        default=200.0,
        help="no valid command for this long → both outputs 0 mA (10..1000; default %(default)g)",
    )
    ap.add_argument(
        "--takeover-s",
        type=float,
        default=5.0,
        help="controller silence after which another may take over (default %(default)g)",
    )
    ap.add_argument(
        "--window-ms",
        type=float,
        default=250.0,
        help="oldest a command may provably be on arrival (replay window)",
    )
    ap.add_argument("--max-inlet-mA", type=float, default=190.0, help="AO0 limit, mA")
    ap.add_argument("--max-outlet-mA", type=float, default=190.0, help="AO1 limit, mA")
    ap.add_argument(
        "--max-slew-mA-s",
        type=float,
        default=4000.0,
        help="fastest rise of a current, mA/s (0: none)",
    )
    ap.add_argument("--max-clients", type=int, default=4, help="connections held at once")
    ap.add_argument("--bitfile", help="FPGA personality (.lvbitx); required unless --dry-run")
    ap.add_argument("--resource", default="RIO0", help="NI-RIO resource name")
    ap.add_argument(
        "--dry-run",
        action="store_true",
        help="no FPGA: log each output write instead (for trying the link)",
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    args = _arguments().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    try:
        if args.new_key:
            write_new_key(args.key_file)
            log.info("wrote a new key to %s (mode 0600): copy it to the host", args.key_file)
            return 0
        host, port = parse_listen(args.listen)
        settings = AgentSettings(
            watchdog_s=args.watchdog_ms / 1000.0,
            takeover_s=args.takeover_s,
            window_s=args.window_ms / 1000.0,
            max_clients=args.max_clients,
            limits=AgentLimits(args.max_inlet_mA, args.max_outlet_mA, args.max_slew_mA_s),
        )
        key = load_key(args.key_file)
        if not args.dry_run and not args.bitfile:
            raise ConfigError("--bitfile: expected the FPGA personality (.lvbitx), found none")
        srv = _listen(host, port)
        log.info("agent listening on %s:%d, watchdog %.0f ms", host, port, args.watchdog_ms)
        if args.dry_run:
            Agent(RecordingOutputs(echo=True), srv, key=key, settings=settings).serve(
                lambda: bool(stop)
            )
            return 0
        try:
            import nifpga  # type: ignore[import-not-found]
        except ImportError:
            raise DeviceError(
                "nifpga is not installed: pip install 'fusion-svc[myrio]' on the myRIO"
            ) from None
        from .myrio import NiFpgaOutputs

        with nifpga.Session(args.bitfile, args.resource) as session:
            Agent(NiFpgaOutputs(session), srv, key=key, settings=settings).serve(lambda: bool(stop))
        return 0
    except (ConfigError, FileExistsError) as exc:
        log.error("%s", exc)
        return EXIT_CONFIG
    except DeviceError as exc:
        log.error("%s", exc)
        return EXIT_FAILURE


if __name__ == "__main__":
    raise SystemExit(main())
