"""`hitab traces check FILE... --library LIB`: read demonstration traces, report what they teach;
`hitab traces header --library LIB --hfa NAME`: the header line of a trace another program writes.

Diagnostics go to standard error, gcc-style (``trace.jsonl:12:1: error[T132]: ...``); the
per-state report goes to standard output (or everything as one JSON document with
``--format json``). Exit codes: 0 no errors (warnings allowed), 1 errors, 2 usage.
"""

from __future__ import annotations

import json
import os

import click

from hitab_dsl.cli.common import (InputPath, library_around, load_usable_library,
                                  print_diagnostics)
from hitab_dsl.diagnostics import Diagnostic
from hitab_dsl.learning.examples import Example, ExampleKind
from hitab_dsl.learning.traces import Report, analyse, read_trace, suggestion_lines


@click.group()
def traces() -> None:
    """Demonstration traces (JSON Lines): check them and see what they teach."""


@traces.command("check")
@click.argument("files", nargs=-1, required=True, type=InputPath(exists=True, dir_okay=False))
@click.option("--library", "library_path", default=None, type=InputPath(exists=True),
              help="The behavior library the traces were recorded against; default: the "
              "library folder the traces are in (library/forage for "
              "library/forage/traces/goto.jsonl).")
@click.option("--hfa", "hfa_name", default=None,
              help="Require every trace to record this HFA.")
@click.option("--drop-truncated", is_flag=True,
              help="Drop a last line cut short by a crash (reported as a warning).")
@click.option("--allow-stale", is_flag=True,
              help="Accept traces recorded against another version of the library (reported).")
@click.option("--min-examples", type=click.IntRange(min=0), default=3, show_default=True,
              help="Warn about states with fewer examples than this.")
@click.option("--format", "output", type=click.Choice(["text", "json"]), default="text",
              show_default=True, help="Text for people, JSON for tools.")
def check(files: tuple[str, ...], library_path: str, hfa_name: str | None, drop_truncated: bool,
          allow_stale: bool, min_examples: int, output: str) -> int:
    """Check traces against a library and report, per state of each HFA: examples by kind,
    contradictions and near-contradictions, leave-one-out accuracy of a decision tree (warned
    when low), thin states, constant features, and what to demonstrate next: states never left
    or entered, transitions never shown, feature values no example covers."""
    if library_path is None:
        found = {library_around(path) for path in files}
        if None in found or len(found) != 1:
            raise click.UsageError("give the library with --library LIB (the traces are not all "
                                   "inside one library folder)")
        library_path = found.pop()
        click.echo(f"library: {library_path} (the folder the traces are in; --library to "
                   "choose another)", err=True)
    library = load_usable_library(library_path, f"{library_path}: not checked",
                                  show_warnings=False)
    if isinstance(library, int):
        return library
    if hfa_name is not None:
        try:
            hfa_name = library.hfa(hfa_name).qualified
        except KeyError as error:
            raise click.UsageError(str(error.args[0])) from None

    diagnostics: list[Diagnostic] = []
    by_hfa: dict[str, list[Example]] = {}
    traces_of: dict[str, list[str]] = {}
    for path in files:
        header, examples, found = read_trace(path, library, hfa=hfa_name,
                                             drop_truncated_last_line=drop_truncated,
                                             allow_stale=allow_stale)
        diagnostics.extend(found)
        if header is None or header.hfa not in library.all_hfas():
            continue
        if hfa_name is not None and header.hfa != hfa_name:
            continue
        by_hfa.setdefault(header.hfa, []).extend(examples)
        traces_of.setdefault(header.hfa, []).append(path)
    if hfa_name is not None:
        by_hfa.setdefault(hfa_name, [])
        traces_of.setdefault(hfa_name, [])

    every = library.all_hfas()
    reports = [analyse(by_hfa[name], every[name], min_examples=min_examples)
               for name in sorted(by_hfa)]
    for report in reports:
        diagnostics.extend(report.diagnostics)
    diagnostics = sorted(dict.fromkeys(diagnostics), key=Diagnostic.sort_key)
    errors = sum(d.is_error for d in diagnostics)
    warnings = len(diagnostics) - errors

    if output == "json":
        click.echo(json.dumps({
            "files": list(files),
            "diagnostics": [d.to_json() for d in diagnostics],
            "reports": [dict(r.to_json(), traces=traces_of[r.hfa]) for r in reports],
            "errors": errors,
            "warnings": warnings,
        }, indent=2, sort_keys=True))
    else:
        print_diagnostics(diagnostics, library.files)
        for report in reports:
            click.echo(format_report(report, traces_of[report.hfa]))
        click.echo(f"{len(files)} trace{'s' if len(files) != 1 else ''} checked: {errors} error"
                   f"{'s' if errors != 1 else ''}, {warnings} warning"
                   f"{'s' if warnings != 1 else ''}", err=True)
    return 1 if errors else 0


@traces.command("header")
@click.option("--library", "library_path", required=True, type=click.Path(exists=True),
              help="The behavior library the examples are recorded against.")
