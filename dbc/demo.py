"""Bus demo and bus throughput check on the embedded default bus.

``python -m dbc.demo bus --out DIR``
    Three OS processes in one private namespace: a candump logger, a vehicle-side node that
    sends every vehicle-to-ECU message of the DBC at its cycle time (values of a car cruising
    on a straight road), and an ECU-side node that decodes and checks them (E2E, ranges) and
    answers with steering, torque and status frames. The log is then decoded on screen.

``python -m dbc.demo throughput --count 10000 --rate 2000 --out DIR``
    A sender streams ``count`` SIM_Sync frames (Step = 0, 1, 2, ...) at ``rate`` Hz to a
    receiver process and a logger process; both verify that every frame arrived, in order and
    E2E-clean. Prints a JSON summary; exit 0 only if nothing was lost.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

from dbc.bus.logger import read_candump
from dbc.bus.netns import reexec_in_namespace_if_needed
from dbc.bus.spec import DEFAULT_BUS_SPEC, open_bus
from dbc.codec import CanDatabase, FramePacker, FrameParser
from dbc.schedule import TxSchedule

VEHICLE_NODES = ("ESP", "IMU", "EPS", "PCM", "LOC", "RADAR")


def _wait_for(paths: list[Path], timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if all(p.exists() for p in paths):
            return True
        time.sleep(0.01)
    return False


def _sleep_until(deadline: float) -> None:
    while True:
        dt = deadline - time.monotonic()
        if dt <= 0:
            return
        time.sleep(dt if dt > 0.002 else 0)


# ----------------------------------------------------------------------------- bus demo nodes
def vehicle_node(bus_spec: str, duration_s: float, speed_mps: float = 20.0) -> dict:
    """Send all vehicle-to-ECU messages at their DBC cycle times for ``duration_s``."""
    db = CanDatabase()
    bus = open_bus(bus_spec)
    packer = FramePacker(db)
    names = [s.name for s in db.specs.values() if any(n in s.senders for n in VEHICLE_NODES)]
    schedule = TxSchedule(db, names=names, tick_ms=10)
    wheel_rad_s = speed_mps / 0.36
    sent: Counter[str] = Counter()
    t0 = time.monotonic()
    for tick in range(int(duration_s * 100)):
        t_ms = tick * 10
        t = t_ms / 1000.0
        x = speed_mps * t
        values: dict[str, dict[str, float]] = {
            "ESP_WheelSpeeds": {f"WheelSpeed{w}": wheel_rad_s for w in ("FL", "FR", "RL", "RR")},
            "IMU_Data": {"YawRate": 0.0, "LongAccel": 0.0, "LatAccel": 0.0},
            "EPS_Status": {"EpsActive": 1, "SteerWheelAngle": 0.0},
            "PCM_Powertrain": {
                "Gear": 4,
                "EngineSpeed": wheel_rad_s * 4.1,
                "EngineTorque": 60.0,
                "ThrottlePos": 0.18,
                "WheelDriveTorque": 60.0 * 4.1 * 0.95,
            },
            "ESP_Brake": {"VehicleSpeed": speed_mps},
            "LOC_Pose": {"PosQuality": 2, "PosX": x, "PosY": -1.875},
            "LOC_Motion": {"Heading": 0.0, "VelLong": speed_mps, "VelLat": 0.0},
            "RADAR_Header": {"ObjectCount": 1, "ScanIndex": tick // 5},
        }
        for spec in schedule.due(t_ms):
            if spec.name == "RADAR_Object":
                for slot in range(spec.frames_per_cycle):
                    valid = slot == 0
                    obj: dict[str, float] = {
                        "ObjectIndex": slot,
                        "Valid": int(valid),
                        "TrackId": 7 if valid else 0,
                    }
                    if valid:
                        obj.update({"MeasState": 2, "Range": 30.0, "RelSpeed": -5.0})
                    bus.send(packer.encode(spec.name, obj))
                    sent[spec.name] += 1
                continue
            bus.send(packer.encode(spec.name, values.get(spec.name, {})))
            sent[spec.name] += 1
        _sleep_until(t0 + (tick + 1) * 0.010)
    bus.shutdown()
    return {"role": "vehicle", "sent": dict(sent), "saturated": dict(packer.saturated)}


def ecu_node(bus_spec: str, duration_s: float) -> dict:
    """Decode what the vehicle side sends; answer with command and status frames every 20 ms."""
    db = CanDatabase()
    bus = open_bus(bus_spec)
    ecu_msgs = [s.name for s in db.messages_sent_by("ADAS_ECU")]
    consumed = [s.name for s in db.specs.values() if "ADAS_ECU" in s.receivers]
    parser = FrameParser(db, accept=consumed, sent_by_self=ecu_msgs)
    packer = FramePacker(db)
    latest: dict[str, dict] = {}
    t0 = time.monotonic()
    cycles = 0
    while time.monotonic() - t0 < duration_s:
        deadline = t0 + (cycles + 1) * 0.020
        while (msg := bus.recv(timeout=max(0.0, deadline - time.monotonic()))) is not None:
            d = parser.decode(msg)
            if d is not None:
                latest[d.name] = d.values
        speed = latest.get("LOC_Motion", {}).get("VelLong")
        # a proportional speed hold around 20 m/s: enough to show commands on the bus
        torque = 0.0 if speed is None else min(max(300.0 + 400.0 * (20.0 - speed), 0.0), 2000.0)
        bus.send(packer.encode("ADAS_SteerCmd", {"SteerReqEnable": 1, "SteerWheelAngleReq": 0.0}))
        bus.send(packer.encode("ADAS_TorqueCmd", {"TorqueReqEnable": 1, "DriveTorqueReq": torque}))
        bus.send(packer.encode("ADAS_Status", {"ControllerState": 1, "PlanValid": 0}))
        cycles += 1
    bus.shutdown()
    return {
        "role": "ecu",
        "cycles": cycles,
        "accepted": dict(parser.accepted),
        "rejected": {f"{k[0]}:{k[1]}": v for k, v in parser.rejected.items()},
        "spoofed": dict(parser.spoofed),
    }


# ----------------------------------------------------------------------------- throughput nodes
def throughput_sender(bus_spec: str, count: int, rate_hz: float) -> dict:
    db = CanDatabase()
    bus = open_bus(bus_spec)
    packer = FramePacker(db)
    t0 = time.monotonic()
    period = 1.0 / rate_hz
    late = 0
    for i in range(count):
        deadline = t0 + i * period
        if time.monotonic() > deadline + period:
            late += 1
        _sleep_until(deadline)
        bus.send(packer.encode("SIM_Sync", {"Mode": 1, "Step": i}))
    elapsed = time.monotonic() - t0
    bus.shutdown()
    return {"role": "sender", "sent": count, "elapsed_s": elapsed, "late_sends": late}


def throughput_receiver(bus_spec: str, count: int, ready: Path, timeout_s: float) -> dict:
    db = CanDatabase()
    bus = open_bus(bus_spec)
    parser = FrameParser(db, accept=["SIM_Sync"])
    ready.touch()
    steps: list[int] = []
    end = time.monotonic() + timeout_s
    while len(steps) + sum(parser.rejected.values()) < count and time.monotonic() < end:
        msg = bus.recv(timeout=0.1)
        if msg is None:
            continue
        d = parser.decode(msg)
        if d is not None:
            steps.append(int(d.values["Step"]))
    in_order = steps == list(range(len(steps)))
    bus.shutdown()
    return {
        "role": "receiver",
        "received": len(steps),
        "in_order": in_order,
        "rejected": {f"{k[0]}:{k[1]}": v for k, v in parser.rejected.items()},
    }


def _spawn(role_args: list[str], out: Path, name: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "dbc.demo", "node", *role_args, "--result", str(out / name)],
        stdin=subprocess.DEVNULL,
    )


def _finish(procs: list[subprocess.Popen], timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    for p in procs:
        try:
            p.wait(timeout=max(0.1, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.terminate()
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def _start_logger(bus_spec: str, log: Path, out: Path, extra: list[str]) -> subprocess.Popen:
    ready = out / "logger.ready"
    ready.unlink(missing_ok=True)
    proc = subprocess.Popen(
        [sys.executable, "-m", "dbc.log.canlog", "record", "--bus", bus_spec, "--out", str(log)]
        + ["--ready-file", str(ready), *extra],
        stdin=subprocess.DEVNULL,
    )
    if not _wait_for([ready], 10):
        proc.kill()
        raise RuntimeError("the logger did not start")
    return proc


def run_throughput(bus_spec: str, count: int, rate_hz: float, out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    log = out / "candump.log"
    ready = out / "receiver.ready"
    ready.unlink(missing_ok=True)
    logger = _start_logger(bus_spec, log, out, ["--count", str(count)])
    timeout = count / rate_hz + 30
    receiver = _spawn(
        ["receiver", "--bus", bus_spec, "--count", str(count), "--ready", str(ready)]
        + ["--timeout", str(timeout)],
        out,
        "receiver.json",
    )
    procs = [logger, receiver]
    try:
        if not _wait_for([ready], 10):
            raise RuntimeError("the receiver did not start")
        sender = _spawn(
            ["sender", "--bus", bus_spec, "--count", str(count), "--rate", str(rate_hz)],
            out,
            "sender.json",
        )
        procs.append(sender)
        _finish([sender, receiver], timeout)
        logger.send_signal(2)
        _finish([logger], 10)
    finally:
        _finish(procs, 0.1)
    result = {
        "sender": json.loads((out / "sender.json").read_text()),
        "receiver": json.loads((out / "receiver.json").read_text()),
    }
    logged = read_candump(log)
    steps = [int.from_bytes(bytes(m.data[2:6]), "little") for m in logged]
    result["log"] = {"frames": len(logged), "in_order": steps == list(range(len(steps)))}
    r = result["receiver"]
    result["ok"] = (
        r["received"] == count
        and r["in_order"]
        and not r["rejected"]
        and result["log"]["frames"] == count
        and result["log"]["in_order"]
    )
    return result


def run_bus_demo(bus_spec: str, duration_s: float, out: Path) -> int:
    from dbc.log.decode import decode_lines

    out.mkdir(parents=True, exist_ok=True)
    log = out / "candump.log"
    logger = _start_logger(bus_spec, log, out, [])
    ecu_duration = str(duration_s + 0.5)
    ecu = _spawn(["ecu", "--bus", bus_spec, "--duration", ecu_duration], out, "ecu.json")
    time.sleep(0.2)
    vehicle = _spawn(
        ["vehicle", "--bus", bus_spec, "--duration", str(duration_s)], out, "vehicle.json"
    )
    try:
        _finish([vehicle, ecu], duration_s + 20)
        logger.send_signal(2)
        _finish([logger], 10)
    finally:
        _finish([logger, ecu, vehicle], 0.1)
    ecu_res = json.loads((out / "ecu.json").read_text())
    veh_res = json.loads((out / "vehicle.json").read_text())
    print(f"\nvehicle side sent {sum(veh_res['sent'].values())} frames: {veh_res['sent']}")
    print(f"ECU side ran {ecu_res['cycles']} cycles, accepted {sum(ecu_res['accepted'].values())}")
    print(f"  rejected: {ecu_res['rejected'] or 'none'}, spoofed: {ecu_res['spoofed'] or 'none'}")
    print(f"\none decoded frame of each message in {log} (SI units):")
    db = CanDatabase()
    lines = log.read_text().splitlines()
    first_of_each: dict[str, str] = {}
    for line in lines:
        first_of_each.setdefault(line.split()[2].split("#")[0], line)
    for row in decode_lines(db, [first_of_each[k] for k in sorted(first_of_each)]):
        print("  " + row)
    per_id = Counter(line.split()[2].split("#")[0] for line in lines if line.strip())
    print(f"\n{len(lines)} frames in {log}; per ID: {dict(sorted(per_id.items()))}")
    ok = not ecu_res["rejected"] and ecu_res["cycles"] > 0 and len(lines) > 0
    return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m dbc.demo", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("bus", help="vehicle and ECU nodes exchanging DBC frames, logged")
    b.add_argument("--out", type=Path, default=Path("out/bus-demo"))
    b.add_argument("--duration", type=float, default=3.0)
    b.add_argument("--bus", default=DEFAULT_BUS_SPEC)
    t = sub.add_parser("throughput", help="N frames at R Hz between two processes, logged")
    t.add_argument("--out", type=Path, default=Path("out/throughput"))
    t.add_argument("--count", type=int, default=10000)
    t.add_argument("--rate", type=float, default=2000.0)
    t.add_argument("--bus", default=DEFAULT_BUS_SPEC)
    n = sub.add_parser("node", help="(internal) one node of the demos")
    n.add_argument("role", choices=("vehicle", "ecu", "sender", "receiver"))
    n.add_argument("--bus", default=DEFAULT_BUS_SPEC)
    n.add_argument("--duration", type=float, default=3.0)
    n.add_argument("--count", type=int, default=10000)
    n.add_argument("--rate", type=float, default=2000.0)
    n.add_argument("--ready", type=Path)
    n.add_argument("--timeout", type=float, default=60.0)
    n.add_argument("--result", type=Path, required=True)
    args = p.parse_args(argv)
    if args.cmd == "node":
        if args.role == "vehicle":
            res = vehicle_node(args.bus, args.duration)
        elif args.role == "ecu":
            res = ecu_node(args.bus, args.duration)
        elif args.role == "sender":
            res = throughput_sender(args.bus, args.count, args.rate)
        else:
            res = throughput_receiver(args.bus, args.count, args.ready, args.timeout)
        args.result.write_text(json.dumps(res))
        return 0
    if args.bus.startswith("udp_multicast"):
        reexec_in_namespace_if_needed()
    if args.cmd == "bus":
        return run_bus_demo(args.bus, args.duration, args.out)
    res = run_throughput(args.bus, args.count, args.rate, args.out)
    print(json.dumps(res, indent=2))
    return 0 if res["ok"] else 1


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
