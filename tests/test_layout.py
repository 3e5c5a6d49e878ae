"""The one-way import rules of the layout (README, "Architecture in one page"), checked on
every import statement of the shipped packages, function-local ones included."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ("hil", "drivers", "controller", "numeric", "configs")

# (importing package, imported package): forbidden
FORBIDDEN = [
    ("controller", "hil"), ("controller", "drivers"),
    ("drivers", "hil"), ("drivers", "controller"),
    ("numeric", "hil"), ("numeric", "drivers"), ("numeric", "controller"),
    ("configs", "hil"), ("configs", "drivers"), ("configs", "controller"), ("configs", "numeric"),
    ("hil.log", "hil.runtime"), ("hil.log", "hil.offline"),
    ("hil.offline", "hil.runtime"),
    ("hil.runtime", "hil.offline"),
    # hil.sweep runs points through hil.runtime.run's API and reads them with hil.offline.summary
    # (SWEEP_MAY_IMPORT); only the CLI imports it.
    ("hil.log", "hil.sweep"), ("hil.offline", "hil.sweep"), ("hil.runtime", "hil.sweep"),
    ("configs", "hil.sweep"), ("hil.sweep", "hil.log"), ("hil.sweep", "controller"),
    # hil.live serves whatever channels it is given (hil.log.livefeed feeds it)
    ("hil.live", "hil.log"), ("hil.live", "hil.runtime"), ("hil.live", "hil.offline"),
    ("hil.live", "hil.sweep"), ("hil.live", "drivers"), ("hil.live", "controller"),
    # identification fits its own regressor (numeric.regressor) to the logs: never the
    # controllers' model nor the emulator's plant it is checked against
    ("hil.offline.identify", "controller"), ("hil.offline.identify", "drivers"),
    ("numeric.identification", "controller"), ("numeric.regressor", "controller"),
] + [(pkg, other) for pkg in SHIPPED for other in ("tools", "tests", "bench")]


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> set[str]:
    """Every module an import statement in `path` names (absolute, as written)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def within(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


MODULES = sorted(p for pkg in SHIPPED for p in (ROOT / pkg).rglob("*.py"))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_go_one_way(path: Path) -> None:
    me = module_name(path)
    broken = sorted(f"{me} imports {name}" for name in imports_of(path)
                    for src, dst in FORBIDDEN if within(me, src) and within(name, dst))
    assert not broken, broken


SWEEP_MAY_IMPORT = ("hil.sweep", "configs", "hil.runtime.run", "hil.offline.summary")


@pytest.mark.parametrize("path", sorted((ROOT / "hil" / "sweep").rglob("*.py")), ids=lambda p: p.name)
def test_the_sweep_uses_only_the_public_run_api(path: Path) -> None:
    ours = [n for n in imports_of(path) if any(within(n, pkg) for pkg in SHIPPED)]
    broken = sorted(n for n in ours
                    if not any(within(n, ok) or ok.startswith(n + ".") for ok in SWEEP_MAY_IMPORT))
    assert not broken, broken


def test_the_rule_checker_sees_a_broken_import(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from hil.runtime.loop import ControlLoop\n")
    assert any(within(n, "hil.runtime") for n in imports_of(bad))


# The loop works in SI units and CiA 402 states (drivers.hardware): statusword and controlword
# bits are the hardware interface's business, so hil/runtime never names them.
WIRE_WORDS = ("SW_", "CW_", "sw_is", "state_name")


def wire_words_used(path: Path) -> set[str]:
    """drivers.protocol's statusword/controlword names that `path` imports or reads."""
    tree = ast.parse(path.read_text(), str(path))
    aliases: set[str] = set()
    used: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            aliases.update(a.asname or a.name for a in node.names if a.name == "drivers.protocol")
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            if node.module == "drivers":
                aliases.update(a.asname or a.name for a in node.names if a.name == "protocol")
            elif node.module == "drivers.protocol":
                used.update(a.name for a in node.names if a.name.startswith(WIRE_WORDS))
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr.startswith(WIRE_WORDS):
            base = node.value
            name = ast.unparse(base)
            if name in aliases:
                used.add(node.attr)
    return used


RUNTIME = sorted((ROOT / "hil" / "runtime").rglob("*.py"))


@pytest.mark.parametrize("path", RUNTIME, ids=lambda p: str(p.relative_to(ROOT)))
def test_the_runtime_never_sees_statuswords_or_controlwords(path: Path) -> None:
    assert not wire_words_used(path), sorted(wire_words_used(path))


def test_the_wire_word_checker_sees_each_way_of_naming_them(tmp_path: Path) -> None:
    for source, found in [
        ("from drivers.protocol import SW_FAULT, JointScaling\n", {"SW_FAULT"}),
        ("from drivers import protocol as p\nx = p.CW_ENABLE_OPERATION\n", {"CW_ENABLE_OPERATION"}),
        ("import drivers.protocol\ny = drivers.protocol.sw_is(1, (2, 3))\n", {"sw_is"}),
        ("from drivers import protocol\nprotocol.state_name(0)\n", {"state_name"}),
        ("from drivers.protocol import JointScaling, ProtocolIds\n", set()),
    ]:
        bad = tmp_path / "mod.py"
        bad.write_text(source)
        assert wire_words_used(bad) == found, source
