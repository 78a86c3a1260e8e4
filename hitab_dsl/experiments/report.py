"""The paper's figures and statistics from stored results (`hitab report DIR`).

For each experiment folder (:mod:`hitab_dsl.experiments.store`):

- a figure like the paper's Figures 5-7: per treatment, the mean of the metric over the runs at
  every sampled tick, with its 95% confidence band (mean ± t(0.975, n-1) · sd / √n);
- the pairwise comparisons the experiment file names, at the final tick, as the paper makes
  them (section 5.1): two-tailed t-tests, Bonferroni-corrected for the number of comparisons of
  the experiment, at 95%. Welch's test (no equal-variance assumption); with n, means, standard
  deviations, the difference and its 95% confidence interval, and Hedges' g for the effect size.

For an experiment with a grid (docs/experiments.md, "Grids"), the same per cell, and for each
comparison its effect (a − b with its 95% confidence interval) across the cells: a line with a
band over one factor, a heatmap with each cell's verdict marked over two, small multiples of
heatmaps over more (``<name>-effect-<k>.png``, ``.svg``). The Bonferroni correction counts every
comparison in every cell: m = comparisons x cells.

Written as Markdown (``report.md``), JSON (``report.json``), PNG and SVG (``<name>.png``, ``.svg``),
and with ``csv=True`` the tidy tables ``runs.csv`` (a row per run) and ``tests.csv`` (a row per
comparison and cell), each atomically.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hitab_dsl.atomic import atomic_write
from hitab_dsl.experiments.store import Store

ALPHA = 0.05


@dataclass(frozen=True)
class Series:
    treatment: str
    label: str
    n: int
    ticks: list[int]
    mean: list[float]
    low: list[float]  # 95% confidence band
    high: list[float]
    finals: list[int]
    run_numbers: list[int] = field(default_factory=list)  # the run index of each final


@dataclass(frozen=True)
class Test:
    a: str
    b: str
    claim: str
    n_a: int
    n_b: int
    mean_a: float
    mean_b: float
    sd_a: float
    sd_b: float
    difference: float  # mean_a - mean_b
    ci_low: float
    ci_high: float
    t: float
    df: float
    p: float
    p_bonferroni: float
    hedges_g: float
    significant: bool
    verdict: str  # "a > b", "a < b", "no significant difference"


@dataclass(frozen=True)
class ExperimentReport:
    experiment: str
    title: str
    metric: str
    steps: int
    runs: int
    failed: int
    series: list[Series]
    tests: list[Test]
    manifest: dict[str, Any]
    # Comparisons of the file not made: a treatment has no run stored yet. The Bonferroni
    # correction still counts them (correcting for fewer would be anti-conservative).
    pending: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class CellReport:
    """One cell of a grid: its values, and its treatments' series and comparisons."""

    id: str
    index: int
    label: str
    values: dict[str, Any]
    series: list[Series]
    tests: list[Test]
    pending: list[str]


@dataclass(frozen=True)
class GridReport:
    experiment: str
    title: str
    metric: str
    steps: int
    runs: int
    failed: int
    factors: list[dict[str, Any]]  # [{"name", "values"}], the grid's order
    cells: list[CellReport]
    comparisons: list[dict[str, str]]
    corrected_for: int  # m of the Bonferroni correction: comparisons x cells
    manifest: dict[str, Any]

    @property
    def tests(self) -> list[Test]:
        return [t for cell in self.cells for t in cell.tests]


class DamagedResults(RuntimeError):
    """A results folder with parts that cannot be read (``damaged``: each named, with why)."""

    def __init__(self, folder: Path, damaged: list):
        super().__init__(f"{folder}: {len(damaged)} damaged part(s)")
        self.folder, self.damaged = folder, damaged


