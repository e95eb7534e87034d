"""ECU process benchmark: the whole 20 ms cycle against a recorded input stream.

Feeds the vehicle frames of a recorded log (default: the replay reference, 15 s of paper
Test 4: following, lane change) to the real ``EcuApp`` in replay mode (lockstep on
:class:`ecu.runtime.replay.ReplayBus`), and measures every cycle's compute time (receive,
supervision, tactical, ACC, planning hand-off, MPC, monitor, actuation, transmit; the planner
itself runs in its worker process as in the product). Reports median / p99 / max and the
cycles that would have missed a 20 ms deadline, as JSON and a text table.

    python benchmarks/bench_ecu.py [--log LOG] [--runs 3] [--scenario NAME] [--json-only]

Also reported: the same figures per stage (``ecu.core.CYCLE_STAGES``: rx, tactical, planning
hand-off, control, tx, from ``EcuCore.stats.stage_s``), the receive-side decode time
(``rx_decode``: in lockstep every frame is decoded as it arrives, before the cycle it feeds,
so it is timed around ``RxLayer.handle`` and added here; in realtime it is inside the cycle),
and the planner worker's own compute time per plan. ``--scenario`` takes the ECU's arguments
from a bundled scenario's ``ecu`` section (as ``hil run`` passes them) instead of the
reference's JSON, for a log recorded from that scenario.

Goal (issue): p99 <= 5 ms, max <= 10 ms, zero misses over a full scenario on this machine.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.bench_stats import median, percentile  # noqa: E402
from benchmarks.suite import summary  # noqa: E402
from dbc.codec import CanDatabase  # noqa: E402
from ecu.calib.ecu_config import load_ecu_config  # noqa: E402
from ecu.calib.road import load_road  # noqa: E402
from ecu.calib.vehicle import load_vehicle  # noqa: E402
from ecu.cli import build_parser, overrides_from  # noqa: E402
from ecu.core import CYCLE_STAGES  # noqa: E402
from ecu.runtime.app import EcuApp, RunMode  # noqa: E402
from ecu.runtime.config import resolve_config  # noqa: E402
from ecu.runtime.replay import ReplayBus, read_frames  # noqa: E402
from hil_tests.replay import REFERENCE_DIR, SCENARIO  # noqa: E402


class _TimedApp(EcuApp):
    """Records each cycle's compute time (the app's own measurement, start to status sent)."""

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        self.cycle_times_s: list[float] = []
        self.stage_times_s: dict[str, list[float]] = {k: [] for k in CYCLE_STAGES}
        self.decode_times_s: list[float] = []
        self.qp_solve_times_s: list[float] = []
        self.mpc_iterations: list[int] = []
        """OSQP iterations of each engaged cycle's MPC solve (issue #16: its budget)."""
        self._decode_s = 0.0
        handle = self.rx.handle
        timer = self.timer

        def timed_handle(*args, **kwargs):
            t0 = timer()
            try:
                return handle(*args, **kwargs)
            finally:
                self._decode_s += timer() - t0

        self.rx.handle = timed_handle  # type: ignore[method-assign]  # timed, same behaviour

    def cycle(self, now_s: float, step_echo: int, t_start: float, stall_s: float = 0.0) -> None:
        super().cycle(now_s, step_echo, t_start, stall_s)
        self.cycle_times_s.append(self.stats.compute_s)
        for k in CYCLE_STAGES:
            self.stage_times_s[k].append(self.core.stats.stage_s.get(k, 0.0))
        self.decode_times_s.append(self._decode_s)  # frames decoded since the last cycle
        self._decode_s = 0.0
        self.qp_solve_times_s.append(self.stats.qp_solve_s)
        out = self.core.last_out
        if self.core.engaged and out is not None:
            self.mpc_iterations.append(out.qp_iterations)


def scenario_ecu_args(name: str) -> list[str]:
    """The ``ecu`` arguments ``hil run`` gives for a bundled scenario (map and ``ecu`` section)."""
    from hil_tests.checks import parse_sections
    from hil_tests.runner import scenario_path
    from plant_sim.scenario import load_scenario

    sc = load_scenario(scenario_path(name))
    ecu, _ = parse_sections(sc.ecu, sc.checks)
    return ["--map", str(Path(sc.map_path).resolve()), *ecu.cli_args(Path(sc.source_dir))]


