"""The `hitab` command: one entry point, one module per subcommand.

Exit codes: 0 ok, 1 errors found, 2 usage, 130 interrupted (Ctrl-C), 143 terminated (SIGTERM).
A user mistake never shows a traceback, and neither does an interruption: Ctrl-C at any moment,
start-up included, ends with one line and the exit code. The signal raises an exception in the
main thread, so writes clean up their temporary files; and since Python runs that handler only
between bytecodes, a watchdog thread, woken by the signal itself (``signal.set_wakeup_fd``),
ends the process :data:`GRACE_SECONDS` later should the main thread still be inside a long
C call (a tree fit, a compiled tick, a graph library's loop): the writes' temporary files are
removed and the worker processes stopped first, so nothing partial is left. A subcommand's module is imported only
when that subcommand runs, so `hitab validate` never loads what training or running need.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time

import click

#: Subcommand -> (module, attribute); imported on first use.
COMMANDS = {
    "validate": ("hitab_dsl.cli.validate_cmd", "validate"),
    "compile": ("hitab_dsl.cli.compile_cmd", "compile_library"),
    "render": ("hitab_dsl.cli.render_cmd", "render"),
    "fmt": ("hitab_dsl.cli.fmt_cmd", "fmt"),
    "traces": ("hitab_dsl.cli.traces_cmd", "traces"),
    "train": ("hitab_dsl.cli.train_cmd", "train"),
    "run": ("hitab_dsl.cli.run_cmd", "run"),
    "experiment": ("hitab_dsl.cli.experiment_cmd", "experiment"),
    "report": ("hitab_dsl.cli.experiment_cmd", "report"),
    "examples": ("hitab_dsl.cli.examples_cmd", "examples"),
    "lsp": ("hitab_dsl.cli.lsp_cmd", "lsp"),
}


class Terminated(BaseException):
    """SIGTERM, raised like KeyboardInterrupt so that every ``finally`` (temporary files of an
    atomic write) runs before the process ends."""


def _raise_terminated(signum: int, frame: object) -> None:
    raise Terminated()


GRACE_SECONDS = 1.5
"""How long the main thread has to clean up after SIGINT or SIGTERM before the watchdog ends
the process."""


def _arm_watchdog():
    """Start the watchdog (see the module doc); returns the function that stops it."""
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)
    try:
        previous = signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
    except (ValueError, OSError):  # not the main thread, or no such call here
        os.close(read_fd)
        os.close(write_fd)
        return lambda: None
    stopped = threading.Event()

    def watch() -> None:
        try:
            while True:
                try:
                    data = os.read(read_fd, 64)
                except OSError:
                    return
                if not data or stopped.is_set():
                    return
                caught = [n for n in data if n in (signal.SIGINT, signal.SIGTERM)]
                if not caught:
                    continue
                if stopped.wait(GRACE_SECONDS):
                    return  # the main thread finished in time
                _leave_now(caught[0])
        finally:
            os.close(read_fd)

    thread = threading.Thread(target=watch, name="hitab-signal-watchdog", daemon=True)
    thread.start()

    def disarm() -> None:
        # No waiting here: this runs as the command ends, where a signal must find nothing
        # slow under way. The watchdog sees its pipe closed and ends (closing its end).
        stopped.set()
        signal.set_wakeup_fd(previous)
        os.close(write_fd)

    return disarm


def _leave_now(signum: int) -> None:
    """End the process at once: no partial output (temporary files removed), no orphaned
    worker processes."""
    from hitab_dsl.atomic import remove_in_flight

    remove_in_flight()
    _stop_children()
    interrupted = signum == signal.SIGINT
    try:
        os.write(2, b"interrupted\n" if interrupted else b"terminated\n")
    except OSError:
        pass
    os._exit(130 if interrupted else 143)


class LazyGroup(click.Group):
    """A group whose subcommands are imported when they are looked up (click's documented
    pattern for lazy subcommands)."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        import importlib

        module, attribute = COMMANDS[name]
        command: click.Command = getattr(importlib.import_module(module), attribute)
        return command


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(None, "-V", "--version", package_name="hitab_dsl")
def cli() -> None:
    """Train hierarchical agent behaviors from demonstration: the .hfa language tools."""


