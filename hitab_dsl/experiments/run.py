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
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from hitab_dsl.experiments.spec import Experiment, library_texts
from hitab_dsl.experiments.store import Store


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


def tasks(experiment: Experiment, done: set[tuple[str, int]]) -> list[dict[str, Any]]:
    """The runs still to do, as task payloads of at most ``batch`` runs of one treatment."""
    library = library_texts(experiment.library, experiment.library_path)
    common = {"experiment": experiment.name, "steps": experiment.steps,
              "ticks": experiment.sample_ticks(), "seed": experiment.seed,
              "library": library, "library_hash": experiment.library_hash(),
              "experiment_hash": experiment.file_hash(), "versions": json.dumps(versions(),
                                                                               sort_keys=True)}
    out = []
    for treatment in experiment.treatments:
        todo = [i for i in range(experiment.runs) if (treatment.name, i) not in done]
        for start in range(0, len(todo), experiment.batch):
            runs = todo[start:start + experiment.batch]
            out.append({**common, "treatment": treatment.name, "runs": runs,
                        "spawn": list(experiment.treatment_seed(treatment.name).spawn_key),
                        "world_text": treatment.world_text, "world_name": treatment.world.name,
                        "layout": treatment.layout, "hfa": treatment.hfa,
                        "arguments": treatment.arguments, "behaviors": treatment.behaviors,
                        "config_hash": treatment.digest(),
                        "specialize": _worth_specializing(experiment, treatment),
                        "key": f"{experiment.name}/{treatment.name}/{runs[0]}-{runs[-1]}"})
    return out


def _worth_specializing(experiment: Experiment, treatment) -> bool:
    """Whether a treatment's runs repay writing out and compiling its pass (every task of the
    treatment shares the compiled code, on every worker of the machine)."""
    from hitab_dsl.engine.specialize import worth_specializing
    from hitab_dsl.worlds.config import ForageConfig

    return isinstance(treatment.config, ForageConfig) and worth_specializing(
        experiment.runs * experiment.steps * treatment.agents)


def task_name(task: dict[str, Any]) -> str:
    return f"{task['treatment']}-{task['runs'][0]:04d}-{task['runs'][-1]:04d}"


def run_task(task: dict[str, Any]) -> list[dict[str, Any]]:
    """Run one task's runs (on a worker); one row per run. A run that raises is a row with
    ``status = "failed"`` and the error, not a lost run."""
    start = time.perf_counter()
    rows = []
    base = {k: task[k] for k in ("experiment", "treatment", "steps", "library_hash",
                                 "experiment_hash", "versions", "config_hash")}

    def row(run: int, **fields) -> dict[str, Any]:
        return {**base, "run": run, "seed_entropy": str(task["seed"]),
                "spawn_key": [*task["spawn"], run], "ticks": task["ticks"], "error": "",
                **fields}

    try:
        sim = _simulation(task)
        sim.run(task["steps"])
        series = sim.metric()
        ticks = np.array(task["ticks"], dtype=np.int64)
        seconds = (time.perf_counter() - start) / len(task["runs"])
        for index, run in enumerate(task["runs"]):
            values = series[index, ticks - 1]
            rows.append(row(run, status="ok", values=[int(v) for v in values],
                            final=int(series[index, -1]), engine=sim.engine, seconds=seconds))
    except Exception as error:  # recorded per run, with its seed: not dropped
        message = f"{type(error).__name__}: {error}"
        for run in task["runs"]:
            rows.append(row(run, status="failed", error=message, values=[], final=-1,
                            engine="", seconds=0.0))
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
    config, problems = check_world_config(task["world_text"], task["world_name"])
    if config is None:
        raise RuntimeError(f"{task['world_name']}: {problems[0].message}")
    substitute = trained_stand_ins(library) if task["behaviors"] == "trained" else {}
    seed = np.random.SeedSequence(task["seed"], spawn_key=tuple(task["spawn"]))
    return Simulation(library, config, layout=task["layout"], hfa=task["hfa"],
                      arguments=task["arguments"] or None, seed=seed, runs=task["runs"],
                      specialize=True if task.get("specialize") else "cached",
                      substitute=substitute)


# ---- the experiment ---------------------------------------------------------------------------


def manifest_of(experiment: Experiment) -> dict[str, Any]:
    return {"experiment": experiment.name, "title": experiment.title,
            "file": str(experiment.path), "experiment_hash": experiment.file_hash(),
            "library": str(experiment.library_path), "library_hash": experiment.library_hash(),
            "steps": experiment.steps, "runs": experiment.runs,
            "sample_every": experiment.sample_every, "seed": experiment.seed,
            "metric": experiment.metric,
            "order": [t.name for t in experiment.treatments],
            "treatments": {t.name: {"label": t.label, "what": t.what, "behaviors": t.behaviors,
                                    "world": t.world.name, "agents": t.agents,
                                    "digest": t.digest()} for t in experiment.treatments},
            "comparisons": [{"a": c.a, "b": c.b, "claim": c.claim}
                            for c in experiment.comparisons],
            "versions": versions()}


def changes(stored: dict[str, Any], now: dict[str, Any],
            holding: set[str] | None = None) -> tuple[list[str], list[str]]:
    """(what changed that the stored results depend on, what changed that they do not), in
    words: the sizes, the seed, or what a stored treatment runs (its definition, its world,
    the program compiled for it) against the experiment file's or the library's text.
    ``holding``: the treatments with runs stored (default: every treatment the manifest
    names); a treatment with none stored may change freely."""
    matters, noted = [], []
    for key in ("steps", "sample_every", "seed"):
        if stored.get(key) != now[key]:
            matters.append(f"{key} was {stored.get(key)}, is now {now[key]}")
    for name, treatment in now["treatments"].items():
        before = stored.get("treatments", {}).get(name)
        if holding is not None and name not in holding:
            continue
        if before is not None and before.get("digest") != treatment["digest"]:
            matters.append(f"treatment `{name}` changed (its definition, its world config or "
                           "the HFAs it runs)")
    if stored.get("experiment_hash") != now["experiment_hash"] and not matters:
        noted.append(f"the experiment file {now['file']} changed, but not what the stored "
                     "runs ran")
    if stored.get("library_hash") != now["library_hash"] and not matters:
        noted.append(f"the library {now['library']} changed, but not what the stored runs ran")
    return matters, noted


