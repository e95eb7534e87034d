"""Shared set-up of the fuzz tests (tests/test_fuzz_*.py, run longer by tools/fuzz.py)."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, settings


def fuzz_settings(examples: int) -> settings:
    """``examples`` per property, or ``CAO_FUZZ_EXAMPLES`` for a long run (tools/fuzz.py)."""
    n = int(os.environ.get("CAO_FUZZ_EXAMPLES", examples))
    return settings(
        max_examples=n,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )


def scratch_dir(prefix: str) -> Path:
    """A temporary directory removed when the test process exits."""
    path = Path(tempfile.mkdtemp(prefix=prefix))
    atexit.register(shutil.rmtree, path, ignore_errors=True)
    return path
