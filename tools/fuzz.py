"""Long fuzzing run of every parser of outside input (issue #9, item 5).

    python -m tools.fuzz [--examples 20000] [--minutes N] [--seed S] [-k EXPR]
                         [--atheris SECONDS] [--atheris-targets T,...] [--no-hypothesis]

Phase 1, hypothesis: the property tests of ``tests/test_fuzz_yaml.py`` (every YAML loader:
vehicle, plant, maps, ECU/control/planning calibrations, scenarios), ``tests/test_fuzz_canlog.py``
(the candump readers), ``tests/test_fuzz_codec.py`` (frame codec, the ECU's receive layer) and
``tests/test_fuzz_cycle.py`` (the ECU's whole 20 ms cycle, issue #23) run in a pytest child
process with ``CAO_FUZZ_EXAMPLES`` examples per property (the suite's own counts are a few
hundred at most; the cycle fuzzer's examples take ~0.3 s each). With ``--minutes`` the round
is repeated with fresh seeds until the time is up (a round is never cut short, so a run may
end a little later). ``-k`` selects tests as pytest's ``-k`` does.

Phase 2, atheris (coverage-guided, libFuzzer; ``pip install atheris``), when ``--atheris`` is
given: each target fuzzes for that many seconds in its own child process, with the same
properties as the tests. Targets: ``canlog_line`` (``parse_line``), ``canlog_reader``
(``LogReader`` over a whole blob, odd chunk sizes), ``frame`` (``FrameParser.decode``),
``yaml`` (every loader, the loader picked by the first byte). Each starts from a corpus of
valid inputs (the bundled files, lines of a reference log) kept and grown in
``out/fuzz/corpus-TARGET/``. Crash inputs are written to ``out/fuzz/`` (libFuzzer's
``TARGET-crash-*`` files); rerun one with
``python -m tools.fuzz --atheris-worker TARGET out/fuzz/crash-...``.

Prints a summary (per round: tests, failures, seconds; per atheris target: runs, outcome) and
exits 1 if anything failed. Example: ``python -m tools.fuzz --examples 20000 --minutes 30``.
"""

from __future__ import annotations

import argparse
import os
import random
import re
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TEST_FILES = (
    "tests/test_fuzz_yaml.py",
    "tests/test_fuzz_canlog.py",
    "tests/test_fuzz_codec.py",
    "tests/test_fuzz_cycle.py",
)
ATHERIS_TARGETS = ("canlog_line", "canlog_reader", "frame", "yaml")


# --------------------------------------------------------------------------------------------
# phase 1: hypothesis through pytest
# --------------------------------------------------------------------------------------------
def _pytest_round(examples: int, seed: int, select: str | None) -> dict:
    with tempfile.TemporaryDirectory(prefix="cao_fuzz_") as tmp:
        junit = Path(tmp) / "junit.xml"
        cmd = [
            sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
            f"--hypothesis-seed={seed}", f"--junitxml={junit}", *TEST_FILES,
        ]  # fmt: skip
        if select:
            cmd += ["-k", select]
        env = {**os.environ, "CAO_FUZZ_EXAMPLES": str(examples), "PYTHONUNBUFFERED": "1"}
        t0 = time.monotonic()
        proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True)
        elapsed = time.monotonic() - t0
        tests, failed = 0, []
        if junit.exists():
            for case in ET.parse(junit).getroot().iter("testcase"):
                tests += 1
                if case.find("failure") is not None or case.find("error") is not None:
                    failed.append(f"{case.get('classname')}::{case.get('name')}")
    if proc.returncode not in (0, 1) and not failed:
        failed.append(f"pytest exited {proc.returncode}")
    return {
        "seed": seed,
        "tests": tests,
        "failed": failed,
        "seconds": elapsed,
        "output": proc.stdout[-20000:] + proc.stderr[-5000:],
    }


