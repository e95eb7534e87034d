"""Plant simulator speed: real-time factor of the sedan + two traffic vehicles at 1 kHz, and
a per-step breakdown by component.

Run: ``.venv/bin/python benchmarks/bench_plant.py [--runs 7] [--seconds 10]``. Prints a JSON
document and a text summary to stdout. Timings are CPU wall time on a shared machine: read
the medians. The scenario is a T4-like overtaking set-up on the T5 curved map: host at 20 m/s
weaving gently with throttle and brake pulses, one slower vehicle ahead in its lane and one in
the other lane changing lanes, so every code path (ABS, shifts, lock-up, traffic scripting,
collision broad phase, road projection) is exercised.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

from ecu.calib.road import load_road
from plant_sim.plant_config import load_plant
from plant_sim.scenario import HostInit, LaneChange, SpeedPhase, TrafficSpec, Trigger
from plant_sim.sim import ActuatorCommands, Simulation

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_stats import median, percentile  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

VEHICLE_FILE = REPO / "ecu" / "calib" / "data" / "vehicles" / "e_class_sedan.yaml"
MAP_FILE = REPO / "ecu" / "calib" / "data" / "maps" / "t5_curved.yaml"


def build() -> Simulation:
    vehicle, plant = load_plant(VEHICLE_FILE)
    road = load_road(MAP_FILE)
    traffic = [
        TrafficSpec(
            name="slow",
            gap_m=30.0,
            lane=0,
            speed_mps=15.0,
            speed_profile=[SpeedPhase(Trigger(time_s=4.0), 12.0, 1.0)],
        ),
        TrafficSpec(
            name="other",
            station_m=120.0,
            lane=1,
            speed_mps=17.0,
            lane_changes=[LaneChange(Trigger(time_s=3.0), duration_s=4.0, lane=0)],
        ),
    ]
    return Simulation(
        vehicle, plant, road, HostInit(station_m=5.0, lane=0, speed_mps=20.0), traffic
    )


def commands(n: int, dt: float) -> list[ActuatorCommands]:
    out = []
    for k in range(n):
        t = k * dt
        brake = 2500.0 if (t % 5.0) > 4.2 else 0.0
        out.append(
            ActuatorCommands(0.3 * math.sin(0.8 * t), 0.0, brake, 0.0 if brake else 0.25, True)
        )
    return out


def run_once(seconds: float, per_step: bool) -> tuple[float, list[int]]:
    sim = build()
    n = int(round(seconds / sim.dt))
    cmds = commands(n, sim.dt)
    durations: list[int] = []
    pc = time.perf_counter_ns
    t0 = time.perf_counter()
    if per_step:
        for c in cmds:
            a = pc()
            sim.step(c)
            durations.append(pc() - a)
    else:
        for c in cmds:
            sim.step(c)
    wall = time.perf_counter() - t0
    return n * sim.dt / wall, durations


def component_breakdown(n: int = 5000) -> dict[str, float]:
    """Mean cost [us per plant step] of each part, called as ``Simulation.step`` calls it, each
    on a fresh simulation advanced 0.5 s into the scenario (so no part perturbs another)."""
    cmd = ActuatorCommands(0.05, 0.0, 0.0, 0.25, True)
    fr = [0.0] * 4
    slips = [0.0] * 4
    parts = {
        "vehicle (two-track, 4 MF tyres)": lambda s: (
            lambda: s.car.step(s.dt, 0.003, 200.0, fr, 0.9, 0.9, 0.0)
        ),
        "brakes + ABS": lambda s: lambda: s.brakes.step(0.0, 0.25, s.car.u_mps, slips),
        "steering (EPS)": lambda s: lambda: s.eps.step(0.05),
        "powertrain (engine, converter, gearbox)": lambda s: (
            lambda: (
                s.powertrain.drive_torque(
                    0.25, 0.0, s.car.omega_radps[2], s.car.omega_radps[3], 0.0
                ),
                s.powertrain.advance(s.car.omega_radps[2], s.car.omega_radps[3]),
            )
        ),
        "wheel slips for ABS/ASR": lambda s: lambda: [s.car.wheel_slip(i, 1.0) for i in range(4)],
        "traffic scripting (2 vehicles)": lambda s: (
            lambda: [tv.step(s.dt, 1.0, 0.0) for tv in s.traffic]
        ),
        "host road extrapolation": lambda s: (
            lambda: s.host_road.extrapolate(s.dt, s.car.u_mps, s.car.v_mps, s.car.psi_rad)
        ),
        "road projection + friction + departure (every step; 1 in 10 in the loop)": lambda s: (
            lambda: (
                s.host_road.project(s.car.x_m, s.car.y_m),
                s._update_friction(),
                s._check_departure(),
            )
        ),
        "collision broad phase": lambda s: s._check_collisions,
        "full Simulation.step": lambda s: lambda: s.step(cmd),
        "sensors: radar scan (per call, node at 20 Hz)": lambda s: s.radar,
        "sensors: imu+wheels+loc+steer+pt (per call, node at 100 Hz)": lambda s: (
            lambda: (
                s.imu(),
                s.wheel_speeds(),
                s.localisation(),
                s.steering(),
                s.powertrain_status(),
            )
        ),
    }
    out: dict[str, float] = {}
    pc = time.perf_counter
    for name, factory in parts.items():
        sim = build()
        sim.run(500, cmd)
        fn = factory(sim)
        reps = n if "projection" not in name and "sensors" not in name else n // 5
        t0 = pc()
        for _ in range(reps):
            fn()
        out[name] = (pc() - t0) / reps * 1e6
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per run")
    args = ap.parse_args(argv)
    rtfs = [run_once(args.seconds, per_step=False)[0] for _ in range(args.runs)]
    _, durs = run_once(args.seconds, per_step=True)
    durs_us = sorted(d / 1000.0 for d in durs)

    def pct(p: float) -> float:
        return percentile(durs_us, p)

    breakdown = component_breakdown()
    result = {
        "benchmark": "plant_sim 1 kHz step, sedan + 2 traffic vehicles",
        "runs": args.runs,
        "simulated_seconds_per_run": args.seconds,
        "real_time_factor": {
            "median": median(rtfs),
            "min": min(rtfs),
            "max": max(rtfs),
            "all": rtfs,
        },
        "step_us": {
            "median": pct(50),
            "p99": pct(99),
            "max": durs_us[-1],
            "mean": statistics.fmean(durs_us),
        },
        "goal": {"real_time_factor": 20.0, "step_us": 50.0},
        "breakdown_us_per_step": breakdown,
    }
    print(json.dumps(result, indent=2))
    print()
    print(
        f"real-time factor: median {result['real_time_factor']['median']:.1f}x "
        f"(min {min(rtfs):.1f}, max {max(rtfs):.1f}) over {args.runs} runs of "
        f"{args.seconds:g} s; goal >= 20x"
    )
    print(
        f"per step: median {pct(50):.1f} us, p99 {pct(99):.1f} us, max {durs_us[-1]:.1f} us "
        "(goal <= 50 us)"
    )
    for k, v in breakdown.items():
        print(f"  {k:58s} {v:7.2f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
