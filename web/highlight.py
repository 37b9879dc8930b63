"""Python source as HTML with syntax highlighting (from the standard tokenizer), and line diffs."""

from __future__ import annotations

import builtins
import difflib
import io
import keyword
import token
import tokenize

from web.html import Safe, esc

BUILTINS = frozenset(dir(builtins))
CONSTANTS = frozenset({"True", "False", "None"})


def _classes(source: str) -> list[tuple[int, int, int, int, str]]:
    """(start row, start col, end row, end col, css class) of every token worth a colour."""
    spans = []
    previous = None
    try:
        tokens = list(tokenize.generate_tokens(io.StringIO(source).readline))
    except (tokenize.TokenError, SyntaxError, IndentationError):
        return []
    for tok in tokens:
        kind = None
        if tok.type == token.COMMENT:
            kind = "c"
        elif tok.type == token.STRING or tok.type in _FSTRING_TYPES:
            kind = "s"
        elif tok.type == token.NUMBER:
            kind = "n"
        elif tok.type == token.NAME:
            if tok.string in CONSTANTS:
                kind = "k2"
            elif keyword.iskeyword(tok.string):
                kind = "k"
            elif previous is not None and previous.type == token.NAME and previous.string in ("def", "class"):
                kind = "f"
            elif tok.string in BUILTINS:
                kind = "b"
            elif tok.string.isupper() and len(tok.string) > 1:
                kind = "u"
        elif tok.type == token.OP:
            kind = "o"
        if kind:
            spans.append((tok.start[0], tok.start[1], tok.end[0], tok.end[1], kind))
        if tok.type not in (token.NL, token.NEWLINE, token.INDENT, token.DEDENT, token.COMMENT):
            previous = tok
    return spans


_FSTRING_TYPES = {getattr(token, name) for name in ("FSTRING_START", "FSTRING_MIDDLE", "FSTRING_END")
                  if hasattr(token, name)}


def highlight_lines(source: str) -> list[Safe]:
    """One HTML string per source line, with spans that never cross a line."""
    lines = source.splitlines()
    marks: dict[int, list[tuple[int, int, str]]] = {}
    for r0, c0, r1, c1, kind in _classes(source):
        for row in range(r0, r1 + 1):
            if row - 1 >= len(lines):
                break
            start = c0 if row == r0 else 0
            end = c1 if row == r1 else len(lines[row - 1])
            if end > start:
                marks.setdefault(row, []).append((start, end, kind))
    out = []
    for number, text in enumerate(lines, start=1):
        pieces, position = [], 0
        for start, end, kind in sorted(marks.get(number, [])):
            if start < position:
                continue
            pieces.append(esc(text[position:start]))
            pieces.append(f'<span class="{kind}">{esc(text[start:end])}</span>')
            position = end
        pieces.append(esc(text[position:]))
        out.append(Safe("".join(pieces)))
    return out


def code_block(source: str, anchor_prefix: str = "L") -> Safe:
    rows = "".join(
        f'<span class="line" id="{anchor_prefix}{n}"><a class="ln" href="#{anchor_prefix}{n}">{n}</a>{line}\n</span>'
        for n, line in enumerate(highlight_lines(source), start=1)
    )
    return Safe(f'<pre class="code">{rows}</pre>')


def diff_block(old: str, new: str, old_name: str, new_name: str, context: int = 3) -> Safe:
    """A unified diff, coloured, with the new side's lines highlighted."""
    lines = list(difflib.unified_diff(old.splitlines(), new.splitlines(), old_name, new_name, lineterm="", n=context))
    if not lines:
        return Safe('<p class="muted">no change in the source</p>')
    added = sum(1 for line in lines[2:] if line.startswith("+"))
    removed = sum(1 for line in lines[2:] if line.startswith("-"))
    rows = []
    for line in lines:
        if line.startswith(("+++", "---")):
            cls = "dh"
        elif line.startswith("@@"):
            cls = "dhunk"
        elif line.startswith("+"):
            cls = "dadd"
        elif line.startswith("-"):
            cls = "ddel"
        else:
            cls = "dctx"
        rows.append(f'<span class="{cls}">{esc(line)}\n</span>')
    summary = f'<p class="note"><span class="plus">+{added}</span> <span class="minus">-{removed}</span> lines</p>'
    return Safe(summary + f'<pre class="code diff">{"".join(rows)}</pre>')
