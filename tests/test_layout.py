"""The shipped packages' imports (hil, drivers, controller, numeric, configs): the one-way rules
of the layout (README, "Architecture in one page"), checked on every import statement,
function-local ones included."""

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
    # the writer process's code knows nothing of the loop's side that feeds it; the loop knows
    # the logger by its contract (hil.log.interface), which names no implementation
    ("hil.log.writer", "hil.log.logger"), ("hil.runtime.loop", "hil.log.logger"),
    ("hil.runtime.loop", "hil.log.writer"), ("hil.log.interface", "hil.log.logger"),
    ("hil.log.interface", "hil.log.writer"),
    ("hil.offline", "hil.runtime"),
    ("hil.runtime", "hil.offline"),
    # hil.sweep runs points through hil.runtime.run's API and reads them with hil.offline.summary
    # (SWEEP_MAY_IMPORT); only the CLI imports it.
    ("hil.log", "hil.sweep"), ("hil.offline", "hil.sweep"), ("hil.runtime", "hil.sweep"),
    ("configs", "hil.sweep"), ("hil.sweep", "hil.log"), ("hil.sweep", "controller"),
    # the executors implement hil.sweep.executor's contract; hil.sweep.executors picks one
    ("hil.sweep.executor", "hil.sweep.local"), ("hil.sweep.executor", "hil.sweep.cluster"),
    ("hil.sweep.executor", "hil.sweep.executors"),
    # hil.tune runs its trials on hil.sweep's engine; only the CLI imports it
    ("hil.tune", "hil.runtime"), ("hil.tune", "hil.log"), ("hil.tune", "hil.offline"),
    ("hil.tune", "hil.live"), ("hil.tune", "drivers"), ("hil.tune", "controller"),
    ("hil.runtime", "hil.tune"), ("hil.log", "hil.tune"), ("hil.offline", "hil.tune"),
    ("hil.sweep", "hil.tune"), ("hil.live", "hil.tune"),
    # hil.live serves whatever channels it is given (hil.log.livefeed feeds it)
    ("hil.live", "hil.log"), ("hil.live", "hil.runtime"), ("hil.live", "hil.offline"),
    ("hil.live", "hil.sweep"), ("hil.live", "drivers"), ("hil.live", "controller"),
    # the emulated drive spells CiA 402 on its own (drivers/sr800sim/power.py says why) and
    # raises its own errors (drivers/sr800sim/errors.py), not the config loader's
    ("drivers.sr800sim", "drivers.cia402"), ("drivers.sr800sim", "configs.build"),
    # so does the drive on the canopen package (drivers/peer402/profile.py), a third reader of
    # the standard: neither the master's profile and services nor the emulator's; the plant only
    ("drivers.peer402", "drivers.cia402"), ("drivers.peer402", "drivers.canopen_master"),
    ("drivers.peer402", "drivers.canopen_startup"), ("drivers.peer402", "drivers.hardware"),
    ("drivers.peer402", "drivers.sr800sim.power"), ("drivers.peer402", "drivers.sr800sim.drive"),
    ("drivers.peer402", "drivers.sr800sim.emulator"),
    # identification fits its own regressor (numeric.regressor) to the logs: never the
    # controllers' model nor the emulator's plant it is checked against
    ("hil.offline.identify", "controller"), ("hil.offline.identify", "drivers"),
    ("numeric.identification", "controller"), ("numeric.regressor", "controller"),
] + [(pkg, other) for pkg in SHIPPED for other in ("tools", "tests", "bench")] + [
    # which extra brings what (hil.extras) is read before any of the project is imported
    ("hil.extras", pkg) for pkg in SHIPPED] + [
    # the master's side never reaches into the emulator, nor into the drive on canopen
    (f"drivers.{m}", drive) for drive in ("drivers.sr800sim", "drivers.peer402")
    for m in ("protocol", "cia402", "canopen_master", "canopen_startup", "hardware", "encoder_gate")]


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



# Test modules import helpers (tests/closed_loop.py, drive_rig.py, hil_runs.py, ...), never each
# other: a rig shared from a test module is found only by who reads that module, and importing
# it runs that module a second time under another name.
TEST_MODULES = sorted((ROOT / "tests").rglob("test_*.py"))


def imported_test_modules(path: Path) -> list[str]:
    return sorted(n for n in imports_of(path) if any(part.startswith("test_") for part in n.split(".")))


