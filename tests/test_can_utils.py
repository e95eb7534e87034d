"""Interop with can-utils' ``log2asc`` and ``asc2log`` (the Debian package ``can-utils``; CI
installs it, elsewhere these tests skip and say why).

* ``log2asc`` on a lockstep log: one header, and the time stamps python-can reads back from
  its ASC are the log's own (within 1 us). Lockstep logs start at
  :data:`dbc.benchclock.LOCKSTEP_EPOCH_S` for this: ``log2asc`` takes a zero second for "no
  time yet" (its ``!start_tv.tv_sec`` test), so a log from epoch 0 gets a header per frame of
  its first second and every later frame 1 s early -- shown here on such a log.
* ``asc2log`` on the ASC file of ``canlog convert``: the frames come back, dated from the
  file's ``date`` line. asc2log reads that line only with a ``de_DE`` locale (24-hour dates;
  ``en_US`` for am/pm ones); the test builds one with ``localedef`` in a private ``LOCPATH``
  and skips the date check, saying why, where it cannot.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import can
import pytest

from dbc.benchclock import LOCKSTEP_EPOCH_S
from dbc.bus.logger import CandumpLogger
from dbc.codec import CanDatabase, FramePacker
from dbc.log import canlog
from dbc.log.reader import LogReader

LOG2ASC = shutil.which("log2asc")
ASC2LOG = shutil.which("asc2log")
needs_log2asc = pytest.mark.skipif(
    LOG2ASC is None, reason="can-utils log2asc not installed (apt-get install can-utils)"
)
needs_asc2log = pytest.mark.skipif(
    ASC2LOG is None, reason="can-utils asc2log not installed (apt-get install can-utils)"
)
#: Each test's child processes see the same zone as the test (python-can reads ASC dates as
#: local time, as log2asc and asc2log write and read them).
TZ = {"TZ": "UTC"}


def _tool(args: list[str], **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        args, capture_output=True, text=True, timeout=60, env={**os.environ, **TZ, **env}
    )


@pytest.fixture(autouse=True)
def _utc(monkeypatch):
    monkeypatch.setenv("TZ", "UTC")
    import time

    time.tzset()
    yield
    monkeypatch.undo()
    time.tzset()


def _lockstep_log(path: Path, seconds: float = 2.5) -> Path:
    """A log as the bench's lockstep logger writes it: SIM_Clock before each 10 ms batch,
    every frame stamped with its simulated send time from LOCKSTEP_EPOCH_S."""
    db = CanDatabase()
    packer = FramePacker(db)
    with path.open("w") as fh:
        logger = CandumpLogger(None, fh, clock="lockstep")  # type: ignore[arg-type]
        for k in range(round(seconds / 0.01)):
            logger.write(packer.encode("SIM_Clock", {"SimTime": 0.01 * k}))
            logger.write(packer.encode("IMU_Data", {"YawRate": 0.001 * k}))
            logger.write(packer.encode("ESP_WheelSpeeds", {}))
            if k % 2 == 0:
                logger.write(packer.encode("ADAS_SteerCmd", {"SteerWheelAngleReq": 0.01}))
    return path


def _restamped(src: Path, dst: Path, shift_us: int) -> Path:
    out = []
    for f in LogReader(src):
        t = f.time_us + shift_us
        out.append(f"({t // 10**6:010d}.{t % 10**6:06d}) {f.iface} {f.frame_id:03X}#{f.data.hex()}")
    dst.write_text("\n".join(out) + "\n")
    return dst


def _log2asc(log: Path, asc: Path) -> list[can.Message]:
    res = _tool([LOG2ASC, "-I", str(log), "-O", str(asc), "vcan0"])  # type: ignore[list-item]
    assert res.returncode == 0, res.stderr
    return list(can.ASCReader(str(asc), relative_timestamp=False))


@needs_log2asc
def test_log2asc_on_a_lockstep_log_gives_one_header_and_the_log_s_times(tmp_path):
    log = _lockstep_log(tmp_path / "lockstep.log")
    ours = list(can.CanutilsLogReader(str(log)))
    assert ours[0].timestamp == LOCKSTEP_EPOCH_S and ours[-1].timestamp > LOCKSTEP_EPOCH_S + 2
    back = _log2asc(log, tmp_path / "l.asc")
    headers = [ln for ln in (tmp_path / "l.asc").read_text().splitlines() if ln.startswith("date")]
    assert len(headers) == 1
    assert len(back) == len(ours)
    for a, b in zip(ours, back, strict=True):
        assert (b.arbitration_id, bytes(b.data)) == (a.arbitration_id, bytes(a.data))
        assert b.timestamp == pytest.approx(a.timestamp, abs=1e-6)


@needs_log2asc
def test_log2asc_misreads_a_log_from_epoch_0(tmp_path):
    """Why lockstep logs do not start at 0 (the bench's logs before LOCKSTEP_EPOCH_S): the
    check above fails on such a log."""
    log = _restamped(
        _lockstep_log(tmp_path / "l.log"), tmp_path / "zero.log", -LOCKSTEP_EPOCH_S * 10**6
    )
    ours = list(can.CanutilsLogReader(str(log)))
    assert ours[0].timestamp == 0
    back = _log2asc(log, tmp_path / "zero.asc")
    headers = [
        ln for ln in (tmp_path / "zero.asc").read_text().splitlines() if ln.startswith("date")
    ]
    first_second = sum(1 for m in ours if m.timestamp < 1.0)
    assert len(headers) > 1 and len(headers) >= first_second - 1
    late = [
        (a.timestamp, b.timestamp) for a, b in zip(ours, back, strict=True) if a.timestamp >= 1.5
    ]
    assert late and all(b == pytest.approx(a - 1.0, abs=1e-6) for a, b in late)


@needs_log2asc
def test_canlog_convert_agrees_with_log2asc(tmp_path, capsys):
    """Both ASC files of a two-interface log hold the same frames at the same times."""
    log = tmp_path / "two.log"
    src = _lockstep_log(tmp_path / "l.log", 0.3).read_text().splitlines()
    two = [ln.replace("vcan0", "can1" if i % 3 else "can0") for i, ln in enumerate(src)]
    log.write_text("\n".join(two) + "\n")
    ours = tmp_path / "ours.asc"
    assert canlog.main(["convert", str(log), "--out", str(ours)]) == 0
    capsys.readouterr()
    theirs = tmp_path / "theirs.asc"
    res = _tool([LOG2ASC, "-I", str(log), "-O", str(theirs), "can0", "can1"])  # type: ignore[list-item]
    assert res.returncode == 0, res.stderr
    a = list(can.ASCReader(str(ours), relative_timestamp=False))
    b = list(can.ASCReader(str(theirs), relative_timestamp=False))
    key = [(m.arbitration_id, m.is_extended_id, bytes(m.data), m.channel) for m in a]
    assert key == [(m.arbitration_id, m.is_extended_id, bytes(m.data), m.channel) for m in b]
    for x, y in zip(a, b, strict=True):
        assert x.timestamp == pytest.approx(y.timestamp, abs=1e-6)


# --------------------------------------------------------------------------------------------
# asc2log
# --------------------------------------------------------------------------------------------


def _asc2log(asc: Path, out: Path, **env: str) -> subprocess.CompletedProcess:
    res = _tool([ASC2LOG, "-I", str(asc), "-O", str(out)], **env)  # type: ignore[list-item]
    assert res.returncode == 0, res.stderr
    return res


@pytest.fixture(scope="module")
def de_locale(tmp_path_factory) -> dict[str, str]:
    """A private ``de_DE`` locale for asc2log (LOCPATH), or a skip saying why there is none."""
    if shutil.which("localedef") is None:
        pytest.skip("no localedef: asc2log cannot read any ASC date line here (needs de_DE)")
    loc = tmp_path_factory.mktemp("locale")
    res = subprocess.run(
        ["localedef", "-i", "de_DE", "-f", "ISO-8859-1", str(loc / "de_DE")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    if not (loc / "de_DE" / "LC_TIME").exists():
        pytest.skip(
            "cannot build a de_DE locale (apt-get install locales): asc2log cannot read "
            f"any ASC date line here ({res.stderr.strip()[:120]})"
        )
    return {"LOCPATH": str(loc)}


@needs_asc2log
def test_asc2log_reads_back_the_frames_of_canlog_convert(tmp_path, capsys):
    log = _lockstep_log(tmp_path / "l.log", 1.2)
    asc = tmp_path / "l.asc"
    assert canlog.main(["convert", str(log), "--out", str(asc)]) == 0
    capsys.readouterr()
    back = tmp_path / "back.log"
    _asc2log(asc, back)
    ours, theirs = list(LogReader(log)), list(LogReader(back))
    assert [(f.frame_id, f.data) for f in ours] == [(f.frame_id, f.data) for f in theirs]
    assert {f.iface for f in theirs} == {"can0"} and {f.direction for f in theirs} == {"R"}
    t0, b0 = ours[0].time_us, theirs[0].time_us
    assert [f.time_us - t0 for f in ours] == [f.time_us - b0 for f in theirs]


def _date_offsets(log: Path, back: Path) -> set[int]:
    return {b.time_us - a.time_us for a, b in zip(LogReader(log), LogReader(back), strict=True)}


@needs_asc2log
def test_asc2log_dates_canlog_convert_at_the_log_start(tmp_path, capsys, de_locale):
    """The ``date`` line is the first frame's time (to the ms, the frames' offsets from that
    ms): asc2log gives back each frame's own time stamp. asc2log 2020.11 reads the date into
    a partly uninitialised ``struct tm`` (``tm_isdst``), so its dates may come out a whole
    hour off; nothing in the file can change that."""
    log = tmp_path / "f.log"
    log.write_text(
        "(1700000000.005123) vcan0 0B1#00\n(1700000000.105124) vcan0 0B1#01\n"
        "(1700000003.999999) vcan0 0B1#02\n"
    )
    asc = tmp_path / "f.asc"
    assert canlog.main(["convert", str(log), "--out", str(asc)]) == 0
    capsys.readouterr()
    res = _asc2log(asc, tmp_path / "back.log", **de_locale)
    assert "Not able to determine" not in res.stderr, res.stderr
    (offset,) = _date_offsets(log, tmp_path / "back.log")
    assert offset in (0, -3_600_000_000, 3_600_000_000)
    # python-can's own writer dates the file at the conversion: the check fails on it
    plain = tmp_path / "plain.asc"
    with can.ASCWriter(str(plain)) as w:
        for f in LogReader(log):
            w.on_message_received(f.to_message(channel=0))
    res = _asc2log(plain, tmp_path / "plain.log", **de_locale)
    (wrong,) = _date_offsets(log, tmp_path / "plain.log")
    assert abs(wrong) > 10 * 3_600_000_000
