"""``plant-sim``: the vehicle plant simulator process on the bench bus.

Bad input (an option out of range or not finite, a scenario that does not load or does not
fit its map, a bus spec that cannot be opened): one line on stderr and exit status 2."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from dbc.bus.spec import DEFAULT_BUS_SPEC, BusSpecError, open_bus
from dbc.cli_util import (
    ignore_late_stop_signals,
    number_option_error,
    parse_cli,
    report_option_errors,
)
from dbc.secoc import KEY_ENV, SecOcKeyError, require_key
from ecu.calib.loader import ConfigError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="plant-sim",
        description="Vehicle plant simulator: a two-track vehicle with powertrain, brakes, "
        "EPS, traffic and sensors, closing the loop with the ECU over the CAN bus.",
    )
    p.add_argument("--scenario", type=Path, required=True, help="scenario YAML file")
    p.add_argument("--bus", default=DEFAULT_BUS_SPEC, help="bus spec (default: %(default)s)")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--duration", type=float, default=None, help="override the scenario's")
    p.add_argument(
        "--status-timeout", type=float, default=2.0,
        help="lockstep: wall seconds to wait for the ECU's status of a step (default 2)",
    )  # fmt: skip
    p.add_argument(
        "--start-timeout", type=float, default=30.0,
        help="lockstep: wall seconds to wait for the ECU's first status (default 30)",
    )  # fmt: skip
    p.add_argument(
        "--secoc-key", type=Path, default=None,
        help=f"SecOC key file (32 hex digits; default: the file named by ${KEY_ENV}); "
        "required: only commands authenticated with it are executed (docs/secoc.md)",
    )  # fmt: skip
    return p


MAX_WAIT_S = 3600.0
"""The longest ``--status-timeout`` / ``--start-timeout`` [s]."""


def option_errors(args: argparse.Namespace) -> list[str | None]:
    """One-line complaints about the numeric options (None for each one that is fine)."""
    from ecu.calib.loader import field_bounds
    from plant_sim.scenario import Scenario

    return [
        number_option_error(
            "--duration", args.duration, unit="s", **field_bounds(Scenario, "duration_s")
        ),
        number_option_error("--status-timeout", args.status_timeout, gt=0, le=MAX_WAIT_S, unit="s"),
        number_option_error("--start-timeout", args.start_timeout, gt=0, le=MAX_WAIT_S, unit="s"),
    ]


def main(argv: list[str] | None = None) -> int:
    args = parse_cli(build_parser(), argv)
    code = report_option_errors("plant-sim", option_errors(args))
    if code is not None:
        return code
    from plant_sim.node import PlantNode
    from plant_sim.sim import Simulation

    try:
        sim = Simulation.from_scenario(args.scenario)
    except ConfigError as exc:
        print(f"plant-sim: {exc}", file=sys.stderr)
        return 2
    try:
        bus = open_bus(args.bus)
    except BusSpecError as exc:
        print(f"plant-sim: {exc}", file=sys.stderr)
        return 2
    try:
        key = require_key(args.secoc_key)  # after the scenario and the bus: each as itself
    except SecOcKeyError as exc:
        print(f"plant-sim: {exc}", file=sys.stderr)
        bus.shutdown()
        return 2
    node = PlantNode(
        sim, bus, mode=args.mode, duration_s=args.duration,
        status_timeout_s=args.status_timeout, start_timeout_s=args.start_timeout, secoc_key=key,
    )  # fmt: skip
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: node.stop())
    try:
        node.run()
    finally:
        bus.shutdown()
    print(node.summary(), flush=True)
    ignore_late_stop_signals()
    return 0


if __name__ == "__main__":
    sys.exit(main())
