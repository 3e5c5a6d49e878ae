"""`hil recover`: rewrite an unfinished log (writer killed) as a complete, indexed MCAP.

Same schemas, channels, messages (file order, original timestamps and sequence numbers),
metadata and attachments, up to the last intact chunk; the torn tail is dropped. A summary
record marks the file as recovered, so `hil inspect` can still tell it was not a clean end.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from hil.log import channels, mcapio


def _default_compression(res: mcapio.WalkResult) -> str:
    meta = next((m for m in res.metadata if m.name == channels.METADATA_NAME), None)
    cfg = mcapio.decode_metadata(meta.metadata).get("config", {}) if meta else {}
    comp = cfg.get("log", {}).get("compression", "zstd") if isinstance(cfg, dict) else "zstd"
    return comp if comp in mcapio.COMPRESSIONS else "zstd"


def recover_log(path: str | Path, out: str | Path) -> dict[str, Any]:
    """Copy every intact record of `path` into a finished file at `out`; return what was copied.

    Raises mcapio.LogError when `path` is not an MCAP file or `out` is the input itself.
    """
    path, out = Path(path), Path(out)
    if out.exists() and out.resolve() == path.resolve():
        raise mcapio.LogError(f"--out {out}: must differ from the input log")
    res = mcapio.WalkResult()
    writer: mcapio.LogWriter | None = None
    ids: dict[int, int] = {}
    counts: dict[str, int] = {}
    try:
        for chunk in mcapio.walk(path, res):
            if writer is None:
                writer = mcapio.LogWriter(out, _default_compression(res))
                for m in res.metadata:
                    if m.name != channels.SUMMARY_NAME:
                        writer.mcap.add_metadata(m.name, m.metadata)
                for a in res.attachments:
                    writer.attachment(a.name, a.media_type, a.data, a.log_time)
            msgs = sorted((off, cid) for cid, offs in chunk.messages.items() for off in offs)
            for off, cid in msgs:
                if cid not in ids:
                    ids[cid] = _copy_channel(writer, res, cid)
                _, seq, log_time, pub = chunk.header(off)
                data = chunk.data[off:chunk.data_end(off)]
                writer.mcap.add_message(ids[cid], log_time, data, pub, seq)
                topic = res.channels[cid].topic
                counts[topic] = counts.get(topic, 0) + 1
        if writer is None:  # no chunk at all: still carry metadata and attachments over
            writer = mcapio.LogWriter(out, _default_compression(res))
            for m in res.metadata:
                writer.mcap.add_metadata(m.name, m.metadata)
            for a in res.attachments:
                writer.attachment(a.name, a.media_type, a.data, a.log_time)
        for cid in sorted(res.channels):
            if cid not in ids:
                ids[cid] = _copy_channel(writer, res, cid)
    except BaseException:
        if writer is not None:
            writer.finish()
        raise
    original = next((m for m in res.metadata if m.name == channels.SUMMARY_NAME), None)
    summary = dict(original.metadata) if original else {
        "exit_reason": "unknown (recovered from an unfinished log)",
        "records": str(counts.get(channels.CYCLE.topic, 0)),
    }
    summary["recovered_from"] = str(path)
    writer.finish(summary)
    size = os.path.getsize(path)
    return {
        "input": str(path),
        "output": str(out),
        "was_complete": res.complete,
        "stop_reason": res.stop_reason,
        "cycles": counts.get(channels.CYCLE.topic, 0),
        "messages": counts,
        "metadata_records": len([m for m in res.metadata if m.name != channels.SUMMARY_NAME]),
        "attachments": len(res.attachments),
        "bytes_in": size,
        "bytes_dropped": size - res.good_bytes,
        "bytes_out": os.path.getsize(out),
    }


def _copy_channel(writer: mcapio.LogWriter, res: mcapio.WalkResult, cid: int) -> int:
    ch = res.channels[cid]
    sch = res.schemas.get(ch.schema_id)
    sid = writer.mcap.register_schema(sch.name, sch.encoding, sch.data) if sch else 0
    return writer.mcap.register_channel(ch.topic, ch.message_encoding, sid, ch.metadata)
