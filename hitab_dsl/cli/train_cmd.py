"""`hitab train LIBRARY --hfa NAME --traces FILE... -o OUT.hfa`: learn an HFA from traces.

Reads the demonstration traces (every diagnostic printed; any error: exit 1 and nothing
written), fits one decision tree per state (:class:`hitab_dsl.learning.fit.StateTrees`), and
writes the trained HFA (:func:`hitab_dsl.learning.export.save_trained_hfa`): a new file that
imports the original and defines ``<Name>Trained`` (``--name`` to choose); with
``--replace``, the original file rewritten in place; for an HFA of a controller without
``-o``, the trained HFA inserted beside the original in its controller block. ``--use
Goto=GotoTrained`` (repeatable) makes the trained HFA's states run another HFA than the one
demonstrated (checked: L113-L116). The per-state summary goes to standard
output, diagnostics and the "wrote" line to standard error. Training is seeded
(``--random-state``, default 0) and deterministic: the same inputs give a byte-identical file.

``--traces`` takes one or more files (``--traces a.jsonl b.jsonl``, a shell glob, or the option
repeated). Exit codes: 0 written, 1 errors (library, traces, training), 2 usage.
"""

from __future__ import annotations

from pathlib import Path

import click

from hitab_dsl.cli.common import InputPath, load_usable_library, print_diagnostics
from hitab_dsl.diagnostics import Diagnostic


@click.command("train")
@click.argument("library", type=InputPath(exists=True))
@click.argument("more_traces", nargs=-1, type=InputPath(exists=True, dir_okay=False),
                metavar="[TRACE]...")
@click.option("--hfa", "hfa_name", required=True, metavar="NAME",
              help="The HFA to train (`Goto`, `ForageL1.ControlForage`).")
@click.option("--traces", "trace_files", multiple=True, metavar="FILE...",
              type=InputPath(exists=True, dir_okay=False),
              help="Trace files (JSON Lines) recording demonstrations of the HFA.")
@click.option("-o", "--output", type=click.Path(dir_okay=False), metavar="OUT.hfa",
              help="The .hfa file to write (it imports the original file). Required, unless "
              "--replace is given or the HFA belongs to a controller (then the trained HFA is "
              "saved beside it).")
@click.option("--name", "new_name", metavar="NEW",
              help="Name of the trained HFA (default: <NAME>Trained).")
@click.option("--replace", is_flag=True,
              help="Rewrite the HFA in its own file instead, keeping its name.")
@click.option("--random-state", type=click.IntRange(0, 2**32 - 1), default=0,
              show_default=True, help="Seed of the decision trees (stored with them).")
@click.option("--max-depth", type=click.IntRange(min=1), default=None,
              help="Deepest tree allowed (default: unlimited).")
@click.option("--min-samples-leaf", type=click.IntRange(min=1), default=1, show_default=True,
              help="Fewest examples in a leaf.")
@click.option("--criterion", type=click.Choice(["gini", "entropy", "log_loss"]),
              default="gini", show_default=True, help="Split quality measure.")
@click.option("--no-trim", is_flag=True,
              help="Keep unreachable states and untested features.")
@click.option("--drop-truncated", is_flag=True,
              help="Drop a last line cut short by a crash (reported as a warning).")
@click.option("--use", "uses", multiple=True, metavar="OLD=NEW",
              help="Rebind the states running HFA OLD to HFA NEW in the trained HFA "
              "(e.g. Goto=GotoTrained); repeatable.")
@click.option("--allow-stale", is_flag=True,
              help="Accept traces recorded against another version of the library (reported).")
@click.option("--recording", "recording", metavar="RULE", default=None,
              help="Learn the examples this recording rule gives (paper, stays, "
              "stays(moved=0.05, cap=8)), derived from the traces' own: the paper rule's from "
              "any trace, any rule's from a trace of every decision (stays(every=1)). Default: "
              "each trace's own rule.")
@click.option("--mix-recordings", is_flag=True,
              help="Accept traces recorded by different rules together (reported).")