@click.option("--hfa", "hfa_name", required=True, metavar="NAME",
              help="The HFA the examples teach (`Goto`, `ForageL1.ControlForage`).")
@click.option("--recording", default="custom", show_default=True, metavar="RULE",
              help="How the examples were recorded: paper, stays(...), or custom (your own "
              "way; custom(name=value, ...) to describe it).")
@click.option("--seed", type=click.IntRange(min=0), default=None, help="The run's seed.")
@click.option("--world", default=None, help="The world the demonstration ran in.")
@click.option("--notes", default=None, help="Free text kept in the header.")
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None,
              help="Write the header line to this new file (default: standard output).")
def header(library_path: str, hfa_name: str, recording: str, seed: int | None,
           world: str | None, notes: str | None, output: str | None) -> int:
    """Write the header line of a trace of HFA NAME, for a program that records examples its
    own way: append one example per line after it and give the file to `hitab train`."""
    from hitab_dsl.atomic import atomic_write
    from hitab_dsl.learning.recording import RecordingError, RecordingRule
    from hitab_dsl.learning.traces import make_header

    library = load_usable_library(library_path, f"{library_path}: no header written",
                                  show_warnings=False)
    if isinstance(library, int):
        return library
    try:
        hfa = library.hfa(hfa_name)
    except KeyError as error:
        raise click.UsageError(str(error.args[0])) from None
    try:
        rule = RecordingRule.parse(recording)
    except RecordingError as error:
        raise click.UsageError(f"--recording {recording}: {error}") from None
    line = json.dumps(make_header(library, hfa, seed=seed, world=world, notes=notes,
                                  recording=rule).to_json(), sort_keys=True, ensure_ascii=True)
    if output is None:
        click.echo(line)
        return 0
    if os.path.lexists(output):
        click.echo(f"error: {output} exists; a header starts a new trace (choose another path)",
                   err=True)
        return 1
    atomic_write(output, line + "\n")
    click.echo(f"wrote {output}: the header of a trace of `{hfa.qualified}`", err=True)
    return 0


def format_report(report: Report, traces: list[str]) -> str:
    """The per-state table of one HFA, then its contradictions and feature warnings."""
    kinds = [k.value for k in ExampleKind]
    rows: list[list[str]] = [["state", *kinds, "total", "next states", "LOO accuracy"]]
    for s in report.states:
        if s.loo_accuracy is not None:
            loo = f"{s.loo_accuracy:.3f} ({s.loo_correct}/{s.total})"
        else:
            loo = f"skipped: {s.loo_skipped}"
        if s.flag_state and not s.total:
            loo = "flag state: returns to start"
        nexts = ", ".join(f"{t} {n}" for t, n in s.targets.items()) or "-"
        rows.append([s.state, *(str(s.counts[k]) for k in kinds), str(s.total), nexts, loo])
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    numeric = {1, 2, 3, 4}

    def fmt(row: list[str]) -> str:
        cells = [c.rjust(w) if i in numeric else c.ljust(w) for i, (c, w) in
                 enumerate(zip(row, widths))]
        return "  " + "  ".join(cells) + "  " + row[-1]

    plural = "s" if len(traces) != 1 else ""
    out = [f"{report.hfa}: {report.examples} example{'s' if report.examples != 1 else ''} "
           f"from {len(traces)} trace{plural}"
           + (f" ({report.rejected} rejected)" if report.rejected else "")]
    out.extend(fmt(r).rstrip() for r in rows)
    for c in report.contradictions:
        shown = ", ".join(f"{k}={v!r}" for k, v in c.features.items())
        goes = "; ".join(f"{t} at tick{'s' if len(ts) > 1 else ''} {', '.join(map(str, ts))}"
                         for t, ts in c.targets.items())
        out.append(f"  contradiction in {c.state}: {c.count} examples with {shown} go to "
                   f"{goes}")
    for s in report.states:
        for key, value in s.constant_features.items():
            out.append(f"  constant in {s.state}: {key} = {value!r}")
        for a, b in s.duplicated_features:
            out.append(f"  duplicated in {s.state}: {a} == {b}")
        if s.few_examples:
            out.append(f"  few examples in {s.state}: {s.total} < {report.min_examples}")
        if s.low_accuracy:
            out.append(f"  low leave-one-out accuracy in {s.state}: {s.loo_accuracy:.3f} < "
                       f"{report.min_accuracy:g}")
    for c in report.near_contradictions:
        a, b = c.first, c.second
        shown = ", ".join(f"{k}={a.features[k]:.4g}/{b.features[k]:.4g}" for k in a.features)
        out.append(f"  near-contradiction in {c.state} ({c.distance:.2%} apart): tick {a.tick} "
                   f"to {a.target}, tick {b.tick} to {b.target} ({shown})")
    if report.suggestions:
        out.append("  what to demonstrate next:")
        out.extend(f"    {line}" for line in suggestion_lines(report))
    return "\n".join(out)