# --------------------------------------------------------------------------------------------
# phase 2: atheris targets (run in a child: ``--atheris-worker TARGET [libFuzzer args]``)
# --------------------------------------------------------------------------------------------
def _atheris_worker(target: str, libfuzzer_args: list[str]) -> None:  # pragma: no cover
    import atheris

    sys.path.insert(0, str(REPO))
    with atheris.instrument_imports(include=["dbc", "ecu", "plant_sim", "hil_tests"]):
        import io

        import can

        from dbc.log.reader import LogLineError, LogReader, parse_line
    if target == "canlog_line":

        def one(data: bytes) -> None:
            try:
                parse_line(data, 1)
            except LogLineError as exc:
                assert exc.line_no == 1

    elif target == "canlog_reader":

        def one(data: bytes) -> None:
            chunk = 1 + (data[0] if data else 0)
            blob = data[1:]
            reader = LogReader(io.BytesIO(blob), chunk_bytes=chunk, max_line_bytes=200)
            frames = list(reader)
            lines = blob.split(b"\n")
            if lines[-1] == b"":
                lines.pop()
            blank = sum(1 for raw in lines if len(raw) <= 200 and not raw.strip())
            assert reader.lines == len(lines)
            assert len(frames) + reader.bad_lines + blank == len(lines)
            assert all(1 <= e.line_no <= len(lines) for e in reader.errors)

    elif target == "frame":
        from dbc.codec import FrameParser
        from tests.test_fuzz_codec import DB, ECU_RX, ECU_TX, _counted, _in_range

        parser = FrameParser(DB, accept=ECU_RX, sent_by_self=ECU_TX)

        def one(data: bytes) -> None:
            fdp = atheris.FuzzedDataProvider(data)
            before = _counted(parser)
            ids = sorted(DB.by_id)
            fid = (
                ids[fdp.ConsumeIntInRange(0, len(ids) - 1)]
                if fdp.ConsumeBool()
                else fdp.ConsumeIntInRange(0, 0x1FFFFFFF)
            )
            msg = can.Message(
                arbitration_id=fid,
                is_extended_id=fdp.ConsumeBool(),
                is_remote_frame=fdp.ConsumeBool(),
                is_error_frame=fdp.ConsumeBool(),
                is_fd=fdp.ConsumeBool(),
                dlc=fdp.ConsumeIntInRange(0, 15),
                data=fdp.ConsumeBytes(fdp.ConsumeIntInRange(0, 64)),
                check=False,
            )
            out = parser.decode(msg)
            assert _counted(parser) == before + 1
            if out is not None:
                _in_range(out.name, out.values)

    elif target == "yaml":
        from tests.test_fuzz_yaml import TARGETS, load_and_check

        def one(data: bytes) -> None:
            if not data:
                return
            load_and_check(TARGETS[data[0] % len(TARGETS)], data[1:], name="atheris.yaml")

    else:
        raise SystemExit(f"unknown atheris target {target!r} (known: {', '.join(ATHERIS_TARGETS)})")
    atheris.Setup([sys.argv[0], *libfuzzer_args], one)
    atheris.Fuzz()


