"""`hitab experiment FILE [--runs N] [--steps N] [--out DIR] [--scheduler ADDR] [--workers N]
[--only TREATMENT|FACTOR=VALUE|CELL]... [--resume [--redo TREATMENT]... | --fresh]
[--specialize auto|yes|no] [--dry-run]`
and `hitab report DIR... [--out DIR] [--format md|csv]`.

``experiment`` runs an experiment file's treatments (docs/experiments.md): on an embedded Dask
cluster on 127.0.0.1 (processes, one thread each, ``--workers``, default as many as cores) or on
``--scheduler tcp://HOST:PORT``; results go to ``--out`` (default ``out/<name>``) as they
finish. First the plan: the grid's cells, the runs, and the time they will take from a short
timing (``--dry-run`` stops there). Progress comes from inside the tasks, with one estimate of
the time left: a bar on a terminal, a line at least every 10 s otherwise; a summary at the end
(runs stored and failed per treatment, mean final metric, wall time). ``--resume`` skips runs already stored,
and is refused, saying what changed, when the sizes, the seed, or what a stored treatment runs
(its definition, its world, the HFAs compiled for it) changed; an edit elsewhere in the
experiment file or the library is only noted. ``--redo T`` runs treatment T again; ``--only T``
runs just treatment T's missing runs, ``--only world.arena=300`` just the cells with that value
(repeatable: a long reproduction in parts); ``--fresh`` discards what is stored. ``report``
writes the figures and the comparison tables (Markdown, JSON; with ``--format csv`` also the
tidy tables) for result folders; for a grid, each comparison's effect across the cells.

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
              help="An existing Dask scheduler: tls://HOST:PORT, or tcp:// on this machine "
              "(default: a local cluster).")
@click.option("--security", type=click.Path(dir_okay=False), default=None, metavar="FILE",
              help="With --scheduler tls://: the certificates (ca_file, cert, key); default: "
              "Dask's configuration.")
@click.option("--insecure", is_flag=True,
              help="With --scheduler: accept plain tcp:// to another machine.")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Workers of the local cluster (default: as many as cores).")
@click.option("--resume", is_flag=True, help="Continue: skip the runs already stored.")
@click.option("--fresh", is_flag=True, help="Discard the results stored in --out first.")
@click.option("--redo", multiple=True, metavar="TREATMENT",
              help="With --resume: run this treatment's runs again (repeatable).")
@click.option("--only", multiple=True, metavar="TREATMENT|FACTOR=VALUE|CELL",
              help="Run only these treatments' or grid cells' missing runs (repeatable).")
@click.option("--preset", default=None, metavar="NAME",
              help="The reading of the world for every treatment that names none: paper "
              "(the defaults) or authors (the authors' code; docs/fidelity.md).")
@click.option("--specialize", type=click.Choice(["auto", "yes", "no"]), default="auto",
              show_default=True,
              help="Run each forage treatment's pass written out for its plan: auto where its "
              "runs repay the compile (or it is compiled here already), yes always, no never. "
              "The same numbers either way.")
@click.option("--dry-run", is_flag=True,
              help="Show the plan (cells, runs, estimated time) and stop.")
@click.option("--report", "then_report", is_flag=True,
              help="When the runs are done, write the report into the results folder.")
def experiment(file: str, runs: int | None, steps: int | None, out: str | None,
               scheduler: str | None, workers: int | None, resume: bool, fresh: bool,
               redo: tuple[str, ...], only: tuple[str, ...], dry_run: bool,
               security: str | None, insecure: bool, then_report: bool,
               preset: str | None, specialize: str) -> int:
    """Run an experiment file's treatments (100 runs x 100,000 steps for the paper's)."""
    from hitab_dsl.diagnostics import HitabError
    from hitab_dsl.experiments.plan import describe_cells, make_plan
    from hitab_dsl.experiments.progress import Report
    from hitab_dsl.experiments.run import ExperimentError, result_schema, run_experiment, select
    from hitab_dsl.experiments.spec import load_experiment
    from hitab_dsl.experiments.store import Store
    from hitab_dsl.reading import EXPERIMENT_BYTES, read_capped

    if resume and fresh:
        raise click.UsageError("give at most one of --resume and --fresh")
    if redo and not resume:
        raise click.UsageError("--redo goes with --resume")
    if (security or insecure) and not scheduler:
        raise click.UsageError("--security and --insecure go with --scheduler")
    try:
        spec = load_experiment(file, preset=preset).with_sizes(runs, steps)
    except HitabError as error:
        texts = {}
        try:  # the file's lines, to show beside each diagnostic (when it is text at all)
            texts[file] = read_capped(file, EXPERIMENT_BYTES).decode("utf-8", "replace")
        except OSError:
            pass
        print_diagnostics(error.diagnostics, texts)
        click.echo(f"not run: {len(error.diagnostics)} error(s) in {file}", err=True)
        return 1
    folder = Path(out) if out else Path("out") / spec.name
    if scheduler is not None:  # before the plan's timing: a refused address runs nothing
        from hitab_dsl.experiments.cluster import ClusterError, check_address

        try:
            check_address(scheduler, insecure=insecure)
        except ClusterError as error:
            click.echo(f"error: {error}", err=True)
            return 1
    cells = f"{len(spec.cells)} cells x " if spec.swept else ""
    click.echo(f"{spec.name}: {cells}{len(spec.treatments)} treatments x {spec.runs} runs x "
               f"{spec.steps:,} steps -> {folder}", err=True)
    for text in describe_cells(spec):
        click.echo(text, err=True)
    try:
        selection = select(spec, only)
        done = Store(folder, result_schema(spec)).done(skip_damaged=True) if resume else set()
        if not dry_run:
            click.echo("timing each treatment briefly for the plan ...", err=True)
        plan = make_plan(spec, done, selection, specialize=specialize)
    except ExperimentError as error:
        click.echo(f"error: {error}", err=True)
        return 1
    for text in plan.lines(workers or (None if scheduler else _cores())):
        click.echo(text, err=True)
    if dry_run:
        click.echo("dry run: nothing run", err=True)
        return 0
    bar = Report()
    try:
        summary = run_experiment(spec, folder, scheduler=scheduler, workers=workers,
                                 resume=resume, fresh=fresh, redo=redo, only=only, plan=plan,
                                 progress=bar, note=lambda text: click.echo(text, err=True),
                                 security=security, insecure=insecure,
                                 specialize=specialize)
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
               + f"; {summary.seconds:.0f} s on {summary.workers} worker(s)"
               + (f" (planned: about {plan.wall_seconds(summary.workers):.0f} s)"
                  if plan.runs else ""))
    if then_report:
        from hitab_dsl.experiments.report import summarize, write

        for path in write([summarize(summary.folder, skip_damaged=True)], summary.folder):
            click.echo(f"wrote {path}", err=True)
    else:
        click.echo(f"next: hitab report {summary.folder}", err=True)
    return 1 if summary.failed else 0


def _cores() -> int:
    import os

    return os.cpu_count() or 1


@click.command("report")
@click.argument("folders", metavar="DIR...", nargs=-1, required=True,
                type=click.Path(exists=True, file_okay=False))
@click.option("--out", "out", type=click.Path(file_okay=False), default=None,
              help="Where to write (default: the first DIR).")
@click.option("--format", "formats", type=click.Choice(["md", "csv"]), multiple=True,
              help="csv: also the tidy tables, runs.csv and tests.csv (Markdown, JSON and the "
              "figures are always written).")
@click.option("--skip-damaged", is_flag=True,
              help="Report from the readable parts when some are damaged (they are named).")
def report(folders: tuple[str, ...], out: str | None, formats: tuple[str, ...],
           skip_damaged: bool) -> int:
    """The paper's figures and t-tests from experiment results (Markdown, JSON, PNG, SVG)."""
    from hitab_dsl.experiments.report import DamagedResults, markdown, summarize, write
    from hitab_dsl.experiments.store import DamagedPart

    reports = []
    for folder in folders:
        try:
            reports.append(summarize(folder, skip_damaged=skip_damaged))
        except FileNotFoundError as error:
            click.echo(f"error: {error}; run `hitab experiment FILE --out {folder}` first",
                       err=True)
            return 1
        except DamagedPart as error:
            click.echo(f"error: {error}: not an experiment's results (restore it from a copy)",
                       err=True)
            return 1
        except DamagedResults as error:
            for part in error.damaged:
                click.echo(f"error: {part.path}: damaged: {part.why}", err=True)
            click.echo(f"not reported: {len(error.damaged)} damaged part(s) in {folder}; "
                       "`hitab experiment FILE --out DIR --resume` moves them aside and runs "
                       "their runs again, or --skip-damaged reports from the rest", err=True)
            return 1
        if skip_damaged and reports[-1].manifest.get("skipped"):
            for text in reports[-1].manifest["skipped"]:
                click.echo(f"warning: left out, damaged: {text}", err=True)
    from hitab_dsl.atomic import WriteError
    from hitab_dsl.outputs import check_output_folder

    target = Path(out) if out else Path(folders[0])
    try:
        check_output_folder(target, "reports")
        written = write(reports, target, csv="csv" in formats)
    except WriteError as error:
        click.echo(f"error: {error}", err=True)
        return 1
    for path in written:
        click.echo(f"wrote {path}", err=True)
    click.echo(markdown(reports))
    return 0
