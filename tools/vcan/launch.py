"""`python -m tools.vcan [--auto|--native|--uml] [--timeout S] [--] CMD ...`: run CMD
with vcan0 up.

One launcher for CI and developers (it lives in the repository, not in the shipped
package): where the kernel has CAN and vcan0 exists or can be created, CMD runs natively;
otherwise (CI's kernels have no CAN at all, docs/vcan.md) it runs inside User-Mode Linux
booted with the host filesystem as root. Either way CMD sees the same files, environment
(plus HIL_VCAN=native|uml) and a working vcan0, and the launcher returns CMD's exit
status. Missing Debian packages are installed when we can.
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

from tools.vcan import user_mode_linux as uml

CAN_UTILS = ("candump", "cansend", "cangen")
SETUP_ERROR = 2  # the launcher could not provide vcan0 (CMD never ran)
_apt_updated = False


def _have(tool: str) -> bool:
    return shutil.which(tool, path=os.environ.get("PATH", "") + ":/usr/sbin:/sbin") is not None


def missing_packages(mode: str) -> list[str]:
    """Debian packages the mode needs that are not installed (can-utils for the tests)."""
    need = [] if all(_have(t) for t in CAN_UTILS) else ["can-utils"]
    if mode == "uml":
        if not Path(uml.UML).exists():
            need.append("user-mode-linux")
        if not _have("insmod"):
            need.append("kmod")
        if not _have("gcc"):
            need += ["gcc", "libc6-dev"]
    if not _have("ip"):
        need.append("iproute2")
    return need


def ensure_packages(mode: str) -> str | None:
    """Install what is missing with apt-get (root only); returns an error message or None."""
    global _apt_updated
    need = missing_packages(mode)
    if not need:
        return None
    if os.geteuid() != 0 or not _have("apt-get"):
        return f"missing Debian packages {' '.join(need)}: run `sudo apt-get install -y {' '.join(need)}`"
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    print(f"tools.vcan: installing {' '.join(need)}", file=sys.stderr, flush=True)
    if not _apt_updated:
        subprocess.run(["apt-get", "update", "-q"], env=env, check=False, stdout=subprocess.DEVNULL)
        _apt_updated = True
    r = subprocess.run(["apt-get", "install", "-y", "-q", "--no-install-recommends", *need], env=env,
                       stdout=subprocess.DEVNULL)
    return None if r.returncode == 0 else f"apt-get install {' '.join(need)} failed (exit {r.returncode})"


def af_can_works() -> bool:
    """The kernel speaks CAN (errno 97, EAFNOSUPPORT, where it does not)."""
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
        return True
    except OSError:
        return False


def native_vcan0() -> str | None:
    """Bring vcan0 up on this kernel if we can; returns why not, or None when it is up."""
    root = os.geteuid() == 0
    if root and _have("modprobe"):
        subprocess.run(["modprobe", "-q", "-a", "can_raw", "can_bcm", "vcan"], check=False)
    if not af_can_works():
        return "the kernel has no CAN sockets (AF_CAN)"
    if not Path("/sys/class/net/vcan0").exists():
        if not root:
            return "vcan0 does not exist: `sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0`"
        if subprocess.run(["ip", "link", "add", "dev", "vcan0", "type", "vcan"], check=False).returncode:
            return "`ip link add dev vcan0 type vcan` failed (no vcan module?)"
    flags = int(Path("/sys/class/net/vcan0/flags").read_text(), 16)
    if not flags & 1 and (not root or subprocess.run(["ip", "link", "set", "up", "vcan0"]).returncode):
        return "vcan0 is down: `sudo ip link set up vcan0`"
    return None


def parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m tools.vcan",
                                description="Run a command with SocketCAN vcan0 up: natively where the "
                                "kernel has CAN, else inside User-Mode Linux.")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--auto", dest="mode", action="store_const", const="auto",
                   help="native if possible (default)")
    g.add_argument("--native", dest="mode", action="store_const", const="native", help="this kernel only")
    g.add_argument("--uml", dest="mode", action="store_const", const="uml", help="always User-Mode Linux")
    p.add_argument("--timeout", type=float, default=3600.0, help="seconds CMD may run (default 3600)")
    p.add_argument("--mem", default="1G", help="UML memory (default 1G)")
    p.add_argument("cmd", nargs=argparse.REMAINDER, help="the command, after --")
    p.set_defaults(mode="auto")
    ns = p.parse_args(argv)
    if ns.cmd[:1] == ["--"]:
        ns.cmd = ns.cmd[1:]
    if not ns.cmd:
        p.error("no command given (python -m tools.vcan -- CMD ...)")
    return ns


def main(argv: list[str]) -> int:
    ns = parse(argv)
    why_not = None
    if ns.mode in ("auto", "native"):
        why_not = native_vcan0()
        if why_not is None:
            err = ensure_packages("native")
            if err:
                print(f"tools.vcan: {err}", file=sys.stderr)
                return SETUP_ERROR
            print("tools.vcan: running natively on vcan0", file=sys.stderr, flush=True)
            return subprocess.call(ns.cmd, env=dict(os.environ, HIL_VCAN="native"))
        if ns.mode == "native":
            print(f"tools.vcan: {why_not}", file=sys.stderr)
            return SETUP_ERROR
    err = ensure_packages("uml")
    if err:
        print(f"tools.vcan: {err}", file=sys.stderr)
        return SETUP_ERROR
    reason = f" ({why_not})" if why_not else ""
    print(f"tools.vcan: running inside User-Mode Linux{reason}", file=sys.stderr, flush=True)
    return uml.run(ns.cmd, timeout_s=ns.timeout, mem=ns.mem)

