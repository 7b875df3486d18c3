"""Figures for a paper: one look for every plot RAF writes (raf-report, raf-validate).

Labels in words with units (raf.experiments.sweep.label), log axes labelled at decades only (or
at 1-2-5 steps when the data span less than one, so no minor labels crowd), legends placed
where they cover no data (outside the axes when in doubt), a fixed colour per ablation and per
accuracy preset across every figure, slope guides with the observed order on convergence plots,
and every figure written as PNG and SVG.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

ABLATION_COLOURS = {"none": "#1f77b4", "no_coupling": "#d62728", "no_static_mesh": "#ff7f0e", "no_recoupling": "#2ca02c"}
PRESET_COLOURS = {"draft": "#9ecae1", "default": "#4292c6", "high": "#08519c", "reference": "#08306b"}
CYCLE = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"]
PRESET_ORDER = ["draft", "default", "high", "reference"]


def colour_for(name: str, i: int = 0) -> str:
    """The fixed colour of an ablation or preset, else the i-th of the cycle."""
    return ABLATION_COLOURS.get(name) or PRESET_COLOURS.get(name) or CYCLE[i % len(CYCLE)]


def figure(width: float = 5.0, height: float = 3.6):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 9, "axes.titlesize": 9, "axes.labelsize": 9, "legend.fontsize": 8,
                         "svg.fonttype": "none"})
    fig, ax = plt.subplots(figsize=(width, height), dpi=150)
    ax.grid(True, which="major", alpha=0.3)
    return fig, ax


def log_axis(ax, which: str, values) -> None:
    """A log scale on axis ``which`` ('x' or 'y') with labels that do not overlap: decades when
    the values span one or more, else 1-2-5 steps in plain numbers; no minor tick labels."""
    from matplotlib.ticker import FixedLocator, LogLocator, NullFormatter, ScalarFormatter

    v = np.asarray([x for x in values if x is not None and np.isfinite(x) and x > 0], float)
    axis = ax.xaxis if which == "x" else ax.yaxis
    (ax.set_xscale if which == "x" else ax.set_yscale)("log")
    axis.set_minor_formatter(NullFormatter())
    if len(v) and v.max() / v.min() < 10:
        lo, hi = np.floor(np.log10(v.min())), np.ceil(np.log10(v.max()))
        inside = lambda ms: [m * 10.0**e for e in np.arange(lo - 1, hi + 1) for m in ms
                             if v.min() / 1.15 <= m * 10.0**e <= v.max() * 1.15]
        ticks = inside((1, 2, 5))
        if len(ticks) < 3:
            ticks = inside((1, 1.5, 2, 3, 4, 5, 7))
        if len(ticks) < 2:  # a narrow range: the data's own values, to two figures
            ticks = sorted({float(f"{x:.2g}") for x in v})
        axis.set_major_locator(FixedLocator(ticks))
        fmt = ScalarFormatter()
        fmt.set_scientific(False)
        axis.set_major_formatter(fmt)
    else:
        axis.set_major_locator(LogLocator(base=10.0))
    axis.set_minor_locator(LogLocator(base=10.0, subs=np.arange(2, 10)))


def observed_order(x, y) -> float | None:
    """The least-squares slope of log y against log x (the observed order of convergence when x
    is a step size); None with fewer than two positive points."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = (x > 0) & (y > 0) & np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 2:
        return None
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


def fit_r2(x, y) -> float | None:
    """How well a power law fits (r^2 of log y against log x); None with fewer than three points."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = (x > 0) & (y > 0) & np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3:
        return None
    lx, ly = np.log(x[ok]), np.log(y[ok])
    res = ly - np.polyval(np.polyfit(lx, ly, 1), lx)
    tot = ((ly - ly.mean()) ** 2).sum()
    return float(1.0 - (res**2).sum() / tot) if tot > 0 else None


def slope_guide(ax, x, y, order: float, text: str, colour: str = "k", at_start: bool = False) -> None:
    """A dashed line of the fitted slope below the data (0.6 x its fit), labelled in the series'
    ``colour`` at its right end, or at its left end with ``at_start`` (so that two guides'
    labels do not meet)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = (x > 0) & (y > 0)
    if ok.sum() < 2:
        return
    lx, ly = np.log(x[ok]), np.log(y[ok])
    c = ly.mean() - order * lx.mean()
    xs = np.exp(np.linspace(lx.min(), lx.max(), 2))
    ax.plot(xs, np.exp(c) * xs**order * 0.6, "--", color=colour, lw=0.8)
    end = xs[0] if at_start else xs[-1]
    ax.annotate(text, (end, np.exp(c) * end ** order * 0.6), textcoords="offset points",
                xytext=(4, -10) if at_start else (-4, -10), ha="left" if at_start else "right", fontsize=8,
                color=colour)
    ax.plot([end], [np.exp(c) * end ** order * 0.35], alpha=0.0)  # room below for the label


def legend_outside(ax, below: bool = False) -> None:
    """The legend outside the axes, where it covers nothing: to their right, or under them."""
    handles = ax.get_legend_handles_labels()[0]
    if not handles:
        return
    if below:
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2, frameon=False)
    else:
        ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, frameon=False)


# config keys a figure may be drawn over, in words with their units (by how the key ends)
KEY_LABELS = {"youngs_modulus": "Young's modulus E (Pa)", "dt_scale": "substep / the CFL rule's",
              "accuracy.dx": "grid spacing dx (m)", "velocity.2": "vertical velocity (m/s)",
              "poisson_ratio": "Poisson's ratio", "density": "density (kg/m^3)", "viscosity": "viscosity (Pa s)",
              "friction": "friction coefficient", "restitution": "restitution", "duration": "duration (s)",
              "cfl": "CFL number", "speed_of_sound": "speed of sound (m/s)", "areal_density": "areal density (kg/m^2)"}


def key_label(key: str) -> str:
    """A swept config key as an axis label: words and unit where RAF knows the key, and the key."""
    for end, words in KEY_LABELS.items():
        if key == end or key.endswith("." + end):
            return f"{words}  [{key}]"
    return key


def save(fig, path: Path) -> list[Path]:
    """Write ``path`` (.png) and the same figure as .svg; returns both paths."""
    import matplotlib.pyplot as plt

    path = Path(path).with_suffix(".png")
    fig.tight_layout()
    fig.savefig(path)
    fig.savefig(path.with_suffix(".svg"))
    plt.close(fig)
    return [path, path.with_suffix(".svg")]
