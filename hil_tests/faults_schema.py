"""The bench's part of a scenario's ``faults:`` section: the injector node and process faults.

The plant reads ``faults.mode`` and ``faults.frames`` (:mod:`plant_sim.faults`) and keeps the
rest as parsed; this module validates the bench's two groups (errors name the dotted field)::

    faults:
      mode: realtime                  # floods and process faults act on the wall clock
      injector:                       # a separate node on the bus (hil_tests/injector.py)
        floods: [{kind: unknown_ids, from_s: 4.0, until_s: 8.0, load_fraction: 1.0}]
        spoof: [{messages: [ADAS_SteerCmd], from_s: 5.0}]
        forge_sync: [{at_s: 5.0, step_offset: 50}]   # a forged SIM_Sync (docs/secoc.md)
      process:                        # done by the runner on the ECU process it started
        - {kind: stall, at_s: 5.0, duration_s: 0.3}       # SIGSTOP, SIGCONT after 0.3 s
        - {kind: kill_restart, at_s: 5.0, duration_s: 0.5}  # kill -9, restart 0.5 s later
        - {kind: cpu_load, at_s: 4.0, duration_s: 4.0, processes: 2}

Times are simulated time of the plant (``SIM_Sync`` steps).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from ecu.calib.loader import ConfigError, from_mapping, rng
from plant_sim.faults import FaultsSection, check_messages

ECU_NODE = "ADAS_ECU"

__all__ = [
    "BenchFaults",
    "FloodSpec",
    "InjectorSection",
    "ProcessFault",
    "SpoofSpec",
    "SyncForgery",
    "bench_faults",
]


@dataclass(frozen=True)
class FloodSpec:
    """Flood the bus from a second node: IDs the DBC does not know (``unknown_ids``, 0x600 up)
    or IDs of a higher priority than every DBC message (``high_priority``, 0x001 to 0x00F), at
    ``load_fraction`` of the bus capacity the DBC's periodic traffic leaves free."""

    kind: Literal["unknown_ids", "high_priority"]
    from_s: float = field(metadata=rng(ge=0))
    until_s: float = field(metadata=rng(gt=0))
    load_fraction: float = field(default=1.0, metadata=rng(gt=0, le=1.0))

    def validate(self) -> None:
        if self.until_s <= self.from_s:
            raise ConfigError("must be after from_s", field_path="until_s")


@dataclass(frozen=True)
class SpoofSpec:
    """A second node sending the ECU's own command IDs (e.g. a stock ECU still transmitting),
    correctly E2E-protected with its own alive counters, every ``period_s``."""

    messages: list[str]
    from_s: float = field(metadata=rng(ge=0))
    until_s: float | None = field(default=None, metadata=rng(gt=0))
    period_s: float = field(default=0.02, metadata=rng(ge=0.001, le=1.0))
    values: dict[str, float] = field(default_factory=dict)
    """Signal values (SI) of the spoofed frames; missing ones are 0 (e.g. enable = 0)."""
    follow: bool = False
    """An E2E-aware attacker (issue #23): each spoofed frame continues the ECU's own frames of
    its ID, one alive counter ahead of the newest one on the bus and with its ``StepEcho``."""

    def validate(self) -> None:
        check_messages(self.messages, (ECU_NODE,), "sent by the ECU")
        if self.until_s is not None and self.until_s <= self.from_s:
            raise ConfigError("must be after from_s", field_path="until_s")


@dataclass(frozen=True)
class SyncForgery:
    """A forged lockstep ``SIM_Sync`` (issue #23): ``count`` frames at ``at_s``, each with the
    newest real step plus ``step_offset``, E2E-correct (continuing the plant's alive counter)
    but without the SecOC key (docs/secoc.md)."""

    at_s: float = field(metadata=rng(ge=0))
    step_offset: int = field(metadata=rng(ge=-1000, le=1000))
    count: int = field(default=1, metadata=rng(ge=1, le=1000))


@dataclass(frozen=True)
class InjectorSection:
    floods: list[FloodSpec] = field(default_factory=list)
    spoof: list[SpoofSpec] = field(default_factory=list)
    forge_sync: list[SyncForgery] = field(default_factory=list)

    @property
    def needed(self) -> bool:
        return bool(self.floods or self.spoof or self.forge_sync)


@dataclass(frozen=True)
class ProcessFault:
    """A fault the runner does to the ECU process it started, at simulated time ``at_s``.

    ``stall``: SIGSTOP, SIGCONT ``duration_s`` (wall) later; ``kill_restart``: SIGKILL, a new
    ECU process ``duration_s`` later; ``cpu_load``: ``processes`` busy loops for ``duration_s``.
    """

    kind: Literal["stall", "kill_restart", "cpu_load"]
    at_s: float = field(metadata=rng(ge=0))
    duration_s: float = field(metadata=rng(ge=0, le=60))
    processes: int = field(default=2, metadata=rng(ge=1, le=16))


@dataclass(frozen=True)
class BenchFaults:
    """The bench's faults of a scenario: the injector node's and the runner's."""

    mode: Literal["lockstep", "realtime"] | None = None
    """The run mode the scenario's faults need (``faults.mode``); None: either."""
    injector: InjectorSection = field(default_factory=InjectorSection)
    process: list[ProcessFault] = field(default_factory=list)

    def validate(self) -> None:
        if self.process and self.mode != "realtime":
            raise ConfigError(
                "process faults (stall, kill, CPU load) act on wall-clock time: set mode: realtime",
                field_path="mode",
            )
        if self.injector.floods and self.mode != "realtime":
            raise ConfigError(
                "a flood is a rate on the wall clock: set mode: realtime", field_path="mode"
            )


def bench_faults(faults: FaultsSection, source: str | Path | None = None) -> BenchFaults:
    """The validated bench part of a scenario's ``faults`` section (as the plant loaded it);
    :class:`ConfigError` names ``source`` (the scenario file) and the dotted field."""
    raw: dict[str, object] = {"injector": faults.injector, "process": faults.process}
    if faults.mode is not None:
        raw["mode"] = faults.mode
    try:
        return from_mapping(BenchFaults, raw, "faults")
    except ConfigError as exc:
        if source is None:
            raise
        where = exc.field_path
        msg = str(exc).removeprefix(f"{where}: ") if where else str(exc)
        raise ConfigError(msg, source=source, field_path=where) from None
