"""The `hitab` command: one entry point, one module per subcommand.

Exit codes: 0 ok, 1 errors found, 2 usage, 130 interrupted (Ctrl-C), 143 terminated (SIGTERM).
A user mistake never shows a traceback, and neither does an interruption: Ctrl-C at any moment,
start-up included, ends with one line and the exit code. A subcommand's module is imported only
when that subcommand runs, so `hitab validate` never loads what training or running need.
"""

from __future__ import annotations

import signal
import sys
import threading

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
    # From here on Ctrl-C raises KeyboardInterrupt (and SIGTERM Terminated), so writes clean up.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    previous_term = signal.signal(signal.SIGTERM, _raise_terminated) \
        if hasattr(signal, "SIGTERM") else None
    try:
        return _main(argv)
    except KeyboardInterrupt:
        _say("interrupted")
        return 130
    except Terminated:
        _say("terminated")
        return 143
    finally:
        signal.signal(signal.SIGINT, previous)
        if previous_term is not None:
            signal.signal(signal.SIGTERM, previous_term)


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
    # Ignore SIGINT meanwhile: a second Ctrl-C must not turn the message into a traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        sys.stderr.write(text + "\n")
        sys.stderr.flush()
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    sys.exit(main())
