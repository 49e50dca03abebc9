"""Optional compiled build: the per-iteration modules compiled to C extensions with mypyc.

Everything about the package is in pyproject.toml; this file only adds extension modules, and
only when asked:

    QUADSITL_COMPILE=1 python3 -m pip install --no-build-isolation '.[compile]'

(``--no-build-isolation``: the build uses the mypy installed here; the ``compile`` extra brings
it). The same source, compiled; the onboard logs are byte-identical to the pure-Python build's
(``tests/test_compiled.py``), and the in-process engine runs about twice as fast
(docs/benchmarks.md). Without QUADSITL_COMPILE the package is pure Python, as always. Not for
editable installs: compiled modules beside the sources would shadow later edits of them.
"""
from __future__ import annotations

import os
import tomllib

from setuptools import setup


def compiled_modules() -> list[str]:
    """The modules to compile: ``[tool.quadsitl] compiled`` in pyproject.toml."""
    with open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "pyproject.toml"), "rb") as f:
        return tomllib.load(f)["tool"]["quadsitl"]["compiled"]


def ext_modules() -> list:
    if os.environ.get("QUADSITL_COMPILE", "0") != "1":
        return []
    from mypyc.build import mypycify      # the compile extra (mypy); only needed for this build

    # multi_file: a C file per module instead of one of 24 MB; the same speed (bench/inprocess.py),
    # built in 60 % of the time
    return mypycify(compiled_modules(), opt_level="3", multi_file=True)


setup(ext_modules=ext_modules())