def summarize(folder: str | Path, *, skip_damaged: bool = False) -> ExperimentReport | GridReport:
    """The statistics of one experiment's stored results. A damaged part (truncated, other
    bytes, another schema) raises DamagedResults naming each, unless ``skip_damaged``: then
    the report is made from the rest and says what it left out."""
    store = Store(folder)
    manifest = store.manifest()  # DamagedPart if experiment.json is damaged
    if manifest is None:
        raise FileNotFoundError(f"{folder} holds no experiment results (no experiment.json)")
    damaged = store.damaged()
    if damaged and not skip_damaged:
        raise DamagedResults(Path(folder), damaged)
    everything = store.rows(skip_damaged=True)
    rows = store.rows(include_failed=False, skip_damaged=True)
    failed = len(everything) - len(rows)
    if damaged:
        manifest = {**manifest, "skipped": [f"{d.path} {d.why}" for d in damaged]}
    if "grid" in manifest:
        return _summarize_grid(manifest, rows, failed)
    series = _series(rows, manifest)
    by_name = {s.treatment: s for s in series}
    every = manifest.get("comparisons", [])
    tests, pending = _tests(by_name, every, len(every))
    return ExperimentReport(manifest["experiment"], manifest.get("title", ""),
                            manifest.get("metric", ""), manifest["steps"],
                            sum(s.n for s in series), failed, series, tests, manifest, pending)


def _summarize_grid(manifest: dict[str, Any], rows: list[dict[str, Any]],
                    failed: int) -> GridReport:
    every = manifest.get("comparisons", [])
    cells = manifest["cells"]
    m = len(every) * len(cells)
    out = []
    for cell in cells:
        mine = [r for r in rows if r.get("cell") == cell["id"]]
        series = _series(mine, manifest)
        tests, pending = _tests({s.treatment: s for s in series}, every, m)
        values = {f["name"]: cell["values"][f["name"]] for f in manifest["grid"]["factors"]}
        out.append(CellReport(cell["id"], cell["index"], cell["label"], values, series, tests,
                              pending))
    return GridReport(manifest["experiment"], manifest.get("title", ""),
                      manifest.get("metric", ""), manifest["steps"],
                      sum(s.n for c in out for s in c.series), failed,
                      manifest["grid"]["factors"], out, every, m, manifest)


def _tests(by_name: dict[str, Series], every: list[dict[str, str]],
           m: int) -> tuple[list[Test], list[str]]:
    made = [c for c in every if c["a"] in by_name and c["b"] in by_name]
    tests = [compare(by_name[c["a"]], by_name[c["b"]], c.get("claim", ""), m) for c in made]
    pending = [f"{c.get('claim') or c['a'] + ' vs ' + c['b']} ({c['a']} − {c['b']})"
               for c in every if c not in made]
    return tests, pending


def _series(rows: list[dict[str, Any]], manifest: dict[str, Any]) -> list[Series]:
    series = []
    for name in manifest.get("order") or sorted(manifest["treatments"]):
        treatment = manifest["treatments"][name]
        runs = sorted((r for r in rows if r["treatment"] == name), key=lambda r: r["run"])
        if not runs:
            continue
        values = np.array([r["values"] for r in runs], dtype=float)
        n = len(runs)
        mean = values.mean(axis=0)
        half = _half_width(values)
        # Every run starts from nothing: tick 0 is 0 (the paper's curves start there).
        series.append(Series(name, treatment["label"], n, [0, *runs[0]["ticks"]],
                             [0.0, *mean.tolist()], [0.0, *(mean - half).tolist()],
                             [0.0, *(mean + half).tolist()], [int(r["final"]) for r in runs],
                             [int(r["run"]) for r in runs]))
    return series


def _half_width(values: np.ndarray) -> np.ndarray:
    from scipy import stats

    n = values.shape[0]
    if n < 2:
        return np.zeros(values.shape[1])
    return stats.t.ppf(0.975, n - 1) * values.std(axis=0, ddof=1) / math.sqrt(n)


