"""Judge a flight's log against its scenario's expectations, and report: table, JUnit XML, JSON.

:func:`assess` reads one firmware log (``gcs_tools.logread``, the reader of ``quadsitl plot``
and the tests), checks that it holds the whole flight and evaluates the expectations
(``gcs_tools.expectations``); ``quadsitl run`` and ``quadsitl check`` both use it. The
renderers (:func:`table`, :func:`summary`, :func:`junit`, :func:`to_json`) are pure.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any, NamedTuple, Sequence, TextIO

from sitl_plant.scenario import Scenario

from gcs_tools import expectations as ex
from gcs_tools.logread import FlightData, read_log


class ScenarioReport(NamedTuple):
    """One scenario's flight and the evaluation of its expectations."""

    name: str
    path: str
    log: str
    results: tuple[ex.Result, ...]   # one per expectation, in file order
    error: str = ""                  # why the flight failed ("" if it completed with a full log)
    time_s: float = 0.0              # wall clock: flight and evaluation

    @property
    def passed(self) -> bool:
        return not self.error and all(r.passed for r in self.results)

    @property
    def failures(self) -> int:
        """Expectations evaluated and not met."""
        return 0 if self.error else sum(not r.passed for r in self.results)

    @property
    def errors(self) -> int:
        """The flight itself, and every expectation it left unevaluated, when the flight failed."""
        return 1 + len(self.results) if self.error else 0


def not_evaluated(sc: Scenario, expectations: Sequence[ex.Expectation], log: str, error: str,
                  time_s: float = 0.0) -> ScenarioReport:
    """The report of a flight that failed: every expectation unevaluated, with the reason."""
    results = tuple(ex.Result(e.description, math.nan, e.measured_unit, e.bound, False,
                              f"not evaluated: {error}") for e in expectations)
    return ScenarioReport(sc.name, sc.path, log, results, error, time_s)


def assess(sc: Scenario, expectations: Sequence[ex.Expectation], log: str | Path, time_s: float = 0.0,
           duration_s: float | None = None) -> ScenarioReport:
    """Read ``log`` and evaluate ``expectations`` on it. A missing, unreadable or short log (one that
    stops before the flight's ``duration_s``, default the scenario's) is a failed flight."""
    log = str(log)
    if not Path(log).is_file():
        return not_evaluated(sc, expectations, log, f"no log written at {log}", time_s)
    try:
        data = read_log(log)
    except Exception as exc:        # a corrupt file: pymavlink raises several kinds
        return not_evaluated(sc, expectations, log, f"unreadable log {log}: {exc}", time_s)
    return judge_data(sc, expectations, data, log, time_s, duration_s)


def judge_data(sc: Scenario, expectations: Sequence[ex.Expectation], data: FlightData, log: str,
               time_s: float = 0.0, duration_s: float | None = None) -> ScenarioReport:
    """Evaluate ``expectations`` on the log contents ``data`` (of the file ``log``); a log with no
    records or one that stops before the flight's ``duration_s`` is a failed flight."""
    duration_us = round((sc.duration_s if duration_s is None else duration_s) * 1e6)
    if data.time_us.size == 0:
        return not_evaluated(sc, expectations, log, f"the log {log} has no records", time_s)
    if data.time_us[-1] < duration_us - sc.sample_period_us:
        return not_evaluated(sc, expectations, log, f"the log is incomplete: it ends at {data.t[-1]:g} s "
                             f"of a {duration_us / 1e6:g} s flight", time_s)
    return ScenarioReport(sc.name, sc.path, log, tuple(ex.evaluate(expectations, data, sc.sample_period_us)),
                          "", time_s)


# ---------------------------------------------------------------- renderers

def measured_text(r: ex.Result) -> str:
    if math.isnan(r.measured):
        return "-"
    return f"{r.measured:.4g} {r.unit}".rstrip()


def verdict(r: ex.Result) -> str:
    return "pass" if r.passed else f"FAIL: {r.reason}"


def rows(reports: Sequence[ScenarioReport]) -> list[tuple[str, str, str, str, str]]:
    """(scenario, expectation, measured, bound, result) rows; a failed flight first gets its own row."""
    out = []
    for rep in reports:
        if rep.error or not rep.results:
            out.append((rep.name, "flight", "-", "completes", f"ERROR: {rep.error}" if rep.error else "pass"))
        out += [(rep.name, r.expectation, measured_text(r), r.bound, verdict(r)) for r in rep.results]
    return out


