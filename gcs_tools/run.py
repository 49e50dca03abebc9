"""``quadsitl run``: start the plant and the firmware as separate processes, fly a scenario, stop both."""
from __future__ import annotations

import argparse
import difflib
import itertools
import json
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import IO, Callable, Iterable, NamedTuple, Sequence, TextIO

from simlink.process import Terminate, logger, restore_handlers, stop_on_sigterm, stopping
from fc_firmware.parameters.config import ConfigError, check_allocation, load_firmware_table
from fc_firmware.navigator.mission import plan as mission_plan
from fc_firmware.parameters.param_table import make_param_table
from fc_firmware.parameters.params import ParamError, ParamTable
from sitl_plant import scenario as scenario_mod

from gcs_tools import expectations
from gcs_tools import report as report_mod
from gcs_tools.logread import FlightData
from gcs_tools.pacer import RESYNC_NS, PacerCounts
from gcs_tools.ports import add_port_arguments, port_argv
from simlink import sched
from simlink.spin import parse_spin_us, spin_text

DEFAULT_SCENARIO = "default"
START_TIMEOUT_S = 90.0        # last resort: the firmware gives up connecting after 30 s, the plant after 60 s
POLL_S = 0.02                 # how often a waiting launcher looks at its children
#: a real-time run in which any vehicle's plant had no command in time for more than this fraction of its
#: samples did not keep real time (per vehicle; bench/fleet.py holds a fleet's total to the same 1 %)
LATE_FRACTION_KEPT = 0.01


def resolve_scenario(name: str) -> Path:
    """A path, or the name of a shipped scenario (``fig4`` -> sitl_plant/scenarios/fig4.toml)."""
    return scenario_mod.resolve(name)


def validate(path: Path, params: Iterable[str] = ()) -> scenario_mod.Scenario:
    """Check both sides of a scenario and the ``--param NAME=VALUE`` overrides before anything starts.

    Raises :class:`ScenarioError` or :class:`ConfigError` naming the file or the flag, the
    parameter and the allowed range: exactly what the firmware would refuse at its start; and
    :class:`~gcs_tools.expectations.ExpectationError` (a ScenarioError) for its ``[[expect]]`` tables.
    """
    sc = scenario_mod.load(path)
    table = make_param_table()
    load_firmware_table(table, str(path))
    check_params(table, params)
    check_allocation(table, "--param:")
    mission_plan.load_file(str(path), table)      # [mission] (or its .plan file): every item as an upload checks it
    expectations.for_scenario(sc)
    return sc


def check_params(table: ParamTable, items: Iterable[str]) -> None:
    """Apply ``--param NAME=VALUE`` items to ``table`` as the firmware does (after the scenario's
    ``[firmware.params]``, names upper-cased), checking each name, type and range."""
    names = [p.name for p in table]
    for item in items:
        where = f"--param {item!r}"
        name, sep, text = item.partition("=")
        name = name.strip().upper()
        if not sep or not name:
            raise ConfigError(f"{where}: expected NAME=VALUE")
        if name not in table:
            near = difflib.get_close_matches(name, names, n=3)
            raise ConfigError(f"{where}: unknown parameter {name!r}"
                              + (f" (did you mean {', '.join(near)}?)" if near else "")
                              + "; the parameters are listed in docs/mavlink.md")
        spec = table.spec(name)
        allowed = (f"{name} takes {'an integer' if spec.integer else 'a number'} in "
                   f"[{spec.minimum:g}, {spec.maximum:g}] {spec.unit}").rstrip()
        try:
            value = float(text)
        except ValueError:
            raise ConfigError(f"{where}: {text.strip()!r} is not a number; {allowed}") from None
        try:
            table.set(name, value)
        except ParamError as exc:
            raise ConfigError(f"{where}: {exc}" + ("" if "allowed range" in str(exc) else f"; {allowed}")) from None


class ChildFailed(RuntimeError):
    pass


#: what the processes' exit codes mean (sitl_plant.main.run, fc_firmware.main.run)
EXIT_REASONS = {
    "plant": {2: "bad scenario", 3: "no firmware connected", 4: "firmware link lost", 5: "lockstep stalled",
              6: "its stdin closed at the start gate", 130: "interrupted"},
    "firmware": {2: "bad configuration", 3: "cannot open its GCS links or reach the plant", 130: "interrupted"},
}


