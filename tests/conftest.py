"""Shared fixtures: the bundled bus database, and child-process hygiene."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import settings

REPO = Path(__file__).resolve().parents[1]

# Property tests: random search in every developer run (and tools/fuzz.py for long runs);
# CI (.ci/run sets HYPOTHESIS_PROFILE=ci) runs a fixed, reproducible set of examples, so that
# the gate on a commit judges that commit and not the luck of the draw. A case a developer
# run finds is kept in .hypothesis/ and replayed first next time. No profile has a wall-clock
# deadline: a property is judged on its result, never on how busy the machine was.
settings.register_profile("dev", deadline=None)
settings.register_profile(
    "ci", parent=settings.get_profile("dev"), derandomize=True, print_blob=True
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))
VENV_BIN = Path(sys.executable).parent


@pytest.fixture(scope="session", autouse=True)
def secoc_test_key(tmp_path_factory):
    """The processes the tests start are provisioned as the bench does it (docs/secoc.md), with
    the documented unit-test key (``dbc.secoc.TEST_KEY``) in ``CAO_SECOC_KEY_FILE``; a test
    of a missing key removes it."""
    from dbc.secoc import KEY_ENV, TEST_KEY

    path = tmp_path_factory.mktemp("secoc") / "test.key"
    path.write_text(TEST_KEY.hex() + "\n", encoding="ascii")
    old = os.environ.get(KEY_ENV)
    os.environ[KEY_ENV] = str(path)
    yield path
    if old is None:
        os.environ.pop(KEY_ENV, None)
    else:
        os.environ[KEY_ENV] = old


@pytest.fixture(scope="session")
def database():
    from dbc.codec import CanDatabase

    return CanDatabase()


class FakeClock:
    """A monotonic clock for the loop's tests: time moves only by sleeping or ``work``."""

    def __init__(self, t: float = 100.0) -> None:
        self.t = t
        self.sleeps: list[float] = []

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.sleeps.append(t)
        if t > self.t:
            self.t = t

    def work(self, dt: float) -> None:
        self.t += dt


def script(name: str) -> str:
    """Path of a console script of this project in the running interpreter's environment."""
    p = VENV_BIN / name
    return str(p) if p.exists() else name


def run(args: list[str], timeout: float = 60, **kw) -> subprocess.CompletedProcess:
    """Run a child process with a hard timeout (it is killed on expiry)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.run(
        args,
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=kw.pop("cwd", REPO),
        env=env,
        **kw,
    )


def wait_for_file(path: Path, timeout_s: float = 5.0) -> bool:
    """Poll until ``path`` exists (a child's ready file); whether it does."""
    end = time.monotonic() + timeout_s
    while not path.exists() and time.monotonic() < end:
        time.sleep(0.01)
    return path.exists()
