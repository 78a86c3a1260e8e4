"""Running an experiment: its runs as tasks on a Dask cluster, results stored as they finish.

::

    summary = run_experiment(load_experiment("library/forage/experiments/exp1.toml"),
                             "out/exp1", workers=2)

Each task is a batch of runs of one treatment (``batch`` in the file), run together by one
batched engine (:class:`~hitab_dsl.engine.simulation.Simulation`; the reference interpreter
where the batched engine cannot run the library). A task carries everything it needs as text —
the library's files, the world config — so a worker needs no copy of the checkout, and runs
exactly what was hashed. Tasks are submitted with explicit keys (``exp1/groups-trained/0-24``):
Dask reruns a task whose worker died, and the client stores each task's rows once, when it
finishes (:class:`~hitab_dsl.experiments.store.Store`).

The cluster: by default a ``LocalCluster`` on 127.0.0.1, processes with one thread each, as
many workers as cores; ``scheduler="tcp://HOST:PORT"`` uses an existing one (its workers must
have this package installed).
"""

from __future__ import annotations

import json
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from hitab_dsl.experiments.grid import column_type, column_value, short_name, value_text
from hitab_dsl.experiments.spec import Experiment, library_texts
from hitab_dsl.experiments.store import DamagedPart, Store

if TYPE_CHECKING:  # plan and progress import this module
    from hitab_dsl.experiments.plan import Plan
    from hitab_dsl.experiments.progress import Progress


class ExperimentError(RuntimeError):
    """The experiment cannot be run as asked (results of another experiment, a bad address)."""


@dataclass
class Summary:
    experiment: str
    folder: Path
    runs: int  # asked for
    stored: int  # finished, in the folder now
    failed: int
    skipped: int  # already stored when resuming
    seconds: float
    workers: int
    by_treatment: dict[str, dict[str, float]] = field(default_factory=dict)


def versions() -> dict[str, str]:
    """The versions a result depends on."""
    import platform
    from importlib.metadata import version

    import numba
    import pymunk
    import sklearn

    return {"hitab_dsl": version("hitab_dsl"), "python": platform.python_version(),
            "numpy": np.__version__, "numba": numba.__version__, "pymunk": pymunk.version,
            "scikit-learn": sklearn.__version__}


# ---- tasks ------------------------------------------------------------------------------------


#: --specialize: auto writes out the pass of a treatment whose runs repay the compile (and runs
#: one already written here for the others), yes every forage treatment's, no none (the
#: general pass, even where one is written already).
SPECIALIZE_CHOICES = ("auto", "yes", "no")


def tasks(experiment: Experiment, done: set[tuple[str, str, int]],
          only: "Selection | None" = None, specialize: str = "auto") -> list[dict[str, Any]]:
    """The runs still to do, as task payloads of at most ``batch`` runs of one treatment in
    one cell. ``done``: (cell id, treatment, run) of the runs stored; ``only``: the cells and
    treatments chosen (``--only``); ``specialize``: one of SPECIALIZE_CHOICES, and each task's
    ``specialize`` is then "yes" (write the pass out), "cached" (use it if written) or "no"."""
    if specialize not in SPECIALIZE_CHOICES:
        raise ValueError(f"specialize must be one of {SPECIALIZE_CHOICES}, not {specialize!r}")
    library = library_texts(experiment.library, experiment.library_path)
    common = {"experiment": experiment.name, "steps": experiment.steps,
              "ticks": experiment.sample_ticks(), "seed": experiment.seed,
              "library": library, "library_hash": experiment.library_hash(),
              "experiment_hash": experiment.file_hash(), "versions": json.dumps(versions(),
                                                                               sort_keys=True)}
    factors = {f.name: f for f in experiment.grid.factors} if experiment.grid else {}
    out = []
    for cell in experiment.cells:
        if only is not None and not only.takes_cell(cell):
            continue
        columns = {name: column_value(factors[name], value)
                   for name, value in cell.values.items()}
        for treatment in cell.treatments:
            if only is not None and not only.takes_treatment(treatment.name):
                continue
            todo = [i for i in range(experiment.runs)
                    if (cell.id, treatment.name, i) not in done]
            for start in range(0, len(todo), experiment.batch):
                runs = todo[start:start + experiment.batch]
                where = f"{cell.id}/" if cell.id else ""
                out.append({**common, "treatment": treatment.name, "runs": runs,
                            "spawn": list(experiment.treatment_seed(treatment.name).spawn_key),
                            "world_text": treatment.world_text,
                            "world_name": treatment.world.name,
                            "world_overrides": treatment.overrides(),
                            "layout": treatment.layout, "hfa": treatment.hfa,
                            "arguments": treatment.arguments, "behaviors": treatment.behaviors,
                            "agents": treatment.agents,
                            "config_hash": treatment.digest(),
                            "cell": cell.id, "cell_columns": columns,
                            "specialize": _specialize(experiment, treatment, specialize),
                            "key": f"{experiment.name}/{where}{treatment.name}/"
                                   f"{runs[0]}-{runs[-1]}"})
    return out


