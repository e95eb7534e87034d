"""The column-wise log tools (issue #23, item 6) against the per-frame ones, byte for byte.

* the buffer parser (:class:`dbc.log.block.LineParser`, through :class:`LogReader`) against
  the one-line grammar (:func:`dbc.log.reader.parse_line`), hypothesis over buffers of lines
  of one layout with random damage, in chunks of any size;
* :func:`dbc.log.columns.e2e_crc_rows` against :func:`dbc.codec.e2e_crc`, and
  :class:`dbc.log.columns.MessageColumns` against cantools for every message of the DBC and
  for Motorola signals;
* ``canlog decode`` (table, CSV, signal and ID selections, time windows), ``canlog stats``
  (text and JSON) and ``canlog e2e`` (text and JSON) on the recorded T4 reference log and on
  generated logs with every kind of damage (:func:`dbc.log.synth.damaged_log`), against the
  per-frame implementations: ``tests/canlog_oracle`` (decode, stats as they were) and
  :class:`dbc.log.e2e.E2EScanner` (the FrameParser-based scan).
"""

from __future__ import annotations

import gzip
import io
import json
from pathlib import Path

import cantools
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbc.codec import e2e_crc
from dbc.log import canlog
from dbc.log.columns import MessageColumns, _column, e2e_crc_rows, payload_words
from dbc.log.decode import select_signals
from dbc.log.decode_fast import BlockDecoder, time_text
from dbc.log.e2e import E2EScanner
from dbc.log.e2e_fast import BlockE2EScanner
from dbc.log.reader import LogLineError, LogReader, parse_line, time_window, time_window_blocks
from dbc.log.stats import LogStats
from dbc.log.synth import damaged_log
from tests.canlog_oracle.decode_v1 import decode_text
from tests.canlog_oracle.stats_v1 import LogStats as LogStatsV1

REFERENCE = Path(__file__).resolve().parents[1] / "hil_tests/reference/t4_overtake_straight.log.gz"


