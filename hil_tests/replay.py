"""Replay regression (openpilot's process replay) for the ECU.

``python -m hil_tests.replay record [--seconds S]``
    Runs T4 in lockstep, keeps its log up to ``S`` simulated seconds (cut before a sync frame,
    so every ECU answer of a kept step is kept too) and stores it, gzip-compressed, as the
    reference ``hil_tests/reference/t4_overtake_straight.log.gz`` with the ECU's arguments in
    ``t4_overtake_straight.json``. Do this on purpose, when a behaviour change is intended.

``python -m hil_tests.replay check``
    Replays the reference's vehicle frames through ``ecu --replay`` and diffs the ECU's frames
    against the recorded ones (what ``hil_tests/test_replay.py`` does).
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from dbc.codec import CanDatabase
from dbc.secoc import KEY_ENV, TEST_KEY
from ecu.calib.bundled import resource_dir
from ecu.runtime.replay import read_frames

REFERENCE_DIR = resource_dir("hil_tests", "reference")
SCENARIO = "t4_overtake_straight"
BIN = Path(sys.executable).parent
REPO = resource_dir("ecu").parent
"""The folder holding the packages (a checkout or site-packages): the reference's map path
is relative to it."""


def _test_key_file(folder: Path) -> Path:
    """:data:`dbc.secoc.TEST_KEY` in a file of ``folder``."""
    path = folder / "secoc-test.key"
    path.write_text(TEST_KEY.hex() + "\n", encoding="ascii")
    return path


def ecu_ids(db: CanDatabase) -> set[int]:
    return {s.frame_id for s in db.messages_sent_by("ADAS_ECU")}


def record(seconds: float) -> Path:
    from hil_tests.checks import parse_sections
    from hil_tests.runner import scenario_path
    from plant_sim.scenario import load_scenario

    path = scenario_path(SCENARIO)
    sc = load_scenario(path)
    ecu, _ = parse_sections(sc.ecu, sc.checks)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        # the documented SecOC test key (docs/secoc.md), so that the replay can verify the
        # reference's SIM_Sync frames and sign its commands as the recording did
        env = {**os.environ, KEY_ENV: str(_test_key_file(out))}
        proc = subprocess.run(
            [str(BIN / "hil"), "run", SCENARIO, "--out", str(out / "run"), "--quiet",
             "--no-figures"],
            check=False, cwd=REPO, timeout=1200, env=env,
        )  # fmt: skip
        out = out / "run"
        log = out / "candump.log"
        # exit 1 is a run with (declared) failed checks; anything else did not run through
        if proc.returncode not in (0, 1) or not log.exists():
            raise RuntimeError(f"hil run {SCENARIO} failed (exit {proc.returncode}): not recorded")
        lines = log.read_text().splitlines()
        own = {f" {i:03X}#" for i in ecu_ids(CanDatabase())}
        if not any(any(k in ln for k in own) for ln in lines):
            raise RuntimeError(f"hil run {SCENARIO}: the log has no ECU frame: not recorded")
    sync = f" {CanDatabase().specs['SIM_Sync'].frame_id:03X}#"
    last_step = round(seconds / 0.02)
    kept = []
    n_sync = 0
    for line in lines:
        if sync in line:
            if n_sync == last_step:
                break
            n_sync += 1
        kept.append(line)
    REFERENCE_DIR.mkdir(exist_ok=True)
    ref = REFERENCE_DIR / f"{SCENARIO}.log.gz"
    with gzip.open(ref, "wt", encoding="ascii") as fh:
        fh.write("\n".join(kept) + "\n")
    args = ["--map", str(sc.map_path.resolve().relative_to(REPO))]
    args += ecu.cli_args(Path(sc.source_dir))
    meta = {"scenario": SCENARIO, "seconds": seconds, "steps": n_sync, "ecu_args": args}
    (REFERENCE_DIR / f"{SCENARIO}.json").write_text(json.dumps(meta, indent=2) + "\n")
    return ref


@dataclass
class ReplayDiff:
    reference_frames: int
    replayed_frames: int
    first_mismatch: int | None
    detail: str


def check() -> ReplayDiff:
    db = CanDatabase()
    ref = REFERENCE_DIR / f"{SCENARIO}.log.gz"
    meta = json.loads((REFERENCE_DIR / f"{SCENARIO}.json").read_text())
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "replayed.log"
        key = _test_key_file(Path(tmp))
        proc = subprocess.run(
            [str(BIN / "ecu"), "--replay", str(ref), "--out", str(out), "--secoc-key", str(key),
             *meta["ecu_args"]],
            capture_output=True, text=True, cwd=REPO, timeout=1200,
        )  # fmt: skip
        if proc.returncode != 0:
            raise RuntimeError(f"ecu --replay failed: {proc.stderr[-2000:]}")
        replayed, _ = read_frames(out)
    recorded, _ = read_frames(ref)
    own = ecu_ids(db)
    a = [f for f in recorded if f.frame_id in own]
    b = [f for f in replayed if f.frame_id in own]
    for i, (x, y) in enumerate(zip(a, b, strict=False)):
        if (x.frame_id, x.data) != (y.frame_id, y.data):
            return ReplayDiff(len(a), len(b), i, _explain(db, i, x, y))
    if len(b) < len(a):
        return ReplayDiff(len(a), len(b), len(b), "the replay sent fewer frames")
    return ReplayDiff(len(a), len(b), None, "identical")


def _explain(db: CanDatabase, i: int, x, y) -> str:
    name_x, vx = db.decode_si(x.frame_id, x.data) if x.frame_id in db.by_id else ("?", {})
    name_y, vy = db.decode_si(y.frame_id, y.data) if y.frame_id in db.by_id else ("?", {})
    diffs = {k: (vx.get(k), vy.get(k)) for k in set(vx) | set(vy) if vx.get(k) != vy.get(k)}
    return f"ECU frame {i}: recorded {name_x}, replayed {name_y}; differing signals {diffs}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hil_tests.replay", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="re-record the reference log (intended changes only)")
    r.add_argument("--seconds", type=float, default=15.0)
    sub.add_parser("check", help="replay and diff against the reference")
    args = p.parse_args(argv)
    if args.cmd == "record":
        print(f"reference written: {record(args.seconds)}")
        return 0
    d = check()
    print(f"{d.reference_frames} recorded ECU frames, {d.replayed_frames} replayed: {d.detail}")
    return 0 if d.first_mismatch is None else 1


if __name__ == "__main__":
    sys.exit(main())
