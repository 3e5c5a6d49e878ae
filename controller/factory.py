"""Build the configured controller (controller.kind): the loop's one entry point."""

from __future__ import annotations

from controller.base import Controller


def make_controller(config: dict) -> Controller:
    """A fresh controller for config["controller"]["kind"] (dtsmnac | pid)."""
    kind = config["controller"]["kind"]
    if kind == "pid":
        from controller.pid import PID

        return PID(config)
    if kind == "dtsmnac":
        from controller.dtsmnac import DTSMNAC

        return DTSMNAC(config)
    raise ValueError(f"controller.kind must be dtsmnac or pid, got {kind!r}")
