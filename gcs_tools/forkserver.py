"""The fork server that ``quadsitl check`` starts its in-process flights from.

A separate interpreter that imports the engine once; each flight is a fork of it (no interpreter
start-up and no imports per flight: about 0.6 s saved each). It is started before ``check``'s own
modules are imported (``gcs_tools.cli`` calls :func:`start_for_check` first), so that its imports overlap the
parent's and the scenarios' validation. Only ``multiprocessing`` is imported here.
"""
from __future__ import annotations

import multiprocessing
import multiprocessing.context
import multiprocessing.forkserver

#: what the server imports before its first fork; scipy.linalg: the firmware imports it when it
#: builds its controllers, in every flight
PRELOAD = ["gcs_tools.engine", "scipy.linalg"]

_context: multiprocessing.context.ForkServerContext | None = None


def context() -> multiprocessing.context.ForkServerContext:
    """The fork server's multiprocessing context (the server itself starts at the first fork)."""
    global _context
    if _context is None:
        _context = multiprocessing.get_context("forkserver")
        _context.set_forkserver_preload(PRELOAD)
    return _context


def start_for_check(argv: list[str]) -> None:
    """:func:`start`, unless ``quadsitl check``'s command line (``argv``, the command's own arguments)
    asks for its help or for the two-process path, which fly no forks."""
    if not {"-h", "--help", "--processes"} & set(argv):
        start()


def start() -> None:
    """Start the server now; it imports :data:`PRELOAD` while the caller goes on."""
    context()
    multiprocessing.forkserver.ensure_running()