def train(library: str, more_traces: tuple[str, ...], hfa_name: str,
          trace_files: tuple[str, ...], output: str | None, new_name: str | None,
          replace: bool, random_state: int, max_depth: int | None, min_samples_leaf: int,
          criterion: str, no_trim: bool, drop_truncated: bool, uses: tuple[str, ...],
          allow_stale: bool, recording: str | None, mix_recordings: bool) -> int:
    """Learn an HFA's transitions from demonstration traces and write the trained HFA: to -o
    OUT.hfa, or with --replace into the HFA's own file (an HFA of a controller: beside the
    original when -o is not given)."""
    # scikit-learn is imported here, not at start-up: the other subcommands do not need it.
    from hitab_dsl.diagnostics import HitabError
    from hitab_dsl.learning.export import save_trained_hfa, trace_hash
    from hitab_dsl.learning.fit import StateTrees, TrainingError
    from hitab_dsl.learning.recording import RecordingError, RecordingRule
    from hitab_dsl.learning.traces import MAX_TRACE_BYTES, read_trace
    from hitab_dsl.reading import read_capped

    files = list(trace_files) + list(more_traces)
    if not files:
        raise click.UsageError("give the demonstration traces: --traces FILE...")
    seen: dict[Path, str] = {}
    for file in files:
        resolved = Path(file).resolve()
        if resolved in seen:
            raise click.UsageError(f"trace `{file}` is given twice")
        seen[resolved] = file
    if replace and (output is not None or new_name is not None):
        raise click.UsageError("--replace rewrites the HFA in its own file under its own name; "
                               "do not give -o or --name with it")
    if output is not None and not output.endswith(".hfa"):
        raise click.UsageError(f"-o {output}: a trained HFA is written to a .hfa file (a library "
                               "loads only those)")

    wanted_rule = None
    if recording is not None:
        try:
            wanted_rule = RecordingRule.parse(recording)
        except RecordingError as error:
            raise click.UsageError(f"--recording {recording}: {error}") from None
        if wanted_rule.rule == "custom":
            raise click.UsageError("--recording custom: a custom rule cannot be derived; leave "
                                   "--recording out to learn the traces' own examples")
    substitute: dict[str, str] = {}
    for use in uses:
        old, sep, new = use.partition("=")
        old, new = old.strip(), new.strip()
        if not sep or not old or not new:
            raise click.UsageError(f"--use {use}: write OLD=NEW, e.g. --use Goto=GotoTrained")
        if old in substitute:
            raise click.UsageError(f"--use: `{old}` is substituted twice")
        substitute[old] = new

    lib = load_usable_library(library, "not trained", show_warnings=False)
    if isinstance(lib, int):
        return lib
    try:
        hfa = lib.hfa(hfa_name)
    except KeyError as error:
        raise click.UsageError(str(error.args[0])) from None
    if not replace and output is None and hfa.scope is None:
        raise click.UsageError("give -o OUT.hfa (or --replace to rewrite the original file)")

    examples = []
    diagnostics: list[Diagnostic] = []
    hashes: list[str] = []
    recorded: list[tuple[str, RecordingRule, list]] = []
    for file in files:
        header, found, problems = read_trace(file, lib, hfa=hfa.qualified,
                                             drop_truncated_last_line=drop_truncated,
                                             allow_stale=allow_stale)
        diagnostics.extend(problems)
        if header is not None:
            recorded.append((file, header.recording, found))
        else:
            examples.extend(found)
        if not any(d.is_error for d in problems):  # read once already: a regular file
            hashes.append(trace_hash(read_capped(file, MAX_TRACE_BYTES)))
    found_examples, problems = recordings(recorded, hfa, wanted_rule, mix_recordings)
    examples.extend(found_examples)
    diagnostics.extend(problems)
    _print(diagnostics)
    errors = sum(d.is_error for d in diagnostics)
    if errors:
        click.echo(f"not trained: {errors} error(s) in the traces; nothing written", err=True)
        return 1

    estimator = StateTrees(random_state=random_state, criterion=criterion,
                           min_samples_leaf=min_samples_leaf, max_depth=max_depth)
    try:
        estimator.fit(examples, hfa)
    except TrainingError as error:
        _print(error.diagnostics)
        click.echo(f"not trained: {sum(d.is_error for d in error.diagnostics)} error(s); "
                   "nothing written", err=True)
        return 1
    _print(estimator.diagnostics_)
    try:
        saved = save_trained_hfa(lib, hfa.qualified, estimator, output, new_name=new_name,
                                 trim=not no_trim, replace=replace, traces=hashes,
                                 substitute=substitute)
    except HitabError as error:
        _print(error.diagnostics)
        click.echo("not written", err=True)
        return 1

    _summary(hfa, estimator, examples, len(files), saved)
    click.echo(f"wrote {saved.path}: hfa `{saved.name}`", err=True)
    return 0


