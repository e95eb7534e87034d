"""Tests of tools/uml/uml-run: commands inside a user-mode-linux kernel with a real vcan0.

The UML tests are marked ``uml`` and skip, with the runner's own message, when it reports
that a prerequisite is missing (exit 77: no user-mode-linux package, no gcc, ptrace not
permitted...). Install the prerequisites with ``bash tools/uml/setup.sh`` (root).

The wrapper tests at the end need only gcc (no UML).

Every subprocess has a timeout; on expiry the runner gets SIGTERM (its trap kills the UML
process group) and then SIGKILL (its guardian kills the group), so no test leaves a UML
behind even when it fails. Nothing here measures time inside UML.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
UML_RUN = ROOT / "tools" / "uml" / "uml-run"
WRAPPER_SRC = ROOT / "tools" / "uml" / "ptrace_xsave_pad.c"
PROBE_PY = ROOT / "tests" / "uml_vcan_probe.py"
# The venv's interpreter by absolute path: the guest's PID 1 starts from a bare PATH.
PYTHON = os.path.abspath(sys.executable)

EX_PREREQ = 77
EX_TIMEOUT = 124
EX_UMLFAIL = 125


def _run(cmd, *, timeout: float, env=None, cwd=None) -> subprocess.CompletedProcess:
    """Run cmd with a hard timeout; on expiry TERM, then KILL, its whole process group."""
    proc = subprocess.Popen(
        [str(c) for c in cmd],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
        env=env,
        cwd=cwd,
        start_new_session=True,
    )
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        for sig, grace in ((signal.SIGTERM, 10), (signal.SIGKILL, 10)):
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                pass
            try:
                out, err = proc.communicate(timeout=grace)
                break
            except subprocess.TimeoutExpired:
                continue
        else:
            out, err = "", ""
        pytest.fail(f"{cmd!r} did not finish within {timeout}s\nstdout:\n{out}\nstderr:\n{err}")
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def uml_run(*command, timeout: float = 60, opts=(), env=None, cwd=None):
    # The runner's own --timeout fires first, so it cleans up before ours would.
    return _run(
        [UML_RUN, "--timeout", str(max(5, int(timeout) - 10)), *opts, "--", *command],
        timeout=timeout,
        env=env,
        cwd=cwd,
    )


def _live_uml_processes(marker: str) -> list[str]:
    """Host processes of a UML whose command line contains marker (zombies excluded)."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmdline = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if marker in cmdline and "linux" in cmdline and state != "Z":
            found.append(f"{d.name} {state} {cmdline[:120]}")
    return found


@pytest.fixture(scope="module")
def uml_ready():
    """Skip (with the runner's reason) unless uml-run's prerequisites are all present."""
    res = _run([UML_RUN, "--check"], timeout=120)
    if res.returncode == EX_PREREQ:
        reason = (res.stderr.strip() or res.stdout.strip()).replace("\n", " | ")
        print(f"\numl-run reports a missing prerequisite: {reason}")
        pytest.skip(f"uml-run prerequisites missing (exit 77): {reason}")
    assert res.returncode == 0, f"uml-run --check failed ({res.returncode}):\n{res.stderr}"
    return res.stdout.strip()


@pytest.fixture
def short_tmp(tmp_path_factory):
    # A short TMPDIR for the runner: UML's mconsole socket lives under it (108-byte limit),
    # and the UML command line then names this directory, so leftovers can be found.
    d = Path(tmp_path_factory.mktemp("umlrun"))
    yield d


def _env_with_tmpdir(tmpdir: Path) -> dict:
    env = dict(os.environ)
    env["TMPDIR"] = str(tmpdir)
    return env


@pytest.mark.uml
def test_exit_status_passes_back(uml_ready, short_tmp):
    res = uml_run(
        "sh",
        "-c",
        "echo to-stdout; echo to-stderr >&2; exit 3",
        env=_env_with_tmpdir(short_tmp),
        timeout=60,
    )
    assert res.returncode == 3, res.stderr
    assert res.stdout == "to-stdout\n"
    assert "to-stderr" in res.stderr
    assert not _live_uml_processes(str(short_tmp))
    assert not list(short_tmp.glob("uml-run.*")), "per-run directory not removed"


