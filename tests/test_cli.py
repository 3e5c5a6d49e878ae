"""`hil` (hil/cli.py): the command line as a user meets it (issue 18): real `hil` processes (the
console script and `python -m hil`), real logs, real signals and pipes. Exit codes, output
formats, null metrics."""

from __future__ import annotations

import json
import os
import pty
import re
import select
import signal
import socket
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest

from hil import cli

HIL = str(Path(sys.executable).with_name("hil"))  # the console script of this venv


def hil(*args: str, cwd: Path | None = None, env: dict | None = None, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([HIL, *args], capture_output=True, text=True, cwd=cwd, timeout=600,
                          env=None if env is None else {**os.environ, **env}, **kw)


def one_line(err: str) -> str:
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    return err.strip()


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    """A 3 s PID run (1 s of tracking) and a 1.5 s DTSMNAC run (the approach only, no tracking)
    written into a folder that does not exist yet, under the current directory."""
    cwd = tmp_path_factory.mktemp("cli")
    out = {"cwd": cwd}
    for name, args in (("pid", ["--controller", "pid", "--duration", "3"]), ("short", ["--duration", "1.5"])):
        r = hil("run", "--no-progress", *args, "--log", f"new/sub/{name}.mcap", cwd=cwd)
        assert r.returncode == 0, r.stderr
        out[name] = cwd / "new" / "sub" / f"{name}.mcap"
        out[name + "_stdout"] = r.stdout
    return out


# --- the basics ------------------------------------------------------------------------------

def test_bare_hil_lists_every_command_and_exits_2():
    r = hil()
    assert r.returncode == 2
    for c in cli.COMMANDS:
        assert f"    {c.name} " in r.stdout, c.name


@pytest.mark.parametrize("argv", [[HIL], [sys.executable, "-m", "hil"]], ids=["hil", "python -m hil"])
def test_version(argv):
    r = subprocess.run([*argv, "--version"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == f"hil {version('sr800-hil')}"


def test_every_flag_has_help_and_the_config_shorthands_show_their_default():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, p in sub.choices.items():
        for action in p._actions:
            if action.option_strings and action.dest != "help":
                assert action.help, f"hil {name} {action.option_strings[0]} has no help"
    shown = {("run", "--duration"): "default 30.0", ("run", "--pacing"): "default lockstep",
             ("run", "--bus"): "default sr800sim:sr800", ("run", "--log"): "default logs/",
             ("run", "--controller"): "default dtsmnac", ("inspect", "--json"): "default: a table",
             ("plot", "--out"): "default: LOG", ("export", "--out"): "default: LOG",
             ("recover", "--out"): "default: LOG-recovered", ("compare", "--out"): "default: none",
             ("vcan", "--timeout"): "default 3600"}
    for (name, flag), text in shown.items():
        action = next(a for a in sub.choices[name]._actions if flag in a.option_strings)
        assert text in action.help % {"default": action.default}, (name, flag, action.help)


def test_vcan_help_and_no_command():
    r = hil("vcan", "--help")
    assert r.returncode == 0 and "--uml" in r.stdout and "--native" in r.stdout
    r = hil("vcan", "--uml")
    assert r.returncode == 2 and "no command given" in one_line(r.stderr)


# --- signals and pipes -------------------------------------------------------------------------

SITE_HOOK = '''
import os, sys, time
class Hold:
    """Holds the import of hil.cli until the test has sent its SIGINT."""
    def find_spec(self, name, path=None, target=None):
        if name == "hil.cli":
            os.write(int(os.environ["CLI18_READY_FD"]), b"ready")
            time.sleep(60)
        return None
sys.meta_path.insert(0, Hold())
'''


def _sigint_default() -> None:
    """A terminal's SIGINT, also where this test runs as a background job (which inherits it
    ignored, and hil rightly keeps an inherited ignore)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("argv", [[HIL, "inspect", "x.mcap"], [sys.executable, "-m", "hil", "--version"]],
                         ids=["hil", "python -m hil"])
def test_sigint_while_the_cli_loads_exits_130_in_one_line(tmp_path, argv):
    """The SIGINT lands while hil.cli is being imported (a meta-path hook holds that import
    and says when it is there): one line, exit 130, no traceback."""
    (tmp_path / "sitecustomize.py").write_text(SITE_HOOK)
    r_fd, w_fd = os.pipe()
    env = {**os.environ, "PYTHONPATH": str(tmp_path), "CLI18_READY_FD": str(w_fd)}
    proc = subprocess.Popen(argv, env=env, pass_fds=(w_fd,), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=_sigint_default)
    os.close(w_fd)
    assert os.read(r_fd, 5) == b"ready"
    os.close(r_fd)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and out == ""
    assert one_line(err) == "hil: interrupted (SIGINT) while starting; nothing was done"


@pytest.mark.parametrize("args", [["inspect", "{pid}"], ["inspect", "{pid}", "{short}"],
                                  ["compare", "{pid}", "{short}", "--json"]])
def test_a_closed_stdout_ends_quietly(logs, args):
    r_fd, w_fd = os.pipe()
    os.close(r_fd)  # the reader is gone before the first byte: every write meets EPIPE
    argv = [a.format(pid=logs["pid"], short=logs["short"]) for a in args]
    r = subprocess.run([HIL, *argv], stdout=w_fd, stderr=subprocess.PIPE, text=True, timeout=120)
    os.close(w_fd)
    assert r.returncode == 128 + signal.SIGPIPE and r.stderr == ""


# --- hil run: summary, progress, errors ------------------------------------------------------

def test_run_summary_names_the_log_once_labels_joints_and_says_lockstep_timing_is_not_real_time(logs):
    text = logs["pid_stdout"]
    assert text.count("new/sub/pid.mcap") == 1
    assert "RMS joint error         j1 " in text and "  j2 " in text and "max |torque|            j1 " in text
    for row in ("compute", "cycle jitter", "latency"):
        line = next(ln for ln in text.splitlines() if ln.startswith(row + " "))
        assert line.endswith("not a real-time figure)"), line


def test_a_run_without_tracking_cycles_has_null_metrics(logs):
    d = json.loads(hil("inspect", str(logs["short"]), "--json").stdout)
    assert d["tracking_cycles"] == 0
    for key in ("rms_cartesian_error_m", "max_cartesian_error_m", "rms_joint_error_rad",
                "iae_cartesian_error_m_s"):
        assert d[key] is None, key
    text = hil("inspect", str(logs["short"])).stdout
    assert "RMS Cartesian error     n/a   max n/a" in text and "0.00 µm" not in text


def test_progress_bar_shows_a_loading_line_and_an_eta_on_a_terminal(tmp_path):
    leader, follower = pty.openpty()
    proc = subprocess.Popen([HIL, "run", "--duration", "1", "--log", str(tmp_path / "p.mcap")],
                            stdout=subprocess.DEVNULL, stderr=follower, stdin=subprocess.DEVNULL)
    os.close(follower)
    seen = b""
    while True:
        ready, _, _ = select.select([leader], [], [], 120)
        try:
            chunk = os.read(leader, 4096) if ready else b""
        except OSError:  # the terminal closed with the process
            chunk = b""
        if not chunk:
            break
        seen += chunk
    assert proc.wait(60) == 0
    text = seen.decode()
    assert "hil run: loading (the first run on a machine compiles the loop" in text
    assert re.search(r"\] +\d+\.\d % +cycle \d+/1000  ETA +\d+ s", text), text


def test_log_in_a_missing_folder_outside_the_cwd_exits_2_naming_it(tmp_path):
    missing = Path(f"/nonexistent-cli18-{os.getpid()}")
    r = hil("run", "--duration", "1", "--log", str(missing / "x.mcap"), cwd=tmp_path)
    assert r.returncode == 2
    assert one_line(r.stderr).endswith(f"folder {missing} does not exist "
                                       "(hil run makes missing folders only under the current directory)")
    assert not missing.exists()


def _af_can() -> bool:
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
        return True
    except OSError:
        return False


@pytest.mark.skipif(_af_can(), reason="this kernel has CAN sockets: errno 97 cannot happen here")
def test_errno_97_points_to_hil_vcan_and_hil_doctor(tmp_path):
    r = hil("run", "--bus", "socketcan:vcan0", "--duration", "1", cwd=tmp_path)
    assert r.returncode == 2
    err = one_line(r.stderr)
    assert "[Errno 97]" in err and "hil vcan --uml" in err and "hil doctor" in err


def test_inside_uml_the_wide_supervision_is_laid_under_the_users_sets(monkeypatch):
    args = cli.build_parser().parse_args(["run", "--set", "loop.recv_timeout_s=0.5"])
    monkeypatch.setenv("HIL_VCAN", "uml")
    config, text = cli._load(args, ["bus.interface=virtual"])
    assert config.loop.recv_timeout_s == 0.5  # the user's own --set wins
    assert (config.loop.startup_timeout_s, config.protocol.consumer_heartbeat_ms,
            config.protocol.heartbeat_timeout_ms) == (60.0, 5000, 10000)
    assert "# --set loop.startup_timeout_s=60.0" in text
    embedded, _ = cli._load(args, [])  # the embedded emulator has no wall clock to widen
    assert embedded.loop.startup_timeout_s == 2.0
    monkeypatch.setenv("HIL_VCAN", "native")
    assert cli._load(args, ["bus.interface=virtual"])[0].loop.startup_timeout_s == 2.0


def test_hil_doctor_in_uml_says_it_widened_the_supervision():
    r = hil("doctor", "--bus", "virtual:cli18", env={"HIL_VCAN": "uml"})
    assert ("inside User-Mode Linux (HIL_VCAN=uml): wall-clock supervision widened by vcan-uml.yaml"
            in r.stderr)


UML_READY = os.geteuid() == 0 and Path("/usr/bin/linux.uml").exists()


@pytest.mark.skipif(not UML_READY, reason="hil vcan --uml needs root and Debian's user-mode-linux")
def test_hil_vcan_uml_runs_the_emulator_and_the_bridge_by_hand_in_lockstep_and_realtime(tmp_path):
    """What the README says to type, with no --set: both pacings run to their end inside UML.

    Between the runs the test waits as long as the drives watch for the last master (6 s, over
    vcan-uml.yaml's 5 s consumer heartbeat): until then the emulated arm stands still in time
    where the first run's safe stop left it, moving at ~0.4 rad/s, and the next run would take
    it as at rest (docs/vcan.md, "Two runs on one emulator")."""
    script = (f"{HIL} emulate --bus socketcan:vcan0 & sleep 8; "
              f"for p in lockstep realtime; do {HIL} run --bus socketcan:vcan0 --pacing $p --duration 2.5 "
              f"--log {tmp_path}/$p.mcap; echo $p=$?; sleep 6; done; kill %1; wait")
    r = hil("vcan", "--uml", "--timeout", "500", "--", "bash", "-c", script, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "lockstep=0" in r.stdout and "realtime=0" in r.stdout, r.stdout + r.stderr
    for pacing in ("lockstep", "realtime"):
        d = json.loads(hil("inspect", str(tmp_path / f"{pacing}.mcap"), "--json").stdout)
        assert (d["pacing"], d["exit_reason"], d["cycles"]) == (pacing, "done", 2500)


# --- the offline commands ---------------------------------------------------------------------

def test_inspect_several_logs_a_row_each_and_a_json_list(logs, tmp_path):
    r = hil("inspect", str(logs["pid"]), str(logs["short"]))
    assert r.returncode == 0
    lines = r.stdout.splitlines()
    assert lines[0].split()[:5] == ["log", "controller", "pacing", "cycles", "exit"] and len(lines) == 3
    assert lines[1].split()[1:5] == ["pid", "lockstep", "3000", "done"]
    assert lines[2].split()[1:8] == ["dtsmnac", "lockstep", "1500", "done", "n/a", "n/a", "n/a"]
    ds = json.loads(hil("inspect", str(logs["pid"]), str(logs["short"]), "--json").stdout)
    assert [d["controller"] for d in ds] == ["pid", "dtsmnac"]
    single = json.loads(hil("inspect", str(logs["pid"]), "--json").stdout)
    assert isinstance(single, dict) and single == ds[0]
    (tmp_path / "not.mcap").write_text("hello")
    r = hil("inspect", str(logs["pid"]), str(tmp_path / "not.mcap"), "--json")
    assert r.returncode == 2 and str(tmp_path / "not.mcap") in one_line(r.stderr)
    assert [d["controller"] for d in json.loads(r.stdout)] == ["pid"]  # the good one is still shown


def test_compare_three_logs_in_inspects_units_with_ratios_to_a(logs):
    a, b = str(logs["pid"]), str(logs["short"])
    d = json.loads(hil("compare", a, b, a, "--json").stdout)
    assert d["logs"] == ["a", "b", "c"]
    m = d["metrics"]["cycles"]
    assert (m["a"], m["b"], m["c"], m["ratio"], m["ratio_c"]) == (3000, 1500, 3000, 0.5, 1.0)
    rms = d["metrics"]["rms_cartesian_error_m"]
    assert rms["b"] is None and rms["ratio"] is None and rms["ratio_c"] == 1.0
    text = hil("compare", a, b, a).stdout
    row = next(ln for ln in text.splitlines() if ln.startswith("RMS Cartesian error"))
    assert row.split()[4:] == [f"{d['a']['rms_cartesian_error_m'] * 1e6:.4g}", "n/a",
                               f"{d['a']['rms_cartesian_error_m'] * 1e6:.4g}", "n/a", "1"]
    assert "[µm]" in row and "mm" not in text
    assert "compute p99.9 [µs] (lockstep: not real time)" in text
    r = hil("compare", a)
    assert r.returncode == 2 and "two or more logs" in one_line(r.stderr)


def test_recover_prints_a_summary_and_json_with_the_flag(logs, tmp_path):
    r = hil("recover", str(logs["pid"]), "--out", str(tmp_path / "r.mcap"))
    assert r.returncode == 0
    head = f"recovered {logs['pid']} -> {tmp_path / 'r.mcap'}\n  input was       complete"
    assert r.stdout.startswith(head)
    r = hil("recover", str(logs["pid"]), "--out", str(tmp_path / "r2.mcap"), "--json")
    d = json.loads(r.stdout)
    assert r.returncode == 0 and d["was_complete"] is True and d["cycles"] > 3000 and d["skipped"] == []


def test_json_output_is_strict_json_with_null_for_what_is_not_finite() -> None:
    """json.dumps would print Infinity or NaN (an energy overflowing over a damaged log's
    values), which jq and every strict reader refuse."""
    text = cli.to_json({"energy": [float("inf"), 2.5], "rms": float("nan"),
                        "nested": {"tv": (-float("inf"),)}, "cycles": 3, "exit_reason": "done"})

    def refuse(constant: str) -> None:
        raise AssertionError(constant)

    assert json.loads(text, parse_constant=refuse) == {
        "energy": [None, 2.5], "rms": None, "nested": {"tv": [None]}, "cycles": 3, "exit_reason": "done"}


# --- start-up, messages and the effective configuration (issue 29) ------------------------------

HEAVY = ("numpy", "can", "yaml", "mcap", "zstandard", "numba", "configs", "drivers", "controller",
         "matplotlib", "pyarrow", "importlib.metadata")


@pytest.mark.parametrize("flag", ["--version", "--help"])
def test_version_and_help_import_only_what_they_print(flag):
    """`python -X importtime` names every module imported: none of the project's libraries,
    configs or drivers (BENCHMARKS.md, "Start-up", has the times)."""
    r = subprocess.run([sys.executable, "-X", "importtime", "-m", "hil", flag], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0 and r.stdout
    imported = {ln.split("|")[-1].strip() for ln in r.stderr.splitlines() if ln.startswith("import time:")}
    assert "hil.cli" in imported
    assert not [m for m in imported if m.split(".")[0] in HEAVY or m in HEAVY], sorted(imported)


def test_a_commands_help_still_shows_the_defaults():
    r = hil("run", "--help")
    assert r.returncode == 0 and "default 30.0" in r.stdout and "dtsmnac" in r.stdout


@pytest.mark.parametrize(("args", "says"), [
    (["run", "--bus", "vcan0"], "--bus 'vcan0': vcan0 is a channel, not a python-can interface: "
                                "expected INTERFACE:CHANNEL, e.g. --bus socketcan:vcan0"),
    (["run", "--bus", "nosuchbus"], "--bus takes INTERFACE:CHANNEL, e.g. socketcan:vcan0"),
    (["run", "--set", "safety.torque_limit_nm=500"],
     "config key 'safety.torque_limit_nm': expected a list [j1, j2], e.g. [500, 500], got 500"),
    (["run", "--set", "trajectory.centre_m=0.5"], "expected a list [x, y], e.g. [0.5, 0.5], got 0.5"),
    (["run", "--live", "99999"],
     "--live '99999': port 99999 is out of range (1-65535, or 0 for any free port)"),
    (["config", "--set", "plant.payload_kgs=1"], "(did you mean plant.payload_kg?)"),
])
def test_bad_input_names_the_fix_in_one_line(tmp_path, args, says):
    r = hil(*args, "--duration", "1", cwd=tmp_path) if args[0] == "run" else hil(*args, cwd=tmp_path)
    assert r.returncode == 2 and says in one_line(r.stderr), r.stderr
    assert not list(tmp_path.rglob("*.mcap"))


def test_a_spec_with_an_unclosed_brace_names_the_problem_and_where_it_opened(tmp_path):
    (tmp_path / "s.yaml").write_text("base: {loop.duration_s: 1\ngrid: {controller.kind: [pid]}\n")
    r = hil("sweep", "s.yaml", "--out", "out", cwd=tmp_path)
    err = one_line(r.stderr)
    assert r.returncode == 2 and "s.yaml: line 2, column 5 is not valid YAML: " in err
    assert "expected ',' or '}'" in err and "flow mapping that starts at line 1, column 7" in err


def test_a_misspelled_tune_space_key_gets_the_nearest_one(tmp_path):
    spec = (Path(__file__).resolve().parents[1] / "studies" / "tune.yaml").read_text()
    typo = spec.replace("controller.pid.bandwidth_hz:", "controller.pid.bandwith_hz:")
    (tmp_path / "t.yaml").write_text(typo)
    r = hil("tune", "t.yaml", "--out", "out", cwd=tmp_path)
    assert r.returncode == 2
    assert one_line(r.stderr).endswith("controller.pid.bandwith_hz is not a numeric config key "
                                       "(did you mean controller.pid.bandwidth_hz?)")


def test_hil_config_prints_a_profile_that_loads_back_to_the_same_config(tmp_path):
    from configs import load

    sets = ["plant.payload_kg=2.5", "controller.kind=pid", "safety.torque_limit_nm=[15, 8]",
            "trajectory.kind=eight", "loop.duration_s=1e-1"]
    r = hil("config", "--config", str(Path(cli.__file__).parents[1] / "configs" / "robot-can0.yaml"),
            *[a for s in sets for a in ("--set", s)], cwd=tmp_path)
    assert r.returncode == 0 and r.stderr == ""
    assert r.stdout.startswith("# effective configuration; profile: ")
    assert "# --set plant.payload_kg=2.5" in r.stdout
    (tmp_path / "profile.yaml").write_text(r.stdout)
    want = load(str(Path(cli.__file__).parents[1] / "configs" / "robot-can0.yaml"), sets)
    assert load(str(tmp_path / "profile.yaml"), []) == want
    again = hil("config", "--config", "profile.yaml", cwd=tmp_path)
    assert again.stdout.splitlines()[1:] == r.stdout.splitlines()[1 + len(sets):]  # header aside, the same
    r = hil("config", "--set", "loop.pacing=sometimes", cwd=tmp_path)
    assert r.returncode == 2 and "loop.pacing" in one_line(r.stderr)
