"""One figure style for every experiment: math labels, steps in millions, s.e. bands, legends outside
the data, axis limits that survive outliers. matplotlib with the Agg backend (no display needed).
"""
from __future__ import annotations

import numpy as np

__all__ = ["pyplot", "STYLE", "band", "steps_in_millions", "legend_outside", "robust_ylim", "mathify",
           "legend_below"]

STYLE = {"font.size": 9, "axes.titlesize": 9, "axes.labelsize": 9, "legend.fontsize": 8,
         "axes.spines.top": False, "axes.spines.right": False, "axes.grid": True, "grid.alpha": 0.25,
         "axes.formatter.useoffset": False, "figure.dpi": 100, "savefig.bbox": "tight"}


def pyplot():
    """matplotlib.pyplot on the Agg backend with ``STYLE`` applied."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update(STYLE)
    return plt


def plain_log_labels(ax, axis: str = "y") -> None:
    """Label a log axis with plain numbers (``0.1``, ``1``) and leave its minor ticks unlabelled: the
    default ``10^k`` labels are typeset one by one and make up most of a small figure's drawing time."""
    import matplotlib.ticker as ticker

    a = ax.yaxis if axis == "y" else ax.xaxis
    a.set_major_formatter(ticker.FormatStrFormatter("%g"))
    a.set_minor_formatter(ticker.NullFormatter())


def band(ax, x, mean, se=None, *, label=None, style=None, color=None, marker=None, n_markers: int = 8):
    """Plot mean(x) with a +-1 s.e. band; markers every len(x)/n_markers points (for print in grey).
    ``style``: the method's ``learners.Style`` (colour, marker, line style; a method's style and label
    come from its registration, never from a table here); ``color`` / ``marker`` override it."""
    x, mean = np.asarray(x, float), np.asarray(mean, float)
    linestyle = "-" if style is None else style.linestyle
    color = color or (None if style is None else style.color)
    marker = marker or (None if style is None else style.marker)
    every = max(1, len(x) // n_markers)
    line, = ax.plot(x, mean, color=color, marker=marker, markevery=every, ms=4, lw=1.3, linestyle=linestyle,
                    label=label)
    if se is not None:
        se = np.nan_to_num(np.asarray(se, float), nan=0.0)
        ax.fill_between(x, mean - se, mean + se, color=line.get_color(), alpha=0.2, lw=0)
    return line


def steps_in_millions(ax, axis: str = "x") -> None:
    """Tick labels of an environment-step axis in millions, and the axis label saying so."""
    from matplotlib.ticker import FuncFormatter

    fmt = FuncFormatter(lambda v, _: f"{v / 1e6:g}")
    (ax.xaxis if axis == "x" else ax.yaxis).set_major_formatter(fmt)
    (ax.set_xlabel if axis == "x" else ax.set_ylabel)("environment steps (millions)")


def legend_outside(fig, axes, ncol: int | None = None) -> None:
    """One legend for the figure, below the panels, with every label once."""
    handles, labels = {}, []
    for ax in np.ravel(axes):
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in handles:
                handles[lab] = h
                labels.append(lab)
    if labels:
        fig.tight_layout()
        # below the figure's own area (axis labels included): savefig's tight bbox takes it in
        fig.legend([handles[k] for k in labels], labels, loc="upper center", ncol=ncol or min(len(labels), 5),
                   bbox_to_anchor=(0.5, 0.0), frameon=False)


def robust_ylim(ax, values, lo_q: float = 1.0, hi_q: float = 99.0, pad: float = 0.08) -> None:
    """y limits from the finite values' percentiles (an outlier or a diverged run cannot flatten the plot)."""
    v = np.asarray([x for x in np.ravel(values) if x is not None], dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return
    lo, hi = np.percentile(v, [lo_q, hi_q])
    if hi <= lo:
        lo, hi = lo - 0.5, hi + 0.5
    span = hi - lo
    ax.set_ylim(lo - pad * span, hi + pad * span)


_MATH = [(r"V\^beta", r"$V^\beta$"), (r"(?<![\\$])\bbeta\b", r"$\beta$"), (r"(?<![\\$])\blambda\b", r"$\lambda$"),
         (r"(?<![\\$])\bsigma\b", r"$\sigma$"), (r"(?<![\\$])\bgamma\b", r"$\gamma$"), (r"\+-", "±")]


def mathify(text: str) -> str:
    """Plain-text symbols of a label as math: V^beta, beta, lambda, sigma, gamma, and +- as ±."""
    import re

    for pat, rep in _MATH:
        text = re.sub(pat, lambda m, rep=rep: rep, text)
    return text


def legend_below(ax, ncol: int = 3) -> None:
    """The axis's legend under its x axis, outside the data, labels as math (``mathify``)."""
    handles, labels = ax.get_legend_handles_labels()
    if labels:
        ax.legend(handles, [mathify(l) for l in labels], loc="upper center", bbox_to_anchor=(0.5, -0.16),
                  ncol=ncol, frameon=False)