def _specialize(experiment: Experiment, treatment, choice: str) -> str:
    """A treatment's tasks' pass: "yes" where its runs repay writing out and compiling it
    (every task of the treatment shares the compiled code, on every worker of the machine) or
    where asked, "no" where asked, else "cached". Only the forage world has a pass to write."""
    from hitab_dsl.engine.specialize import worth_specializing
    from hitab_dsl.worlds.config import ForageConfig

    if choice == "no":
        return "no"
    forage = isinstance(treatment.config, ForageConfig)
    if forage and (choice == "yes" or worth_specializing(
            len(experiment.cells) * experiment.runs * experiment.steps * treatment.agents)):
        return "yes"
    return "cached"


#: A task's ``specialize`` as Simulation's.
_PASSES = {"yes": True, "cached": "cached", "no": False}


def task_name(task: dict[str, Any]) -> str:
    """The task's part in the results folder: ``<treatment>-<first>-<last>``, inside its
    cell's folder in a grid."""
    name = f"{task['treatment']}-{task['runs'][0]:04d}-{task['runs'][-1]:04d}"
    return f"{task['cell']}/{name}" if task.get("cell") else name


def _row(task: dict[str, Any], run: int, **fields) -> dict[str, Any]:
    """One run's row: what every row carries (the task's identity, the run's seed, a grid
    cell's id and values), then ``fields``."""
    row = {k: task[k] for k in ("experiment", "treatment", "steps", "library_hash",
                                "experiment_hash", "versions", "config_hash")}
    row.update(run=run, seed_entropy=str(task["seed"]), spawn_key=[*task["spawn"], run],
               ticks=task["ticks"], error="")
    if task.get("cell"):
        row.update(cell=task["cell"], **task["cell_columns"])
    row.update(fields)
    return row


def failed_rows(task: dict[str, Any], message: str) -> list[dict[str, Any]]:
    return [_row(task, run, status="failed", error=message, values=[], final=-1, engine="",
                 seconds=0.0) for run in task["runs"]]


PROGRESS_TOPIC = "hitab-progress"
PROGRESS_EVERY = 2.0
"""Seconds between a task's progress events (run-ticks done), sent to the client through
Dask's event log."""


