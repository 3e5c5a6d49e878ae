"""`hil export`: a log's raw CAN frames as a candump -L file, or its cycle records as CSV.

candump -L lines, `(seconds.micro) can0 181#0102030405060708 R`, replay with can-utils'
canplayer and read back with python-can's `can.LogReader`. The trailing R/T is the
direction (python-can reads it; canplayer ignores it). Error frames carry CAN_ERR_FLAG in
the id (8 hex digits), remote frames `#R<dlc>`, ids above 0x7FF or with flags bit2 set are
written as 29-bit ids (8 hex digits).
"""

from __future__ import annotations

import sys
from contextlib import contextmanager
from pathlib import Path
from typing import TextIO

import numpy as np

from drivers.frames import FLAG_ERROR_FRAME, FLAG_EXTENDED_ID, FLAG_REMOTE_FRAME
from hil.log.mcapio import LogError, read_log
from hil.log.record import FIELDS
from hil.offline.outputs import check_output

CAN_ERR_FLAG = 0x20000000


@contextmanager
def _open_out(out: str | Path):
    if str(out) == "-":
        yield sys.stdout
        return
    try:
        f = open(out, "w", newline="")  # noqa: SIM115 - closed below
    except OSError as err:
        raise LogError(f"--out {out}: cannot write ({err.strerror})") from None
    with f:
        yield f


def candump_line(t_ns: int, can_id: int, data: bytes, direction: int, flags: int, channel: str) -> str:
    if flags & FLAG_ERROR_FRAME:
        ident = f"{CAN_ERR_FLAG | (can_id & 0x1FFFFFFF):08X}"
    elif can_id > 0x7FF or flags & FLAG_EXTENDED_ID:
        ident = f"{can_id & 0x1FFFFFFF:08X}"
    else:
        ident = f"{can_id:03X}"
    payload = f"R{len(data)}" if flags & FLAG_REMOTE_FRAME else data.hex().upper()
    suffix = "" if flags & FLAG_ERROR_FRAME else (" T" if direction else " R")
    stamp = f"{t_ns // 1_000_000_000}.{t_ns % 1_000_000_000 // 1000:06d}"
    return f"({stamp}) {channel} {ident}#{payload}{suffix}\n"


def _write_candump(frames: np.ndarray, f: TextIO, channel: str) -> int:
    lines = [
        candump_line(t, cid, bytes(d[:n]), dr, fl, channel)
        for t, cid, n, dr, fl, d in zip(frames["t_ns"].tolist(), frames["can_id"].tolist(),
                                        frames["dlc"].tolist(), frames["direction"].tolist(),
                                        frames["flags"].tolist(), frames["data"], strict=True)
    ]
    f.writelines(lines)
    return len(lines)


def csv_columns() -> list[str]:
    """Every record field flattened: arrays become name_0, name_1, ..."""
    cols = []
    for name, _typ, n in FIELDS:
        cols += [f"{name}_{i}" for i in range(n)] if n > 1 else [name]
    return cols


def _write_csv(records: np.ndarray, f: TextIO) -> int:
    fmts, blocks = [], []
    for name, typ, n in FIELDS:
        col = records[name].reshape(len(records), n)
        fmt = {"f8": "%.17g", "f4": "%.9g"}.get(typ, "%d")
        fmts += [fmt] * n
        blocks.append(col.astype(np.float64) if typ[0] == "f" else col.astype(np.int64))
    f.write(",".join(csv_columns()) + "\n")
    if len(records):
        table = np.empty((len(records), len(fmts)), dtype=object)
        i = 0
        for b in blocks:
            table[:, i:i + b.shape[1]] = b
            i += b.shape[1]
        np.savetxt(f, table, fmt=fmts, delimiter=",")
    return len(records)


def export_log(path: str | Path, fmt: str, out: str | Path, channel: str = "can0") -> int:
    """Write `fmt` ("candump" or "csv") of the log at `path` to `out` ("-" = stdout); rows written."""
    if fmt not in ("candump", "csv"):
        raise LogError(f"--format {fmt}: must be candump or csv")
    if str(out) != "-":
        check_output(out, path)
    log = read_log(path)
    with _open_out(out) as f:
        if fmt == "candump":
            return _write_candump(log.frames, f, channel)
        return _write_csv(log.records, f)