@pytest.mark.parametrize("path", TEST_MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_test_module_imports_another(path: Path) -> None:
    assert imported_test_modules(path) == []


def test_every_test_module_has_its_own_basename() -> None:
    """tests/ has no __init__.py: pytest imports each test module by its basename, so a second
    module of the same name in another directory (tests/vcan/) fails the run's collection."""
    names = [p.name for p in TEST_MODULES]
    assert sorted({n for n in names if names.count(n) > 1}) == []


def test_the_test_import_checker_sees_each_way_of_importing_a_test_module(tmp_path: Path) -> None:
    for line in ("from tests.test_emulator import SYNC", "import tests.test_emulator",
                 "from tests import test_emulator", "from test_emulator import SYNC"):
        bad = tmp_path / "test_bad.py"
        bad.write_text(f"def f():\n    {line}\n")
        assert imported_test_modules(bad), line

# What the shipped packages may take from the mcap library: its documented API (mcap.dev's
# reference), never the helpers below it (stream_reader's, writer's module constants): they
# carry no promise from one release to the next, and the pin is open above.
MCAP_DOCUMENTED_MODULES = ("mcap.reader", "mcap.records", "mcap.opcode", "mcap.exceptions",
                           "mcap.well_known", "mcap.decoder", "mcap.summary")
MCAP_DOCUMENTED_NAMES = {
    "mcap", "mcap.data_stream", "mcap.data_stream.ReadDataStream", "mcap.writer", "mcap.writer.Writer",
    "mcap.writer.CompressionType", "mcap.writer.IndexType", "mcap.stream_reader",
    "mcap.stream_reader.StreamReader",
}


def documented_mcap(name: str) -> bool:
    return name in MCAP_DOCUMENTED_NAMES or any(within(name, m) for m in MCAP_DOCUMENTED_MODULES)


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_only_the_mcap_librarys_documented_api_is_used(path: Path) -> None:
    private = sorted(n for n in imports_of(path) if within(n, "mcap") and not documented_mcap(n))
    assert not private, private


# The loop works in SI units and CiA 402 states (drivers.cia402.Cia402State, as the hardware
# interface decodes them): statusword and controlword bits are the hardware interface's
# business, so hil/runtime names nothing of the profile but its states.
PROFILE = "drivers.cia402"
STATES = "Cia402State"


def wire_words_used(path: Path) -> set[str]:
    """drivers.cia402's statusword/controlword names that `path` imports or reads."""
    tree = ast.parse(path.read_text(), str(path))
    aliases: set[str] = set()
    used: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            aliases.update(a.asname or a.name for a in node.names if a.name == PROFILE)
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            if node.module == "drivers":
                aliases.update(a.asname or a.name for a in node.names if a.name == "cia402")
            elif node.module == PROFILE:
                used.update(a.name for a in node.names if a.name != STATES)
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr != STATES and ast.unparse(node.value) in aliases:
            used.add(node.attr)
    return used


RUNTIME = sorted((ROOT / "hil" / "runtime").rglob("*.py"))


@pytest.mark.parametrize("path", RUNTIME, ids=lambda p: str(p.relative_to(ROOT)))
def test_the_runtime_never_sees_statuswords_or_controlwords(path: Path) -> None:
    assert not wire_words_used(path), sorted(wire_words_used(path))


def test_the_wire_word_checker_sees_each_way_of_naming_them(tmp_path: Path) -> None:
    for source, found in [
        ("from drivers.cia402 import FAULT, Cia402State\n", {"FAULT"}),
        ("from drivers import cia402 as p\nx = p.CW_ENABLE_OPERATION\n", {"CW_ENABLE_OPERATION"}),
        ("import drivers.cia402\ny = drivers.cia402.state_of(1)\n", {"state_of"}),
        ("from drivers import cia402\ncia402.state_name(0)\n", {"state_name"}),
        ("from drivers import cia402\nx = cia402.Cia402State.FAULT\n", set()),
        ("from drivers.cia402 import Cia402State\nfrom drivers.protocol import JointScaling\n", set()),
    ]:
        bad = tmp_path / "mod.py"
        bad.write_text(source)
        assert wire_words_used(bad) == found, source


# CiA 402 is spelled in three places only: the master's profile, the emulated drive's own and
# the canopen-based drive's own.
PROFILE_WORDS = ("CW_", "SW_", "STATUSWORD", "MODE_")
PROFILE_HOMES = ("drivers.cia402", "drivers.sr800sim.power", "drivers.peer402.profile")


def profile_words_defined(path: Path) -> set[str]:
    """Module-level names of `path` that spell part of the CiA 402 profile."""
    names = set()
    for node in ast.parse(path.read_text(), str(path)).body:
        targets = node.targets if isinstance(node, ast.Assign) else [getattr(node, "target", None)]
        names.update(t.id for t in targets if isinstance(t, ast.Name) and t.id.startswith(PROFILE_WORDS))
    return names


@pytest.mark.parametrize("path", [p for p in MODULES if module_name(p) not in PROFILE_HOMES],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_cia402_is_spelled_in_its_three_homes_only(path: Path) -> None:
    assert not profile_words_defined(path), sorted(profile_words_defined(path))


def test_the_profile_checker_sees_a_second_spelling(tmp_path: Path) -> None:
    bad = tmp_path / "mod.py"
    bad.write_text("CW_SHUTDOWN = 6\nSW_FAULT: tuple = (0x4F, 8)\nSTATUSWORD = ()\nx = 1\n")
    assert profile_words_defined(bad) == {"CW_SHUTDOWN", "SW_FAULT", "STATUSWORD"}
    assert profile_words_defined(ROOT / "drivers" / "cia402.py") >= {"CW_SHUTDOWN", "STATUSWORD", "MODE_CST"}
