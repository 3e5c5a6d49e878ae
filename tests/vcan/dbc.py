"""Frames decoded with the project's DBC by cantools: the third-party view of the bus."""

from __future__ import annotations

from pathlib import Path

import can
import cantools

DBC = Path(__file__).resolve().parents[2] / "configs" / "sr800.dbc"
# ids only the master sends (NMT, SYNC, RPDO1, SDO request, its heartbeat); the rest is the drives'
MASTER_IDS = {0x000, 0x080, 0x201, 0x202, 0x601, 0x602, 0x77F}


def decoder():
    db = cantools.database.load_file(str(DBC))

    def decode(m: can.Message) -> tuple:
        """(id, signals) where the DBC knows the frame, else (id, raw bytes)."""
        try:
            return m.arbitration_id, db.decode_message(m.arbitration_id, bytes(m.data), decode_choices=False)
        except (KeyError, cantools.database.DecodeError):
            return m.arbitration_id, bytes(m.data)

    return decode


def split(frames: list[can.Message]) -> tuple[list[can.Message], list[can.Message]]:
    """(frames the master sent, frames the drives sent)."""
    master = [m for m in frames if m.arbitration_id in MASTER_IDS]
    return master, [m for m in frames if m.arbitration_id not in MASTER_IDS]


def is_slice(part: list, whole: list) -> bool:
    """part occurs in whole as one contiguous run."""
    n = len(part)
    return any(whole[i:i + n] == part for i in range(len(whole) - n + 1))