@pytest.mark.uml
def test_vcan0_exists_inside(uml_ready, short_tmp):
    res = uml_run(
        "ip", "-details", "link", "show", "vcan0", env=_env_with_tmpdir(short_tmp), timeout=60
    )
    assert res.returncode == 0, res.stderr
    assert "vcan0" in res.stdout
    assert "link/can" in res.stdout
    assert "\n    vcan " in res.stdout, res.stdout  # the link kind in -details output
    assert "UP" in res.stdout


def readme_examples() -> list[str]:
    """The runnable ``tools/uml/uml-run`` command lines of tools/uml/README.md's first code
    block (those with a ``...`` placeholder aside)."""
    text = (ROOT / "tools" / "uml" / "README.md").read_text()
    block = text.split("```", 2)[1]
    return [
        line.strip()
        for line in block.splitlines()
        if line.strip().startswith("tools/uml/uml-run") and "..." not in line
    ]


def test_the_readme_has_runnable_examples():
    examples = readme_examples()
    assert len(examples) >= 2, examples
    assert any("pytest" in e for e in examples), examples


@pytest.mark.uml
@pytest.mark.parametrize("example", readme_examples())
def test_readme_example_runs(uml_ready, short_tmp, example):
    # exactly as a user pastes it, from the repository's top directory
    res = _run(["bash", "-c", example], timeout=300, env=_env_with_tmpdir(short_tmp), cwd=ROOT)
    assert res.returncode == 0, f"{example}\nstdout:\n{res.stdout}\nstderr:\n{res.stderr}"
    if "pytest" in example:
        assert " passed" in res.stdout and "skipped" not in res.stdout, res.stdout
    assert not _live_uml_processes(str(short_tmp))


@pytest.mark.uml
def test_two_python_can_processes_exchange_200_frames(uml_ready, short_tmp):
    res = uml_run(
        PYTHON, PROBE_PY, "exchange", "200", env=_env_with_tmpdir(short_tmp), cwd=ROOT, timeout=60
    )
    assert res.returncode == 0, f"stdout:\n{res.stdout}\nstderr:\n{res.stderr}"
    assert '"received": 200' in res.stdout
    assert '"in_order": true' in res.stdout
    assert not _live_uml_processes(str(short_tmp))


@pytest.mark.uml
def test_candump_log_of_cansend_frames_reads_on_host(uml_ready, short_tmp, tmp_path):
    import can

    frames = ["123#DEADBEEF", "1ABCDEF0#0102030405060708", "7FF#", "000#00", "18DA10F1#11223344"]
    script = (
        # candump -l writes candump-<date>.log into the cwd (= --workdir); -n: stop after N.
        f"candump -l -n {len(frames)} vcan0 >/dev/null 2>&1 & cd_pid=$!\n"
        # wait until its raw socket is bound (it shows in the receive lists)
        "i=0; while ! grep -q ' vcan0 ' /proc/net/can/rcvlist_all; do\n"
        "  i=$((i+1)); [ $i -gt 400 ] && { echo 'candump never bound' >&2; exit 90; }\n"
        "  sleep 0.05; done\n"
        + "".join(f"cansend vcan0 {f} || exit 91\n" for f in frames)
        + "wait $cd_pid\n"
    )
    res = uml_run(
        "sh",
        "-c",
        script,
        opts=("--workdir", str(tmp_path)),
        env=_env_with_tmpdir(short_tmp),
        timeout=60,
    )
    assert res.returncode == 0, f"stdout:\n{res.stdout}\nstderr:\n{res.stderr}"
    logs = sorted(tmp_path.glob("candump-*.log"))
    assert len(logs) == 1, f"expected one candump-DATE.log in {tmp_path}: {logs}"

    got = list(can.CanutilsLogReader(str(logs[0])))
    assert len(got) == len(frames)
    for msg, text in zip(got, frames, strict=True):
        ident, data = text.split("#")
        assert msg.arbitration_id == int(ident, 16)
        assert msg.is_extended_id == (len(ident) == 8)
        assert bytes(msg.data) == bytes.fromhex(data)
        assert msg.channel == "vcan0"
    stamps = [m.timestamp for m in got]
    assert stamps == sorted(stamps)