def compare(a: Series, b: Series, claim: str, comparisons: int) -> Test:
    """Welch's two-tailed t-test of the final values, Bonferroni-corrected for
    ``comparisons``."""
    from scipy import stats

    x = np.array(a.finals, dtype=float)
    y = np.array(b.finals, dtype=float)
    n_a, n_b = len(x), len(y)
    mean_a, mean_b = float(x.mean()), float(y.mean())
    sd_a = float(x.std(ddof=1)) if n_a > 1 else 0.0
    sd_b = float(y.std(ddof=1)) if n_b > 1 else 0.0
    difference = mean_a - mean_b
    va, vb = sd_a ** 2 / max(n_a, 1), sd_b ** 2 / max(n_b, 1)
    se = math.sqrt(va + vb)
    if se > 0 and n_a > 1 and n_b > 1:
        t = difference / se
        df = (va + vb) ** 2 / (va ** 2 / (n_a - 1) + vb ** 2 / (n_b - 1))
        p = float(2 * stats.t.sf(abs(t), df))
        half = float(stats.t.ppf(0.975, df)) * se
    else:  # identical constant samples: no evidence of a difference
        t, df, p, half = 0.0, float(n_a + n_b - 2), 1.0 if difference == 0 else 0.0, 0.0
    p_bonferroni = min(1.0, p * comparisons)
    pooled = math.sqrt(((n_a - 1) * sd_a ** 2 + (n_b - 1) * sd_b ** 2) / max(n_a + n_b - 2, 1))
    correction = 1 - 3 / (4 * (n_a + n_b) - 9) if n_a + n_b > 3 else 1.0
    g = difference / pooled * correction if pooled > 0 else 0.0
    significant = p_bonferroni < ALPHA
    verdict = ("a > b" if difference > 0 else "a < b") if significant else \
        "no significant difference"
    return Test(a.treatment, b.treatment, claim, n_a, n_b, mean_a, mean_b, sd_a, sd_b,
                difference, difference - half, difference + half, float(t), float(df), p,
                p_bonferroni, float(g), significant, verdict)


# ---- writing ----------------------------------------------------------------------------------


