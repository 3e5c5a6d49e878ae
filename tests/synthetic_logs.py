"""Synthetic cycle records with known errors and the bridge's MCAP log written from them
(hil/log/mcapio.py's LogWriter), finished or left torn. Shared by the tests of the offline
tools, of `hil export` and of `hil plot`."""

from __future__ import annotations

import numpy as np

from configs import load as load_config
from configs import to_dict
from hil.log import channels as ch
from hil.log.channels import METADATA_NAME
from hil.log.mcapio import LogWriter
from hil.log.record import CYCLE_DTYPE, FLAG_APPROACH

T0 = 0.001


def records(n: int, approach: int = 0, e=(0.01, -0.02), dxy=(0.003, 0.004)) -> np.ndarray:
    r = np.zeros(n, CYCLE_DTYPE)
    r["k"] = np.arange(n)
    r["t"] = r["k"] * T0
    r["e"] = e
    r["xy_ref"] = np.stack([np.cos(r["t"]), np.sin(r["t"])], axis=1)
    r["xy"] = r["xy_ref"] + dxy
    r["tau_cmd"] = np.stack([np.linspace(-3, 2, n), np.full(n, 1.5)], axis=1)
    r["compute_us"] = np.arange(n) % 100
    r["cycle_us"] = 1000.0
    r["bus_load"] = 0.5
    r["flags"][:approach] = FLAG_APPROACH
    r["e"][:approach] = (1.0, 1.0)  # huge approach error: must not count
    return r


def write_log(path, recs, frames=None, events=(), weights=None, summary=None, flush_every=0, config=None):
    cfg = to_dict(config or load_config())
    out = LogWriter(path, "zstd", 65536)
    out.add_standard_channels(ch.LogShape(0 if weights is None else weights.dtype["w"].shape[0], True))
    out.metadata(METADATA_NAME, {"config": cfg, "git_commit": "deadbee"})
    out.attachment("config.yaml", "application/yaml", b"loop: {}\n")
    step = flush_every or len(recs) or 1
    for i in range(0, len(recs), step):
        out.write(ch.CYCLE, recs[i:i + step])
        out.write(ch.JOINT_STATES, recs[i:i + step][::10], ["j1", "j2"])
        if flush_every:
            out.flush()
    if frames is not None:
        out.write(ch.FRAMES, frames, 0)
    out.write(ch.EVENTS, ch.event_slots(events))
    if weights is not None:
        out.write(ch.WEIGHTS, weights)
    if summary is None:
        out.mcap.flush()  # leave it unfinished: no summary, no footer
        out._file.close()
        return path
    out.finish(summary)
    return path
