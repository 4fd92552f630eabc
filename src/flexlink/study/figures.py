"""Figures of the report: one description, three outputs (inline SVG, PNG, CSV).

A figure is a :class:`FigureSpec` (panels of line series with axis labels and units,
Table 5.1 limits and the thesis's printed values as :class:`Mark`). It is rendered

- by :func:`render_svg` to a vector SVG (the report embeds it inline; ``figures/``
  holds a copy). Every figure has the same width and fonts. Time-series panels carry
  their axis ranges as ``data-*`` attributes, which the report's small script
  (``plot.js``, vendored, no remote resource) uses for zoom and hover; without scripts
  the SVG stays as it is;
- by :func:`render_png` (matplotlib, Agg) to a PNG at one resolution, same colours,
  line styles and markers;
- by :func:`to_csv` to the figure's data (one row per sample: panel, series, x, y).

Colours belong to models (:data:`MODEL_COLORS`), the same in every figure; within a
model, a series' ``variant`` selects a line style and a marker, so coinciding curves
stay distinguishable. Output bytes are reproducible (no dates, fixed ids).

Examples
--------
>>> import numpy as np
>>> t = np.linspace(0, 1, 11)
>>> spec = FigureSpec("demo", "a demo", [Panel([Series("lumped", t, t**2, model="lumped")],
...                   "θ (deg)", marks=[Mark("limit", "Table 5.1 limit", y=0.8)])])
>>> svg = render_svg(spec)
>>> svg.startswith("<svg") and 'class="fl-s"' in svg
True
>>> to_csv(spec).splitlines()[:2]
['"time t (s)","θ (deg): lumped"', '0,0']
"""

from __future__ import annotations

import html
import io
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "MODEL_COLORS",
    "Series",
    "Mark",
    "Panel",
    "FigureSpec",
    "render_svg",
    "render_png",
    "to_csv",
    "nice_ticks",
    "WIDTH_PX",
]

#: one colour per model across the whole report (Okabe-Ito, colour-blind safe)
MODEL_COLORS: dict[str, str] = {
    "rig": "#000000",
    "lumped": "#0072B2",
    "beam": "#D55E00",
    "assumed-modes": "#009E73",
    "thesis-rayleigh": "#CC79A7",
    "thesis": "#6b6b6b",
    "limit": "#b3261e",
    "other": "#E69F00",
    "arm": "#56B4E9",
    "measured": "#000000",
    "reference": "#888888",
}
#: per variant within a model: SVG dash pattern, matplotlib dashes, marker
_DASHES = ("", "7,3", "2,2.5", "9,3,2,3", "4,2")
_MPL_DASHES: tuple[Any, ...] = ("-", (0, (7, 3)), (0, (2, 2.5)), (0, (9, 3, 2, 3)), (0, (4, 2)))
_MARKERS = ("circle", "square", "triangle", "diamond", "cross")
_MPL_MARKERS = ("o", "s", "^", "D", "x")

#: every figure is this wide (px; the PNG at 100 dpi has the same size)
WIDTH_PX = 960
_PLOT_H = 250
_M_LEFT, _M_RIGHT, _M_TOP, _M_BOTTOM = 64, 16, 30, 42
_FONT = 12.5
_MAX_POINTS = 1000  # min/max buckets per series in the SVG (the CSV has every sample)


@dataclass
class Series:
    """One line: ``x``, ``y`` (already in display units), a legend label.

    ``model`` picks the colour (a key of :data:`MODEL_COLORS`), ``variant`` the line
    style and marker within that model.
    """

    label: str
    x: Any
    y: Any
    model: str = "other"
    variant: int = 0
    width: float = 1.7