def table(reports: Sequence[ScenarioReport]) -> str:
    header = ("scenario", "expectation", "measured", "bound", "result")
    body = rows(reports)
    widths = [max(len(row[i]) for row in [header, *body]) for i in range(4)]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row[:4], widths)) + "  " + row[4]
             for row in [header, *body]]
    return "\n".join(line.rstrip() for line in lines)


def totals(reports: Sequence[ScenarioReport]) -> dict[str, int]:
    n = sum(len(r.results) for r in reports)
    return {"scenarios": len(reports), "scenarios_failed": sum(not r.passed for r in reports),
            "expectations": n, "passed": sum(r.passed for rep in reports if not rep.error for r in rep.results),
            "failed": sum(r.failures for r in reports), "flights_failed": sum(bool(r.error) for r in reports),
            "not_evaluated": sum(len(r.results) for r in reports if r.error)}


def summary(reports: Sequence[ScenarioReport], wall_s: float | None = None) -> str:
    """``check: FAIL: 9 scenarios (1 failed), 31 expectations: 30 passed, 1 failed; 0 flights failed (12.3 s)``."""
    t = totals(reports)
    ok = "PASS" if t["scenarios_failed"] == 0 else "FAIL"
    text = (f"{ok}: {t['scenarios']} scenario(s) ({t['scenarios_failed']} failed), {t['expectations']} "
            f"expectation(s): {t['passed']} passed, {t['failed']} failed")
    if t["flights_failed"]:
        text += f", {t['not_evaluated']} not evaluated; {t['flights_failed']} flight(s) failed"
    return text + (f" ({wall_s:.1f} s)" if wall_s is not None else "")


def print_report(reports: Sequence[ScenarioReport], out: TextIO, wall_s: float | None = None) -> None:
    out.write(table(reports) + "\n" + summary(reports, wall_s) + "\n")
    out.flush()


def junit(reports: Sequence[ScenarioReport], wall_s: float = 0.0) -> ET.ElementTree:
    """JUnit XML: one testsuite per scenario; a ``flight`` test case (the flight completed with a full
    log), then one test case per expectation with the measured value in a failure's message."""
    root = ET.Element("testsuites", name="quadsitl check")
    for rep in reports:
        suite = ET.SubElement(root, "testsuite", name=rep.name, tests=str(1 + len(rep.results)),
                              failures=str(rep.failures), errors=str(rep.errors), skipped="0",
                              time=f"{rep.time_s:.3f}", file=rep.path)
        props = ET.SubElement(suite, "properties")
        ET.SubElement(props, "property", name="scenario_file", value=rep.path)
        ET.SubElement(props, "property", name="log", value=rep.log)
        classname = f"quadsitl.{rep.name}"
        flight = ET.SubElement(suite, "testcase", classname=classname, name="flight", time=f"{rep.time_s:.3f}",
                               file=rep.path)
        if rep.error:
            ET.SubElement(flight, "error", message=rep.error, type="FlightFailed").text = rep.error
        for r in rep.results:
            case = ET.SubElement(suite, "testcase", classname=classname, name=r.expectation, time="0.000",
                                 file=rep.path)
            if rep.error:
                ET.SubElement(case, "error", message=r.reason, type="NotEvaluated").text = r.reason
            elif not r.passed:
                message = f"measured {measured_text(r)}, bound {r.bound}: {r.reason}"
                ET.SubElement(case, "failure", message=message, type="ExpectationFailed").text = message
            else:
                ET.SubElement(case, "system-out").text = f"measured {measured_text(r)}, bound {r.bound}"
    t = totals(reports)
    root.set("tests", str(sum(1 + len(r.results) for r in reports)))
    root.set("failures", str(t["failed"]))
    root.set("errors", str(sum(r.errors for r in reports)))
    root.set("time", f"{wall_s:.3f}")
    ET.indent(root)
    return ET.ElementTree(root)


def to_json(reports: Sequence[ScenarioReport], wall_s: float = 0.0) -> dict[str, Any]:
    """The same content as :func:`junit`, for scripts (non-finite measured values are null)."""
    def value(v: float) -> float | None:
        return v if math.isfinite(v) else None
    return {
        "passed": all(r.passed for r in reports),
        "summary": {**totals(reports), "time_s": round(wall_s, 3)},
        "scenarios": [{
            "name": rep.name, "file": rep.path, "log": rep.log, "time_s": round(rep.time_s, 3),
            "passed": rep.passed, "flight": {"passed": not rep.error, "error": rep.error},
            "expectations": [{"expectation": r.expectation, "measured": value(r.measured), "unit": r.unit,
                              "bound": r.bound, "passed": r.passed and not rep.error, "reason": r.reason}
                             for r in rep.results],
        } for rep in reports],
    }
