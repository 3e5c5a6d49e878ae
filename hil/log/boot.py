"""The log writer's process, booted before its job is known (standard library only).

A fresh interpreter running this tree's code (sys.path[0] is this tree, not the current
directory) takes ~0.35 s to import the writer. `hil run` starts it among its very first
instructions (`boot_early`, from hil/entry.py, before the CLI itself loads), so that time
passes on the other core while the bridge imports, loads its config and opens the bus;
`assemble` then takes it (`take_early`). The log file's and the rings' descriptors follow
over a Unix socket (SCM_RIGHTS), the job over stdin.
"""

from __future__ import annotations

import atexit
import signal
import socket
import subprocess
import sys
from pathlib import Path

MAX_FDS = 8  # descriptors the writer takes over its socket: the log file and four rings, with room
# This tree first, never the cwd. The writer ends with os._exit once its file is closed and its
# last line said: an interpreter's teardown there costs the bridge 60-120 ms of waiting for nothing.
_WRITER_BOOT = ("import os, sys; sys.path[0] = sys.argv[1]; "
                "from hil.log.writer import writer_main; code = writer_main(int(sys.argv[2])); "
                "sys.stdout.flush(); sys.stderr.flush(); os._exit(code)")
_PKG_ROOT = str(Path(__file__).resolve().parent.parent.parent)


class WriterBoot:
    """The writer process, booting. SIGINT and SIGTERM are blocked in it from its first
    instruction on (a Ctrl-C to the process group during its start-up must not kill it: the
    bridge decides when the log ends). If the bridge ends without handing it a job, its end
    of the socket closes and the process exits by itself."""

    def __init__(self) -> None:
        self._sock, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        stop_signals = {signal.SIGINT, signal.SIGTERM}
        previous = signal.pthread_sigmask(signal.SIG_BLOCK, stop_signals)
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-c", _WRITER_BOOT, _PKG_ROOT, str(theirs.fileno())],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, close_fds=True, pass_fds=[theirs.fileno()])
        except BaseException:
            self._sock.close()
            raise
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous)
            theirs.close()

    def hand_over(self, fds: list[int]) -> None:
        """The log file's descriptor, then the rings' in the order of the job's `rings`, to the
        writer."""
        try:
            socket.send_fds(self._sock, [b"r"], fds)
        finally:
            self._sock.close()

    def cancel(self) -> None:
        """Not needed after all (the run did not start, or logs inline): the process ends."""
        self._sock.close()
        self.proc.kill()
        self.proc.wait()
        for pipe in (self.proc.stdin, self.proc.stdout):
            pipe.close()


_early: WriterBoot | None = None


def boot_early() -> None:
    """Start a writer for the run this process is about to make. One that nobody takes (a
    bad flag, a run without a writer process) is cancelled at exit."""
    global _early
    _early = WriterBoot()
    atexit.register(_cancel_early)


def take_early() -> WriterBoot | None:
    """The writer `boot_early` started, once; None if there is none."""
    global _early
    boot, _early = _early, None
    return boot


def _cancel_early() -> None:
    boot = take_early()
    if boot is not None:
        boot.cancel()