def _seed_corpus(target: str, corpus: Path) -> None:
    """Start libFuzzer from valid inputs: the bundled YAML files, lines of a reference log."""
    corpus.mkdir(parents=True, exist_ok=True)
    if target == "yaml":
        sys.path.insert(0, str(REPO))
        from tests.test_fuzz_yaml import TARGETS

        for i, t in enumerate(TARGETS):
            (corpus / f"seed-{i:02d}").write_bytes(bytes([i]) + t.text.encode())
        return
    logs = sorted((REPO / "hil_tests" / "reference").glob("*.log*"))
    lines: list[bytes] = []
    if logs:
        import gzip

        opener = gzip.open if logs[0].suffix == ".gz" else open
        with opener(logs[0], "rb") as fh:
            lines = [fh.readline().rstrip(b"\n") for _ in range(400)]
    if target == "canlog_line":
        for i, line in enumerate(lines[:: max(1, len(lines) // 40)]):
            (corpus / f"seed-{i:02d}").write_bytes(line)
    elif target == "canlog_reader" and lines:
        (corpus / "seed-00").write_bytes(b"\x07" + b"\n".join(lines[:60]) + b"\n")


def _atheris_run(target: str, seconds: int, out_dir: Path) -> dict:
    out_dir.mkdir(parents=True, exist_ok=True)
    corpus = out_dir / f"corpus-{target}"
    _seed_corpus(target, corpus)
    cmd = [
        sys.executable, "-m", "tools.fuzz", "--atheris-worker", target, "--",
        f"-max_total_time={seconds}", "-rss_limit_mb=2048", "-timeout=20",
        f"-artifact_prefix={out_dir}/{target}-", "-print_final_stats=1", str(corpus),
    ]  # fmt: skip
    t0 = time.monotonic()
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    text = proc.stdout + proc.stderr
    runs = re.findall(r"stat::number_of_executed_units:\s*(\d+)", text)
    crashes = sorted(set(re.findall(r"Test unit written to (\S+)", text)))
    return {
        "target": target,
        "runs": int(runs[-1]) if runs else None,
        "seconds": time.monotonic() - t0,
        "ok": proc.returncode == 0,
        "crashes": crashes,
        "output": text[-6000:],
    }


# --------------------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--atheris-worker"]:
        if len(argv) < 2:
            raise SystemExit("--atheris-worker needs a target")
        rest = argv[2:]
        _atheris_worker(argv[1], rest[1:] if rest[:1] == ["--"] else rest)
        return 0
    p = argparse.ArgumentParser(
        prog="tools/fuzz.py",
        description="Long fuzzing run of the parsers of outside input (see the module docstring).",
    )
    p.add_argument("--examples", type=int, default=20000, help="examples per property")
    p.add_argument("--minutes", type=float, default=None,
                   help="repeat the hypothesis round with fresh seeds for this long")  # fmt: skip
    p.add_argument("--seed", type=int, default=None, help="seed of the first round")
    p.add_argument("-k", dest="select", default=None, help="pytest -k expression")
    p.add_argument("--no-hypothesis", action="store_true", help="skip phase 1")
    p.add_argument("--atheris", type=int, default=0, metavar="SECONDS",
                   help="fuzz each atheris target for this long (0: no atheris phase)")  # fmt: skip
    p.add_argument("--atheris-targets", default=",".join(ATHERIS_TARGETS))
    p.add_argument("--out", type=Path, default=REPO / "out" / "fuzz", help="crash inputs")
    ns = p.parse_args(argv)
    if ns.examples < 1:
        p.error("--examples must be >= 1")
    rounds: list[dict] = []
    t_start = time.monotonic()
    if not ns.no_hypothesis:
        seed = ns.seed if ns.seed is not None else random.SystemRandom().randrange(2**32)
        deadline = t_start + 60.0 * ns.minutes if ns.minutes else None
        while True:
            r = _pytest_round(ns.examples, seed, ns.select)
            rounds.append(r)
            print(
                f"hypothesis round {len(rounds)}: seed {seed}, {r['tests']} tests, "
                f"{len(r['failed'])} failed, {r['seconds']:.0f} s",
                flush=True,
            )
            if r["failed"]:
                print(r["output"])
                break
            if deadline is None or time.monotonic() >= deadline:
                break
            seed = (seed * 6364136223846793005 + 1442695040888963407) % 2**32
    ath: list[dict] = []
    if ns.atheris:
        try:
            import atheris  # noqa: F401
        except ImportError:
            print("atheris is not installed (pip install atheris): atheris phase skipped")
        else:
            for target in [t for t in ns.atheris_targets.split(",") if t]:
                a = _atheris_run(target, ns.atheris, ns.out)
                ath.append(a)
                runs = "?" if a["runs"] is None else f"{a['runs']}"
                print(
                    f"atheris {target}: {runs} runs in {a['seconds']:.0f} s, "
                    f"{'ok' if a['ok'] else 'FAILED'}"
                    + (f", crash inputs: {', '.join(a['crashes'])}" if a["crashes"] else ""),
                    flush=True,
                )
                if not a["ok"]:
                    print(a["output"])
    failed = [f for r in rounds for f in r["failed"]] + [a["target"] for a in ath if not a["ok"]]
    print("\nsummary")
    print(f"  examples per property: {ns.examples}")
    print(
        f"  hypothesis: {len(rounds)} round(s), {sum(r['tests'] for r in rounds)} test runs, "
        f"{sum(len(r['failed']) for r in rounds)} failed"
    )
    for a in ath:
        print(f"  atheris {a['target']}: {a['runs']} runs, {'ok' if a['ok'] else 'FAILED'}")
    print(f"  total {time.monotonic() - t_start:.0f} s: {'FAILED' if failed else 'all passed'}")
    for f in failed:
        print(f"  failed: {f}")
    return 1 if failed else 0


if __name__ == "__main__":
    if __package__ in (None, ""):  # run as a script: make the project importable
        sys.path.insert(0, str(REPO))
    sys.exit(main())
