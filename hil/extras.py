"""The optional parts of the install (pyproject.toml's extras) and what each command needs.

`pip install sr800-hil` is what runs a loop on a robot: python-can, numpy, numba, pyyaml, mcap,
zstandard. Everything else is an extra named for what it brings; a command whose extra is
missing ends in one line that names it (exit 2), found before anything is imported or run:

    hil plot: needs the [plot] extra (matplotlib): pip install 'sr800-hil[plot]'

This module imports nothing of the project and no optional library: it only asks whether
one could be imported (importlib.util.find_spec).
"""

from __future__ import annotations

import importlib.util

DISTRIBUTION = "sr800-hil"

# Each extra: the top-level modules a command checks for (as imported, not as the package is
# named). [study] also brings pandas (`result.table.to_pandas()`), which no command needs.
EXTRAS: dict[str, tuple[str, ...]] = {
    "plot": ("matplotlib",),                          # hil plot, hil compare --out
    "study": ("pyarrow", "optuna", "matplotlib"),     # hil sweep, hil tune: tables, figures
    "cluster": ("distributed",),                      # hil sweep/tune --scheduler: a Dask cluster
    "live": ("websockets", "foxglove"),               # hil run --live, hil view
}

PACKAGES = {"foxglove": "foxglove-sdk"}
"""A module whose package has another name (for the one line's parenthesis)."""


class MissingExtra(Exception):
    """A command needs an extra that is not installed; str() is the one line to print."""

    def __init__(self, command: str, extra: str, missing: list[str]) -> None:
        packages = ", ".join(PACKAGES.get(m, m) for m in missing)
        super().__init__(f"hil {command}: needs the [{extra}] extra ({packages} not installed): "
                         f"pip install '{DISTRIBUTION}[{extra}]'")
        self.extra = extra


def missing_modules(extra: str) -> list[str]:
    """The modules of `extra` that cannot be imported here."""
    return [m for m in EXTRAS[extra] if importlib.util.find_spec(m) is None]


def require(command: str, *extras: str) -> None:
    """Raise MissingExtra for the first of `extras` that is not (wholly) installed."""
    for extra in extras:
        missing = missing_modules(extra)
        if missing:
            raise MissingExtra(command, extra, missing)


def extra_of(module: str | None) -> str | None:
    """The extra that brings a module (a ModuleNotFoundError's .name, dotted or not), or None
    for one of the core install's or an unknown one."""
    top = (module or "").split(".")[0]
    return next((extra for extra, modules in EXTRAS.items() if top in modules), None)