def run_detailed(log: Path, meta: dict, max_seconds: float | None = None) -> dict[str, Any]:
    """One replay of ``log``; per-cycle times [s] of the cycle, each stage, the rx decode and
    the MPC's QP solve, and the planner worker's compute time per plan (first cycle dropped:
    it builds the MPC)."""
    frames, _ = read_frames(log)
    if max_seconds is not None and frames:
        # the log's own clock (lockstep logs start at a fixed epoch): the first max_seconds
        t0 = frames[0].timestamp
        frames = [f for f in frames if f.timestamp - t0 <= max_seconds]
    own = {s.frame_id for s in CanDatabase().messages_sent_by("ADAS_ECU")}
    opt = build_parser().parse_args(list(meta["ecu_args"]))  # parsed as ``ecu`` parses them
    bus = ReplayBus(frames, own)
    try:
        ecu_config = load_ecu_config(REPO / opt.config) if opt.config else load_ecu_config()
        app = _TimedApp(
            resolve_config(ecu_config, overrides_from(opt), lockstep=True),
            load_vehicle(REPO / "ecu/calib/data/vehicles/e_class_sedan.yaml"),
            load_road(REPO / opt.map),
            bus,
            mode=RunMode.REPLAY,
            log=io.StringIO(),
        )
        app.run()
    finally:
        bus.shutdown()
    import gc

    gc.enable()
    gc.unfreeze()
    # the replay must be the recorded run: the ECU's frames as recorded, over the frames both
    # hold (a cut log ends with a sync whose answer it lacks; the replay ends with the
    # shutdown's disengage frames)
    recorded = [(f.frame_id, bytes(f.data)) for f in frames if f.frame_id in own]
    replayed = [(m.arbitration_id, bytes(m.data)) for m in bus.sent][:-3]
    mismatch = next(
        (i for i, (a, b) in enumerate(zip(recorded, replayed, strict=False)) if a != b), None
    )
    return {
        "first_mismatching_ecu_frame": mismatch,
        "cycle": app.cycle_times_s[1:],
        "stages": {k: v[1:] for k, v in app.stage_times_s.items()},
        "rx_decode": app.decode_times_s[1:],
        "qp_solve": app.qp_solve_times_s[1:],
        "mpc_iterations": app.mpc_iterations[1:],
        "plan": list(app.planner.stats.compute_times_s),
        "deadline_misses": app.stats.deadline_misses,
        "fallback_cycles": app.core.stats.fallback_cycles,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--log", type=Path, default=REFERENCE_DIR / f"{SCENARIO}.log.gz")
    p.add_argument("--runs", type=int, default=3)
    p.add_argument(
        "--scenario", default=None,
        help="take the ECU's arguments from this bundled scenario (default: the reference's)",
    )  # fmt: skip
    p.add_argument("--max-seconds", type=float, default=None, help="replay only this much")
    p.add_argument("--json-only", action="store_true", help="print only the JSON document")
    args = p.parse_args(argv)
    if args.scenario is not None:
        meta = {"scenario": args.scenario, "ecu_args": scenario_ecu_args(args.scenario)}
    else:
        meta = json.loads((REFERENCE_DIR / f"{SCENARIO}.json").read_text())
    runs = []
    details = []
    t0 = time.perf_counter()
    for _ in range(args.runs):
        d = run_detailed(args.log, meta, args.max_seconds)
        details.append(d)
        runs.append(np.asarray(d["cycle"]) * 1e3)
    ms = np.concatenate(runs)
    result = {
        "log": str(args.log),
        "runs": args.runs,
        "cycles": int(ms.size),
        "cycle_compute_ms": {
            "p50": median(ms),
            "p99": percentile(ms, 99),
            "max": float(ms.max()),
            "per_run_p50": [median(r) for r in runs],
        },
        "deadline_misses_20ms": int(np.sum(ms > 20.0)),
        "over_budget_18ms": int(np.sum(ms > 18.0)),
        "wall_s": time.perf_counter() - t0,
        "goal": {"p99_ms": 5.0, "max_ms": 10.0, "misses": 0},
    }
    rx_decode = np.concatenate([d["rx_decode"] for d in details])
    stages = {k: np.concatenate([d["stages"][k] for d in details]) for k in details[0]["stages"]}
    result["scenario"] = meta.get("scenario")
    result["ecu_args"] = list(meta["ecu_args"])
    result["stages_ms"] = {
        "rx_decode": summary(rx_decode, 1e3),
        **{k: summary(v, 1e3) for k, v in stages.items()},
    }
    result["cycle_with_rx_decode_ms"] = summary(ms / 1e3 + rx_decode, 1e3)
    result["mpc_qp_solve_ms"] = summary(np.concatenate([d["qp_solve"] for d in details]), 1e3)
    its = np.concatenate([np.asarray(d["mpc_iterations"], dtype=float) for d in details])
    result["mpc_iterations"] = (
        {
            "p50": median(its),
            "p99": percentile(its, 99),
            "max": float(its.max()),
            "n": int(its.size),
        }
        if its.size
        else None
    )
    plans = np.concatenate([d["plan"] for d in details])
    result["planner_compute_ms"] = summary(plans, 1e3) if plans.size else None
    result["fallback_cycles"] = int(sum(d["fallback_cycles"] for d in details))
    result["replay_matches_recording"] = all(
        d["first_mismatching_ecu_frame"] is None for d in details
    )
    result["first_mismatching_ecu_frame"] = [d["first_mismatching_ecu_frame"] for d in details]
    print(json.dumps(result, indent=2))
    if args.json_only:
        return 0
    c = result["cycle_compute_ms"]
    print(
        f"\nECU cycle over {ms.size} cycles: p50 {c['p50']:.2f} ms, p99 {c['p99']:.2f} ms, "
        f"max {c['max']:.2f} ms; > 20 ms: {result['deadline_misses_20ms']}"
    )
    for k, v in result["stages_ms"].items():
        print(f"  {k:<10} p50 {v['p50']:6.3f}  p99 {v['p99']:6.3f}  max {v['max']:6.3f} ms")
    if result["planner_compute_ms"] is not None:
        v = result["planner_compute_ms"]
        print(
            f"  planner (worker process, per plan, {v['n']} plans): p50 {v['p50']:.2f}  "
            f"p99 {v['p99']:.2f}  max {v['max']:.2f} ms"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
