"""Running a sweep's cases: each an ordinary lockstep ``hil run`` on a private bus.

A case runs as ``hil run OUT/cases/ID/scenario.yaml --lockstep --out OUT/cases/ID
--no-figures --quiet`` in a fresh private network namespace of its own
(:func:`dbc.bus.netns.namespace_argv`, as ``hil run`` enters one itself; the sweep always
wraps it, so that parallel cases never share a bus even when the sweep itself runs inside a
namespace) and in a process group of its own. Its verdict comes from what ``hil run`` wrote
(``report.json``) and its exit status; the case's ``result.json`` is written last and
atomically, so a case folder with a ``result.json`` of the same case hash is finished and a
resumed sweep skips it.

Backends: a local pool (:func:`run_local`, N threads each waiting on one case's process) and
Ray (:func:`run_ray`, optional: ``pip install '.[cluster]'``), one task per case with its CPU
request, its folder returned to the driver as a tar archive or written to a shared path.

Ctrl-C (or SIGTERM) stops the sweep: every running case's process group gets SIGTERM (``hil
run`` ends its logger, ECU and plant; their namespace vanishes with them), then SIGKILL after
a grace period; the interrupted cases write no ``result.json`` (a resumed sweep runs them).
"""

from __future__ import annotations

import io
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tarfile
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from pathlib import Path
from typing import Any

import yaml

from hil_tests.sweep import STATUSES, Case

BIN = Path(sys.executable).parent
GRACE_S = 120.0
"""Wall seconds a case may take beyond ``hil run``'s own limit before the sweep kills it."""
STOP_WAIT_S = 20.0
"""How long a stopped case's processes get to end on SIGTERM before SIGKILL."""
OUTPUT_TAIL_LINES = 15

CaseRunner = Callable[[Case, Path], dict[str, Any]]


class SweepInterrupted(Exception):
    """Ctrl-C or SIGTERM: the running cases were stopped."""


