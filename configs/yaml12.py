"""YAML for config files and `--set` values: PyYAML's safe loader, with YAML 1.2 numbers.

PyYAML implements YAML 1.1, where `1e-5` (no dot) is a string, not a float. Nobody who
writes `phi: [1e-4, 1e-4]` means a string; YAML 1.2 and JSON read it as a number, and so
does this loader, everywhere a config is read (lists and mappings included).

Parsed by libyaml where PyYAML has it (its wheels do): the same documents, the same values,
a tenth of the pure-Python parser's time, which every `hil` command pays for the defaults
file at start-up. libyaml also refuses nesting past 1,000 levels with a YAMLError, where the
Python parser runs into a RecursionError.
"""

from __future__ import annotations

import re
from typing import Any

import yaml

_SafeLoader = yaml.CSafeLoader if yaml.__with_libyaml__ else yaml.SafeLoader
_SafeDumper = yaml.CSafeDumper if yaml.__with_libyaml__ else yaml.SafeDumper


class ConfigLoader(_SafeLoader):
    """A safe loader whose floats follow YAML 1.2 (exponent without a dot allowed)."""


ConfigLoader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers if tag != "tag:yaml.org,2002:float"]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
ConfigLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                  |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                  |[-+]?\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                  |[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+\.[0-9_]*
                  |[-+]?\.(?:inf|Inf|INF)
                  |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."),
)


def load(text: str) -> Any:
    """The document in `text`, as yaml.safe_load would give it but for YAML 1.2 floats."""
    return yaml.load(text, Loader=ConfigLoader)   # a safe loader: no arbitrary objects


def dump(data: Any) -> str:
    """`data` as a block-style YAML document in its own key order (yaml.safe_dump's output)."""
    return yaml.dump(data, Dumper=_SafeDumper, sort_keys=False)
