"""The `hil` command's first instructions (the console script and `python -m hil` start here).

Loading the CLI takes about 0.3 s (python-can, numpy, mcap); a SIGINT in that time would end
in a traceback from whatever import it hit. Until the CLI is loaded a SIGINT ends the command
with 128 + SIGINT and one line; from then on the CLI handles it (a run stops in order). A
SIGINT the caller left ignored (a background job of a script) stays ignored.
"""

import os
import signal
import sys


def _interrupted_while_loading(_signum: int, _frame: object) -> None:
    os.write(2, b"hil: interrupted (SIGINT) while starting; nothing was done\n")
    os._exit(128 + signal.SIGINT)


def main() -> int:
    ignored = signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    if not ignored:
        signal.signal(signal.SIGINT, _interrupted_while_loading)
    run = sys.argv[1:2] == ["run"] and not {"-h", "--help"} & set(sys.argv)
    if run:
        from hil.log.boot import boot_early

        boot_early()  # the log writer's interpreter boots on the other core while the CLI loads
    from hil.cli import main as cli_main

    if not ignored:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    code = cli_main()
    if run:
        _exit_now(code)
    return code


def _exit_now(code: int) -> None:
    """End a finished run without the interpreter's teardown (~60 ms of freeing what the
    kernel frees at once): by then its log is closed by the writer, the bus is shut down and
    nothing else was opened for writing; the exit handlers still run and the output is
    flushed."""
    import atexit
    import contextlib

    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):  # a reader that went away: nothing to say
            stream.flush()
    os._exit(code)
