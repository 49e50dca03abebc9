"""``quadsitl check``: fly scenarios in parallel and judge each against its ``[[expect]]`` tables.

Every scenario is validated first (a bad one exits 2 before anything flies), then flown, each in
its own child process, ``--jobs`` at a time; its log is read and its expectations evaluated. A
table (scenario, expectation, measured, bound, result) and a one-line summary follow; ``--junit``
and ``--json`` write the same for CI. Exit 0 only if every flight completed and every
expectation passed, 1 otherwise, 2 for bad input, 130 interrupted. A crashing child, a timeout
or a missing or short log is a failed test case with its reason, never a hang or a pass.

``--laws 0,1,2,3,4`` (or ``all``) flies every scenario once with each tilt law (ATT_MODE): a copy
of the file per law (``<out>/laws/<name>-<law>.toml``) with ATT_MODE set and the ``[[expect]]``
tables that hold for that law (:func:`gcs_tools.expectations.with_law`).
"""
from __future__ import annotations

import argparse
import json
import multiprocessing.process
import os
import pickle
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import Callable, NamedTuple, Sequence, Union

from simlink import textfile
from simlink.process import Terminate, logger, restore_handlers, stop_on_sigterm, stopping
from fc_firmware.parameters.config import ConfigError
from sitl_plant import scenario as scenario_mod

from gcs_tools import expectations as ex
from gcs_tools import forkserver
from gcs_tools import report
from gcs_tools.run import describe_exit, validate

DEFAULT_TIMEOUT_S = 600.0     # wall clock per scenario
DEFAULT_OUT = "logs/check"
STOP_GRACE_S = 5.0            # after SIGTERM, before SIGKILL

say = logger("quadsitl check")


class FlightFailed(RuntimeError):
    """A flight that did not complete; the message says why (exit code, signal, timeout)."""


#: how a scenario is flown: (scenario file, log path, wall-clock timeout [s]); returns when the
#: flight completed, raises :class:`FlightFailed` otherwise
Flyer = Callable[[Path, Path, float], None]
#: how a scenario is flown and judged: (item, wall-clock timeout [s]) -> its report; raises
#: :class:`FlightFailed` for a flight that did not complete
Judge = Callable[["Item", float], report.ScenarioReport]


def judged(fly: Flyer) -> Judge:
    """A judge that flies with ``fly`` and reads the log here (the two-process path)."""
    def judge(item: Item, timeout_s: float) -> report.ScenarioReport:
        fly(item.path, item.log, timeout_s)
        return report.assess(item.scenario, item.expectations, item.log)
    return judge


Child = Union[subprocess.Popen, "ForkedFlight"]


class Children:
    """The child processes running now, so that an interrupted check stops them all."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._procs: set[Child] = set()
        self._closed = False

    def open(self) -> None:
        with self._lock:
            self._closed = False

    def add(self, p: Child) -> bool:
        """Track ``p``; False once :meth:`stop_all` has run (the caller stops ``p`` at once)."""
        with self._lock:
            if not self._closed:
                self._procs.add(p)
            return not self._closed

    def discard(self, p: Child) -> None:
        with self._lock:
            self._procs.discard(p)

    def stop_all(self) -> None:
        with self._lock:
            self._closed = True
            procs = list(self._procs)
        stop_groups(procs)


CHILDREN = Children()


def _signal_group(p: Child, sig: int) -> None:
    if isinstance(p, ForkedFlight):
        p.send_signal(sig)
        return
    try:
        os.killpg(p.pid, sig)
    except ProcessLookupError:       # the group is empty: nothing left to stop
        pass


def stop_groups(procs: Sequence[Child]) -> None:
    """Stop children and everything they started (each its own process group): SIGTERM to all,
    up to STOP_GRACE_S for them to finish, then SIGKILL to whatever of their groups is left."""
    for p in procs:
        _signal_group(p, signal.SIGTERM)
    deadline = time.monotonic() + STOP_GRACE_S
    for p in procs:
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    for p in procs:
        _signal_group(p, signal.SIGKILL)
        p.wait()


def last_error(stderr: str) -> str:
    """The child's own explanation: its last line mentioning an error, else its last line."""
    lines = [line.strip() for line in stderr.splitlines() if line.strip()]
    for line in reversed(lines):
        if "error" in line.lower():
            return line
    return lines[-1] if lines else "no output"