@dataclass
class Mark:
    """A reference drawn on a panel.

    ``kind`` is ``"limit"`` (Table 5.1, dashed red), ``"thesis"`` (a value the thesis
    printed: a grey point at ``(x, y)``, or a dotted grey line when only ``y`` is known),
    ``"guide"`` (e.g. the 80° target, dotted grey) or ``"band"`` (an allowed region,
    light green: ``y`` to ``y2``, over ``x`` to ``x2`` when given, else the whole x
    range). ``y`` alone: a horizontal line; ``x`` alone: a vertical line; both: a point.
    """

    kind: str
    label: str
    y: float | None = None
    x: float | None = None
    model: str | None = None  # colour of a thesis value: the model it belongs to
    y2: float | None = None  # upper edge of a band
    x2: float | None = None  # right edge of a band

    @property
    def color(self) -> str:
        if self.kind == "band":
            return "#2e7d32"
        if self.kind == "limit":
            return MODEL_COLORS["limit"]
        if self.kind == "thesis":
            return MODEL_COLORS.get(self.model or "thesis", MODEL_COLORS["thesis"])
        return "#888888"


@dataclass
class Panel:
    """One axes: series, axis labels with units, marks, optional log axes and x range."""

    series: list[Series]
    ylabel: str
    xlabel: str = "time t (s)"
    title: str = ""
    marks: list[Mark] = field(default_factory=list)
    logx: bool = False
    logy: bool = False
    kind: str = "line"  # "line" or "marker" (points joined by thin lines)
    xlim: tuple[float, float] | None = None

    @property
    def interactive(self) -> bool:
        """Time series on linear axes get zoom and hover in the report."""
        return self.kind == "line" and not (self.logx or self.logy)


@dataclass
class FigureSpec:
    """A figure: id (file stem), caption, panels (side by side, ``ncols`` per row)."""

    fid: str
    caption: str
    panels: list[Panel]
    ncols: int = 2


# ----------------------------------------------------------------------------------
# axes
# ----------------------------------------------------------------------------------
def nice_ticks(lo: float, hi: float, n: int = 6) -> tuple[float, float, list[float]]:
    """Round ``[lo, hi]`` outward to a 1-2-2.5-5 step; return ``(lo, hi, ticks)``.

    Examples
    --------
    >>> nice_ticks(0.0, 87.3)
    (0.0, 100.0, [0.0, 20.0, 40.0, 60.0, 80.0, 100.0])
    """
    if not (math.isfinite(lo) and math.isfinite(hi)):
        lo, hi = 0.0, 1.0
    if hi - lo <= 1e-12 * max(abs(lo), abs(hi), 1.0):
        pad = max(abs(lo) * 0.05, 1e-3)
        lo, hi = lo - pad, hi + pad
    raw = (hi - lo) / n
    mag = 10.0 ** math.floor(math.log10(raw))
    step = mag
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        if raw <= m * mag * (1 + 1e-9):
            step = m * mag
            break
    lo2 = math.floor(lo / step + 1e-9) * step
    hi2 = math.ceil(hi / step - 1e-9) * step
    k = int(round((hi2 - lo2) / step))
    ticks = [round(lo2 + i * step, 12) for i in range(k + 1)]
    return float(round(lo2, 12)), float(round(hi2, 12)), ticks


def _log_ticks(lo: float, hi: float) -> tuple[float, float, list[float]]:
    """Decades (in log10 units) around ``[lo, hi]`` (already log10)."""
    a, b = math.floor(lo + 1e-9), math.ceil(hi - 1e-9)
    if b == a:
        b = a + 1
    return float(a), float(b), [float(k) for k in range(a, b + 1)]


def _tick_label(v: float, step: float, log: bool) -> str:
    if log:
        x = 10.0**v
        s = f"{x:g}" if 1e-3 <= x < 1e5 else f"1e{int(round(v))}"
    else:
        dec = max(0, -math.floor(math.log10(step) + 1e-9)) if step > 0 else 0
        if step > 0 and abs(step / 10.0 ** math.floor(math.log10(step)) - 2.5) < 1e-9:
            dec += 1
        s = f"{v:.{dec}f}"
        if s.startswith("-") and float(s) == 0:
            s = s[1:]
    return s.replace("-", "−")


def _finite_range(vals: list[np.ndarray]) -> tuple[float, float]:
    v = np.concatenate([np.asarray(a, float).ravel() for a in vals]) if vals else np.zeros(0)
    v = v[np.isfinite(v)]
    if not v.size:
        return 0.0, 1.0
    return float(v.min()), float(v.max())


