"""A sweep spec (YAML): the runs a sweep is made of, each one a list of `--set` strings.

    base: {loop.duration_s: 12}                          # every run (dotted keys, as --set)
    scenarios: {nominal: {}, heavy: {plant.payload_kg: 3}}   # named sets of keys: column `scenario`
    grid: {controller.kind: [pid, dtsmnac]}              # the full product: a column per key
    random:                                              # Monte Carlo: column `draw` + one per key
      draws: 20
      seed: 0                                            # of the draws themselves
      keys: {plant.payload_kg: {uniform: [0.5, 3]}, controller.kind: {choice: [pid, dtsmnac]}}
    seeds: [1, 2]                                        # faults.seed; or N for 1..N

The points are the product scenarios × grid × draws × seeds, in that order (seeds vary
fastest). Their number is computed from the axes' lengths and bounded (MAX_POINTS) before
any point, draw or seed list is made: a spec of 10⁹ points is one line, not a MemoryError.
Every point is validated by `configs.load` before anything runs, so a
typo is one line and exit 2, not 200 failed rows. Draws are made here, once, from
numpy's PCG64: the same spec gives the same points on every machine and executor.
"""

from __future__ import annotations

import hashlib
import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from configs import ConfigError, read_yaml_file, yaml12
from configs import load as load_config
from configs.build import SHORT_CHARS, short

TOP_KEYS = ("base", "scenarios", "grid", "random", "seeds")
RANDOM_KEYS = ("draws", "seed", "keys")
DISTRIBUTIONS = ("uniform", "loguniform", "normal", "integers", "choice")
# A sweep runs lockstep on the embedded emulator, logs where the executor says, quietly.
FIXED = ("bus", "realtime", "log.path", "loop.pacing", "loop.progress")
SEED_KEY = "faults.seed"
DOCUMENT_END = "...\n"  # what yaml.safe_dump ends a bare scalar with
# The most points (runs) a study may have: about two core-days of 12 s runs, and still a
# list of points, a journal and a table that fit in memory many times over.
MAX_POINTS = 100_000
MAX_LINE = 500  # characters of an error line


class SpecError(ConfigError):
    """A bad sweep spec: its message is the one line the user sees (exit 2). Names in it come
    from the spec (scenario and controller names, keys): a newline in one is written `\n`,
    and a line past MAX_LINE keeps its start and end."""

    def __init__(self, message: str) -> None:
        line = message.replace("\r", "\\r").replace("\n", "\\n")
        if len(line) > MAX_LINE:
            line = f"{line[:MAX_LINE // 2]} ... {line[-MAX_LINE // 2:]}"
        super().__init__(line)


@dataclass(frozen=True)
class Point:
    """One run of a sweep: its place, its labels (the table's key columns) and its settings."""

    index: int
    labels: dict[str, Any]
    sets: tuple[str, ...]

    @property
    def id(self) -> str:
        """Stable name of the settings: what a rerun recognises as already done."""
        return point_id(self.sets)


def point_id(sets: tuple[str, ...] | list[str]) -> str:
    return hashlib.sha256("\n".join(sets).encode()).hexdigest()[:16]


def set_text(key: str, value: Any) -> str:
    """`key=value` with the value as YAML text that configs reads back to the same value
    (floats by their shortest round-trip repr, strings quoted where YAML would misread them)."""
    text = _dump(value, allow_unicode=True)
    if isinstance(value, str) and (not text or yaml12.load(text) != value):
        text = _dump(value, allow_unicode=False, default_style='"')  # escapes, e.g. "\xA0"
    return f"{key}={text}"


def _dump(value: Any, **style: Any) -> str:
    text = yaml.safe_dump(value, default_flow_style=True, width=math.inf, **style)
    return text.removesuffix(DOCUMENT_END).strip()


def _mapping(value: Any, where: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict) or not all(isinstance(k, str) and k for k in value):
        raise SpecError(f"spec: {where}: expected a mapping of dotted config keys")
    for key in value:
        if key == SEED_KEY:
            raise SpecError(f"spec: {where}: {SEED_KEY} is set by `seeds`, not here")
        if any(key == f or key.startswith(f + ".") for f in FIXED):
            raise SpecError(f"spec: {where}: {key} cannot be swept (a sweep runs lockstep on the "
                            "embedded emulator and logs where it chooses)")
    return value


