"""`kernel(signature)`: numba's eager, cached compilation, safe for a 1 kHz loop.

The hot loops (the DTSMNAC step with its RBF nets, the plant's substeps) are compiled when
their module is imported, from an explicit signature, and then locked (`disable_compile`):
nothing compiles inside the control loop, and an argument of the wrong type or layout
raises instead of compiling a new variant mid-run.

`cache=True` keeps the machine code in __pycache__ (or the user's cache directory), so a
later import loads it in milliseconds instead of compiling for seconds. numba checks a
cached kernel only against its own source file, but a kernel here calls kernels of other
files (DTSMNAC calls the nominal model and the RBF nets): the cache is stamped with every
source file of the pure packages instead, so an edit to any of them recompiles them all
rather than loading stale code. A process that can write no cache location (an
unprivileged user on a root-owned install, say) still runs: it compiles in memory.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from numba import njit

_ROOT = Path(__file__).resolve().parent.parent
_PURE_PACKAGES = ("controller", "drivers", "numeric")


@functools.cache
def _sources_stamp() -> tuple[tuple[str, str], ...]:
    """(file, SHA-1 of its text) for every source of the packages whose kernels call each
    other. Content, not mtime: User-Mode Linux's hostfs shows whole-second mtimes, and a
    stamp that differed between host and guest would make each recompile what the other
    cached (the vcan lane runs the same tree in both)."""
    files = sorted(f for pkg in _PURE_PACKAGES for f in (_ROOT / pkg).glob("*.py"))
    return tuple((f"{f.parent.name}/{f.name}", hashlib.sha1(f.read_bytes()).hexdigest()) for f in files)


def kernel(signature: str | None = None) -> Callable[[Callable[..., Any]], Any]:
    """With a signature: compile f now (cached where possible) and allow no other. Without:
    compile it for the types of its first caller — for helpers that only compiled code calls
    (loading their caller from the cache then costs nothing for them: ~15 ms a kernel saved
    at every start) or that Python calls outside the loop."""

    def compile_(f: Callable[..., Any]) -> Any:
        try:
            compiled = njit(cache=True)(f)
        except RuntimeError as err:   # numba: "cannot cache function …: no locator available"
            if "no locator available" not in str(err):
                raise
            compiled = njit(f)
        else:
            # numba's private index stamp: replaced by the stamp of all the pure sources
            compiled._cache._cache_file._source_stamp = _sources_stamp()
        if signature is not None:
            compiled.compile(signature)
            compiled.disable_compile()
        return compiled

    return compile_