def _progress_sender(task: dict[str, Any]):
    """``(every, callback)`` for Simulation.run: the callback tells the client how many ticks
    the task's runs have done, at most every PROGRESS_EVERY seconds; None outside a Dask
    worker."""
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):
        return 0, None
    last = [time.monotonic()]

    def send(tick: int) -> None:
        now = time.monotonic()
        if now - last[0] >= task.get("event_every", PROGRESS_EVERY):
            last[0] = now
            worker.log_event(PROGRESS_TOPIC, {"key": task["key"], "tick": int(tick)})

    # A call every few hundred ticks costs nothing beside them (a tick is ~0.1-1 ms).
    return max(1, min(500, task["steps"] // 20)), send


def _tell_compile(task: dict[str, Any], sim) -> None:
    """Tell the client what the first tick's compile of a written pass took (on a Dask
    worker; specialize.FirstCall: one process of the machine compiles, the others wait)."""
    first = getattr(getattr(sim, "_batched", None), "first_call", None)
    if first is None or not (first.compiled or first.seconds >= 1.0):
        return
    try:
        from distributed import get_worker

        get_worker().log_event(PROGRESS_TOPIC, {
            "key": task["key"], "tick": 1, "treatment": task["treatment"],
            "compile": round(first.seconds, 1), "compiled": bool(first.compiled)})
    except (ImportError, ValueError):  # not on a worker
        pass


def run_task(task: dict[str, Any]) -> list[dict[str, Any]]:
    """Run one task's runs (on a worker); one row per run. A run that raises is a row with
    ``status = "failed"`` and the error, not a lost run."""
    start = time.perf_counter()
    rows = []
    try:
        sim = _simulation(task)
        every, send = _progress_sender(task)
        sim.run(min(1, task["steps"]), every, send)  # the first tick compiles, if anything
        _tell_compile(task, sim)
        sim.run(task["steps"] - min(1, task["steps"]), every, send)
        series = sim.metric()
        ticks = np.array(task["ticks"], dtype=np.int64)
        seconds = (time.perf_counter() - start) / len(task["runs"])
        for index, run in enumerate(task["runs"]):
            values = series[index, ticks - 1]
            rows.append(_row(task, run, status="ok", values=[int(v) for v in values],
                             final=int(series[index, -1]), engine=sim.engine,
                             seconds=seconds))
    except Exception as error:  # recorded per run, with its seed: not dropped
        rows = failed_rows(task, f"{type(error).__name__}: {error}")
    return rows


def _simulation(task: dict[str, Any]):
    from hitab_dsl.engine.check import trained_stand_ins
    from hitab_dsl.engine.simulation import Simulation
    from hitab_dsl.model import load_library
    from hitab_dsl.worlds.config import check_world_config

    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder)
        for name, text in task["library"].items():
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            (root / name).write_text(text, encoding="utf-8")
        library = load_library(root)
    if not library.ok:
        raise RuntimeError(f"the library has errors: {library.errors[0].message}")
    config, problems = check_world_config(task["world_text"], task["world_name"],
                                          task.get("world_overrides"))
    if config is None:
        raise RuntimeError(f"{task['world_name']}: {problems[0].message}")
    substitute = trained_stand_ins(library) if task["behaviors"] == "trained" else {}
    seed = np.random.SeedSequence(task["seed"], spawn_key=tuple(task["spawn"]))
    return Simulation(library, config, layout=task["layout"], hfa=task["hfa"],
                      arguments=task["arguments"] or None, seed=seed, runs=task["runs"],
                      specialize=_PASSES[task.get("specialize", "cached")],
                      substitute=substitute)


# ---- choosing cells and treatments (--only) --------------------------------------------------


@dataclass(frozen=True)
class Selection:
    """What ``--only`` chose: treatments by name, cells by ``FACTOR=VALUE`` (the factor's full
    or short name; a number matches 300 and 300.0) or by id. Empty parts choose everything."""

    treatments: frozenset[str] = frozenset()
    cells: frozenset[str] = frozenset()  # cell ids
    chose_cells: bool = False

    def takes_treatment(self, name: str) -> bool:
        return not self.treatments or name in self.treatments

    def takes_cell(self, cell) -> bool:
        return not self.chose_cells or cell.id in self.cells


def select(experiment: Experiment, only: tuple[str, ...]) -> Selection | None:
    """The cells and treatments ``only`` names; ExperimentError for one that names nothing.
    Values of one factor widen the choice; of several factors, narrow it."""
    if not only:
        return None
    names = [t.name for t in experiment.treatments]
    treatments: set[str] = set()
    by_factor: dict[str, set[str]] = {}
    ids = {cell.id for cell in experiment.cells if cell.id}
    chosen_ids: set[str] = set()
    factors = {f.name: f for f in experiment.grid.factors} if experiment.grid else {}
    short = {short_name(name): name for name in factors}
    for item in only:
        if item in names:
            treatments.add(item)
        elif item in ids:
            chosen_ids.add(item)
        elif "=" in item:
            key, text = item.split("=", 1)
            name = key if key in factors else short.get(key)
            if name is None:
                raise ExperimentError(f"--only {item}: the experiment has no grid factor "
                                      f"`{key}`" + (f" ({', '.join(factors)})" if factors else
                                                    " (it has no grid)"))
            matching = {cell.id for cell in experiment.cells
                        if _same_value(cell.values[name], text)}
            if not matching:
                values = ", ".join(value_text(v) for v in factors[name].values)
                raise ExperimentError(f"--only {item}: `{name}` has no value {text} "
                                      f"({values})")
            by_factor.setdefault(name, set()).update(matching)
        else:
            raise ExperimentError(f"--only {item}: the experiment has no treatment `{item}` "
                                  f"({', '.join(names)})" + (
                                      "; cells are chosen as FACTOR=VALUE" if factors else ""))
    cells = set(ids) if by_factor else set()
    for matching in by_factor.values():
        cells &= matching
    cells |= chosen_ids
    return Selection(frozenset(treatments), frozenset(cells), bool(by_factor or chosen_ids))


def _same_value(value: Any, text: str) -> bool:
    if value_text(value) == text or str(value) == text:
        return True
    try:
        return not isinstance(value, bool) and isinstance(value, (int, float)) and \
            float(text) == float(value)
    except ValueError:
        return False


# ---- the experiment ---------------------------------------------------------------------------


def manifest_of(experiment: Experiment) -> dict[str, Any]:
    manifest = {"experiment": experiment.name, "title": experiment.title,
                "file": str(experiment.path), "experiment_hash": experiment.file_hash(),
                "library": str(experiment.library_path),
                "library_hash": experiment.library_hash(),
                "steps": experiment.steps, "runs": experiment.runs,
                "sample_every": experiment.sample_every, "seed": experiment.seed,
                "metric": experiment.metric,
                "order": [t.name for t in experiment.treatments],
                "treatments": {t.name: {"label": t.label, "what": t.what,
                                        "behaviors": t.behaviors, "world": t.world.name,
                                        "agents": t.agents, "digest": t.digest()}
                               for t in experiment.treatments},
                "comparisons": [{"a": c.a, "b": c.b, "claim": c.claim}
                                for c in experiment.comparisons],
                "versions": versions()}
    if experiment.grid is not None:
        manifest["grid"] = {"factors": [{"name": f.name, "values": list(f.values)}
                                        for f in experiment.grid.factors],
                            "max_cells": experiment.grid.max_cells}
        manifest["cells"] = [{"id": cell.id, "index": cell.index, "label": cell.label,
                              "values": cell.values,
                              "digests": {t.name: t.digest() for t in cell.treatments}}
                             for cell in experiment.cells]
    return manifest


def digests(manifest: dict[str, Any]) -> dict[tuple[str, str], str]:
    """{(cell id, treatment): digest} of what a manifest's runs run (cell "" without a
    grid)."""
    if "cells" in manifest:
        return {(cell["id"], name): digest for cell in manifest["cells"]
                for name, digest in cell["digests"].items()}
    return {("", name): t.get("digest") for name, t in manifest.get("treatments", {}).items()}


def changes(stored: dict[str, Any], now: dict[str, Any],
            holding: set[tuple[str, str]] | None = None) -> tuple[list[str], list[str]]:
    """(what changed that the stored results depend on, what changed that they do not), in
    words: the sizes, the seed, or what a stored treatment runs (its definition, its world,
    the program compiled for it; in a grid, in each cell) against the experiment file's or
    the library's text. ``holding``: the (cell, treatment) pairs with runs stored (default:
    every one the manifest names); one with none stored may change freely, and a grid may
    gain cells."""
    matters, noted = [], []
    for key in ("steps", "sample_every", "seed"):
        if stored.get(key) != now[key]:
            matters.append(f"{key} was {stored.get(key)}, is now {now[key]}")
    before, after = digests(stored), digests(now)
    labels = {cell["id"]: cell["label"] for cell in now.get("cells", [])}
    for (cell, name), digest in after.items():
        if holding is not None and (cell, name) not in holding:
            continue
        if (cell, name) in before and before[(cell, name)] != digest:
            where = f" in the cell {labels.get(cell, cell)}" if cell else ""
            matters.append(f"treatment `{name}`{where} changed (its definition, its world "
                           "config or the HFAs it runs)")
    if stored.get("experiment_hash") != now["experiment_hash"] and not matters:
        noted.append(f"the experiment file {now['file']} changed, but not what the stored "
                     "runs ran")
    if stored.get("library_hash") != now["library_hash"] and not matters:
        noted.append(f"the library {now['library']} changed, but not what the stored runs ran")
    return matters, noted


def run_experiment(experiment: Experiment, folder: str | Path, *, scheduler: str | None = None,
                   workers: int | None = None, resume: bool = False, fresh: bool = False,
                   redo: tuple[str, ...] = (), only: tuple[str, ...] = (),
                   plan: Plan | None = None,
                   progress: Callable[[Progress], None] | None = None,
                   note: Callable[[str], None] | None = None,
                   progress_every: float = 1.0,
                   event_every: float = PROGRESS_EVERY,
                   security: str | Path | None = None, insecure: bool = False,
                   specialize: str = "auto") -> Summary:
    """Run every run of ``experiment`` not stored yet in ``folder`` (see the module doc).
    ``progress(Progress)`` is called as runs advance (run-ticks from inside the tasks), at
    least every ``progress_every`` seconds (each task reports its ticks every
    ``event_every``); ``note(text)`` gets the messages worth telling
    (a resumed folder, a warning about the scheduler's address). ``only``: run just these
    treatments' or cells' missing runs (:func:`select`; the others stay as stored).
    ``plan`` (:func:`~hitab_dsl.experiments.plan.make_plan`): its timing weighs the tasks
    and gives the first estimate of the time left. ``scheduler``, ``security``,
    ``insecure``: :func:`hitab_dsl.experiments.cluster.connect`. ``specialize``: which
    treatments run a pass written out for their plan (:data:`SPECIALIZE_CHOICES`); the
    numbers are the same either way."""
    from hitab_dsl.experiments.progress import Tracker

    note = note or (lambda text: None)
    from hitab_dsl.atomic import WriteError
    from hitab_dsl.experiments.cluster import ClusterError, check_address, connect
    from hitab_dsl.outputs import check_output_folder

    try:
        check_output_folder(folder)
        if scheduler is not None:  # an address refused before anything is stored or sent
            check_address(scheduler, insecure=insecure)
    except (WriteError, ClusterError) as error:
        raise ExperimentError(str(error)) from None
    store = Store(folder, schema=result_schema(experiment))
    manifest = manifest_of(experiment)
    for name in redo:
        if name not in manifest["treatments"]:
            raise ExperimentError(f"--redo {name}: the experiment has no treatment "
                                  f"`{name}` ({', '.join(manifest['treatments'])})")
    selection = select(experiment, only)
    try:
        stored = None if fresh else store.manifest()
    except DamagedPart as error:
        raise ExperimentError(f"{error}: cannot tell what these results belong to (restore it, "
                              "or --fresh to start over)") from None
    if fresh:
        store.clear()
        stored = None
    elif stored is not None or store.holds_results():
        if not resume:
            raise ExperimentError(f"{store.folder} already holds results of experiment "
                                  f"`{(stored or {}).get('experiment', '?')}`: --resume to "
                                  "continue it, --fresh to start over")
        if stored is not None and stored.get("experiment") != experiment.name:
            raise ExperimentError(f"{store.folder} holds experiment `{stored.get('experiment')}`"
                                  f", not `{experiment.name}`: choose another --out, or --fresh")
        for damaged in store.damaged():  # never deleted: moved aside, its runs run again
            moved = store.move_aside(damaged.path)
            note(f"damaged: {damaged.path} {damaged.why}; moved to {moved}, its runs run again")
        for name in redo:  # run these treatments again: forget their stored runs
            store.clear_treatment(name)
        holding = {(cell, treatment) for cell, treatment, _ in store.done()}
        matters, noted = changes(stored or {}, manifest, holding)
        if matters:
            raise ExperimentError("cannot resume: " + "; ".join(matters) + " since these "
                                  "results were stored (--redo TREATMENT runs one again, "
                                  "--fresh starts over)")
        for text in noted:
            note(f"note: {text}")
        store.clear_failed()
    store.write_manifest(manifest)
    done = store.done() if resume and not fresh else set()
    skipped = sum(1 for cell in experiment.cells for t in cell.treatments
                  for i in range(experiment.runs) if (cell.id, t.name, i) in done)
    if skipped:
        note(f"resuming: {skipped} run(s) already stored in {store.folder}")
    work = tasks(experiment, done, selection, specialize)
    for task in work:
        task["event_every"] = event_every
    total = sum(len(t["runs"]) for t in work)
    failed = finished = 0
    try:
        client, cluster = connect(scheduler, workers, note, security=security,
                                  insecure=insecure)
    except ClusterError as error:
        raise ExperimentError(str(error)) from None
    start = time.perf_counter()  # the work's rate is measured from here, the cluster up
    tracker = Tracker(work, plan)
    lock = threading.Lock()
    compiles: list[dict[str, Any]] = []  # first ticks that compiled or waited on a compile

    def tell_compiles() -> None:
        with lock:
            told, compiles[:] = list(compiles), []
        for message in sorted(told, key=lambda m: not m["compiled"]):  # the compile first
            seconds = message["compile"]
            note(f"{message['treatment']}: compiled its pass in {seconds:.0f} s (once for this "
                 "machine; other workers wait and load it)" if message["compiled"] else
                 f"{message['treatment']}: waited {seconds:.0f} s for another worker's compile "
                 "of its pass, then loaded it")

    def on_event(event) -> None:  # on the client's event loop thread
        message = event[1] if isinstance(event, tuple) else event
        if isinstance(message, dict) and "key" in message:
            with lock:
                tracker.advance(message["key"], int(message.get("tick", 0)))
                if "compile" in message:
                    compiles.append(message)

    def report() -> None:
        if progress:
            with lock:
                state = tracker.state(finished, total, time.perf_counter() - start)
            progress(state)

    try:
        size = len(client.scheduler_info().get("workers", {})) or (workers or 1)
        tracker.workers = size
        client.subscribe_topic(PROGRESS_TOPIC, on_event)
        futures = [client.submit(run_task, task, key=task["key"], pure=False) for task in work]
        by_key = {task["key"]: task for task in work}
        from distributed import as_completed

        report()
        pending = as_completed(futures)
        shown = time.perf_counter()
        while not pending.is_empty():
            if not pending.has_ready():
                time.sleep(0.1)
                tell_compiles()
                if time.perf_counter() - shown >= progress_every:
                    report()
                    shown = time.perf_counter()
                continue
            future = next(pending)
            task = by_key[future.key]
            try:
                rows = future.result()
            except Exception as error:  # the task could not run at all (a worker kept dying)
                rows = failed_rows(task, f"{type(error).__name__}: {error}")
            store.write(task_name(task), rows)
            failed += sum(1 for r in rows if r["status"] != "ok")
            finished += len(rows)
            with lock:
                tracker.finish(task["key"])
            future.release()
            report()
            shown = time.perf_counter()
    finally:
        try:
            client.unsubscribe_topic(PROGRESS_TOPIC)
        except Exception:  # the client may be gone already; it is being closed anyway
            pass
        client.close()
        if cluster is not None:
            cluster.close()
    return _summary(experiment, store, skipped, failed, time.perf_counter() - start, size)


def result_schema(experiment: Experiment):
    """The Parquet schema of an experiment's rows: the store's, and in a grid the cell's id
    and one column per factor (its full name, ``world.arena``), typed by its values."""
    import pyarrow as pa

    from hitab_dsl.experiments.store import SCHEMA

    if experiment.grid is None:
        return SCHEMA
    extra = [pa.field("cell", pa.string())] + [pa.field(f.name, column_type(f))
                                               for f in experiment.grid.factors]
    return pa.schema([*SCHEMA, *extra])


def _summary(experiment: Experiment, store: Store, skipped: int, failed: int, seconds: float,
             workers: int) -> Summary:
    cells = {cell.id for cell in experiment.cells}
    rows = [r for r in store.rows(include_failed=False) if r.get("cell", "") in cells]
    by_treatment: dict[str, dict[str, float]] = {}
    for treatment in experiment.treatments:
        finals = [r["final"] for r in rows if r["treatment"] == treatment.name]
        by_treatment[treatment.name] = {"runs": len(finals),
                                        "mean_final": float(np.mean(finals)) if finals else 0.0}
    return Summary(experiment.name, store.folder,
                   experiment.runs * len(experiment.treatments) * len(experiment.cells),
                   len(rows), failed, skipped, seconds, workers, by_treatment)


__all__ = ["ExperimentError", "Selection", "Summary", "failed_rows", "result_schema",
           "run_experiment", "run_task", "select", "tasks", "versions"]
