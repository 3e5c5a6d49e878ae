"""README.md: every example command runs, as it is written (issue 18), so none drifts again.

The commands are the lines of the README's ```sh blocks, its ```python block, and the commands
in backticks of the numbered steps "Running on the real robot". Each one runs here unless it
is in SKIP with its reason (or needs User-Mode Linux where it cannot boot); a SKIP entry no
longer in the README fails the test. The rules, the only changes made to a command:

- `hil ...` runs in a fresh folder (the blocks' `logs/...` are relative to it), in the order of
  the README, with this venv's `hil` first on PATH; `.venv/bin/...` and `./scripts/...` run
  from the repository's root;
- short durations: a `hil run` without `--duration` gets `--set loop.duration_s=3` appended
  (its 30 s default would only take longer), and `./scripts/main` gets `--duration 3` (it hands
  its arguments to `hil run`); a log a command writes into the repository is removed after;
- a leading `sudo ` is dropped when the test already runs as root;
- every command must exit 0.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
UML_READY = os.geteuid() == 0 and Path("/usr/bin/linux.uml").exists()
VCAN0 = "needs SocketCAN vcan0 (tests/test_cli.py runs emulator and bridge by hand inside UML)"
ROBOT = "the real robot on can0"

SKIP = {
    "./scripts/test": "the whole suite and the vcan lane: CI's job, of which this test is a part",
    "sudo modprobe vcan && sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0":
        "root and a kernel with CAN",
    "sudo apt-get install -y can-utils": "installs system packages",
    ".venv/bin/hil emulate --bus socketcan:vcan0": VCAN0,
    ".venv/bin/hil run --bus socketcan:vcan0 --pacing realtime --duration 10": VCAN0,
    "candump -L vcan0": VCAN0,
    "sudo .venv/bin/hil vcan --uml -- .venv/bin/python -m pytest -m vcan tests/vcan":
        "the vcan lane itself (scripts/vcan-lane runs it)",
    ".venv/bin/hil vcan -- .venv/bin/python -m pytest -m vcan tests/vcan":
        "the vcan lane itself (scripts/vcan-lane)",
    "sudo ip link set can0 type can bitrate 1000000 restart-ms 100 && sudo ip link set can0 txqueuelen 100 "
    "&& sudo ip link set up can0": ROBOT,
    "hil doctor --bus socketcan:can0": ROBOT,
    "hil run --config configs/robot-can0.yaml --torque-off --duration 30": ROBOT,
    "hil plot LOG": ROBOT + " (LOG: the torque-off run's log)",
    "hil run --config configs/robot-can0.yaml --controller pid --duration 10": ROBOT,
    "hil run --config configs/robot-can0.yaml --controller pid --set trajectory.kind=excitation "
    "--duration 85": ROBOT + " (tests/test_excitation.py runs the profile's excitation on the emulator)",
    "hil identify LOG --out my-arm.yaml --validate STEP5LOG": ROBOT + " (LOG: the excitation run's log)",
    ".venv/bin/python -m bench.robustness":
        "the README's whole study (~730 runs, about an hour on 2 cores); tests/test_robustness.py runs "
        "the same code end to end on tiny specs and checks the README is the rendering of its JSON",
}
NEEDS_UML = {  # run where User-Mode Linux can boot (root, Debian's user-mode-linux), else skipped
    'sudo .venv/bin/hil vcan --uml -- bash -c ".venv/bin/hil emulate --bus socketcan:vcan0 & sleep 8; '
    '.venv/bin/hil run --bus socketcan:vcan0 --duration 2.5 --log logs/vcan.mcap; kill %1"',
}


def _strip_comment(line: str) -> str:
    """`cmd   # note` -> `cmd` (a # inside quotes is kept)."""
    quoted = None
    for i, ch in enumerate(line):
        if ch in "\"'" and quoted in (None, ch):
            quoted = None if quoted else ch
        elif ch == "#" and quoted is None and (i == 0 or line[i - 1].isspace()):
            return line[:i].rstrip()
    return line.rstrip()


def readme_commands() -> list[tuple[str, str]]:
    """(kind, command) in the README's order: kind "sh" or "python"."""
    found = []
    for lang, body in re.findall(r"^```(sh|python)\n(.*?)^```", README, flags=re.M | re.S):
        if lang == "python":
            found.append(("python", body))
            continue
        found += [("sh", c) for c in map(_strip_comment, body.splitlines()) if c]
    robot = README[README.index("## Running on the real robot"):]
    for step in re.findall(r"^\d+\. .*(?:\n   .*)*", robot, flags=re.M):
        found += [("sh", c) for c in re.findall(r"`((?:hil|sudo) [^`]+)`", step.replace("\n   ", " "))]
    return found


COMMANDS = readme_commands()


def test_every_readme_command_is_run_or_skipped_for_a_named_reason():
    sh = {c for kind, c in COMMANDS if kind == "sh"}
    assert not set(SKIP) - sh, f"SKIP lists commands the README no longer has: {set(SKIP) - sh}"
    assert sh >= NEEDS_UML
    assert len([c for c in sh if c.startswith("hil ")]) >= 10  # the extraction found the examples


def _shortened(cmd: str) -> str:
    if cmd.startswith("./scripts/main"):
        return cmd + " --duration 3"
    if cmd.startswith("hil run") and "--duration" not in cmd:
        return cmd + " --set loop.duration_s=3"
    return cmd


def _as_root(cmd: str) -> str:
    return cmd.removeprefix("sudo ") if os.geteuid() == 0 else cmd


def _repo_logs() -> set[Path]:
    return set((ROOT / "logs").glob("*.mcap")) if (ROOT / "logs").is_dir() else set()


def test_readme_commands_run_as_written(tmp_path):
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    before = _repo_logs()
    ran = 0
    try:
        for kind, cmd in COMMANDS:
            if kind == "python":
                r = subprocess.run([sys.executable, "-c", cmd], cwd=tmp_path, env=env, capture_output=True,
                                   text=True, timeout=600)
            elif cmd in SKIP or (cmd in NEEDS_UML and not UML_READY):
                continue
            else:
                in_repo = cmd.startswith(("./", ".venv/", "sudo ./", "sudo .venv/"))
                r = subprocess.run(["bash", "-c", _as_root(_shortened(cmd))], env=env, capture_output=True,
                                   cwd=ROOT if in_repo else tmp_path, text=True, timeout=900)
            assert r.returncode == 0, f"{cmd}\nexit {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
            assert "Traceback" not in r.stderr, cmd
            ran += 1
    finally:
        for log in _repo_logs() - before:  # what scripts/main and the UML example wrote into logs/
            log.unlink()
        shutil.rmtree(tmp_path / "cmp", ignore_errors=True)
    assert ran >= 13
    assert {p.name for p in (tmp_path / "logs").glob("*.mcap")} >= {"a.mcap", "b.mcap"}