@pytest.fixture(scope="module")
def logs(database, tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("canlog_fast")
    t4 = d / "t4.log"
    t4.write_bytes(gzip.decompress(REFERENCE.read_bytes()))
    out = {"t4": t4, "t4.gz": REFERENCE}
    for seed, rate in ((1, 0.02), (2, 0.2)):
        p = d / f"damaged{seed}.log"
        p.write_text("\n".join(damaged_log(database, 8.0, seed=seed, rate=rate)) + "\n")
        out[f"damaged{seed}"] = p
    return out


LOGS = ("t4", "damaged1", "damaged2")


# --------------------------------------------------------------------------------------------
# the parser
# --------------------------------------------------------------------------------------------

_MUTATIONS = b" #G\r\t.R\xff0()_\x00:"


@st.composite
def _buffers(draw) -> tuple[bytes, int]:
    iface = draw(st.sampled_from(["vcan0", "can1", "x", "a234567890123456", "vcan0"]))
    extended = draw(st.booleans())
    nbytes = draw(st.integers(0, 8))
    n = draw(st.integers(1, 90))
    lines = []
    for _ in range(n):
        t = draw(st.integers(0, 10**10 - 1)) if draw(st.booleans()) else 1_700_000_000
        us = draw(st.integers(0, 999_999))
        ident = draw(st.integers(0, 0x1FFFFFFF if extended else 0x7FF))
        data = draw(st.binary(min_size=nbytes, max_size=nbytes)).hex()
        if draw(st.booleans()):
            data = data.upper()
        idt = f"{ident:08X}" if extended else f"{ident:03X}"
        line = f"({t:010d}.{us:06d}) {iface} {idt}#{data}".encode()
        if draw(st.integers(0, 5)) == 0:  # damage: a byte replaced, dropped or added
            pos = draw(st.integers(0, len(line) - 1))
            what = draw(st.sampled_from(["set", "drop", "add"]))
            c = bytes([draw(st.sampled_from(_MUTATIONS))])
            if what == "set":
                line = line[:pos] + c + line[pos + 1 :]
            elif what == "drop":
                line = line[:pos] + line[pos + 1 :]
            else:
                line = line[:pos] + c + line[pos:]
        elif draw(st.integers(0, 8)) == 0:  # another form, for the full grammar
            line = draw(
                st.sampled_from(
                    [b"", b"   ", b"(1.5) vcan0 123#11", b"(0000000001.000001) vcan0 123#R",
                     b"(0000000001.000001) vcan0 123##1" + b"00" * 12,
                     b"(0000000001.000001) vcan0 20000004#0000000000000000",
                     b"(0000000001.000001) vcan0 123#1122334455667788 T",
                     b"(0000000001.000001) vcan0 123#11.22", b"(0000000001.000001) v\xe9 123#"]
                )
            )  # fmt: skip
        lines.append(line)
    chunk = draw(st.sampled_from([5, 47, 300, 4096, 1 << 20]))
    end = b"\n" if draw(st.booleans()) else b""
    return b"\n".join(lines) + end, chunk


@given(_buffers())
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_buffer_parser_agrees_with_the_line_grammar(buf_chunk):
    buf, chunk = buf_chunk
    want_frames, want_errors = [], []
    for i, raw in enumerate(buf.split(b"\n")[: -1 if buf.endswith(b"\n") else None], start=1):
        try:
            f = parse_line(raw, i)
        except LogLineError as exc:
            want_errors.append(str(exc))
            continue
        if f is not None:
            want_frames.append(f)
    got_errors: list[str] = []
    reader = LogReader(io.BytesIO(buf), on_error=lambda e: got_errors.append(str(e)),
                       chunk_bytes=chunk, decompress=False)  # fmt: skip
    assert list(reader) == want_frames
    assert got_errors == want_errors


def test_time_window_of_blocks_is_that_of_frames(logs):
    for lo, hi, absolute in ((None, 5.0, False), (3.25, 9.0, False), (12.0, None, False),
                             (1767225605.5, 1767225606.0, True)):  # fmt: skip
        with LogReader(logs["t4"], chunk_bytes=4096) as r:
            got = [f for b in time_window_blocks(r.blocks(), lo, hi, absolute) for f in b.frames()]
        with LogReader(logs["t4"]) as r:
            want = list(time_window(r, lo, hi, absolute))
        assert got == want and want


def test_time_text_is_the_float_format():
    """Also past 2**32 s, where the double's digits are no longer the integer's (the two
    stamps after 2**32 s are such: printed from their integer digits they would differ)."""
    t = np.array([0, 1, 999_999, 1_000_000, 1_767_225_600_000_001, (1 << 32) * 10**6 - 1,
                  (1 << 32) * 10**6, 14_632_346_162_300_794, 20_712_783_017_061_252,
                  253_402_214_399_999_999], dtype=np.int64)  # fmt: skip
    for block in (t, *(t[i : i + 1] for i in range(t.shape[0]))):
        got = [bytes(r[r != 0]).decode() for r in time_text(block)]
        assert got == [f"{x / 1e6:.6f}" for x in block.tolist()]


# --------------------------------------------------------------------------------------------
# CRC and signal columns
# --------------------------------------------------------------------------------------------


@given(st.lists(st.binary(min_size=8, max_size=8), min_size=1, max_size=40), st.integers(0, 255))
def test_crc_rows_are_the_codec_crc(payloads, data_id):
    data = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(-1, 8)
    assert e2e_crc_rows(data, data_id).tolist() == [e2e_crc(p, data_id) for p in payloads]


@pytest.mark.parametrize("seed", range(3))
def test_message_columns_decode_as_cantools(database, seed):
    """Every message, every multiplexer value, random payloads: the signals, their order, their
    values and types are cantools' own (and a page cantools cannot decode is ``None``)."""
    rng = np.random.default_rng(seed)
    for spec in database.specs.values():
        cols = MessageColumns.of(database, spec)
        assert cols is not None, spec.name
        msg = database.db.get_message_by_frame_id(spec.frame_id)
        data = rng.integers(0, 256, size=(400, 8), dtype=np.uint8)
        le, be = payload_words(data)
        mux = cols.mux_values(le, be)
        for i in range(data.shape[0]):
            payload = bytes(data[i])
            sigs = cols.signals(None if mux is None else int(mux[i]))
            try:
                want = msg.decode(payload, decode_choices=False, scaling=True)
            except Exception:  # noqa: BLE001 - cantools' errors of a bad multiplexer
                assert sigs is None
                continue
            assert sigs is not None and [c.signal.name for c in sigs] == list(want)
            for c in sigs:
                v = c.scaled(c.raw(le[i : i + 1], be[i : i + 1]))[0].item()
                assert v == want[c.signal.name] and type(v) is type(want[c.signal.name])


_MOTOROLA = """VERSION ""
BS_:
BU_: A
BO_ 1 M: 8 A
 SG_ a : 7|12@0+ (1,0) [0|4095] "" A
 SG_ b : 11|9@0- (0.5,-3) [-200|200] "" A
 SG_ c : 30|17@0+ (1,0) [0|131071] "" A
 SG_ d : 61|6@0- (1,0) [-32|31] "" A
"""


@given(st.binary(min_size=8, max_size=8))
def test_motorola_signals_read_as_cantools(payload):
    msg = cantools.database.load_string(_MOTOROLA, "dbc").get_message_by_name("M")
    want = msg.decode(payload, decode_choices=False, scaling=False)
    le, be = payload_words(np.frombuffer(payload, dtype=np.uint8).reshape(1, 8))
    for sig in msg.signals:
        col = _column(sig)
        assert col is not None and col.raw(le, be)[0] == want[sig.name]


# --------------------------------------------------------------------------------------------
# the subcommands' output
# --------------------------------------------------------------------------------------------

_SELECTIONS = [
    dict(as_csv=False),
    dict(as_csv=True),
    dict(as_csv=False, signals="TacticalState,IMU_Data.YawRate,RxCrcErrors,PointSpeed"),
    dict(as_csv=True, signals="TrafficValid,ObjectIndex,Mode,PosX", ids={0x0C0, 0x310, 0x0D1}),
    dict(as_csv=False, ids={0x0A4, 0x123}),
]


@pytest.mark.parametrize("log", LOGS)
@pytest.mark.parametrize("sel", range(len(_SELECTIONS)))
def test_decode_is_the_per_frame_output(database, logs, log, sel):
    opt = _SELECTIONS[sel]
    selection = select_signals(database, opt["signals"].split(",")) if "signals" in opt else None
    wanted = opt.get("ids")
    with LogReader(logs[log]) as r:
        want = decode_text(database, r, opt["as_csv"], selection, wanted)
    dec = BlockDecoder(database, selection, wanted, csv_rows=opt["as_csv"])
    with LogReader(logs[log], chunk_bytes=1 << 16) as r:
        got = dec.header() + b"".join(dec.write_block(b) for b in r.blocks())
    assert got.decode() == want and len(want) > 1000


@pytest.mark.parametrize("log", LOGS)
def test_stats_is_the_per_frame_report(database, logs, log):
    with LogReader(logs[log]) as r:
        old = (
            LogStatsV1(database, batch_frames=5000)
            .add_all(r)
            .report(r.lines, r.bad_lines, r.errors)
        )
    with LogReader(logs[log], chunk_bytes=1 << 15) as r:
        new = (
            LogStats(database, batch_frames=5000)
            .add_blocks(r.blocks())
            .report(r.lines, r.bad_lines, r.errors)
        )
    assert canlog.format_stats(new) == canlog.format_stats(old)
    assert json.dumps(new.to_dict()) == json.dumps(old.to_dict())


@pytest.mark.parametrize("log", (*LOGS, "t4.gz"))
def test_e2e_is_the_frame_parser_report(database, logs, log):
    with LogReader(logs[log]) as r:
        old = E2EScanner(database).add_all(r).report(r.lines, r.bad_lines, r.errors)
    scanner = BlockE2EScanner.of(database)
    assert scanner is not None
    with LogReader(logs[log], chunk_bytes=1 << 15) as r:
        new = scanner.add_blocks(r.blocks()).report(r.lines, r.bad_lines, r.errors)
    assert canlog.format_e2e(new) == canlog.format_e2e(old)
    assert json.dumps(new.to_dict()) == json.dumps(old.to_dict())
    if log.startswith("damaged"):
        counts = {k: v for k, v in new.to_dict()["interfaces"][0]["messages"][0].items()}
        assert new.errors > 0 and counts


def test_damaged_log_has_every_kind_of_error(database, logs):
    """The generated logs exercise every E2E count (else the comparisons above prove less)."""
    with LogReader(logs["damaged2"]) as r:
        rep = E2EScanner(database).add_all(r).report(r.lines, r.bad_lines, r.errors)
    rows = [row for i in rep.interfaces for row in i.rows.values()]
    for field in ("counter_repeated", "counter_skipped", "crc", "length", "range", "malformed",
                  "unknown_id"):  # fmt: skip
        assert sum(getattr(row, field) for row in rows) > 0, field
    assert sum(i.error_frames for i in rep.interfaces) > 0 and rep.bad_lines > 0
    assert len(rep.interfaces) == 2


def test_cli_decode_writes_the_same_bytes(database, logs, capsysbinary):
    with LogReader(logs["damaged1"]) as r:
        want = decode_text(database, r, True)
    code = canlog.main(["decode", str(logs["damaged1"]), "--csv", "--no-progress"])
    out = capsysbinary.readouterr().out
    assert code == 1 and out.decode() == want
