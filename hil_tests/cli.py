"""``hil``: run HIL scenarios (plant-sim and ecu over one bus, judged from the candump log).

    hil run SCENARIO [--out DIR] [--lockstep | --realtime] [--bus SPEC]
    hil list
    hil demo [--out DIR]    the bus demo (vehicle and ECU nodes exchanging DBC frames)

``hil run`` exits 0 only if every check of the scenario passed: 1 if one failed (or the bench
could not run it: a process died, fell silent or ran out of time), 2 on a bad scenario or
option (checked before anything starts: the scenario against its map, its vehicle and ``ecu``
section, the bus spec, the limits; one line on stderr), 3 if one failed on a disturbed bench
(a realtime run during which the machine did not run a CPU for as long as the ECU's shortest
input timeout, as its platform witnesses saw: the run does not judge the ECU; run it again).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dbc.bus.spec import DEFAULT_BUS_SPEC, BusSpecError
from dbc.cli_util import number_option_error, parse_cli, report_option_errors


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="hil", description="Run HIL scenarios on the bench bus.")
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run one scenario and judge it from its log")
    r.add_argument("scenario", help="bundled scenario name (see 'hil list') or a YAML file")
    r.add_argument("--out", type=Path, default=None, help="output dir (default out/SCENARIO)")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--lockstep", dest="mode", action="store_const", const="lockstep")
    g.add_argument("--realtime", dest="mode", action="store_const", const="realtime")
    r.add_argument("--bus", default=DEFAULT_BUS_SPEC, help="bus spec (default: %(default)s)")
    r.add_argument("--quiet", action="store_true", help="no progress lines")
    r.add_argument("--no-figures", action="store_true")
    r.add_argument("--timeout", type=float, default=None, help="wall-clock limit [s]")
    r.add_argument(
        "--logger", choices=("canlog", "candump"), default="canlog",
        help="who writes candump.log: canlog record (default) or can-utils candump -L "
        "(socketcan buses only)",
    )  # fmt: skip
    d = sub.add_parser("demo", help="bus demo on the embedded default bus")
    d.add_argument("--out", type=Path, default=Path("out/bus-demo"))
    d.add_argument("--duration", type=float, default=3.0)
    sub.add_parser("list", help="list the bundled scenarios")
    args = parse_cli(p, argv)
    if args.cmd == "list":
        from hil_tests.runner import SCENARIO_DIR, list_scenarios
        from plant_sim.scenario import load_scenario

        for name in list_scenarios():
            sc = load_scenario(SCENARIO_DIR / f"{name}.yaml")
            print(f"{name:<28} {sc.duration_s:5.0f} s  {sc.description}")
        return 0
    if args.cmd == "demo":
        code = report_option_errors(
            "hil", [number_option_error("--duration", args.duration, gt=0, le=3600, unit="s")]
        )
        if code is not None:
            return code
        from dbc.demo import main as demo_main

        return demo_main(["bus", "--out", str(args.out), "--duration", str(args.duration)])
    from ecu.calib.loader import ConfigError
    from hil_tests.runner import (
        check_bus_spec,
        check_timeout,
        disturbed_bench_message,
        run_mode,
        run_scenario,
        scenario_path,
        validate_scenario,
        verdict_exit_code,
    )

    # everything that can be checked is checked before anything starts (exit 2, one line)
    try:
        check_timeout(args.timeout)
        check_bus_spec(args.bus)
        path = scenario_path(args.scenario)
        sc = validate_scenario(path)
    except (FileNotFoundError, ConfigError, BusSpecError, ValueError) as exc:
        print(f"hil: {exc}", file=sys.stderr)
        return 2
    from dbc.bus.netns import reexec_in_namespace_if_needed

    if args.bus.startswith("udp_multicast"):
        reexec_in_namespace_if_needed()
    from dbc.bus.spec import open_bus

    try:  # the bus opens here (inside its namespace), or the run cannot start
        open_bus(args.bus).shutdown()
    except BusSpecError as exc:
        print(f"hil: {exc}", file=sys.stderr)
        return 2
    out = args.out or Path("out") / path.stem
    try:
        mode = run_mode(sc, args.mode, quiet=args.quiet)
        print(f"hil: {path.stem} ({mode}) on {args.bus} -> {out}", flush=True)
        res = run_scenario(
            path, out, mode=mode, bus_spec=args.bus, quiet=args.quiet,
            figures=not args.no_figures, timeout_s=args.timeout, logger=args.logger,
        )  # fmt: skip
    except (ConfigError, BusSpecError) as exc:
        print(f"hil: {exc}", file=sys.stderr)
        return 2
    if not res.report.get("judged", True):
        print(f"hil: FAILED: {res.report['failure']}")
        print(f"  report:  {out / 'report.json'}")
        return 1
    from hil_tests.fmt import check_lines

    print("\n".join(check_lines(res.report)))
    known = {r["name"]: r["known_failure"] for r in res.report.get("checks", [])
             if "known_failure" in r}  # fmt: skip
    code = verdict_exit_code(res.report)
    print(f"hil: {'PASSED' if res.passed else 'FAILED'}")
    if known and not res.passed:
        unexpected = res.report.get("unexpected_failures", [])
        issues = ", ".join(f"#{n}" for n in sorted({k["issue"] for k in known.values()}))
        print(f"hil: {len(known)} known failure(s) (open issues {issues}); "
              f"{len(unexpected)} not declared")  # fmt: skip
    note = disturbed_bench_message(res.report)
    if note:
        print(f"hil: {note}")
    print(f"  log:     {out / 'candump.log'}")
    print(f"  report:  {out / 'report.json'}, {out / 'report.md'}")
    for f in res.report.get("figures", []):
        print(f"  figure:  {f}")
    return code


if __name__ == "__main__":
    sys.exit(main())
