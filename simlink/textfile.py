"""Reading a user's text file (scenario, configuration, campaign, mission plan) safely.

Every such file is read here, so a bad one is refused the same way, with one line naming the file
and the reason, by the caller's own error class (a :class:`~simlink.tables.TableError`):

* larger than its limit (a scenario is a few kB): refused at once, unread (:data:`MAX_TOML_BYTES`,
  :data:`MAX_PLAN_BYTES`), instead of parsing tens of megabytes for half a minute;
* not UTF-8 (a binary file, a Latin-1 one): the offset of the first bad byte, not a traceback;
* not valid TOML or JSON: the parser's message and position;
* nested deeper than :data:`MAX_DEPTH` tables or arrays: refused, whether the parser gave up
  (Python's recursion limit, about 1000 levels) or not (nothing downstream recurses that deep).

:func:`read_bytes` is the only I/O (:func:`read_text` and :func:`read_toml` read through it);
:func:`decode`, :func:`parse_toml`, :func:`toml_of` and :func:`parse_json` are pure.
"""
from __future__ import annotations

import json
import os
import tomllib
from typing import Any

from simlink.tables import TableError, depth

MAX_TOML_BYTES = 1 << 20          # scenario, configuration and campaign files (the shipped ones: < 10 kB)
MAX_PLAN_BYTES = 8 << 20          # QGroundControl .plan and QGC WPL files (500 items of ~0.5 kB: ~250 kB)
MAX_DEPTH = 32                    # nested tables / arrays (a scenario's deepest: 5, a polygon's vertex)


def read_bytes(path: str, what: str, error: type[TableError], limit: int) -> bytes:
    """The bytes of ``path``; ``error`` if it is missing, not a file, unreadable or over ``limit`` bytes
    (refused before reading)."""
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size > limit:
                raise error(f"{path}: {size} bytes, larger than a {what} may be ({limit} bytes); refused unread")
            raw = f.read(limit + 1)
    except FileNotFoundError:
        raise error(f"{path}: no such {what}") from None
    except IsADirectoryError:
        raise error(f"{path}: is a directory, not a {what}") from None
    except OSError as exc:
        raise error(f"{path}: cannot read the {what}: {exc.strerror or exc}") from None
    if len(raw) > limit:                  # a file that grows, or a device: the size read, not the one stated
        raise error(f"{path}: larger than a {what} may be ({limit} bytes); refused")
    return raw


def decode(raw: bytes, path: str, what: str, error: type[TableError]) -> str:
    """``raw`` as UTF-8 text; ``error`` naming the first byte that is not."""
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}): "
                    f"is it a {what}? Save it as UTF-8") from None


def _too_deep(path: str, error: type[TableError]) -> TableError:
    return error(f"{path}: tables or arrays nested more than {MAX_DEPTH} levels deep; refused")


def _checked_depth(data: Any, path: str, error: type[TableError]) -> Any:
    if depth(data) > MAX_DEPTH:
        raise _too_deep(path, error)
    return data


def parse_toml(text: str, path: str, error: type[TableError]) -> dict[str, Any]:
    """``text`` as TOML (a table), nested at most :data:`MAX_DEPTH` levels; else ``error``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:               # tomllib recurses once per nested array or inline table
        raise _too_deep(path, error) from None
    return _checked_depth(data, path, error)


def parse_json(text: str, path: str, error: type[TableError], what: str = "JSON") -> Any:
    """``text`` as JSON, nested at most :data:`MAX_DEPTH` levels; else ``error`` (``what``: the file's kind)."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{path}: not {what}: {exc}") from None
    except RecursionError:               # json's decoder recurses once per nested array or object
        raise _too_deep(path, error) from None
    return _checked_depth(data, path, error)


def read_text(path: str, what: str, error: type[TableError], limit: int = MAX_TOML_BYTES) -> str:
    """``path`` read (at most ``limit`` bytes) and decoded as UTF-8; else ``error``."""
    return decode(read_bytes(path, what, error, limit), path, what, error)


def toml_of(raw: bytes, path: str, what: str, error: type[TableError]) -> dict[str, Any]:
    """The bytes ``raw`` of the TOML file ``path`` decoded and parsed (:func:`decode`, :func:`parse_toml`)."""
    return parse_toml(decode(raw, path, what, error), path, error)


def read_toml(path: str, what: str, error: type[TableError]) -> dict[str, Any]:
    """A TOML file (scenario, configuration, campaign) read and parsed safely; else ``error``."""
    return toml_of(read_bytes(path, what, error, MAX_TOML_BYTES), path, what, error)
