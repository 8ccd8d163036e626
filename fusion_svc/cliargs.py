"""The command-line options shared by the sub-commands.

Each command module's ``add_arguments(parser)`` calls :func:`add_common` for the options every
process takes. It lives here, not in :mod:`fusion_svc.cli`, so that command modules never import
the dispatcher back: ``cli`` imports the chosen command (by name, from its ``COMMANDS`` table),
and nothing but ``__main__`` and the tests imports ``cli``.
"""

from __future__ import annotations

import argparse
import os

__all__ = ["add_common"]


def add_common(p: argparse.ArgumentParser, *, fifo: bool = True, config: bool = True) -> None:
    """Add the options every process command takes.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The sub-command's parser.
    fifo : bool
        Add ``--fifo-dir`` (default ``./fifo``, or ``$FUSION_SVC_FIFO_DIR``).
    config : bool
        Add ``--config`` (default ``$FUSION_SVC_CONFIG``, else the built-in defaults).
    """
    if fifo:
        p.add_argument(
            "--fifo-dir",
            default=os.environ.get("FUSION_SVC_FIFO_DIR", "fifo"),
            help="pipe directory (default: ./fifo, or $FUSION_SVC_FIFO_DIR)",
        )
    if config:
        p.add_argument(
            "--config",
            default=os.environ.get("FUSION_SVC_CONFIG"),
            help="TOML configuration file (default: built-in defaults)",
        )
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
