"""hil/runtime/doctor.py against a fake machine: a /sys tree in tmp_path and canned probe answers."""

from __future__ import annotations

from pathlib import Path

import pytest

import configs
from hil.runtime.doctor import Check, Probes, format_checks, run_doctor

RT_OK = {
    "sched_fifo": {"ok": True, "detail": "SCHED_FIFO priority 80"},
    "mlockall": {"ok": True, "detail": "MCL_CURRENT|MCL_FUTURE"},
}
EPERM = {"ok": False, "detail": "EPERM: no CAP_SYS_NICE"}
IDENTITY = {"node": 1, "vendor_id": 0x1A2B, "product_code": 0x800, "revision": 0x10000, "serial_number": 7,
            "device_name": "SR-800 servo", "software_version": None}


def write(root: Path, rel: str, text: str) -> None:
    path = root / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text + "\n")


def can_link(
    kind: str = "can",
    state: str = "ERROR-ACTIVE",
    bitrate: int = 1_000_000,
    txqlen: int = 1000,
    up: bool = True,
    bus_off: int = 0,
) -> dict:
    """What `ip -details -statistics -json link show` says about a CAN netdev."""
    data = {
        "state": state,
        "restart_ms": 0,
        "berr_counter": {"tx": 0, "rx": 0},
        "bittiming": {"bitrate": bitrate, "sample_point": "0.875"},
    }
    return {
        "ifname": "can0",
        "flags": ["NOARP", "UP", "LOWER_UP"] if up else ["NOARP"],
        "operstate": "UP" if up else "DOWN",
        "txqlen": txqlen,
        "linkinfo": {
            "info_kind": kind,
            "info_data": data if kind == "can" else {},
            "info_xstats": {"bus_off": bus_off, "restarts": 0},
        },
    }


@pytest.fixture
def machine(tmp_path: Path):
    """A healthy RT machine with can0 and vcan0; tests break one thing at a time."""
    root = tmp_path / "sys"
    write(root, "kernel/realtime", "1")
    write(root, "devices/system/cpu/online", "0-3")
    write(root, "devices/system/cpu/isolated", "1")
    for cpu in range(4):
        write(root, f"devices/system/cpu/cpu{cpu}/cpufreq/scaling_governor", "performance")
    for dev, flags, state in (("can0", "0xc1", "up"), ("vcan0", "0xc1", "unknown")):
        write(root, f"class/net/{dev}/type", "280")
        write(root, f"class/net/{dev}/operstate", state)
        write(root, f"class/net/{dev}/flags", flags)
        write(root, f"class/net/{dev}/tx_queue_len", "1000")
    write(root, "class/net/eth0/type", "1")
    links = {"can0": can_link(), "vcan0": can_link(kind="vcan")}
    probes = Probes(
        sys_root=root,
        uname_version="#1 SMP PREEMPT_RT Thu",
        ip_link=links.get,
        can_socket=lambda: None,
        rt_probe=lambda _prio: RT_OK,
        euid=1000,
        memlock_limit=65536,
        rtprio_limit=0,
        kernels=lambda: "_aot_0123456789abcdef",
        bus_listen=lambda *_: {},
        bus_identity=lambda *_: [(1, IDENTITY), (2, "node 2: no SDO response to 0x1018:1 (3 tries)")],
    )
    return probes, links, root


def doctor(probes: Probes, bus_spec: str | None, **config) -> dict[str, Check]:
    checks = run_doctor(configs.from_mapping(config), bus_spec, probes)
    assert len({ch.name for ch in checks}) == len(checks)
    for ch in checks:
        assert ch.status in ("ok", "warn", "fail") and ch.detail
        assert ch.status == "ok" or ch.fix, ch
    return {ch.name: ch for ch in checks}


def test_healthy_can0_is_all_ok(machine) -> None:
    probes, _, _ = machine
    checks = doctor(probes, "socketcan:can0")
    assert {name: ch.status for name, ch in checks.items()} == {
        "kernel": "ok",
        "can_support": "ok",
        "interface": "ok",
        "link_up": "ok",
        "bitrate": "ok",
        "error_state": "ok",
        "txqueuelen": "ok",
        "bus_free": "ok",
        "drive 1": "ok",
        "drive 2": "fail",
        "sched_fifo": "ok",
        "mlockall": "ok",
        "cpu_governor": "ok",
        "isolated_cpus": "ok",
        "kernels": "ok",
    }
    assert checks["drive 1"].detail == ("vendor 0x00001A2B, product 0x00000800, revision 0x00010000, serial "
                                        "0x00000007, device name 'SR-800 servo', software version absent")
    assert checks["drive 2"].detail == "node 2: no SDO response to 0x1018:1 (3 tries)"
    assert "node id in protocol.nodes" in checks["drive 2"].fix