def _values(value: Any, where: str) -> list[Any]:
    if not isinstance(value, list) or not value:
        raise SpecError(f"spec: {where}: expected a non-empty list of values")
    return value


def number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SpecError(f"spec: {where}: expected a finite number, got {short(value)}")
    return float(value)


def _draw(rng: np.random.Generator, dist: Any, n: int, where: str) -> list[Any]:
    """n values of one key from its distribution {kind: params}."""
    if not isinstance(dist, dict) or len(dist) != 1 or next(iter(dist)) not in DISTRIBUTIONS:
        raise SpecError(f"spec: {where}: expected one of {{{', '.join(DISTRIBUTIONS)}: ...}}")
    kind, params = next(iter(dist.items()))
    if kind == "choice":
        options = _values(params, f"{where}.choice")
        return [options[i] for i in rng.integers(len(options), size=n)]
    if not isinstance(params, list) or len(params) != 2:
        raise SpecError(f"spec: {where}.{kind}: expected [a, b]")
    a, b = (number(p, f"{where}.{kind}") for p in params)
    if kind == "normal":
        if b < 0:
            raise SpecError(f"spec: {where}.normal: expected [mean, sigma >= 0]")
        return [float(v) for v in rng.normal(a, b, size=n)]
    if not a <= b or (kind == "loguniform" and a <= 0):
        raise SpecError(f"spec: {where}.{kind}: expected [low, high] with "
                        + ("0 < low <= high" if kind == "loguniform" else "low <= high"))
    if kind == "integers":
        if a != int(a) or b != int(b):
            raise SpecError(f"spec: {where}.integers: expected whole numbers")
        return [int(v) for v in rng.integers(int(a), int(b), size=n, endpoint=True)]
    if kind == "loguniform":
        return [float(v) for v in np.exp(rng.uniform(math.log(a), math.log(b), size=n))]
    return [float(v) for v in rng.uniform(a, b, size=n)]


def _random(spec: Any) -> tuple[int, int, dict[str, Any]]:
    """`random`'s (draws, seed, keys), checked but not drawn; (1, 0, {}) without it."""
    if spec is None:
        return 1, 0, {}
    if not isinstance(spec, dict) or set(spec) - set(RANDOM_KEYS) or "draws" not in spec:
        raise SpecError("spec: random: expected {draws: N, seed: S, keys: {KEY: DISTRIBUTION}}")
    n, seed = spec["draws"], spec.get("seed", 0)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise SpecError("spec: random.draws: expected a whole number >= 1")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SpecError("spec: random.seed: expected a whole number >= 0")
    keys = _mapping(spec.get("keys"), "random.keys")
    if not keys:
        raise SpecError("spec: random.keys: expected at least one key")
    return n, seed, keys


def _draws(n: int, seed: int, keys: dict[str, Any]) -> list[dict[str, Any]]:
    """One {key: value} per draw ([{}] without random keys)."""
    if not keys:
        return [{}]
    rng = np.random.default_rng(seed)
    columns = {key: _draw(rng, dist, n, f"random.keys.{key}") for key, dist in keys.items()}
    return [{key: columns[key][i] for key in keys} for i in range(n)]


def _seed_count(value: Any) -> int:
    """How many seeds `seeds` gives (1 without it), before any list of them is made."""
    if value is None:
        return 1
    if isinstance(value, int) and not isinstance(value, bool) and value >= 1:
        return value
    if (isinstance(value, list) and value
            and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in value)):
        if len(set(value)) != len(value):
            raise SpecError("spec: seeds: a seed is listed twice")
        return len(value)
    raise SpecError("spec: seeds: expected a list of whole numbers >= 0, or a count N (1..N)")


def _seeds(value: Any) -> list[int | None]:
    if value is None:
        return [None]
    return list(range(1, value + 1)) if isinstance(value, int) else list(value)


def _check_count(factors: dict[str, int]) -> None:
    """SpecError naming the longest key when the product of `factors` (key -> its length)
    passes MAX_POINTS. Python's integers: 10⁹ × 10⁹ is exact, never a wrap."""
    total = math.prod(factors.values())
    if total > MAX_POINTS:
        key = max(factors, key=lambda k: factors[k])
        shape = " × ".join(f"{k} {n}" for k, n in factors.items() if n > 1)
        raise SpecError(f"spec: {key}: {total} points ({shape}), more than the {MAX_POINTS} a sweep may have")


