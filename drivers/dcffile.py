"""EDS and DCF files (CiA 306) as their objects, read with configparser, not the `canopen`
package (a test-only dependency): section names are hex indices ("6071", "1A00sub2"); a
CompactSubObj stands for subs 1..N, kept as that one range, never spelled out. The file is
outside input, bounded before it is parsed: a regular file of at most MAX_BYTES, at most
MAX_SECTIONS sections, and CompactSubObj at most MAX_SUBS (CiA 306: sub-indices 1..0xFE);
anything past is one ConfigError line naming the file (`where`)."""

from __future__ import annotations

import configparser
from pathlib import Path

from configs import ConfigError
from configs.build import short
from configs.files import read_regular

MAX_BYTES = 4 << 20     # vendors' EDS files with every object described run to a few hundred KB
MAX_SECTIONS = 65_536   # an object dictionary has 65 536 indices; a real file names a few hundred
MAX_SUBS = 0xFE         # CiA 306: CompactSubObj names sub-indices 1..N, N at most 254

# CiA 301 data types by code: the integers (with their bits and signedness) and the strings.
TYPE_NAMES = {
    0x0002: "INTEGER8",
    0x0003: "INTEGER16",
    0x0004: "INTEGER32",
    0x0005: "UNSIGNED8",
    0x0006: "UNSIGNED16",
    0x0007: "UNSIGNED32",
    0x0009: "VISIBLE_STRING",
    0x000A: "OCTET_STRING",
}
BITS = {0x0002: 8, 0x0003: 16, 0x0004: 32, 0x0005: 8, 0x0006: 16, 0x0007: 32}
SIGNED = frozenset({0x0002, 0x0003, 0x0004})
READS = {"ro", "rw", "rwr", "rww", "const"}
WRITES = {"rw", "wo", "rwr", "rww"}


class Eds:
    """The objects of one EDS or DCF: (index, sub) -> its section's keys (lower case), in the
    file's order. `strict`: a section or key given twice is an error (a DCF, whose values are
    written in order), not the last one winning (vendors' EDS files do repeat themselves)."""

    def __init__(self, text: str, where: str, strict: bool = False) -> None:
        parser = configparser.RawConfigParser(strict=strict, interpolation=None)
        try:
            parser.read_string(text, where)
        except configparser.Error as err:
            raise ConfigError(f"{where}: not an EDS/DCF ({type(err).__name__})") from None
        if not parser.has_section("DeviceInfo") and not parser.has_section("deviceinfo"):
            raise ConfigError(f"{where}: not an EDS/DCF (no [DeviceInfo] section)")
        self.device = {
            k.lower(): v
            for k, v in (
                parser["DeviceInfo"] if parser.has_section("DeviceInfo") else parser["deviceinfo"]
            ).items()
        }
        named = {name.lower(): name for name in parser.sections()}
        # a DCF's node (CiA 306 spells the section "DeviceComissioning")
        self.commissioning = {k.lower(): v.strip() for k, v in parser[named["devicecomissioning"]].items()} \
            if "devicecomissioning" in named else {}
        if len(parser.sections()) > MAX_SECTIONS:
            raise ConfigError(f"{where}: more than {MAX_SECTIONS} sections (objects)")
        self.objects: dict[tuple[int, int], dict[str, str]] = {}
        self.compact: dict[int, tuple[int, dict[str, str]]] = {}   # index -> (N, keys of subs 1..N)
        for name in parser.sections():
            head, _, sub = name.lower().partition("sub")
            try:
                index = int(head, 16)
                sub_n = int(sub, 16) if sub else 0
            except ValueError:
                continue
            keys = {k.lower(): v.strip() for k, v in parser[name].items()}
            if sub or to_int(keys.get("objecttype"), 0x7) == 0x7:  # not the head of a record or array
                self.objects.setdefault((index, sub_n), keys)
            compact = to_int(keys.get("compactsubobj"), 0)
            if not 0 <= compact <= MAX_SUBS:  # type: ignore[operator]
                raise ConfigError(f"{where}: [{name[:40]}] CompactSubObj={short(compact)}: "
                                  f"expected 0..{MAX_SUBS} sub-indices (CiA 306)")
            if compact and index not in self.compact:
                self.compact[index] = (compact, keys)  # type: ignore[assignment]

    def variable(self, index: int, sub: int) -> dict[str, str] | None:
        """The object's keys; a VAR at sub 0 is its index's own section; a sub of a compact
        array or record, its head's."""
        keys = self.objects.get((index, sub))
        if keys is None and index in self.compact and 1 <= sub <= self.compact[index][0]:
            return self.compact[index][1]
        return keys


def to_int(text: str | None, default: int | None = None) -> int | None:
    try:
        return int(text, 0) if text else default
    except ValueError:
        return default


def read_text(path: str | Path, where: str) -> str:
    """The text of an EDS/DCF file, bounded (MAX_BYTES, a regular file); bytes that are not
    UTF-8 (a vendor's Latin-1 names) become U+FFFD: only the ASCII keys and values matter."""
    return read_regular(path, where, MAX_BYTES).decode("utf-8", errors="replace")
