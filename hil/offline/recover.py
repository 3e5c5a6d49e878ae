"""`hil recover`: rewrite an unfinished or damaged log as a complete, indexed MCAP.

Same schemas, channels, messages (file order, original timestamps and sequence numbers),
metadata and attachments, from every intact chunk: the torn tail is dropped and a damaged
chunk is passed over (and named), so what comes after it is kept too. A summary record
marks the file as recovered, so `hil inspect` can still tell it was not a clean end.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import warnings
from pathlib import Path
from typing import Any

from configs import get_dotted
from hil.log import channels, mcapio
from hil.offline.outputs import check_output


def _default_compression(res: mcapio.WalkResult) -> str:
    meta = next((m for m in res.metadata if m.name == channels.METADATA_NAME), None)
    cfg = mcapio.decode_metadata(meta.metadata).get("config", {}) if meta else {}
    comp = get_dotted(cfg, "log.compression", "zstd")
    return comp if isinstance(comp, str) and comp in mcapio.COMPRESSIONS else "zstd"


class _Copy:
    """The output file, opened at the first chunk (when the metadata before it is known)."""

    def __init__(self, out: Path, res: mcapio.WalkResult):
        self.writer = mcapio.LogWriter(out, _default_compression(res))
        self.ids: dict[int, int] = {}
        for m in res.metadata:
            if m.name != channels.SUMMARY_NAME:
                self.writer.mcap.add_metadata(m.name, m.metadata)
        for a in res.attachments:
            self.writer.attachment(a.name, a.media_type, a.data, a.log_time)

    def channel(self, res: mcapio.WalkResult, cid: int) -> int:
        if cid not in self.ids:
            ch = res.channels[cid]
            sch = res.schemas.get(ch.schema_id)
            sid = self.writer.mcap.register_schema(sch.name, sch.encoding, sch.data) if sch else 0
            self.ids[cid] = self.writer.mcap.register_channel(ch.topic, ch.message_encoding, sid, ch.metadata)
        return self.ids[cid]


def recover_log(path: str | Path, out: str | Path) -> dict[str, Any]:
    """Copy every intact record of `path` into a finished file at `out`; return what was copied.

    The copy is written beside `out` under a temporary name, read back as `hil inspect` reads
    it and only then renamed to `out`: whatever recover writes, inspect accepts, and a failure
    leaves nothing behind. Raises mcapio.LogError when `path` is not an MCAP file, holds
    nothing a bridge log is read by (an 8-byte prefix), or `out` is the input itself (the
    same file by any name: a hard or symbolic link too). What was passed over is in the
    result's "skipped" and reported as mcapio.PartialLogWarning.
    """
    path, out = Path(path), Path(out)
    check_output(out, path)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".part")
    os.close(fd)
    try:
        result = _copy(path, Path(tmp))
        log = _read_back(path, Path(tmp))
        os.replace(tmp, out)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    skipped = result["skipped"] + mcapio.short_of_summary(log.summary or {}, log.message_counts,
                                                           log.frame_count)
    result = {"input": result.pop("input"), "output": str(out), "cycles": len(log.records), **result,
              "skipped": skipped}
    mcapio.warn_partial(path, skipped, f"{result['chunks']} chunks: {result['cycles']} cycles in {out}")
    return result


def _read_back(path: Path, copy: Path) -> mcapio.LogData:
    """The copy as inspect reads it; LogError (naming `path`) if it is no bridge log: the
    input held nothing recoverable."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", mcapio.PartialLogWarning)
        try:
            return mcapio.read_log(copy, frames=False)
        except mcapio.LogError as err:
            why = str(err).removeprefix(f"{copy}: ")
            raise mcapio.LogError(f"{path}: nothing to recover in its {os.path.getsize(path)} bytes: "
                                  f"{why}") from None


def _copy(path: Path, out: Path) -> dict[str, Any]:
    """Every intact record of `path` into a finished MCAP at `out`: what was copied, skipped."""
    res = mcapio.WalkResult()
    copy: _Copy | None = None
    counts: dict[str, int] = {}
    orphans = 0
    try:
        for chunk in mcapio.walk(path, res):
            copy = copy or _Copy(out, res)
            msgs = sorted((off, cid) for cid, offs in chunk.messages.items() for off in offs)
            for off, cid in msgs:
                if cid not in res.channels:
                    orphans += 1
                    continue
                _, seq, log_time, pub = chunk.header(off)
                copy.writer.mcap.add_message(copy.channel(res, cid), log_time,
                                             chunk.data[off:chunk.data_end(off)], pub, seq)
                topic = res.channels[cid].topic
                counts[topic] = counts.get(topic, 0) + 1
        copy = copy or _Copy(out, res)  # no chunk at all: still carry metadata and attachments over
        for cid in sorted(res.channels):
            copy.channel(res, cid)
    except BaseException:
        if copy is not None:
            copy.writer.finish()
        raise
    skipped = list(res.skipped)
    if orphans:
        skipped.append(f"{orphans} messages of channels defined in no readable record skipped")
    original = next((m for m in res.metadata if m.name == channels.SUMMARY_NAME), None)
    summary = dict(original.metadata) if original else {
        "exit_reason": "unknown (recovered from an unfinished log)",
        "records": str(counts.get(channels.CYCLE.topic, 0)),
    }
    summary["recovered_from"] = str(path)
    if skipped:
        summary["recovery_skipped"] = json.dumps(skipped)
    size_out = copy.writer.finish(summary)
    size = os.path.getsize(path)
    return {
        "input": str(path),
        "was_complete": res.complete,
        "stop_reason": res.stop_reason,
        "skipped": skipped,
        "chunks": res.chunks,
        "messages": counts,
        "metadata_records": len([m for m in res.metadata if m.name != channels.SUMMARY_NAME]),
        "attachments": len(res.attachments),
        "bytes_in": size,
        "bytes_dropped": size - res.good_bytes,
        "bytes_out": size_out,
    }


def format_recover(r: dict[str, Any]) -> str:
    """`hil recover LOG`: what was copied where, and what was passed over."""
    state = "complete already" if r["was_complete"] else f"unfinished ({r['stop_reason'] or 'no end'})"
    lines = [
        f"recovered {r['input']} -> {r['output']}",
        f"  input was       {state}",
        f"  copied          {r['cycles']} cycles, {sum(r['messages'].values())} messages in "
        f"{r['chunks']} chunks, {r['metadata_records']} metadata records, {r['attachments']} attachments",
        f"  bytes           {r['bytes_in']} in, {r['bytes_dropped']} not readable, {r['bytes_out']} out",
    ]
    lines += [f"  skipped         {s}" for s in r["skipped"]] or ["  skipped         nothing"]
    return "\n".join(lines)
