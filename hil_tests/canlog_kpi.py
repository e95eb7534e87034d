"""``canlog kpi LOG --scenario S``: the HIL report (KPIs and checks) of any log of a run.

The CAN layer (dbc/) imports nothing of the bench: this subcommand reaches ``canlog`` as a
plugin, the entry point ``kpi = "hil_tests.canlog_kpi:command"`` of the group
``canlog.commands`` (pyproject.toml). Only ``dbc`` is imported at load time (``canlog --help``
loads every plugin); the judge is imported when the command runs.
"""

from __future__ import annotations

import argparse
import json
import sys
import zlib
from pathlib import Path

from dbc.cli_util import parse_cli
from dbc.log.canlog import CanlogCommand, read_whole_log


def kpi_main(args: list[str]) -> int:
    """``canlog kpi LOG --scenario S``: the HIL report (KPIs and checks) of any log of a run."""
    p = argparse.ArgumentParser(
        prog="canlog kpi",
        description="KPIs and checks of a logged run of a HIL scenario. Exit code 0 passed, "
        "1 failed, 2 bad input, 3 failed on a disturbed bench (a witnessed stall of the machine "
        "as long as the ECU's shortest input timeout: the run does not judge the ECU).",
    )
    p.add_argument("log", type=Path)
    p.add_argument("--scenario", required=True, help="bundled scenario name or a YAML file")
    p.add_argument("--json", action="store_true", help="the whole report as JSON")
    p.add_argument(
        "--platform-stalls", type=Path, nargs="+", default=None, metavar="FILE",
        help="the platform witnesses' records of the run (default: platform-stalls.cpu*.jsonl "
        "beside the log): deadline misses inside a machine stall are reported as the platform's",
    )  # fmt: skip
    ns = parse_cli(p, args)
    from ecu.calib.loader import ConfigError
    from hil_tests.fmt import check_lines
    from hil_tests.runner import disturbed_bench_message, judge_log, verdict_exit_code

    # the log must be one (not a directory, an empty file, garbage), and its bad lines are
    # listed with their numbers as by every subcommand; the report counts them
    if str(ns.log) == "-":
        p.error("LOG must be a file (the report reads it more than once)")
    if not read_whole_log(p.prog, ns.log):
        return 2
    try:
        report = judge_log(ns.log, ns.scenario, platform_stalls=ns.platform_stalls)
    except OSError as exc:  # a scenario or stall record that is missing or unreadable
        what = f"cannot read {exc.filename}: {exc.strerror}" if exc.filename else str(exc)
        print(f"canlog kpi: {what}", file=sys.stderr)
        return 2
    except (EOFError, zlib.error, ConfigError, ValueError) as exc:
        print(f"canlog kpi: {exc}", file=sys.stderr)
        return 2
    if ns.json:
        print(json.dumps(report, indent=2, default=str))
    else:
        print("\n".join(check_lines(report)))
        print(f"{'PASSED' if report['passed'] else 'FAILED'}: {report['scenario']}, {ns.log}")
        note = disturbed_bench_message(report)
        if note:
            print(note)
    return verdict_exit_code(report)


#: The entry point of the group ``canlog.commands`` (pyproject.toml).
command = CanlogCommand(
    help="the HIL report of a logged run: KPIs and the scenario's checks", main=kpi_main
)