def describe_exit(name: str, rc: int) -> str:
    """``firmware exited with code 3 (cannot open ...)``, ``plant exited with code -9 (killed by SIGKILL)``."""
    if rc < 0:
        try:
            return f"{name} exited with code {rc} (killed by {signal.Signals(-rc).name})"
        except ValueError:
            return f"{name} exited with code {rc} (killed by signal {-rc})"
    reason = EXIT_REASONS.get(name.split()[-1], {}).get(rc)      # "plant", "vehicle 2's plant"
    return f"{name} exited with code {rc}" + (f" ({reason}; its message is above)" if reason else "")


class ChildLines:
    """A child's stdout lines, read by a thread, so that waiting for one can watch the children too."""

    def __init__(self, stream: IO[str] | None) -> None:
        assert stream is not None, "the child was started without stdout=PIPE"
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._lock = threading.Lock()
        self._queueing = True
        self._out: TextIO | None = None
        threading.Thread(target=self._read, args=(stream,), daemon=True).start()

    def _read(self, stream: TextIO) -> None:
        for line in stream:
            with self._lock:
                if self._queueing:
                    self._queue.put(line)
                elif self._out is not None:
                    self._out.write(line)
                    self._out.flush()        # a line as it comes, also through a pipe (a CI log, tee)
        self._queue.put(None)                     # end of file: the child is exiting

    def get(self, timeout_s: float) -> str | None:
        """The next line (None at end of file); raises :class:`queue.Empty` after ``timeout_s``."""
        return self._queue.get(timeout=timeout_s)

    def release(self, out: TextIO | None) -> None:
        """From now on the lines go to ``out`` (None: dropped) instead of being queued."""
        with self._lock:
            self._queueing, self._out = False, out
            while True:
                try:
                    line = self._queue.get_nowait()
                except queue.Empty:
                    break
                if line is not None and out is not None:
                    out.write(line)
            if out is not None:
                out.flush()


def wait_for_line(lines: ChildLines, prefix: str, children: list[tuple[str, subprocess.Popen]],
                  timeout_s: float = START_TIMEOUT_S, what: str = "") -> str:
    """The first line starting with ``prefix``, while watching ``children``: one that exits first
    raises :class:`ChildFailed` at once with its exit code (no waiting for the plant's timeouts)."""
    what = what or f"the {prefix} line"
    deadline = time.monotonic() + timeout_s
    eof = False
    while True:
        if eof:
            time.sleep(POLL_S)
        else:
            try:
                line = lines.get(POLL_S)
            except queue.Empty:
                pass
            else:
                if line is None:
                    eof = True
                elif line.startswith(prefix):
                    return line
        for name, p in children:
            rc = p.poll()
            if rc is not None:
                raise ChildFailed(f"{describe_exit(name, rc)} while waiting for {what}")
        if time.monotonic() >= deadline:
            raise ChildFailed(f"no {what} within {timeout_s:g} s")


say = logger("quadsitl")          # one write per line (children share this stderr)


class VehicleArgv(NamedTuple):
    """What a vehicle of a run is started with."""
    label: str                               # "" for a lone vehicle, else e.g. "vehicle 3's " (in messages)
    plant: list[str]                         # the plant's arguments
    firmware: Callable[[str], list[str]]     # the firmware's arguments, from the plant's address


class Booted(NamedTuple):
    plant: subprocess.Popen
    fc: subprocess.Popen
    address: str                             # the plant's host:port
    boot_s: float                            # start of the boot -> the firmware connected


Spawn = Callable[..., subprocess.Popen]      # (name, module, argv, **Popen keywords) -> the child


