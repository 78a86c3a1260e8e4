"""The `hitab` command: one entry point, one module per subcommand.

Exit codes: 0 ok, 1 errors found, 2 usage. A user mistake never shows a traceback.
"""

from __future__ import annotations

import sys

import click

from hitab_dsl.cli import compile_cmd, fmt_cmd, render_cmd, validate_cmd
from hitab_dsl.cli import traces_cmd
from hitab_dsl.cli import train_cmd
from hitab_dsl.cli import run_cmd
from hitab_dsl.cli import experiment_cmd


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="hitab_dsl")
def cli() -> None:
    """Train hierarchical agent behaviors from demonstration: the .hfa language tools."""


cli.add_command(validate_cmd.validate)
cli.add_command(compile_cmd.compile_library)
cli.add_command(render_cmd.render)
cli.add_command(fmt_cmd.fmt)
cli.add_command(traces_cmd.traces)
cli.add_command(train_cmd.train)
cli.add_command(run_cmd.run)
cli.add_command(experiment_cmd.experiment)
cli.add_command(experiment_cmd.report)


def main(argv: list[str] | None = None) -> int:
    try:
        result = cli.main(args=argv, prog_name="hitab", standalone_mode=False)
    except click.exceptions.Exit as done:
        return done.exit_code
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        return 2
    except click.ClickException as error:  # usage errors and bad options
        error.show()
        return 2 if isinstance(error, click.UsageError) else 1
    except OSError as error:  # a file that cannot be read or written: say which, and why
        where = f" {error.filename}" if error.filename else ""
        click.echo(f"error: cannot access{where}: {error.strerror or error}", err=True)
        return 1
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
