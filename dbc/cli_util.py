"""Small command-line helpers shared by the project's console scripts."""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Sequence


def parse_cli(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace:
    """``parser.parse_args`` that names an unknown leading option instead of complaining
    about a missing subcommand (argparse's order of checks hides the real mistake)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0].startswith("-"):
        known = {opt for action in parser._actions for opt in action.option_strings}
        if args[0].split("=", 1)[0] not in known:
            parser.error(f"unrecognized option '{args[0]}'")
    return parser.parse_args(args)


def ignore_late_stop_signals() -> None:
    """Call once a node has finished and reported: a SIGTERM/SIGINT that arrives now (the HIL
    runner stopping everything at the end) is ignored. Python restores the default action of
    signals with Python handlers at interpreter shutdown, so without this a stop request that
    races the exit turns a finished run into exit status -15."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
