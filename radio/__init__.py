"""Everything on or about the air: IEEE 802.15.4 MAC frames, the SUN FSK PHY, channel, medium.

This package knows nothing of power or demand response; it depends only on numpy and asyncio.

Some of its modules may run compiled: the install compiles those that setup.py lists from
their own source, and an extension module next to its .py takes precedence on import.
``DREMU_PURE=1`` in the environment makes every module of radio and devices import from its
.py instead (the same results, tests/test_compiled.py); ``compiled_modules()`` tells which
path runs, ``build_description()`` says it in words (docs/performance.md, "Compiled path").
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Sequence
from importlib.machinery import (
    EXTENSION_SUFFIXES,
    SOURCE_SUFFIXES,
    FileFinder,
    ModuleSpec,
    SourceFileLoader,
)
from types import ModuleType

_PACKAGES = ("radio", "devices")  # those whose modules may be compiled


def pure_requested() -> bool:
    """True when ``DREMU_PURE`` asks for pure Python (set, and not "0")."""
    return os.environ.get("DREMU_PURE", "") not in ("", "0")


def compiled_modules() -> list[str]:
    """The modules of radio and devices imported so far that are extension modules."""
    return sorted(
        name
        for name, module in list(sys.modules.items())
        if name.partition(".")[0] in _PACKAGES
        and str(getattr(module, "__file__", "")).endswith(tuple(EXTENSION_SUFFIXES))
    )


def build_description() -> str:
    """Which path the modules imported so far run: "compiled: <modules>" or "pure Python"."""
    compiled = compiled_modules()
    return f"compiled: {', '.join(compiled)}" if compiled else "pure Python"


class _SourceFirst:
    """A meta path finder for the modules of our packages: with ``DREMU_PURE`` set, from their
    .py files only; otherwise it steps in only for an extension module older than its .py (a
    source edited since the last install: the build is stale, so the .py runs, and a warning
    says to reinstall), and leaves every other import to the usual finders."""

    pure = False

    @classmethod
    def find_spec(
        cls, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None
    ) -> ModuleSpec | None:
        if path is None or fullname.partition(".")[0] not in _PACKAGES:
            return None
        for entry in path:
            spec = FileFinder(entry, (SourceFileLoader, SOURCE_SUFFIXES)).find_spec(fullname)
            if spec is None or spec.loader is None or spec.origin is None:
                continue
            if cls.pure or stale_build(spec.origin):
                return spec
            return None
        return None


def stale_build(source: str) -> bool:
    """Whether an extension module built from ``source`` sits beside it, older than it or
    than the .pxd that declares its C types."""
    stem = source.removesuffix(".py")
    for suffix in EXTENSION_SUFFIXES:
        try:
            built = os.stat(stem + suffix).st_mtime
        except OSError:
            continue
        for edited in (source, stem + ".pxd"):
            try:
                newer = built < os.stat(edited).st_mtime
            except OSError:  # no .pxd: the .py is the whole source
                continue
            if newer:
                warnings.warn(
                    f"{stem + suffix} is older than {edited}: running the .py (reinstall, "
                    f"`pip install -e .`, to compile it again)",
                    stacklevel=1,
                )
                return True
        return False
    return False


_SourceFirst.pure = pure_requested()
if _SourceFirst not in sys.meta_path:
    sys.meta_path.insert(0, _SourceFirst)
