"""Human-readable tables and a progress bar; --json prints the API's objects instead."""

from __future__ import annotations

import json
import sys


def emit_json(obj) -> None:
    print(json.dumps(obj, indent=2, default=str))


def table(rows: list[dict], columns: list[str]) -> None:
    cells = [[_fmt(row.get(c)) for c in columns] for row in rows]
    widths = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(columns)]
    print("  ".join(c.upper().ljust(w) for c, w in zip(columns, widths)))
    for r in cells:
        print("  ".join(v.ljust(w) for v, w in zip(r, widths)))


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3f}"
    if isinstance(value, (list, tuple)):
        return ",".join(map(str, value))
    return str(value)


class ProgressBar:
    def __init__(self, total: int, width: int = 30, stream=sys.stderr, unit: str = "episodes"):
        self.total, self.width, self.stream, self.unit = max(total, 1), width, stream, unit
        self._last = None

    def update(self, done: int, note: str = "") -> None:
        line = f"[{'#' * (self.width * done // self.total):<{self.width}}] {done}/{self.total} {self.unit} {note}"
        if line == self._last:
            return
        self._last = line
        if self.stream.isatty():
            self.stream.write("\r" + line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.stream.isatty():
            self.stream.write("\n")
