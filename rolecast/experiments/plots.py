"""The figures: one plotting module, one style (matplotlib, Agg, PNG).

Sweep plots show the mean with a 95% confidence interval (Student t for small samples);
the timeline plot shows each robot's linear velocity with its role shaded (paper Fig. 8).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from rolecast.extras import MissingExtra
from rolecast.recording.scene import ROLE_COLORS

# Two-sided 95% Student t quantiles for small degrees of freedom; 1.96 beyond.
_T95 = {
    1: 12.71,
    2: 4.30,
    3: 3.18,
    4: 2.78,
    5: 2.57,
    6: 2.45,
    7: 2.36,
    8: 2.31,
    9: 2.26,
    10: 2.23,
    12: 2.18,
    15: 2.13,
    20: 2.09,
    25: 2.06,
    30: 2.04,
}
SERIES_COLORS = {"explicit": "#c0392b", "implicit": "#2471a3"}


def mean_ci95(values: Sequence[float]) -> tuple[float, float]:
    """Mean and half-width of its 95% confidence interval (0 for fewer than two values)."""
    n = len(values)
    if n == 0:
        return math.nan, 0.0
    mean = sum(values) / n
    if n < 2:
        return mean, 0.0
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    df = n - 1
    t = next((_T95[k] for k in sorted(_T95) if k >= df), 1.96) if df <= 30 else 1.96
    return mean, t * sd / math.sqrt(n)


def _pyplot() -> Any:  # matplotlib.pyplot, imported only when a figure is drawn
    try:
        import matplotlib
    except ImportError:
        raise MissingExtra(
            "figures need matplotlib: pip install 'rolecast[plot]' (scripts/setup.sh does)"
        ) from None

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update(
        {
            "figure.dpi": 110,
            "axes.grid": True,
            "grid.alpha": 0.3,
            "font.size": 10,
            "axes.spines.top": False,
            "axes.spines.right": False,
        }
    )
    return plt


def series_plot(
    series: Mapping[str, Mapping[float, Sequence[float]]],
    out: Path,
    *,
    xlabel: str,
    ylabel: str,
    title: str,
    styles: Mapping[str, Mapping[str, Any]] | None = None,
) -> Path:
    """Mean ± 95% CI of each series over x; series maps a name to {x: [values]} (styles: a
    series' line style, as matplotlib's keywords, e.g. color and linestyle)."""
    intervals = {
        name: {x: _around(*mean_ci95(values)) for x, values in by_x.items()}
        for name, by_x in series.items()
    }
    return interval_plot(intervals, out, xlabel=xlabel, ylabel=ylabel, title=title, styles=styles)


def _around(mean: float, half: float) -> tuple[float, float, float]:
    return mean, mean - half, mean + half


def timeline_plot(
    velocities: Mapping[int, Iterable[tuple[float, float, str]]], out: Path, title: str
) -> Path:
    """Each robot's linear velocity over time with its role shaded (paper Fig. 8)."""
    plt = _pyplot()
    robots = sorted(velocities)
    fig, axes = plt.subplots(
        len(robots),
        1,
        figsize=(7.0, 0.6 + 2.2 * len(robots)),
        sharex=True,
        squeeze=False,
        layout="constrained",
    )
    seen: dict[str, object] = {}
    for ax, robot in zip(axes[:, 0], robots, strict=True):
        rows = list(velocities[robot])
        ts = [t for t, _, _ in rows]
        ax.plot(ts, [v for _, v, _ in rows], color="black", lw=1.2)
        for start, end, role in _spans(rows):
            patch = ax.axvspan(start, end, color=ROLE_COLORS.get(role, "#eeeeee"), alpha=0.6, lw=0)
            seen.setdefault(role, patch)
        ax.set_ylabel(f"robot {robot}\nv [m/s]")
    axes[-1, 0].set_xlabel("sim time [s]")
    fig.suptitle(title)
    fig.legend(  # one row of role swatches under the time axis
        list(seen.values()),
        list(seen),
        loc="outside lower center",
        fontsize=8,
        ncol=min(len(seen), 7),
        frameon=False,
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def _spans(rows: Sequence[tuple[float, float, str]]) -> list[tuple[float, float, str]]:
    """(start_s, end_s, role) runs; each ends where the next begins, so the shading is gapless."""
    spans: list[tuple[float, float, str]] = []
    for t, _, role in rows:
        if spans and spans[-1][2] == role:
            spans[-1] = (spans[-1][0], t, role)
        else:
            if spans:
                spans[-1] = (spans[-1][0], t, spans[-1][2])
            spans.append((t, t, role))
    return spans


def wilson95(successes: int, n: int) -> tuple[float, float, float]:
    """A proportion and its 95% Wilson score interval: (p, low, high); nan for n = 0."""
    if n == 0:
        return math.nan, math.nan, math.nan
    z = 1.96
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return p, max(0.0, centre - half), min(1.0, centre + half)


def interval_plot(
    series: Mapping[str, Mapping[float, tuple[float, float, float]]],
    out: Path,
    *,
    xlabel: str,
    ylabel: str,
    title: str,
    styles: Mapping[str, Mapping[str, Any]] | None = None,
) -> Path:
    """Each series' value with its (asymmetric) interval over x: {name: {x: (y, low, high)}}
    (styles: a series' line style, as matplotlib's keywords)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for name, by_x in series.items():
        xs = sorted(by_x)
        ys = [by_x[x][0] for x in xs]
        below = [by_x[x][0] - by_x[x][1] for x in xs]
        above = [by_x[x][2] - by_x[x][0] for x in xs]
        style = {"color": SERIES_COLORS.get(name), **(styles or {}).get(name, {})}
        ax.errorbar(xs, ys, yerr=[below, above], marker="o", capsize=3, label=name, **style)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if len(series) > 1:
        ax.legend()
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
