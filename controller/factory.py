"""Build the configured controller (controller.kind): the loop's one entry point.

The kinds are configs.schema.CONTROLLERS, the one list the CLI's `--controller` choices and
the config check also read. Each kind names its module and class instead of importing them,
so only the controller a run uses gets imported (and compiled). A kind's parameters are the
config section of the same name (controller.pid, controller.dtsmnac).
"""

from __future__ import annotations

import importlib

from configs.schema import CONTROLLERS, Config
from controller.base import Controller, ControlTask


def make_controller(config: Config) -> Controller:
    """A fresh controller for config.controller.kind, given its own section and the task."""
    kind = config.controller.kind
    module, name = CONTROLLERS[kind]
    cls = getattr(importlib.import_module(module), name)
    return cls(getattr(config.controller, kind), ControlTask.of(config))