def recordings(recorded: list, hfa, wanted, mix: bool  # type: ignore[no-untyped-def]
               ) -> tuple[list, list[Diagnostic]]:
    """The examples to learn from the traces ``recorded`` ((file, rule, examples) each): each
    trace's own, or derived for the rule ``wanted`` (T114 where that is not exact); traces of
    different rules are refused (T113) unless ``mix`` (WT113), or unless ``wanted`` makes them
    one rule."""
    from hitab_dsl.diagnostics import Related, Span
    from hitab_dsl.learning.ranges import column_ranges
    from hitab_dsl.learning.recording import derivable, derive

    diagnostics: list[Diagnostic] = []
    examples: list = []
    at_header = Span(1, 1, 1, 1)
    if wanted is not None:
        once = {s: d.once or d.is_flag_state for s, d in hfa.states.items()}
        ranges = column_ranges(hfa)
        for file, rule, found in recorded:
            if not derivable(rule, wanted):
                diagnostics.append(Diagnostic(
                    "T114", f"recorded by `{rule}`: its examples cannot be turned into those of "
                    f"`{wanted}`", file, at_header,
                    "the paper rule's examples derive from any trace, any rule's from a trace "
                    "of every decision (record with stays(every=1)); leave --recording out to "
                    "learn this trace's own"))
                continue
            examples.extend(derive(found, wanted, source=rule, once=once, ranges=ranges))
        return examples, diagnostics
    if recorded:
        first_file, first_rule, _ = recorded[0]
        for file, rule, _ in recorded[1:]:
            if rule == first_rule:
                continue
            message = (f"recorded by `{rule}`, but {first_file} by `{first_rule}`: the traces "
                       "were recorded by different rules")
            related = (Related(first_file, at_header, f"recorded by `{first_rule}`"),)
            if mix:
                diagnostics.append(Diagnostic("WT113", message + "; mixed because of "
                                              "--mix-recordings", file, at_header, None, related))
            else:
                diagnostics.append(Diagnostic(
                    "T113", message, file, at_header,
                    "give --recording paper to learn the paper rule's examples from all of them, "
                    "or --mix-recordings to learn each trace's own together", related))
    for _, _, found in recorded:
        examples.extend(found)
    return examples, diagnostics


def _print(diagnostics: "list[Diagnostic] | tuple[Diagnostic, ...]") -> None:
    from hitab_dsl.learning.traces import MAX_TRACE_BYTES
    from hitab_dsl.reading import read_capped

    texts: dict[str, str] = {}
    for d in diagnostics:
        if d.path not in texts:
            try:  # the lines to show: a regular file's, never a FIFO's or a device's
                texts[d.path] = read_capped(d.path, MAX_TRACE_BYTES).decode("utf-8", "replace")
            except OSError:
                texts[d.path] = ""
    print_diagnostics(sorted(diagnostics, key=Diagnostic.sort_key), texts)


def _summary(hfa, estimator, examples, traces: int, saved) -> None:  # type: ignore[no-untyped-def]
    """Per state: examples learned and the tree's size, or why there is no tree."""
    by_source: dict[str, int] = {}
    for e in examples:
        by_source[e.source] = by_source.get(e.source, 0) + 1
    click.echo(f"hfa {hfa.qualified}: {len(examples)} example{'s' if len(examples) != 1 else ''}"
               f" from {traces} trace{'s' if traces != 1 else ''} -> {saved.name}")
    width = max(len(s) for s in hfa.states)
    click.echo(f"  {'state':<{width}}  {'examples':>8}  tree")
    for state, decl in hfa.states.items():
        count = by_source.get(state, 0)
        tree = estimator.trees_.get(state)
        if tree is not None:
            t = tree.tree_
            what = (f"{t.node_count} node{'s' if t.node_count != 1 else ''}, "
                    f"{tree.get_n_leaves()} lea{'ves' if tree.get_n_leaves() != 1 else 'f'}, "
                    f"depth {tree.get_depth()}")
            if state in hfa.rules:
                what += " (replaces the hand-written rules)"
        elif state in hfa.rules:
            what = "hand-written rules kept"
        elif decl.is_flag_state:
            what = "flag state" + (" (examples not learned)" if count else "")
        elif state in hfa.learned:
            what = "earlier learned tree kept"
        else:
            what = "no examples: stays in itself"
        if state in saved.dropped_states:
            what += " [trimmed]"
        click.echo(f"  {state:<{width}}  {count if count else '-':>8}  {what}")
    if saved.dropped_columns:
        click.echo("  trimmed features: " + ", ".join(saved.dropped_columns))
