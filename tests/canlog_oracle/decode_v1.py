"""The per-frame loop of ``canlog decode`` before issue #23 (the test oracle of its output)."""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Mapping

from dbc.codec import CanDatabase
from dbc.log.decode import FrameDecoder, format_row, format_value
from dbc.log.reader import LogFrame


def decode_text(
    db: CanDatabase,
    frames: Iterable[LogFrame],
    as_csv: bool = False,
    selection: Mapping[str, frozenset[str]] | None = None,
    wanted: set[int] | None = None,
) -> str:
    decoder = FrameDecoder(db, selection)
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n") if as_csv else None
    if writer:
        writer.writerow(["time_s", "message", "signal", "value", "unit", "note"])
    for f in frames:
        if wanted is not None and f.frame_id not in wanted:
            continue
        if selection is not None and not decoder.wants(f):
            continue
        name, values, note = decoder.decode(f)
        if selection is not None and not values and not note:
            continue  # a multiplexer page without any chosen signal
        if writer is None:
            out.write(format_row(f, name, values, note) + "\n")
            continue
        ts = f"{f.timestamp:.6f}"
        if not values:
            writer.writerow([ts, name, "", "", "", note])
            continue
        spec = db.specs[name]
        for k, v in values.items():
            s = spec.signals[k]
            unit = "" if s.is_enum else s.si_unit
            writer.writerow([ts, name, k, format_value(v), unit, note])
    return out.getvalue()
