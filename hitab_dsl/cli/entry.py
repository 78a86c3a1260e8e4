"""The `hitab` console script's first module: it guards the start-up, then runs the CLI.

Ctrl-C (or SIGTERM) while the CLI's modules are still being imported would otherwise end in a
KeyboardInterrupt traceback out of some import. Until :func:`hitab_dsl.cli.main.main` installs
its own handlers, an interruption prints one line and exits with 130 (143 for SIGTERM): nothing
has been written yet, so there is nothing to clean up.

The guard is installed when this module is imported, through the interpreter's built-in
``_signal`` and ``posix`` modules (``signal`` itself imports enum, functools and collections:
a few milliseconds in which a Ctrl-C was once seen to land in CI). With the package's
``__init__`` importing nothing, the window before the guard is only Python's own start-up.
"""

import _signal
import sys

try:  # built in: `os` is the same functions, but its import is Python code
    import posix as _os
except ImportError:  # Windows
    import nt as _os


def _leave(signum, frame):
    _os.write(2, b"interrupted\n" if signum == _signal.SIGINT else b"terminated\n")
    _os._exit(130 if signum == _signal.SIGINT else 143)


_signal.signal(_signal.SIGINT, _leave)
_signal.signal(_signal.SIGTERM, _leave)


#: Commands that end without Python's finalization once they have returned: an experiment's
#: libraries (Dask, pyarrow) leave native threads behind, and finalizing the interpreter
#: under them was seen once to abort ("terminate called without an active exception",
#: SIGABRT) after every run was stored and the cluster closed.
LEAVE_AT_ONCE = frozenset({"experiment"})


def main() -> int:
    from hitab_dsl.cli.main import main as run

    code = run()
    if code in (130, 143) or _command(sys.argv[1:]) in LEAVE_AT_ONCE:
        # Interrupted: the command has cleaned up (temporary files removed, workers killed)
        # and said so. Python's own exit would still wait on what the command's libraries
        # left behind (a Dask cluster's atexit close, its threads), seconds more. Done: its
        # files are written and closed, its cluster is closed; nothing is left to finalize.
        _leave_after(code)
    return code


def _command(arguments: list[str]) -> str | None:
    """The command a `hitab` command line names: its first word that is not an option."""
    for word in arguments:
        if not word.startswith("-"):
            return word
    return None


def _leave_after(code: int) -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    _os._exit(code)


if __name__ == "__main__":
    sys.exit(main())
