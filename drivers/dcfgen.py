"""The DCF (CiA 306) of what the bridge configures in one drive for a config: the drive's
EDS (configs/sr800-drive.eds) with a ParameterValue on every object the bring-up writes (or,
with protocol.pdo_mapping=check, expects: the PDO mapping), and the node's
[DeviceComissioning]. A vendor's tool loads it to commission a drive by hand; the bridge's
own DCF reader (protocol.dcf) takes it back, every value agreeing with what it writes.

    python -m drivers.dcfgen --config C.yaml [--node N] --out F.dcf
"""

from __future__ import annotations

import argparse
import re

import configs
from configs import Config, ConfigError
from drivers.dcf import SHIPPED_EDS, bridge_objects
from drivers.dcffile import read_text
from drivers.genfile import emit

_SECTION = re.compile(r"^\[([0-9A-Fa-f]{4})(?:sub([0-9A-Fa-f]{1,2}))?\]\s*$")


def dcf_text(config: Config, node: int) -> str:
    """The DCF of drive `node` (one of protocol.nodes); ConfigError for another node."""
    nodes = config.protocol.nodes
    if node not in nodes:
        raise ConfigError(f"--node {node}: not one of protocol.nodes {list(nodes)}")
    joint = nodes.index(node)
    writes = bridge_objects(config, joint)
    lines = read_text(SHIPPED_EDS, str(SHIPPED_EDS)).splitlines()
    records = {int(m[1], 16) for m in map(_SECTION.match, lines) if m and m[2] is not None}
    out: list[str] = []
    current = None

    def close() -> None:
        """The value of the section just read, after its last key."""
        write = writes.get(current) if current is not None else None
        if write is None:
            return
        signed = write.kind.format in ("<b", "<h", "<i")
        value = str(write.value) if signed else f"0x{write.value:0{write.kind.size * 2}X}"
        at = len(out)
        while at and not out[at - 1].strip():
            at -= 1
        out.insert(at, f"ParameterValue={value}")

    for line in lines:
        if line.startswith("["):
            close()
            m = _SECTION.match(line)
            current = None
            if m and (m[2] is not None or int(m[1], 16) not in records):  # a sub, or a VAR
                current = (int(m[1], 16), int(m[2] or "0", 16))
        out.append(line)
    close()
    if out and out[-1].strip():
        out.append("")
    out += ["[DeviceComissioning]", f"NodeID={node}", f"NodeName={config.joints[joint].name}",
            f"Baudrate={config.bus.bitrate // 1000}", ""]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m drivers.dcfgen", description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", metavar="FILE")
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--node", type=int, metavar="N",
                        help="the drive's node id (default: protocol.nodes[0])")
    parser.add_argument("--out", metavar="PATH", help="write here (default: stdout)")
    args = parser.parse_args(argv)

    def make() -> str:
        config = configs.load(args.config, args.sets)
        return dcf_text(config, config.protocol.nodes[0] if args.node is None else args.node)

    return emit("dcfgen", make, args.out)


if __name__ == "__main__":
    raise SystemExit(main())
