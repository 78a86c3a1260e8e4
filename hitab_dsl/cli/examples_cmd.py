"""`hitab examples DIR`: copy the paper's libraries out of the installed package.

The wheel ships the repository's ``library/`` folder as package data (``hitab_dsl/examples``):
the forage and patrol libraries, their world configs, traces and trained HFAs, and their
README. In a source checkout the command copies from ``library/`` itself. ``DIR`` must be new
or empty: nothing there is ever overwritten. Exit codes: 0 copied, 1 refused or failed.
"""

from __future__ import annotations

from pathlib import Path

import click

from hitab_dsl.atomic import atomic_write
from hitab_dsl.reading import own_source


def examples_source() -> Path | None:
    """The shipped libraries: ``hitab_dsl/examples`` in a wheel, ``library/`` in a checkout."""
    package = Path(__file__).resolve().parents[1]
    for candidate in (package / "examples", package.parent / "library"):
        if candidate.is_dir() and any(candidate.glob("*/*.hfa")):
            return candidate
    return None


@click.command("examples")
@click.argument("directory", metavar="DIR", type=click.Path(file_okay=False))
def examples(directory: str) -> int:
    """Copy the paper's behavior libraries (forage, patrol) into DIR, a new or empty folder."""
    source = examples_source()
    if source is None:
        click.echo("error: this installation has no example libraries (hitab_dsl/examples is "
                   "missing); they are in the repository's library/ folder", err=True)
        return 1
    target = Path(directory)
    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        click.echo(f"error: {directory} is not empty; nothing was copied (give a new or empty "
                   "folder: existing files are never overwritten)", err=True)
        return 1
    target.mkdir(parents=True, exist_ok=True)
    copied = 0
    for path in sorted(source.rglob("*")):
        relative = path.relative_to(source)
        if any(part.startswith((".", "__")) for part in relative.parts):
            continue
        if path.is_dir():
            (target / relative).mkdir(exist_ok=True)
        elif path.is_file():
            atomic_write(target / relative, own_source(path))  # capped, atomic
            copied += 1
    libraries = sorted(p.name for p in target.iterdir() if p.is_dir() and any(p.glob("*.hfa")))
    click.echo(f"copied {copied} files to {directory}: libraries {', '.join(libraries)}")
    click.echo(f"next: hitab validate {directory}; see {Path(directory) / 'README.md'}")
    return 0
