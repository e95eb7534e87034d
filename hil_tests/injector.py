"""The fault-injector node: a second node on the bench bus that floods it or spoofs the ECU.

    python -m hil_tests.injector --scenario FILE [--bus SPEC] [--stats-file FILE]

Driven by the scenario's ``faults.injector`` section (:mod:`hil_tests.faults_schema`), on the
plant's simulated time (the newest ``SIM_Sync`` step it has seen):

* a **flood** sends 8-byte frames with IDs the DBC does not know (``unknown_ids``: 0x600 up) or
  with IDs above every DBC message in priority (``high_priority``: 0x001-0x00F), at
  ``load_fraction`` of the bus capacity the DBC's periodic traffic leaves free (worst-case
  frame length, :mod:`dbc.busload`); frames are paced on the monotonic clock in 1 ms slices;
* a **spoof** sends the ECU's own command messages, E2E-correct with the injector's own alive
  counters, every ``period_s`` of simulated time (a stock ECU still transmitting, in
  openpilot's terms); paced on simulated time, it runs in lockstep as in realtime. With
  ``follow`` each spoofed frame continues the ECU's own frames of its ID (alive counter one
  ahead, the same ``StepEcho``), an E2E-aware attacker;
* a **forged sync** (``forge_sync``) sends ``SIM_Sync`` frames with the newest real step plus
  an offset, E2E-correct, without the SecOC key (docs/secoc.md): the injector never has it.

It stops at the plant's last frame (``SIM_Status.ScenarioEnd``), on SIGTERM/SIGINT or after
``--max-duration``, and prints what it sent as one JSON line (also to ``--stats-file``): the
HIL runner's frame accounting compares it with the candump log.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from collections import Counter
from pathlib import Path

import can

from dbc.bus.spec import DEFAULT_BUS_SPEC, BusSpecError, open_bus
from dbc.busload import BITRATE_BPS, bus_load, worst_case_frame_bits
from dbc.cli_util import ignore_late_stop_signals
from dbc.codec import COUNTER_MODULO, CanDatabase, FramePacker, e2e_crc
from ecu.calib.loader import ConfigError
from hil_tests.faults_schema import FloodSpec, InjectorSection, bench_faults
from plant_sim.scenario import load_scenario

UNKNOWN_ID_BASE = 0x600
UNKNOWN_ID_COUNT = 0x200
HIGH_PRIORITY_IDS = range(0x001, 0x010)
SLICE_S = 0.001


def flood_rate_fps(database: CanDatabase, spec: FloodSpec, bitrate_bps: int = BITRATE_BPS) -> float:
    """Frames per second that fill ``load_fraction`` of the capacity the DBC leaves free."""
    load, _ = bus_load(database, bitrate_bps)
    free_bps = max(1.0 - load, 0.0) * bitrate_bps
    return spec.load_fraction * free_bps / worst_case_frame_bits(8)


def flood_frame(kind: str, index: int) -> can.Message:
    """The ``index``-th flood frame: IDs cycle through the range of the kind."""
    if kind == "unknown_ids":
        fid = UNKNOWN_ID_BASE + index % UNKNOWN_ID_COUNT
    else:
        fid = HIGH_PRIORITY_IDS[index % len(HIGH_PRIORITY_IDS)]
    payload = (index & 0xFFFFFFFF).to_bytes(4, "little") + b"\xa5\x5a\xc3\x3c"
    return can.Message(arbitration_id=fid, data=payload, is_extended_id=False)


class Injector:
    def __init__(self, section: InjectorSection, bus: can.BusABC, database: CanDatabase) -> None:
        self.section = section
        self.bus = bus
        self.db = database
        self.packer = FramePacker(database)
        self.sync_id = database.specs["SIM_Sync"].frame_id
        self.status_id = database.specs["SIM_Status"].frame_id
        self.step_s = database.specs["SIM_Sync"].cycle_time_s
        self.sim_time_s: float | None = None
        self.ended = False
        self._stop = False
        self.sent: Counter[str] = Counter()
        self.send_errors = 0
        self._flood_rates = [flood_rate_fps(database, f) for f in section.floods]
        self._flood_start: list[float | None] = [None for _ in section.floods]
        self._flood_sent = [0 for _ in section.floods]
        self._spoof_next: list[float | None] = [None for _ in section.spoof]
        self._last_data: dict[int, bytes] = {}
        """The newest frame on the bus per spoofed or forged ID (``follow``, ``forge_sync``)."""
        self._watch = {database.specs[n].frame_id for sp in section.spoof for n in sp.messages}
        self._watch.add(self.sync_id)
        self._forged = [False for _ in section.forge_sync]

    def stop(self) -> None:
        self._stop = True

    def _listen(self) -> None:
        """Take the newest simulated time from the queued frames (never waits)."""
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            fid = msg.arbitration_id
            if fid in self._watch and len(msg.data) == 8:
                self._last_data[fid] = bytes(msg.data)
            if fid == self.sync_id and len(msg.data) == 8:
                step = int.from_bytes(bytes(msg.data[2:6]), "little")
                self.sim_time_s = step * self.step_s
            elif fid == self.status_id and len(msg.data) == 8 and msg.data[1] & 0x80:
                self.ended = True  # ScenarioEnd (bit 15)

    def _send(self, msg: can.Message, label: str) -> None:
        try:
            self.bus.send(msg)
        except can.CanError:
            self.send_errors += 1  # counted, never silent; the frame is not on the bus
            return
        self.sent[label] += 1

    def _floods(self, now: float, t_sim: float) -> None:
        for i, f in enumerate(self.section.floods):
            if not (f.from_s <= t_sim < f.until_s):
                self._flood_start[i] = None if t_sim < f.from_s else self._flood_start[i]
                continue
            start = self._flood_start[i]
            if start is None:
                start = self._flood_start[i] = now - self._flood_sent[i] / self._flood_rates[i]
            due = int((now - start) * self._flood_rates[i])
            while self._flood_sent[i] < due:
                self._send(flood_frame(f.kind, self._flood_sent[i]), f"flood_{f.kind}")
                self._flood_sent[i] += 1

    def _spoofs(self, t_sim: float) -> None:
        """Paced on simulated time, so that a spoof runs the same in lockstep and realtime."""
        for i, sp in enumerate(self.section.spoof):
            active = sp.from_s <= t_sim + 1e-9 and (sp.until_s is None or t_sim < sp.until_s)
            if not active:
                continue
            nxt = self._spoof_next[i]
            if nxt is not None and t_sim < nxt - 1e-9:
                continue
            self._spoof_next[i] = (nxt if nxt is not None else t_sim) + sp.period_s
            for name in sp.messages:
                frame = self.packer.encode(name, dict(sp.values))
                if sp.follow:
                    frame = self._continue(name, frame)
                self._send(frame, f"spoof_{name}")

    def _continue(self, name: str, frame: can.Message) -> can.Message:
        """``frame`` as the next frame of the real sender of its ID: its alive counter one
        ahead of the newest frame of that ID on the bus (and its StepEcho), CRC recomputed."""
        spec = self.db.specs[name]
        data = bytearray(frame.data)
        last = self._last_data.get(spec.frame_id)
        if last is not None:
            data[1] = (data[1] & 0xF0) | (((last[1] & 0x0F) + 1) % COUNTER_MODULO)
            if "StepEcho" in spec.signals:
                msg = self.db.db.get_message_by_name(name)
                sig = msg.get_signal_by_name("StepEcho")
                mask = ((1 << sig.length) - 1) << sig.start
                word = int.from_bytes(bytes(data), "little") & ~mask
                word |= int.from_bytes(last, "little") & mask
                data[:] = word.to_bytes(8, "little")
        data[0] = e2e_crc(data, spec.data_id)
        return can.Message(arbitration_id=spec.frame_id, data=bytes(data), is_extended_id=False)

    def _forge_syncs(self, t_sim: float) -> None:
        for i, fs in enumerate(self.section.forge_sync):
            if self._forged[i] or t_sim + 1e-9 < fs.at_s:
                continue
            self._forged[i] = True
            step = round(t_sim / self.step_s) + fs.step_offset
            for _ in range(fs.count):
                frame = self.packer.encode("SIM_Sync", {"Mode": 1, "Step": max(step, 0)})
                frame = self._continue("SIM_Sync", frame)
                self._send(frame, "forged_SIM_Sync")
                self._last_data[self.sync_id] = bytes(frame.data)

    def run(self, max_duration_s: float) -> None:
        end = time.monotonic() + max_duration_s
        while not self._stop and not self.ended and time.monotonic() < end:
            self._listen()
            now = time.monotonic()
            if self.sim_time_s is not None:
                self._floods(now, self.sim_time_s)
                self._spoofs(self.sim_time_s)
                self._forge_syncs(self.sim_time_s)
            time.sleep(SLICE_S)

    def report(self) -> dict[str, object]:
        return {
            "injector": "done",
            "frames_sent": int(sum(self.sent.values())),
            "by_kind": dict(self.sent),
            "send_errors": self.send_errors,
            "flood_rates_fps": [round(r, 1) for r in self._flood_rates],
            "last_sim_time_s": self.sim_time_s,
        }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="hil-injector", description=__doc__.splitlines()[0])
    p.add_argument("--scenario", type=Path, required=True)
    p.add_argument("--bus", default=DEFAULT_BUS_SPEC)
    p.add_argument("--stats-file", type=Path, default=None)
    p.add_argument("--ready-file", type=Path, default=None)
    p.add_argument("--max-duration", type=float, default=3600.0, help="wall seconds")
    args = p.parse_args(argv)
    try:
        sc = load_scenario(args.scenario)
        injector = bench_faults(sc.faults, args.scenario).injector
        bus = open_bus(args.bus)
    except (ConfigError, BusSpecError) as exc:
        print(f"injector: {exc}", file=sys.stderr)
        return 2
    inj = Injector(injector, bus, CanDatabase())
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: inj.stop())
    if args.ready_file is not None:
        args.ready_file.touch()
    try:
        inj.run(args.max_duration)
    finally:
        bus.shutdown()
    rep = json.dumps(inj.report())
    if args.stats_file is not None:
        args.stats_file.write_text(rep + "\n")
    print(rep, flush=True)
    ignore_late_stop_signals()
    return 0


if __name__ == "__main__":
    sys.exit(main())