def figure(report: ExperimentReport):
    """Mean metric over time per treatment with 95% bands (a matplotlib Figure)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 4.2), dpi=100)
    ax = fig.add_subplot()
    for index, s in enumerate(report.series):
        color = f"C{index}"
        ax.plot(s.ticks, s.mean, color=color, label=f"{s.label} (n={s.n})")
        ax.fill_between(s.ticks, s.low, s.high, color=color, alpha=0.2, linewidth=0)
    ax.set_xlabel("timestep")
    ax.set_ylabel(f"mean boxes {report.metric}" if report.metric == "collected"
                  else f"mean {report.metric}")
    ax.set_title(report.title or report.experiment, fontsize=10)
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def markdown(reports: list[ExperimentReport | GridReport]) -> str:
    lines = []
    for r in reports:
        if r.manifest.get("skipped"):
            lines += [f"**Left out, damaged** ({r.experiment}): "
                      + "; ".join(r.manifest["skipped"]) + ".", ""]
        if isinstance(r, GridReport):
            lines += grid_markdown(r)
            continue
        lines += [f"## {r.title or r.experiment}", "",
                  f"{r.steps:,} steps per run; {r.runs} runs stored"
                  + (f", {r.failed} failed" if r.failed else "") + ".", "",
                  "| treatment | n | mean final | sd | 95% CI of the mean |",
                  "|---|---|---|---|---|"]
        for s in r.series:
            finals = np.array(s.finals, dtype=float)
            sd = finals.std(ddof=1) if len(finals) > 1 else 0.0
            lines.append(f"| {s.label} | {s.n} | {np.mean(finals):.2f} | {sd:.2f} | "
                         f"[{s.low[-1]:.2f}, {s.high[-1]:.2f}] |")
        if r.tests:
            lines += ["", f"Comparisons at step {r.steps:,}: Welch's two-tailed t-test, "
                      f"Bonferroni-corrected for {len(r.tests) + len(r.pending)} comparison(s), "
                      "95%.", "",
                      "| claim | a − b | 95% CI | t | df | p | p (Bonferroni) | Hedges' g | "
                      "result |", "|---|---|---|---|---|---|---|---|---|"]
            for t in r.tests:
                lines.append(f"| {t.claim or t.a + ' vs ' + t.b} ({t.a} − {t.b}) | "
                             f"{t.difference:+.2f} | [{t.ci_low:+.2f}, {t.ci_high:+.2f}] | "
                             f"{t.t:.2f} | {t.df:.1f} | {_p(t.p)} | {_p(t.p_bonferroni)} | "
                             f"{t.hedges_g:+.2f} | {t.verdict} |")
        if r.pending:
            lines += ["", "Not compared yet (a treatment has no run stored): "
                      + "; ".join(r.pending) + "."]
        lines.append("")
    return "\n".join(lines)


def _p(p: float) -> str:
    return "< 1e-16" if p < 1e-16 else f"{p:.3g}"


# ---- grids ------------------------------------------------------------------------------------

MAX_PANELS = 16
"""Small multiples drawn for a grid of three factors or more; past this, the tables only."""
VERDICT_MARK = {"a > b": "▲", "a < b": "▼", "no significant difference": "·"}
VERDICT_COLOR = {"a > b": "#1a7f37", "a < b": "#cf222e", "no significant difference": "#6e7781"}


def _comparison_name(c: dict[str, str]) -> str:
    return f"{c.get('claim') or c['a'] + ' vs ' + c['b']} ({c['a']} − {c['b']})"


def _effects(r: GridReport, index: int) -> dict[str, Test]:
    """{cell id: the test of comparison ``index``} for the cells where it was made."""
    c = r.comparisons[index]
    out = {}
    for cell in r.cells:
        for t in cell.tests:
            if (t.a, t.b, t.claim) == (c["a"], c["b"], c.get("claim", "")):
                out[cell.id] = t
    return out


def _text(value: Any) -> str:
    from hitab_dsl.experiments.grid import value_text

    return value_text(value)


def _numeric(values: list[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def effect_figure(r: GridReport, index: int):
    """Comparison ``index``'s effect across the grid: a − b with its 95% CI over one factor,
    a heatmap of a − b with each cell's verdict over two, small multiples of heatmaps over the
    first two factors for each combination of the others; None past MAX_PANELS panels."""
    from matplotlib.figure import Figure

    from hitab_dsl.experiments.grid import short_name

    factors = r.factors
    tests = _effects(r, index)
    name = _comparison_name(r.comparisons[index])
    title = f"{r.title or r.experiment}\n{name}\na − b at step {r.steps:,}; ▲ a > b, ▼ a < b, " \
        f"· no significant difference (Bonferroni, m = {r.corrected_for}, 95%)"
    by_values = {json.dumps(cell.values, sort_keys=True): cell for cell in r.cells}

    def cell_of(values: dict[str, Any]):
        return by_values.get(json.dumps(values, sort_keys=True))

    if len(factors) == 1:
        f = factors[0]
        fig = Figure(figsize=(6.4, 4.0), dpi=100)
        ax = fig.add_subplot()
        xs = f["values"] if _numeric(f["values"]) else list(range(len(f["values"])))
        points = [(x, tests.get(getattr(cell_of({f["name"]: v}), "id", "")))
                  for x, v in zip(xs, f["values"])]
        shown = [(x, t) for x, t in points if t is not None]
        if shown:
            x, t = zip(*shown)
            ax.fill_between(x, [e.ci_low for e in t], [e.ci_high for e in t], color="C0",
                            alpha=0.2, linewidth=0, label="95% CI of a − b")
            ax.plot(x, [e.difference for e in t], color="C0", label="a − b")
            for xi, e in shown:
                ax.plot([xi], [e.difference], marker="o", color=VERDICT_COLOR[e.verdict],
                        linestyle="none")
                ax.annotate(VERDICT_MARK[e.verdict], (xi, e.difference),
                            textcoords="offset points", xytext=(0, 7), ha="center",
                            color=VERDICT_COLOR[e.verdict])
        ax.axhline(0, color="black", linewidth=0.8)
        if not _numeric(f["values"]):
            ax.set_xticks(xs, [_text(v) for v in f["values"]], fontsize=8)
        ax.set_xlabel(short_name(f["name"]))
        ax.set_ylabel(f"a − b, boxes {r.metric}" if r.metric == "collected" else "a − b")
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=8, loc="best")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        return fig
    import itertools

    rows_f, cols_f = factors[0], factors[1]
    rest = factors[2:]
    panels = list(itertools.product(*(f["values"] for f in rest))) or [()]
    if len(panels) > MAX_PANELS:
        return None
    columns = min(len(panels), 4)
    lines = math.ceil(len(panels) / columns)
    width = max(7.0 / columns, 1.25 * len(cols_f["values"]) + 2.0)
    height = max(3.2, 0.8 * len(rows_f["values"]) + 1.8)
    fig = Figure(figsize=(width * columns, height * lines + 0.9), dpi=100,
                 layout="constrained")
    differences = [abs(t.difference) for t in tests.values()]
    scale = max(differences) if differences and max(differences) > 0 else 1.0
    image = None
    for number, panel in enumerate(panels):
        ax = fig.add_subplot(lines, columns, number + 1)
        grid = np.full((len(rows_f["values"]), len(cols_f["values"])), np.nan)
        for i, rv in enumerate(rows_f["values"]):
            for j, cv in enumerate(cols_f["values"]):
                values = {rows_f["name"]: rv, cols_f["name"]: cv,
                          **{f["name"]: v for f, v in zip(rest, panel)}}
                cell = cell_of(values)
                t = tests.get(cell.id) if cell is not None else None
                if t is None:
                    ax.text(j, i, "no runs", ha="center", va="center", fontsize=7,
                            color="#6e7781")
                    continue
                grid[i, j] = t.difference
                strong = abs(t.difference) > 0.6 * scale  # dark cells take white text
                ax.text(j, i, f"{VERDICT_MARK[t.verdict]} {t.difference:+.1f}\n"
                        f"[{t.ci_low:+.1f}, {t.ci_high:+.1f}]", ha="center", va="center",
                        fontsize=8, fontweight="bold" if t.significant else "normal",
                        color="white" if strong else "black")
        image = ax.imshow(grid, cmap="RdBu", vmin=-scale, vmax=scale, aspect="auto")
        ax.set_xticks(range(len(cols_f["values"])), [_text(v) for v in cols_f["values"]],
                      fontsize=8)
        ax.set_yticks(range(len(rows_f["values"])), [_text(v) for v in rows_f["values"]],
                      fontsize=8)
        ax.set_xlabel(short_name(cols_f["name"]), fontsize=8)
        ax.set_ylabel(short_name(rows_f["name"]), fontsize=8)
        if rest:
            ax.set_title(", ".join(f"{short_name(f['name'])}={_text(v)}"
                                   for f, v in zip(rest, panel)), fontsize=8)
    fig.suptitle(title, fontsize=9)
    if image is not None:
        fig.colorbar(image, ax=fig.axes, shrink=0.8,
                     label=f"a − b, boxes {r.metric}" if r.metric == "collected" else "a − b")
    return fig


def grid_markdown(r: GridReport) -> list[str]:
    from hitab_dsl.experiments.grid import short_name

    names = [f["name"] for f in r.factors]
    lines = [f"## {r.title or r.experiment}", "",
             f"A grid of {len(r.cells)} cells ("
             + " x ".join(f"{short_name(f['name'])}: "
                          + ", ".join(_text(v) for v in f["values"]) for f in r.factors)
             + f"); {r.steps:,} steps per run; {r.runs} runs stored"
             + (f", {r.failed} failed" if r.failed else "") + ".", "",
             f"Comparisons at step {r.steps:,}: Welch's two-tailed t-test, Bonferroni-corrected "
             f"for {r.corrected_for} comparisons ({len(r.comparisons)} in each of "
             f"{len(r.cells)} cells), 95%.", ""]
    for index, c in enumerate(r.comparisons):
        tests = _effects(r, index)
        lines += [f"### {_comparison_name(c)}", "",
                  "| " + " | ".join(short_name(n) for n in names)
                  + " | n | mean a | mean b | a − b | 95% CI | p (Bonferroni) | result |",
                  "|" + "---|" * (len(names) + 7)]
        for cell in r.cells:
            values = " | ".join(_text(cell.values.get(n)) for n in names)
            t = tests.get(cell.id)
            if t is None:
                lines.append(f"| {values} | 0 | | | | | | not compared yet |")
                continue
            lines.append(f"| {values} | {t.n_a}/{t.n_b} | {t.mean_a:.2f} | {t.mean_b:.2f} | "
                         f"{t.difference:+.2f} | [{t.ci_low:+.2f}, {t.ci_high:+.2f}] | "
                         f"{_p(t.p_bonferroni)} | {t.verdict} |")
        verdicts = [t.verdict for t in tests.values()]
        lines += ["", "Verdicts: " + ", ".join(f"{verdicts.count(v)} {v}" for v in
                                               VERDICT_MARK if verdicts.count(v)) + ".", ""]
    return lines


def _cells_of(r: ExperimentReport | GridReport) -> list[CellReport]:
    """A grid's cells, or an experiment without one as its single unnamed cell."""
    if isinstance(r, GridReport):
        return r.cells
    return [CellReport("", 0, "", {}, r.series, r.tests, r.pending)]