def test_a_drive_identity_is_read_only_once_no_other_master_was_heard(machine) -> None:
    probes, _, _ = machine
    probes.bus_listen = lambda *_: {"sync": 3}
    checks = doctor(probes, "socketcan:can0")
    assert checks["bus_free"].status == "fail" and "drive 1" not in checks


def test_emulator_has_nothing_to_check(machine) -> None:
    probes, _, _ = machine
    checks = doctor(probes, None)
    assert checks["bus"].status == "ok" and "nothing to check" in checks["bus"].detail
    assert "interface" not in checks and "can_support" not in checks


def test_vcan_skips_bus_timing(machine) -> None:
    probes, _, _ = machine
    checks = doctor(probes, "socketcan:vcan0")
    assert checks["interface"].status == "ok" and "vcan" in checks["interface"].detail
    assert checks["link_up"].status == "ok"
    assert "bitrate" not in checks and "error_state" not in checks


@pytest.mark.parametrize(
    ("version", "realtime", "status"),
    [
        ("#1 SMP PREEMPT_DYNAMIC Debian", None, "warn"),
        ("#1 SMP PREEMPT Tue", None, "warn"),
        ("#1 SMP Debian 6.1", None, "fail"),
        ("#1 SMP Debian 6.1", "1", "ok"),
    ],
)
def test_kernel(machine, version: str, realtime: str | None, status: str) -> None:
    probes, _, root = machine
    (root / "kernel/realtime").unlink()
    if realtime:
        write(root, "kernel/realtime", realtime)
    probes.uname_version = version
    check = doctor(probes, None)["kernel"]
    assert check.status == status
    assert status == "ok" or "PREEMPT_RT" in check.fix


def test_no_can_in_kernel_fails(machine) -> None:
    probes, _, _ = machine
    probes.can_socket = lambda: "AF_CAN socket: errno 97 (Address family not supported by protocol)"
    check = doctor(probes, "socketcan:can0")["can_support"]
    assert check.status == "fail" and "modprobe" in check.fix


def test_missing_interface_fails_with_the_create_command(machine) -> None:
    probes, _, _ = machine
    checks = doctor(probes, "socketcan:vcan1")
    assert checks["interface"].status == "fail"
    assert checks["interface"].fix == "sudo ip link add dev vcan1 type vcan && sudo ip link set up vcan1"
    assert "link_up" not in checks


def test_not_a_can_device_fails(machine) -> None:
    probes, _, _ = machine
    assert doctor(probes, "socketcan:eth0")["interface"].status == "fail"


def test_down_interface_fails_with_bitrate_and_up(machine) -> None:
    probes, links, root = machine
    links["can0"] = can_link(up=False, state="STOPPED")
    write(root, "class/net/can0/operstate", "down")
    checks = doctor(probes, "socketcan:can0")
    assert checks["link_up"].status == "fail"
    assert (
        checks["link_up"].fix == "sudo ip link set can0 type can bitrate 1000000 && sudo ip link set up can0"
    )
    assert checks["error_state"].status == "warn"


def test_wrong_bitrate_fails(machine) -> None:
    probes, links, _ = machine
    links["can0"] = can_link(bitrate=500_000)
    check = doctor(probes, "socketcan:can0")["bitrate"]
    assert check.status == "fail" and "500000" in check.detail and "bitrate 1000000" in check.fix
    assert doctor(probes, "socketcan:can0", bus={"bitrate": 500_000})["bitrate"].status == "ok"


def test_bitrate_from_sysfs_when_ip_is_missing(machine) -> None:
    probes, _, root = machine
    probes.ip_link = lambda _channel: None
    write(root, "class/net/can0/can_bittiming/bitrate", "1000000")
    checks = doctor(probes, "socketcan:can0")
    assert checks["bitrate"].status == "ok"
    assert checks["link_up"].status == "ok" and checks["txqueuelen"].status == "ok"
    assert checks["error_state"].status == "warn"