def boot(vehicles: Sequence[VehicleArgv], spawn: Spawn, out: TextIO | None) -> list[Booted]:
    """Start every vehicle and return once all fly; the plants' stdout lines go to ``out`` from then on.

    Every plant is started, all listening, then every firmware, all connected (a child that exits
    first is reported at once, naming what was awaited). One vehicle starts flying at its connection;
    several are held at their plants' start gates until all are connected, then all get GO at once:
    no vehicle's boot (imports, controller build: about 1.5 s of CPU each) runs beside another's
    real-time flight. Prints "N vehicles built in X s; flying" for a fleet.
    """
    gate = len(vehicles) > 1
    t0 = time.monotonic()
    deadline = t0 + START_TIMEOUT_S
    # a fleet's plants are held, and once released spread over the sample period (vehicle k at k/N of it):
    # due all at one instant, every plant and every firmware would compete for the cores at once
    held = [["--start-gate", "--start-phase", f"{k / len(vehicles):.4f}"] if gate else [] for k in range(len(vehicles))]
    plants = [spawn("plant", "sitl_plant.main", v.plant + h, stdout=subprocess.PIPE,
                    stdin=subprocess.PIPE if gate else None, text=True) for v, h in zip(vehicles, held)]
    watched = [(f"{v.label}plant", p) for v, p in zip(vehicles, plants)]
    lines = [ChildLines(p.stdout) for p in plants]
    # no boot race: each firmware starts once its plant listens
    addresses = [wait_for_line(ln, "LISTENING", watched, deadline - time.monotonic(),
                               f"{v.label or 'the '}plant to listen").split()[1] for v, ln in zip(vehicles, lines)]
    fcs = [spawn("fc", "fc_firmware.main", v.firmware(a)) for v, a in zip(vehicles, addresses)]
    watched += [(f"{v.label}firmware", p) for v, p in zip(vehicles, fcs)]
    booted = []
    for v, a, ln, plant, fc in zip(vehicles, addresses, lines, plants, fcs):
        wait_for_line(ln, "CONNECTED", watched, deadline - time.monotonic(), f"{v.label or 'the '}firmware to connect")
        ln.release(out)
        booted.append(Booted(plant, fc, a, time.monotonic() - t0))
    if gate:
        for plant in plants:
            assert plant.stdin is not None
            try:
                plant.stdin.write("GO\n")
                plant.stdin.close()
            except OSError:         # it died since its firmware connected: the supervision reports it
                pass
        say(f"{len(vehicles)} vehicles built in {time.monotonic() - t0:.1f} s; flying")
    return booted


