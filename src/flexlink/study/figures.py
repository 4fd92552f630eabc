"""Figures of the report: matplotlib (Agg) PNG and SVG, reproducible bytes.

Each figure is described by a :class:`FigureSpec` (panels of line series with axis
labels and units) and rendered by :func:`render`, which returns the PNG and SVG bytes.
SVG output uses a fixed hash salt and no date so that two runs give the same file.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Series", "Panel", "FigureSpec", "render"]

#: colours (colour-blind safe, Okabe-Ito) and line styles cycled over series
_COLORS = ("#000000", "#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9")
_STYLES = ("-", "--", "-.", ":")


@dataclass
class Series:
    """One line: ``x``, ``y`` (already in display units), a legend label."""

    label: str
    x: Any
    y: Any
    color: str | None = None
    style: str | None = None
    width: float = 1.6


@dataclass
class Panel:
    """One axes: series, axis labels with units, optional horizontal guide lines."""

    series: list[Series]
    ylabel: str
    xlabel: str = "time t (s)"
    title: str = ""
    hlines: list[tuple[float, str]] = field(default_factory=list)
    logx: bool = False
    logy: bool = False
    kind: str = "line"  # "line" or "marker"


@dataclass
class FigureSpec:
    """A figure: id (file stem), caption, panels (stacked side by side)."""

    fid: str
    caption: str
    panels: list[Panel]
    ncols: int = 2


def render(spec: FigureSpec) -> tuple[bytes, bytes]:
    """Render ``spec`` to ``(png_bytes, svg_bytes)``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(spec.panels)
    ncols = min(spec.ncols, n)
    nrows = int(np.ceil(n / ncols))
    with plt.rc_context(
        {
            "font.size": 10.5,
            "axes.titlesize": 11,
            "axes.labelsize": 10.5,
            "legend.fontsize": 9,
            "svg.hashsalt": "flexlink",
            "svg.fonttype": "none",
            "axes.grid": True,
            "grid.alpha": 0.3,
        }
    ):
        fig, axes = plt.subplots(nrows, ncols, figsize=(5.4 * ncols, 3.5 * nrows), squeeze=False)
        for k, panel in enumerate(spec.panels):
            ax = axes[k // ncols][k % ncols]
            for i, s in enumerate(panel.series):
                color = s.color or _COLORS[i % len(_COLORS)]
                style = s.style or _STYLES[(i // len(_COLORS)) % len(_STYLES)]
                if panel.kind == "marker":
                    ax.plot(s.x, s.y, marker="o", ms=4, ls=style, color=color, label=s.label,
                            lw=s.width)  # fmt: skip
                else:
                    ax.plot(s.x, s.y, ls=style, color=color, label=s.label, lw=s.width)
            for y, lab in panel.hlines:
                ax.axhline(y, color="#888888", lw=0.9, ls=":")
                if lab:
                    ax.annotate(lab, (0.99, y), xycoords=("axes fraction", "data"), ha="right",
                                va="bottom", fontsize=8.5, color="#555555")  # fmt: skip
            if panel.logx:
                ax.set_xscale("log")
            if panel.logy:
                ax.set_yscale("log")
            ax.set_xlabel(panel.xlabel)
            ax.set_ylabel(panel.ylabel)
            if panel.title:
                ax.set_title(panel.title)
            if panel.series:
                ax.legend(loc="best", framealpha=0.85)
        for k in range(n, nrows * ncols):
            axes[k // ncols][k % ncols].set_visible(False)
        fig.tight_layout()
        png = io.BytesIO()
        fig.savefig(png, format="png", dpi=110, metadata={"Software": None})
        svg = io.BytesIO()
        fig.savefig(svg, format="svg", metadata={"Date": None, "Creator": None})
        plt.close(fig)
    return png.getvalue(), svg.getvalue()
