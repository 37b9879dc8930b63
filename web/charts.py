"""Charts as inline SVG, drawn on the server: grouped bars (the paper's Fig. 3), curves (its Fig. 4 and
the pack plots), a call-trace timeline and sparklines. No script, no external asset."""

from __future__ import annotations

import math

from web.html import Safe, esc

PALETTE = ["#3b6fd8", "#e07b39", "#2f9e6e", "#b04ac9", "#c7413b", "#6b7a8f", "#c9a227", "#1fa6b8"]
FAMILY_COLOURS = {"capture": "#3b6fd8", "perception": "#b04ac9", "sense": "#2f9e6e", "motion": "#e07b39",
                  "log": "#6b7a8f", "other": "#999999"}


def colour(i: int) -> str:
    return PALETTE[i % len(PALETTE)]


def _f(v: float) -> str:
    return f"{v:.1f}"


def nice_ticks(lo: float, hi: float, count: int = 5) -> list[float]:
    if hi <= lo:
        hi = lo + 1.0
    raw = (hi - lo) / max(count, 1)
    magnitude = 10 ** math.floor(math.log10(raw))
    step = next(m * magnitude for m in (1, 2, 2.5, 5, 10) if m * magnitude >= raw)
    first = math.ceil(lo / step) * step
    ticks, value = [], first
    while value <= hi + step * 1e-9:
        ticks.append(round(value, 10))
        value += step
    return ticks


def _tick_label(v: float) -> str:
    return f"{v:g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.1e}"


def legend(names: list[str], colours: list[str]) -> Safe:
    items = "".join(f'<span class="key"><i style="background:{c}"></i>{esc(n)}</span>' for n, c in zip(names, colours))
    return Safe(f'<div class="legend">{items}</div>')


def grouped_bars(groups: list[str], series: list[str], values: dict[tuple[str, str], float | None], *,
                 title: str = "", labels: dict[tuple[str, str], str] | None = None, ymax: float = 1.0,
                 percent: bool = True, width: int = 560, height: int = 240) -> Safe:
    """Bars of `series` side by side within each of `groups` (e.g. arms within axes)."""
    left, right, top, bottom = 44, 10, 24, 36
    plot_w, plot_h = width - left - right, height - top - bottom
    parts = [f'<svg class="chart" viewBox="0 0 {width} {height}" width="{width}" height="{height}" role="img" '
             f'aria-label="{esc(title)}">']
    if title:
        parts.append(f'<text x="{left}" y="14" class="title">{esc(title)}</text>')
    for t in nice_ticks(0, ymax, 4):
        y = top + plot_h * (1 - t / ymax)
        parts.append(f'<line x1="{left}" x2="{width - right}" y1="{_f(y)}" y2="{_f(y)}" class="grid"/>')
        label = f"{t * 100:.0f}%" if percent else _tick_label(t)
        parts.append(f'<text x="{left - 6}" y="{_f(y + 4)}" class="tick" text-anchor="end">{label}</text>')
    slot = plot_w / max(len(groups), 1)
    bar_w = min(28.0, slot * 0.8 / max(len(series), 1))
    for g, group in enumerate(groups):
        x0 = left + g * slot + (slot - bar_w * len(series)) / 2
        for s, name in enumerate(series):
            value = values.get((group, name))
            if value is None:
                continue
            h = plot_h * max(0.0, min(value, ymax)) / ymax
            x, y = x0 + s * bar_w, top + plot_h - h
            text = (labels or {}).get((group, name)) or (f"{value * 100:.1f}%" if percent else f"{value:g}")
            parts.append(f'<rect x="{_f(x)}" y="{_f(y)}" width="{_f(bar_w - 2)}" height="{_f(h)}" '
                         f'fill="{colour(s)}"><title>{esc(group)} · {esc(name)}: {esc(text)}</title></rect>')
            parts.append(f'<text x="{_f(x + bar_w / 2 - 1)}" y="{_f(y - 3)}" class="value" '
                         f'text-anchor="middle">{esc(f"{value * 100:.0f}" if percent else f"{value:g}")}</text>')
        parts.append(f'<text x="{_f(left + g * slot + slot / 2)}" y="{height - bottom + 16}" class="tick" '
                     f'text-anchor="middle">{esc(group)}</text>')
    parts.append(f'<line x1="{left}" x2="{width - right}" y1="{top + plot_h}" y2="{top + plot_h}" class="axis"/>')
    parts.append("</svg>")
    return Safe(f'<div class="plot">{"".join(parts)}{legend(series, [colour(i) for i in range(len(series))])}</div>')


