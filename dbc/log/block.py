"""Column blocks of logged frames (:class:`FrameBlock`) and the vectorised candump line parser.

:func:`parse_lines` reads a buffer of whole candump ``-l`` lines at once with numpy: the common
form ``(SSSSSSSSSS.UUUUUU) IFACE III#HEX`` / ``IIIIIIII#HEX`` (10-digit seconds, classic data of
0..8 bytes, no flag suffix) is checked and converted column-wise; every other line (remote, CAN
FD, error frames, ``.``-separated data, ``_D``, direction flags, blank, bad) goes, in its turn,
to the one-line parser of :mod:`dbc.log.reader`, which is the grammar: both give the same
frame or the same error for every line (the tests check that). No I/O, no clock.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from dbc.log.reader import CAN_EFF_MASK, LogFrame, LogLineError

#: hex digit value of a byte, 255 for any other byte
_HEX = np.full(256, 255, dtype=np.uint8)
for _i, _c in enumerate(b"0123456789"):
    _HEX[_c] = _i
for _i, _c in enumerate(b"abcdef"):
    _HEX[_c] = 10 + _i
    _HEX[_c - 32] = 10 + _i
_DIGIT = np.full(256, 255, dtype=np.uint8)
for _i, _c in enumerate(b"0123456789"):
    _DIGIT[_c] = _i
_POW10 = 10 ** np.arange(9, -1, -1, dtype=np.int64)  # 10 seconds digits
_POW10_US = 10 ** np.arange(5, -1, -1, dtype=np.int64)  # 6 microsecond digits
_DIRECTIONS = ("", "R", "T")


@dataclass
class FrameBlock:
    """Frames of consecutive log lines as columns (length ``n``), in line order.

    ``iface`` indexes :attr:`ifaces` (the reader's list, in order of first appearance);
    ``data`` is zero-padded to the block's widest frame (8, or 64 with CAN FD frames) and
    ``nbytes`` gives each frame's length; ``direction`` indexes ``("", "R", "T")``."""

    line_no: np.ndarray
    time_us: np.ndarray
    iface: np.ndarray
    frame_id: np.ndarray
    extended: np.ndarray
    remote: np.ndarray
    error: np.ndarray
    fd: np.ndarray
    fd_flags: np.ndarray
    direction: np.ndarray
    dlc: np.ndarray
    nbytes: np.ndarray
    data: np.ndarray
    ifaces: list[str]

    def __len__(self) -> int:
        return int(self.line_no.shape[0])

    def take(self, idx: np.ndarray | slice) -> FrameBlock:
        """The frames at ``idx`` (a boolean mask, indices or a slice), as a block."""
        return FrameBlock(
            self.line_no[idx], self.time_us[idx], self.iface[idx], self.frame_id[idx],
            self.extended[idx], self.remote[idx], self.error[idx], self.fd[idx],
            self.fd_flags[idx], self.direction[idx], self.dlc[idx], self.nbytes[idx],
            self.data[idx], self.ifaces,
        )  # fmt: skip

    def frames(self) -> Iterator[LogFrame]:
        """The block as :class:`LogFrame` objects."""
        names = self.ifaces
        data = self.data
        nb = self.nbytes.tolist()
        rows = [bytes(r[:k]) for r, k in zip(data.tolist(), nb, strict=True)]
        new = tuple.__new__
        for ln, t, i, fid, ext, rtr, err, fd, fl, d, dlc, payload in zip(
            self.line_no.tolist(), self.time_us.tolist(), self.iface.tolist(),
            self.frame_id.tolist(), self.extended.tolist(), self.remote.tolist(),
            self.error.tolist(), self.fd.tolist(), self.fd_flags.tolist(),
            self.direction.tolist(), self.dlc.tolist(), rows, strict=True,
        ):  # fmt: skip
            yield new(
                LogFrame,
                (ln, t / 1e6, names[i], fid, ext, payload, dlc, rtr, err, fd, fl,
                 _DIRECTIONS[d], t),
            )  # fmt: skip

    @staticmethod
    def from_frames(frames: list[LogFrame], ifaces: list[str]) -> FrameBlock:
        """:class:`LogFrame` s as a block (their interface names added to ``ifaces``)."""
        out = _Columns(len(frames))
        for i, f in enumerate(frames):
            if f.iface not in ifaces:
                ifaces.append(f.iface)
            out.put(i, f, ifaces.index(f.iface))
        block = out.block(0, ifaces)
        block.line_no = np.array([f.line_no for f in frames], dtype=np.int64)
        return block

    @staticmethod
    def empty(ifaces: list[str], width: int = 8) -> FrameBlock:
        z = np.zeros(0, dtype=np.int64)
        b = np.zeros(0, dtype=bool)
        return FrameBlock(
            z, z, z.astype(np.int32), z, b, b, b, b, z.astype(np.uint8), z.astype(np.uint8),
            z, z, np.zeros((0, width), dtype=np.uint8), ifaces,
        )  # fmt: skip


class LineParser:
    """Parses buffers of whole lines into :class:`FrameBlock` s; keeps the interface names
    (``ifaces``) across buffers. ``parse_one`` is the one-line grammar
    (``(raw, line_no) -> LogFrame | None``, raising :class:`LogLineError`); lines longer than
    ``limit`` bytes are bad.

    Three paths, fastest first, each taking what the one before left: lines of the same length
    as at least :data:`TEMPLATE_MIN` others of the buffer are checked column by column against
    the layout of the first of them (one interface, one ID length, one data length: a whole
    candump log of 8-byte frames is a 2-D byte array); other common-form lines are located
    with searches; the rest go to ``parse_one``."""

    TEMPLATE_MIN = 32

    def __init__(self, parse_one: Callable[[bytes, int], LogFrame | None], limit: int) -> None:
        self.parse_one = parse_one
        self.limit = limit
        self.ifaces: list[str] = []
        self._iface_bytes: dict[bytes, int] = {}

    def _iface_code(self, raw: bytes) -> int:
        """The code of a valid interface name (printable ASCII, no space), else -1."""
        code = self._iface_bytes.get(raw)
        if code is not None:
            return code
        if not raw or len(raw) > 64 or raw.translate(None, bytes(range(33, 127))):
            return -1
        name = raw.decode("ascii")
        if name in self.ifaces:
            code = self.ifaces.index(name)
        else:
            code = len(self.ifaces)
            self.ifaces.append(name)
        self._iface_bytes[raw] = code
        return code

    def parse(self, buf: bytes, first_line_no: int) -> tuple[FrameBlock, list[LogLineError], int]:
        """Frames and bad lines of ``buf`` (whole lines, each ending in ``\\n``; its first
        line has number ``first_line_no``), and the number of lines."""
        a = np.frombuffer(buf, dtype=np.uint8)
        ends = np.flatnonzero(a == 10)
        n = int(ends.shape[0])
        if n == 0:
            return FrameBlock.empty(self.ifaces), [], 0
        starts = np.empty(n, dtype=np.int64)
        starts[0] = 0
        starts[1:] = ends[:-1] + 1
        length = ends - starts
        out = _Columns(n)
        longest = min(80, self.limit)
        counts = np.bincount(np.minimum(length, longest + 1))
        for L in np.flatnonzero(counts >= self.TEMPLATE_MIN).tolist():
            if L < 25 or L > longest:
                continue
            if counts[L] == n:  # every line this long: the buffer is a 2-D array
                idx = np.arange(n)
                m = a.reshape(n, L + 1)[:, :L]
            else:
                idx = np.flatnonzero(length == L)
                m = a[starts[idx, None] + np.arange(L)]
            self._template(m, idx, out)
        rest = np.flatnonzero(~out.done & (length >= 25) & (length <= longest))
        if rest.shape[0]:
            self._general(a, starts[rest], ends[rest], rest, out)
        errors: list[LogLineError] = []
        slow = np.flatnonzero(~out.done)
        if slow.shape[0]:
            self._one_by_one(buf, starts, ends, slow, first_line_no, out, errors)
        return out.block(first_line_no, self.ifaces), errors, n

    def _template(self, m: np.ndarray, idx: np.ndarray, out: _Columns) -> None:
        """Lines of one length ``m`` (rows) laid out as the first of them."""
        r0 = m[0].tobytes()
        if r0[:1] != b"(" or r0[19:20] != b" ":
            return
        p = r0.find(b" ", 20)
        if p < 0:
            return
        code = self._iface_code(r0[20:p])
        if code < 0:
            return
        if r0[p + 4 : p + 5] == b"#":
            hash_at, extended = p + 4, False
        elif r0[p + 9 : p + 10] == b"#":
            hash_at, extended = p + 9, True
        else:
            return
        width = m.shape[1]
        hexlen = width - hash_at - 1
        if hexlen < 0 or hexlen > 16 or hexlen % 2:
            return
        ok = (m[:, 0] == 40) & (m[:, 11] == 46) & (m[:, 18] == 41) & (m[:, 19] == 32)
        ok &= (m[:, p] == 32) & (m[:, hash_at] == 35)
        ok &= (m[:, 20:p] == m[0, 20:p]).all(axis=1)
        d = m[:, 1:18] - np.uint8(48)
        ok &= (d[:, :10] < 10).all(axis=1) & (d[:, 11:] < 10).all(axis=1)
        h = _HEX[m[:, p + 1 : hash_at]]
        ok &= (h != 255).all(axis=1)
        hd = _HEX[m[:, hash_at + 1 :]]
        ok &= (hd != 255).all(axis=1)
        k = hash_at - p - 1
        fid = h.astype(np.int64) @ (np.int64(16) ** np.arange(k - 1, -1, -1, dtype=np.int64))
        ok &= fid <= (CAN_EFF_MASK if extended else 0x7FF)
        rows = np.flatnonzero(ok)
        if rows.shape[0] == 0:
            return
        line = idx[rows]
        d = d[rows].astype(np.int64)
        out.done[line] = True
        out.time_us[line] = (d[:, :10] @ _POW10) * 1_000_000 + d[:, 11:] @ _POW10_US
        out.iface[line] = code
        out.frame_id[line] = fid[rows]
        out.extended[line] = extended
        out.nbytes[line] = hexlen // 2
        if hexlen:
            hd = hd[rows]
            out.data[line, : hexlen // 2] = (hd[:, 0::2] << 4) | hd[:, 1::2]

    def _general(
        self, a: np.ndarray, starts: np.ndarray, ends: np.ndarray, line: np.ndarray, out: _Columns
    ) -> None:
        """Common-form lines of any layout (the interface and the data length vary)."""
        size = a.shape[0]
        st = starts

        def at(pos: np.ndarray) -> np.ndarray:
            return a[np.minimum(pos, size - 1)]

        ok = (at(st) == 40) & (at(st + 11) == 46) & (at(st + 18) == 41) & (at(st + 19) == 32)
        d = a[np.minimum(st[:, None] + np.arange(1, 18), size - 1)] - np.uint8(48)
        ok &= (d[:, :10] < 10).all(axis=1) & (d[:, 11:] < 10).all(axis=1)
        # exactly two spaces: after the time stamp and after the interface name
        is_sp = a == 32
        csum = np.zeros(size + 1, dtype=np.int64)
        np.cumsum(is_sp, out=csum[1:])
        ok &= csum[ends] - csum[starts] == 2
        spaces = np.flatnonzero(is_sp)
        if spaces.shape[0] == 0:
            return
        sp = spaces[np.minimum(np.searchsorted(spaces, st + 20), spaces.shape[0] - 1)]
        il = sp - (st + 20)
        ok &= (il >= 1) & (il <= 16) & (sp < ends)
        ext = at(sp + 9) == 35
        ok &= ext | (at(sp + 4) == 35)
        idl = np.where(ext, 8, 3)
        cols = np.arange(8)
        id_d = _HEX[a[np.minimum(sp[:, None] + 1 + cols, size - 1)]]
        id_valid = cols < idl[:, None]
        ok &= ((id_d != 255) | ~id_valid).all(axis=1)
        id_d = np.where(id_valid, id_d, 0).astype(np.int64)
        fid = (id_d << np.maximum(4 * (idl[:, None] - 1 - cols), 0)).sum(axis=1)
        ok &= np.where(ext, fid <= CAN_EFF_MASK, fid <= 0x7FF)
        d0 = sp + 1 + idl + 1
        hexlen = ends - d0
        ok &= (hexlen >= 0) & (hexlen <= 16) & (hexlen % 2 == 0)
        cols16 = np.arange(16)
        dd = _HEX[a[np.minimum(d0[:, None] + cols16, size - 1)]]
        d_valid = cols16 < hexlen[:, None]
        ok &= ((dd != 255) | ~d_valid).all(axis=1)
        # interface names (at most 16 bytes here): validated once each
        mat = a[np.minimum((st + 20)[:, None] + cols16, size - 1)]
        in_name = cols16 < il[:, None]
        ok &= ~((mat == 0) & in_name).any(axis=1)  # a NUL inside the name (the key's padding)
        mat = np.where(in_name, mat, 0).astype(np.uint8)
        keys = np.ascontiguousarray(mat).view("V16").ravel()
        uniq, inv = np.unique(keys, return_inverse=True)
        codes = np.array(
            [self._iface_code(bytes(k).rstrip(b"\0")) for k in uniq.tolist()], dtype=np.int32
        )
        iface = codes[inv.ravel()]
        ok &= iface >= 0
        rows = np.flatnonzero(ok)
        if rows.shape[0] == 0:
            return
        sel = line[rows]
        dr = d[rows].astype(np.int64)
        out.done[sel] = True
        out.time_us[sel] = (dr[:, :10] @ _POW10) * 1_000_000 + dr[:, 11:] @ _POW10_US
        out.iface[sel] = iface[rows]
        out.frame_id[sel] = fid[rows]
        out.extended[sel] = ext[rows]
        out.nbytes[sel] = hexlen[rows] // 2
        ddr = np.where(d_valid[rows], dd[rows], 0).astype(np.uint8)
        out.data[sel, :8] = (ddr[:, 0::2] << 4) | ddr[:, 1::2]

    def _one_by_one(
        self,
        buf: bytes,
        starts: np.ndarray,
        ends: np.ndarray,
        slow: np.ndarray,
        first_line_no: int,
        out: _Columns,
        errors: list[LogLineError],
    ) -> None:
        parse_one = self.parse_one
        limit = self.limit
        shown = min(80, limit)
        for i, s, e in zip(slow.tolist(), starts[slow].tolist(), ends[slow].tolist(), strict=True):
            line_no = first_line_no + i
            raw = buf[s:e]
            if len(raw) > limit:
                errors.append(LogLineError(line_no, raw[:shown], f"line longer than {limit} bytes"))
                continue
            try:
                f = parse_one(raw, line_no)
            except LogLineError as exc:
                errors.append(exc)
                continue
            if f is None:
                continue
            code = self._iface_code(f.iface.encode("ascii"))
            out.put(i, f, code)


class _Columns:
    """Per-line output columns of one buffer; ``done`` marks the lines that are frames."""

    def __init__(self, n: int) -> None:
        self.done = np.zeros(n, dtype=bool)
        self.time_us = np.zeros(n, dtype=np.int64)
        self.iface = np.zeros(n, dtype=np.int32)
        self.frame_id = np.zeros(n, dtype=np.int64)
        self.extended = np.zeros(n, dtype=bool)
        self.nbytes = np.zeros(n, dtype=np.int64)
        self.data = np.zeros((n, 8), dtype=np.uint8)
        self.special: list[tuple[int, LogFrame]] = []
        """Frames of the one-line grammar that the columns above do not hold (flags, DLC)."""

    def put(self, i: int, f: LogFrame, code: int) -> None:
        self.done[i] = True
        self.time_us[i] = f.time_us
        self.iface[i] = code
        self.frame_id[i] = f.frame_id
        self.extended[i] = f.is_extended
        self.nbytes[i] = len(f.data)
        if (
            len(f.data) > 8
            or f.is_remote
            or f.is_error
            or f.is_fd
            or f.direction
            or (f.dlc != len(f.data))
        ):
            self.special.append((i, f))
        elif f.data:
            self.data[i, : len(f.data)] = np.frombuffer(f.data, dtype=np.uint8)

    def block(self, first_line_no: int, ifaces: list[str]) -> FrameBlock:
        lines = np.flatnonzero(self.done)
        n = int(lines.shape[0])
        nb = self.nbytes[lines]
        b = FrameBlock(
            line_no=lines + first_line_no,
            time_us=self.time_us[lines],
            iface=self.iface[lines],
            frame_id=self.frame_id[lines],
            extended=self.extended[lines],
            remote=np.zeros(n, dtype=bool),
            error=np.zeros(n, dtype=bool),
            fd=np.zeros(n, dtype=bool),
            fd_flags=np.zeros(n, dtype=np.uint8),
            direction=np.zeros(n, dtype=np.uint8),
            dlc=nb.copy(),
            nbytes=nb,
            data=self.data[lines],
            ifaces=ifaces,
        )
        if self.special:
            width = max(len(f.data) for _, f in self.special)
            if width > 8:
                b.data = np.pad(b.data, ((0, 0), (0, 56)))
            pos = np.searchsorted(lines, [i for i, _ in self.special])
            for k, (_, f) in zip(pos.tolist(), self.special, strict=True):
                b.remote[k] = f.is_remote
                b.error[k] = f.is_error
                b.fd[k] = f.is_fd
                b.fd_flags[k] = f.fd_flags
                b.direction[k] = _DIRECTIONS.index(f.direction)
                b.dlc[k] = f.dlc
                if f.data:
                    b.data[k, : len(f.data)] = np.frombuffer(f.data, dtype=np.uint8)
        return b
