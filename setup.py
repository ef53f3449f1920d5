"""The compiled hot path: Cython compiles some modules from their own .py source at install.

Everything else about the package is in pyproject.toml. ``pip install -e .`` (or ``.[test]``)
compiles the modules of ``COMPILED`` with Cython in pure-Python mode (the .py is the only
source of logic; a .pxd beside it, as ``radio/medium.pxd``, only declares C types for it) and
puts each extension module next to its .py, where it takes precedence on import. If that
cannot be done (no C compiler, a failed build) or ``DREMU_PURE=1`` is set, the install is pure
Python, with one line that says why (shown by ``pip install -v``). Both paths give the same
bytes (tests/test_compiled.py); ``radio.compiled_modules()`` tells which one runs.
docs/performance.md, "Compiled path".
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

# The modules compiled, as paths of their source. Adding one is one line here (then check it
# with tests/test_compiled.py and docs/performance.md's "Compiled path").
COMPILED = [
    "radio/fec.py",
    "radio/sun_fsk.py",
    "radio/medium.py",
    "radio/error_model.py",
]


def _extension(source: str) -> Extension:
    return Extension(source.removesuffix(".py").replace("/", "."), [source])


class OptionalBuildExt(build_ext):
    """build_ext that falls back to pure Python instead of failing the install."""

    def initialize_options(self) -> None:
        super().initialize_options()
        self.parallel = True  # one compiler per core: the modules are independent

    def run(self) -> None:
        in_place = self.inplace  # an editable install (setuptools' run() clears it meanwhile)
        if os.environ.get("DREMU_PURE", "") not in ("", "0"):
            self._pure("DREMU_PURE is set", in_place)
            return
        try:
            from Cython.Build import cythonize

            generated = cythonize(
                self.extensions,
                build_dir="build/cython",  # the generated C, out of the source tree
                force=True,  # a second or two; a cached C file may have older directives
                # Annotations are not used as C types: with them Cython converts arguments
                # (an int-annotated 2.5 becomes 2, a bool 1, a float-annotated 1 becomes 1.0)
                # or rejects them (a bytearray for bytes), so the compiled module would behave
                # differently from its .py whenever a hint is looser than mypy's view of it.
                # Measured on the codec, they gain nothing (docs/performance.md).
                compiler_directives={"language_level": 3, "annotation_typing": False},
                quiet=True,
            )
            for ext, c_ext in zip(self.extensions, generated, strict=True):
                ext.sources = c_ext.sources  # setuptools' Extension kept: editable installs need it
            super().run()
        except Exception as error:  # any failure to compile means the pure-Python install
            self._pure(f"{type(error).__name__}: {error}".splitlines()[0], in_place)
            return
        names = ", ".join(ext.name for ext in self.extensions)
        print(f"dr-emu: compiled with Cython: {names}", file=sys.stderr)

    def _pure(self, why: str, in_place: bool) -> None:
        print(f"dr-emu: installing pure Python, not compiled ({why})", file=sys.stderr)
        for ext in self.extensions:  # none built before the failure, none stale in place
            built = Path(self.get_ext_filename(ext.name))
            (self.build_lib / built).unlink(missing_ok=True)
            if in_place:  # an editable install: the copies next to the .py
                built.unlink(missing_ok=True)


setup(
    ext_modules=[_extension(source) for source in COMPILED],
    cmdclass={"build_ext": OptionalBuildExt},
)
