"""Build the configured controller (controller.kind): the loop's one entry point.

`CONTROLLERS` is the one list of kinds: the CLI's `--controller` choices, the config check
of `controller.kind` and `make_controller` all read it. Each kind names its module and
class instead of importing them, so reading the list (e.g. for `hil --help`) stays cheap and
only the controller a run uses gets imported (and compiled).
"""

from __future__ import annotations

import importlib

from controller.base import Controller

# kind -> (module, class)
CONTROLLERS: dict[str, tuple[str, str]] = {
    "dtsmnac": ("controller.dtsmnac", "DTSMNAC"),
    "pid": ("controller.pid", "PID"),
}


def make_controller(config: dict) -> Controller:
    """A fresh controller for config["controller"]["kind"], one of CONTROLLERS."""
    kind = config["controller"]["kind"]
    if kind not in CONTROLLERS:
        raise ValueError(f"controller.kind must be one of {', '.join(CONTROLLERS)}, got {kind!r}")
    module, name = CONTROLLERS[kind]
    cls: type[Controller] = getattr(importlib.import_module(module), name)
    return cls(config)
