"""The `hitab` console script's first module: it guards the start-up, then runs the CLI.

Ctrl-C (or SIGTERM) while the CLI's modules are still being imported would otherwise end in a
KeyboardInterrupt traceback out of some import. Until :func:`hitab_dsl.cli.main.main` installs
its own handlers, an interruption prints one line and exits with 130 (143 for SIGTERM): nothing
has been written yet, so there is nothing to clean up. This module imports nothing else at
load time, so the window before the guard is only Python's own start-up.
"""

from __future__ import annotations

import os
import signal
import sys


def _leave(signum: int, frame: object) -> None:
    os.write(2, b"interrupted\n" if signum == signal.SIGINT else b"terminated\n")
    os._exit(130 if signum == signal.SIGINT else 143)


def main() -> int:
    signal.signal(signal.SIGINT, _leave)
    if hasattr(signal, "SIGTERM"):
        signal.signal(signal.SIGTERM, _leave)
    from hitab_dsl.cli.main import main as run

    return run()


if __name__ == "__main__":
    sys.exit(main())