def main(argv: list[str] | None = None) -> int:
    """Run ``hitab`` with ``argv`` (default: the command line); returns the exit code. The
    console script starts in :mod:`hitab_dsl.cli.entry`, which guards the start-up."""
    if threading.current_thread() is not threading.main_thread():  # signals: main thread only
        return _main(argv)
    # The watchdog first, then the handlers, inside the try: a signal at any moment from here
    # on is either the caller's (before) or caught below (after), never a traceback.
    disarm = _arm_watchdog()
    previous_hook = sys.unraisablehook
    sys.unraisablehook = _lost_interruption
    previous = signal.getsignal(signal.SIGINT)
    previous_term = signal.getsignal(signal.SIGTERM) if hasattr(signal, "SIGTERM") else None
    try:
        # From here on Ctrl-C raises KeyboardInterrupt (and SIGTERM Terminated), so writes
        # clean up.
        signal.signal(signal.SIGINT, signal.default_int_handler)
        if previous_term is not None:
            signal.signal(signal.SIGTERM, _raise_terminated)
        return _main(argv)
    except KeyboardInterrupt:
        _stop_children()
        _say("interrupted")
        return 130
    except Terminated:
        _stop_children()
        _say("terminated")
        return 143
    except Exception as error:
        # An interruption Python wrapped in another error on its way out: Ctrl-C while a class
        # is created during an import is re-raised as RuntimeError("Error calling
        # __set_name__ ...") with the KeyboardInterrupt as its cause.
        cause = _interruption(error)
        if cause is None:
            raise
        _stop_children()
        _say("interrupted" if cause is KeyboardInterrupt else "terminated")
        return 130 if cause is KeyboardInterrupt else 143
    finally:
        # The caller's handlers first: a signal from here on is theirs (the console script's
        # one-line exit), never an exception raised out of this finally as a traceback.
        signal.signal(signal.SIGINT, previous)
        if previous_term is not None:
            signal.signal(signal.SIGTERM, previous_term)
        sys.unraisablehook = previous_hook
        disarm()


def _lost_interruption(unraisable) -> None:
    """``sys.unraisablehook`` while a command runs. The signal's exception raised where Python
    can only print and drop it (a ctypes callback: llvmlite's, as numba compiles on a cold
    cache) would be a traceback, and the command would carry on. It ends the command now
    instead, cleaning up as the watchdog does. Anything else goes to Python's own hook."""
    if isinstance(unraisable.exc_value, (KeyboardInterrupt, Terminated)):
        _leave_now(signal.SIGINT if isinstance(unraisable.exc_value, KeyboardInterrupt)
                   else signal.SIGTERM)
    sys.__unraisablehook__(unraisable)


def _interruption(error: BaseException) -> type | None:
    """KeyboardInterrupt or Terminated when one of them is behind ``error`` (its cause or
    context, at any depth), else None."""
    seen: set[int] = set()
    current: BaseException | None = error
    while current is not None and id(current) not in seen:
        seen.add(id(current))
        if isinstance(current, (KeyboardInterrupt, Terminated)):
            return type(current) if isinstance(current, Terminated) else KeyboardInterrupt
        current = current.__cause__ or current.__context__
    return None


def _stop_children() -> None:
    """Kill the worker processes this process started (an experiment's cluster): the command
    is ending, and Python's exit would otherwise wait for them to shut down in their time."""
    try:
        import multiprocessing

        for child in multiprocessing.active_children():
            child.kill()
    except Exception:  # ending anyway
        pass


def _main(argv: list[str] | None) -> int:
    try:
        result = cli.main(args=argv, prog_name="hitab", standalone_mode=False)
    except click.exceptions.Exit as done:
        return done.exit_code
    except click.exceptions.Abort:  # click's name for a KeyboardInterrupt it caught
        _say("interrupted")
        return 130
    except click.ClickException as error:  # usage errors and bad options
        error.show()
        return 2 if isinstance(error, click.UsageError) else 1
    except OSError as error:  # a file that cannot be read or written: say which, and why
        from hitab_dsl.atomic import WriteError
        from hitab_dsl.reading import UnreadableInput

        if isinstance(error, (WriteError, UnreadableInput)):
            click.echo(f"error: {error}", err=True)
        else:
            where = f" {error.filename}" if error.filename else ""
            click.echo(f"error: cannot access{where}: {error.strerror or error}", err=True)
        return 1
    return int(result or 0)


def _say(text: str) -> None:
    # Ignore SIGINT and SIGTERM meanwhile: a second one must not turn the message into a
    # traceback (the command is ending anyway; the watchdog ends it should it hang).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "SIGTERM"):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        sys.stderr.write(text + "\n")
        sys.stderr.flush()
    except (OSError, ValueError):
        pass


if __name__ == "__main__":  # `python -m hitab_dsl.cli.main`: as the `hitab` script runs
    from hitab_dsl.cli.entry import main as script

    sys.exit(script())