def expand(spec: Any) -> list[Point]:
    """Every point of a spec (already parsed YAML), validated against the config."""
    if not isinstance(spec, dict):
        raise SpecError("spec: top level must be a mapping (base, scenarios, grid, random, seeds)")
    unknown = [str(k) for k in spec if k not in TOP_KEYS]
    if unknown:
        raise SpecError(f"spec: unknown key {short(unknown[0])} (expected {', '.join(TOP_KEYS)})")
    base = _mapping(spec.get("base"), "base")
    scenarios = spec.get("scenarios")
    if scenarios is not None and (not isinstance(scenarios, dict) or not scenarios
                                  or not all(isinstance(k, str) and k for k in scenarios)):
        raise SpecError("spec: scenarios: expected a mapping of names to {KEY: VALUE}")
    named = {name: _mapping(keys, f"scenarios.{name}") for name, keys in (scenarios or {}).items()}
    grid = _mapping(spec.get("grid"), "grid")
    axes = [_values(v, f"grid.{k}") for k, v in grid.items()]
    n_draws, draw_seed, random_keys = _random(spec.get("random"))
    _check_count({"scenarios": max(len(named), 1),
                 **{f"grid.{k}": len(axis) for k, axis in zip(grid, axes, strict=True)},
                 "random.draws": n_draws, "seeds": _seed_count(spec.get("seeds"))})
    scenario_keys = {k for keys in named.values() for k in keys}
    twice = sorted((set(grid) & set(random_keys)) | ((set(grid) | set(random_keys)) & scenario_keys))
    if twice:
        raise SpecError(f"spec: {twice[0]} is swept twice (grid, random and scenarios must not share a key)")
    draws = _draws(n_draws, draw_seed, random_keys)
    seeds = _seeds(spec.get("seeds"))

    texts: dict[tuple[str, int], str] = {}

    def text(key: str, value: Any) -> str:
        """set_text, made once per value however many points share it (a value may be large)."""
        if (key, id(value)) not in texts:
            texts[key, id(value)] = set_text(key, value)
        return texts[key, id(value)]

    points: list[Point] = []
    combos = itertools.product(named.items() or [(None, {})], itertools.product(*axes),
                               enumerate(draws), seeds)
    for (name, keys), values, (draw, drawn), seed in combos:
        labels: dict[str, Any] = {}
        if name is not None:
            labels["scenario"] = name
        labels.update(zip(grid, values, strict=True))
        if random_keys:
            labels["draw"] = draw
            labels.update(drawn)
        if seed is not None:
            labels["seed"] = seed
        items = [*base.items(), *keys.items(), *zip(grid, values, strict=True), *drawn.items()]
        sets = [text(k, v) for k, v in items]
        if seed is not None:
            sets.append(set_text(SEED_KEY, seed))
        points.append(Point(len(points), labels, tuple(sets)))
    _validate(points)
    return points


def _validate(points: list[Point]) -> None:
    """load_config on each distinct point but for its seed (a whole number: always valid)."""
    seen: set[tuple[str, ...]] = set()
    for point in points:
        sets = tuple(s for s in point.sets if not s.startswith(SEED_KEY + "="))
        if sets in seen:
            continue
        seen.add(sets)
        try:
            load_config(None, list(sets))
        except ConfigError as err:
            where = ", ".join(f"{k}={_label(v)}" for k, v in point.labels.items()) or "base"
            raise SpecError(f"spec: point {point.index} ({where}): {err}") from None


def _label(value: Any) -> str:
    """A label's value in an error line: a name as written, anything else by its short repr."""
    if isinstance(value, str) and len(value) <= SHORT_CHARS and value.isprintable():
        return value
    return short(value)


def read_spec(path: str | Path) -> Any:
    """A spec file's parsed YAML (a sweep's or a tune's), read as `--config` reads a profile
    (a regular file, bounded in bytes and once expanded, UTF-8); SpecError if it cannot be."""
    try:
        return read_yaml_file(path, str(path))
    except ConfigError as err:
        raise SpecError(str(err)) from None


def load_spec(path: str | Path) -> list[Point]:
    """The points of a spec file; SpecError for anything wrong with it."""
    return expand(read_spec(path))
