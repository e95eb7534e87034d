"""``plant-sim``: the vehicle plant simulator process on the bench bus."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from dbc.bus import DEFAULT_BUS_SPEC, BusSpecError, open_bus
from dbc.cli_util import ignore_late_stop_signals, parse_cli
from ecu.config import ConfigError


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
    return p


def main(argv: list[str] | None = None) -> int:
    args = parse_cli(build_parser(), argv)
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
    node = PlantNode(
        sim, bus, mode=args.mode, duration_s=args.duration,
        status_timeout_s=args.status_timeout, start_timeout_s=args.start_timeout,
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
