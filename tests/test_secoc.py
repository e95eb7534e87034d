"""SecOC profile (dbc/secoc.py, docs/secoc.md): MAC round trip, every single-bit change and
every replay rejected, time-based freshness resynchronisation, an attacker one counter ahead
never costs the receiver the sender's frames, spoofing counted only on failed authentication,
key handling; and a mutation check: the properties fail when the MAC comparison is removed."""

from __future__ import annotations

import math

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbc.codec import E2E_ERRORS, CanDatabase, FramePacker, FrameParser, Reject, e2e_crc
from dbc.secoc import (
    KEY_ENV,
    PROFILE,
    TEST_KEY,
    SecOcKeyError,
    SecOcReceiver,
    load_key,
    require_key,
    resolve_key,
    truncated_mac,
    write_random_key,
)

DB = CanDatabase()
OTHER_KEY = bytes(range(16))
SETTINGS = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])


class NoMacCheck(SecOcReceiver):
    """The mutant: a receiver whose MAC comparison always passes."""

    def _mac_ok(self, parts, fv, bits, mac) -> bool:
        return True


def plant_parser(receiver_cls=SecOcReceiver, key=TEST_KEY) -> FrameParser:
    rx = receiver_cls(DB.db, key, window_steps=5)
    return FrameParser(DB, accept=["ADAS_SteerCmd", "ADAS_TorqueCmd", "ADAS_Status"], secoc=rx)


def bundle(packer: FramePacker, step: int, angle=0.1, drive=100.0, enable=1):
    torque = packer.encode(
        "ADAS_TorqueCmd",
        {"TorqueReqEnable": enable, "DriveTorqueReq": drive, "StepEcho": step % 256},
    )
    steer = packer.encode(
        "ADAS_SteerCmd",
        {"SteerReqEnable": enable, "SteerWheelAngleReq": angle, "StepEcho": step % 256},
        step=step,
    )
    return torque, steer


def deliver(parser: FrameParser, frames, now_step: int):
    assert parser.secoc is not None
    parser.secoc.now_step = now_step
    return [parser.decode(f) for f in frames]


