"""Optional compiled build: the per-iteration modules compiled to C extensions with mypyc.

Everything about the package is in pyproject.toml; this file only adds extension modules, and
only when asked:

    python3 -m pip install 'mypy>=2.4,<2.5' 'numpy>=1.26' 'setuptools>=68' wheel
    QUADSITL_COMPILE=1 python3 -m pip install --no-build-isolation '.[compile]'

(``--no-build-isolation``: the build uses the mypy installed here, and mypyc checks the modules
against numpy's types, so both are installed first; docs/running.md has the command). The same source, compiled; the onboard logs are byte-identical to the pure-Python build's
(``tests/test_compiled.py``), and the in-process engine runs about twice as fast
(docs/benchmarks.md). Without QUADSITL_COMPILE the package is pure Python, as always. Not for
editable installs: compiled modules beside the sources would shadow later edits of them.
"""
from __future__ import annotations

import os
import tomllib
from concurrent.futures import ThreadPoolExecutor

from setuptools import setup
from setuptools.command.build_ext import build_ext


def compiled_modules() -> list[str]:
    """The modules to compile: ``[tool.quadsitl] compiled`` in pyproject.toml."""
    with open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "pyproject.toml"), "rb") as f:
        return tomllib.load(f)["tool"]["quadsitl"]["compiled"]


def ext_modules() -> list:
    if os.environ.get("QUADSITL_COMPILE", "0") != "1":
        return []
    from mypyc.build import mypycify      # the compile extra (mypy); only needed for this build

    # multi_file: a C file per module instead of one of 24 MB, so that ParallelBuildExt can spread
    # them over the cores; the same speed (bench/inprocess.py)
    return mypycify(compiled_modules(), opt_level="3", multi_file=True)


class ParallelBuildExt(build_ext):
    """build_ext that compiles the C files of one extension in parallel, one compiler process per
    core: mypyc's shared library is a single extension of some 75 files, and setuptools'
    ``--parallel`` only spreads whole extensions. The same compiler calls as distutils' own
    ``CCompiler.compile`` makes one after the other."""

    def build_extensions(self) -> None:
        cc = self.compiler

        def compile_all(sources, output_dir=None, macros=None, include_dirs=None, debug=0, extra_preargs=None,
                        extra_postargs=None, depends=None):
            macros, objects, extra_postargs, pp_opts, build = cc._setup_compile(
                output_dir, macros, include_dirs, sources, depends, extra_postargs)
            cc_args = cc._get_cc_args(pp_opts, debug, extra_preargs)
            todo = [(obj, *build[obj]) for obj in objects if obj in build]
            with ThreadPoolExecutor(os.cpu_count() or 1) as pool:
                for _ in pool.map(lambda t: cc._compile(t[0], t[1], t[2], cc_args, extra_postargs, pp_opts), todo):
                    pass                      # re-raises the first CompileError
            return objects

        cc.compile = compile_all
        self.parallel = self.parallel or os.cpu_count() or 1    # and the ~60 small extensions side by side
        super().build_extensions()


modules = ext_modules()
setup(ext_modules=modules, cmdclass={"build_ext": ParallelBuildExt} if modules else {})
