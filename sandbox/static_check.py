"""The static check a program passes at submission, and again in the worker before it runs.

It is a protocol gate, not a security boundary (the operating-system jail is). Built on
RestrictedPython's transformer with a policy of our own: it refuses dunder access, dynamic code,
imports outside the allowlist and any read of a termination or success flag or of the simulator; it
allows what LLM-written code commonly does and the jail makes safe (augmented assignment on items and
attributes, annotations, `super().__init__()`, f-strings, `str.format`, `match`, names with one leading
underscore). Every violation comes back with its line and column.
"""

from __future__ import annotations

import ast
import threading
from dataclasses import asdict, dataclass, field

from RestrictedPython.transformer import RestrictingNodeTransformer

from sandbox.policy import ALLOWED_IMPORTS

MAX_SOURCE_BYTES = 64 * 1024
ENTRY_POINT = "run"
PROVENANCE = "PROVENANCE"

DYNAMIC_CODE = frozenset({"exec", "eval", "compile", "__import__", "globals", "locals", "vars", "breakpoint",
                          "open", "input"})
ATTRIBUTE_BUILTINS = frozenset({"getattr", "setattr", "delattr", "hasattr"})
# The paper's rule: a program carries its own verification, so it may not read the episode's flags.
FLAG_ATTRIBUTES = frozenset({"done", "dones", "success", "successes", "succeeded", "is_success", "check_success",
                             "_check_success", "terminated", "truncated", "terminal", "evaluate_state", "reward"})
SIMULATOR_NAMES = frozenset({"env", "sim", "physics", "unwrapped", "mujoco", "robosuite", "metaworld", "libero",
                             "mj_model", "mj_data", "_env", "_sim"})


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
    provenance: dict | None = None

    @property
    def ok(self) -> bool:
        return not self.violations

    def as_dict(self) -> dict:
        return {"ok": self.ok, "violations": [asdict(v) for v in self.violations], "provenance": self.provenance}


# Dunders that describe rather than reach: `type(e).__name__`, `if __name__ == "__main__"`.
DESCRIPTIVE_DUNDERS = frozenset({"__name__", "__qualname__", "__doc__", "__module__"})


def _dunder(name: str) -> bool:
    return name.startswith("__") and len(name) > 2 and name not in DESCRIPTIVE_DUNDERS


class EncorePolicy(RestrictingNodeTransformer):
    """Checks only: the program runs unchanged, inside the jail."""

    def __init__(self, allowed_imports: frozenset[str] = ALLOWED_IMPORTS):
        super().__init__(errors=[], warnings=[], used_names={})
        self.allowed_imports = allowed_imports
        self.violations: list[Violation] = []

    def error(self, node: ast.AST, info: str) -> None:
        self.refuse(node, "restricted", info)

    def refuse(self, node: ast.AST, code: str, message: str) -> None:
        line = getattr(node, "lineno", None)
        column = getattr(node, "col_offset", None)
        self.violations.append(Violation(code, message, line, None if column is None else column + 1))

    def check(self, node: ast.AST) -> ast.AST:
        return self.node_contents_visit(node)

    # names and attributes
    def check_name(self, node, name, allow_magic_methods=False) -> None:
        if name is None:
            return
        if _dunder(name) and not (allow_magic_methods and isinstance(node, ast.FunctionDef)):
            self.refuse(node, "dunder", f'"{name}" is not allowed: names with double underscores reach the runtime')
        elif name in SIMULATOR_NAMES:
            self.refuse(node, "simulator", f'"{name}" points at the simulator; programs see the world only through api')

    def visit_Name(self, node: ast.Name):
        self.check_name(node, node.id)
        if isinstance(node.ctx, ast.Load) and node.id in DYNAMIC_CODE:
            self.refuse(node, "dynamic-code", f'"{node.id}" is not allowed')
        return node

    def visit_Attribute(self, node: ast.Attribute):
        self._check_attribute(node, node.attr, node.value)
        return self.check(node)

    def _check_attribute(self, node: ast.AST, attr: str, owner: ast.AST | None) -> None:
        if _dunder(attr) and not _is_super_call(owner):
            self.refuse(node, "dunder", f'attribute "{attr}" is not allowed: it reaches the runtime')
        elif attr in FLAG_ATTRIBUTES:
            self.refuse(node, "success-flag",
                        f'reading "{attr}" is not allowed: a program must verify its own outcome')
        elif attr in SIMULATOR_NAMES:
            self.refuse(node, "simulator", f'attribute "{attr}" points at the simulator')

    def visit_Call(self, node: ast.Call):
        if isinstance(node.func, ast.Name) and node.func.id in ATTRIBUTE_BUILTINS:
            name = node.args[1] if len(node.args) > 1 else None
            if not (isinstance(name, ast.Constant) and isinstance(name.value, str)):
                self.refuse(node, "dynamic-attribute", f"{node.func.id}() needs a literal attribute name")
            else:
                self._check_attribute(node, name.value, None)
        return self.check(node)

    # imports
    def visit_Import(self, node: ast.Import):
        for alias in node.names:
            self._check_module(node, alias.name)
        return node

    def visit_ImportFrom(self, node: ast.ImportFrom):
        if node.level:
            self.refuse(node, "import", "relative imports are not allowed")
        else:
            self._check_module(node, node.module or "")
        for alias in node.names:
            if alias.name == "*":
                self.refuse(node, "import", "`import *` is not allowed")
            elif _dunder(alias.name):
                self.refuse(node, "dunder", f'importing "{alias.name}" is not allowed')
        return node

    def _check_module(self, node: ast.AST, module: str) -> None:
        if module not in self.allowed_imports:
            allowed = ", ".join(sorted(m for m in self.allowed_imports if "." not in m))
            self.refuse(node, "import", f'import of "{module}" is not allowed (allowed: {allowed} and some submodules)')

    # definitions
    def visit_FunctionDef(self, node: ast.FunctionDef):
        self.check_name(node, node.name, allow_magic_methods=True)
        for arg in node.args.posonlyargs + node.args.args + node.args.kwonlyargs:
            self.check_name(arg, arg.arg)
        return self.check(node)

    def visit_ClassDef(self, node: ast.ClassDef):
        self.check_name(node, node.name)
        if any(k.arg == "metaclass" for k in node.keywords):
            self.refuse(node, "restricted", "metaclasses are not allowed")
        return self.check(node)

    # what the stock policy refuses and the jail makes safe
    def visit_AugAssign(self, node):
        return self.check(node)

    def visit_AnnAssign(self, node):
        return self.check(node)

    def visit_Match(self, node):
        return self.check(node)

    visit_match_case = visit_MatchValue = visit_MatchSingleton = visit_MatchSequence = visit_Match
    visit_MatchMapping = visit_MatchClass = visit_MatchStar = visit_MatchAs = visit_MatchOr = visit_Match

    def visit_Assign(self, node):
        return self.check(node)

    def visit_For(self, node):
        return self.check(node)

    def visit_With(self, node):
        return self.check(node)

    def visit_Subscript(self, node):
        return self.check(node)

    def visit_Lambda(self, node):
        return self.check(node)

    def visit_Module(self, node):
        return self.check(node)