def run_child(argv: Sequence[str], timeout_s: float) -> None:
    """Run one flight's child process (in its own process group) to its end; raise
    :class:`FlightFailed` if it exits non-zero, is killed or outlives ``timeout_s``."""
    p = subprocess.Popen(list(argv), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         text=True, start_new_session=True)
    try:
        if not CHILDREN.add(p):
            raise FlightFailed("interrupted")
        try:
            _, err = p.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            stop_groups([p])
            p.communicate()
            raise FlightFailed(f"timed out after {timeout_s:g} s (wall clock); stopped") from None
    finally:
        CHILDREN.discard(p)
        if p.poll() is None:
            stop_groups([p])
    if p.returncode != 0:
        raise FlightFailed(f"{describe_exit('the flight', p.returncode)}: {last_error(err)}")


def fly_processes(path: Path, log: Path, timeout_s: float) -> None:
    """Plant and firmware as two processes over MAVLink: ``quadsitl run SCENARIO --no-expect`` (each
    process polls for its peer only while that pays, however many flights share the cores)."""
    run_child([sys.executable, "-m", "gcs_tools.cli", "run", str(path), "--log", str(log), "--no-expect",
               "--progress-s", "1e9"], timeout_s)


class ForkedFlight:
    """An in-process flight's child, forked from :mod:`gcs_tools.forkserver`. Looks like a
    :class:`subprocess.Popen` to :func:`stop_groups`; it starts nothing of its own, so signalling
    it is signalling its group."""

    def __init__(self, proc: multiprocessing.process.BaseProcess) -> None:
        self.proc = proc
        assert proc.pid is not None, "started first"
        self.pid: int = proc.pid

    def poll(self) -> int | None:
        return self.proc.exitcode

    @property
    def returncode(self) -> int | None:
        return self.proc.exitcode

    def wait(self, timeout: float | None = None) -> int:
        self.proc.join(timeout)
        if self.proc.exitcode is None:
            raise subprocess.TimeoutExpired("in-process flight", timeout or 0.0)
        return self.proc.exitcode

    def send_signal(self, sig: int) -> None:
        try:
            os.kill(self.pid, sig)
        except ProcessLookupError:
            pass