@pytest.mark.uml
def test_timeout_kills_the_uml(uml_ready, short_tmp):
    res = _run(
        [UML_RUN, "--timeout", "3", "--", "sleep", "120"],
        env=_env_with_tmpdir(short_tmp),
        timeout=40,
    )
    assert res.returncode == EX_TIMEOUT, res.stderr
    assert "timeout" in res.stderr
    assert not _live_uml_processes(str(short_tmp)), "UML processes left after a timeout"
    assert not list(short_tmp.glob("uml-run.*"))


@pytest.mark.uml
def test_sigterm_to_runner_kills_the_uml(uml_ready, short_tmp):
    proc = subprocess.Popen(
        [str(UML_RUN), "--timeout", "50", "--", "sleep", "120"],
        env=_env_with_tmpdir(short_tmp),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        # wait until the guest runs the command (its init marks it in the run dir)
        for _ in range(300):
            if any(short_tmp.glob("uml-run.*/setup.status")) and any(
                "started" in p.read_text() for p in short_tmp.glob("uml-run.*/setup.status")
            ):
                break
            if proc.poll() is not None:
                break
            try:
                proc.wait(timeout=0.1)
            except subprocess.TimeoutExpired:
                pass
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert not _live_uml_processes(str(short_tmp))
    assert not list(short_tmp.glob("uml-run.*"))


@pytest.mark.uml
def test_without_the_wrapper_uml_fails_exactly_where_the_probe_says(uml_ready, short_tmp):
    """The host's probe tells whether UML's own XSAVE buffer (``uml_xsave``) is refused here
    (a host area larger than UML's, as with AMX): then UML without the wrapper panics, a clear
    exit 125; where the host's area is not larger (e.g. 2440 bytes on some AMD hosts), it
    boots without the wrapper too."""
    env = _env_with_tmpdir(short_tmp)
    env["UML_RUN_NO_PRELOAD"] = "1"
    res = uml_run("true", env=env, timeout=60)
    if "uml_unpadded_set=rejected" in uml_ready:
        assert res.returncode == EX_UMLFAIL, res.stderr
        assert "ptrace set fp regs failed" in res.stderr
    else:
        assert "uml_unpadded_set=accepted" in uml_ready, uml_ready
        assert res.returncode == 0, res.stderr
    assert not _live_uml_processes(str(short_tmp))


_NO_PTRACE_C = r"""
/* exec argv[1..] under a seccomp filter that makes ptrace(2) fail with EPERM */
#include <errno.h>
#include <linux/filter.h>
#include <linux/seccomp.h>
#include <stddef.h>
#include <stdio.h>
#include <sys/prctl.h>
#include <sys/syscall.h>
#include <unistd.h>
int main(int argc, char **argv) {
    struct sock_filter f[] = {
        BPF_STMT(BPF_LD | BPF_W | BPF_ABS, offsetof(struct seccomp_data, nr)),
        BPF_JUMP(BPF_JMP | BPF_JEQ | BPF_K, __NR_ptrace, 0, 1),
        BPF_STMT(BPF_RET | BPF_K, SECCOMP_RET_ERRNO | EPERM),
        BPF_STMT(BPF_RET | BPF_K, SECCOMP_RET_ALLOW),
    };
    struct sock_fprog prog = {4, f};
    if (argc < 2 || prctl(PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0) ||
        prctl(PR_SET_SECCOMP, SECCOMP_MODE_FILTER, &prog)) {
        perror("seccomp");
        return 1;
    }
    execvp(argv[1], argv + 1);
    perror("exec");
    return 1;
}
"""


@pytest.mark.uml
def test_ptrace_forbidden_is_a_prerequisite_failure(uml_ready, tmp_path):
    """With ptrace blocked (as by a seccomp policy) the runner refuses with 77, clearly."""
    gcc = shutil.which("gcc")
    assert gcc, "uml_ready implies gcc"
    src, exe = tmp_path / "noptrace.c", tmp_path / "noptrace"
    src.write_text(_NO_PTRACE_C)
    res = _run([gcc, "-O2", "-o", exe, src], timeout=60)
    assert res.returncode == 0, res.stderr
    res = _run([exe, UML_RUN, "--", "true"], timeout=60)
    if res.returncode == 1 and "seccomp" in res.stderr:
        pytest.skip(f"cannot install a seccomp filter here: {res.stderr.strip()}")
    assert res.returncode == EX_PREREQ, res.stderr
    assert "ptrace is not permitted" in res.stderr


# --------------------------------------------------------------------------- no UML
def _build_wrapper(out: Path) -> tuple[Path, Path]:
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc not available: cannot build tools/uml/ptrace_xsave_pad.c")
    so, probe = out / "pad.so", out / "pad_probe"
    flags = ["-O2", "-Wall", "-Wextra"]
    for args in (
        [*flags, "-fPIC", "-shared", "-o", so, WRAPPER_SRC, "-ldl"],
        [*flags, "-DPTRACE_XSAVE_PAD_PROBE", "-o", probe, WRAPPER_SRC, "-ldl"],
    ):
        res = _run([gcc, *args], timeout=60)
        assert res.returncode == 0, res.stderr
    return so, probe


def test_wrapper_preloads_into_true_as_a_noop(tmp_path):
    so, _ = _build_wrapper(tmp_path)
    true = shutil.which("true") or "/bin/true"
    res = _run([true], env={**os.environ, "LD_PRELOAD": str(so)}, timeout=30)
    assert (res.returncode, res.stdout, res.stderr) == (0, "", "")
    res = _run(
        [true], env={**os.environ, "LD_PRELOAD": str(so), "UML_XSAVE_PAD_DEBUG": "1"}, timeout=30
    )
    assert res.returncode == 0
    assert "ptrace_xsave_pad: loaded" in res.stderr
    # ptrace is exported (interposable), and nothing else besides the usual ELF bits
    nm = shutil.which("nm")
    if nm:
        syms = _run([nm, "-D", "--defined-only", so], timeout=30).stdout.split()
        assert "ptrace" in syms


def test_wrapper_selftest_round_trips_upper_state(tmp_path):
    """The probe traces a child: short GET/SET via the wrapper keep the upper XSAVE state."""
    _, probe = _build_wrapper(tmp_path)
    for short in ("2696", "832", "576"):
        res = _run([probe, short], timeout=30)
        if res.returncode == EX_PREREQ:
            pytest.skip(f"ptrace not permitted here: {res.stdout.strip()} {res.stderr.strip()}")
        assert res.returncode == 0, res.stdout + res.stderr
        assert "result=ok" in res.stdout
    # a request of the host's full size is passed through untouched
    host = int(res.stdout.split("host_xsave=")[1].split()[0])
    res = _run([probe, str(host)], timeout=30)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "padding=not-needed" in res.stdout and "unpadded_short_set=accepted" in res.stdout


def test_probe_says_whether_umls_own_buffer_is_refused_here(tmp_path):
    """The verdict on UML's buffer follows the kernel's rule: a SET at least as long as the
    host's XSAVE area is taken, a shorter one refused, whatever the host's size."""
    _, probe = _build_wrapper(tmp_path)
    res = _run([probe], timeout=30)
    if res.returncode == EX_PREREQ:
        pytest.skip(f"ptrace not permitted here: {res.stdout.strip()} {res.stderr.strip()}")
    host = int(res.stdout.split("host_xsave=")[1].split()[0])
    assert "uml_xsave=2696" in res.stdout  # Debian bookworm's UML buffer, the default
    for uml_len, verdict in ((host - 64, "rejected"), (host, "accepted"), (host + 256, "accepted")):
        res = _run([probe, str(uml_len)], timeout=30)
        assert res.returncode == 0, res.stdout + res.stderr
        assert f"uml_xsave={uml_len} uml_unpadded_set={verdict}" in res.stdout, res.stdout
