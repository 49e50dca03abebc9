"""Generate the generated sections of docs/mavlink.md: the parameters from the firmware's one
parameter table, the mode transitions from the commander's gate (fc_firmware.commander.transitions.RULES).

    python -m gcs_tools.docgen            # rewrite docs/mavlink.md between the markers
    python -m gcs_tools.docgen --check    # exit 1 if the file is out of date
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fc_firmware.parameters.param_table import make_param_table

DOC = Path(__file__).resolve().parents[1] / "docs" / "mavlink.md"
BEGIN, END = "<!-- BEGIN PARAMS (generated: python -m gcs_tools.docgen) -->", "<!-- END PARAMS -->"
BEGIN_RULES, END_RULES = "<!-- BEGIN TRANSITIONS (generated: python -m gcs_tools.docgen) -->", "<!-- END TRANSITIONS -->"


def params_markdown() -> str:
    rows = ["| index | name | default | min | max | unit | type | description |",
            "|---:|---|---:|---:|---:|---|---|---|"]
    t = make_param_table()
    for i, p in enumerate(t):
        rows.append(f"| {i} | `{p.name}` | {p.default:g} | {p.minimum:g} | {p.maximum:g} | {p.unit} | "
                    f"{'INT32' if p.integer else 'REAL32'} | {p.description} |")
    return "\n".join(rows)


def transition_table() -> str:
    """The gate's rules, in order: the first row that matches decides."""
    from fc_firmware.commander.modes import MODE_NAMES_PX4
    from fc_firmware.commander.transitions import ALL_SOURCES, ANY, REFUSE, RULES

    rows = ["| # | request | from | when | result | why |", "|---:|---|---|---|---|---|"]
    for k, rule in enumerate(RULES, 1):
        modes = "any mode" if rule.modes == ANY else ", ".join(
            MODE_NAMES_PX4[m] for m in MODE_NAMES_PX4 if m in rule.modes)
        sources = "anyone" if rule.sources == ALL_SOURCES else " or ".join(
            src.value for src in sorted(rule.sources, key=lambda src: src.value))
        result = "refused" if rule.result == REFUSE else f"{MODE_NAMES_PX4[rule.result]} instead"
        rows.append(f"| {k} | {modes} | {sources} | {rule.condition} | {result} | {rule.why} |")
    rows.append(f"| {len(RULES) + 1} | any mode | anyone | otherwise | accepted as asked | |")
    return "\n".join(rows)


def _section(text: str, begin: str, end: str, body: str) -> str:
    head, _, rest = text.partition(begin)
    _, _, tail = rest.partition(end)
    return f"{head}{begin}\n{body}\n{end}{tail}"


def render(text: str) -> str:
    text = _section(text, BEGIN, END, params_markdown())
    return _section(text, BEGIN_RULES, END_RULES, transition_table()) if BEGIN_RULES in text else text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--check", action="store_true")
    a = ap.parse_args(argv)
    text = DOC.read_text()
    new = render(text)
    if a.check:
        if new != text:
            print(f"{DOC} is out of date: run python -m gcs_tools.docgen", file=sys.stderr)
            return 1
        return 0
    DOC.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
