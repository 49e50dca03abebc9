"""Generate the parameter section of docs/mavlink.md from the firmware's one parameter table.

    python -m gcs_tools.docgen            # rewrite docs/mavlink.md between the markers
    python -m gcs_tools.docgen --check    # exit 1 if the file is out of date
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fc_firmware.param_table import make_param_table

DOC = Path(__file__).resolve().parents[1] / "docs" / "mavlink.md"
BEGIN, END = "<!-- BEGIN PARAMS (generated: python -m gcs_tools.docgen) -->", "<!-- END PARAMS -->"


def params_markdown() -> str:
    rows = ["| index | name | default | min | max | unit | type | description |",
            "|---:|---|---:|---:|---:|---|---|---|"]
    t = make_param_table()
    for i, p in enumerate(t):
        rows.append(f"| {i} | `{p.name}` | {p.default:g} | {p.minimum:g} | {p.maximum:g} | {p.unit} | "
                    f"{'INT32' if p.integer else 'REAL32'} | {p.description} |")
    return "\n".join(rows)


def render(text: str) -> str:
    head, _, rest = text.partition(BEGIN)
    _, _, tail = rest.partition(END)
    return f"{head}{BEGIN}\n{params_markdown()}\n{END}{tail}"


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