def line_chart(series: list[tuple[str, list[tuple[float, float]]]], *, title: str = "", xlabel: str = "",
               ylabel: str = "", ymin: float | None = None, ymax: float | None = None, percent: bool = False,
               markers: list[tuple[float, str]] | None = None, width: int = 560, height: int = 220,
               points: bool = False, step: bool = False, equal: bool = False, colours: list[str] | None = None,
               integer_x: bool = False, always_legend: bool = False) -> Safe:
    """Curves through (x, y) points; vertical `markers` at x positions (events)."""
    xs = [x for _, pts in series for x, _ in pts]
    ys = [y for _, pts in series for _, y in pts]
    if not xs:
        return Safe('<p class="muted">no data</p>')
    x_lo, x_hi = min(xs), max(xs)
    y_lo = min(ys) if ymin is None else ymin
    y_hi = max(ys) if ymax is None else ymax
    if x_hi == x_lo:
        x_lo, x_hi = x_lo - 0.5, x_hi + 0.5
    if y_hi == y_lo:
        y_lo, y_hi = y_lo - 0.5, y_hi + 0.5
    if ymin is None and ymax is None:
        pad = (y_hi - y_lo) * 0.06
        y_lo, y_hi = y_lo - pad, y_hi + pad
    if points:  # room for the marks at the ends
        pad = (x_hi - x_lo) * 0.04
        x_lo, x_hi = x_lo - pad, x_hi + pad
    left, right, top, bottom = 52, 12, 22 if title else 10, 34
    plot_w, plot_h = width - left - right, height - top - bottom
    if equal:  # same metres per pixel on both axes (a top-down path)
        scale = min(plot_w / (x_hi - x_lo), plot_h / (y_hi - y_lo))
        cx, cy = (x_lo + x_hi) / 2, (y_lo + y_hi) / 2
        x_lo, x_hi = cx - plot_w / scale / 2, cx + plot_w / scale / 2
        y_lo, y_hi = cy - plot_h / scale / 2, cy + plot_h / scale / 2

    def px(x):
        return left + plot_w * (x - x_lo) / (x_hi - x_lo)

    def py(y):
        return top + plot_h * (1 - (y - y_lo) / (y_hi - y_lo))

    colours = colours or [colour(i) for i in range(len(series))]
    parts = [f'<svg class="chart" viewBox="0 0 {width} {height}" width="{width}" height="{height}" role="img" '
             f'aria-label="{esc(title or ylabel)}">']
    if title:
        parts.append(f'<text x="{left}" y="14" class="title">{esc(title)}</text>')
    for t in nice_ticks(y_lo, y_hi, 4):
        y = py(t)
        parts.append(f'<line x1="{left}" x2="{width - right}" y1="{_f(y)}" y2="{_f(y)}" class="grid"/>')
        label = f"{t * 100:.0f}%" if percent else _tick_label(t)
        parts.append(f'<text x="{left - 6}" y="{_f(y + 4)}" class="tick" text-anchor="end">{label}</text>')
    for t in nice_ticks(x_lo, x_hi, 6):
        if integer_x and t != int(t):
            continue
        x = px(t)
        parts.append(f'<line x1="{_f(x)}" x2="{_f(x)}" y1="{top + plot_h}" y2="{top + plot_h + 4}" class="axis"/>')
        parts.append(f'<text x="{_f(x)}" y="{top + plot_h + 16}" class="tick" text-anchor="middle">{_tick_label(t)}</text>')
    for x, label in markers or []:
        parts.append(f'<line x1="{_f(px(x))}" x2="{_f(px(x))}" y1="{top}" y2="{top + plot_h}" class="marker">'
                     f'<title>{esc(label)}</title></line>')
    for (name, pts), c in zip(series, colours):
        if not pts:
            continue
        coords = []
        for i, (x, y) in enumerate(pts):
            if step and i:
                coords.append(f"{_f(px(x))},{_f(py(pts[i - 1][1]))}")
            coords.append(f"{_f(px(x))},{_f(py(y))}")
        parts.append(f'<polyline points="{" ".join(coords)}" fill="none" stroke="{c}" stroke-width="1.8">'
                     f'<title>{esc(name)}</title></polyline>')
        if points:
            parts.extend(f'<circle cx="{_f(px(x))}" cy="{_f(py(y))}" r="2.6" fill="{c}"><title>{esc(name)}: '
                         f'{esc(_tick_label(x))}, {esc(f"{y * 100:.1f}%" if percent else _tick_label(y))}</title></circle>'
                         for x, y in pts)
    parts.append(f'<rect x="{left}" y="{top}" width="{plot_w}" height="{plot_h}" class="frame"/>')
    if xlabel:
        parts.append(f'<text x="{left + plot_w / 2}" y="{height - 4}" class="tick" text-anchor="middle">{esc(xlabel)}</text>')
    if ylabel:
        parts.append(f'<text transform="translate(12 {top + plot_h / 2}) rotate(-90)" class="tick" '
                     f'text-anchor="middle">{esc(ylabel)}</text>')
    parts.append("</svg>")
    names = [name for name, _ in series]
    key = legend(names, colours) if len(series) > 1 or always_legend else ""
    return Safe(f'<div class="plot">{"".join(parts)}{key}</div>')


