"""`hil doctor`: is this machine and its CAN interface ready for a 1 kHz loop, and which
drives answer on it (their identity, read by SDO once no other master was heard)?

Every check says what it saw and, when it is not ok, the command that fixes it. Nothing
here may crash on a missing file or tool: a doctor that dies on an odd machine is useless
exactly where it is needed. Where the doctor looks (the /sys root, `ip`, the AF_CAN
socket, the real-time probe) is injectable so tests can build a fake machine.
"""

from __future__ import annotations

import json
import os
import resource
import socket
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from configs import Config

ARPHRD_CAN = 280  # /sys/class/net/*/type of can and vcan netdevs
IFF_UP = 0x1
EMULATOR = "sr800sim"
# Probe in a child: real-time settings stick to the process that takes them, and the
# answer must come from the kernel (a limit can look fine and still be refused).
_RT_PROBE = (
    "import json, sys; sys.path.insert(0, sys.argv[2]); from hil.runtime.rtsetup import apply_realtime; "
    "from configs.schema import RealtimeConfig; "
    "r = apply_realtime(RealtimeConfig(sched_fifo=True, priority=int(sys.argv[1]), mlockall=True, "
    "cpu=None, gc_freeze=False, require=False)); print(json.dumps(r.as_dict()))"
)


@dataclass(frozen=True)
class Check:
    """One line of the doctor's answer: status is "ok", "warn" or "fail"."""

    name: str
    status: str
    detail: str
    fix: str = ""


