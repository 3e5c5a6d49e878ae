"""The Python API as a script meets it (issue 29): `run(config)` draws its progress bar only
into a terminal, as `hil run` does, and a sweep on local workers started from a script
without the `if __name__ == "__main__":` guard says what happened and how to fix it."""

from __future__ import annotations

import os
import pty
import subprocess
import sys
from pathlib import Path

RUN = '''
import configs
from hil.runtime.run import run
summary = run(configs.load(None, ["loop.duration_s=1", "log.path=run.mcap"]))
print(summary["exit_code"], summary["log"])
'''

SWEEP = '''
from pathlib import Path
from hil.sweep.spec import expand
from hil.sweep.executors import make_executor
from hil.sweep.engine import run_sweep

{guard}
    points = expand({{"base": {{"loop.duration_s": 0.5}}, "grid": {{"controller.kind": ["pid", "dtsmnac"]}}}})
    result = run_sweep(points, Path("out"), make_executor(workers=2), progress=False)
    print(result.ran, "points ran")
'''


def _script(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "script.py"
    path.write_text(text)
    return path


def test_run_from_python_draws_no_bar_into_a_pipe(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, str(_script(tmp_path, RUN))], capture_output=True, text=True,
                       cwd=tmp_path, timeout=300)
    assert r.returncode == 0 and r.stdout.split()[0] == "0", r.stderr
    assert "\r" not in r.stderr and "ETA" not in r.stderr, r.stderr


def test_run_from_python_draws_the_bar_into_a_terminal(tmp_path: Path) -> None:
    script = _script(tmp_path, RUN.replace("loop.duration_s=1", "loop.duration_s=2"))
    pid, fd = pty.fork()
    if pid == 0:  # the child: stdin, stdout and stderr are the terminal
        os.chdir(tmp_path)
        os.execv(sys.executable, [sys.executable, str(script)])
    seen = b""
    while True:
        try:
            chunk = os.read(fd, 4096)
        except OSError:   # the terminal closed with the child
            break
        if not chunk:
            break
        seen += chunk
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0, seen
    assert b"ETA" in seen and b"\r[" in seen


def test_a_sweep_from_a_script_without_the_main_guard_names_the_fix(tmp_path: Path) -> None:
    text = SWEEP.format(guard="if True:  # no guard: the workers re-run this")
    r = subprocess.run([sys.executable, str(_script(tmp_path, text))], capture_output=True, text=True,
                       cwd=tmp_path, timeout=300)
    assert r.returncode == 1
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("hil.sweep.executor.ExecutorError: worker hil-sweep-")
    assert "could not start" in last
    assert 'put its top-level code under `if __name__ == "__main__":`' in last
    assert "died (exit code 1)" not in r.stderr and "bootstrapping phase" not in r.stderr, r.stderr
    assert "points ran" not in r.stdout


def test_the_same_sweep_under_the_guard_runs(tmp_path: Path) -> None:
    text = SWEEP.format(guard='if __name__ == "__main__":')
    r = subprocess.run([sys.executable, str(_script(tmp_path, text))], capture_output=True, text=True,
                       cwd=tmp_path, timeout=600)
    assert r.returncode == 0 and r.stdout.strip() == "2 points ran", r.stderr
