"""The paper's figures and statistics from stored results (`hitab report DIR`).

For each experiment folder (:mod:`hitab_dsl.experiments.store`):

- a figure like the paper's Figures 5-7: per treatment, the mean of the metric over the runs at
  every sampled tick, with its 95% confidence band (mean ± t(0.975, n-1) · sd / √n);
- the pairwise comparisons the experiment file names, at the final tick, as the paper makes
  them (section 5.1): two-tailed t-tests, Bonferroni-corrected for the number of comparisons of
  the experiment, at 95%. Welch's test (no equal-variance assumption); with n, means, standard
  deviations, the difference and its 95% confidence interval, and Hedges' g for the effect size.

Written as Markdown (``report.md``), JSON (``report.json``), PNG and SVG (``<name>.png``, ``.svg``),
each atomically.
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


def summarize(folder: str | Path) -> ExperimentReport:
    """The statistics of one experiment's stored results."""
    store = Store(folder)
    manifest = store.manifest()
    if manifest is None:
        raise FileNotFoundError(f"{folder} holds no experiment results (no experiment.json)")
    rows = store.rows(include_failed=False)
    failed = len(store.rows()) - len(rows)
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
                             [0.0, *(mean + half).tolist()], [int(r["final"]) for r in runs]))
    by_name = {s.treatment: s for s in series}
    every = manifest.get("comparisons", [])
    made = [c for c in every if c["a"] in by_name and c["b"] in by_name]
    tests = [compare(by_name[c["a"]], by_name[c["b"]], c.get("claim", ""), len(every))
             for c in made]
    pending = [f"{c.get('claim') or c['a'] + ' vs ' + c['b']} ({c['a']} − {c['b']})"
               for c in every if c not in made]
    return ExperimentReport(manifest["experiment"], manifest.get("title", ""),
                            manifest.get("metric", ""), manifest["steps"],
                            sum(s.n for s in series), failed, series, tests, manifest, pending)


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


def markdown(reports: list[ExperimentReport]) -> str:
    lines = []
    for r in reports:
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


def write(reports: list[ExperimentReport], out: str | Path) -> list[Path]:
    """report.md, report.json and one PNG and SVG per experiment into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for r in reports:
        fig = figure(r)
        for suffix in ("png", "svg"):
            buffer = io.BytesIO()
            fig.savefig(buffer, format=suffix)
            path = out / f"{r.experiment}.{suffix}"
            atomic_write(path, buffer.getvalue())
            written.append(path)
    atomic_write(out / "report.md", markdown(reports))
    data = [{**{k: v for k, v in asdict(r).items() if k != "manifest"},
             "treatments": r.manifest["treatments"]} for r in reports]
    atomic_write(out / "report.json", json.dumps(data, indent=2, sort_keys=True) + "\n")
    return written + [out / "report.md", out / "report.json"]


__all__ = ["ExperimentReport", "Series", "Test", "compare", "figure", "markdown", "summarize",
           "write"]
