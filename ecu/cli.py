"""``ecu``: the ADAS ECU process (20 ms control task on a CAN bus).

    ecu --bus SPEC --vehicle FILE --map FILE [--config FILE] [--lockstep]

Structured log lines (JSON, one per line) on stdout: start-up (with the real-time hardening
that took effect), controller-state and tactical-state changes, faults, shutdown. SIGINT and
SIGTERM end the process cleanly after a final disengage frame. Bad configuration: a clear
message and exit status 2.
"""

from __future__ import annotations

import os

# one BLAS thread: the 20 ms task's small matrix products get slower, not faster, with a
# thread pool competing for the cores (measured in benchmarks/bench_control.py: p99 2.8 ms
# against 6.3 ms). Must be set before numpy is first imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import signal  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import TYPE_CHECKING  # noqa: E402

from dbc.bus.spec import DEFAULT_BUS_SPEC, BusSpecError, open_bus  # noqa: E402
from dbc.cli_util import (  # noqa: E402
    ignore_late_stop_signals,
    number_option_error,
    parse_cli,
    report_option_errors,
)
from dbc.secoc import KEY_ENV, SecOcKeyError, require_key  # noqa: E402
from ecu.calib.bundled import default_vehicle_file  # noqa: E402

if TYPE_CHECKING:
    from tempfile import TemporaryDirectory
    from typing import TextIO

    import can

    from ecu.calib.ecu_config import EcuConfig
    from ecu.runtime.app import EcuApp, RunMode
    from ecu.runtime.config import Overrides


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ecu",
        description="ADAS ECU: tactical layer, path/speed planning and LTV-MPC trajectory "
        "following (Cao et al. 2018) on a CAN bus.",
    )
    p.add_argument("--bus", default=DEFAULT_BUS_SPEC, help="bus spec (default: %(default)s)")
    p.add_argument(
        "--vehicle", type=Path, default=default_vehicle_file(),
        help="vehicle calibration (default: %(default)s)",
    )  # fmt: skip
    p.add_argument("--map", type=Path, required=True, help="road map YAML")
    p.add_argument(
        "--config", type=Path, default=None, help="ECU calibration (ecu/calib/data/ecu/ecu.yaml)"
    )
    p.add_argument(
        "--set", action="append", default=[], metavar="PATH=VALUE",
        help="one calibration value by dotted path (repeatable): ecu.*, control.*, planning.* "
        "(e.g. control.acc.accel_min_mps2=-3.5; ecu/calib/overrides.py)",
    )  # fmt: skip
    p.add_argument("--lockstep", action="store_true", help="one cycle per SIM_Sync frame")
    p.add_argument("--max-speed", type=float, default=None, help="maximum speed [m/s]")
    p.add_argument("--max-lat-accel", type=float, default=None, help="lateral accel limit [m/s^2]")
    p.add_argument(
        "--max-lat-jerk", type=float, default=None,
        help="output monitor's lateral jerk envelope [m/s^3] (default: the calibration's)",
    )  # fmt: skip
    p.add_argument(
        "--controller", choices=("ltv_mpc", "linear_mpc_2dof", "macadam_preview"), default=None
    )
    p.add_argument("--no-planning", action="store_true", help="track the lane reference directly")
    p.add_argument("--no-overtaking", action="store_true", help="never change lanes")
    p.add_argument("--duration", type=float, default=None, help="stop after this ECU time [s]")
    p.add_argument(
        "--replay", type=Path, default=None,
        help="process replay: feed this log's vehicle frames in lockstep (no bus)",
    )  # fmt: skip
    p.add_argument("--out", type=Path, default=None, help="with --replay: write the ECU's frames")
    p.add_argument("--ready-file", type=Path, default=None, help="touched once listening")
    p.add_argument(
        "--planner-worker", choices=("process", "thread", "inline"), default=None,
        help="where path/speed planning runs (default: from the planning calibration)",
    )  # fmt: skip
    p.add_argument(
        "--secoc-key", type=Path, default=None,
        help=f"SecOC key file (32 hex digits; default: the file named by ${KEY_ENV}); "
        "required (docs/secoc.md)",
    )  # fmt: skip
    return p


def overrides_from(args: argparse.Namespace) -> Overrides:
    """The per-run settings of a parsed ``ecu`` command line (absent: the calibration's)."""
    from ecu.runtime.config import Overrides

    return Overrides(
        desired_speed_mps=args.max_speed,
        lateral_accel_max_mps2=args.max_lat_accel,
        lateral_jerk_max_mps3=args.max_lat_jerk,
        controller=args.controller,
        planning=not args.no_planning,
        overtaking=not args.no_overtaking,
    )


def run_mode(args: argparse.Namespace) -> RunMode:
    """``--replay``: replay (lockstep on the log); ``--lockstep``; else realtime."""
    from ecu.runtime.app import RunMode

    if args.replay is not None:
        return RunMode.REPLAY
    return RunMode.LOCKSTEP if args.lockstep else RunMode.REALTIME


MAX_DURATION_S = 1e6
"""The longest ``--duration`` [s] (11 days of ECU time)."""


