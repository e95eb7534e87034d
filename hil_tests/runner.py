"""``hil run``: one HIL scenario, the two real processes over one bus, judged from the log.

The runner starts (as separate OS processes) a candump logger, ``ecu`` and ``plant-sim`` on
the bus (the embedded default bus in a private network namespace unless a bus spec is given),
shows progress (simulated time, tactical and controller state) from the bus, stops everything
at the end, on Ctrl-C and on any failure (children are killed by PID; the namespace vanishes
with the last of them), then computes the KPIs from the log alone and writes
``candump.log``, ``report.json``, ``report.md`` and figures into the output directory.

Fault scenarios (``faults:``, :mod:`plant_sim.faults`): frame faults act in the plant's
transmit path; the injector node (:mod:`hil_tests.injector`) is started when the scenario
floods or spoofs; process faults are done here, on the ECU's PID, when the plant's simulated
time (from the bus) reaches them: SIGSTOP/SIGCONT, SIGKILL and a restart with the same command
line, CPU-load processes for a window. Whatever happens, a stopped ECU is continued and every
process this runner started is ended before it returns. Each process reports what it sent
(the plant and the injector a JSON line, the ECU a ``frames_sent`` event, the logger a stats
file) and the report compares their sum with the log's frame count.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from dbc.bus.spec import DEFAULT_BUS_SPEC, BusSpecError, open_bus, parse_bus_spec
from dbc.codec import CanDatabase, FrameParser
from dbc.enums import ControllerState, TacticalState
from dbc.secoc import KEY_ENV, require_key, write_random_key
from ecu.calib.bundled import resource_dir
from ecu.calib.control_config import ControlConfig
from ecu.calib.ecu_config import EcuConfig
from ecu.calib.loader import ConfigError
from ecu.calib.road import load_road
from ecu.calib.vehicle import load_vehicle
from hil_tests.checks import (
    CheckResult,
    ChecksSection,
    EcuSection,
    MonitorLimits,
    evaluate,
    evaluate_faults,
    known_failure_notes,
    parse_sections,
    windowed_kpis,
)
from hil_tests.faults_schema import ProcessFault, bench_faults
from hil_tests.kpi import (
    KEY_FILE_NAME,
    Geometry,
    bench_disturbances,
    compute_kpis,
    key_beside,
    read_run_log,
)
from hil_tests.platform_monitor import STALL_FILES, read_stalls, stalls_of_run
from plant_sim.scenario import Scenario, check_against_map, load_scenario

SCENARIO_DIR = resource_dir("hil_tests", "scenarios")
BIN = Path(sys.executable).parent
SILENCE_LIMIT_S = 60.0
"""Wall seconds without a status frame of the ECU (once the plant runs) that end a run: a
live ECU answers every 20 ms, a restarted one within its restart budget (5 s)."""
MAX_TIMEOUT_S = 1e6
"""The longest wall-clock limit ``timeout_s`` may give (11 days)."""


def check_bus_spec(spec: str) -> None:
    """Raise :class:`BusSpecError` unless ``spec`` names a bus that separate processes share
    (python-can's virtual bus lives inside one process: the ECU, the plant and the logger
    would each sit alone on their own)."""
    bs = parse_bus_spec(spec)
    if bs.interface == "virtual":
        raise BusSpecError(
            f"'{spec}' is an in-process bus: hil run's processes (ECU, plant, logger) need a "
            "bus they share, 'udp_multicast' (the embedded default) or 'socketcan:vcan0'"
        )


def check_timeout(timeout_s: float | None) -> None:
    """Raise ``ValueError`` unless the wall-clock limit is None or finite and positive."""
    if timeout_s is not None and not 0.0 < timeout_s <= MAX_TIMEOUT_S:  # also NaN
        raise ValueError(
            f"--timeout must be a finite number in (0, {MAX_TIMEOUT_S:g}] s, got {timeout_s:g}"
        )


def validate_scenario(path: Path) -> Scenario:
    """Everything a run of the scenario file needs, checked before anything starts; raises
    :class:`ConfigError` naming the file and the field: the scenario's schema, its map (loads,
    and the scenario fits it: lanes, stations, offsets), its vehicle, its ``ecu`` section
    (ranges as ``ecu`` accepts them; its calibration file loads) and ``checks`` section."""
    from ecu.calib.ecu_config import load_ecu_config

    sc = load_scenario(path)
    road = load_road(sc.map_path)
    check_against_map(sc, road, source=path)
    load_vehicle(sc.vehicle_path)
    ecu_sec, _ = scenario_sections(path, sc)
    bench_faults(sc.faults, path)
    if ecu_sec.config is not None:
        load_ecu_config(Path(sc.source_dir) / ecu_sec.config)
    if ecu_sec.calibration:  # the values the ECU gets as --set, checked as it checks them
        from ecu.calib.ecu_config import DEFAULT_ECU_CONFIG
        from ecu.calib.overrides import check_sets

        config = DEFAULT_ECU_CONFIG
        if ecu_sec.config is not None:
            config = Path(sc.source_dir) / ecu_sec.config
        try:
            check_sets(config, ecu_sec.calibration)
        except ConfigError as exc:
            raise ConfigError(str(exc), source=path, field_path="ecu.calibration") from None
    return sc


def _last_line(path: Path) -> str:
    """The last line a child wrote that is not one of its JSON records (its one-line error,
    as a rule), or ''."""
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        return ""
    text = [ln.strip() for ln in lines if ln.strip() and not ln.lstrip().startswith("{")]
    return text[-1][:300] if text else ""


def _see(out_dir: Path, name: str) -> str:
    """``: LAST LINE (see DIR/NAME.out)``: a child's cause in the runner's own message."""
    path = out_dir / f"{name}.out"
    last = _last_line(path)
    return (f": {last}" if last else "") + f" (see {path})"


def scenario_path(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.exists():
        return p
    cand = SCENARIO_DIR / f"{name_or_path}.yaml"
    if cand.exists():
        return cand
    raise FileNotFoundError(
        f"no scenario '{name_or_path}' (bundled: {', '.join(list_scenarios())})"
    )


def list_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def _exe(name: str) -> str:
    p = BIN / name
    return str(p) if p.exists() else name


@dataclass
class RunResult:
    passed: bool
    out_dir: Path
    report: dict
    checks: list[CheckResult]
    exit_codes: dict[str, int | None]


class _Progress(threading.Thread):
    """Listens on the bus and prints simulated time and modes about once a second."""

    def __init__(self, bus_spec: str, quiet: bool) -> None:
        super().__init__(daemon=True)
        self.bus_spec = bus_spec
        self.quiet = quiet
        self.stop_event = threading.Event()
        self.sim_time_s = 0.0
        self.tactical = "-"
        self.controller = "-"
        self.listening = False
        """The listener's bus is open (the silence watchdog relies on it)."""
        self.last_ecu_status_s = -math.inf
        """Monotonic time of the newest ADAS_Status frame seen."""

    def run(self) -> None:
        db = CanDatabase()
        parser = FrameParser(db, accept=["SIM_Status", "ADAS_Status"])
        try:
            bus = open_bus(self.bus_spec)
        except Exception:  # noqa: BLE001 - progress is best effort, never fails the run
            return
        self.listening = True
        last = 0.0
        try:
            while not self.stop_event.is_set():
                msg = bus.recv(timeout=0.2)
                if msg is None:
                    continue
                d = parser.decode(msg)
                if d is None:
                    continue
                if d.name == "SIM_Status":
                    self.sim_time_s = d.values["SimTime"]
                else:
                    self.last_ecu_status_s = time.monotonic()
                    self.tactical = TacticalState(int(d.values["TacticalState"])).name
                    self.controller = ControllerState(int(d.values["ControllerState"])).name
                now = time.monotonic()
                if not self.quiet and now - last >= 1.0:
                    last = now
                    print(
                        f"  t = {self.sim_time_s:6.2f} s  {self.controller:<9} {self.tactical}",
                        flush=True,
                    )
        finally:
            bus.shutdown()