def ip_link_details(channel: str) -> dict | None:
    """`ip -details -statistics -json link show CHANNEL`, None if ip is missing or fails."""
    try:
        out = subprocess.run(
            ["ip", "-details", "-statistics", "-json", "link", "show", channel],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout
        links = json.loads(out)
    except (OSError, subprocess.SubprocessError, ValueError):
        return None
    return links[0] if isinstance(links, list) and links and isinstance(links[0], dict) else None


def try_can_socket() -> str | None:
    """None when an AF_CAN raw socket can be created, else why not."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN"
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as err:
        return f"AF_CAN socket: errno {err.errno} ({err.strerror})"
    return None


def probe_rt_in_child(priority: int) -> dict[str, dict[str, Any]]:
    """apply_realtime's report for SCHED_FIFO + mlockall, taken in a throwaway process."""
    root = str(Path(__file__).resolve().parent.parent)
    try:
        out = subprocess.run(
            [sys.executable, "-c", _RT_PROBE, str(priority), root],
            capture_output=True,
            text=True,
            timeout=20,
            check=True,
        ).stdout
        return json.loads(out)
    except (OSError, subprocess.SubprocessError, ValueError) as err:
        why = {"ok": False, "detail": f"probe process failed: {err}"}
        return {"sched_fifo": why, "mlockall": why}


def listen_on(config: Config, interface: str, channel: str) -> dict[str, int]:
    """What of another master the bus carries (drivers.busowner.listen), heard on a bus of
    its own, opened and closed here; sends nothing. BusOpenError if it cannot be opened."""
    from drivers.bus import open_bus
    from drivers.busowner import listen, listen_window_s
    from drivers.protocol import ProtocolIds

    bus = open_bus(config, "master", interface, channel)
    try:
        return listen(bus, ProtocolIds.from_config(config.protocol),
                      listen_window_s(config.loop.period_s, config.protocol.producer_heartbeat_ms))
    finally:
        bus.shutdown()


DriveAnswer = tuple[int, "dict | str"]   # (node, its identity, or why it could not be read)


def read_identities(config: Config, interface: str, channel: str) -> list[DriveAnswer]:
    """Each drive's identity by SDO (drivers/identity.py), on a bus of its own, opened and
    closed here. BusOpenError if it cannot be opened."""
    from drivers.bus import open_bus
    from drivers.canopen_master import DriveLink, SdoError
    from drivers.identity import read_identity
    from drivers.protocol import ProtocolIds

    bus = open_bus(config, "master", interface, channel)
    try:
        link = DriveLink(bus, ProtocolIds.from_config(config.protocol))
        answers: list[DriveAnswer] = []
        for i, drive in enumerate(link.drives):
            try:
                answers.append((drive.node, read_identity(link, i)))
            except SdoError as err:
                answers.append((drive.node, str(err)))
        return answers
    finally:
        bus.shutdown()


@dataclass
class Probes:
    """Where the doctor looks; tests swap in a fake /sys tree and canned answers."""

    sys_root: Path = Path("/sys")
    uname_version: str = field(default_factory=lambda: os.uname().version)
    ip_link: Callable[[str], dict | None] = ip_link_details
    can_socket: Callable[[], str | None] = try_can_socket
    rt_probe: Callable[[int], dict[str, dict[str, Any]]] = probe_rt_in_child
    euid: int = field(default_factory=os.geteuid)
    memlock_limit: int = field(default_factory=lambda: resource.getrlimit(resource.RLIMIT_MEMLOCK)[0])
    rtprio_limit: int = field(default_factory=lambda: resource.getrlimit(resource.RLIMIT_RTPRIO)[0])
    kernels: Callable[[], str | None] = lambda: _aot_in_use()
    bus_listen: Callable[[Config, str, str], dict[str, int]] = listen_on
    bus_identity: Callable[[Config, str, str], list[DriveAnswer]] = read_identities


def _read(path: Path) -> str | None:
    try:
        return path.read_text().strip()
    except (OSError, UnicodeDecodeError):
        return None


def _int(text: str | None, base: int = 10) -> int | None:
    try:
        return int(text, base) if text is not None else None
    except ValueError:
        return None


def _cpu_list(text: str) -> set[int]:
    """Parse a kernel CPU list such as "1-3,6"."""
    cpus: set[int] = set()
    for part in text.split(","):
        lo, _, hi = part.strip().partition("-")
        if lo.isdigit() and (not hi or hi.isdigit()):
            cpus.update(range(int(lo), int(hi or lo) + 1))
    return cpus


def _limit(value: int) -> str:
    return "unlimited" if value == resource.RLIM_INFINITY else str(value)


def check_kernel(probes: Probes) -> Check:
    """PREEMPT_RT keeps wake-up latency in tens of µs; other kernels manage hundreds."""
    version = probes.uname_version
    fix = "boot a PREEMPT_RT kernel (Debian/Ubuntu: apt install linux-image-rt-amd64)"
    if _read(probes.sys_root / "kernel/realtime") == "1" or "PREEMPT_RT" in version:
        return Check("kernel", "ok", f"PREEMPT_RT ({version})")
    if "PREEMPT_DYNAMIC" in version:
        return Check(
            "kernel",
            "warn",
            f"PREEMPT_DYNAMIC, not PREEMPT_RT ({version}): expect 100 µs+ jitter",
            fix + ", or at least boot this one with preempt=full",
        )
    if "PREEMPT" in version.split():
        return Check("kernel", "warn", f"PREEMPT, not PREEMPT_RT ({version}): expect 100 µs+ jitter", fix)
    return Check("kernel", "fail", f"no kernel preemption ({version}): ms-scale latencies at 1 kHz", fix)


def _aot_in_use() -> str | None:
    from numeric.jit import aot_in_use

    return aot_in_use()


def check_compiled_kernels(probes: Probes) -> Check:
    """The ahead-of-time kernels spare every command numba's ~1 s of import and cache loads."""
    module = probes.kernels()
    if module is not None:
        return Check("kernels", "ok", f"ahead-of-time module numeric/{module}")
    return Check(
        "kernels",
        "warn",
        "no ahead-of-time module for these sources: numba compiles at start-up (~1 s a command)",
        "in a clone: .venv/bin/python -m numeric.aot (scripts/setup does this; it needs a C compiler); "
        "a pip install runs the kernels on numba's JIT, as here",
    )


def check_can_support(probes: Probes) -> Check:
    err = probes.can_socket()
    if err is None:
        return Check("can_support", "ok", "AF_CAN raw socket works")
    return Check(
        "can_support",
        "fail",
        f"{err}: the kernel has no SocketCAN (CONFIG_CAN, can_raw)",
        "sudo modprobe can can_raw (and your adapter's driver, or vcan)",
    )


def _up_fix(channel: str, kind: str, bitrate: int) -> str:
    if kind == "vcan":
        return f"sudo ip link set up {channel}"
    return f"sudo ip link set {channel} type can bitrate {bitrate} && sudo ip link set up {channel}"


def check_interface(probes: Probes, channel: str, bitrate: int) -> list[Check]:
    """Presence, kind, state, bit rate, error state and queue length of one netdev."""
    net = probes.sys_root / "class/net" / channel
    if not net.is_dir():
        fix = (
            f"sudo ip link add dev {channel} type vcan && sudo ip link set up {channel}"
            if channel.startswith("vcan")
            else f"plug in the adapter and load its driver, then {_up_fix(channel, 'can', bitrate)}"
        )
        return [Check("interface", "fail", f"{channel} not found", fix)]
    info = probes.ip_link(channel) or {}
    linkinfo = info.get("linkinfo") or {}
    data = linkinfo.get("info_data") or {}
    kind = linkinfo.get("info_kind")
    dev_type = _int(_read(net / "type"))
    if dev_type is not None and dev_type != ARPHRD_CAN:
        return [
            Check(
                "interface",
                "fail",
                f"{channel} is not a CAN interface (type {dev_type})",
                "pick the CAN netdev with --bus socketcan:CHANNEL (ip -details link show)",
            )
        ]
    kind = kind or ("can" if (net / "can_bittiming").is_dir() else None)
    checks = [
        Check(
            "interface",
            "ok" if kind else "warn",
            f"{channel} present, kind {kind or 'unknown (ip unavailable)'}"
            + (" (virtual: no bus timing, no error states)" if kind == "vcan" else ""),
            "" if kind else "install iproute2 for the details",
        )
    ]
    checks.append(_check_up(net, info, channel, kind or "can", bitrate))
    if kind != "vcan":
        checks.append(_check_bitrate(net, data, channel, bitrate))
        xstats = linkinfo.get("info_xstats") or {}
        checks.append(_check_errors(data, xstats, channel, _up_fix(channel, "can", bitrate)))
    checks.append(_check_txqueue(net, info, channel))
    return checks


def _check_up(net: Path, info: dict, channel: str, kind: str, bitrate: int) -> Check:
    state = (info.get("operstate") or _read(net / "operstate") or "").lower()
    flags = info.get("flags")
    up_flag = (
        ("UP" in flags) if isinstance(flags, list) else bool((_int(_read(net / "flags"), 16) or 0) & IFF_UP)
    )
    if state == "up" or (up_flag and state in ("unknown", "")):
        return Check("link_up", "ok", f"{channel} is up")
    return Check("link_up", "fail", f"{channel} is {state or 'down'}", _up_fix(channel, kind, bitrate))


def _check_bitrate(net: Path, data: dict, channel: str, bitrate: int) -> Check:
    actual = (data.get("bittiming") or {}).get("bitrate") or _int(_read(net / "can_bittiming/bitrate"))
    fix = (
        f"sudo ip link set {channel} down && sudo ip link set {channel} type can bitrate {bitrate}"
        f" && sudo ip link set up {channel}"
    )
    if actual is None:
        return Check("bitrate", "warn", f"bit rate of {channel} unknown (want {bitrate})", fix)
    if int(actual) != bitrate:
        return Check(
            "bitrate", "fail", f"{channel} runs at {actual} bit/s, config bus.bitrate is {bitrate}", fix
        )
    return Check("bitrate", "ok", f"{actual} bit/s = bus.bitrate")


def _check_errors(data: dict, xstats: dict, channel: str, up_fix: str) -> Check:
    state = data.get("state")
    berr = data.get("berr_counter") or {}
    counters = f"TEC {berr.get('tx', '?')} REC {berr.get('rx', '?')}" if berr else "no error counters"
    bus_off = int(xstats.get("bus_off") or 0)
    restart = int(data.get("restart_ms") or 0)
    fix = "check wiring, 120 Ω termination at both ends, and that every node uses the same bit rate"
    if not restart:
        fix += f"; auto-recover from bus-off: sudo ip link set {channel} type can restart-ms 100"
    detail = f"{state or 'state unknown'}, {counters}, bus-off {bus_off}x"
    if state == "STOPPED":
        return Check("error_state", "warn", detail + " (controller stopped: the link is down)", up_fix)
    if state == "BUS-OFF":
        return Check("error_state", "fail", detail, fix)
    if state in ("ERROR-PASSIVE", "ERROR-WARNING") or bus_off:
        return Check("error_state", "warn", detail, fix)
    if state is None:
        return Check("error_state", "warn", detail, "install iproute2 to read the controller state")
    return Check("error_state", "ok", detail)


def _check_txqueue(net: Path, info: dict, channel: str) -> Check:
    """python-can's send() raises ENOBUFS when the queue is full; CAN's default is 10."""
    qlen = info.get("txqlen")
    qlen = int(qlen) if isinstance(qlen, int) else _int(_read(net / "tx_queue_len"))
    fix = f"sudo ip link set {channel} txqueuelen 1000"
    if qlen is None:
        return Check("txqueuelen", "warn", f"txqueuelen of {channel} unknown", fix)
    if qlen <= 10:
        return Check(
            "txqueuelen", "warn", f"txqueuelen {qlen}: a burst fills it and send() fails (ENOBUFS)", fix
        )
    return Check("txqueuelen", "ok", f"txqueuelen {qlen}")


def check_permissions(probes: Probes, priority: int) -> list[Check]:
    """Try SCHED_FIFO and mlockall in a child; explain a refusal with the limits seen."""
    probe = probes.rt_probe(priority)
    limits = (
        f"euid {probes.euid}, RLIMIT_RTPRIO {_limit(probes.rtprio_limit)}, "
        f"RLIMIT_MEMLOCK {_limit(probes.memlock_limit)}"
    )
    checks = []
    for name, fix in (
        (
            "sched_fifo",
            f"run as root, or add '@realtime - rtprio {priority}' to /etc/security/limits.conf "
            "and join the group (containers: --cap-add SYS_NICE)",
        ),
        ("mlockall", "run as root, or add '@realtime - memlock unlimited' to /etc/security/limits.conf"),
    ):
        result = probe.get(name) or {"ok": False, "detail": "not probed"}
        ok = bool(result.get("ok"))
        detail = str(result.get("detail", ""))
        checks.append(Check(name, "ok", detail) if ok else Check(name, "fail", f"{detail} ({limits})", fix))
    return checks


def check_governor(probes: Probes) -> Check:
    """A scaling governor other than performance adds ms-scale frequency ramps."""
    files = sorted((probes.sys_root / "devices/system/cpu").glob("cpu[0-9]*/cpufreq/scaling_governor"))
    governors = {f.parent.parent.name: _read(f) for f in files}
    if not governors:
        return Check("cpu_governor", "ok", "no cpufreq (fixed clock or VM): nothing to set")
    slow = {cpu: g for cpu, g in governors.items() if g != "performance"}
    if not slow:
        return Check("cpu_governor", "ok", f"performance on {len(governors)} CPUs")
    listing = ", ".join(f"{cpu}: {g}" for cpu, g in sorted(slow.items()))
    return Check(
        "cpu_governor",
        "warn",
        listing,
        "sudo cpupower frequency-set -g performance "
        "(or: echo performance | sudo tee /sys/devices/system/cpu/cpu*/cpufreq/scaling_governor)",
    )


def check_isolation(probes: Probes, cpu: int | None) -> Check:
    """The loop's CPU should be isolated from the scheduler (isolcpus) and exist."""
    cpus = probes.sys_root / "devices/system/cpu"
    isolated_text = _read(cpus / "isolated")
    online = _cpu_list(_read(cpus / "online") or "")
    boot = "boot with isolcpus=N nohz_full=N rcu_nocbs=N and set realtime.cpu: N"
    if cpu is not None and online and cpu not in online:
        return Check(
            "isolated_cpus",
            "fail",
            f"realtime.cpu {cpu} is not online (online: {sorted(online)})",
            f"--set realtime.cpu={max(online)}",
        )
    if isolated_text is None:
        return Check("isolated_cpus", "warn", "cannot read devices/system/cpu/isolated", boot)
    isolated = _cpu_list(isolated_text)
    if not isolated:
        return Check(
            "isolated_cpus", "warn", "no isolated CPUs: the loop shares its CPU with everything", boot
        )
    if cpu is None:
        return Check(
            "isolated_cpus",
            "warn",
            f"isolated {sorted(isolated)} but realtime.cpu is null",
            f"--set realtime.cpu={min(isolated)}",
        )
    if cpu not in isolated:
        return Check(
            "isolated_cpus",
            "warn",
            f"realtime.cpu {cpu} is not among isolated {sorted(isolated)}",
            f"--set realtime.cpu={min(isolated)}",
        )
    return Check("isolated_cpus", "ok", f"realtime.cpu {cpu} is isolated")


def check_bus_free(probes: Probes, config: Config, interface: str, channel: str) -> Check:
    """The listen `hil run` does before it sends anything: is another master on the bus?"""
    from drivers.bus import BusOpenError
    from drivers.busowner import listen_window_s, verdict

    window = listen_window_s(config.loop.period_s, config.protocol.producer_heartbeat_ms)
    try:
        seen = probes.bus_listen(config, interface, channel)
    except BusOpenError as err:
        return Check("bus_free", "fail", str(err), "fix the lines above, then run the doctor again")
    line = verdict(seen, window)
    if line is None:
        return Check("bus_free", "ok", f"{interface}:{channel}: no other master heard in {window:.2f} s "
                                       "(nothing sent)")
    return Check("bus_free", "fail", line,
                 "stop the other master first (another hil run, a PLC, a CANopen tool); drives that a "
                 "master which died left NMT operational: power them off and on, or, sure that no master "
                 f"runs, cansend {channel} 000#8000 (NMT pre-operational, all nodes)")


def check_identity(probes: Probes, config: Config, interface: str, channel: str) -> list[Check]:
    """Each drive's identity read by SDO: vendor, product, revision, serial (0x1018), device
    name (0x1008) and software version (0x100A), an object the drive lacks printed absent."""
    from drivers.bus import BusOpenError
    from drivers.identity import describe

    try:
        answers = probes.bus_identity(config, interface, channel)
    except BusOpenError as err:
        return [Check("identity", "fail", str(err), "fix the lines above, then run the doctor again")]
    fix = ("is the drive powered and wired, its node id in protocol.nodes, its bit rate bus.bitrate, "
           "its SDO ids protocol.sdo_request_base / sdo_response_base?")
    return [Check(f"drive {node}", "ok", describe(answer)) if isinstance(answer, dict)
            else Check(f"drive {node}", "fail", answer, fix) for node, answer in answers]


def parse_bus(config: Config, bus_spec: str | None) -> tuple[str, str]:
    """INTERFACE:CHANNEL (or the config's bus.*) as (interface, channel)."""
    if not bus_spec:
        return config.bus.interface, str(config.bus.channel)
    interface, _, channel = bus_spec.partition(":")
    return interface, channel or str(config.bus.channel)


def run_doctor(config: Config, bus_spec: str | None, probes: Probes | None = None) -> list[Check]:
    """All checks for this config and bus, in the order a user fixes them."""
    probes = probes or Probes()
    interface, channel = parse_bus(config, bus_spec)
    rt = config.realtime
    checks = [check_kernel(probes)]
    if interface == EMULATOR:
        checks.append(Check("bus", "ok", f"{EMULATOR}: embedded emulator, nothing to check (its bus is "
                                         "the run's own: no other master can be on it)"))
        if bus_spec:
            checks.extend(check_identity(probes, config, interface, channel))
    elif interface == "socketcan":
        checks.append(check_can_support(probes))
        checks.extend(check_interface(probes, channel, config.bus.bitrate))
        if all(c.status != "fail" for c in checks[1:]):
            checks.append(check_bus_free(probes, config, interface, channel))
            if checks[-1].status == "ok":
                checks.extend(check_identity(probes, config, interface, channel))
    else:
        checks.append(
            Check(
                "bus",
                "warn",
                f"python-can interface {interface!r}: only socketcan is checked",
                "check the adapter with its vendor's tools",
            )
        )
        checks.append(check_bus_free(probes, config, interface, channel))
        if checks[-1].status == "ok":
            checks.extend(check_identity(probes, config, interface, channel))
    checks.extend(check_permissions(probes, rt.priority))
    checks.append(check_governor(probes))
    checks.append(check_isolation(probes, rt.cpu))
    checks.append(check_compiled_kernels(probes))
    return checks


def run_eds_check(config: Config, path: str) -> list[Check]:
    """`--eds FILE`: one check per object the bridge needs of the drive this EDS/DCF describes."""
    from hil.runtime.edscheck import check_eds, read_eds

    return [Check(*result) for result in check_eds(read_eds(path), path, config)]


def format_checks(checks: list[Check]) -> str:
    """Console text: one line per check, the fix indented under anything not ok."""
    lines = []
    for c in checks:
        lines.append(f"{c.status.upper():<4} {c.name:<13} {c.detail}")
        if c.fix and c.status != "ok":
            lines.append(f"{'':<18}fix: {c.fix}")
    worst = (
        "fail"
        if any(c.status == "fail" for c in checks)
        else ("warn" if any(c.status == "warn" for c in checks) else "ok")
    )
    lines.append(
        {"ok": "all checks passed", "warn": "usable, with warnings", "fail": "not ready: fix the FAIL lines"}[
            worst
        ]
    )
    return "\n".join(lines)