def _is_super_call(owner: ast.AST | None) -> bool:
    return isinstance(owner, ast.Call) and isinstance(owner.func, ast.Name) and owner.func.id == "super"


def check(source: str) -> Verdict:
    size = len(source.encode("utf-8", errors="surrogatepass"))
    if size > MAX_SOURCE_BYTES:
        return Verdict([Violation("size", f"program is {size} bytes; the limit is {MAX_SOURCE_BYTES}")])
    if "\x00" in source:
        return Verdict([Violation("syntax", "program contains a NUL byte")])
    try:
        tree = parse(source)
        provenance, provenance_violations = _provenance(tree)
        violations = _entry_point_violations(tree) + provenance_violations
        policy = EncorePolicy()
        policy.visit(parse(source))  # a tree of its own: RestrictedPython's visitor rewrites nodes
    except SyntaxError as exc:
        return Verdict([Violation("syntax", f"syntax error: {exc.msg}", exc.lineno, exc.offset)])
    except (RecursionError, MemoryError):  # CPython's parser reports deep nesting as either
        return Verdict([Violation("nesting", "the program is nested too deeply to check (a long chain of operators "
                                             "or brackets): split the expression into statements")])
    violations += policy.violations
    violations.sort(key=lambda v: (v.line or 0, v.column or 0))
    return Verdict(violations, provenance)


# CPython 3.11 (this project's Python) keeps the AST constructor's recursion depth in interpreter-wide
# state (ast_state.recursion_depth; cf. CPython gh-106905): when a collection during one thread's ast.parse runs Python code (a finalizer, a gc
# callback) and another thread parses meanwhile, the first raises "SystemError: AST constructor
# recursion depth mismatch". Every parse in this process goes through this lock.
_PARSE_LOCK = threading.Lock()


def parse(source: str) -> ast.Module:
    with _PARSE_LOCK:
        return ast.parse(source, filename="policy.py")


def _provenance(tree: ast.Module) -> tuple[dict | None, list[Violation]]:
    """The optional top-level literal PROVENANCE dict: parsed, stored, never executed."""
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == PROVENANCE for t in node.targets):
            try:
                value = ast.literal_eval(node.value)
            except ValueError:
                value = None
            if not isinstance(value, dict):
                return None, [Violation("provenance", "PROVENANCE must be a literal dict", node.lineno,
                                        node.col_offset + 1)]
            return {str(k): v for k, v in value.items()}, []
    return None, []


def _entry_point_violations(tree: ast.Module) -> list[Violation]:
    runs = [n for n in tree.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.name == ENTRY_POINT]
    if not runs:
        return [Violation("entry-point", "no top-level function `run(api)`")]
    run = runs[-1]
    where = {"line": run.lineno, "column": run.col_offset + 1}
    if isinstance(run, ast.AsyncFunctionDef):
        return [Violation("entry-point", "`run` must be a plain function, not async", **where)]
    positional = run.args.posonlyargs + run.args.args
    required = len(positional) - len(run.args.defaults)
    if not positional and not run.args.vararg:
        return [Violation("entry-point", "`run` must take one argument, `api`", **where)]
    if required > 1 or any(d is None for d in run.args.kw_defaults):
        return [Violation("entry-point", "`run` must be callable as run(api)", **where)]
    return []
