"""`kernel(signature)`: numba's eager, cached compilation with a fallback.

The hot loops (RBF nets, the plant's substeps) are compiled when their module is imported,
from an explicit signature, so nothing compiles inside the control loop. `cache=True`
keeps the machine code in __pycache__ (or the user's cache directory) and a later import
loads it in milliseconds instead of compiling for about a second. A process that can write
neither (an unprivileged user on a root-owned install, say) still runs: it compiles in
memory at import instead of failing.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from numba import njit


def kernel(signature: str) -> Callable[[Callable[..., Any]], Any]:
    """numba.njit(signature, cache=True), uncached where no cache location is writable."""

    def compile_(f: Callable[..., Any]) -> Any:
        try:
            return njit(signature, cache=True)(f)
        except RuntimeError as err:   # numba: "cannot cache function …: no locator available"
            if "no locator available" not in str(err):
                raise
            return njit(signature)(f)

    return compile_
