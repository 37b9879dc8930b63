"""The static check a program passes before it is stored: a protocol gate, not a security boundary.

The operating-system jail is what contains a program; this check catches mistakes early and enforces
the rules of the contract (a top-level `run(api)`, a size limit), each with a line and column.
"""

from __future__ import annotations

import ast
from dataclasses import asdict, dataclass, field

MAX_SOURCE_BYTES = 64 * 1024
ENTRY_POINT = "run"


@dataclass(frozen=True)
class Violation:
    code: str
    message: str
    line: int | None = None
    column: int | None = None

    def __str__(self) -> str:
        where = f"line {self.line}, column {self.column}: " if self.line is not None else ""
        return f"{where}{self.message}"


@dataclass
class Verdict:
    violations: list[Violation] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.violations

    def as_dict(self) -> dict:
        return {"ok": self.ok, "violations": [asdict(v) for v in self.violations]}


def check(source: str) -> Verdict:
    size = len(source.encode("utf-8", errors="surrogatepass"))
    if size > MAX_SOURCE_BYTES:
        return Verdict([Violation("size", f"program is {size} bytes; the limit is {MAX_SOURCE_BYTES}")])
    if "\x00" in source:
        return Verdict([Violation("syntax", "program contains a NUL byte")])
    try:
        tree = ast.parse(source, filename="policy.py")
    except SyntaxError as exc:
        return Verdict([Violation("syntax", f"syntax error: {exc.msg}", exc.lineno, exc.offset)])
    return Verdict(_entry_point_violations(tree))


def _entry_point_violations(tree: ast.Module) -> list[Violation]:
    runs = [n for n in tree.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.name == ENTRY_POINT]
    if not runs:
        return [Violation("entry-point", "no top-level function `run(api)`")]
    run = runs[-1]
    if isinstance(run, ast.AsyncFunctionDef):
        return [Violation("entry-point", "`run` must be a plain function, not async", run.lineno, run.col_offset + 1)]
    positional = run.args.posonlyargs + run.args.args
    required = len(positional) - len(run.args.defaults)
    if not positional and not run.args.vararg:
        return [Violation("entry-point", "`run` must take one argument, `api`", run.lineno, run.col_offset + 1)]
    if required > 1 or any(d is None for d in run.args.kw_defaults):
        return [Violation("entry-point", "`run` must be callable as run(api)", run.lineno, run.col_offset + 1)]
    return []
