"""`hitab experiment FILE [--runs N] [--steps N] [--out DIR] [--scheduler ADDR] [--workers N]
[--only TREATMENT]... [--resume [--redo TREATMENT]... | --fresh]` and `hitab report DIR... [--out DIR]`.

``experiment`` runs an experiment file's treatments (docs/experiments.md): on an embedded Dask
cluster on 127.0.0.1 (processes, one thread each, ``--workers``, default as many as cores) or on
``--scheduler tcp://HOST:PORT``; results go to ``--out`` (default ``out/<name>``) as they
finish. A progress bar on a terminal, plain lines otherwise; a summary at the end (runs stored
and failed per treatment, mean final metric, wall time). ``--resume`` skips runs already stored,
and is refused, saying what changed, when the sizes, the seed, or what a stored treatment runs
(its definition, its world, the HFAs compiled for it) changed; an edit elsewhere in the
experiment file or the library is only noted. ``--redo T`` runs treatment T again; ``--only T``
runs just treatment T's missing runs (repeatable: a long reproduction in parts); ``--fresh`` discards what
is stored. ``report`` writes the figures, the comparison table (Markdown, JSON) for result
folders.

Exit codes: 0 done; 1 errors (a bad experiment file, with every diagnostic; results of another
experiment in the folder; failed runs; an unreachable scheduler); 2 usage.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from hitab_dsl.cli.common import print_diagnostics


@click.command("experiment")
@click.argument("file", metavar="FILE", type=click.Path(exists=True, dir_okay=False))
@click.option("--runs", type=click.IntRange(min=1), default=None,
              help="Runs per treatment (default: the file's).")
@click.option("--steps", type=click.IntRange(min=1), default=None,
              help="Ticks per run (default: the file's).")
@click.option("--out", "out", type=click.Path(file_okay=False), default=None,
              help="The results folder (default: out/<experiment name>).")
@click.option("--scheduler", default=None, metavar="ADDR",
              help="An existing Dask scheduler, tcp://HOST:PORT (default: a local cluster).")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Workers of the local cluster (default: as many as cores).")
@click.option("--resume", is_flag=True, help="Continue: skip the runs already stored.")
@click.option("--fresh", is_flag=True, help="Discard the results stored in --out first.")
@click.option("--redo", multiple=True, metavar="TREATMENT",
              help="With --resume: run this treatment's runs again (repeatable).")
@click.option("--only", multiple=True, metavar="TREATMENT",
              help="Run only this treatment's missing runs (repeatable).")
def experiment(file: str, runs: int | None, steps: int | None, out: str | None,
               scheduler: str | None, workers: int | None, resume: bool, fresh: bool,
               redo: tuple[str, ...], only: tuple[str, ...]) -> int:
    """Run an experiment file's treatments (100 runs x 100,000 steps for the paper's)."""
    from hitab_dsl.diagnostics import HitabError
    from hitab_dsl.experiments.run import ExperimentError, run_experiment
    from hitab_dsl.experiments.spec import load_experiment

    if resume and fresh:
        raise click.UsageError("give at most one of --resume and --fresh")
    if redo and not resume:
        raise click.UsageError("--redo goes with --resume")
    try:
        spec = load_experiment(file).with_sizes(runs, steps)
    except HitabError as error:
        text = Path(file).read_text(encoding="utf-8", errors="replace")
        print_diagnostics(error.diagnostics, {file: text})
        click.echo(f"not run: {len(error.diagnostics)} error(s) in {file}", err=True)
        return 1
    folder = Path(out) if out else Path("out") / spec.name
    total_runs = spec.runs * len(spec.treatments)
    click.echo(f"{spec.name}: {len(spec.treatments)} treatments x {spec.runs} runs x "
               f"{spec.steps:,} steps -> {folder}", err=True)
    bar = _Progress(total_runs)
    try:
        summary = run_experiment(spec, folder, scheduler=scheduler, workers=workers,
                                 resume=resume, fresh=fresh, redo=redo, only=only,
                                 progress=bar.update,
                                 note=lambda text: click.echo(text, err=True))
    except ExperimentError as error:
        bar.close()
        click.echo(f"error: {error}", err=True)
        return 1
    bar.close()
    for name, row in summary.by_treatment.items():
        label = spec.treatment(name).label
        click.echo(f"{label:30s} {int(row['runs']):4d} runs  mean final {spec.metric} "
                   f"{row['mean_final']:8.2f}")
    click.echo(f"{summary.stored} of {summary.runs} runs stored in {summary.folder}"
               + (f" ({summary.skipped} from before)" if summary.skipped else "")
               + (f"; {summary.failed} FAILED (see {summary.folder / 'failed'}; --resume "
                  "runs them again)" if summary.failed else "")
               + f"; {summary.seconds:.0f} s on {summary.workers} worker(s)")
    click.echo(f"next: hitab report {summary.folder}", err=True)
    return 1 if summary.failed else 0


class _Progress:
    """Runs done / total with an ETA: tqdm on a terminal, a plain line per update otherwise."""

    def __init__(self, total: int):
        self.total = total
        self.bar = None
        if sys.stderr.isatty():
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, unit="run", desc="runs", file=sys.stderr)
        self.shown = -1

    def update(self, done: int, total: int, elapsed: float) -> None:
        if self.bar is not None:
            self.bar.total = total
            self.bar.n = done
            self.bar.refresh()
            return
        if done == self.shown:
            return
        self.shown = done
        eta = "" if done == 0 or done >= total else \
            f", about {elapsed / done * (total - done):.0f} s to go"
        click.echo(f"runs {done}/{total} ({100 * done // max(total, 1)}%), {elapsed:.0f} s"
                   + eta, err=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


@click.command("report")
@click.argument("folders", metavar="DIR...", nargs=-1, required=True,
                type=click.Path(exists=True, file_okay=False))
@click.option("--out", "out", type=click.Path(file_okay=False), default=None,
              help="Where to write (default: the first DIR).")
def report(folders: tuple[str, ...], out: str | None) -> int:
    """The paper's figures and t-tests from experiment results (Markdown, JSON, PNG, SVG)."""
    from hitab_dsl.experiments.report import markdown, summarize, write

    reports = []
    for folder in folders:
        try:
            reports.append(summarize(folder))
        except FileNotFoundError as error:
            click.echo(f"error: {error}; run `hitab experiment FILE --out {folder}` first",
                       err=True)
            return 1
    target = Path(out) if out else Path(folders[0])
    for path in write(reports, target):
        click.echo(f"wrote {path}", err=True)
    click.echo(markdown(reports))
    return 0
