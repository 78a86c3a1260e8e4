"""How far an experiment has got, from inside its tasks, and one estimate of the time left.

Each task tells the client how many ticks its runs have done (run.py sends Dask events every
few seconds), so progress moves while a long task runs, not only when one ends. The work of a
task is weighed by its plan's timing (:mod:`hitab_dsl.experiments.plan`: seconds per run-tick
of its treatment in its cell), else by its agent-steps, so the rate stays steady whichever
treatments are running. The time left is the work left over the rate measured since 1% of
the work was done (the start — the cluster, loading, compiling the passes — is left out of the
rate; the plan's estimate is printed before the run). It is shown as one figure that only
comes down: a new estimate replaces it only when lower than the last one less the time since,
so the figure does not jump up and down. Only if the work outlasts the figure is it estimated
afresh.

:class:`Report` prints it: a bar on a terminal or in a notebook (tqdm), otherwise a plain line
at least every ``every`` seconds (10 by default).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Any, TextIO

MIN_MEASURED = 0.01
"""The share of the work done before the measured rate replaces the plan's estimate."""


@dataclass(frozen=True)
class Progress:
    runs_done: int  # runs stored
    runs_total: int  # runs this command runs
    fraction: float  # of the work, from the ticks the tasks report
    elapsed: float  # seconds since the first task was submitted
    eta: float | None  # seconds left; None until there is anything to estimate from

    @property
    def runs_equivalent(self) -> float:
        """The work done, in runs (fractional: runs part-way count in part)."""
        return self.fraction * self.runs_total


class Tracker:
    """Ticks reported by tasks -> the share of the work done and the time left."""

    def __init__(self, work: list[dict[str, Any]], plan=None, workers: int = 1):
        self.workers = workers
        self.plan = plan
        self.weight: dict[str, float] = {}
        self.steps: dict[str, int] = {}
        for task in work:
            per_tick = plan.cost_of(task["cell"], task["treatment"]) if plan is not None \
                else float(task.get("agents", 1))
            self.weight[task["key"]] = per_tick * task["steps"] * len(task["runs"])
            self.steps[task["key"]] = task["steps"]
        self.total = sum(self.weight.values()) or 1.0
        self.ticks: dict[str, int] = {}
        self.finished: set[str] = set()
        self._shown: float | None = None
        self._shown_at = 0.0
        self._anchor: tuple[float, float] | None = None  # (elapsed, fraction) at 1% done

    def advance(self, key: str, tick: int) -> None:
        if key in self.weight and key not in self.finished:
            self.ticks[key] = max(self.ticks.get(key, 0), min(tick, self.steps[key]))

    def finish(self, key: str) -> None:
        self.finished.add(key)

    def fraction(self) -> float:
        done = sum(self.weight[k] for k in self.finished)
        done += sum(self.weight[k] * t / self.steps[k] for k, t in self.ticks.items()
                    if k not in self.finished)
        return min(1.0, done / self.total)

    def state(self, runs_done: int, runs_total: int, elapsed: float) -> Progress:
        fraction = self.fraction()
        estimate: float | None = None
        if fraction >= 1.0:
            estimate = 0.0
        elif fraction >= MIN_MEASURED and elapsed > 0:
            if self._anchor is None:
                self._anchor = (elapsed, fraction)
            since, done = elapsed - self._anchor[0], fraction - self._anchor[1]
            if since > 0 and done > 0:
                estimate = since / done * (1.0 - fraction)
        if estimate is not None:
            left = None if self._shown is None else self._shown - (elapsed - self._shown_at)
            if left is None or left <= 0 < estimate:  # nothing shown yet, or overdue
                shown = estimate
            else:
                shown = min(left, estimate)
            self._shown, self._shown_at = shown, elapsed
        return Progress(runs_done, runs_total, fraction, elapsed, self._shown)


def duration(seconds: float) -> str:
    """12 s, 4 min 10 s, 2 h 05 min."""
    seconds = max(0, int(round(seconds)))
    if seconds < 90:
        return f"{seconds} s"
    minutes, seconds = divmod(seconds, 60)
    if minutes < 90:
        return f"{minutes} min {seconds:02d} s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min"


def line(p: Progress) -> str:
    left = "" if p.eta is None or p.runs_done >= p.runs_total else \
        f", about {duration(p.eta)} to go"
    return (f"runs {p.runs_done}/{p.runs_total} stored, {100 * p.fraction:.0f}% of the work, "
            f"{duration(p.elapsed)}{left}")


class Report:
    """Progress for a person: a tqdm bar where someone watches a terminal or a notebook,
    plain lines at least every ``every`` seconds elsewhere (logs, CI). Pass it as
    ``run_experiment(..., progress=Report())``; ``close()`` at the end."""

    def __init__(self, stream: TextIO | None = None, *, every: float = 10.0,
                 bar: bool | None = None):
        self.stream = stream or sys.stderr
        self.every = every
        if bar is None:
            bar = _isatty(self.stream) or _in_notebook()
        self.bar = None
        self._bar_wanted = bar
        self._printed_at: float | None = None
        self._final_printed = False

    def __call__(self, p: Progress) -> None:
        if self._bar_wanted:
            self._draw(p)
            return
        now = time.monotonic()
        final = p.runs_done >= p.runs_total
        due = self._printed_at is None or now - self._printed_at >= self.every
        if not self._final_printed and (due or final):
            print(line(p), file=self.stream, flush=True)
            self._printed_at, self._final_printed = now, final

    def _draw(self, p: Progress) -> None:
        if self.bar is None:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=max(p.runs_total, 1), unit="run", file=self.stream,
                            bar_format="{desc}{percentage:3.0f}%|{bar}| {postfix}",
                            desc="runs ")
        self.bar.n = round(p.runs_equivalent, 2)
        left = "" if p.eta is None or p.runs_done >= p.runs_total else \
            f", about {duration(p.eta)} to go"
        self.bar.set_postfix_str(f"{p.runs_done}/{p.runs_total} stored, "
                                 f"{duration(p.elapsed)}{left}", refresh=False)
        self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _isatty(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


def _in_notebook() -> bool:
    shell = sys.modules.get("IPython")
    if shell is None:
        return False
    try:
        ip = shell.get_ipython()
    except AttributeError:
        return False
    return ip is not None and type(ip).__name__ == "ZMQInteractiveShell"


__all__ = ["Progress", "Report", "Tracker", "duration", "line"]