def option_errors(args: argparse.Namespace) -> list[str | None]:
    """The one-line complaints about the numeric options (None for each one that is fine):
    finite, and within the range the calibration allows for the same setting."""
    from ecu.calib.control_config import MonitorLimits
    from ecu.calib.ecu_config import DrivingParams
    from ecu.calib.loader import field_bounds

    return [
        number_option_error(
            "--max-speed", args.max_speed, unit="m/s",
            **field_bounds(DrivingParams, "desired_speed_mps"),
        ),
        number_option_error(
            "--max-lat-accel", args.max_lat_accel, unit="m/s^2",
            **field_bounds(DrivingParams, "lateral_accel_max_mps2"),
        ),
        number_option_error(
            "--max-lat-jerk", args.max_lat_jerk, unit="m/s^3",
            **field_bounds(MonitorLimits, "lateral_jerk_max_mps3"),
        ),
        number_option_error("--duration", args.duration, ge=0, le=MAX_DURATION_S, unit="s"),
    ]  # fmt: skip


def _replay_frames(args: argparse.Namespace):
    """The frames of the ``--replay`` log and the ECU's own IDs (not replayed); raises
    ``ValueError`` with one line when the log cannot be replayed (empty, damaged, bad lines,
    no vehicle frame): a replay of part of a log would pass for a replay of all of it."""
    from dbc.codec import CanDatabase
    from ecu.runtime.replay import scan_log, stream_frames

    own = {s.frame_id for s in CanDatabase().messages_sent_by("ADAS_ECU")}
    scan = scan_log(args.replay, own)  # a first pass of counts: the log stays in its file
    if scan.errors:
        more = f" (and {scan.bad_lines - 1} more bad line(s))" if scan.bad_lines > 1 else ""
        raise ValueError(f"{args.replay}: {scan.errors[0]}{more}: not replayed")
    if not scan.frames:
        raise ValueError(f"{args.replay}: no frames: nothing to replay")
    if not scan.other_frames:
        raise ValueError(f"{args.replay}: no vehicle frames (only the ECU's): nothing to replay")
    return stream_frames(args.replay), own


def _calibration(args: argparse.Namespace) -> tuple[EcuConfig, TemporaryDirectory[str] | None]:
    """The ECU calibration of the command line: ``--config`` (or the shipped one) with the
    ``--set`` values applied, and the folder of the patched copies (None without ``--set``),
    which the caller keeps until the configuration is resolved (the control and planning
    files are read from it)."""
    from ecu.calib.ecu_config import DEFAULT_ECU_CONFIG, load_ecu_config

    cfg_path = args.config or DEFAULT_ECU_CONFIG
    calib_dir = None
    if args.set:
        import tempfile

        from ecu.calib.overrides import materialise, parse_sets

        calib_dir = tempfile.TemporaryDirectory(prefix="ecu-set-")
        cfg_path = materialise(cfg_path, parse_sets(args.set), Path(calib_dir.name))
    return load_ecu_config(cfg_path), calib_dir


def _open(args: argparse.Namespace) -> tuple[can.BusABC, TextIO | None]:
    """The bus (``--replay``: the replay bus on the log) and the replay's output file."""
    if args.replay is None:
        return open_bus(args.bus), None
    from ecu.runtime.replay import ReplayBus

    frames, own = _replay_frames(args)
    out_file = args.out.open("w") if args.out is not None else None
    return ReplayBus(frames, own, out=out_file, keep_sent=False), out_file


def main(argv: list[str] | None = None) -> int:
    args = parse_cli(build_parser(), argv)
    code = report_option_errors("ecu", option_errors(args))
    if code is not None:
        return code
    from ecu.calib.loader import ConfigError
    from ecu.runtime.app import build_app

    try:
        cfg, calib_dir = _calibration(args)  # the --set copies are kept until the ECU exits
        bus, out_file = _open(args)
    except (ConfigError, BusSpecError, ValueError) as exc:
        print(f"ecu: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        what = args.out if args.out is not None else args.replay
        print(f"ecu: cannot open {exc.filename or what}: {exc.strerror}", file=sys.stderr)
        return 2
    try:
        # after the bus and the log, so that a bad one is reported as itself
        key = require_key(args.secoc_key)
    except SecOcKeyError as exc:
        print(f"ecu: {exc}", file=sys.stderr)
        bus.shutdown()
        if out_file is not None:
            out_file.close()
        return 2
    try:
        app = build_app(
            cfg, str(args.vehicle), str(args.map), bus, mode=run_mode(args),
            overrides=overrides_from(args), planner_mode=args.planner_worker, secoc_key=key,
        )  # fmt: skip
    except ConfigError as exc:
        print(f"ecu: {exc}", file=sys.stderr)
        bus.shutdown()
        return 2
    _run(app, args, bus, out_file)
    del calib_dir
    ignore_late_stop_signals()
    return 0


def _run(app: EcuApp, args: argparse.Namespace, bus: can.BusABC, out_file: TextIO | None) -> None:
    """Run the ECU until stopped (SIGINT, SIGTERM), the duration or the replayed log ends."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: app.stop())
    from ecu.io.rx import SentFrameCounter

    sent = SentFrameCounter(bus)
    try:
        app.run(args.duration, ready_file=args.ready_file)
    finally:
        bus.shutdown()
        if out_file is not None:
            out_file.close()
        # the HIL runner's frame accounting: every frame this process put on the bus
        print(json.dumps({"event": "frames_sent", "count": sent.count}), flush=True)


if __name__ == "__main__":
    sys.exit(main())
