"""Emulator configs whose drives power up already mapped as docs/design.md §3's table, for
tests that speak TPDO1 / RPDO1 to the emulator directly, without the bridge's bring-up
(the emulator's own default, `emulator.*_map`, is another layout a master must map)."""

from __future__ import annotations

import copy

import configs
from configs import Config
from drivers import protocol

EMULATOR = {"tpdo1_map": list(protocol.TPDO1_LAYOUT), "rpdo1_map": list(protocol.RPDO1_LAYOUT)}


def design_mapped(mapping: dict | None = None) -> Config:
    """The defaults with `mapping` laid over them, the drives mapped as the design's table."""
    data = copy.deepcopy(mapping or {})
    data["emulator"] = EMULATOR
    return configs.from_mapping(data)
