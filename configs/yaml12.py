"""YAML for config files and `--set` values: PyYAML's safe loader, with YAML 1.2 numbers.

PyYAML implements YAML 1.1, where `1e-5` (no dot) is a string, not a float. Nobody who
writes `phi: [1e-4, 1e-4]` means a string; YAML 1.2 and JSON read it as a number, and so
does this loader, everywhere a config is read (lists and mappings included).
"""

from __future__ import annotations

import re
from typing import Any

import yaml


class ConfigLoader(yaml.SafeLoader):
    """yaml.SafeLoader whose floats follow YAML 1.2 (exponent without a dot allowed)."""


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
    return yaml.load(text, Loader=ConfigLoader)   # a SafeLoader: no arbitrary objects