def sparkline(values: list[float], *, width: int = 120, height: int = 24, mark: int | None = None) -> Safe:
    if not values:
        return Safe("")
    lo, hi = min(values), max(values)
    span = (hi - lo) or 1.0
    n = max(len(values) - 1, 1)
    pts = " ".join(f"{_f(2 + (width - 4) * i / n)},{_f(height - 2 - (height - 4) * (v - lo) / span)}"
                   for i, v in enumerate(values))
    extra = ""
    if mark is not None and 0 <= mark < len(values):
        x = 2 + (width - 4) * mark / n
        extra = f'<line x1="{_f(x)}" x2="{_f(x)}" y1="0" y2="{height}" class="marker"/>'
    return Safe(f'<svg class="spark" viewBox="0 0 {width} {height}" width="{width}" height="{height}">{extra}'
                f'<polyline points="{pts}" fill="none" stroke="#3b6fd8" stroke-width="1.5"/></svg>')


def timeline(entries: list[dict], families: dict[str, str], total_steps: int, *, width: int = 900) -> Safe:
    """The call trace over control steps, one lane per budget family; a mark per call, a span per motion
    (from the step it began to the step it ended), each linking to its row in the trace table."""
    lanes = [f for f in ("capture", "perception", "sense", "motion", "log") if any(
        families.get(e.get("call"), "other") == f for e in entries)] or ["motion"]
    if any(families.get(e.get("call"), "other") == "other" for e in entries):
        lanes.append("other")
    left, right, top, lane_h = 84, 12, 8, 22
    height = top + lane_h * len(lanes) + 30
    steps = max(total_steps, max((e.get("step") or 0 for e in entries), default=0), 1)
    plot_w = width - left - right

    def px(step):
        return left + plot_w * step / steps

    parts = [f'<svg class="chart timeline" viewBox="0 0 {width} {height}" width="{width}" height="{height}" '
             f'role="img" aria-label="call trace timeline">']
    for i, lane in enumerate(lanes):
        y = top + i * lane_h
        parts.append(f'<rect x="{left}" y="{y}" width="{plot_w}" height="{lane_h - 4}" class="lane"/>')
        parts.append(f'<text x="{left - 8}" y="{y + 13}" class="tick" text-anchor="end">{lane}</text>')
    previous_step = 0
    for entry in entries:
        family = families.get(entry.get("call"), "other")
        lane = lanes.index(family) if family in lanes else len(lanes) - 1
        y = top + lane * lane_h
        step = entry.get("step") or 0
        fill = "#c7413b" if entry.get("error") or entry.get("ended") else FAMILY_COLOURS.get(family, "#999")
        label = f"#{entry.get('i')} {entry.get('call')} at step {step} (t={entry.get('t_sim')} s)"
        if entry.get("error"):
            label += f": {entry['error']}"
        elif entry.get("ended"):
            label += f": episode ended ({entry['ended']})"
        if family == "motion" and step > previous_step:
            x0, x1 = px(previous_step), px(step)
            shape = (f'<rect x="{_f(x0)}" y="{y + 2}" width="{_f(max(x1 - x0, 2))}" height="{lane_h - 8}" '
                     f'rx="2" fill="{fill}" opacity="0.85"><title>{esc(label)}</title></rect>')
        else:
            shape = (f'<rect x="{_f(px(step) - 1.5)}" y="{y + 1}" width="3" height="{lane_h - 6}" fill="{fill}">'
                     f'<title>{esc(label)}</title></rect>')
        parts.append(f'<a href="#call-{esc(entry.get("i"))}">{shape}</a>')
        previous_step = max(previous_step, step)
    axis_y = top + lane_h * len(lanes) + 2
    for t in nice_ticks(0, steps, 8):
        x = px(t)
        parts.append(f'<line x1="{_f(x)}" x2="{_f(x)}" y1="{axis_y}" y2="{axis_y + 4}" class="axis"/>')
        parts.append(f'<text x="{_f(x)}" y="{axis_y + 16}" class="tick" text-anchor="middle">{t:g}</text>')
    parts.append(f'<text x="{left - 8}" y="{axis_y + 16}" class="tick" text-anchor="end">step</text>')
    parts.append("</svg>")
    return Safe("".join(parts))