def _terminate(procs: dict[str, subprocess.Popen], sig: int = signal.SIGTERM, wait_s=10.0):
    for p in procs.values():
        if p.poll() is None:
            try:
                p.send_signal(sig)
            except ProcessLookupError:
                pass
    end = time.monotonic() + wait_s
    for p in procs.values():
        try:
            p.wait(timeout=max(0.1, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _wait_ready(ready: Path, proc: subprocess.Popen, timeout_s: float = 10.0) -> bool:
    """Wait until a child touches its ready file; False if it exits or times out first."""
    end = time.monotonic() + timeout_s
    while not ready.exists():
        if proc.poll() is not None or time.monotonic() > end:
            return ready.exists()
        time.sleep(0.01)
    return True


def _continue(p: subprocess.Popen | None) -> None:
    """SIGCONT a (possibly stopped) child: a stopped process cannot act on SIGTERM."""
    if p is not None and p.poll() is None:
        try:
            p.send_signal(signal.SIGCONT)
        except ProcessLookupError:
            pass


_BUSY_LOOP = (
    "import signal, sys; signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))\nwhile True: pass"
)


class _ProcessFaults:
    """Does the scenario's process faults on the ECU the runner started, at their simulated
    times; keeps a record of what it did (with the wall and simulated time of each action)."""

    def __init__(self, faults: list[ProcessFault], start_ecu, procs, files, out_dir: Path):
        self.pending = sorted(faults, key=lambda f: f.at_s)
        self.start_ecu = start_ecu
        self.procs = procs
        self.files = files
        self.out_dir = out_dir
        self.timers: list[tuple[float, str, ProcessFault]] = []  # (monotonic due, action, fault)
        self.load: list[subprocess.Popen] = []
        self.killed: list[subprocess.Popen] = []
        self.events: list[dict] = []
        self.restarts = 0

    def _log(self, action: str, sim_t: float, **kw) -> None:
        self.events.append(
            {"action": action, "sim_time_s": round(sim_t, 3), "wall_time_s": time.time(), **kw}
        )

    def poll(self, sim_t: float) -> None:
        now = time.monotonic()
        while self.pending and sim_t >= self.pending[0].at_s:
            f = self.pending.pop(0)
            ecu = self.procs.get("ecu")
            if f.kind == "stall" and ecu is not None:
                ecu.send_signal(signal.SIGSTOP)
                self._log("SIGSTOP", sim_t, pid=ecu.pid)
                self.timers.append((now + f.duration_s, "SIGCONT", f))
            elif f.kind == "kill_restart" and ecu is not None:
                ecu.send_signal(signal.SIGKILL)
                ecu.wait(timeout=10.0)
                self.killed.append(ecu)
                self._log("SIGKILL", sim_t, pid=ecu.pid)
                self.timers.append((now + f.duration_s, "restart", f))
            elif f.kind == "cpu_load":
                for _ in range(f.processes):
                    self.load.append(
                        subprocess.Popen(
                            [sys.executable, "-c", _BUSY_LOOP],
                            stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL,
                        )  # fmt: skip
                    )
                self._log("cpu_load_start", sim_t, pids=[p.pid for p in self.load])
                self.timers.append((now + f.duration_s, "cpu_load_end", f))
        due = [x for x in self.timers if x[0] <= now]
        self.timers = [x for x in self.timers if x[0] > now]
        for _, action, _f in due:
            if action == "SIGCONT":
                _continue(self.procs.get("ecu"))
                self._log("SIGCONT", sim_t)
            elif action == "restart":
                self.restarts += 1
                self.procs["ecu"] = self.start_ecu(f"ecu-restart{self.restarts}")
                self._log("restart", sim_t, pid=self.procs["ecu"].pid)
            elif action == "cpu_load_end":
                self.end_load()
                self._log("cpu_load_end", sim_t)

    def end_load(self) -> None:
        _terminate({str(p.pid): p for p in self.load}, wait_s=2.0)
        self.load.clear()

    def cleanup(self) -> None:
        """Continue a stopped ECU and end the load processes (always, also on failure)."""
        _continue(self.procs.get("ecu"))
        self.end_load()


def run_mode(
    sc: Scenario, requested: Literal["lockstep", "realtime"] | None, *, quiet: bool = False
) -> Literal["lockstep", "realtime"]:
    """The mode a run of ``sc`` uses: the one its faults need (floods and process faults act
    on wall-clock time), else the requested one, else lockstep; says so if it overrides."""
    needed = sc.faults.mode
    if needed is not None and requested is not None and requested != needed and not quiet:
        print(f"hil: {sc.name}: its faults run in {needed} mode", file=sys.stderr)
    return needed or requested or "lockstep"


def scenario_sections(path: Path, sc: Scenario) -> tuple[EcuSection, ChecksSection]:
    """The scenario's validated ``ecu`` and ``checks`` sections; errors name the file."""
    try:
        return parse_sections(sc.ecu, sc.checks)
    except ConfigError as exc:
        raise ConfigError(str(exc), source=path) from None


def run_scenario(
    scenario: str | Path,
    out_dir: Path,
    *,
    mode: Literal["lockstep", "realtime"] | None = None,
    bus_spec: str = DEFAULT_BUS_SPEC,
    quiet: bool = False,
    figures: bool = True,
    ecu_args: list[str] | None = None,
    timeout_s: float | None = None,
    logger: Literal["canlog", "candump"] = "canlog",
) -> RunResult:
    """Run one scenario (inside the bus's namespace already) and judge it from its log.

    ``mode`` None: the mode the scenario's faults ask for (lockstep without faults). A scenario
    whose faults need realtime (process faults, floods) always runs in realtime.
    """
    path = scenario_path(str(scenario))
    check_bus_spec(bus_spec)
    check_timeout(timeout_s)
    sc = validate_scenario(path)
    ecu_sec, checks = scenario_sections(path, sc)
    faults = bench_faults(sc.faults, path)
    mode = run_mode(sc, mode, quiet=quiet)
    out_dir.mkdir(parents=True, exist_ok=True)
    log = out_dir / "candump.log"
    ready = out_dir / ".logger-ready"
    ready.unlink(missing_ok=True)
    logger_stats = out_dir / "logger-stats.json"
    injector_stats = out_dir / "injector-stats.json"
    for f in (logger_stats, injector_stats, *out_dir.glob(STALL_FILES)):
        f.unlink(missing_ok=True)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    # SecOC (docs/secoc.md): the ECU, the plant, the logger and the judge share a key, a fresh
    # random one per run in the run's folder (``secoc.key`` beside the log) unless the caller
    # names one (the replay reference's test key); the injector, an attacker, never gets it
    key_file = out_dir / KEY_FILE_NAME
    if env.get(KEY_ENV):
        key_file.unlink(missing_ok=True)
        key_file.write_text(require_key(None, env).hex() + "\n", encoding="ascii")
    else:
        write_random_key(key_file)
    env[KEY_ENV] = str(key_file)
    attacker_env = {k: v for k, v in env.items() if k != KEY_ENV}
    procs: dict[str, subprocess.Popen] = {}
    files = {name: (out_dir / f"{name}.out").open("w") for name in ("logger", "ecu", "plant")}
    progress = _Progress(bus_spec, quiet)
    interrupted = False
    failure: str | None = None
    proc_faults: _ProcessFaults | None = None

    def on_signal(signum, _frame):
        nonlocal interrupted
        interrupted = True
        raise KeyboardInterrupt

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    # realtime on a shared machine: the bench's own processes (logger, plant) yield the CPU to
    # the ECU under test, as on a bench where the ECU has its own processor
    bench_prio = (lambda: os.nice(10)) if mode == "realtime" else None
    t_wall = time.monotonic()
    ecu_cmd = [_exe("ecu"), "--bus", bus_spec, "--vehicle", str(sc.vehicle_path),
               "--map", str(sc.map_path)]  # fmt: skip
    if mode == "lockstep":
        ecu_cmd.append("--lockstep")
    ecu_cmd += ecu_sec.cli_args(Path(sc.source_dir))
    ecu_cmd += ecu_args or []

    def start_ecu(name: str) -> subprocess.Popen:
        """Start an ECU process (its output in ``NAME.out``); the caller waits if it must."""
        files.setdefault(name, (out_dir / f"{name}.out").open("w"))
        ecu_ready = out_dir / f".{name}-ready"
        ecu_ready.unlink(missing_ok=True)
        return subprocess.Popen(
            [*ecu_cmd, "--ready-file", str(ecu_ready)], stdout=files[name],
            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
        )  # fmt: skip

    try:
        clock = "lockstep" if mode == "lockstep" else "wall"
        if mode == "realtime":
            # independent witnesses of stalls of the machine (hil_tests.platform_monitor), one
            # pinned to each CPU, at the ECU's priority: they tell a paused VM from the ECU's
            # own overrun
            for cpu in sorted(os.sched_getaffinity(0)):
                name = f"platform-monitor.cpu{cpu}"
                files[name] = (out_dir / f"{name}.out").open("w")
                pm_ready = out_dir / f".{name}-ready"
                pm_ready.unlink(missing_ok=True)
                procs[name] = subprocess.Popen(
                    [sys.executable, "-m", "hil_tests.platform_monitor", "--cpu", str(cpu),
                     "--out", str(out_dir / f"platform-stalls.cpu{cpu}.jsonl"),
                     "--ready-file", str(pm_ready)],
                    stdout=files[name], stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                    env=env,
                )  # fmt: skip
                if not _wait_ready(pm_ready, procs[name]):
                    raise RuntimeError(f"{name} did not start{_see(out_dir, name)}")
        if logger == "candump":
            # can-utils' own logger on a SocketCAN interface (the real-vcan0 tier)
            spec = parse_bus_spec(bus_spec)
            if spec.interface != "socketcan":
                raise RuntimeError("--logger candump needs a socketcan bus")
            log_fh = log.open("w")
            files["candump"] = log_fh
            procs["logger"] = subprocess.Popen(
                ["candump", "-L", str(spec.channel)], stdout=log_fh,
                stderr=files["logger"], stdin=subprocess.DEVNULL,
            )  # fmt: skip
            time.sleep(0.5)  # candump has no ready signal; it opens its socket at once
            if procs["logger"].poll() is not None:
                raise RuntimeError(f"candump did not start{_see(out_dir, 'logger')}")
        else:
            procs["logger"] = subprocess.Popen(
                [_exe("canlog"), "record", "--bus", bus_spec, "--out", str(log), "--clock", clock,
                 "--ready-file", str(ready), "--stats-file", str(logger_stats)],
                stdout=files["logger"], stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                env=env, preexec_fn=bench_prio,
            )  # fmt: skip
            if not _wait_ready(ready, procs["logger"]):
                raise RuntimeError(f"the logger did not start{_see(out_dir, 'logger')}")
        progress.start()
        if faults.injector.needed:
            files["injector"] = (out_dir / "injector.out").open("w")
            inj_ready = out_dir / ".injector-ready"
            inj_ready.unlink(missing_ok=True)
            procs["injector"] = subprocess.Popen(
                [sys.executable, "-m", "hil_tests.injector", "--scenario", str(path),
                 "--bus", bus_spec, "--stats-file", str(injector_stats),
                 "--ready-file", str(inj_ready)],
                stdout=files["injector"], stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                env=attacker_env,
            )  # fmt: skip
            deadline = time.monotonic() + 60.0
            while not inj_ready.exists():
                if procs["injector"].poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"the injector did not start{_see(out_dir, 'injector')}")
                time.sleep(0.01)
        procs["ecu"] = start_ecu("ecu")
        # the plant starts only once the ECU listens: it then sees every frame from step 0,
        # and a lockstep log holds nothing that depends on start-up timing
        ecu_ready = out_dir / ".ecu-ready"
        deadline = time.monotonic() + 120.0
        while not ecu_ready.exists():
            if procs["ecu"].poll() is not None:
                raise RuntimeError(
                    f"the ECU exited at start-up with status {procs['ecu'].returncode}"
                    f"{_see(out_dir, 'ecu')}"
                )
            if time.monotonic() > deadline:
                raise RuntimeError("the ECU did not start within 120 s")
            time.sleep(0.01)
        procs["plant"] = subprocess.Popen(
            [_exe("plant-sim"), "--scenario", str(path), "--bus", bus_spec, "--mode", mode],
            stdout=files["plant"], stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
            preexec_fn=bench_prio,
        )  # fmt: skip
        limit = timeout_s if timeout_s is not None else 120.0 + 20.0 * sc.duration_s
        plant_start = time.monotonic()
        end = plant_start + limit
        if faults.process:
            proc_faults = _ProcessFaults(faults.process, start_ecu, procs, files, out_dir)
        while procs["plant"].poll() is None:
            now = time.monotonic()
            if now > end:
                raise RuntimeError(f"the scenario did not finish within {limit:.0f} s")
            if proc_faults is not None:
                proc_faults.poll(progress.sim_time_s)
            _check_alive(procs, proc_faults, out_dir, progress.sim_time_s)
            heard = max(plant_start, progress.last_ecu_status_s)
            if progress.listening and now - heard > SILENCE_LIMIT_S:
                raise RuntimeError(
                    f"no status frame from the ECU on {bus_spec} for {SILENCE_LIMIT_S:.0f} s "
                    f"(simulated time {progress.sim_time_s:.2f} s){_see(out_dir, 'ecu')}"
                )
            time.sleep(0.002 if proc_faults is not None else 0.05)
    except KeyboardInterrupt:
        interrupted = True
    except RuntimeError as exc:
        failure = str(exc)
        print(f"hil: {failure}", file=sys.stderr)
    finally:
        if proc_faults is not None:
            proc_faults.cleanup()
        # the ECU first (its final disengage frame is logged), then the logger drains
        _terminate({k: v for k, v in procs.items() if k in ("ecu", "plant", "injector")})
        time.sleep(0.2)
        _terminate({k: v for k, v in procs.items() if k == "logger"}, signal.SIGINT)
        _terminate({k: v for k, v in procs.items() if k.startswith("platform-monitor")})
        progress.stop_event.set()
        for f in files.values():
            f.close()
        for s, h in old.items():
            signal.signal(s, h)
    wall_s = time.monotonic() - t_wall
    codes = {k: p.returncode for k, p in procs.items()}
    if proc_faults is not None:
        codes.update({f"ecu_killed{i}": p.returncode for i, p in enumerate(proc_faults.killed)})
    if "plant" not in procs or not log.exists() or log.stat().st_size == 0:
        # the bench never ran (a process did not start): no log to judge
        report = {
            "scenario": sc.name, "scenario_file": str(path), "mode": mode, "passed": False,
            "judged": False, "failure": failure or "the bench did not start",
            "interrupted": interrupted, "exit_codes": codes, "checks": [],
            "wall_time_s": wall_s, "log": str(log),
        }  # fmt: skip
        (out_dir / "report.json").write_text(json.dumps(report, indent=2, default=str) + "\n")
        return RunResult(False, out_dir, report, [], codes)
    report = build_report(sc, path, log, mode, wall_s, codes, checks)
    report["interrupted"] = interrupted
    report["failure"] = failure
    if mode == "realtime":
        report["platform_monitor"] = _platform_summary(out_dir)
    if proc_faults is not None:
        report["process_fault_actions"] = proc_faults.events
    accounting = frame_accounting(out_dir, procs, proc_faults)
    if accounting is not None:
        report["frame_accounting"] = accounting
        report["checks"].append(
            CheckResult("frames_accounted", accounting["logged"], accounting["sent"],
                        accounting["complete"]).as_dict()
        )  # fmt: skip
        report["passed"] = report["passed"] and accounting["complete"]
    if interrupted or failure:
        report["passed"] = False
    (out_dir / "report.json").write_text(json.dumps(report, indent=2, default=str) + "\n")
    from hil_tests.report import write_markdown

    write_markdown(report, out_dir / "report.md")
    if figures:
        try:
            from hil_tests.report import write_figures

            report["figures"] = write_figures(log, sc, out_dir)
            (out_dir / "report.json").write_text(json.dumps(report, indent=2, default=str) + "\n")
        except ImportError as exc:
            print(f"hil: figures skipped ({exc}); install matplotlib", file=sys.stderr)
    keys = {f.name for f in dataclasses.fields(CheckResult)}  # rows carry notes besides
    results = [CheckResult(**{k: v for k, v in c.items() if k in keys}) for c in report["checks"]]
    return RunResult(report["passed"], out_dir, report, results, codes)


def _check_alive(procs: dict, proc_faults: _ProcessFaults | None, out_dir: Path, sim_t: float):
    """Raise ``RuntimeError`` at once when the ECU or the logger has exited while the plant
    runs (an ECU the scenario itself killed is not a death; its restart is watched again)."""
    ecu = procs.get("ecu")
    killed = proc_faults.killed if proc_faults is not None else []
    if ecu is not None and ecu.poll() is not None and all(ecu is not k for k in killed):
        restarts = proc_faults.restarts if proc_faults is not None else 0
        name = f"ecu-restart{restarts}" if restarts else "ecu"
        raise RuntimeError(
            f"the ECU exited with status {ecu.returncode} at simulated time {sim_t:.2f} s"
            f"{_see(out_dir, name)}"
        )
    logger = procs.get("logger")
    if logger is not None and logger.poll() is not None:
        raise RuntimeError(
            f"the logger exited with status {logger.returncode} at simulated time "
            f"{sim_t:.2f} s{_see(out_dir, 'logger')}"
        )


def _last_json(path: Path, key: str) -> dict | None:
    """The last JSON line of a process's output that has ``key``."""
    if not path.exists():
        return None
    found = None
    for line in path.read_text(errors="replace").splitlines():
        line = line.strip()
        if line.startswith("{") and f'"{key}"' in line:
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if key in rec:
                found = rec
    return found


def frame_accounting(out_dir: Path, procs: dict, proc_faults) -> dict | None:
    """Frames each sender reports having sent against the frames in the log (and the logger's
    own loss report). None when a sender cannot report (a killed ECU) or the logger is not
    ``canlog record``."""
    if proc_faults is not None and proc_faults.killed:
        return None
    stats_file = out_dir / "logger-stats.json"
    if not stats_file.exists():
        return None
    logger = json.loads(stats_file.read_text())
    sent: dict[str, int | None] = {}
    plant = _last_json(out_dir / "plant.out", "plant")
    sent["plant"] = plant.get("frames_sent") if plant else None
    names = [n for n in procs if n.startswith("ecu")]
    for n in names:
        rec = _last_json(out_dir / f"{n}.out", "event")
        rec = rec if rec and rec.get("event") == "frames_sent" else None
        sent[n] = rec.get("count") if rec else None
    if "injector" in procs:
        inj_file = out_dir / "injector-stats.json"
        sent["injector"] = (
            json.loads(inj_file.read_text())["frames_sent"] if inj_file.exists() else None
        )
    if any(v is None for v in sent.values()):
        return {"sent_by": sent, "logger": logger, "sent": None, "logged": logger["frames"],
                "complete": False, "why": "a sender did not report its count"}  # fmt: skip
    total = int(sum(v for v in sent.values() if v is not None))
    lost = (logger.get("kernel_drops") or 0) + (logger.get("undecodable") or 0)
    return {
        "sent_by": sent,
        "sent": total,
        "logged": logger["frames"],
        "logger": logger,
        "complete": total == logger["frames"] and lost == 0,
    }


def scenario_calibration(sc: Scenario, path: Path) -> tuple[EcuConfig, ControlConfig]:
    """The ECU and control calibration the scenario's ECU runs with, resolved as ``ecu`` does:
    its ``ecu.config`` file (or the shipped one) with its ``ecu.calibration`` values applied
    (``ecu --set``). The judge reads limits and timeouts from here, never from the shipped
    files when the scenario changed them."""
    import tempfile

    from ecu.calib.control_config import load_control_config
    from ecu.calib.ecu_config import DEFAULT_ECU_CONFIG, load_ecu_config
    from ecu.calib.overrides import materialise

    ecu_sec = scenario_sections(path, sc)[0]
    ecu_file = DEFAULT_ECU_CONFIG if ecu_sec.config is None else path.parent / ecu_sec.config
    with tempfile.TemporaryDirectory(prefix="hil-calibration-") as folder:
        if ecu_sec.calibration:
            ecu_file = materialise(ecu_file, ecu_sec.calibration, Path(folder))
        cfg = load_ecu_config(ecu_file)
        return cfg, load_control_config(cfg.path(cfg.control_config))


def monitor_limits(cfg: EcuConfig, ctrl: ControlConfig) -> MonitorLimits:
    """The output monitor's limits from the ECU's calibration (never duplicated)."""
    import math

    m = ctrl.monitor
    return MonitorLimits(
        steer_wheel_angle_max_rad=math.radians(m.steer_wheel_angle_max_deg),
        steer_step_max_rad=math.radians(m.steer_wheel_rate_max_degps) * cfg.loop.cycle_time_s,
        cycle_time_s=cfg.loop.cycle_time_s,
    )


def scenario_monitor_limits(sc: Scenario, path: Path) -> MonitorLimits:
    """The output monitor's limits of this scenario's ECU (:func:`scenario_calibration`)."""
    return monitor_limits(*scenario_calibration(sc, path))


def input_timeout_min_s(cfg: EcuConfig) -> float:
    """The ECU's shortest input timeout under calibration ``cfg`` (its supervised messages'
    DBC cycle times and the supervision's timeout factor, as the ECU computes it)."""
    from dbc.codec import CanDatabase
    from ecu.safety.supervision import MessageMonitor

    db = CanDatabase()
    p = cfg.supervision
    return min(
        MessageMonitor(name, db.specs[name].cycle_time_s, reaction, p).timeout_s
        for name, reaction in p.messages.items()
    )


def verdict_exit_code(report: dict) -> int:
    """``hil run``'s exit code: 0 passed; 1 failed; 3 failed on a disturbed bench (a witnessed
    stall of the machine as long as an input timeout: run it again, it does not judge the ECU)."""
    if report.get("passed"):
        return 0
    return 1 if report.get("bench_valid", True) else 3


def disturbed_bench_message(report: dict) -> str | None:
    """One line on a failed run's disturbed bench (None unless the exit code is 3)."""
    if verdict_exit_code(report) != 3:
        return None
    worst = max(report["bench_disturbances"], key=lambda d: d["stall_ms"])
    return (
        f"the bench was disturbed: the machine did not run a CPU for {worst['stall_ms']:.0f} ms "
        f"at t = {worst['t_s']:.1f} s, longer than the ECU's "
        f"{report['input_timeout_min_s'] * 1e3:.0f} ms input timeout "
        f"({len(report['bench_disturbances'])} such stall(s)); this run does not judge the "
        "ECU: run it again (exit code 3)"
    )


def geometry_of(sc: Scenario) -> Geometry:
    """The body boxes of a scenario's vehicles, where the plant puts them: the host's from the
    vehicle file, centred between the axles (``plant_sim.sim``: 0.5 (a - b) ahead of the CoG),
    the traffic's from the scenario, in its order (``SIM_TrafficTruth.VehicleIndex``)."""
    ch = load_vehicle(sc.vehicle_path).chassis
    return Geometry(
        host_length_m=ch.length_m,
        host_width_m=ch.width_m,
        traffic_lengths_m=tuple(t.length_m for t in sc.traffic),
        traffic_widths_m=tuple(t.width_m for t in sc.traffic),
        host_box_ahead_of_cog_m=0.5 * (ch.cog_to_front_axle_m - ch.cog_to_rear_axle_m),
    )


def judge_log(
    log: Path,
    scenario: str | Path,
    *,
    realtime: bool | None = None,
    platform_stalls: list[Path] | None = None,
) -> dict:
    """KPIs and checks of any candump log of a run of ``scenario`` (``canlog kpi``).

    ``realtime`` (deadline checks) defaults to what the log says: the SIM_Sync mode.
    ``platform_stalls``: the platform witnesses' records of that run; by default the
    ``platform-stalls.cpu*.jsonl`` beside the log, if there are any.
    """
    path = scenario_path(str(scenario))
    sc = load_scenario(path)
    _, checks = scenario_sections(path, sc)
    run = read_run_log(log, key=key_beside(log))
    stalls = stalls_of_run(log, platform_stalls)
    return {
        "scenario": sc.name,
        "log": str(log),
        **_judgement(run, sc, path, checks, stalls, realtime),
    }


def _judgement(
    run,
    sc: Scenario,
    path: Path,
    checks: ChecksSection,
    stalls,
    realtime: bool | None,
    process_checks: tuple[CheckResult, ...] = (),
) -> dict:
    """The verdict on a run's log (shared by ``hil run`` and ``canlog kpi``): ``passed``, the
    bench fields, ``checks``, ``reactions`` and the KPIs. ``realtime`` None: what the log says
    (wall-clock compute times reported); ``process_checks``: the runner's own, on its children.
    """
    kpis = compute_kpis(run, geometry_of(sc), stalls, road=load_road(sc.map_path))
    if realtime is None:
        realtime = bool(len(run.get("ADAS_Status")) and kpis["cycle_compute_ms"]["p50"] > 0)
    results = evaluate(kpis, checks, realtime=realtime, windowed=_windowed(run, sc, checks, stalls))
    calibration = scenario_calibration(sc, path)
    fault_results, reactions = _fault_checks(run, checks, calibration)
    results += fault_results
    results += process_checks
    # the plant ends a run POST_CRASH_S after the host's first collision (plant_sim/sim.py): that
    # run ran to its defined end (the collision check judges the crash); the limit is that end
    from plant_sim.sim import POST_CRASH_S

    status = run.get("SIM_Status")
    hits = status["SimTime"][status["Collision"] > 0] if len(status) else ()
    end_s = min(sc.duration_s, float(hits[0]) + POST_CRASH_S) if len(hits) else sc.duration_s
    results.append(
        CheckResult("ran_to_the_end", kpis["duration_s"], end_s,
                    kpis["duration_s"] >= end_s - 0.1)
    )  # fmt: skip
    rows = [r.as_dict() for r in results]
    unexpected, undeclared = known_failure_notes(rows, checks.known_failures)
    return {
        "passed": all(r.passed for r in results),
        "unexpected_failures": unexpected,
        "known_failures_not_checked": undeclared,
        **bench_fields(run, stalls, calibration[0]),
        "checks": rows,
        "reactions": reactions,
        **kpis,
    }


def bench_fields(run, stalls, cfg: EcuConfig) -> dict[str, object]:
    """The report's bench verdict: ``bench_valid``, ``bench_disturbances`` (the witnessed
    stalls as long as the ECU's shortest input timeout) and that timeout, under the run's ECU
    calibration ``cfg``."""
    timeout_s = input_timeout_min_s(cfg)
    disturbed = bench_disturbances(run, stalls, timeout_s)
    return {
        "bench_valid": not disturbed,
        "bench_disturbances": disturbed,
        "input_timeout_min_s": timeout_s,
    }


def _windowed(run, sc: Scenario, checks: ChecksSection, stalls) -> dict:
    """The KPIs of each window of the scenario's checks (None: an empty window)."""
    if not checks.windows():
        return {}
    geometry, road = geometry_of(sc), load_road(sc.map_path)
    return windowed_kpis(
        run, checks, lambda w: compute_kpis(run, geometry, stalls, road=road, window=w)
    )


def _fault_checks(
    run, checks: ChecksSection, calibration: tuple[EcuConfig, ControlConfig]
) -> tuple[list[CheckResult], list[dict]]:
    needs_monitor = checks.steer_within_monitor or checks.max_status_frames_per_cycle is not None
    limits = monitor_limits(*calibration) if needs_monitor else None
    return evaluate_faults(run, checks, limits)


def _exit_codes_ok(codes: dict[str, int | None]) -> bool:
    """Every process ended by the runner's SIGTERM exits 0; an ECU the scenario killed shows
    SIGKILL and nothing else (it never died from its input)."""
    for name, code in codes.items():
        if name == "logger":
            continue
        if name.startswith("ecu_killed"):
            if code != -signal.SIGKILL:
                return False
        elif name == "ecu" or name.startswith("ecu-"):
            if code not in (0, None):
                return False
        elif code != 0:
            return False
    return True


def _platform_summary(out_dir: Path) -> dict[str, object]:
    """What the witnesses of a run saw, per CPU: stalls, their total and the worst lateness."""
    per_cpu: dict[str, object] = {}
    for p in sorted(out_dir.glob(STALL_FILES)):
        cpu = p.name.split(".")[1]
        try:
            per_cpu[cpu] = read_stalls(p)[1]
        except ValueError as exc:
            per_cpu[cpu] = {"error": str(exc)}
    return per_cpu


def build_report(sc, path, log, mode, wall_s, codes, checks) -> dict:
    run = read_run_log(log, key=key_beside(log))
    try:
        stalls, stalls_error = stalls_of_run(log), None
    except ValueError as exc:  # a damaged witness file: every miss stays the ECU's
        stalls, stalls_error = None, str(exc)
    want = {
        k: (-signal.SIGKILL if k.startswith("ecu_killed") else 0) for k in codes if k != "logger"
    }
    exited = CheckResult("processes_exited_cleanly", codes, want,
                         "plant" in codes and _exit_codes_ok(codes))  # fmt: skip
    verdict = _judgement(run, sc, path, checks, stalls, mode == "realtime", (exited,))
    if stalls_error is not None:
        verdict["platform_stalls_error"] = stalls_error
    return {
        "scenario": sc.name,
        "scenario_file": str(path),
        "description": sc.description,
        "mode": mode,
        **verdict,
        "wall_time_s": wall_s,
        "real_time_factor": verdict["duration_s"] / wall_s if wall_s > 0 else None,
        "log": str(log),
    }
