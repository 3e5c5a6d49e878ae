"""`kernel(signature)`: the per-cycle arithmetic, compiled ahead of time or by numba.

The hot loops (the DTSMNAC step with its RBF nets, the plant's substeps) are machine code.
Two ways of getting it give the same IEEE operations in the same order, so the same bits:

- **Ahead of time** (numeric/aot.py, built by scripts/setup): one extension module holds
  every kernel that has a signature. Importing it costs milliseconds and no numba at all,
  where numba's import and its cache loads cost about a second of every command's start-up.
  The module's name carries a stamp of every pure source, the numba and Python versions,
  so an edit to any of them makes it invisible rather than stale.
- **Just in time**, when that module is missing or stale (or `HIL_KERNELS=jit`): numba
  compiles each kernel when its module is imported, from its explicit signature, then locks
  it (`disable_compile`): nothing compiles inside the control loop, and an argument of the
  wrong type or layout raises instead of compiling a new variant mid-run. `cache=True` keeps
  the machine code in __pycache__; numba checks a cached kernel only against its own file,
  but a kernel here calls kernels of other files, so the cache is stamped with every pure
  source instead. A process that can write no cache location still runs: it compiles in
  memory.

Ahead-of-time code checks no types (a float32 array would be read as float64), so each such
kernel is called through a guard made from its signature that raises TypeError first.
"""

from __future__ import annotations

import functools
import hashlib
import os
import platform
import sys
from collections.abc import Callable
from importlib.machinery import EXTENSION_SUFFIXES
from importlib.util import module_from_spec, spec_from_file_location
from pathlib import Path
from typing import Any

import numpy as np

_ROOT = Path(__file__).resolve().parent.parent
_PURE_PACKAGES = ("controller", "drivers", "numeric")
AOT_PREFIX = "_aot_"

SIGNED: dict[str, tuple[Callable[..., Any], str]] = {}
"""Every kernel with a signature, by export name: (its Python function, its signature)."""


@functools.cache
def _sources_stamp() -> tuple[tuple[str, str], ...]:
    """(file, SHA-1 of its text) for every source of the packages whose kernels call each
    other. Content, not mtime: User-Mode Linux's hostfs shows whole-second mtimes, and a
    stamp that differed between host and guest would make each recompile what the other
    cached (the vcan lane runs the same tree in both)."""
    files = sorted(f for pkg in _PURE_PACKAGES for f in (_ROOT / pkg).rglob("*.py"))  # sr800sim too
    return tuple((str(f.relative_to(_ROOT)), hashlib.sha1(f.read_bytes()).hexdigest()) for f in files)


def numba_version() -> str:
    """numba's version from its metadata, without importing numba."""
    from importlib.metadata import version

    return version("numba")


@functools.cache
def aot_module_name() -> str:
    """The name the ahead-of-time module of exactly these sources and tools has."""
    text = repr((_sources_stamp(), numba_version(), sys.version, platform.machine()))
    return AOT_PREFIX + hashlib.sha1(text.encode()).hexdigest()[:16]


@functools.cache
def aot_module() -> Any | None:
    """The built module for these sources, or None (not built, stale, or HIL_KERNELS=jit)."""
    if os.environ.get("HIL_KERNELS") == "jit":
        return None
    name = aot_module_name()
    for suffix in EXTENSION_SUFFIXES:   # next to this file: not a build of another checkout
        path = _ROOT / "numeric" / (name + suffix)
        if path.is_file():
            spec = spec_from_file_location(f"numeric.{name}", path)
            assert spec is not None and spec.loader is not None
            module = module_from_spec(spec)
            spec.loader.exec_module(module)
            return module
    return None


def aot_in_use() -> str | None:
    """The ahead-of-time module's name if this process runs it, None on numba's JIT."""
    return aot_module_name() if aot_module() is not None else None


def export_name(f: Callable[..., Any]) -> str:
    return f"{f.__module__.replace('.', '_')}__{f.__name__}"


def kernel(signature: str | None = None) -> Callable[[Callable[..., Any]], Any]:
    """With a signature: the compiled f, taking exactly those types. Without: a helper that
    only compiled code (or Python outside the loop) calls — compiled by numba for its first
    caller's types, or left as Python when the ahead-of-time module holds its callers."""

    def compile_(f: Callable[..., Any]) -> Any:
        aot = aot_module()
        if signature is None:
            return f if aot is not None else jit_compile(f, None)
        SIGNED[export_name(f)] = (f, signature)
        if aot is None:
            return jit_compile(f, signature)
        return guarded(getattr(aot, export_name(f)), f.__name__, signature)

    return compile_


def jit_compile(f: Callable[..., Any], signature: str | None) -> Any:
    """numba's compilation of f, cached where possible and locked to the signature."""
    from numba import njit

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


def argument_types(signature: str) -> list[str]:
    """The argument types of a numba signature: "void(f8[::1], i8)" → ["f8[::1]", "i8"]. The
    argument list is the last top-level parenthesised group ("UniTuple(f8, 2)(f8, f8)")."""
    level, args, part = 0, [], ""
    for ch in signature[_last_group_open(signature) + 1 : -1]:
        level += (ch in "[(") - (ch in "])")
        if ch == "," and level == 0:
            args.append(part.strip())
            part = ""
        else:
            part += ch
    return [*args, part.strip()] if part.strip() else args


def _last_group_open(signature: str) -> int:
    level = 0
    for i in range(len(signature) - 1, -1, -1):
        level += (signature[i] == ")") - (signature[i] == "(")
        if level == 0:
            return i
    raise ValueError(f"not a signature: {signature}")


_DTYPES = {"f8": np.dtype(np.float64), "i8": np.dtype(np.int64), "u1": np.dtype(np.uint8)}


def guarded(compiled: Callable[..., Any], name: str, signature: str) -> Callable[..., Any]:
    """compiled behind one generated check per array argument: an ndarray of the declared
    dtype, rank and (for [::1]) C order, or TypeError. Scalars need none: the compiled
    wrapper converts them or raises. An array is checked the first time it comes in its
    position and then known by identity (a loop passes the same preallocated arrays every
    cycle: 14 checks would cost DTSMNAC's step ~1.3 µs, 14 identity tests ~0.4)."""
    types = argument_types(signature)
    seen: list[Any] = [None] * len(types)
    params, checks = [], []
    env = {"ndarray": np.ndarray, "compiled": compiled, "_refuse": _refuse, "seen": seen}
    for i, t in enumerate(types):
        p = f"a{i}"
        params.append(p)
        if "[" not in t:
            continue
        dtype, dims = t.split("[", 1)
        env[f"d{i}"] = _DTYPES[dtype]
        test = f"type({p}) is ndarray and {p}.dtype is d{i} and {p}.ndim == {dims.count(',') + 1}"
        if dims.endswith("::1]"):
            test += f" and {p}.flags.c_contiguous"
        checks.append(f"    if {p} is not seen[{i}]:\n"
                      f"        if not ({test}):\n            _refuse({name!r}, {i}, {t!r}, {p})\n"
                      f"        seen[{i}] = {p}\n")
    args = ", ".join(params)
    exec(f"def {name}({args}):\n{''.join(checks)}    return compiled({args})\n", env)
    return env[name]


def _refuse(name: str, index: int, declared: str, value: Any) -> None:
    got = f"{value.dtype}[{value.ndim}-D, {'C' if value.flags.c_contiguous else 'strided'}]" \
        if isinstance(value, np.ndarray) else type(value).__name__
    raise TypeError(f"{name}: argument {index} must be {declared}, got {got}")