class Run:
    """Two child processes and their supervision."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.children: list[tuple[str, subprocess.Popen]] = []
        self.logs: list[str] = []
        # real time: each plant's stats (its pacing), in a directory of the run's own unless --plant-stats names them
        self._stats_dir = (tempfile.TemporaryDirectory(prefix="quadsitl-pacing-")
                           if args.realtime and not args.plant_stats else None)

    def _spawn(self, name: str, module: str, argv: list[str], **kw) -> subprocess.Popen:
        cmd = [sys.executable, "-u", "-m", module, *argv]
        p = subprocess.Popen(cmd, **kw)
        self.children.append((name, p))
        return p

    def stop_all(self, sig: int = signal.SIGTERM, report: bool = False) -> None:
        """Stop every child still running and reap them all; ``report``: log their exit codes.

        A child that is already stopping (the whole process group got the signal) ignores the
        extra one (simlink.process): it finishes its cleanup and its summary undisturbed.
        """
        for _, p in self.children:
            if p.poll() is None:
                p.send_signal(sig)
        for _, p in self.children:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if report and self.children:      # vehicle k: its plant, the k-th started, and its firmware, the k-th
            plants = [f"plant exit {p.returncode}" for name, p in self.children if name == "plant"]
            fcs = [f"firmware exit {p.returncode}" for name, p in self.children if name == "fc"]
            pairs = [", ".join(c for c in codes if c) for codes in itertools.zip_longest(plants, fcs)]
            say("stopped: " + (pairs[0] if len(pairs) == 1 else
                               "; ".join(f"vehicle {1 + self.args.instance + k}: {t}" for k, t in enumerate(pairs))))

    def vehicle(self, path: Path, sc: scenario_mod.Scenario, k: int = 0) -> VehicleArgv:
        """Vehicle k of the run: a plant and a firmware (instance = --instance + k)."""
        a = self.args
        instance = a.instance + k
        named = ["--name-vehicle"] if a.instances > 1 else []     # a fleet's lines say whose they are
        plant_argv = [str(path), "--port", str(a.plant_port + k if a.plant_port else 0), "--instance", str(instance),
                      *named]
        if a.duration is not None:
            plant_argv += ["--duration", str(a.duration)]
        if a.realtime:
            plant_argv.append("--realtime")
        spin = spin_text(a.spin_us)
        plant_argv += ["--spin-us", spin]
        fifo = sched.fifo_wanted(a.sched, a.realtime, a.instances)
        if fifo:
            plant_argv.append("--sched-fifo")
        stats = self.plant_stats_path(k)
        if stats:
            plant_argv += ["--stats", stats]
        log = self.log_path(sc, k)

        def firmware(address: str) -> list[str]:
            Path(log).parent.mkdir(parents=True, exist_ok=True)
            fc_argv = ["--plant", address, "--scenario", str(path), "--log", log, "--once",
                       "--instance", str(instance), "--progress-s", str(a.progress_s), "--spin-us", spin, *named]
            if a.realtime:
                fc_argv.append("--realtime")
            if fifo:
                fc_argv.append("--sched-fifo")
            if not a.gcs:
                fc_argv.append("--no-gcs")
            fc_argv += port_argv(a, k)
            for item in a.param:
                fc_argv += ["--param", item]
            if a.fc_stats:
                fc_argv += ["--stats", _nth(a.fc_stats, k, a.instances)]
            return fc_argv
        return VehicleArgv("" if a.instances == 1 else f"vehicle {1 + instance}'s ", plant_argv, firmware)

    def plant_stats_path(self, k: int) -> str | None:
        """Where vehicle k's plant writes its stats: --plant-stats, or in real time the run's own directory."""
        if self.args.plant_stats:
            return _nth(self.args.plant_stats, k, self.args.instances)
        if self._stats_dir is not None:
            return os.path.join(self._stats_dir.name, f"plant-{k + 1}.json")
        return None

    def pacing(self) -> list[PlantPacing] | None:
        """After a real-time flight: each plant's pacing from its stats (None in lockstep, or when a
        plant wrote none)."""
        if not self.args.realtime:
            return None
        pacing = []
        for k in range(self.args.instances):
            path = self.plant_stats_path(k)
            if path is None:
                return None
            try:
                stats = json.loads(Path(path).read_text())
                pacing.append(PlantPacing(int(stats["samples"]), int(stats["missed_commands"])))
            except (OSError, ValueError, KeyError, TypeError):      # a plant that died wrote none
                return None
        return pacing

    def close(self) -> None:
        if self._stats_dir is not None:
            self._stats_dir.cleanup()

    def log_path(self, sc: scenario_mod.Scenario, k: int) -> str:
        """Vehicle k's onboard log."""
        return _nth(self.args.log or str(Path("logs") / f"{sc.name}.tlog"), k, self.args.instances)

    def start(self, path: Path, sc: scenario_mod.Scenario) -> list[tuple[subprocess.Popen, subprocess.Popen]]:
        """Every vehicle of the run, flying (:func:`boot`)."""
        self.logs = [self.log_path(sc, k) for k in range(self.args.instances)]
        booted = boot([self.vehicle(path, sc, k) for k in range(self.args.instances)], self._spawn, sys.stdout)
        for k, (b, log) in enumerate(zip(booted, self.logs)):
            say(f"vehicle {1 + self.args.instance + k}: plant on {b.address}, firmware log {log}; "
                + (f"first sample {b.boot_s:.2f} s after start" if len(booted) == 1 else
                   f"connected {b.boot_s:.2f} s after start"))
        return [(b.plant, b.fc) for b in booted]

    @staticmethod
    def outcome(plant: subprocess.Popen, fc: subprocess.Popen) -> str | None:
        """None while flying, "" when finished cleanly, else what went wrong."""
        rc_plant, rc_fc = plant.poll(), fc.poll()
        if rc_plant is not None and rc_plant != 0:
            return describe_exit("plant", rc_plant)
        if rc_fc is not None and rc_fc != 0:
            return describe_exit("firmware", rc_fc)
        if rc_plant == 0:
            try:
                rc_fc = fc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                return "firmware did not stop after the plant finished"
            return "" if rc_fc == 0 else describe_exit("firmware", rc_fc)
        if rc_fc == 0:   # the plant may have finished in the same instant
            try:
                rc_plant = plant.wait(timeout=2)
            except subprocess.TimeoutExpired:
                return "firmware stopped before the plant finished"
            return "" if rc_plant == 0 else describe_exit("plant", rc_plant)
        return None

    def supervise(self, pairs: list[tuple[subprocess.Popen, subprocess.Popen]]) -> int:
        """Wait for every vehicle; one that fails is reported and the others keep flying."""
        pending = dict(enumerate(pairs))
        failed = 0
        while pending:
            for k, (plant, fc) in list(pending.items()):
                result = self.outcome(plant, fc)
                if result is None:
                    continue
                del pending[k]
                if result:
                    failed += 1
                    say(f"error: vehicle {1 + self.args.instance + k}: {result}"
                        + ("; the others keep flying" if pending else ""))
                    for p in (plant, fc):
                        if p.poll() is None:
                            p.terminate()
            time.sleep(0.02)
        if failed:
            raise ChildFailed(f"{failed} of {len(pairs)} vehicle(s) failed")
        return 0


