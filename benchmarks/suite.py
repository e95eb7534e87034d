"""The performance suite: every benchmark of the project in one command, as JSON and Markdown.

    python benchmarks/suite.py [--quick] [--out DIR] [--stem NAME] [--sections a,b] [--note TEXT]

Sections (each runs in its own process where it patches or hardens the interpreter):

* ``ecu_cycle``: the whole ``EcuApp`` in lockstep on the input stream of each paper scenario
  (T3, T4, T5 recorded now by ``hil run NAME`` in lockstep, then replayed through
  ``ecu.runtime.replay.ReplayBus`` by ``benchmarks/bench_ecu.py``): per-cycle compute time by stage
  (rx decode, rx supervision, tactical + ACC, planning hand-off, control, tx), the planner
  worker's compute time per plan and the MPC's QP solve time; p50 / p99 / max over all runs.
* ``control``: the control step along lane changes (``bench_control.py``: linearisation,
  condensing, OSQP update/solve, whole step).
* ``planning``: path QP, speed planning variants, full planner (``bench_planning.py``).
* ``codec``: encode and decode frames/s of every DBC message through ``dbc.codec``
  (E2E CRC and counter, range checks).
* ``logger``: ``dbc.bus.logger.CandumpLogger`` writing candump lines to a file, fed from a
  synthetic in-process bus and from python-can's ``virtual`` bus.
* ``bus``: frames/s between two processes on the embedded bus, loss-checked
  (``python -m dbc.demo throughput``; needs the private network namespace).
* ``plant``: the plant simulator's real-time factor (``bench_plant.py``).
* ``canlog``: log-tool throughput (``bench_canlog.py``).

Writes ``DIR/NAME.json`` and ``DIR/NAME.md`` (default ``out/perf/suite.*``); the Markdown
starts with the paper's figures beside ours and describes the machine and its load. Exit 0
when every section ran (a section that fails is reported, the others still run). ``--quick``
is a smoke version (seconds, not minutes; the ECU section then replays the committed
reference log only). Timings are wall-clock on whatever else the machine runs: read medians.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import datetime as dt  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import shlex  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from importlib import metadata  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_stats import cpu_model, median, percentile  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
BENCH = REPO / "benchmarks"
BIN = Path(sys.executable).parent
SCHEMA = "cao-ecu-perf-suite/1"
SECTIONS = ("ecu_cycle", "control", "planning", "codec", "logger", "bus", "plant", "canlog")
PAPER_SCENARIOS = ("t3_lane_keep_bend90", "t4_overtake_straight", "t5_overtake_curved")
ECU_STAGES = ("rx_decode", "rx", "tactical", "planning", "control", "tx")


@dataclass(frozen=True)
class Budget:
    """How much work each section does (``--quick``: a smoke run)."""

    ecu_runs: int
    ecu_max_seconds: float | None
    record_scenarios: bool
    control_cycles: int
    planning_quick: bool
    codec_batches: int
    codec_frames_per_batch: int
    logger_runs: int
    logger_frames: int
    bus_runs: int
    bus_frames: int
    bus_rate_hz: float
    plant_runs: int
    plant_seconds: float
    canlog_lines: int
    canlog_runs: int


FULL = Budget(
    ecu_runs=5,
    ecu_max_seconds=None,
    record_scenarios=True,
    control_cycles=3000,
    planning_quick=False,
    codec_batches=60,
    codec_frames_per_batch=100,
    logger_runs=21,
    logger_frames=20_000,
    bus_runs=3,
    bus_frames=45_000,
    bus_rate_hz=4500.0,
    plant_runs=7,
    plant_seconds=10.0,
    canlog_lines=200_000,
    canlog_runs=3,
)
QUICK = Budget(
    ecu_runs=1,
    ecu_max_seconds=3.0,
    record_scenarios=False,
    control_cycles=100,
    planning_quick=True,
    codec_batches=5,
    codec_frames_per_batch=20,
    logger_runs=3,
    logger_frames=2000,
    bus_runs=1,
    bus_frames=1000,
    bus_rate_hz=2000.0,
    plant_runs=2,
    plant_seconds=1.0,
    canlog_lines=5000,
    canlog_runs=1,
)


def summary(values: Any, scale: float = 1.0) -> dict[str, float]:
    """p50 / p99 / max / mean of ``values * scale`` and the sample count."""
    a = np.asarray(values, dtype=float) * scale
    if a.size == 0:
        raise ValueError("no samples")
    return {
        "p50": median(a),
        "p99": percentile(a, 99),
        "max": float(a.max()),
        "mean": float(a.mean()),
        "n": int(a.size),
    }


# ------------------------------------------------------------------------------ the machine
def _memory_gib() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return round(int(line.split()[1]) / 2**20, 1)
    except OSError:
        pass
    return None


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", *args], cwd=REPO, capture_output=True, text=True, timeout=10, check=True
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def machine() -> dict[str, Any]:
    """What the figures were measured on (read from the OS; no network)."""
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {
        "cpu_model": cpu_model(),
        "logical_cpus": os.cpu_count(),
        "usable_cpus": len(os.sched_getaffinity(0)),
        "memory_gib": _memory_gib(),
        "kernel": platform.release(),
        "os": platform.platform(),
        "python": platform.python_version(),
        "versions": {
            d: _version(d) for d in ("numpy", "scipy", "osqp", "clarabel", "cantools", "python-can")
        },
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "load_average_start": list(os.getloadavg()),
        "git_commit": _git("rev-parse", "HEAD"),
        "git_tracked_changes": None if status is None else len(status.splitlines()),
    }


# ------------------------------------------------------------------------------ helpers
def first_json(text: str) -> Any:
    """The first JSON document in a benchmark's stdout (they print JSON and a text table)."""
    decoder = json.JSONDecoder()
    for i, line in enumerate(text.splitlines(keepends=True)):
        if line.startswith("{"):
            rest = "".join(text.splitlines(keepends=True)[i:])
            return decoder.raw_decode(rest)[0]
    raise ValueError("no JSON document in the output")