def with_bit_flipped(frame: can.Message, bit: int) -> can.Message:
    """Flip bit ``bit`` of bytes 1..7 and recompute the E2E CRC (an E2E-aware attacker)."""
    data = bytearray(frame.data)
    data[1 + bit // 8] ^= 1 << (bit % 8)
    data[0] = e2e_crc(data, DB.specs[DB.by_id[frame.arbitration_id].name].data_id)
    return can.Message(arbitration_id=frame.arbitration_id, data=bytes(data), is_extended_id=False)


# ---------------------------------------------------------------------------- properties
def check_round_trip(receiver_cls, step, angle, drive) -> None:
    packer, parser = FramePacker(DB, TEST_KEY), plant_parser(receiver_cls)
    t, s = deliver(parser, bundle(packer, step, angle, drive), step)
    assert t is None  # the torque frame waits for its authenticator
    assert s is not None and s.name == "ADAS_SteerCmd"
    assert [p.name for p in s.authenticated] == ["ADAS_TorqueCmd"]
    assert s.values["SteerWheelAngleReq"] == pytest.approx(angle, abs=math.radians(0.01))
    assert s.authenticated[0].values["DriveTorqueReq"] == pytest.approx(drive, abs=0.25)


def check_bit_flip_rejected(receiver_cls, step, which, bit) -> None:
    """Any single-bit change of bytes 1..7 of either frame of a bundle (CRC made valid again)
    is rejected, and the sender's next bundle is still accepted."""
    packer, parser = FramePacker(DB, TEST_KEY), plant_parser(receiver_cls)
    frames = list(bundle(packer, step))
    frames[which] = with_bit_flipped(frames[which], bit)
    out = deliver(parser, frames, step)
    assert out[1] is None, f"a flipped bit {bit} of frame {which} was accepted"
    nxt = deliver(parser, bundle(packer, step + 1), step + 1)
    assert nxt[1] is not None and nxt[1].authenticated, "the sender's next bundle was lost"


def check_replay_rejected(receiver_cls, step, later) -> None:
    """A recorded bundle sent again, at once or ``later`` steps on, is rejected."""
    packer, parser = FramePacker(DB, TEST_KEY), plant_parser(receiver_cls)
    old = bundle(packer, step)
    assert deliver(parser, old, step)[1] is not None
    assert deliver(parser, old, step)[1] is None
    assert deliver(parser, bundle(packer, step + 1), step + 1)[1] is not None
    assert deliver(parser, old, step + 1 + later)[1] is None


def check_forged_sync_rejected(receiver_cls, step, offset) -> None:
    plant, ecu = (
        FramePacker(DB, TEST_KEY),
        FrameParser(DB, accept=["SIM_Sync"], secoc=receiver_cls(DB.db, TEST_KEY)),
    )
    assert ecu.decode(plant.encode("SIM_Sync", {"Mode": 1, "Step": step})) is not None
    forged = FramePacker(DB).encode("SIM_Sync", {"Mode": 1, "Step": step + offset})
    assert ecu.decode(forged) is None and ecu.last_reject == ("SIM_Sync", Reject.AUTH)
    assert ecu.secoc is not None and ecu.secoc.now_step == step  # the clock did not jump


@SETTINGS
@given(st.integers(0, 2**32 - 1), st.floats(-8.7, 8.7), st.floats(0, 8000, allow_nan=False))
def test_mac_round_trip(step, angle, drive):
    check_round_trip(SecOcReceiver, step, angle, drive)


@SETTINGS
@given(st.integers(0, 2**31), st.integers(0, 1), st.integers(0, 55))
def test_every_single_bit_flip_is_rejected(step, which, bit):
    check_bit_flip_rejected(SecOcReceiver, step, which, bit)


@SETTINGS
@given(st.integers(0, 2**31), st.integers(0, 300))
def test_every_replay_is_rejected(step, later):
    check_replay_rejected(SecOcReceiver, step, later)


@SETTINGS
@given(st.integers(0, 2**31), st.integers(1, 10_000))
def test_forged_sync_is_rejected_and_the_clock_stays(step, offset):
    check_forged_sync_rejected(SecOcReceiver, step, offset)


def test_mutation_without_the_mac_check_the_properties_fail():
    """The mutant receiver (MAC comparison removed) accepts what the properties forbid."""
    with pytest.raises(AssertionError):
        check_bit_flip_rejected(NoMacCheck, 1000, 1, 20)  # a bit of the steering angle
    with pytest.raises(AssertionError):
        check_forged_sync_rejected(NoMacCheck, 1000, 50)
    with pytest.raises(AssertionError):
        test_attacker_one_counter_ahead_costs_no_frame_of_the_ecu(NoMacCheck)
    check_round_trip(NoMacCheck, 1000, 0.1, 100.0)  # the mutant still decodes (a real mutant)


# ---------------------------------------------------------------------------- freshness
def test_attacker_one_counter_ahead_costs_no_frame_of_the_ecu(receiver_cls=SecOcReceiver):
    """Forged frames with the ECU's next counter and StepEcho (E2E-valid) before each real
    bundle: every forged one rejected, every real one accepted (issue #23)."""
    ecu, attacker = FramePacker(DB, TEST_KEY), FramePacker(DB)
    parser = plant_parser(receiver_cls)
    accepted = 0
    for step in range(100, 150):
        real = bundle(ecu, step)
        forged = [
            _counter(attacker.encode(f.arbitration_id and DB.by_id[f.arbitration_id].name,
                                     {"StepEcho": step % 256, "SteerReqEnable": 1,
                                      "SteerWheelAngleReq": 1.57, "TorqueReqEnable": 1,
                                      "DriveTorqueReq": 3000.0}), f.data[1] & 0x0F)
            for f in real
        ]  # fmt: skip
        out = deliver(parser, [*forged, *real], step)
        assert out[1] is None, "a forged command was accepted"
        assert out[3] is not None and out[3].values["SteerWheelAngleReq"] < 1.0
        accepted += 1
    assert accepted == 50
    assert parser.rejected[("ADAS_SteerCmd", Reject.AUTH)] == 50


def _counter(frame: can.Message, counter: int) -> can.Message:
    data = bytearray(frame.data)
    data[1] = (data[1] & 0xF0) | counter
    data[0] = e2e_crc(data, DB.specs[DB.by_id[frame.arbitration_id].name].data_id)
    return can.Message(arbitration_id=frame.arbitration_id, data=bytes(data), is_extended_id=False)


@given(st.integers(0, 2**31), st.integers(1, 10**6))
@SETTINGS
def test_resynchronises_after_any_gap_or_a_restarted_sender(step, gap):
    """Freshness is time-based: after a silence of any length, or a new sender process whose
    alive counters start again, the next authentic bundle is accepted at once."""
    parser = plant_parser()
    assert deliver(parser, bundle(FramePacker(DB, TEST_KEY), step), step)[1] is not None
    restarted = FramePacker(DB, TEST_KEY)
    assert deliver(parser, bundle(restarted, step + gap), step + gap)[1] is not None


def test_stale_bundle_beyond_the_window_is_rejected():
    packer, parser = FramePacker(DB, TEST_KEY), plant_parser()
    late = bundle(packer, 500)
    assert deliver(parser, late, 506)[1] is None  # 6 steps old > window 5
    assert parser.rejected[("ADAS_SteerCmd", Reject.FRESHNESS)] == 1
    assert deliver(parser, bundle(packer, 506), 506)[1] is not None
    ok = bundle(packer, 502)
    parser2 = plant_parser()
    assert deliver(parser2, ok, 507)[1] is not None  # 5 steps old: in the window


def test_wrong_key_and_no_time_are_rejected():
    wrong = FramePacker(DB, OTHER_KEY)
    parser = plant_parser()
    assert deliver(parser, bundle(wrong, 10), 10)[1] is None
    assert parser.rejected[("ADAS_SteerCmd", Reject.AUTH)] == 1
    fresh = plant_parser()
    assert fresh.decode(bundle(FramePacker(DB, TEST_KEY), 3)[1]) is None  # no time yet
    assert {Reject.AUTH, Reject.FRESHNESS} <= E2E_ERRORS


def test_sync_replay_rejected_and_without_key_plain_e2e():
    plant = FramePacker(DB, TEST_KEY)
    frames = [plant.encode("SIM_Sync", {"Mode": 1, "Step": k}) for k in range(5)]
    ecu = FrameParser(DB, accept=["SIM_Sync"], secoc=SecOcReceiver(DB.db, TEST_KEY))
    assert all(ecu.decode(f) is not None for f in frames)
    assert ecu.decode(frames[2]) is None and ecu.last_reject == ("SIM_Sync", Reject.FRESHNESS)
    tool = FrameParser(DB, accept=["SIM_Sync"])  # log tools without the key: E2E only
    assert all(tool.decode(f) is not None for f in frames)


def test_mac_is_aes_cmac_truncated_to_its_most_significant_bits():
    # RFC 4493 example 2: AES-CMAC(K, 6bc1bee22e409f96e93d7e117393172a) = 070a16b4 6b4d4144 ...
    from cryptography.hazmat.primitives.ciphers import algorithms
    from cryptography.hazmat.primitives.cmac import CMAC

    c = CMAC(algorithms.AES(TEST_KEY))
    c.update(bytes.fromhex("6bc1bee22e409f96e93d7e117393172a"))
    assert c.finalize().hex().startswith("070a16b4")
    parts = [(0x0A0, bytes(8))]
    full = truncated_mac(TEST_KEY, parts, 7, 32)
    assert truncated_mac(TEST_KEY, parts, 7, 23) == full >> 9
    assert PROFILE["ADAS_SteerCmd"].mac_bits == 23 and PROFILE["SIM_Sync"].mac_bits == 16


# ---------------------------------------------------------------------------- spoof counting
def test_ecu_counts_spoofed_own_ids_only_when_authentication_fails():
    plant = FramePacker(DB, TEST_KEY)
    ecu_rx = SecOcReceiver(DB.db, TEST_KEY)
    ecu = FrameParser(
        DB, accept=["SIM_Sync"], sent_by_self=["ADAS_SteerCmd", "ADAS_TorqueCmd", "ADAS_Status"],
        secoc=ecu_rx,
    )  # fmt: skip
    assert ecu.decode(plant.encode("SIM_Sync", {"Mode": 1, "Step": 40})) is not None
    own = FramePacker(DB, TEST_KEY)
    for f in bundle(own, 40):  # the ECU's own frames heard back: authentic, not spoofing
        ecu.decode(f)
    assert sum(ecu.spoofed.values()) == 0
    for f in bundle(FramePacker(DB), 40):  # another node, without the key
        ecu.decode(f)
    assert ecu.spoofed["ADAS_SteerCmd"] == 1 and ecu.spoofed["ADAS_TorqueCmd"] == 1
    bad = bytearray(bundle(own, 41)[1].data)
    bad[0] ^= 0xFF  # a bad CRC on the ECU's ID: not its frame
    ecu.decode(can.Message(arbitration_id=0x0A0, data=bytes(bad), is_extended_id=False))
    assert ecu.spoofed["ADAS_SteerCmd"] == 2
    plain = FramePacker(DB).encode("ADAS_Status", {})  # unsecured own IDs: counted as before
    ecu.decode(plain)
    assert ecu.spoofed["ADAS_Status"] == 1


def test_sender_refuses_a_step_that_is_not_its_step_echo():
    packer = FramePacker(DB, TEST_KEY)
    packer.encode("ADAS_TorqueCmd", {"StepEcho": 1})
    with pytest.raises(ValueError, match="StepEcho"):
        packer.encode("ADAS_SteerCmd", {"StepEcho": 1}, step=2)


# ---------------------------------------------------------------------------- keys
def test_key_files(tmp_path):
    good = tmp_path / "k"
    good.write_text("# comment\n" + TEST_KEY.hex().upper() + "\n")
    assert load_key(good) == TEST_KEY
    for text, what in (("zz", "not hexadecimal"), ("00" * 15, "15 bytes")):
        (tmp_path / "bad").write_text(text)
        with pytest.raises(SecOcKeyError, match=what):
            load_key(tmp_path / "bad")
    with pytest.raises(SecOcKeyError, match="cannot be read"):
        load_key(tmp_path / "missing")
    assert resolve_key(None, {}) is None
    assert resolve_key(None, {KEY_ENV: str(good)}) == TEST_KEY
    with pytest.raises(SecOcKeyError, match="no SecOC key"):
        require_key(None, {})
    rnd = write_random_key(tmp_path / "run.key")
    assert len(load_key(rnd)) == 16 and load_key(rnd) != TEST_KEY
    assert rnd.stat().st_mode & 0o077 == 0


# ---------------------------------------------------------------------------- canlog e2e
def test_canlog_e2e_reports_mac_failures_only_with_the_key(tmp_path, capsys):
    from dbc.bus.logger import format_candump_line
    from dbc.log.canlog import main as canlog

    plant, ecu, attacker = FramePacker(DB, TEST_KEY), FramePacker(DB, TEST_KEY), FramePacker(DB)
    lines = []
    for step in range(20):
        frames = [plant.encode("SIM_Sync", {"Mode": 1, "Step": step}), *bundle(ecu, step)]
        if step >= 10:  # a keyless node continues with the ECU's IDs
            frames += bundle(attacker, step)
        lines += [format_candump_line(1.7e9 + step * 0.02, "vcan0", f) for f in frames]
    log = tmp_path / "run.log"
    log.write_text("\n".join(lines) + "\n")
    key = tmp_path / "secoc.key"
    key.write_text(TEST_KEY.hex())
    assert canlog(["e2e", str(log), "--json", "--secoc-key", str(key)]) == 1
    rows = {
        r["label"]: r
        for r in __import__("json").loads(capsys.readouterr().out)["interfaces"][0]["messages"]
    }
    assert rows["ADAS_SteerCmd"]["auth"] == 10 and rows["ADAS_SteerCmd"]["accepted"] == 20
    # a forged torque frame is given up when a later authentic bundle arrives: the last one,
    # still waiting when the log ends, is neither accepted nor an error
    assert rows["ADAS_TorqueCmd"]["auth"] == 9 and rows["ADAS_TorqueCmd"]["accepted"] == 20
    assert rows["ADAS_TorqueCmd"]["frames"] == 30
    assert rows["SIM_Sync"]["accepted"] == 20
    assert canlog(["e2e", str(log), "--json"]) == 1  # without the key: E2E only, still works
    plain = __import__("json").loads(capsys.readouterr().out)["interfaces"][0]["messages"]
    assert all(r["auth"] == 0 for r in plain)
