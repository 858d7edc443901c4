"""One style for every figure the commands draw: sizes, fonts, log axes, labelled points, captions.

Why one module: the figures go into reports and the README side by side, and the defects they
had were the same everywhere (overlapping ``3x10^0 4x10^0`` tick labels on log axes, unlabelled
points, text running into the frame, no statement of exposure and amplitude). Every plotting
function in ``kinetosis_ros.cli`` starts with :func:`new_figure` and ends with :func:`save`::

    fig, ax = new_figure()
    ax.plot(f_hz, fmss)
    log_axis(ax, "x")
    caption(fig, "20 min exposure, 0.2 rad/s pitch-rate amplitude")
    save(fig, "fig3.png")
"""
from __future__ import annotations

import textwrap

import numpy as np


def matplotlib_pyplot():
    """pyplot with a non-interactive backend (commands write files, they never open windows)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


SIZES_IN = {"single": (8.0, 4.6), "wide": (12.0, 4.6), "tall": (11.0, 6.8), "square": (6.0, 5.4)}
"""Figure sizes (inches) by layout: one panel, two panels side by side, a 2x2 grid, one square."""

DPI = 120
FONT_SIZES = {"font.size": 10, "axes.titlesize": 11, "axes.labelsize": 10,
              "xtick.labelsize": 9, "ytick.labelsize": 9, "legend.fontsize": 8.5,
              "figure.titlesize": 12}
CAPTION_WIDTH_CHARS = {"single": 110, "wide": 165, "tall": 150, "square": 80}


def new_figure(layout="single", nrows=1, ncols=1, **kwargs):
    """``(fig, axes)`` in the house style; ``axes`` is one Axes for 1x1, else an array."""
    plt = matplotlib_pyplot()
    plt.rcParams.update(FONT_SIZES)
    kwargs.setdefault("squeeze", True)
    fig, axes = plt.subplots(nrows, ncols, figsize=SIZES_IN[layout], layout="constrained",
                             **kwargs)
    fig._kinetosis_layout = layout
    for ax in np.atleast_1d(axes).ravel():
        ax.grid(True, which="major", alpha=0.35)
        ax.grid(True, which="minor", alpha=0.12)
    return fig, axes


def _plain_number(value, _pos=None):
    """0.01, 0.1, 1, 10, 100 as a reader writes them (no 10^0 labels)."""
    if value <= 0:
        return ""
    if value >= 1:
        return f"{value:.0f}"
    return f"{value:.{max(0, -int(np.floor(np.log10(value))))}f}"


def log_axis(ax, which="x"):
    """A log axis labelled at the decades and at 2 and 5 between them, minor ticks unlabelled.

    Matplotlib's default labels the minor ticks of a short log axis as ``2x10^0 3x10^0 4x10^0``,
    which overlap; here only 1-2-5 values carry a label and every label is a plain number.
    """
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis = ax.xaxis if which == "x" else ax.yaxis
    (ax.set_xscale if which == "x" else ax.set_yscale)("log")
    lo, hi = (ax.get_xlim() if which == "x" else ax.get_ylim())
    decades = np.log10(hi) - np.log10(lo) if lo > 0 and hi > lo else 3.0
    subs = (1.0, 2.0, 5.0) if decades < 3 else (1.0,)
    axis.set_major_locator(LogLocator(base=10, subs=subs))
    axis.set_major_formatter(FuncFormatter(_plain_number))
    axis.set_minor_locator(LogLocator(base=10, subs=np.arange(2, 10)))
    axis.set_minor_formatter(NullFormatter())


def label_points(ax, xs, ys, labels, color=None, offset_pt=(6, 6)):
    """Write each point's label next to it (e.g. light/medium/heavy, x2, x4)."""
    for x, y, text in zip(xs, ys, labels):
        ax.annotate(str(text), (x, y), xytext=offset_pt, textcoords="offset points",
                    fontsize=FONT_SIZES["legend.fontsize"], color=color,
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.7))


def caption(fig, text):
    """A caption under the axes: what was simulated (exposure, amplitude) and what bands mean."""
    width = CAPTION_WIDTH_CHARS.get(getattr(fig, "_kinetosis_layout", "single"), 110)
    fig.supxlabel("\n".join(textwrap.wrap(text, width)), fontsize=FONT_SIZES["legend.fontsize"],
                  ha="center", color="0.25")


def legend(ax, **kwargs):
    """A legend that never covers the data if it can help it (best location, framed)."""
    kwargs.setdefault("loc", "best")
    kwargs.setdefault("framealpha", 0.85)
    return ax.legend(**kwargs)


def save(fig, path):
    """Write the figure (PNG at DPI unless the suffix says otherwise) and close it."""
    fig.savefig(path, dpi=DPI)
    matplotlib_pyplot().close(fig)
    return str(path)

