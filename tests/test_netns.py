"""The canbus launcher: one-shot runs and a persistent bus that several terminals attach to."""

from __future__ import annotations

import json
import os
import textwrap
import uuid

import pytest

from tests.conftest import run, script, wait_for_file

CANBUS = script("canbus")


@pytest.fixture
def bus_name():
    name = f"test-{uuid.uuid4().hex[:8]}"
    yield name
    run([CANBUS, "stop", "--name", name], timeout=20)


def test_run_gives_a_private_namespace_with_only_loopback():
    code = (
        "import socket, os; "
        "print([n for _, n in socket.if_nameindex()], os.environ.get('CAO_ECU_NETNS'))"
    )
    res = run([CANBUS, "run", "--", script("python"), "-c", code], timeout=30)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "['lo'] 1"


def test_run_passes_the_exit_status_back():
    res = run([CANBUS, "run", "--", "sh", "-c", "exit 7"], timeout=30)
    assert res.returncode == 7


def test_persistent_bus_shared_by_two_attached_processes(bus_name, tmp_path):
    res = run([CANBUS, "start", "--name", bus_name], timeout=30)
    assert res.returncode == 0, res.stderr
    assert run([CANBUS, "status", "--name", bus_name]).returncode == 0
    ready = tmp_path / "ready"
    rx = textwrap.dedent(
        f"""
        import json, pathlib
        from dbc.bus.spec import open_bus
        b = open_bus("udp_multicast")
        pathlib.Path({str(ready)!r}).touch()
        m = b.recv(10.0)
        print(json.dumps([m.arbitration_id, list(m.data)] if m else None))
        b.shutdown()
        """
    )
    tx = textwrap.dedent(
        """
        import can
        from dbc.bus.spec import open_bus
        b = open_bus("udp_multicast")
        b.send(can.Message(arbitration_id=0x321, data=b"hi", is_extended_id=False))
        b.shutdown()
        """
    )
    import subprocess

    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    recv = subprocess.Popen(
        [CANBUS, "exec", "--name", bus_name, "--", script("python"), "-c", rx],
        stdout=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    try:
        assert wait_for_file(ready), "receiver did not start"
        res = run([CANBUS, "exec", "--name", bus_name, "--", script("python"), "-c", tx])
        assert res.returncode == 0, res.stderr
        out, _ = recv.communicate(timeout=20)
    finally:
        if recv.poll() is None:
            recv.kill()
            recv.wait()
    assert json.loads(out.strip()) == [0x321, list(b"hi")]
    assert run([CANBUS, "stop", "--name", bus_name]).returncode == 0
    assert run([CANBUS, "status", "--name", bus_name]).returncode == 1


def test_exec_without_a_running_bus_is_a_clear_error(bus_name):
    res = run([CANBUS, "exec", "--name", bus_name, "--", "true"])
    assert res.returncode == 2
    assert "canbus start" in res.stderr
