"""The embedded default bus: a private network namespace for python-can's udp_multicast.

A kernel without SocketCAN still lets any user run a vcan-like bus: a new network namespace
(``unshare --net --map-root-user``, no root needed) that holds only the loopback device, with
multicast enabled on it and a multicast route through it. Every process in that namespace that
opens ``udp_multicast`` sees the same frames; nothing can leave the machine (there is no other
interface, and the bus sends with TTL 0).

Command line (console script ``canbus``)::

    canbus run -- COMMAND...       run one command (and all it starts) on a fresh bus
    canbus start [--name N]        start a bus that outlives the command; prints its PID file
    canbus exec [--name N] -- CMD  run CMD in that bus's namespace (second, third terminal...)
    canbus status [--name N]       is it running?
    canbus stop [--name N]         end it

``hil run`` and the bus demo use :func:`namespace_argv` to re-execute themselves inside a fresh
namespace, so that every child (logger, plant, ECU) shares it and it vanishes with them.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from dbc.bus.spec import non_loopback_interfaces
from dbc.cli_util import parse_cli

ENV_MARKER = "CAO_ECU_NETNS"
SETUP_SCRIPT = (
    "set -e; ip link set lo up; ip link set lo multicast on; "
    "ip route add multicast 224.0.0.0/4 dev lo table local"
)


class NetnsError(RuntimeError):
    """The private namespace cannot be created or entered here."""


def in_private_namespace() -> bool:
    """True when the current network namespace has no interface but loopback."""
    return not non_loopback_interfaces()


def _require_tools() -> None:
    missing = [t for t in ("unshare", "ip", "nsenter") if shutil.which(t) is None]
    if missing:
        raise NetnsError(
            f"missing {', '.join(missing)}: install util-linux and iproute2 "
            "(Debian: apt-get install util-linux iproute2)"
        )


def namespace_argv(argv: list[str]) -> list[str]:
    """Wrap ``argv`` so that it runs inside a fresh private namespace with the bus set up."""
    _require_tools()
    script = f'{SETUP_SCRIPT}; export {ENV_MARKER}=1; exec "$@"'
    return ["unshare", "--net", "--map-root-user", "--", "sh", "-c", script, "sh", *argv]


def run_in_namespace(argv: list[str]) -> int:
    """Run ``argv`` in a fresh namespace and return its exit status."""
    proc = subprocess.Popen(namespace_argv(argv))
    try:
        return proc.wait()
    except KeyboardInterrupt:
        proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            return proc.wait()


def reexec_in_namespace_if_needed(argv: list[str] | None = None) -> None:
    """Replace the current process by itself inside a fresh namespace, unless already in one.

    Used by the entry points that start a whole bench (demo, ``hil run``).
    """
    if in_private_namespace():
        return
    args = argv if argv is not None else [sys.executable, *sys.argv]
    os.execvp("unshare", namespace_argv(args))


def state_dir() -> Path:
    base = os.environ.get("XDG_RUNTIME_DIR") or f"/tmp/cao-ecu-{os.getuid()}"
    path = Path(base) / "canbus"
    path.mkdir(parents=True, exist_ok=True, mode=0o700)
    return path


def _pid_file(name: str) -> Path:
    return state_dir() / f"{name}.pid"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def running_pid(name: str) -> int | None:
    """PID of the namespace holder of bus ``name``, or None (a stale PID file is removed)."""
    pf = _pid_file(name)
    try:
        pid = int(pf.read_text().strip())
    except (OSError, ValueError):
        return None
    if _alive(pid) and Path(f"/proc/{pid}/ns/net").exists():
        return pid
    pf.unlink(missing_ok=True)
    return None


def start(name: str) -> int:
    """Start a persistent bus namespace; returns the holder's PID."""
    _require_tools()
    if (pid := running_pid(name)) is not None:
        return pid
    with tempfile.TemporaryFile() as err:
        holder = subprocess.Popen(
            namespace_argv(["sh", "-c", "echo ready; exec sleep infinity >/dev/null 2>&1"]),
            stdout=subprocess.PIPE,
            stderr=err,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        assert holder.stdout is not None
        line = holder.stdout.readline().decode().strip()
        holder.stdout.close()
        if line != "ready":
            holder.kill()
            holder.wait()
            err.seek(0)
            why = err.read().decode(errors="replace").strip()
            raise NetnsError(f"could not create the private network namespace: {why}")
    # unshare execs sh, which execs sleep: one process, holder.pid, owns the namespace
    ns_pid = holder.pid
    _pid_file(name).write_text(f"{ns_pid}\n")
    return ns_pid


def exec_argv(name: str, argv: list[str]) -> list[str]:
    """Command line that runs ``argv`` inside the running bus namespace ``name``."""
    pid = running_pid(name)
    if pid is None:
        raise NetnsError(f"no embedded bus '{name}' is running: start it with 'canbus start'")
    env = ["env", f"{ENV_MARKER}=1"]
    if os.geteuid() == 0:
        return ["nsenter", f"--net=/proc/{pid}/ns/net", "--", *env, *argv]
    return ["nsenter", "-t", str(pid), "-U", "-n", "--preserve-credentials", "--", *env, *argv]


def stop(name: str) -> bool:
    pid = running_pid(name)
    if pid is None:
        return False
    os.kill(pid, signal.SIGTERM)
    for _ in range(100):
        if not _alive(pid):
            break
        time.sleep(0.02)
    _pid_file(name).unlink(missing_ok=True)
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="canbus",
        description="The embedded CAN bus: python-can udp_multicast in a private network "
        "namespace (no root needed; nothing leaves the host).",
    )
    sub = parser.add_subparsers(dest="cmd", required=True)
    p_run = sub.add_parser("run", help="run one command on a fresh bus")
    p_run.add_argument("command", nargs=argparse.REMAINDER)
    for cmd in ("start", "status", "stop"):
        p = sub.add_parser(cmd, help=f"{cmd} a persistent bus")
        p.add_argument("--name", default="default")
    p_exec = sub.add_parser("exec", help="run a command inside a persistent bus")
    p_exec.add_argument("--name", default="default")
    p_exec.add_argument("command", nargs=argparse.REMAINDER)
    args = parse_cli(parser, argv)
    try:
        if args.cmd == "run":
            cmd = args.command[1:] if args.command[:1] == ["--"] else args.command
            if not cmd:
                parser.error("run needs a command: canbus run -- COMMAND")
            return run_in_namespace(cmd)
        if args.cmd == "start":
            pid = start(args.name)
            print(
                f"embedded bus '{args.name}' running (namespace PID {pid}, {_pid_file(args.name)})"
            )
            print(f"attach a terminal: canbus exec --name {args.name} -- bash")
            return 0
        if args.cmd == "status":
            running = running_pid(args.name)
            print(f"'{args.name}': " + (f"running (PID {running})" if running else "not running"))
            return 0 if running else 1
        if args.cmd == "stop":
            print(f"'{args.name}': " + ("stopped" if stop(args.name) else "was not running"))
            return 0
        if args.cmd == "exec":
            cmd = args.command[1:] if args.command[:1] == ["--"] else args.command
            if not cmd:
                parser.error("exec needs a command: canbus exec -- COMMAND")
            full = exec_argv(args.name, cmd)
            os.execvp(full[0], full)
    except NetnsError as exc:
        print(f"canbus: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