@pytest.mark.parametrize(
    ("state", "bus_off", "status"),
    [
        ("ERROR-ACTIVE", 0, "ok"),
        ("ERROR-ACTIVE", 2, "warn"),
        ("ERROR-WARNING", 0, "warn"),
        ("ERROR-PASSIVE", 0, "warn"),
        ("BUS-OFF", 1, "fail"),
    ],
)
def test_error_state(machine, state: str, bus_off: int, status: str) -> None:
    probes, links, _ = machine
    links["can0"] = can_link(state=state, bus_off=bus_off)
    check = doctor(probes, "socketcan:can0")["error_state"]
    assert check.status == status
    assert status == "ok" or "restart-ms" in check.fix


@pytest.mark.parametrize(("qlen", "status"), [(10, "warn"), (3, "warn"), (100, "ok")])
def test_txqueuelen(machine, qlen: int, status: str) -> None:
    probes, links, _ = machine
    links["can0"] = can_link(txqlen=qlen)
    check = doctor(probes, "socketcan:can0")["txqueuelen"]
    assert check.status == status
    assert status == "ok" or check.fix == "sudo ip link set can0 txqueuelen 1000"


def test_refused_realtime_fails_with_limits_and_fix(machine) -> None:
    probes, _, _ = machine
    probes.rt_probe = lambda _prio: {"sched_fifo": EPERM, "mlockall": {"ok": False, "detail": "ENOMEM"}}
    checks = doctor(probes, None)
    assert checks["sched_fifo"].status == "fail" and "RLIMIT_RTPRIO 0" in checks["sched_fifo"].detail
    assert "rtprio 80" in checks["sched_fifo"].fix
    assert checks["mlockall"].status == "fail" and "memlock" in checks["mlockall"].fix


def test_real_probe_answers_for_this_process(machine) -> None:
    """The default probe really runs apply_realtime in a child and reports both settings."""
    probes = Probes(sys_root=machine[0].sys_root)
    checks = doctor(probes, None)
    assert checks["sched_fifo"].status in ("ok", "fail")
    assert checks["mlockall"].status in ("ok", "fail")
    assert "probe process failed" not in checks["sched_fifo"].detail


def test_governor_powersave_warns(machine) -> None:
    probes, _, root = machine
    write(root, "devices/system/cpu/cpu2/cpufreq/scaling_governor", "powersave")
    check = doctor(probes, None)["cpu_governor"]
    assert check.status == "warn" and "cpu2: powersave" in check.detail and "performance" in check.fix


def test_no_cpufreq_is_fine(machine) -> None:
    probes, _, root = machine
    for f in root.glob("devices/system/cpu/cpu*/cpufreq/scaling_governor"):
        f.unlink()
    assert doctor(probes, None)["cpu_governor"].status == "ok"


@pytest.mark.parametrize(
    ("isolated", "cpu", "status"),
    [
        ("1", 1, "ok"),
        ("", 1, "warn"),
        ("2-3", 1, "warn"),
        ("1", None, "warn"),
        ("1", 7, "fail"),
    ],
)
def test_isolated_cpus(machine, isolated: str, cpu: int | None, status: str) -> None:
    probes, _, root = machine
    write(root, "devices/system/cpu/isolated", isolated)
    assert doctor(probes, None, realtime={"cpu": cpu})["isolated_cpus"].status == status


def test_empty_sys_root_never_crashes(tmp_path: Path) -> None:
    probes = Probes(
        sys_root=tmp_path,
        uname_version="",
        ip_link=lambda _c: None,
        can_socket=lambda: None,
        rt_probe=lambda _p: {},
    )
    checks = doctor(probes, "socketcan:can0")
    assert checks["interface"].status == "fail"
    assert checks["sched_fifo"].status == "fail"
    text = format_checks(list(checks.values()))
    assert "fix:" in text and text.endswith("not ready: fix the FAIL lines")


def test_the_kernels_check_names_the_ahead_of_time_module_or_the_command_that_builds_it(machine) -> None:
    probes, _, _ = machine
    probes.kernels = lambda: "_aot_0123456789abcdef"
    ok = Check("kernels", "ok", "ahead-of-time module numeric/_aot_0123456789abcdef")
    assert doctor(probes, None)["kernels"] == ok
    probes.kernels = lambda: None
    check = doctor(probes, None)["kernels"]
    assert check.status == "warn" and "numba compiles at start-up" in check.detail
    assert check.fix.startswith("in a clone: .venv/bin/python -m numeric.aot") and "pip install" in check.fix
