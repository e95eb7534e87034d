"""candump -l logging: format, readers (python-can, cantools decode, canlog), lockstep clock."""

from __future__ import annotations

import io

import can
from hypothesis import given
from hypothesis import strategies as st

from dbc.benchclock import LOCKSTEP_EPOCH_S
from dbc.bus.logger import CandumpLogger, format_candump_line, read_candump
from dbc.codec import FramePacker
from dbc.log.reader import LogLineError, iter_log, parse_line
from tests.conftest import run, script


def test_line_format_matches_candump_l():
    msg = can.Message(
        arbitration_id=0xA0, data=bytes.fromhex("1F03E8030000FF00"), is_extended_id=False
    )
    assert format_candump_line(1700000000.1234567, "vcan0", msg) == (
        "(1700000000.123457) vcan0 0A0#1F03E8030000FF00"
    )
    ext = can.Message(arbitration_id=0x1ABCDE, data=b"", is_extended_id=True)
    assert format_candump_line(0.9999996, "can0", ext) == "(0000000001.000000) can0 001ABCDE#"


def _log(frames):
    bus_a, bus_b = (
        can.Bus(interface="virtual", channel="t_log"),
        can.Bus(interface="virtual", channel="t_log"),
    )
    out = io.StringIO()
    logger = CandumpLogger(bus_b, out, iface="vcan0", clock="lockstep")
    for f in frames:
        bus_a.send(f)
    logger.run(max_frames=len(frames), duration_s=5)
    bus_a.shutdown()
    bus_b.shutdown()
    return out.getvalue()


def _log_frames(database, n=30):
    """The plant's order: the clock and the batch due at t_k, the sync; (half-way) the clock
    and the 10 ms batch."""
    packer = FramePacker(database)
    frames = []
    for step in range(n):
        frames.append(packer.encode("SIM_Clock", {"SimTime": 0.02 * step}))
        frames.append(packer.encode("IMU_Data", {"YawRate": 0.01 * step}))
        frames.append(packer.encode("SIM_Sync", {"Mode": 1, "Step": step}))
        frames.append(packer.encode("SIM_Clock", {"SimTime": 0.02 * step + 0.01}))
        frames.append(packer.encode("EPS_Status", {}))
    return frames, _log(frames)


def test_lockstep_clock_is_each_frames_simulated_send_time(database):
    frames, text = _log_frames(database, n=5)
    lines = text.splitlines()
    assert len(lines) == 25
    epoch = LOCKSTEP_EPOCH_S
    assert lines[0].startswith(f"({epoch}.000000) vcan0 011#")
    assert lines[1].startswith(f"({epoch}.000001) vcan0 0B1#")  # due at t_0, before the sync
    assert lines[2].startswith(f"({epoch}.000002) vcan0 010#")
    assert lines[3].startswith(f"({epoch}.010000) vcan0 011#")
    assert lines[4].startswith(f"({epoch}.010001) vcan0 0B2#")  # the 10 ms batch
    assert lines[6].startswith(f"({epoch}.020001) vcan0 0B1#")
    _, again = _log_frames(database, n=5)
    assert again == text  # byte-identical for the same frames


def test_a_corrupted_clock_frame_never_moves_the_clock(database):
    packer = FramePacker(database)
    good = packer.encode("SIM_Clock", {"SimTime": 1.0})
    forged = packer.encode("SIM_Clock", {"SimTime": 5.0})
    forged.data = bytearray(forged.data)
    forged.data[0] ^= 0xFF  # bad CRC
    lines = _log([good, forged, packer.encode("IMU_Data", {})]).splitlines()
    assert lines[2].startswith(f"({LOCKSTEP_EPOCH_S + 1}.000002) vcan0 0B1#")


def test_a_log_of_an_older_bench_falls_back_to_the_sync_step(database):
    packer = FramePacker(database)
    frames = [packer.encode("SIM_Sync", {"Mode": 1, "Step": 3}), packer.encode("IMU_Data", {})]
    lines = _log(frames).splitlines()
    assert lines[0].startswith(f"({LOCKSTEP_EPOCH_S}.060000) vcan0 010#")
    assert lines[1].startswith(f"({LOCKSTEP_EPOCH_S}.060001) vcan0 0B1#")


def test_log_reads_back_in_python_can_cantools_and_canlog(database, tmp_path):
    frames, text = _log_frames(database)
    path = tmp_path / "candump.log"
    path.write_text(text)
    back = read_candump(path)
    assert [(m.arbitration_id, bytes(m.data)) for m in back] == [
        (f.arbitration_id, bytes(f.data)) for f in frames
    ]
    from dbc.codec import DEFAULT_DBC

    res = run([script("cantools"), "decode", str(DEFAULT_DBC)], input=text)
    assert res.returncode == 0, res.stderr
    assert res.stdout.count("SIM_Sync(") == 30 and res.stdout.count("IMU_Data(") == 30
    res = run([script("canlog"), "decode", str(path), "--csv", "--id", "IMU_Data"])
    assert res.returncode == 0, res.stderr
    rows = [r for r in res.stdout.splitlines()[1:] if ",YawRate," in r]
    assert len(rows) == 30
    assert abs(float(rows[-1].split(",")[3]) - 0.29) < 1e-3  # rad/s, SI


def test_canlog_decode_reports_bad_line_and_keeps_the_rest(database, tmp_path):
    _, text = _log_frames(database, n=3)
    lines = text.splitlines()
    lines.insert(2, "this is not a frame")
    path = tmp_path / "bad.log"
    path.write_text("\n".join(lines) + "\n")
    res = run([script("canlog"), "decode", str(path)])
    assert res.returncode == 1
    assert "line 3" in res.stderr
    assert len([r for r in res.stdout.splitlines() if r.strip()]) == 15  # 3 batches of 5: none lost


def test_reads_can_utils_style_lines():
    f = parse_line("(1436509052.249713) vcan0 0B1#0102030405060708", 1)
    assert f.frame_id == 0xB1 and f.data == bytes(range(1, 9)) and f.iface == "vcan0"
    f = parse_line("(1436509052.249713) can1 12345678#", 2)
    assert f.is_extended and f.data == b""
    assert parse_line("(1.000000) vcan0 123#R", 3).data == b""
    assert parse_line("   \n", 4) is None


@given(st.text(max_size=80))
def test_log_line_parser_never_crashes(text):
    errors: list[LogLineError] = []
    frames = list(iter_log([text], errors))
    assert len(frames) + len(errors) <= 1
