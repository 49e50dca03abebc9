"""A warm ULog converter for the firmware's log download (``python -m gcs_tools.ulog_converter``).

The firmware (``fc_firmware.logger.log_store``) starts it once, so that the imports (numpy,
pymavlink) are paid before the first request, not while a ground station waits for its log list.
It lowers its own priority (``NICENESS``) before them: the firmware that starts it is a real-time
loop, which must not share its core with them as an equal. Each line on stdin is a request, JSON ``{"log": TLOG, "out": ULG, "params":
JSON_FILE}``; each is answered by one line on stdout: ``ok`` or ``error: why``. It ends at the
end of stdin (the firmware gone).
"""
from __future__ import annotations

import argparse
import json
import os
import sys

NICENESS = 5        # added to the firmware's: below its loop


def convert(request: str) -> str:
    """The answer to one request: ``ok`` or ``error: why``, always one line (the firmware routes the
    answers by line, in the order asked)."""
    return " ".join(_convert(request).splitlines())


def _convert(request: str) -> str:
    from gcs_tools.logexport import ExportError, export      # imported once, by main, before any request
    try:
        r = json.loads(request)
        a = argparse.Namespace(log=r["log"], output=r["out"], format="ulog", scenario=None, param=[],
                               params_json=r.get("params"))
        data, _ = export(a)
    except ExportError as exc:
        return f"error: {exc}"
    except (ValueError, KeyError, TypeError) as exc:
        return f"error: bad request: {exc!r}"
    return "ok"


def main() -> int:
    os.nice(NICENESS)
    import gcs_tools.logexport  # noqa: F401  (the warm start: the imports paid now, at the lower priority)
    for line in sys.stdin:
        if line.strip():
            print(convert(line), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