def run_bench(args: list[str], timeout_s: float, cwd: Path = REPO) -> Any:
    """Run a benchmark script or module in a fresh interpreter; its JSON document."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout_s,
        env=env,
        stdin=subprocess.DEVNULL,
    )
    if proc.returncode != 0:
        raise RuntimeError(
            f"{' '.join(args)} exited with {proc.returncode}:\n{proc.stderr[-3000:]}"
        )
    return first_json(proc.stdout)


# ------------------------------------------------------------------------------ ECU cycle
def record_scenario(name: str, out: Path, timeout_s: float = 900.0) -> dict[str, Any]:
    """Run ``hil run NAME`` in lockstep; its candump log is the replay's input stream."""
    proc = subprocess.run(
        [str(BIN / "hil"), "run", name, "--out", str(out), "--quiet", "--no-figures", "--lockstep"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout_s,
        stdin=subprocess.DEVNULL,
    )
    log = out / "candump.log"
    if not log.exists() or log.stat().st_size == 0:
        raise RuntimeError(f"hil run {name} wrote no log:\n{proc.stdout[-2000:]}")
    report = json.loads((out / "report.json").read_text())
    return {"hil_passed": report.get("passed"), "log": log}


def bench_ecu_cycle(b: Budget, scenarios: list[str], workdir: Path) -> dict[str, Any]:
    """The ECU cycle section: one entry per scenario; a scenario that fails is reported in
    ``errors`` and the others still run."""
    out: dict[str, Any] = {}
    errors: dict[str, str] = {}
    for name in scenarios:
        try:
            sc = _ecu_scenario(b, name, workdir)
        except Exception as exc:  # noqa: BLE001 - the other scenarios still run
            errors[name] = str(exc)
            continue
        if sc is not None:
            out[name] = sc
    if not out:
        raise RuntimeError(f"no scenario replayed: {errors or 'none selected'}")
    return {"scenarios": out, "errors": errors}


def _ecu_scenario(b: Budget, name: str, workdir: Path) -> dict[str, Any] | None:
    """Record (or take the reference of) one scenario and replay it; None: not in --quick."""
    from hil_tests.replay import REFERENCE_DIR, SCENARIO

    args = [str(BENCH / "bench_ecu.py"), "--runs", str(b.ecu_runs), "--json-only"]
    if b.ecu_max_seconds is not None:
        args += ["--max-seconds", str(b.ecu_max_seconds)]
    if b.record_scenarios:
        rec = record_scenario(name, workdir / name)
        args += ["--log", str(rec["log"]), "--scenario", name]
        source = f"recorded now: hil run {name} --lockstep"
        passed = rec["hil_passed"]
    elif name == SCENARIO:
        source = f"committed reference {REFERENCE_DIR.name}/{SCENARIO}.log.gz"
        passed = None
    else:
        return None  # --quick replays only the committed reference
    res = run_bench(args, timeout_s=1800.0)
    total = res["cycle_with_rx_decode_ms"]
    return {
        "input": source,
        "hil_passed": passed,
        "runs": res["runs"],
        "cycles": res["cycles"],
        "stages_ms": {k: res["stages_ms"][k] for k in ECU_STAGES},
        "cycle_total_ms": total,
        "mpc_qp_solve_ms": res["mpc_qp_solve_ms"],
        "planner_compute_ms": res["planner_compute_ms"],
        "deadline_misses_20ms": res["deadline_misses_20ms"],
        "fallback_cycles": res["fallback_cycles"],
        "replay_matches_recording": res.get("replay_matches_recording"),
        "first_mismatching_ecu_frame": res.get("first_mismatching_ecu_frame"),
        "ecu_args": res["ecu_args"],
    }


# ------------------------------------------------------------------------------ codec
def _mid_values(spec: Any, mux_value: int | None) -> dict[str, float]:
    """SI values in the middle of each signal's range (enums: their minimum)."""
    vals: dict[str, float] = {}
    for s in spec.signals.values():
        raw = s.minimum if s.is_enum else 0.5 * (s.minimum + s.maximum)
        vals[s.name] = raw * s.si_factor
    if spec.multiplexer is not None:
        vals[spec.multiplexer] = mux_value or 0
    return vals


def bench_codec(b: Budget) -> dict[str, Any]:
    """Encode (``FramePacker.encode``) and check + decode (``FrameParser.decode``) of every
    DBC message, timed per batch of frames; per-frame time p50/p99/max over the batches."""
    from dbc.codec import CanDatabase, FramePacker, FrameParser

    db = CanDatabase()
    pc = time.perf_counter
    n = b.codec_frames_per_batch
    res: dict[str, Any] = {}
    all_enc: list[float] = []
    all_dec: list[float] = []
    for spec in db.specs.values():
        packer = FramePacker(db)
        parser = FrameParser(db)
        k = spec.frames_per_cycle if spec.multiplexer else 1
        value_sets = [_mid_values(spec, i % k if spec.multiplexer else None) for i in range(k)]
        enc_us, dec_us = [], []
        for _ in range(b.codec_batches):
            t0 = pc()
            frames = [packer.encode(spec.name, value_sets[i % k]) for i in range(n)]
            t1 = pc()
            decoded = [parser.decode(f) for f in frames]
            t2 = pc()
            if any(d is None for d in decoded):
                raise RuntimeError(f"{spec.name}: own frames rejected: {dict(parser.rejected)}")
            enc_us.append((t1 - t0) / n * 1e6)
            dec_us.append((t2 - t1) / n * 1e6)
        all_enc += enc_us
        all_dec += dec_us
        e, d = summary(enc_us), summary(dec_us)
        res[spec.name] = {
            "encode_us_per_frame": e,
            "decode_us_per_frame": d,
            "encode_frames_per_s": 1e6 / e["p50"],
            "decode_frames_per_s": 1e6 / d["p50"],
        }
    e, d = summary(all_enc), summary(all_dec)
    return {
        "messages": res,
        "frames_per_batch": n,
        "batches_per_message": b.codec_batches,
        "all_messages": {
            "encode_us_per_frame": e,
            "decode_us_per_frame": d,
            "encode_frames_per_s": 1e6 / e["p50"],
            "decode_frames_per_s": 1e6 / d["p50"],
        },
    }


# ------------------------------------------------------------------------------ logger
def _bus_mix(n: int) -> list[Any]:
    """``n`` valid frames, every periodic DBC message in its bus proportions."""
    import can

    from dbc.codec import CanDatabase
    from dbc.log.synth import synthetic_log

    msgs = []
    for line in synthetic_log(CanDatabase(), n / 1000.0 + 1.0):
        stamp, _, frame = line.split(" ", 2)
        ident, data = frame.split("#")
        msgs.append(
            can.Message(
                arbitration_id=int(ident, 16),
                data=bytes.fromhex(data),
                is_extended_id=False,
                timestamp=float(stamp.strip("()")),
            )
        )
        if len(msgs) == n:
            return msgs
    raise RuntimeError("synthetic log too short")


def bench_logger(b: Budget, workdir: Path) -> dict[str, Any]:
    """Frames/s of ``CandumpLogger.run`` writing a candump file on disk."""
    import can

    from dbc.bus.logger import CandumpLogger

    class FeedBus(can.BusABC):
        """Hands out a fixed list of frames, then nothing (the synthetic feed)."""

        def __init__(self, frames: list[can.Message]) -> None:
            self._frames = iter(frames)
            self.channel_info = "feed"
            super().__init__(channel="feed")

        def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
            return next(self._frames, None), False

        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            raise RuntimeError("the synthetic feed only receives")

    frames = _bus_mix(b.logger_frames)
    path = workdir / "logger.log"

    def once(bus: can.BusABC) -> float:
        with path.open("w", encoding="ascii") as fh:
            logger = CandumpLogger(bus, fh, clock="wall")
            t0 = time.perf_counter()
            stats = logger.run(max_frames=len(frames))
            elapsed = time.perf_counter() - t0
        if stats.frames != len(frames):
            raise RuntimeError(f"logger wrote {stats.frames} of {len(frames)} frames")
        return elapsed

    feed_s = []
    for _ in range(b.logger_runs):
        bus = FeedBus(frames)
        feed_s.append(once(bus))
        bus.shutdown()
    channel = f"perf-suite-{os.getpid()}"
    virtual_s = []
    for _ in range(b.logger_runs):
        tx = can.Bus(interface="virtual", channel=channel)
        rx = can.Bus(interface="virtual", channel=channel)
        for m in frames:  # queued before the timed part: the logger drains a full queue
            tx.send(m)
        virtual_s.append(once(rx))
        tx.shutdown()
        rx.shutdown()
    lines = path.read_text().splitlines()
    if len(lines) != len(frames):
        raise RuntimeError("the log does not hold one line per frame")

    def figures(times: list[float]) -> dict[str, Any]:
        us = summary(times, 1e6 / len(frames))
        return {
            "us_per_frame": us,
            "frames_per_s_p50": 1e6 / us["p50"],
            "frames_per_s_at_p99_time": 1e6 / us["p99"],
        }

    return {
        "frames_per_run": len(frames),
        "runs": b.logger_runs,
        "synthetic_feed": figures(feed_s),
        "python_can_virtual_bus": figures(virtual_s),
        "bus_full_load_frames_per_s": full_load_frames_per_s(),
    }


def full_load_frames_per_s(bitrate: float = 500e3) -> float:
    """Frames/s of a 100 % loaded classic CAN bus of 8-byte standard frames (111 bits each
    with the interframe space, before bit stuffing: an upper bound)."""
    return bitrate / 111.0


# ------------------------------------------------------------------------------ bus
def bench_bus(b: Budget, workdir: Path) -> dict[str, Any]:
    runs = []
    for i in range(b.bus_runs):
        res = run_bench(
            [
                "-m",
                "dbc.demo",
                "throughput",
                "--count",
                str(b.bus_frames),
                "--rate",
                str(b.bus_rate_hz),
                "--out",
                str(workdir / f"bus{i}"),
            ],
            timeout_s=b.bus_frames / b.bus_rate_hz + 120.0,
        )
        s = res["sender"]
        runs.append(
            {
                "sent": s["sent"],
                "received": res["receiver"]["received"],
                "logged": res["log"]["frames"],
                "late_sends": s["late_sends"],
                "frames_per_s": s["sent"] / s["elapsed_s"],
                "ok": bool(res["ok"]),
            }
        )
    fps = [r["frames_per_s"] for r in runs]
    return {
        "requested_rate_hz": b.bus_rate_hz,
        "frames_per_run": b.bus_frames,
        "runs": runs,
        "frames_per_s_p50": median(fps),
        "lost_frames": int(sum(r["sent"] - r["received"] for r in runs)),
        "all_ok": all(r["ok"] for r in runs),
        "bus_full_load_frames_per_s": full_load_frames_per_s(),
    }


# ------------------------------------------------------------------------------ the rest
def bench_control(b: Budget) -> dict[str, Any]:
    return run_bench([str(BENCH / "bench_control.py"), "--cycles", str(b.control_cycles)], 1800)


def bench_planning(b: Budget) -> dict[str, Any]:
    args = [str(BENCH / "bench_planning.py"), "--json-only", "--sections", "path_qp,speed,planner"]
    if b.planning_quick:
        args += ["--quick", "--path-n", "100", "--speed-points", "100"]
    return run_bench(args, 3600)


def bench_plant(b: Budget) -> dict[str, Any]:
    return run_bench(
        [
            str(BENCH / "bench_plant.py"),
            "--runs",
            str(b.plant_runs),
            "--seconds",
            str(b.plant_seconds),
        ],
        1800,
    )


def bench_canlog(b: Budget) -> dict[str, Any]:
    return run_bench(
        [
            str(BENCH / "bench_canlog.py"),
            "--lines",
            str(b.canlog_lines),
            "--runs",
            str(b.canlog_runs),
            "--compressed-bytes",
            "0",
        ],
        1800,
    )


# ------------------------------------------------------------------------------ the paper
def paper_comparison(sections: dict[str, Any]) -> list[dict[str, Any]]:
    """Rows: a figure of the paper (sec. 5) or of DESIGN.md §8's prototype, and ours."""
    rows: list[dict[str, Any]] = []

    def ok(name: str) -> dict[str, Any] | None:
        s = sections.get(name)
        return s["result"] if s and s["status"] in ("ok", "partial") else None

    def row(
        item: str,
        source: str,
        theirs: str,
        ours: str,
        bar_ms: float | None = None,
        ours_ms: float | None = None,
        note: str = "",
    ) -> None:
        verdict = None
        if bar_ms is not None and ours_ms is not None:
            verdict = "below" if ours_ms < bar_ms else "above"
        rows.append(
            {
                "item": item,
                "source": source,
                "theirs": theirs,
                "ours": ours,
                "verdict": verdict,
                "note": note,
            }
        )

    def f3(s: dict[str, float], unit: str = "ms") -> str:
        return f"{s['p50']:.2f} / {s['p99']:.2f} / {s['max']:.2f} {unit} (p50/p99/max)"

    ecu = ok("ecu_cycle")
    for name, label, bar in (
        ("t4_overtake_straight", "T4 overtaking, straight", 10.0),
        ("t5_overtake_curved", "T5 overtaking, curved", 25.0),
    ):
        sc = ecu["scenarios"].get(name) if ecu else None
        if sc is None:
            continue
        c = sc["cycle_total_ms"]
        row(
            f"{label}: control-task cycle",
            "paper sec. 5",
            f"< {bar:g} ms per cycle",
            f3(c),
            bar,
            c["max"],
            "20 ms task: rx decode .. tx; bar checked against our max",
        )
        p = sc["planner_compute_ms"]
        if p is not None:
            row(
                f"{label}: path + speed plan",
                "paper sec. 5",
                f"< {bar:g} ms per cycle",
                f3(p),
                bar,
                p["p99"],
                "worker process, every 100 ms and on tactical events; checked at p99",
            )
    ctl = ok("control")
    if ctl is not None and "step" in ctl["timings"]:
        t = ctl["timings"]["step"]
        s = {"p50": t["median_ms"], "p99": t["p99_ms"], "max": t["max_ms"]}
        row(
            "MPC cycle, Np = 50 (OSQP)",
            "DESIGN §8 prototype",
            "1.9 ms median / 2.8 ms max",
            f3(s),
            2.8,
            t["max_ms"],
            "whole Controller.step (reference, linearise, condense, QP, monitor, actuation)",
        )
    pl = ok("planning")
    if pl is not None:
        path = pl.get("path_qp", {})
        t1 = path.get("test1_t1_cubic_n100")
        if t1 is not None:
            w = t1["wall_ms"]
            row(
                "Test 1 path QP (200 m, obstacle), n = 100",
                "paper sec. 5.1",
                "< 10 ms average",
                f"{w.get('mean', w['median']):.2f} ms mean; " + _f3p(w),
                10.0,
                w.get("mean", w["median"]),
                "warm workspace, repeated solves",
            )
        for n, theirs in ((100, 1.2), (400, 4.9)):
            lk = path.get(f"lane_keep_t3_bend90_n{n}")
            if lk is not None:
                w = lk["wall_ms"]
                row(
                    f"Path QP n = {n} (receding horizon, T3 bend)",
                    "DESIGN §8 prototype",
                    f"{theirs:g} ms median",
                    _f3p(w),
                    theirs,
                    w["median"],
                    "sparse OSQP, warm-started",
                )
        speed = pl.get("speed", {})
        for method, label, theirs in (
            ("socp_clarabel", "exact cone (Clarabel)", (9.0, 28.0)),
            ("envelope_qp", "polygon QP (prototype: PIQP) / ours: envelope QP (OSQP)", (2.9, 18.0)),
            ("envelope", "forward/backward-pass heuristic", (1.5, 1.5)),
        ):
            for npts, bar in zip((100, 300), theirs, strict=True):
                sp = speed.get(f"t3_bend90_{npts}pts_{method}")
                if sp is None:
                    continue
                w = sp["wall_ms"]
                th = f"{bar:g} ms" if method != "envelope" else "0.5-1.5 ms"
                row(
                    f"Speed plan {npts} pts, {label}",
                    "DESIGN §8 prototype",
                    th,
                    _f3p(w),
                    bar,
                    w["median"],
                )
        full = pl.get("planner")
        if full is not None:
            row(
                "Full Planner.plan (path n=100 + speed), T3 loop",
                "ours only",
                "-",
                _f3p(full["plan_wall_ms"]),
            )
    return rows


def _f3p(w: dict[str, float]) -> str:
    return f"{w['median']:.2f} / {w['p99']:.2f} / {w['max']:.2f} ms (p50/p99/max)"


# ------------------------------------------------------------------------------ Markdown
def markdown(doc: dict[str, Any]) -> str:
    m = doc["machine"]
    lines: list[str] = []
    add = lines.append
    add(f"# Performance suite, {doc['date_utc'][:10]}{' (quick)' if doc['quick'] else ''}")
    add("")
    add(
        f"Command: `{doc['command']}` ({doc['wall_s']:.0f} s wall). Commit "
        f"`{(m['git_commit'] or '?')[:12]}`"
        f"{' with uncommitted changes in the tree' if m['git_tracked_changes'] else ''}."
    )
    add("")
    add("## Machine")
    add("")
    v = m["versions"]
    load0 = m["load_average_start"]
    load1 = doc["load_average_end"]
    add(
        f"- CPU: {m['cpu_model']}, {m['logical_cpus']} logical CPUs "
        f"({m['usable_cpus']} usable), {m['memory_gib']} GiB RAM"
    )
    add(f"- Kernel {m['kernel']} ({m['os']})")
    add(
        f"- Python {m['python']}, numpy {v['numpy']}, scipy {v['scipy']}, OSQP {v['osqp']}, "
        f"Clarabel {v['clarabel']}, cantools {v['cantools']}, python-can {v['python-can']}; "
        f"OPENBLAS_NUM_THREADS={m['blas_threads']}"
    )
    add(
        f"- Load average (1/5/15 min): {load0[0]:.2f} / {load0[1]:.2f} / {load0[2]:.2f} at the "
        f"start, {load1[0]:.2f} / {load1[1]:.2f} / {load1[2]:.2f} at the end; the 1-min load "
        "before each section is in its table. A load near or above the CPU count means the "
        "benchmarks shared the cores with other work: read the medians, treat p99/max as upper "
        "bounds."
    )
    if doc.get("note"):
        add(f"- Note: {doc['note']}")
    add("")
    add("## The paper's figures beside ours")
    add("")
    add("| item | source | theirs | ours | ours vs bar | note |")
    add("|---|---|---|---|---|---|")
    for r in doc["paper_comparison"]:
        add(
            f"| {r['item']} | {r['source']} | {r['theirs']} | {r['ours']} | "
            f"{r['verdict'] or '-'} | {r['note']} |"
        )
    add("")
    add(
        "The paper's compute figures are from its own (MATLAB/CarSim) set-up on a different "
        "machine; the prototype figures of DESIGN.md §8 were measured on this machine type. "
        "Our ECU runs planning in a worker process beside the 20 ms control task, so a T4/T5 "
        "cycle and a plan are listed separately."
    )
    add("")
    for name in SECTIONS:
        sec = doc["sections"].get(name)
        if sec is None:
            continue
        add(f"## {name}")
        add("")
        add(
            f"{sec['status']}, {sec['wall_s']:.1f} s wall, 1-min load "
            f"{sec['load_1min_before']:.2f} before / {sec['load_1min_after']:.2f} after."
        )
        add("")
        if sec["status"] == "error":
            add("```")
            add(str(sec.get("error", ""))[-2000:])
            add("```")
            add("")
            continue
        _SECTION_MD[name](sec["result"], add)
        add("")
        for what, err in sec["result"].get("errors", {}).items():
            add(f"{what} failed:")
            add("")
            add("```")
            add(err[-2000:])
            add("```")
            add("")
    return "\n".join(lines) + "\n"


def _md_ecu(r: dict[str, Any], add: Callable[[str], None]) -> None:
    scs = r["scenarios"]
    add("| scenario | input stream | cycles | replay = recording | misses > 20 ms |")
    add("|---|---|---|---|---|")
    for name, sc in scs.items():
        verdict = {None: "", True: " (hil: PASSED)", False: " (hil: FAILED)"}[sc["hil_passed"]]
        same = {None: "-", True: "yes", False: "no"}[sc.get("replay_matches_recording")]
        if same == "no":
            first = sorted({i for i in sc["first_mismatching_ecu_frame"] if i is not None})
            same += f" (first differing ECU frame {', '.join(map(str, first))})"
        add(
            f"| {name} | {sc['input']}{verdict} | {sc['cycles']} ({sc['runs']} runs) | "
            f"{same} | {sc['deadline_misses_20ms']} |"
        )
    add("")
    add(
        "Compute time [ms] per 20 ms cycle, replayed in lockstep, p50 / p99 / max over all "
        "cycles of all runs. `rx_decode`: the frames decoded for the cycle (E2E, ranges); "
        "`rx`: supervision; `tactical`: tactical layer + ACC MPC; `planning`: the hand-off to "
        "the planner worker; `control`: LTV-MPC, monitor, actuation; `tx`: encode and send; "
        "`total`: the cycle including its decode. The planner's own compute time is per plan "
        "(worker process)."
    )
    add("")
    add("| stage | " + " | ".join(scs) + " |")
    add("|---|" + "---|" * len(scs))
    for stage in ECU_STAGES:
        add(
            f"| {stage} | "
            + " | ".join(_cell(sc["stages_ms"][stage]) for sc in scs.values())
            + " |"
        )
    add("| **total** | " + " | ".join(_cell(sc["cycle_total_ms"]) for sc in scs.values()) + " |")
    add(
        "| MPC QP solve (in control) | "
        + " | ".join(_cell(sc["mpc_qp_solve_ms"]) for sc in scs.values())
        + " |"
    )
    add(
        "| planner, per plan | "
        + " | ".join(
            f"{_cell(sc['planner_compute_ms'])} ({sc['planner_compute_ms']['n']} plans)"
            if sc["planner_compute_ms"]
            else "-"
            for sc in scs.values()
        )
        + " |"
    )


def _cell(s: dict[str, float]) -> str:
    return f"{s['p50']:.2f} / {s['p99']:.2f} / {s['max']:.2f}"


def _md_control(r: dict[str, Any], add: Callable[[str], None]) -> None:
    add(
        f"{r['controller']}, Np = {r['prediction_horizon']}, {r['cycles']} cycles along "
        "alternating 3.5 m lane changes at 20 m/s."
    )
    add("")
    add("| component | p50 ms | p99 ms | max ms |")
    add("|---|---|---|---|")
    for k, s in r["timings"].items():
        add(f"| {k} | {s['median_ms']:.3f} | {s['p99_ms']:.3f} | {s['max_ms']:.3f} |")
    add("")
    add(
        f"QP iterations median {r['qp_iterations']['median']:g}, max "
        f"{r['qp_iterations']['max']}; solved {100 * r['qp_solved_fraction']:.1f} %."
    )


def _md_planning(r: dict[str, Any], add: Callable[[str], None]) -> None:
    add("| case | p50 ms | p99 ms | max ms | mean ms | n |")
    add("|---|---|---|---|---|---|")
    for k, v in r.get("path_qp", {}).items():
        w = v["wall_ms"]
        add(f"| path QP {k} | {_row4(w)} |")
    for k, v in r.get("speed", {}).items():
        w = v["wall_ms"]
        add(f"| speed {k} | {_row4(w)} |")
    if "planner" in r:
        add(f"| full planner (T3 loop) | {_row4(r['planner']['plan_wall_ms'])} |")


def _row4(w: dict[str, float]) -> str:
    mean = w.get("mean")
    mean_s = f"{mean:.2f}" if mean is not None else "-"
    return f"{w['median']:.2f} | {w['p99']:.2f} | {w['max']:.2f} | {mean_s} | {w['n']}"


def _md_codec(r: dict[str, Any], add: Callable[[str], None]) -> None:
    add(
        f"`dbc.codec` per frame [us] over {r['batches_per_message']} batches of "
        f"{r['frames_per_batch']} frames per message (decode = E2E CRC + counter + range "
        "check + scaling)."
    )
    add("")
    add(
        "| message | encode p50 / p99 / max us | encode frames/s | decode p50 / p99 / max us "
        "| decode frames/s |"
    )
    add("|---|---|---|---|---|")
    for name, v in [*r["messages"].items(), ("all messages", r["all_messages"])]:
        add(
            f"| {name} | {_cell(v['encode_us_per_frame'])} | {v['encode_frames_per_s']:.0f} | "
            f"{_cell(v['decode_us_per_frame'])} | {v['decode_frames_per_s']:.0f} |"
        )


def _md_logger(r: dict[str, Any], add: Callable[[str], None]) -> None:
    add(
        f"`CandumpLogger` writing {r['frames_per_run']} frames (every DBC message in bus "
        f"proportions) to a file, {r['runs']} runs. A fully loaded 500 kbit/s bus carries at "
        f"most {r['bus_full_load_frames_per_s']:.0f} frames/s."
    )
    add("")
    add("| source | us per frame p50 / p99 / max | frames/s at p50 | frames/s at p99 time |")
    add("|---|---|---|---|")
    for k in ("synthetic_feed", "python_can_virtual_bus"):
        v = r[k]
        add(
            f"| {k} | {_cell(v['us_per_frame'])} | {v['frames_per_s_p50']:.0f} | "
            f"{v['frames_per_s_at_p99_time']:.0f} |"
        )


def _md_bus(r: dict[str, Any], add: Callable[[str], None]) -> None:
    add(
        f"SIM_Sync frames at {r['requested_rate_hz']:g} Hz between two processes on the "
        "embedded bus (udp_multicast in a private namespace), received, decoded and logged by "
        f"two more processes. Full-load bound: {r['bus_full_load_frames_per_s']:.0f} "
        "frames/s."
    )
    add("")
    add("| run | sent | received | logged | frames/s achieved | late sends | ok |")
    add("|---|---|---|---|---|---|---|")
    for i, run in enumerate(r["runs"]):
        add(
            f"| {i} | {run['sent']} | {run['received']} | {run['logged']} | "
            f"{run['frames_per_s']:.0f} | {run['late_sends']} | {run['ok']} |"
        )


def _md_plant(r: dict[str, Any], add: Callable[[str], None]) -> None:
    rtf = r["real_time_factor"]
    st = r["step_us"]
    add(
        f"Real-time factor (1 kHz, sedan + 2 traffic vehicles): median {rtf['median']:.1f}x, "
        f"min {rtf['min']:.1f}x, max {rtf['max']:.1f}x over {r['runs']} runs of "
        f"{r['simulated_seconds_per_run']:g} s (goal >= {r['goal']['real_time_factor']:g}x). "
        f"Step: p50 {st['median']:.1f} us, p99 {st['p99']:.1f} us, max {st['max']:.1f} us."
    )
    add("")
    add("| component | us per step (mean) |")
    add("|---|---|")
    for k, v in r["breakdown_us_per_step"].items():
        add(f"| {k} | {v:.2f} |")


def _md_canlog(r: dict[str, Any], add: Callable[[str], None]) -> None:
    add(
        f"`canlog` on {r['log_note']} ({r['log_mb']:.1f} MB), each case its own process, "
        f"{r['runs']} runs (medians); `benchmarks/bench_canlog.py` compares with a baseline."
    )
    add("")
    add("| case | wall s | MB/s (wall) | MB per CPU s | max RSS MB |")
    add("|---|---|---|---|---|")
    for row in r["cases"]:
        v = row["result"]
        add(
            f"| {row['case']} | {v['median_wall_s']:.2f} | {v['mb_per_s_wall']:.1f} | "
            f"{v['mb_per_cpu_s']:.1f} | {v['max_rss_mb']:.0f} |"
        )


_SECTION_MD: dict[str, Callable[[dict[str, Any], Callable[[str], None]], None]] = {
    "ecu_cycle": _md_ecu,
    "control": _md_control,
    "planning": _md_planning,
    "codec": _md_codec,
    "logger": _md_logger,
    "bus": _md_bus,
    "plant": _md_plant,
    "canlog": _md_canlog,
}


# ------------------------------------------------------------------------------ main
def run_suite(
    budget: Budget, sections: list[str], scenarios: list[str], workdir: Path
) -> dict[str, Any]:
    jobs: dict[str, Callable[[], dict[str, Any]]] = {
        "ecu_cycle": lambda: bench_ecu_cycle(budget, scenarios, workdir),
        "control": lambda: bench_control(budget),
        "planning": lambda: bench_planning(budget),
        "codec": lambda: bench_codec(budget),
        "logger": lambda: bench_logger(budget, workdir),
        "bus": lambda: bench_bus(budget, workdir),
        "plant": lambda: bench_plant(budget),
        "canlog": lambda: bench_canlog(budget),
    }
    out: dict[str, Any] = {}
    for name in SECTIONS:
        if name not in sections:
            continue
        print(f"suite: {name} ...", file=sys.stderr, flush=True)
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        entry: dict[str, Any] = {"load_1min_before": load}
        try:
            entry["result"] = jobs[name]()
            entry["status"] = "partial" if entry["result"].get("errors") else "ok"
        except Exception as exc:  # noqa: BLE001 - one failing section must not hide the rest
            entry["status"] = "error"
            entry["error"] = f"{exc}\n{traceback.format_exc(limit=3)}"
        entry["wall_s"] = time.perf_counter() - t0
        entry["load_1min_after"] = os.getloadavg()[0]
        print(f"suite: {name} {entry['status']} in {entry['wall_s']:.1f} s", file=sys.stderr)
        out[name] = entry
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke version (small budgets)")
    ap.add_argument("--out", type=Path, default=REPO / "out" / "perf", help="output directory")
    ap.add_argument("--stem", default="suite", help="output file names: STEM.json, STEM.md")
    ap.add_argument("--sections", default=",".join(SECTIONS), help="comma-separated subset")
    ap.add_argument(
        "--scenarios",
        default=",".join(PAPER_SCENARIOS),
        help="bundled scenarios for the ECU cycle section (default: %(default)s)",
    )
    ap.add_argument("--note", default="", help="free text for the report (e.g. the load)")
    args = ap.parse_args(argv)
    sections = [s.strip() for s in args.sections.split(",") if s.strip()]
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        ap.error(f"unknown section(s): {', '.join(unknown)}; known: {', '.join(SECTIONS)}")
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    budget = QUICK if args.quick else FULL
    argv_used = sys.argv[1:] if argv is None else argv
    t0 = time.perf_counter()
    doc: dict[str, Any] = {
        "schema": SCHEMA,
        "date_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "command": shlex.join(["python", "benchmarks/suite.py", *argv_used]),
        "quick": args.quick,
        "note": args.note,
        "budget": budget.__dict__,
        "machine": machine(),
    }
    with tempfile.TemporaryDirectory(prefix="perf-suite-") as tmp:
        doc["sections"] = run_suite(budget, sections, scenarios, Path(tmp))
    doc["load_average_end"] = list(os.getloadavg())
    doc["wall_s"] = time.perf_counter() - t0
    doc["paper_comparison"] = paper_comparison(doc["sections"])
    args.out.mkdir(parents=True, exist_ok=True)
    json_path = args.out / f"{args.stem}.json"
    md_path = args.out / f"{args.stem}.md"
    json_path.write_text(json.dumps(doc, indent=1) + "\n")
    text = markdown(doc)
    md_path.write_text(text)
    print(text)
    print(f"suite: wrote {json_path} and {md_path}", file=sys.stderr)
    failed = [k for k, v in doc["sections"].items() if v["status"] != "ok"]
    if failed:
        print(f"suite: failed sections: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
