"""The run configuration: the YAML profiles in this directory and their typed, checked form.

The bottom layer of the project: it imports nothing of controller/, drivers/ or hil/, and
every one of them may read it. `load` lays a profile file and `--set KEY=VALUE` items over
default.yaml (the one place where values live) and returns a frozen `Config` whose sections
(configs/schema.py) each part receives on its own. Bad input of any kind — unknown key,
wrong type, out of range, colliding CAN ids, YAML that is not text or bursts into a huge
structure — is a `ConfigError` with one line naming the key.
"""

from __future__ import annotations

import copy
import typing
from collections.abc import Sequence
from dataclasses import fields
from functools import cache
from pathlib import Path
from typing import Any

import yaml

from configs import yaml12
from configs.build import ConfigError, build, check_relations, convert, merge, short, to_dict
from configs.files import read_regular
from configs.schema import CONTROLLERS, Config

__all__ = ["CONTROLLERS", "DEFAULT_PATH", "Config", "ConfigError", "defaults", "from_mapping", "get_dotted",
           "load", "override", "parse_set", "read_yaml", "read_yaml_file", "to_dict", "valid"]

DEFAULT_PATH = Path(__file__).resolve().parent / "default.yaml"
MAX_NODES = 100_000   # values in one YAML document, aliases expanded (an alias bomb stops here)
MAX_DEPTH = 32


def read_yaml(text: bytes | str, where: str) -> Any:
    """One YAML document (safe loader, YAML 1.2 numbers), bounded in size once expanded."""
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError:
            raise ConfigError(f"{where}: not UTF-8 text") from None
    try:
        data = yaml12.load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f"{where}: {_yaml_problem(err)}") from None
    except RecursionError:
        raise ConfigError(f"{where}: nested too deeply") from None
    except ValueError:   # PyYAML's int() of a number past Python's 4300 digits
        raise ConfigError(f"{where}: a number too long to read") from None
    _bounded(data, where)
    return data


def _yaml_problem(err: yaml.YAMLError) -> str:
    """PyYAML's error in one line: where, what, and what it was inside of (an unclosed `{` is
    named where it opened), e.g. "line 2, column 5 is not valid YAML: expected ',' or '}', but
    got ':' (while parsing a flow mapping that starts at line 1, column 7)"."""
    mark = getattr(err, "problem_mark", None)
    at = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "the document"
    problem = " ".join(str(getattr(err, "problem", None) or "").split())
    text = f"{at} is not valid YAML" + (f": {problem}" if problem else "")
    context, start = getattr(err, "context", None), getattr(err, "context_mark", None)
    if context:
        text += f" ({' '.join(str(context).split())}"
        if start is not None and (mark is None or (start.line, start.column) != (mark.line, mark.column)):
            text += f" that starts at line {start.line + 1}, column {start.column + 1}"
        text += ")"
    return text


def _bounded(data: Any, where: str) -> None:
    """Walk the document as a reader of it would, aliases expanded: refuse it past MAX_NODES
    values or MAX_DEPTH levels (a recursive alias has no end)."""
    budget = [MAX_NODES]

    def walk(node: Any, depth: int) -> None:
        budget[0] -= 1
        if budget[0] < 0:
            raise ConfigError(f"{where}: more than {MAX_NODES} values once its aliases are expanded")
        if depth > MAX_DEPTH:
            raise ConfigError(f"{where}: nested more than {MAX_DEPTH} levels (a recursive alias?)")
        if isinstance(node, dict):
            for k, v in node.items():
                walk(k, depth + 1)
                walk(v, depth + 1)
        elif isinstance(node, list):
            for v in node:
                walk(v, depth + 1)

    walk(data, 0)


def read_yaml_file(path: str | Path, where: str) -> Any:
    """The YAML document of a file named on the command line (a profile, a sweep or tune
    spec): a regular file of at most configs.files.MAX_BYTES, UTF-8, bounded once expanded."""
    return read_yaml(read_regular(path, where), where)


def _read_file(path: Path) -> dict[str, Any]:
    where = f"--config {path}"
    data = read_yaml_file(path, where)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: top level must be a mapping of keys")
    return data


@cache
def _defaults() -> dict[str, Any]:
    return _read_file(DEFAULT_PATH)


def defaults() -> dict[str, Any]:
    """default.yaml as a fresh mapping (every key, every default value)."""
    return copy.deepcopy(_defaults())


def parse_set(item: str) -> dict[str, Any]:
    """`a.b.c=VALUE` -> {'a': {'b': {'c': VALUE}}}, VALUE read as YAML (numbers, lists, null)."""
    key, sep, raw = item.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise ConfigError(f"--set {short(item)}: expected KEY=VALUE")
    try:
        value = read_yaml(raw, f"--set {key}") if raw.strip() else ""
    except ConfigError:
        raise ConfigError(f"--set {short(key)}: value {short(raw)} is not valid YAML") from None
    node: dict[str, Any] = {}
    root = node
    parts = key.split(".")
    for part in parts[:-1]:
        node[part] = {}
        node = node[part]
    node[parts[-1]] = value
    return root


def valid(dotted: str, value: Any) -> bool:
    """Whether `value` is one the schema allows for the key `dotted` (e.g. "loop.period_s"):
    a log's stored config may come from elsewhere, and its numbers size what its reader does."""
    cls: Any = Config
    *sections, name = dotted.split(".")
    try:
        for section in sections:
            cls = typing.get_type_hints(cls)[section]
        field = next(f for f in fields(cls) if f.name == name)
        convert(typing.get_type_hints(cls)[name], value, dotted, field.metadata.get("check"))
    except (ConfigError, KeyError, StopIteration, TypeError):
        return False
    return True


def get_dotted(d: Any, dotted: str, default: Any = None) -> Any:
    """d["a"]["b"] for "a.b" in a plain mapping, or `default` where a part is missing: the
    config a log stored may come from an older version."""
    for part in dotted.split("."):
        if not isinstance(d, dict) or part not in d:
            return default
        d = d[part]
    return d


def from_mapping(data: dict[str, Any]) -> Config:
    """A checked Config from a plain mapping laid over the defaults (e.g. a log's stored config)."""
    merged = defaults()
    merge(merged, data)
    config = build(Config, merged)
    check_relations(config)
    return config


def override(config: Config, values: dict[str, Any]) -> Config:
    """`config` with each dotted key of `values` set (as `--set` would), checked again."""
    merged = to_dict(config)
    for dotted, value in values.items():
        node: dict[str, Any] = {}
        root = node
        *parents, last = dotted.split(".")
        for part in parents:
            node[part] = {}
            node = node[part]
        node[last] = value
        merge(merged, root)
    return from_mapping(merged)


def load(path: str | Path | None = None, sets: Sequence[str] = ()) -> Config:
    """Defaults, then the profile file, then each `--set` in order; checked."""
    merged = defaults()
    if path is not None:
        merge(merged, _read_file(Path(path)))
    for item in sets:
        merge(merged, parse_set(item))
    config = build(Config, merged)
    check_relations(config)
    return config
