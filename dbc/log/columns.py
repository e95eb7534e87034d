"""Column-wise decoding of 8-byte payloads (:class:`MessageColumns`) and the E2E profile 2
CRC of many frames at once (:func:`e2e_crc_rows`), for the log tools.

The signal layout is read from the DBC as cantools loaded it (start bit, length, byte order,
sign, the multiplexer tree of the message's codec): nothing is copied by hand. A message this
module cannot do column-wise (IEEE float signals, nested multiplexers, scaled multiplexers,
signals over 52 bits) gets ``None`` from :meth:`MessageColumns.of`; callers then decode its
frames one by one with cantools. No I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from cantools.database.can import Message, Signal
from cantools.database.conversion import IdentityConversion, NamedSignalConversion

from dbc.codec import CanDatabase, MessageSpec

#: CRC-8/AUTOSAR (polynomial 0x2F, init 0xFF, final XOR 0xFF): AUTOSAR E2E profile 2
#: (AUTOSAR CP SWS E2ELibrary, E2E_P02 with Crc_CalculateCRC8H2F), as cantools computes it.
_CRC8H2F_POLY = 0x2F


def _crc_table(poly: int) -> np.ndarray:
    table = np.zeros(256, dtype=np.uint8)
    for i in range(256):
        c = i
        for _ in range(8):
            c = ((c << 1) ^ poly) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table[i] = c
    return table


_CRC8H2F = _crc_table(_CRC8H2F_POLY)


def e2e_crc_rows(data: np.ndarray, data_id: int | np.ndarray) -> np.ndarray:
    """:func:`dbc.codec.e2e_crc` of each row of an (N, 8) uint8 payload matrix: CRC-8H2F over
    bytes 1..7 and the data ID (one for all rows, or one per row)."""
    crc = np.full(data.shape[0], 0xFF, dtype=np.uint8)
    for j in range(1, 8):
        crc = _CRC8H2F[crc ^ data[:, j]]
    crc = _CRC8H2F[crc ^ np.asarray(data_id, dtype=np.uint8)]
    return crc ^ np.uint8(0xFF)


def payload_words(data: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(little-endian, big-endian) unsigned 64-bit words of each row of (N, >=8) payloads."""
    d = np.ascontiguousarray(data[:, :8])
    return d.view("<u8").ravel(), d.view(">u8").ravel().astype(np.uint64)


@dataclass(frozen=True)
class SignalColumn:
    """Where a signal sits in the 64-bit payload word and how cantools scales it."""

    signal: Signal
    shift: int
    """Right shift of the little-endian word (Intel) or the big-endian word (Motorola)."""
    big_endian: bool
    mask: int
    signed: bool

    def raw(self, le: np.ndarray, be: np.ndarray) -> np.ndarray:
        """The raw (integer) values, sign-extended."""
        word = be if self.big_endian else le
        v = ((word >> np.uint64(self.shift)) & np.uint64(self.mask)).astype(np.int64)
        if self.signed:
            top = 1 << (self.signal.length - 1)
            v = np.where(v >= top, v - (1 << self.signal.length), v)
        return v

    def scaled(self, raw: np.ndarray) -> np.ndarray:
        """cantools' ``raw_to_scaled`` without choices: ints stay ints (identity and integer
        conversions), others become ``raw * scale + offset`` in float64."""
        conv = self.signal.conversion
        if isinstance(conv, NamedSignalConversion):
            conv = conv._conversion
        if isinstance(conv, IdentityConversion):
            return raw
        scale, offset = conv.scale, conv.offset
        if isinstance(scale, int) and isinstance(offset, int):
            return raw * scale + offset
        return raw.astype(np.float64) * scale + offset


def _column(sig: Signal) -> SignalColumn | None:
    if sig.is_float or sig.length > 52 or sig.length < 1:
        return None
    if sig.byte_order == "little_endian":
        return SignalColumn(sig, sig.start, False, (1 << sig.length) - 1, sig.is_signed)
    msb = 8 * (sig.start // 8) + (7 - sig.start % 8)  # sequential bit number of the MSB
    shift = 64 - msb - sig.length
    if shift < 0:
        return None
    return SignalColumn(sig, shift, True, (1 << sig.length) - 1, sig.is_signed)


class MessageColumns:
    """Column-wise decoding of one 8-byte message: which signals a frame carries (by its
    multiplexer value, in cantools' order) and their raw values."""

    def __init__(
        self,
        spec: MessageSpec,
        message: Message,
        top: list[SignalColumn],
        mux: SignalColumn | None,
        pages: dict[int, list[SignalColumn]],
    ) -> None:
        self.spec = spec
        self.message = message
        self.top = top
        self.mux = mux
        self.pages = pages
        """Multiplexer value -> the signals it adds (none for a plain message)."""

    @staticmethod
    def of(database: CanDatabase, spec: MessageSpec) -> MessageColumns | None:
        """The column decoder of ``spec``, or ``None`` if it must be decoded frame by frame."""
        msg = database.db.get_message_by_frame_id(spec.frame_id)
        if spec.length != 8 or msg.length != 8:
            return None
        codecs = msg._codecs  # cantools' multiplexer tree: the order it decodes in
        if codecs is None:
            return None
        top = [_column(s) for s in codecs["signals"]]
        muxes = codecs["multiplexers"]
        if any(c is None for c in top) or len(muxes) > 1:
            return None
        cols = [c for c in top if c is not None]
        if not muxes:
            return MessageColumns(spec, msg, cols, None, {})
        ((mux_name, nodes),) = muxes.items()
        mux = next((c for c in cols if c.signal.name == mux_name), None)
        if mux is None or mux.signed:
            return None
        conv = mux.signal.conversion
        inner = conv._conversion if isinstance(conv, NamedSignalConversion) else conv
        if not isinstance(inner, IdentityConversion):
            return None
        pages: dict[int, list[SignalColumn]] = {}
        for value, node in nodes.items():
            if node["multiplexers"]:
                return None
            page = [_column(s) for s in node["signals"]]
            if any(c is None for c in page):
                return None
            pages[int(value)] = [c for c in page if c is not None]
        return MessageColumns(spec, msg, cols, mux, pages)

    def mux_values(self, le: np.ndarray, be: np.ndarray) -> np.ndarray | None:
        """The multiplexer value of each row (``None`` for a plain message)."""
        return None if self.mux is None else self.mux.raw(le, be)

    def signals(self, mux_value: int | None) -> list[SignalColumn] | None:
        """The signals a frame with this multiplexer value carries, in cantools' order;
        ``None`` for a value the DBC lacks (cantools cannot decode the frame)."""
        if self.mux is None:
            return self.top
        page = self.pages.get(int(mux_value))  # type: ignore[arg-type]
        return None if page is None else self.top + page
