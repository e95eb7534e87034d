"""``hil``: run HIL scenarios (plant-sim and ecu over one bus, judged from the candump log).

    hil run SCENARIO [--out DIR] [--lockstep | --realtime] [--bus SPEC]
    hil list
    hil sweep FILE --out DIR [--workers N] [--backend local|ray] [--address ADDR]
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
    _add_sweep_parser(sub)
    args = parse_cli(p, argv)
    if args.cmd == "sweep":
        return sweep_main(args)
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


def _add_sweep_parser(sub) -> None:
    s = sub.add_parser(
        "sweep", help="run a sweep file's cases (lockstep, in parallel, resumable)",
        description="Run every case of a sweep file (docs/sweeps.md) as a lockstep 'hil run' "
        "on its own private bus; finished cases (OUT/cases/ID/result.json of the same case) "
        "are skipped. Exit 0: every case passed; 1: one did not; 2: a bad sweep file or "
        "option; 130: interrupted.",
    )  # fmt: skip
    s.add_argument("sweep", help="a sweep YAML file (or a name in hil_tests/sweeps/)")
    s.add_argument("--out", type=Path, required=True, help="output folder")
    s.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local backend: cases run at once (default: CPUs / 2, at least 1)",
    )
    s.add_argument("--backend", choices=("local", "ray"), default="local")
    s.add_argument(
        "--address",
        default=None,
        help="ray: an existing cluster (ray://HOST:10001, auto); default a local one",
    )
    s.add_argument(
        "--cpus-per-case",
        type=float,
        default=2.0,
        help="ray: the CPUs each case's task requests (default: %(default)s)",
    )
    s.add_argument(
        "--shared",
        action="store_true",
        help="ray: OUT is on a path every node sees (tasks write their cases there)",
    )
    s.add_argument(
        "--rerun-errors",
        action="store_true",
        help="run finished cases that ended in error or timeout again",
    )
    s.add_argument("--fresh", action="store_true", help="run every case again")
    s.add_argument("--no-figures", action="store_true", help="no heat maps")
    s.add_argument("--check", action="store_true",
                   help="only validate the sweep file and list its cases")  # fmt: skip


def sweep_main(args) -> int:
    import os

    from hil_tests.sweep import SweepError, expand, load_sweep

    workers = args.workers if args.workers is not None else max(1, (os.cpu_count() or 2) // 2)
    code = report_option_errors("hil", [
        number_option_error("--workers", workers, ge=1, le=1024),
        number_option_error("--cpus-per-case", args.cpus_per_case, gt=0, le=1024),
    ])  # fmt: skip
    if code is not None:
        return code
    if args.backend != "ray" and (args.address or args.shared):
        print("hil: --address and --shared are options of --backend ray", file=sys.stderr)
        return 2
    from ecu.calib.loader import ConfigError

    try:
        if args.check:
            sweep = load_sweep(args.sweep)
            for c in expand(sweep):
                print(c.case_id)
            return 0
        if args.backend == "ray":
            from hil_tests.sweep_run import ray_module

            ray_module()
        from dbc.bus.netns import NetnsError, namespace_argv

        try:
            namespace_argv(["true"])
        except NetnsError as exc:
            print(f"hil: {exc}", file=sys.stderr)
            return 2
        from hil_tests.sweep_run import run_sweep

        code, _ = run_sweep(
            args.sweep, args.out, workers=workers, backend=args.backend, address=args.address,
            cpus_per_case=args.cpus_per_case, shared=args.shared,
            rerun_errors=args.rerun_errors, fresh=args.fresh, figures=not args.no_figures,
        )  # fmt: skip
        return code
    except (SweepError, ConfigError, ImportError) as exc:
        print(f"hil: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
