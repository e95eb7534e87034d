"""Throughput and memory of ``canlog decode|stats|e2e`` on a candump log, this tree against a
baseline revision, side by side in the same run (issue #23, item 6).

Every case is its own process, ``nice -n 10 /usr/bin/time -v python -m dbc.log.canlog SUB LOG
--no-progress > /dev/null``: wall time, CPU time (user + sys) and maximum RSS, ``--runs`` times
(median reported). The baseline is ``git archive REV dbc`` unpacked in a temporary folder and
run from there (``PYTHONPATH``); on a big log it runs on the log's first ``--baseline-bytes``
(the old code takes minutes per 100 MB). Compressed logs (gzip, bzip2, xz of the first
``--compressed-bytes``) are decoded too, with the decompressor's own speed beside (Python's
gzip/bz2/lzma reading the file: the limit of those cases). On a shared machine compare the CPU
throughput (MB per CPU second): the wall time also counts the other processes' turns.

    python benchmarks/bench_canlog.py --log /tmp/23c/big.log --baseline 1626134 \\
        --out docs/perf --stem 2026-12-18-canlog

The same run writes ``STEM.json`` and ``STEM.md`` (machine, CPU, load before each case).
``--lines N`` generates a log (``dbc.log.synth.synthetic_log``) instead of ``--log``. The
profile of one case: ``python -m cProfile -s tottime -m dbc.log.canlog e2e LOG --no-progress``.
"""

from __future__ import annotations

import argparse
import bz2
import gzip
import itertools
import json
import lzma
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_stats import cpu_model  # noqa: E402

CASES: dict[str, list[str]] = {
    "decode": ["decode"],
    "decode --csv": ["decode", "--csv"],
    "stats": ["stats"],
    "e2e": ["e2e"],
}


def prefix(src: Path, nbytes: int, dst: Path) -> Path:
    """The first ``nbytes`` of ``src`` (whole lines) in ``dst``."""
    with src.open("rb") as fh:
        data = fh.read(nbytes)
        data = data[: data.rfind(b"\n") + 1]
    dst.write_bytes(data)
    return dst


def run_case(args: list[str], log: Path, pythonpath: str | None) -> dict[str, float]:
    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    cmd = ["nice", "-n", "10", "/usr/bin/time", "-v", sys.executable, "-m", "dbc.log.canlog",
           *args, str(log), "--no-progress"]  # fmt: skip
    load = os.getloadavg()[0]
    with open(os.devnull, "wb") as sink:
        p = subprocess.run(cmd, stdout=sink, stderr=subprocess.PIPE, env=env, cwd="/", check=False)
    err = p.stderr.decode(errors="replace")
    if p.returncode not in (0, 1):
        raise RuntimeError(f"{' '.join(cmd)}: exit {p.returncode}\n{err[-2000:]}")

    def field(name: str) -> str:
        m = re.search(rf"{re.escape(name)}: (.+)", err)
        assert m is not None, name
        return m.group(1).strip()

    wall = field("Elapsed (wall clock) time (h:mm:ss or m:ss)")
    parts = [float(x) for x in wall.split(":")]
    wall_s = sum(v * 60**i for i, v in enumerate(reversed(parts)))
    cpu_s = float(field("User time (seconds)")) + float(field("System time (seconds)"))
    rss_kb = int(field("Maximum resident set size (kbytes)"))
    return {"wall_s": wall_s, "cpu_s": cpu_s, "max_rss_mb": rss_kb / 1024, "load_1min": load}


def measure(args: list[str], log: Path, runs: int, pythonpath: str | None) -> dict:
    results = [run_case(args, log, pythonpath) for _ in range(runs)]
    size_mb = log.stat().st_size / 1e6
    wall = statistics.median(r["wall_s"] for r in results)
    cpu = statistics.median(r["cpu_s"] for r in results)
    return {
        "log": str(log),
        "log_mb": size_mb,
        "runs": runs,
        "median_wall_s": wall,
        "median_cpu_s": cpu,
        "mb_per_s_wall": size_mb / wall,
        "mb_per_cpu_s": size_mb / cpu,
        "max_rss_mb": max(r["max_rss_mb"] for r in results),
        "load_1min": [r["load_1min"] for r in results],
    }