def runs_table(reports: list[ExperimentReport | GridReport]) -> list[dict[str, Any]]:
    """The tidy table of runs: one row per run, the cell's values as columns."""
    out = []
    for r in reports:
        for cell in _cells_of(r):
            for s in cell.series:
                for run, final in zip(s.run_numbers, s.finals):
                    out.append({"experiment": r.experiment, "cell": cell.id, **cell.values,
                                "treatment": s.treatment, "label": s.label, "run": run,
                                "final": final, "steps": r.steps})
    return out


def tests_table(reports: list[ExperimentReport | GridReport]) -> list[dict[str, Any]]:
    """The tidy table of comparisons: one row per comparison and cell."""
    out = []
    for r in reports:
        m = r.corrected_for if isinstance(r, GridReport) else len(r.tests) + len(r.pending)
        for cell in _cells_of(r):
            for t in cell.tests:
                out.append({"experiment": r.experiment, "cell": cell.id, **cell.values,
                            **asdict(t), "m": m, "steps": r.steps})
    return out


def _csv(rows: list[dict[str, Any]]) -> str:
    import csv

    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: json.dumps(v, sort_keys=True) if isinstance(v, (dict, list))
                         else v for k, v in row.items()})
    return buffer.getvalue()


def _save(fig, path_stem: Path) -> list[Path]:
    written = []
    for suffix in ("png", "svg"):
        buffer = io.BytesIO()
        fig.savefig(buffer, format=suffix)
        path = path_stem.with_name(f"{path_stem.name}.{suffix}")
        atomic_write(path, buffer.getvalue())
        written.append(path)
    return written