def _nth(path: str, k: int, n: int) -> str:
    """``path`` for vehicle k of n: unchanged for a single vehicle, else with -<k+1> before the suffix."""
    if n == 1:
        return path
    p = Path(path)
    return str(p.with_name(f"{p.stem}-{k + 1}{p.suffix}"))


class PlantPacing(NamedTuple):
    """What one vehicle's plant reports of a real-time flight (its stats file)."""
    samples: int
    late_commands: int          # samples whose command did not reach the plant within their period (late or never)


def real_time_note(pacing: Sequence[PlantPacing], first_vehicle: int, cores: int) -> str | None:
    """None if the real-time run kept real time (late commands at most :data:`LATE_FRACTION_KEPT` of
    the samples, every vehicle), else the note ``run`` prints before its verdict: the flight the
    expectations judge is not the one the machine was asked to fly."""
    samples = sum(v.samples for v in pacing)
    late = sum(v.late_commands for v in pacing)
    if samples <= 0 or all(v.late_commands <= LATE_FRACTION_KEPT * v.samples for v in pacing):
        return None
    k, worst = max(enumerate(pacing), key=lambda kv: kv[1].late_commands / max(kv[1].samples, 1))
    who = (f"; worst vehicle {first_vehicle + k}: {100 * worst.late_commands / max(worst.samples, 1):.1f} %"
           if len(pacing) > 1 else "")
    plural = "s" if len(pacing) > 1 else ""
    return (f"real time not kept: the plant{plural} had no command in time for {late} of {samples} samples "
            f"({100 * late / samples:.1f} %{who}) and held the previous one. The machine did not give "
            f"{len(pacing)} vehicle{plural} the CPU time real time needs ({cores} cores here): failed expectations "
            f"may be the machine's, not the controller's. Fly fewer vehicles, fly in lockstep, or see "
            f"docs/benchmarks.md (fleets in real time).")


def judged(sc: scenario_mod.Scenario, duration_s: float | None) -> tuple[expectations.Expectation, ...]:
    """The expectations ``run`` judges the flight by: the scenario's, unless ``--duration`` shortens the
    flight (then none, with a note: they were written for the whole flight)."""
    if duration_s is not None and duration_s < sc.duration_s:
        if sc.expect:
            say(f"note: the scenario's expectations are not evaluated: --duration {duration_s:g} s shortens the "
                f"flight of {sc.duration_s:g} s they are written for")
        return ()
    try:
        return expectations.for_scenario(sc, duration_s)
    except expectations.ExpectationError as exc:      # validate() passed them for the scenario's duration
        say(f"note: the scenario's expectations are not evaluated: --duration {duration_s:g} s shortens the "
            f"flight ({exc})")
        return ()