class Running:
    """The process groups of the running cases (to stop them all on Ctrl-C)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._procs: set[subprocess.Popen] = set()
        self.stopping = threading.Event()

    def add(self, p: subprocess.Popen) -> None:
        with self._lock:
            self._procs.add(p)
        if self.stopping.is_set():  # raced with a stop: end it at once
            _signal_group(p, signal.SIGTERM)

    def discard(self, p: subprocess.Popen) -> None:
        with self._lock:
            self._procs.discard(p)

    def stop_all(self, wait_s: float = STOP_WAIT_S) -> None:
        """SIGTERM every running case's group, wait, SIGKILL what is left."""
        self.stopping.set()
        with self._lock:
            procs = list(self._procs)
        for p in procs:
            _signal_group(p, signal.SIGTERM)
        end = time.monotonic() + wait_s
        for p in procs:
            try:
                p.wait(timeout=max(0.1, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
            _signal_group(p, signal.SIGKILL)  # the children too, should any outlive hil run
            p.wait()


def _signal_group(p: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(p.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def case_argv(scenario: Path, case_dir: Path, timeout_s: float | None) -> list[str]:
    """The command line of one case: ``hil run`` in a fresh private namespace (ended with
    SIGTERM should the process that started it die: ``setpriv --pdeathsig``)."""
    from dbc.bus.netns import namespace_argv

    hil = BIN / "hil"
    argv = [str(hil) if hil.exists() else "hil", "run", str(scenario), "--lockstep",
            "--out", str(case_dir), "--no-figures", "--quiet"]  # fmt: skip
    if timeout_s is not None:
        argv += ["--timeout", f"{timeout_s:g}"]
    if shutil.which("setpriv"):
        # inside the namespace: unshare's new user namespace clears a parent-death signal
        argv = ["setpriv", "--pdeathsig", "TERM", "--", *argv]
    return namespace_argv(argv)


def hard_limit_s(case: Case) -> float:
    """The wall time after which the sweep kills a case: ``hil run``'s own limit (the
    case's ``timeout_s``, or 120 s + 20 x the duration) plus :data:`GRACE_S`."""
    if case.timeout_s is not None:
        return case.timeout_s + GRACE_S
    duration = float(yaml.safe_load(case.scenario_yaml).get("duration_s", 60.0))
    return 120.0 + 20.0 * duration + GRACE_S


def finished_result(case: Case, case_dir: Path) -> dict[str, Any] | None:
    """The case's ``result.json`` if it is complete and of this very case (same hash)."""
    try:
        res = json.loads((case_dir / "result.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(res, dict) or res.get("case_hash") != case.case_hash:
        return None
    return res if res.get("status") in STATUSES else None


def write_result(case_dir: Path, result: dict[str, Any]) -> None:
    """``result.json``, atomically (a rename): present means finished."""
    tmp = case_dir / ".result.json.tmp"
    tmp.write_text(json.dumps(result, indent=2, default=str) + "\n")
    os.replace(tmp, case_dir / "result.json")


def run_case(
    case: Case, case_dir: Path, *, running: Running | None = None, figures: bool = False
) -> dict[str, Any]:
    """Run one case (its files written into ``case_dir``) and return its result; writes
    ``result.json`` unless the sweep was stopped meanwhile (then raises
    :class:`SweepInterrupted`). Never raises for the case's own failure: a crash, a timeout
    or a broken report is the result's status."""
    running = running or Running()
    (case_dir / "result.json").unlink(missing_ok=True)
    scenario = case.write(case_dir)
    argv = case_argv(scenario, case_dir, case.timeout_s)
    if figures:
        argv.remove("--no-figures")
    limit = hard_limit_s(case)
    t0 = time.monotonic()
    timed_out = False
    with (case_dir / "hil.out").open("w") as out:
        proc = subprocess.Popen(
            argv, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
        running.add(proc)
        try:
            try:
                rc = proc.wait(timeout=limit)
            except subprocess.TimeoutExpired:
                timed_out = True
                _signal_group(proc, signal.SIGTERM)
                try:
                    proc.wait(timeout=STOP_WAIT_S)
                except subprocess.TimeoutExpired:
                    pass
                _signal_group(proc, signal.SIGKILL)
                rc = proc.wait()
            except KeyboardInterrupt:  # a Ray task cancelled: end the case, leave no result
                _signal_group(proc, signal.SIGTERM)
                try:
                    proc.wait(timeout=STOP_WAIT_S)
                except subprocess.TimeoutExpired:
                    pass
                _signal_group(proc, signal.SIGKILL)
                proc.wait()
                raise SweepInterrupted from None
        finally:
            running.discard(proc)
    wall = time.monotonic() - t0
    if running.stopping.is_set():
        raise SweepInterrupted
    result = case_result(case, case_dir, rc, wall, timed_out=timed_out, limit_s=limit)
    write_result(case_dir, result)
    return result


def _numeric_kpis(report: dict[str, Any]) -> dict[str, Any]:
    from hil_tests.checks import KPI_NAMES

    out: dict[str, Any] = {"collision": report.get("collision")}
    for name in KPI_NAMES:
        head, _, key = name.partition(".")
        v = report.get(head)
        if key:
            v = v.get(key) if isinstance(v, dict) else None
        if isinstance(v, bool) or not isinstance(v, int | float) or v is None:
            v = None if not isinstance(v, bool) else v
        elif isinstance(v, float) and not math.isfinite(v):
            v = None
        out[name] = v
    return out


def output_tail(case_dir: Path, lines: int = OUTPUT_TAIL_LINES) -> dict[str, str]:
    """The last lines of each process output of a case (``hil.out``, ``ecu.out`` ...)."""
    tails = {}
    for f in sorted(case_dir.glob("*.out")):
        try:
            text = f.read_text(errors="replace").splitlines()
        except OSError:
            continue
        tails[f.name] = "\n".join(text[-lines:])
    return tails


def case_result(
    case: Case,
    case_dir: Path,
    rc: int | None,
    wall_s: float,
    *,
    timed_out: bool = False,
    limit_s: float | None = None,
) -> dict[str, Any]:
    """A finished case's result from its exit status and ``report.json``."""
    res: dict[str, Any] = {
        "case_id": case.case_id, "index": case.index, "case_hash": case.case_hash,
        "base": case.base, "params": case.params, "exit_code": rc, "wall_s": round(wall_s, 3),
        "out_dir": str(case_dir), "failed_checks": [], "failure": None, "kpis": {},
    }  # fmt: skip
    try:
        report = json.loads((case_dir / "report.json").read_text())
    except (OSError, ValueError):
        report = None
    if timed_out:
        res["status"] = "timeout"
        res["failure"] = f"killed by the sweep after {limit_s:.0f} s of wall time"
    elif report is None or rc not in (0, 1):
        res["status"] = "error"
        res["failure"] = f"hil run exited with status {rc}" + (
            "" if report is not None else " and wrote no report.json"
        )
    elif report.get("interrupted"):
        res["status"] = "error"
        res["failure"] = "hil run was interrupted (a signal from outside the sweep)"
    elif not report.get("judged", True) or report.get("failure"):
        msg = str(report.get("failure") or "not judged")
        res["status"] = "timeout" if "did not finish within" in msg else "error"
        res["failure"] = msg
    else:
        failed = [c for c in report.get("checks", []) if not c.get("passed")]
        res["failed_checks"] = [
            {k: c.get(k) for k in ("name", "value", "limit")}
            | ({"known_failure": c["known_failure"]} if "known_failure" in c else {})
            for c in failed
        ]
        if report.get("passed") and rc == 0:
            res["status"] = "passed"
        elif failed and all("known_failure" in c for c in failed):
            res["status"] = "known_failure"
        else:
            res["status"] = "failed"
    if report is not None:
        res["kpis"] = _numeric_kpis(report)
    if res["status"] in ("error", "timeout"):
        res["output_tail"] = output_tail(case_dir)
    return res


def error_result(case: Case, case_dir: Path, exc: BaseException, wall_s: float = 0.0) -> dict:
    """The result of a case whose runner itself raised (a bug or a broken machine)."""
    return {
        "case_id": case.case_id, "index": case.index, "case_hash": case.case_hash,
        "base": case.base, "params": case.params, "exit_code": None, "wall_s": wall_s,
        "out_dir": str(case_dir), "failed_checks": [], "kpis": {}, "status": "error",
        "failure": f"{type(exc).__name__}: {exc}",
        "output_tail": {"traceback": "".join(traceback.format_exception(exc))[-3000:]},
    }  # fmt: skip


# ---------------------------------------------------------------------------------------------
# Progress
# ---------------------------------------------------------------------------------------------


def _fmt_s(s: float) -> str:
    s = max(0, int(round(s)))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


class Progress:
    """One status line (done/total, counts by status, ETA); on a terminal it updates in
    place, otherwise one plain line per finished case."""

    def __init__(self, total: int, skipped: int, workers: int, stream=None, tty=None) -> None:
        self.stream = stream if stream is not None else sys.stdout
        self.tty = self.stream.isatty() if tty is None else tty
        self.total, self.skipped, self.workers = total, skipped, workers
        self.counts = dict.fromkeys(STATUSES, 0)
        self.done_here = 0
        self.t0 = time.monotonic()
        self._lock = threading.Lock()

    def add_skipped(self, result: dict[str, Any]) -> None:
        self.counts[result["status"]] += 1

    def line(self, now: float | None = None) -> str:
        now = time.monotonic() if now is None else now
        done = self.skipped + self.done_here
        elapsed = now - self.t0
        left = self.total - done
        if self.done_here and left:
            eta = f"ETA {_fmt_s(elapsed / self.done_here * left)}"
        else:
            eta = "ETA -" if left else "done"
        counts = "  ".join(f"{k} {v}" for k, v in self.counts.items() if v)
        bar_w = 20
        filled = int(bar_w * done / self.total) if self.total else bar_w
        bar = "#" * filled + "." * (bar_w - filled)
        return (f"[{bar}] {done}/{self.total}  {counts or '-'}  elapsed {_fmt_s(elapsed)}  "
                f"{eta}")  # fmt: skip

    def show(self) -> None:
        if self.tty:
            with self._lock:
                self.stream.write("\r" + self.line().ljust(100))
                self.stream.flush()

    def case_done(self, result: dict[str, Any]) -> None:
        with self._lock:
            self.done_here += 1
            self.counts[result["status"]] += 1
            if self.tty:
                self.stream.write("\r" + self.line().ljust(100))
            else:
                self.stream.write(
                    f"sweep: {result['case_id']}: {result['status']} "
                    f"({result.get('wall_s', 0):.0f} s)  {self.line()}\n"
                )
            self.stream.flush()

    def finish(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


# ---------------------------------------------------------------------------------------------
# Backends
# ---------------------------------------------------------------------------------------------


def _guarded(runner: CaseRunner, case: Case, case_dir: Path) -> dict[str, Any]:
    t0 = time.monotonic()
    try:
        return runner(case, case_dir)
    except SweepInterrupted:
        raise
    except Exception as exc:  # noqa: BLE001 - a broken case is a result; the sweep goes on
        res = error_result(case, case_dir, exc, time.monotonic() - t0)
        try:
            write_result(case_dir, res)
        except OSError:
            pass
        return res


def run_local(
    cases: Iterable[Case],
    cases_dir: Path,
    *,
    workers: int,
    on_result: Callable[[dict[str, Any]], None],
    runner: CaseRunner | None = None,
    running: Running | None = None,
) -> None:
    """Run the cases on ``workers`` threads, each waiting on one case's processes;
    ``on_result`` gets each result as it finishes (in the calling thread). Ctrl-C stops every
    running case and raises :class:`SweepInterrupted`."""
    running = running or Running()
    if runner is None:

        def runner(case: Case, case_dir: Path) -> dict[str, Any]:
            return run_case(case, case_dir, running=running)

    def job(case: Case) -> dict[str, Any] | None:
        if running.stopping.is_set():
            return None
        return _guarded(runner, case, cases_dir / case.case_id)

    ex = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="sweep-case")
    pending: set = set()
    try:
        pending = {ex.submit(job, c) for c in cases}
        while pending:
            done, pending = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
            for f in done:
                try:
                    res = f.result()
                except SweepInterrupted:
                    continue
                if res is not None:
                    on_result(res)
    except KeyboardInterrupt:
        running.stop_all()
        for f in pending:
            f.cancel()
        ex.shutdown(wait=True, cancel_futures=True)
        raise SweepInterrupted from None
    ex.shutdown(wait=True)
    if running.stopping.is_set():
        raise SweepInterrupted


def _ray_case(case_dict: dict[str, Any], shared_dir: str | None) -> tuple[dict, bytes | None]:
    """The Ray task: run the case (in ``shared_dir`` or a temporary folder) and return its
    result and, without a shared folder, the case folder as a gzipped tar archive."""
    case = Case(**case_dict)
    if shared_dir is not None:
        case_dir = Path(shared_dir)
        case_dir.mkdir(parents=True, exist_ok=True)
        return _guarded(lambda c, d: run_case(c, d), case, case_dir), None
    with tempfile.TemporaryDirectory(prefix="sweep-case-") as tmp:
        case_dir = Path(tmp) / case.case_id
        case_dir.mkdir()
        res = _guarded(lambda c, d: run_case(c, d), case, case_dir)
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode="w:gz") as tar:
            tar.add(case_dir, arcname=".")
        return res, buf.getvalue()


def unpack_case(blob: bytes, case_dir: Path) -> None:
    """Unpack a Ray task's case folder into ``case_dir`` (replacing what was there)."""
    if case_dir.exists():
        shutil.rmtree(case_dir)
    case_dir.mkdir(parents=True)
    with tarfile.open(fileobj=io.BytesIO(blob), mode="r:gz") as tar:
        tar.extractall(case_dir, filter="data")


def ray_module():
    """``ray``, or :class:`ImportError` with the one line that says how to get it."""
    try:
        import ray
    except ImportError:
        raise ImportError(
            "the ray backend needs Ray: pip install -e '.[cluster]' (or pip install 'ray>=2.40')"
        ) from None
    return ray


def run_ray(
    cases: Iterable[Case],
    cases_dir: Path,
    *,
    on_result: Callable[[dict[str, Any]], None],
    address: str | None = None,
    cpus_per_case: float = 2.0,
    shared: bool = False,
) -> None:
    """Run each case as a Ray task (``num_cpus=cpus_per_case``: a case is a logger, an ECU
    and a plant) on a local Ray runtime (``address`` None) or an existing cluster
    (``ray://HOST:10001`` or ``auto``). ``shared``: ``cases_dir`` is a path every node sees
    (tasks write there); otherwise each task returns its folder, unpacked here. Every node
    needs the project installed at the same Python (``pip install -e '.[cluster]'``) and the
    util-linux ``unshare`` the embedded bus needs."""
    ray = ray_module()
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(address=address, include_dashboard=False, log_to_driver=False,
                 configure_logging=False)  # fmt: skip
    task = ray.remote(num_cpus=cpus_per_case, max_retries=0)(_ray_case)
    refs: dict[Any, Case] = {}
    pending: list[Any] = []
    try:
        for c in cases:
            shared_dir = str((cases_dir / c.case_id).resolve()) if shared else None
            refs[task.remote(c.to_dict(), shared_dir)] = c
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1, timeout=1.0)
            for ref in done:
                case = refs[ref]
                case_dir = cases_dir / case.case_id
                try:
                    res, blob = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - a lost task is the case's error
                    case_dir.mkdir(parents=True, exist_ok=True)
                    res, blob = error_result(case, case_dir, exc), None
                    write_result(case_dir, res)
                if blob is not None:
                    unpack_case(blob, case_dir)
                    res["out_dir"] = str(case_dir)
                    write_result(case_dir, res)
                on_result(res)
    except KeyboardInterrupt:
        left = list(pending) if pending else list(refs)
        for r in left:
            ray.cancel(r)  # KeyboardInterrupt in the task: it ends its case's processes
        ray.wait(left, num_returns=len(left), timeout=STOP_WAIT_S + 5)
        for r in left:
            ray.cancel(r, force=True)
        raise SweepInterrupted from None
    finally:
        if started_here:
            ray.shutdown()


# ---------------------------------------------------------------------------------------------
# The sweep
# ---------------------------------------------------------------------------------------------


def run_sweep(
    path: str | Path,
    out_dir: Path,
    *,
    workers: int = 1,
    backend: str = "local",
    address: str | None = None,
    cpus_per_case: float = 2.0,
    shared: bool = False,
    rerun_errors: bool = False,
    fresh: bool = False,
    figures: bool = True,
    runner: CaseRunner | None = None,
    stream=None,
    tty: bool | None = None,
) -> tuple[int, dict[str, Any]]:
    """``hil sweep``: validate every case, skip the finished ones, run the rest, write the
    outputs. Returns (exit code, ``results.json``'s metadata): 0 every case passed, 1 one did
    not, 130 interrupted (the outputs then hold the cases finished so far). Raises
    :class:`hil_tests.sweep.SweepError` on a bad sweep file or case (nothing has run then)."""
    from hil_tests.sweep import expand, load_sweep
    from hil_tests.sweep_report import write_all

    stream = stream if stream is not None else sys.stdout
    sweep = load_sweep(path)
    cases = expand(sweep)
    cases_dir = out_dir / "cases"
    cases_dir.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(sweep.path, out_dir / "sweep.yaml")
    results: dict[str, dict[str, Any]] = {}
    todo: list[Case] = []
    for c in cases:
        res = None if fresh else finished_result(c, cases_dir / c.case_id)
        if res is not None and not (rerun_errors and res["status"] in ("error", "timeout")):
            results[c.case_id] = res
        else:
            todo.append(c)
    progress = Progress(len(cases), len(results), workers, stream=stream, tty=tty)
    for r in results.values():
        progress.add_skipped(r)
    print(
        f"sweep: {sweep.name}: {len(cases)} case(s), {len(results)} finished before, "
        f"{len(todo)} to run ({backend}, "
        + (f"{workers} worker(s)" if backend == "local" else f"{cpus_per_case:g} CPU(s) per case")
        + f") -> {out_dir}",
        file=stream, flush=True,
    )  # fmt: skip
    progress.show()

    def on_result(res: dict[str, Any]) -> None:
        results[res["case_id"]] = res
        progress.case_done(res)

    def on_term(_sig, _frame):
        raise KeyboardInterrupt

    old = None
    if threading.current_thread() is threading.main_thread():
        old = signal.signal(signal.SIGTERM, on_term)
    t0 = time.monotonic()
    interrupted = False
    try:
        if backend == "local":
            run_local(todo, cases_dir, workers=workers, on_result=on_result, runner=runner)
        elif backend == "ray":
            run_ray(todo, cases_dir, on_result=on_result, address=address,
                    cpus_per_case=cpus_per_case, shared=shared)  # fmt: skip
        else:
            raise ValueError(f"unknown backend {backend!r} (local, ray)")
    except SweepInterrupted:
        interrupted = True
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)
        progress.finish()
    meta = {
        "backend": backend, "workers": workers if backend == "local" else None,
        "cpus_per_case": cpus_per_case if backend == "ray" else None,
        "total": len(cases), "run_now": progress.done_here,
        "skipped_finished": len(cases) - len(todo), "wall_s": time.monotonic() - t0,
        "interrupted": interrupted,
    }  # fmt: skip
    paths = write_all(sweep, cases, results, out_dir, meta, figures=figures)
    from hil_tests.sweep_report import counts

    c = counts(list(results.values()))
    print(
        "sweep: " + ("INTERRUPTED: " if interrupted else "")
        + (", ".join(f"{v} {k}" for k, v in c.items() if v) or "no case finished")
        + f" of {len(cases)} in {meta['wall_s']:.0f} s",
        file=stream, flush=True,
    )  # fmt: skip
    for name, p in paths.items():
        print(f"  {name + ':':9s}{p}", file=stream)
    if interrupted:
        return 130, meta
    return (0 if c["passed"] == len(cases) else 1), meta