def write(reports: list[ExperimentReport | GridReport], out: str | Path, *,
          csv: bool = False) -> list[Path]:
    """report.md, report.json and the figures of each experiment into ``out`` (one PNG and
    SVG of its series; for a grid one per comparison of its effect across the cells); with
    ``csv`` also runs.csv and tests.csv."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for r in reports:
        if isinstance(r, GridReport):
            for index in range(len(r.comparisons)):
                fig = effect_figure(r, index)
                if fig is not None:
                    written += _save(fig, out / f"{r.experiment}-effect-{index + 1}")
            continue
        written += _save(figure(r), out / r.experiment)
    atomic_write(out / "report.md", markdown(reports))
    data = [{**{k: v for k, v in asdict(r).items() if k != "manifest"},
             "treatments": r.manifest["treatments"],
             **({"skipped": r.manifest["skipped"]} if r.manifest.get("skipped") else {})}
            for r in reports]
    atomic_write(out / "report.json", json.dumps(data, indent=2, sort_keys=True) + "\n")
    written += [out / "report.md", out / "report.json"]
    if csv:
        for name, rows in (("runs.csv", runs_table(reports)), ("tests.csv", tests_table(reports))):
            atomic_write(out / name, _csv(rows))
            written.append(out / name)
    return written


__all__ = ["CellReport", "ExperimentReport", "GridReport", "Series", "Test", "compare",
           "effect_figure", "figure", "markdown", "runs_table", "summarize", "tests_table",
           "write"]
