"""Throughput of ``canlog`` on a synthetic candump log (default 10^6 lines).

The log holds every periodic message of the DBC at its cycle time with 1 ms of send jitter
(``dbc.log.synth.synthetic_log``), about 1260 frames per second of bus time. Each case runs the
console script's code in this process (stdout to /dev/null), ``--runs`` times; the report gives
median / p99 / max wall time and lines per second at the median, as JSON then text on stdout.

    .venv/bin/python benchmarks/bench_canlog.py [--lines 1000000] [--runs 3]
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from dbc.codec import CanDatabase
from dbc.log import canlog
from dbc.log.reader import LogReader
from dbc.log.synth import synthetic_log

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_stats import median, percentile  # noqa: E402

CASES: dict[str, list[str]] = {
    "read (LogReader only)": [],
    "stats": ["stats"],
    "e2e": ["e2e"],
    "decode (table)": ["decode"],
    "decode --csv": ["decode", "--csv"],
    "decode --signals YawRate": ["decode", "--signals", "YawRate"],
}


def write_log(path: Path, lines: int) -> None:
    db = CanDatabase()
    duration_s = lines / 1200.0 + 1.0  # a little more bus time than needed, then cut
    with path.open("w", encoding="ascii") as fh:
        for line in itertools.islice(synthetic_log(db, duration_s, jitter_s=0.001), lines):
            fh.write(line + "\n")


def run_case(args: list[str], path: Path) -> float:
    with open(os.devnull, "w") as sink, contextlib.redirect_stdout(sink):
        t = time.perf_counter()
        if args:
            code = canlog.main([*args, str(path), "--no-progress"])
        else:
            code = 0
            for _ in LogReader(path):
                pass
        elapsed = time.perf_counter() - t
    if code != 0:
        raise RuntimeError(f"canlog {' '.join(args)} exited with {code}")
    return elapsed


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--lines", type=int, default=1_000_000)
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--log", type=Path, default=None, help="keep the synthetic log here")
    ns = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = ns.log or Path(tmp) / "synthetic.log"
        t = time.perf_counter()
        write_log(path, ns.lines)
        gen_s = time.perf_counter() - t
        results = {}
        for name, args in CASES.items():
            times = np.array([run_case(args, path) for _ in range(ns.runs)])
            med = median(times)
            results[name] = {
                "runs": ns.runs,
                "median_s": med,
                "p99_s": percentile(times, 99),
                "max_s": float(times.max()),
                "lines_per_s_at_median": ns.lines / med,
            }
        size = path.stat().st_size
    report = {
        "benchmark": "canlog throughput",
        "lines": ns.lines,
        "log_bytes": size,
        "generate_s": gen_s,
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0],
        "cases": results,
    }
    print(json.dumps(report, indent=2))
    print(f"\ncanlog on {ns.lines} lines ({size / 1e6:.0f} MB), {ns.runs} runs each:")
    print(f"  {'case':<26} {'median s':>9} {'p99 s':>8} {'max s':>8} {'lines/s':>10}")
    for name, r in results.items():
        print(
            f"  {name:<26} {r['median_s']:9.2f} {r['p99_s']:8.2f} {r['max_s']:8.2f} "
            f"{r['lines_per_s_at_median']:10.0f}"
        )
    print(f"  (1-min load average {report['load_average_1min']:.2f} on {report['cpus']} CPUs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