def decompress_speed(path: Path, opener) -> float:  # noqa: ANN001 - gzip.open and the like
    """MB (decompressed) per second of reading ``path`` through ``opener`` in 1 MB reads."""
    t = time.perf_counter()
    n = 0
    with opener(path, "rb") as fh:
        while chunk := fh.read(1 << 20):
            n += len(chunk)
    return n / 1e6 / (time.perf_counter() - t)


def write_log(path: Path, lines: int) -> None:
    from dbc.codec import CanDatabase
    from dbc.log.synth import synthetic_log

    db = CanDatabase()
    with path.open("w", encoding="ascii") as fh:
        for line in itertools.islice(
            synthetic_log(db, lines / 1200.0 + 1.0, jitter_s=0.001), lines
        ):
            fh.write(line + "\n")


def markdown(report: dict) -> str:
    m = report["machine"]
    out = [
        f"# canlog throughput and memory, {report['date']}",
        "",
        f"Machine: {m['cpus']} x {m['cpu']}, {m['system']}, Python {m['python']}, "
        f"numpy {m['numpy']}; 1-min load average {m['load_before']:.2f} before the run "
        "(other engineers' runs share the machine: the CPU throughput is the figure to "
        "compare, the wall time counts their turns too). Every case `nice -n 10`, "
        f"{report['runs']} runs, medians.",
        "",
        f"Log: `{report['log']}`, {report['log_mb']:.0f} MB ({report['log_note']}).",
        "",
        "| case | tree | log MB | wall s | MB/s (wall) | MB per CPU s | max RSS MB | load |",
        "|---|---|---:|---:|---:|---:|---:|---|",
    ]
    for row in report["cases"]:
        r = row["result"]
        load = ", ".join(f"{x:.1f}" for x in r["load_1min"])
        out.append(
            f"| {row['case']} | {row['tree']} | {r['log_mb']:.0f} | {r['median_wall_s']:.1f} | "
            f"{r['mb_per_s_wall']:.1f} | {r['mb_per_cpu_s']:.1f} | {r['max_rss_mb']:.0f} | {load} |"
        )
    if report.get("compressed"):
        out += [
            "",
            "Compressed logs (this tree, `canlog decode`; the decompressor alone beside):",
            "",
            "| compression | MB (decompressed) | decode MB/s (wall) | MB per CPU s | "
            "decompress alone MB/s | max RSS MB |",
            "|---|---:|---:|---:|---:|---:|",
        ]
        for kind, c in report["compressed"].items():
            r = c["result"]
            out.append(
                f"| {kind} | {c['plain_mb']:.0f} | {c['plain_mb'] / r['median_wall_s']:.1f} | "
                f"{c['plain_mb'] / r['median_cpu_s']:.1f} | {c['decompress_mb_per_s']:.1f} | "
                f"{r['max_rss_mb']:.0f} |"
            )
    out += ["", report.get("note", ""), ""]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--log", type=Path, default=None, help="candump log (default: generate one)")
    p.add_argument("--lines", type=int, default=1_000_000, help="lines of a generated log")
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--baseline", default=None, help="git revision to compare with")
    p.add_argument("--baseline-bytes", type=int, default=100_000_000,
                   help="the baseline runs on this much of the log")  # fmt: skip
    p.add_argument("--compressed-bytes", type=int, default=100_000_000)
    p.add_argument("--cases", default=",".join(CASES), help="comma-separated: " + ", ".join(CASES))
    p.add_argument("--out", type=Path, default=None, help="folder for STEM.json and STEM.md")
    p.add_argument("--stem", default=datetime.now(UTC).strftime("%Y-%m-%d") + "-canlog")
    p.add_argument("--note", default="")
    ns = p.parse_args(argv)
    import numpy as np

    cases = [c.strip() for c in ns.cases.split(",") if c.strip()]
    with tempfile.TemporaryDirectory(prefix="bench_canlog_") as tmp_s:
        tmp = Path(tmp_s)
        log = ns.log
        note = "given"
        if log is None:
            log = tmp / "synthetic.log"
            write_log(log, ns.lines)
            note = f"{ns.lines} generated lines"
        report: dict = {
            "benchmark": "canlog throughput and memory",
            "date": datetime.now(UTC).isoformat(timespec="seconds"),
            "machine": {
                "cpu": cpu_model(),
                "cpus": os.cpu_count(),
                "system": f"{platform.system()} {platform.release()}",
                "python": platform.python_version(),
                "numpy": np.__version__,
                "load_before": os.getloadavg()[0],
            },
            "log": str(log),
            "log_mb": log.stat().st_size / 1e6,
            "log_note": note,
            "lines": sum(1 for _ in log.open("rb")),
            "runs": ns.runs,
            "baseline": ns.baseline,
            "note": ns.note,
            "cases": [],
        }
        base_path = None
        base_log = log
        if ns.baseline:
            base_dir = tmp / "baseline"
            base_dir.mkdir()
            archive = subprocess.run(["git", "-C", str(REPO), "archive", ns.baseline, "dbc"],
                                     check=True, capture_output=True).stdout  # fmt: skip
            subprocess.run(["tar", "-x", "-C", str(base_dir)], input=archive, check=True)
            base_path = str(base_dir)
            if log.stat().st_size > ns.baseline_bytes:
                base_log = prefix(log, ns.baseline_bytes, tmp / "baseline.log")
        for case in cases:
            args = CASES[case]
            if base_path is not None:  # side by side: old, then new, on the same machine
                print(f"{case}: baseline {ns.baseline} ...", file=sys.stderr)
                res = measure(args, base_log, ns.runs, base_path)
                report["cases"].append({"case": case, "tree": f"baseline {ns.baseline}",
                                        "result": res})  # fmt: skip
                if base_log != log:
                    res = measure(args, base_log, ns.runs, None)
                    report["cases"].append({"case": case, "tree": "this tree", "result": res})
            print(f"{case}: this tree ...", file=sys.stderr)
            res = measure(args, log, ns.runs, None)
            report["cases"].append({"case": case, "tree": "this tree", "result": res})
        if ns.compressed_bytes > 0:
            report["compressed"] = {}
            plain = prefix(log, ns.compressed_bytes, tmp / "plain.log")
            for kind, mod, suffix in (("gzip", gzip, ".gz"), ("bzip2", bz2, ".bz2"),
                                      ("xz", lzma, ".xz")):  # fmt: skip
                packed = tmp / ("c.log" + suffix)
                with plain.open("rb") as src, mod.open(packed, "wb") as dst:
                    shutil.copyfileobj(src, dst, 1 << 20)
                print(f"decode {kind} ...", file=sys.stderr)
                res = measure(["decode"], packed, ns.runs, None)
                report["compressed"][kind] = {
                    "plain_mb": plain.stat().st_size / 1e6,
                    "packed_mb": packed.stat().st_size / 1e6,
                    "decompress_mb_per_s": decompress_speed(packed, mod.open),
                    "result": res,
                }
                packed.unlink()
    text = markdown(report)
    print(json.dumps(report, indent=2))
    print(text)
    if ns.out is not None:
        ns.out.mkdir(parents=True, exist_ok=True)
        (ns.out / f"{ns.stem}.json").write_text(json.dumps(report, indent=2) + "\n")
        (ns.out / f"{ns.stem}.md").write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
