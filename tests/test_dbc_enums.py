"""The enums of dbc/enums.py, and the ECU's own, equal the DBC's value tables (``VAL_``).

The DBC file is the contract: every value table has an enum in :mod:`dbc.enums`, and every
enum equals the table of each signal it names (names and values, both ways). The ECU names
its states, fault codes and command sources with these same enums (one definition).
"""

from __future__ import annotations

from enum import IntEnum

import pytest

from dbc import enums
from dbc.codec import CanDatabase
from ecu.safety.monitor import CommandSource
from ecu.safety.supervision import ControllerState, FaultCode
from ecu.tactical.state_machine import TacticalState

DB = CanDatabase()


def _tables() -> dict[tuple[str, str], dict[str, int]]:
    """(message, signal) -> {name: value} of every value table of the DBC."""
    out = {}
    for msg in DB.db.messages:
        for sig in msg.signals:
            if sig.choices:
                out[(msg.name, sig.name)] = {str(v): int(k) for k, v in sig.choices.items()}
    return out


def _members(enum: type[IntEnum]) -> dict[str, int]:
    return {m.name: int(m.value) for m in enum}


def test_every_value_table_has_its_enum():
    covered = {pair for pairs in enums.VALUE_TABLES.values() for pair in pairs}
    assert set(_tables()) == covered


@pytest.mark.parametrize("enum", list(enums.VALUE_TABLES), ids=lambda e: e.__name__)
def test_each_enum_equals_the_value_tables_of_its_signals(enum):
    tables = _tables()
    for pair in enums.VALUE_TABLES[enum]:
        assert _members(enum) == tables[pair], pair


def test_every_enum_of_the_module_is_listed():
    declared = {
        v for v in vars(enums).values()
        if isinstance(v, type) and issubclass(v, IntEnum) and v is not IntEnum
    }  # fmt: skip
    assert declared == set(enums.VALUE_TABLES)


@pytest.mark.parametrize(
    ("ecu_enum", "dbc_enum"),
    [
        (TacticalState, enums.TacticalState),
        (ControllerState, enums.ControllerState),
        (FaultCode, enums.FaultCode),
        (CommandSource, enums.CmdSource),
    ],
    ids=lambda e: e.__name__,
)
def test_the_ecu_uses_the_dbcs_enums(ecu_enum, dbc_enum):
    assert ecu_enum is dbc_enum