def judge(sc: scenario_mod.Scenario, expect: Sequence[expectations.Expectation], logs: Sequence[str],
          duration_s: float | None, data: FlightData | None = None) -> int:
    """The scenario's [[expect]] tables evaluated on each log (or on ``data``, the contents of the one
    log kept in memory as it was written), printed as a table: 0 all passed, else 1."""
    if not expect:
        return 0
    if data is not None:
        reports = [report_mod.judge_data(sc, expect, data, logs[0], duration_s=duration_s)]
    else:
        reports = [report_mod.assess(sc, expect, log, duration_s=duration_s) for log in logs]
    report_mod.print_report(reports, sys.stdout)
    return 0 if all(r.passed for r in reports) else 1


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO,
                    help=f"scenario file or shipped name (default: {DEFAULT_SCENARIO}; shipped: "
                         f"{', '.join(scenario_mod.shipped())})")
    ap.add_argument("--duration", type=float, help="simulated seconds (default: the scenario's)")
    ap.add_argument("--realtime", action="store_true", help="real time instead of lockstep")
    ap.add_argument("--inprocess", action="store_true",
                    help="plant and firmware in this one process, no sockets (same log, byte for byte); "
                         "with --realtime every vehicle of --instances in it, with its GCS links if --gcs")
    ap.add_argument("--log", help="firmware log path (default: logs/<scenario name>.tlog)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="firmware parameter override")
    ap.add_argument("--instance", type=int, default=0, help="instance number of the first vehicle (system id 1+i)")
    ap.add_argument("--instances", type=int, default=1,
                    help="fly N independent vehicles, each in its own lockstep (logs get -1..-N)")
    ap.add_argument("--plant-port", type=int, default=0, help="plant TCP port of the first vehicle (default 0: free ports)")
    ap.add_argument("--progress-s", type=float, default=1.0, help="firmware status line every this many simulated s")
    ap.add_argument("--gcs", action="store_true",
                    help="open the firmware's GCS links (UDP 18570+i -> 14550+i, 14580+i -> 14540+i)")
    add_port_arguments(ap)
    ap.add_argument("--spin-us", type=parse_spin_us, default=None, metavar="auto|US",
                    help="lockstep: how long each process polls for its peer before blocking: auto (default) "
                         "only while polling pays, US a fixed budget, 0 block at once")
    sched.add_argument(ap)
    ap.add_argument("--fc-stats", help="write the firmware's loop statistics (JSON) here")
    ap.add_argument("--plant-stats", help="write the plant's run statistics (JSON) here")
    ap.add_argument("--no-expect", action="store_true",
                    help="do not judge the flight by the scenario's [[expect]] tables (by default a failed one exits 1)")


def main(args: argparse.Namespace) -> int:
    try:
        path = resolve_scenario(args.scenario)
        sc = validate(path, args.param)
    except (scenario_mod.ScenarioError, ConfigError) as exc:
        say(f"error: {exc}")
        return 2
    expect = () if args.no_expect else judged(sc, args.duration)
    if args.inprocess:
        rc, data = run_inprocess(args, path, sc, keep=bool(expect))
        return rc or judge(sc, expect, inprocess_logs(args, sc), args.duration, data)
    run = Run(args)
    old = stop_on_sigterm()    # the first SIGTERM / Ctrl-C stops the run; later ones cannot cut its cleanup short
    report = False
    try:
        pairs = run.start(path, sc)
        rc = run.supervise(pairs)
        say(f"done: {sc.name}, log{'s' if len(run.logs) > 1 else ''} {', '.join(run.logs)}")
        pacing = run.pacing()
        note = real_time_note(pacing, 1 + args.instance, os.cpu_count() or 1) if pacing else None
        if note:
            say(f"note: {note}")
        return rc or judge(sc, expect, run.logs, args.duration)
    except ChildFailed as exc:
        report = True
        say(f"error: {exc}; stopping")
        return 1
    except (Terminate, KeyboardInterrupt):
        report = True
        say("interrupted: stopping plant and firmware")
        return 130
    finally:
        stopping()
        run.stop_all(report=report)
        run.close()
        restore_handlers(old)


#: what the in-process engine cannot do (the two-process path can): option -> why
INPROCESS_UNAVAILABLE = {"plant_stats": "--plant-stats (there is no plant process)",
                         "plant_port": "--plant-port (there is no plant link)",
                         "spin_us": "--spin-us (no peer to poll for)"}


def run_inprocess(args: argparse.Namespace, path: Path, sc: scenario_mod.Scenario,
                  keep: bool = False) -> tuple[int, FlightData | None]:
    """``quadsitl run --inprocess``: one process, the same onboard log (gcs_tools.engine); with ``keep``
    the log's contents kept in memory as they are written too (the expectations are judged on them,
    not on the file read back)."""
    from gcs_tools import engine

    refused = [why for flag, why in INPROCESS_UNAVAILABLE.items() if getattr(args, flag) not in (None, False, 0)]
    if not args.realtime:         # what it does only in real time
        refused += [why for asked, why in (
            (args.gcs, "--gcs without --realtime (in-process lockstep is unpaced: the links would run as fast as "
                       "the flight; add --realtime, or fly without --inprocess)"),
            (args.instances != 1, "--instances without --realtime (one vehicle per in-process lockstep run; "
                                  "with --realtime the fleet flies in this process)")) if asked]
    if args.sched == "fifo":
        refused.append("--sched fifo (the engine flies in this command's own process)")
    if refused:
        say(f"error: --inprocess cannot take {'; '.join(refused)}")
        return 2, None
    if args.realtime:
        return run_inprocess_realtime(args, path, sc, keep)
    log = args.log or str(Path("logs") / f"{sc.name}.tlog")
    say(f"vehicle {1 + args.instance}: in-process engine (no GCS links), firmware log {log}")
    data = None
    try:
        if keep:
            summary, data = engine.fly_and_keep(path, log, None, args.param, args.duration, args.progress_s,
                                                args.instance, args.fc_stats)
        else:
            summary = engine.fly_inprocess(path, log, args.param, args.duration, args.progress_s, args.instance,
                                           args.fc_stats)
    except engine.FlightFailed as exc:
        say(f"error: {exc}")
        return 1, None
    except KeyboardInterrupt:
        say("interrupted")
        return 130, None
    say(f"done: {sc.name}, log {log}; {summary.sim_time_s:g} s simulated in {summary.wall_s:.2f} s "
        f"(real-time factor {summary.rtf:.0f}x)")
    return 0, data


def inprocess_logs(args: argparse.Namespace, sc: scenario_mod.Scenario) -> list[str]:
    """The onboard logs of an in-process flight's vehicles (as the two-process run names them)."""
    return [_nth(args.log or str(Path("logs") / f"{sc.name}.tlog"), k, args.instances) for k in range(args.instances)]


def run_inprocess_realtime(args: argparse.Namespace, path: Path, sc: scenario_mod.Scenario,
                           keep: bool = False) -> tuple[int, FlightData | None]:
    """``quadsitl run --inprocess --realtime``: the vehicles flown in process and paced to the wall
    clock (:mod:`gcs_tools.inprocess_fleet`), each with its GCS links if ``--gcs``. With ``keep`` and
    one vehicle, its log's contents kept in memory for the verdict."""
    from gcs_tools import engine, inprocess_fleet

    logs = inprocess_logs(args, sc)
    vehicles = [inprocess_fleet.FleetVehicle(path, log, args.instance + k, port_argv(args, k) if args.gcs else None,
                                             tuple(args.param), _nth(args.fc_stats, k, args.instances)
                                             if args.fc_stats else None, args.progress_s, args.duration,
                                             named=len(logs) > 1)
                for k, log in enumerate(logs)]
    why = inprocess_fleet.refusal(vehicles)
    if why:
        say(f"error: {why}")
        return 2, None
    old = stop_on_sigterm()
    try:
        flown = inprocess_fleet.fly(vehicles, keep=keep and len(vehicles) == 1)
    except engine.FlightFailed as exc:
        say(f"error: {exc}")
        return 1, None
    except (Terminate, KeyboardInterrupt):
        say("interrupted")
        return 130, None
    finally:
        stopping()
        restore_handlers(old)
    summary = flown.summary
    first = summary.flights[0]
    workers = f" ({flown.processes} processes)" if flown.processes > 1 else ""
    each = f" (the {flown.processes} processes' periods together)" if flown.processes > 1 else ""
    say(f"done: {sc.name}, log{'s' if len(logs) > 1 else ''} {', '.join(logs)}; {first.sim_time_s:g} s simulated "
        f"in {first.wall_s:.2f} s, {len(logs)} vehicle{'s' if len(logs) > 1 else ''}{workers} in real time: "
        f"{engine.pacing_text(summary.rounds, summary.vehicles, each)}")
    note = inprocess_real_time_note(summary.rounds, len(os.sched_getaffinity(0)))
    if note:
        say(f"note: {note}")
    return 0, flown.data


def inprocess_real_time_note(rounds: PacerCounts, cores: int) -> str | None:
    """None if an in-process real-time flight kept real time (late rounds at most
    :data:`LATE_FRACTION_KEPT` of them, and no stall skipped), else the note ``run`` prints. Its
    flights are unchanged (each vehicle's plant always has its firmware's answer): only the wall clock
    was not kept, which a ground station sees."""
    if rounds.rounds <= 0 or (rounds.late <= LATE_FRACTION_KEPT * rounds.rounds and not rounds.resyncs):
        return None
    stalls = (f"; {rounds.resyncs} stall{'s' if rounds.resyncs > 1 else ''} longer than "
              f"{RESYNC_NS / 1e9:g} s paused the vehicles' time ({rounds.skipped} periods)" if rounds.resyncs else "")
    return (f"real time not kept: {rounds.late} of {rounds.rounds} periods ended after the next was due "
            f"({100 * rounds.late / rounds.rounds:.1f} %){stalls}. The flights are unchanged (simulation time), "
            f"but a ground station saw them run slower than real time ({cores} cores here).")