@dataclass
class _Axes:
    """Pixel box and data ranges of one panel (log axes in log10 units)."""

    x0: float
    y0: float
    w: float
    h: float
    xlo: float
    xhi: float
    ylo: float
    yhi: float
    xticks: list[float]
    yticks: list[float]
    logx: bool
    logy: bool

    def px(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X = np.log10(x) if self.logx else x
        Y = np.log10(y) if self.logy else y
        return (
            self.x0 + (X - self.xlo) / (self.xhi - self.xlo) * self.w,
            self.y0 + self.h - (Y - self.ylo) / (self.yhi - self.ylo) * self.h,
        )


def _visible(s: Series, xlim: tuple[float, float] | None) -> tuple[np.ndarray, np.ndarray]:
    x, y = np.asarray(s.x, float), np.asarray(s.y, float)
    if xlim is not None:
        k = (x >= xlim[0]) & (x <= xlim[1])
        x, y = x[k], y[k]
    return x, y


def _axes(panel: Panel, x0: float, y0: float, w: float, h: float) -> _Axes:
    xs, ys = [], []
    for s in panel.series:
        x, y = _visible(s, panel.xlim)
        xs.append(x)
        ys.append(y)
    for m in panel.marks:
        if m.x is not None and m.y is not None:
            xs.append(np.array([m.x]))
        if m.y is not None and panel.xlim is None:
            ys.append(np.array([m.y] if m.y2 is None else [m.y, m.y2]))
    if panel.logx:
        xs = [np.log10(np.where(a > 0, a, np.nan)) for a in xs]
    if panel.logy:
        ys = [np.log10(np.where(a > 0, a, np.nan)) for a in ys]
    xlo, xhi = panel.xlim if panel.xlim is not None else _finite_range(xs)
    ylo, yhi = _finite_range(ys)
    pad = 0.03 * (yhi - ylo)
    if panel.logx:
        xlo, xhi, xt = _log_ticks(xlo - 0.05, xhi + 0.05)
    elif panel.xlim is not None:
        _, _, xt = nice_ticks(xlo, xhi)
        xt = [v for v in xt if xlo - 1e-9 <= v <= xhi + 1e-9]
    else:
        xlo, xhi, xt = nice_ticks(xlo, xhi)
    if panel.logy:
        ylo, yhi, yt = _log_ticks(ylo - 0.05, yhi + 0.05)
    else:  # the data range plus 3 %, ticks inside it
        ylo, yhi = ylo - pad, yhi + pad
        if yhi - ylo <= 1e-12 * max(abs(ylo), abs(yhi), 1.0):
            ylo, yhi = ylo - max(abs(ylo) * 0.05, 1e-3), yhi + max(abs(yhi) * 0.05, 1e-3)
        yt = [v for v in nice_ticks(ylo, yhi)[2] if ylo - 1e-12 <= v <= yhi + 1e-12]
    return _Axes(x0, y0, w, h, xlo, xhi, ylo, yhi, xt, yt, panel.logx, panel.logy)


def _decimate(x: np.ndarray, y: np.ndarray, n: int = _MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """At most about ``3 n`` points: per bucket of samples its first, min and max (peaks
    kept), and the last sample."""
    if x.size <= 3 * n:
        return x, y
    k = -(-x.size // n)
    pad = n * k - x.size
    Y = np.concatenate([y, np.full(pad, y[-1])]).reshape(n, k)
    Yf = np.where(np.isfinite(Y), Y, 0.0)
    base = np.arange(n) * k
    idx = np.concatenate([base, base + np.argmin(Yf, axis=1), base + np.argmax(Yf, axis=1),
                          [x.size - 1]])  # fmt: skip
    keep = np.unique(np.minimum(idx, x.size - 1))
    return x[keep], y[keep]


# ----------------------------------------------------------------------------------
# SVG
# ----------------------------------------------------------------------------------
def _esc(s: Any) -> str:
    return html.escape(str(s), quote=True)


def _color(s: Series) -> str:
    return MODEL_COLORS.get(s.model, MODEL_COLORS["other"])


def _marker_path(shape: str, r: float = 3.6) -> str:
    if shape == "square":
        return f"M{-r},{-r}H{r}V{r}H{-r}Z"
    if shape == "triangle":
        return f"M0,{-r * 1.2}L{r * 1.1},{r * 0.8}L{-r * 1.1},{r * 0.8}Z"
    if shape == "diamond":
        return f"M0,{-r * 1.3}L{r},0L0,{r * 1.3}L{-r},0Z"
    if shape == "cross":
        return f"M{-r},{-r}L{r},{r}M{-r},{r}L{r},{-r}"
    return f"M{r},0A{r},{r} 0 1 1 {-r},0A{r},{r} 0 1 1 {r},0Z"


def _points(X: np.ndarray, Y: np.ndarray) -> str:
    ok = np.isfinite(X) & np.isfinite(Y)
    # one %-format per point over plain floats (the per-value f-string was the hot spot)
    return " ".join(map("%.1f,%.1f".__mod__, zip(X[ok].tolist(), Y[ok].tolist(), strict=True)))


def _legend_items(panel: Panel) -> list[tuple[str, str, str, str | None]]:
    """(label, colour, dash, marker shape) of the legend, marks last."""
    items = []
    for s in panel.series:
        v = s.variant % len(_DASHES)
        items.append((s.label, _color(s), _DASHES[v], _MARKERS[v]))
    seen = set()
    for m in panel.marks:
        if m.label in seen:
            continue
        seen.add(m.label)
        if m.kind == "limit":
            items.append((m.label, m.color, "6,4", None))
        elif m.kind == "band":
            items.append((m.label, m.color, "", None))
        elif m.kind == "thesis":
            point = m.x is not None and m.y is not None
            items.append((m.label, m.color, "" if point else "1.5,3",
                          "diamond-open" if point else None))  # fmt: skip
        else:
            items.append((m.label, m.color, "1.5,3", None))
    return items


def _legend_layout(items: list, width: float) -> tuple[list[tuple[float, float]], float]:
    pos, x, y, row_h = [], 0.0, 0.0, 18.0
    for label, *_ in items:
        w = 34 + 7.2 * len(label) + 18
        if x > 0 and x + w > width:
            x, y = 0.0, y + row_h
        pos.append((x, y))
        x += w
    return pos, (y + row_h if items else 0.0)


def _marker_def(fid: str, shape: str, color: str) -> tuple[str, str]:
    mid = f"{fid}-mk-{shape}-{color.lstrip('#')}"
    fill = "none" if shape in ("cross", "diamond-open") else color
    d = _marker_path("diamond" if shape == "diamond-open" else shape,
                     4.6 if shape == "diamond-open" else 3.6)  # fmt: skip
    return mid, (
        f'<marker id="{mid}" viewBox="-7 -7 14 14" markerWidth="14" markerHeight="14" '
        f'markerUnits="userSpaceOnUse" orient="0"><path d="{d}" fill="{fill}" '
        f'stroke="{color}" stroke-width="1.4"/></marker>'
    )


def _ytick_labels(ax: _Axes) -> list[str]:
    ystep = ax.yticks[1] - ax.yticks[0] if len(ax.yticks) > 1 else 1.0
    return [_tick_label(v, ystep, ax.logy) for v in ax.yticks] or [""]


def _svg_axis(ax: _Axes, panel: Panel) -> list[str]:
    out = ['<g class="fl-axis">']
    bottom = ax.y0 + ax.h
    xstep = ax.xticks[1] - ax.xticks[0] if len(ax.xticks) > 1 else 1.0
    ystep = ax.yticks[1] - ax.yticks[0] if len(ax.yticks) > 1 else 1.0
    for v in ax.xticks:
        X = ax.x0 + (v - ax.xlo) / (ax.xhi - ax.xlo) * ax.w
        out.append(f'<line class="fl-grid" x1="{X:.1f}" x2="{X:.1f}" y1="{ax.y0:.1f}" '
                   f'y2="{bottom:.1f}"/><text x="{X:.1f}" y="{bottom + 15:.1f}" '
                   f'text-anchor="middle">{_tick_label(v, xstep, ax.logx)}</text>')  # fmt: skip
    for v in ax.yticks:
        Y = ax.y0 + ax.h - (v - ax.ylo) / (ax.yhi - ax.ylo) * ax.h
        out.append(f'<line class="fl-grid" x1="{ax.x0:.1f}" x2="{ax.x0 + ax.w:.1f}" '
                   f'y1="{Y:.1f}" y2="{Y:.1f}"/><text x="{ax.x0 - 6:.1f}" y="{Y + 4:.1f}" '
                   f'text-anchor="end">{_tick_label(v, ystep, ax.logy)}</text>')  # fmt: skip
    out.append("</g>")
    return out


def _svg_panel(spec: FigureSpec, k: int, panel: Panel, px: float, py: float, pw: float,
               defs: dict[str, str]) -> tuple[list[str], float]:  # fmt: skip
    ax = _axes(panel, px + _M_LEFT, py + _M_TOP, pw - _M_LEFT - _M_RIGHT, _PLOT_H)
    left = _M_LEFT + max(0.0, 7.4 * max(len(t) for t in _ytick_labels(ax)) - 40)
    if left > _M_LEFT:  # long tick labels: a wider left margin
        ax = _axes(panel, px + left, py + _M_TOP, pw - left - _M_RIGHT, _PLOT_H)
    cid = f"{spec.fid}-clip{k}"
    attrs = (
        f'data-box="{ax.x0:.1f} {ax.y0:.1f} {ax.w:.1f} {ax.h:.1f}" '
        f'data-xlim="{ax.xlo:.10g} {ax.xhi:.10g}" data-ylim="{ax.ylo:.10g} {ax.yhi:.10g}" '
        f'data-xlabel="{_esc(panel.xlabel)}"'
    )
    inter = ' data-zoom="1"' if panel.interactive else ""
    out = [f'<g class="fl-panel" {attrs}{inter}>']
    if panel.title:
        out.append(f'<text class="fl-title" x="{ax.x0 + ax.w / 2:.1f}" y="{py + 19:.1f}" '
                   f'text-anchor="middle">{_esc(panel.title)}</text>')  # fmt: skip
    out.append(f'<clipPath id="{cid}"><rect x="{ax.x0:.1f}" y="{ax.y0:.1f}" width="{ax.w:.1f}" '
               f'height="{ax.h:.1f}"/></clipPath>')  # fmt: skip
    out.append(f'<rect class="fl-frame" x="{ax.x0:.1f}" y="{ax.y0:.1f}" width="{ax.w:.1f}" '
               f'height="{ax.h:.1f}"/>')  # fmt: skip
    out += _svg_axis(ax, panel)
    out.append(f'<text class="fl-label" x="{ax.x0 + ax.w / 2:.1f}" y="{ax.y0 + ax.h + 34:.1f}" '
               f'text-anchor="middle">{_esc(panel.xlabel)}</text>')  # fmt: skip
    yl_x, yl_y = px + 15, ax.y0 + ax.h / 2
    out.append(f'<text class="fl-label" transform="translate({yl_x:.1f},{yl_y:.1f}) rotate(-90)" '
               f'text-anchor="middle">{_esc(panel.ylabel)}</text>')  # fmt: skip
    out.append(f'<g clip-path="url(#{cid})">')
    # marks first (under the data)
    big = 1e6
    for m in panel.marks:
        color = m.color
        if m.kind == "band":  # an allowed region: a light rectangle
            xa = (
                ax.x0 - big if m.x is None else float(ax.px(np.array([m.x]), np.array([1.0]))[0][0])
            )
            xb = ax.x0 + ax.w + big
            if m.x2 is not None:
                xb = float(ax.px(np.array([m.x2]), np.array([1.0]))[0][0])
            ya, yb = ax.px(np.array([1.0, 1.0]), np.array([m.y, m.y2]))[1]
            # a closed polyline (not a rect) so that the report's zoom redraws it too
            BX, BY = np.array([xa, xb, xb, xa, xa]), np.array([ya, ya, yb, yb, ya])
            out.append(f'<polyline class="fl-m fl-band" data-label="{_esc(m.label)}" '
                       f'fill="{color}" fill-opacity="0.12" stroke="none" '
                       f'points="{_points(BX, BY)}"/>')  # fmt: skip
            continue
        dash = {"limit": "6,4"}.get(m.kind, "1.5,3")
        if m.x is not None and m.y is not None:
            mid, d = _marker_def(spec.fid, "diamond-open", color)
            defs[mid] = d
            X, Y = ax.px(np.array([m.x, m.x]), np.array([m.y, m.y]))
            X[1] += 0.1
            out.append(f'<polyline class="fl-m" data-label="{_esc(m.label)}" fill="none" '
                       f'stroke="none" marker-start="url(#{mid})" points="{_points(X, Y)}"/>')  # fmt: skip
            continue
        if m.y is not None:
            X = np.array([ax.x0 - big, ax.x0 + ax.w + big])
            Y = ax.px(np.array([1.0, 1.0]), np.array([m.y, m.y]))[1]
        else:
            X = ax.px(np.array([m.x, m.x]), np.array([1.0, 1.0]))[0]
            Y = np.array([ax.y0 + ax.h + big, ax.y0 - big])
        out.append(f'<polyline class="fl-m" fill="none" stroke="{color}" stroke-width="1.2" '
                   f'stroke-dasharray="{dash}" points="{_points(X, Y)}"/>')  # fmt: skip
    ns = max(len(panel.series), 1)
    for i, s in enumerate(panel.series):
        x, y = _visible(s, None)
        if panel.logx:
            ok = x > 0
            x, y = x[ok], y[ok]
        x, y = _decimate(x, y)
        X, Y = ax.px(x, y)
        color, v = _color(s), s.variant % len(_DASHES)
        dash = f' stroke-dasharray="{_DASHES[v]}"' if _DASHES[v] else ""
        lw = 1.0 if panel.kind == "marker" else s.width
        out.append(f'<polyline class="fl-s" data-label="{_esc(s.label)}" fill="none" '
                   f'stroke="{color}" stroke-width="{lw}"{dash} stroke-linejoin="round" '
                   f'points="{_points(X, Y)}"/>')  # fmt: skip
        # markers: about 10 along the visible x range, shifted per series
        mid, d = _marker_def(spec.fid, _MARKERS[v], color)
        defs[mid] = d
        xm, ym = _visible(s, panel.xlim)
        if panel.kind == "marker" or xm.size <= 12:
            sel = np.arange(xm.size)
        else:
            lo, hi = float(xm[0]), float(xm[-1])
            at = lo + (hi - lo) * (np.arange(10) + 0.5 + (i / ns) - 0.5 / ns) / 10
            sel = np.unique(np.searchsorted(xm, at).clip(0, xm.size - 1))
        Xm, Ym = ax.px(xm[sel], ym[sel])
        out.append(f'<polyline class="fl-k" fill="none" stroke="none" marker-start="url(#{mid})" '
                   f'marker-mid="url(#{mid})" marker-end="url(#{mid})" '
                   f'points="{_points(Xm, Ym)}"/>')  # fmt: skip
    out.append("</g>")
    # legend below the axes (never over the data)
    items = _legend_items(panel)
    pos, lh = _legend_layout(items, pw - _M_LEFT - _M_RIGHT)
    ly0 = ax.y0 + ax.h + _M_BOTTOM + 6
    out.append('<g class="fl-legend">')
    for (label, color, dash, shape), (lx, ly) in zip(items, pos, strict=True):
        X, Y = ax.x0 + lx, ly0 + ly
        da = f' stroke-dasharray="{dash}"' if dash else ""
        sw = 0 if shape == "diamond-open" else 1.8
        out.append(f'<line x1="{X:.1f}" x2="{X + 28:.1f}" y1="{Y:.1f}" y2="{Y:.1f}" '
                   f'stroke="{color}" stroke-width="{sw}"{da}/>')  # fmt: skip
        if shape:
            mid, d = _marker_def(spec.fid, shape, color)
            defs[mid] = d
            out.append(f'<polyline fill="none" stroke="none" marker-start="url(#{mid})" '
                       f'points="{X + 14:.1f},{Y:.1f} {X + 14.1:.1f},{Y:.1f}"/>')  # fmt: skip
        out.append(f'<text x="{X + 34:.1f}" y="{Y + 4:.1f}">{_esc(label)}</text>')
    out.append("</g></g>")
    return out, _M_TOP + _PLOT_H + _M_BOTTOM + 6 + lh + 4


_SVG_STYLE = (
    f"text{{font-family:'DejaVu Sans','Liberation Sans',Arial,sans-serif;font-size:{_FONT}px;"
    "fill:#1d2125}.fl-title{font-weight:600}.fl-grid{stroke:#e3e6ea;stroke-width:1}"
    ".fl-frame{fill:none;stroke:#555;stroke-width:1}"
)


def render_svg(spec: FigureSpec) -> str:
    """The figure as a standalone SVG string (usable inline in HTML)."""
    n = len(spec.panels)
    ncols = max(1, min(spec.ncols, n))
    pw = WIDTH_PX / ncols
    defs: dict[str, str] = {}
    body: list[str] = []
    y, height = 0.0, 0.0
    for r in range(math.ceil(n / ncols)):
        row_h = 0.0
        for c in range(ncols):
            k = r * ncols + c
            if k >= n:
                break
            part, h = _svg_panel(spec, k, spec.panels[k], c * pw, y, pw, defs)
            body += part
            row_h = max(row_h, h)
        y += row_h
        height = y
    H = math.ceil(height)
    head = (
        f'<svg xmlns="http://www.w3.org/2000/svg" class="fl-fig" id="{spec.fid}-svg" '
        f'width="{WIDTH_PX}" height="{H}" viewBox="0 0 {WIDTH_PX} {H}" role="img" '
        f'aria-label="{_esc(spec.caption)}"><style>{_SVG_STYLE}</style>'
        f'<rect width="{WIDTH_PX}" height="{H}" fill="#ffffff"/>'
    )
    return (
        head
        + "<defs>"
        + "".join(defs[k] for k in sorted(defs))
        + "</defs>"
        + "".join(body)
        + "</svg>\n"
    )


# ----------------------------------------------------------------------------------
# PNG (matplotlib) and CSV
# ----------------------------------------------------------------------------------
def render_png(spec: FigureSpec, dpi: int = 100) -> bytes:
    """The figure as PNG bytes (matplotlib Agg), ``WIDTH_PX`` wide, same styles as the SVG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(spec.panels)
    ncols = max(1, min(spec.ncols, n))
    nrows = math.ceil(n / ncols)
    rows_leg = max(len(_legend_items(p)) for p in spec.panels)
    leg_in = 0.19 * math.ceil(rows_leg / (1 if ncols > 1 else 2))
    with plt.rc_context({"font.size": 9.5, "axes.grid": True, "grid.color": "#e3e6ea",
                         "legend.fontsize": 8.5}):  # fmt: skip
        fig, axes = plt.subplots(nrows, ncols, squeeze=False,
                                 figsize=(WIDTH_PX / dpi, nrows * (3.3 + leg_in)))  # fmt: skip
        for k, panel in enumerate(spec.panels):
            ax = axes[k // ncols][k % ncols]
            for m in panel.marks:
                if m.kind == "band":
                    bk = {"color": m.color, "alpha": 0.12, "lw": 0, "label": m.label}
                    if m.x is None and m.x2 is None:
                        ax.axhspan(m.y, m.y2, **bk)
                    else:
                        right = max(float(np.nanmax(np.asarray(s.x, float)))
                                    for s in panel.series) if panel.series else m.x  # fmt: skip
                        ax.fill_between([m.x or 0.0, right if m.x2 is None else m.x2],
                                        m.y, m.y2, **bk)  # fmt: skip
                    continue
                kw: dict[str, Any] = {"lw": 1.1, "color": m.color}
                kw["ls"] = (0, (6, 4)) if m.kind == "limit" else (0, (1.5, 3))
                if m.x is not None and m.y is not None:
                    ax.plot([m.x], [m.y], marker="D", ms=7, mfc="none", ls="none",
                            color=m.color, label=m.label)  # fmt: skip
                elif m.y is not None:
                    ax.axhline(m.y, label=m.label, **kw)
                elif m.x is not None:
                    ax.axvline(m.x, label=m.label, **kw)
            for s in panel.series:
                v = s.variant % len(_DASHES)
                x, y = _decimate(np.asarray(s.x, float), np.asarray(s.y, float), 600)
                every = max(1, x.size // 10) if panel.kind == "line" else 1
                ax.plot(x, y, color=_color(s), ls=_MPL_DASHES[v], marker=_MPL_MARKERS[v],
                        ms=5 if panel.kind == "line" else 5.5, markevery=every,
                        lw=1.0 if panel.kind == "marker" else s.width, label=s.label,
                        mfc=_color(s) if _MPL_MARKERS[v] != "x" else None)  # fmt: skip
            if panel.xlim is not None:
                ax.set_xlim(*panel.xlim)
                lo, hi = _finite_range([_visible(s, panel.xlim)[1] for s in panel.series])
                pad = 0.05 * (hi - lo) or 1e-3
                ax.set_ylim(lo - pad, hi + pad)
            if panel.logx:
                ax.set_xscale("log")
            if panel.logy:
                ax.set_yscale("log")
            ax.set_xlabel(panel.xlabel)
            ax.set_ylabel(panel.ylabel)
            if panel.title:
                ax.set_title(panel.title, fontsize=10)
            h, lab = ax.get_legend_handles_labels()
            if h:
                seen: dict[str, Any] = {}
                for hh, ll in zip(h, lab, strict=True):
                    seen.setdefault(ll, hh)
                ax.legend(seen.values(), seen.keys(), loc="upper left", frameon=False,
                          bbox_to_anchor=(0.0, -0.55 / 3.3 * 1.0 - 0.05),
                          ncol=1 if ncols > 1 else 2)  # fmt: skip
        for k in range(n, nrows * ncols):
            axes[k // ncols][k % ncols].set_visible(False)
        H = nrows * (3.3 + leg_in)
        fig.subplots_adjust(left=0.08 if ncols > 1 else 0.06, right=0.98, top=1 - 0.35 / H,
                            bottom=(0.75 + leg_in) / H, wspace=0.28,
                            hspace=(0.9 + leg_in) / 2.2)  # fmt: skip
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
        plt.close(fig)
    return buf.getvalue()


def _csv_cell(v: Any) -> str:
    s = str(v)
    return '"' + s.replace('"', '""') + '"' if any(c in s for c in ',"\n ') else s


def to_csv(spec: FigureSpec) -> str:
    """Every sample of every series, in display units, as plotted.

    When all series share one x grid (the time series): one column ``x`` (named after
    the x axis) and one column per series, named ``"<y axis>: <series>"``. Otherwise
    one row per sample: ``panel,series,x,y`` (``panel`` is the y axis with its unit).
    """
    series = [(p, s) for p in spec.panels for s in p.series]
    xs = [np.asarray(s.x, float) for _, s in series]
    if series and all(x.shape == xs[0].shape and np.array_equal(x, xs[0]) for x in xs):
        head = [_csv_cell(spec.panels[0].xlabel)]
        head += [_csv_cell(f"{p.ylabel}: {s.label}") for p, s in series]
        cols = np.column_stack([xs[0]] + [np.asarray(s.y, float) for _, s in series])
        lines = [",".join(head)]
        row_fmt = ",".join(["%.10g"] * cols.shape[1])  # one %-format per row
        lines += [row_fmt % tuple(row) for row in cols.tolist()]
        return "\n".join(lines) + "\n"
    lines = ["panel,series,x,y"]
    for p in spec.panels:
        pl = _csv_cell(p.ylabel)
        for s in p.series:
            sl = _csv_cell(s.label)
            x, y = np.asarray(s.x, float), np.asarray(s.y, float)
            lines.extend(f"{pl},{sl},{a:.10g},{b:.10g}" for a, b in zip(x, y, strict=True))
    return "\n".join(lines) + "\n"