def run_experiment(experiment: Experiment, folder: str | Path, *, scheduler: str | None = None,
                   workers: int | None = None, resume: bool = False, fresh: bool = False,
                   redo: tuple[str, ...] = (), only: tuple[str, ...] = (),
                   progress: Callable[[int, int, float], None] | None = None,
                   note: Callable[[str], None] | None = None) -> Summary:
    """Run every run of ``experiment`` not stored yet in ``folder`` (see the module doc).
    ``progress(done, total, elapsed)`` is called as runs finish; ``note(text)`` gets the
    messages worth telling (a resumed folder, a warning about the scheduler's address).
    ``only``: run just these treatments' missing runs (the others stay as stored)."""
    note = note or (lambda text: None)
    store = Store(folder)
    manifest = manifest_of(experiment)
    for name in (*redo, *only):
        if name not in manifest["treatments"]:
            option = "--redo" if name in redo else "--only"
            raise ExperimentError(f"{option} {name}: the experiment has no treatment "
                                  f"`{name}` ({', '.join(manifest['treatments'])})")
    stored = store.manifest()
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
        for name in redo:  # run these treatments again: forget their stored runs
            store.clear_treatment(name)
            (stored or {}).get("treatments", {}).pop(name, None)
        holding = {treatment for treatment, _ in store.done()}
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
    skipped = sum(1 for t in experiment.treatments for i in range(experiment.runs)
                  if (t.name, i) in done)
    if skipped:
        note(f"resuming: {skipped} run(s) already stored in {store.folder}")
    work = [task for task in tasks(experiment, done) if not only or task["treatment"] in only]
    total = sum(len(t["runs"]) for t in work)
    start = time.perf_counter()
    failed = finished = 0
    client, cluster = _client(scheduler, workers, note)
    try:
        size = len(client.scheduler_info().get("workers", {})) or (workers or 1)
        futures = [client.submit(run_task, task, key=task["key"], pure=False) for task in work]
        by_key = {task["key"]: task for task in work}
        from distributed import as_completed

        if progress:
            progress(0, total, 0.0)
        for future in as_completed(futures):
            task = by_key[future.key]
            try:
                rows = future.result()
            except Exception as error:  # the task could not run at all (a worker kept dying)
                message = f"{type(error).__name__}: {error}"
                rows = [{"experiment": experiment.name, "treatment": task["treatment"],
                         "run": run, "status": "failed", "error": message,
                         "seed_entropy": str(task["seed"]), "spawn_key": [*task["spawn"], run],
                         "ticks": task["ticks"], "values": [], "final": -1, "engine": "",
                         "steps": task["steps"], "config_hash": task["config_hash"],
                         "library_hash": task["library_hash"],
                         "experiment_hash": task["experiment_hash"],
                         "versions": task["versions"], "seconds": 0.0} for run in task["runs"]]
            store.write(task_name(task), rows)
            failed += sum(1 for r in rows if r["status"] != "ok")
            finished += len(rows)
            future.release()
            if progress:
                progress(finished, total, time.perf_counter() - start)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return _summary(experiment, store, skipped, failed, time.perf_counter() - start, size)


def _summary(experiment: Experiment, store: Store, skipped: int, failed: int, seconds: float,
             workers: int) -> Summary:
    rows = store.rows(include_failed=False)
    by_treatment: dict[str, dict[str, float]] = {}
    for treatment in experiment.treatments:
        finals = [r["final"] for r in rows if r["treatment"] == treatment.name]
        by_treatment[treatment.name] = {"runs": len(finals),
                                        "mean_final": float(np.mean(finals)) if finals else 0.0}
    return Summary(experiment.name, store.folder, experiment.runs * len(experiment.treatments),
                   len(rows), failed, skipped, seconds, workers, by_treatment)


def _client(scheduler: str | None, workers: int | None, note: Callable[[str], None]):
    """A Dask client: on an existing scheduler, or on a LocalCluster made here (loopback)."""
    import logging
    import os

    from distributed import Client, LocalCluster

    if scheduler is not None:
        if not scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
            raise ExperimentError(f"a scheduler address looks like tcp://HOST:PORT, not "
                                  f"{scheduler!r}")
        host = scheduler.split("://", 1)[1].rsplit(":", 1)[0].strip("[]")
        if not scheduler.startswith("tls://") and host not in ("127.0.0.1", "localhost", "::1"):
            note(f"warning: {scheduler} is neither loopback nor TLS: tasks (the library's "
                 "text) travel unencrypted")
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError) as error:
            raise ExperimentError(f"cannot reach the scheduler at {scheduler}: {error}") from None
    import warnings

    count = workers or os.cpu_count() or 1
    with warnings.catch_warnings():
        # The scheduler's small HTTP server moves to a free port when 8787 is taken (another
        # cluster on this machine) and warns: nothing to act on.
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        cluster = LocalCluster(n_workers=count, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None,
                               silence_logs=logging.ERROR)
    return Client(cluster), cluster


__all__ = ["ExperimentError", "Summary", "run_experiment", "run_task", "tasks", "versions"]