def _inprocess_child(item: Item, err_path: str, report_path: str) -> None:
    """One in-process flight, in its forked child, judged there too on the log's contents kept in
    memory (the .tlog is written all the same; parsing it back would take as long as the flight).
    stdout discarded, stderr to ``err_path``, the report pickled to ``report_path``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # the parent stops its children itself
    err = os.open(err_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(err, 2)
    os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
    from gcs_tools import engine

    try:
        _, data = engine.fly_and_keep(item.path, str(item.log))
    except engine.FlightFailed as exc:
        sys.stderr.write(f"error: {exc}\n")
        sys.stderr.flush()
        os._exit(1)
    rep = report.judge_data(item.scenario, item.expectations, data, str(item.log))
    tmp = report_path + ".part"
    with open(tmp, "wb") as f:
        pickle.dump(rep, f)
    os.replace(tmp, report_path)


def judge_inprocess(item: Item, timeout_s: float) -> report.ScenarioReport:
    """The in-process engine (``gcs_tools.engine``, the same log byte for byte), flown and judged in a
    child process (forked from :mod:`gcs_tools.forkserver`), so that flights run in parallel and a hanging one
    can be stopped."""
    err_path = Path(str(item.log) + ".stderr")
    report_path = Path(str(item.log) + ".report")
    report_path.unlink(missing_ok=True)
    proc = forkserver.context().Process(target=_inprocess_child, args=(item, str(err_path), str(report_path)), daemon=True)
    proc.start()
    p = ForkedFlight(proc)
    try:
        if not CHILDREN.add(p):
            raise FlightFailed("interrupted")
        try:
            p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            stop_groups([p])
            raise FlightFailed(f"timed out after {timeout_s:g} s (wall clock); stopped") from None
    finally:
        CHILDREN.discard(p)
        if p.poll() is None:
            stop_groups([p])
    err = err_path.read_text(errors="replace") if err_path.exists() else ""
    err_path.unlink(missing_ok=True)
    if p.returncode != 0:
        raise FlightFailed(f"{describe_exit('the flight', p.returncode or 0)}: {last_error(err)}")
    if not report_path.exists():
        raise FlightFailed(f"the flight's child exited without its report: {last_error(err)}")
    with open(report_path, "rb") as f:
        rep: report.ScenarioReport = pickle.load(f)
    report_path.unlink()
    return rep


#: how check flies a scenario (made for ``--jobs`` flights at once): --processes selects
#: "processes", the default is DEFAULT_ENGINE
ENGINES: dict[str, Callable[[int], Judge]] = {
    "processes": lambda jobs: judged(fly_processes),
    "inprocess": lambda jobs: judge_inprocess,
}
DEFAULT_ENGINE = "inprocess"


class Item(NamedTuple):
    """One scenario to check: its file, its checked contents and expectations, where its log goes."""

    path: Path
    scenario: scenario_mod.Scenario
    expectations: tuple[ex.Expectation, ...]
    log: Path


class BadInput(ValueError):
    pass


def collect(paths: Sequence[str]) -> list[Path]:
    """Scenario files: each path a file, a folder (its ``*.toml``, sorted) or a shipped name; none:
    the shipped scenarios that carry ``[[expect]]`` tables."""
    if not paths:
        files = sorted(scenario_mod.shipped_dir().glob("*.toml"))
        return [f for f in files if scenario_mod.load(f).expect]
    out: list[Path] = []
    for p in paths:
        if Path(p).is_dir():
            found = sorted(Path(p).glob("*.toml"))
            if not found:
                raise BadInput(f"{p}: no *.toml scenario files in this folder")
            out += found
        else:
            out.append(scenario_mod.resolve(p))
    unique: dict[Path, Path] = {}
    for f in out:
        unique.setdefault(f.resolve(), f)
    return list(unique.values())


def parse_laws(text: str) -> tuple[int, ...]:
    """``"all"``, or tilt laws by number or name, comma-separated (``"0,3,INDI"``)."""
    from fc_firmware.control.tilt_axis import MODE_NAMES
    by_name = {v.lower(): k for k, v in MODE_NAMES.items()} | {str(k): k for k in MODE_NAMES}
    if text.strip().lower() == "all":
        return tuple(MODE_NAMES)
    laws = []
    for part in text.split(","):
        law = by_name.get(part.strip().lower())
        if law is None:
            names = ", ".join(f"{k} {v}" for k, v in MODE_NAMES.items())
            raise argparse.ArgumentTypeError(f"{part.strip()!r}: not a tilt law (all, or of: {names})")
        if law not in laws:
            laws.append(law)
    return tuple(laws)


def with_laws(files: Sequence[Path], laws: Sequence[int], folder: Path) -> list[Path]:
    """Each scenario file once per tilt law, written to ``folder`` (:func:`gcs_tools.expectations.with_law`)."""
    from gcs_tools.campaign import dumps
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for f in files:
        data = textfile.read_toml(str(f), "scenario file", scenario_mod.ScenarioError)
        for law in laws:
            derived = ex.with_law(data, law)
            path = folder / f"{derived['scenario']['name']}.toml"
            path.write_text(dumps(derived))
            out.append(path)
    return out


def prepare(files: Sequence[Path], out_dir: Path) -> list[Item]:
    """Validate every scenario (both sides and the expectations); raise :class:`BadInput` listing
    every bad one. Logs: ``out_dir/<name>.tlog`` (``-2``, ``-3`` for repeated names)."""
    items: list[Item] = []
    problems: list[str] = []
    names: dict[str, int] = {}
    for f in files:
        try:
            sc = validate(f)
            expect = ex.for_scenario(sc)
        except (scenario_mod.ScenarioError, ConfigError) as exc:
            problems.append(str(exc))
            continue
        n = names[sc.name] = names.get(sc.name, 0) + 1
        items.append(Item(f, sc, expect, out_dir / f"{sc.name}{'' if n == 1 else f'-{n}'}.tlog"))
    if problems:
        raise BadInput("\n".join(problems))
    return items


def check_one(item: Item, judge: Judge, timeout_s: float) -> report.ScenarioReport:
    """Fly one scenario and judge its log; never raises for a failed flight (it is in the report)."""
    t0 = time.monotonic()
    item.log.unlink(missing_ok=True)               # a stale log must not stand in for a missing one
    try:
        rep = judge(item, timeout_s)
    except FlightFailed as exc:
        return report.not_evaluated(item.scenario, item.expectations, str(item.log), str(exc),
                                    time.monotonic() - t0)
    return rep._replace(time_s=time.monotonic() - t0)


def check(items: Sequence[Item], judge: Judge, jobs: int, timeout_s: float,
          progress: Callable[[str], None] = say) -> list[report.ScenarioReport]:
    """Check ``items``, ``jobs`` at a time (the longest flights first); a progress line as each
    finishes; the reports in input order."""
    reports: list[report.ScenarioReport | None] = [None] * len(items)
    CHILDREN.open()
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        longest_first = sorted(range(len(items)), key=lambda i: -items[i].scenario.duration_s)
        futures = {pool.submit(check_one, items[i], judge, timeout_s): i for i in longest_first}
        try:
            for done, fut in enumerate(as_completed(futures), 1):
                rep = reports[futures[fut]] = fut.result()
                status = ("ERROR: " + rep.error if rep.error else
                          f"{'pass' if rep.passed else 'FAIL'} {len(rep.results) - rep.failures}/{len(rep.results)}")
                progress(f"[{done}/{len(items)}] {rep.name}: {status} ({rep.time_s:.1f} s)")
        except BaseException:
            for f in futures:
                f.cancel()
            CHILDREN.stop_all()
            raise
    return [r for r in reports if r is not None]


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("paths", nargs="*", metavar="PATH",
                    help="scenario files, folders (their *.toml) or shipped names "
                         "(default: the shipped scenarios with [[expect]] tables)")
    ap.add_argument("--jobs", "-j", type=int, default=os.cpu_count() or 1,
                    help="scenarios flown at once (default: the number of cores)")
    ap.add_argument("--junit", metavar="FILE", help="write a JUnit XML report here")
    ap.add_argument("--json", metavar="FILE", help="write a JSON report here")
    ap.add_argument("--processes", action="store_true",
                    help="fly each scenario as two processes over MAVLink, as quadsitl run does "
                         "(default: the in-process engine, the same log byte for byte)")
    ap.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                    help=f"folder for the flights' logs (default: {DEFAULT_OUT})")
    ap.add_argument("--laws", type=parse_laws, metavar="LAWS",
                    help="fly each scenario with each of these tilt laws (ATT_MODE numbers or names, "
                         "comma-separated, or all)")
    ap.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, metavar="S",
                    help=f"wall-clock limit per scenario; beyond it the flight fails (default: {DEFAULT_TIMEOUT_S:g})")


def main(args: argparse.Namespace) -> int:
    if args.jobs < 1 or not args.timeout > 0:
        say("error: --jobs must be >= 1 and --timeout > 0")
        return 2
    out_dir = Path(args.out)
    if not args.processes:
        forkserver.start()     # started already by gcs_tools.cli; its imports overlap the validation below
    try:
        files = collect(args.paths)
        if getattr(args, "laws", None):
            files = with_laws(files, args.laws, out_dir / "laws")
        items = prepare(files, out_dir)
        if not items:
            raise BadInput("no scenarios to check")
        out_dir.mkdir(parents=True, exist_ok=True)
    except (BadInput, scenario_mod.ScenarioError, OSError) as exc:
        say(f"error: {exc}")
        return 2
    judge = ENGINES["processes" if args.processes else DEFAULT_ENGINE](args.jobs)
    say(f"{len(items)} scenario(s), {sum(len(i.expectations) for i in items)} expectation(s), "
        f"{args.jobs} at a time, logs in {out_dir}")
    old = stop_on_sigterm()
    t0 = time.monotonic()
    try:
        reports = check(items, judge, args.jobs, args.timeout)
    except (Terminate, KeyboardInterrupt):
        say("interrupted: flights stopped")
        return 130
    finally:
        stopping()
        restore_handlers(old)
    wall_s = time.monotonic() - t0
    report.print_report(reports, sys.stdout, wall_s)
    if args.junit:
        report.junit(reports, wall_s).write(args.junit, encoding="utf-8", xml_declaration=True)
    if args.json:
        Path(args.json).write_text(json.dumps(report.to_json(reports, wall_s), indent=2) + "\n")
    return 0 if all(r.passed for r in reports) else 1
