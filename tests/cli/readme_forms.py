"""The command forms of README.md, read from its command tables and ```bash blocks and expanded
into runnable command lines (issue 21, item 3; used by test_readme_commands.py).

Notation of a form, as the README writes it: `[...]` an optional part, `a|b` alternatives of
one word, ` | ` (spaced) alternatives inside brackets (`[--db URL | --mock]`), `X|sub ...`
before a subcommand name whole alternative clauses (`patient list [--archived]|archive CODE|...`),
`]...` a repeatable part, and UPPER-case words placeholders. A form expands to a few command
lines, not to every combination: the shortest one (optional parts left out), then lines with
every optional part given, where the n-th line takes the n-th choice of every alternative, so
each alternative runs at least once.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from itertools import count

COMMAND_TABLE_HEADER = re.compile(r"^\|\s*command\s*\|", re.IGNORECASE)
SPAN = re.compile(r"`([^`]+)`")
CELL_BAR = re.compile(r"(?<!\\)\|")
TOKEN = re.compile(r"\s*(\.\.\.|\[|\]|\||[^\s\[\]|]+)")


@dataclass(frozen=True)
class Form:
    """One command form as the README writes it, and where."""

    text: str
    where: str  # e.g. "Commands table, row 5" or "```bash block"
    reference: bool = False  # named in a row's explanation: must be a form of the table


def command_tables(readme: str) -> list[Form]:
    """Every form of every `| command | what |` table: the spans of a row's first cell, and
    the spans of its explanation that are forms too (a `fesapp ...` command is a reference to
    another row; `bench realtime [...]`, `estop [...]` in the bench row extend the row's form)."""
    forms: list[Form] = []
    lines = readme.splitlines()
    for start, line in enumerate(lines):
        if not COMMAND_TABLE_HEADER.match(line):
            continue
        for n, row in enumerate(lines[start + 2 :], 1):
            if not row.startswith("|"):
                break
            cells = [c.strip() for c in CELL_BAR.split(row.strip().strip("|"))]
            where = f"README line {start + 2 + n}"
            own = [unescape(s) for s in SPAN.findall(cells[0])]
            if not own:
                raise ValueError(f"{where}: no `command` in the first cell: {row[:80]}")
            forms += [Form(s, where) for s in own]
            heads = row_heads(own)
            for span in (unescape(s) for s in SPAN.findall(" | ".join(cells[1:]))):
                first = span.split()[0]
                if first == "fesapp":
                    forms.append(Form(span, where, reference=True))
                elif first in heads:  # `bench realtime ...` or `estop ...` in the bench row
                    forms.append(Form(f"{heads[first]} {span}", where))
    return forms


def row_heads(own: list[str]) -> dict[str, str]:
    """Words an explanation's span may start with to extend a row's form, with the prefix that
    makes it a whole command: the subcommand (`bench` -> `fesapp`) and its alternatives
    (`estop` -> `fesapp bench`)."""
    heads: dict[str, str] = {}
    for text in own:
        words = text.split()
        if len(words) >= 2 and words[0] == "fesapp" and not words[1].startswith("-"):
            heads[words[1]] = "fesapp"
            if len(words) >= 3 and "|" in words[2] and "[" not in words[2]:
                for alt in words[2].split("|"):
                    heads[alt] = f"fesapp {words[1]}"
    return heads


def bash_blocks(readme: str) -> list[str]:
    """The command lines of every ```bash (or ```sh, ```shell) block."""
    out, inside = [], False
    for line in readme.splitlines():
        fence = line.strip()
        if fence.startswith("```"):
            inside = not inside and fence[3:].strip() in ("bash", "sh", "shell")
            continue
        if inside and fence and not fence.startswith("#"):
            out.append(fence)
    return out


def unescape(text: str) -> str:
    return text.replace("\\|", "|")


# --- the notation ------------------------------------------------------------------------
@dataclass
class Choice:
    """A point where an expansion chooses: alternatives (each a token list), or an optional
    part (the first alternative is the empty list)."""

    options: list[list]
    optional: bool = False
    ident: int = field(default_factory=count().__next__)


def tokens(text: str) -> list[tuple[str, bool]]:
    """(token, spaced) pairs; `spaced` tells a ` | ` from a tight `a|b`."""
    out = []
    pos = 0
    for m in TOKEN.finditer(text):
        tok = m.group(1)
        spaced = tok == "|" and m.start(1) > m.start() and text[m.end(1) : m.end(1) + 1] == " "
        out.append((tok, spaced))
        pos = m.end()
    if text[pos:].strip():
        raise ValueError(f"cannot read {text[pos:]!r} in {text!r}")
    return out


def parse(text: str, subcommands: frozenset[str] = frozenset()) -> list:
    """A form as a tree: a list of words, Choice nodes and ("repeat", node) pairs.
    `subcommands`: the names that start an alternative clause after a tight `|`."""
    toks = tokens(text)
    clauses = _split_clauses(toks, subcommands)
    if len(clauses) == 1:
        return _sequence(clauses[0], text)
    # `fesapp patient list [--archived]|archive CODE|...`: the words before the first
    # clause's subcommand belong to every clause.
    head_len = next(i for i, (t, _) in enumerate(clauses[0]) if t in subcommands)
    head = clauses[0][:head_len]
    alts = [_sequence(clauses[0][head_len:], text)]
    alts += [_sequence(c, text) for c in clauses[1:]]
    return [*_sequence(head, text), Choice(alts)]


def _split_clauses(toks, subcommands) -> list[list[tuple[str, bool]]]:
    clauses, current, depth = [], [], 0
    for i, (tok, spaced) in enumerate(toks):
        depth += tok == "["
        depth -= tok == "]"
        if tok == "|" and not spaced and depth == 0 and 0 < i < len(toks) - 1:
            left, right = toks[i - 1][0], toks[i + 1][0]
            if right in subcommands and left not in subcommands:
                clauses.append(current)
                current = []
                continue
        current.append((tok, spaced))
    clauses.append(current)
    return clauses


def _sequence(toks, text) -> list:
    """Items of a token list: words, bracketed optional parts, tight `a|b` alternatives."""
    items: list = []
    i = 0
    while i < len(toks):
        tok, _ = toks[i]
        if tok == "[":
            depth, j = 1, i + 1
            while depth:
                if j >= len(toks):
                    raise ValueError(f"unclosed [ in {text!r}")
                depth += toks[j][0] == "["
                depth -= toks[j][0] == "]"
                j += 1
            inner = toks[i + 1 : j - 1]
            alts, part = [], []
            for t in inner:  # spaced bars at this level: alternatives of the whole part
                if t[0] == "|" and t[1] and not _nested(part):
                    alts.append(part)
                    part = []
                else:
                    part.append(t)
            alts.append(part)
            node = Choice([[]] + [_sequence(a, text) for a in alts], optional=True)
            items.append(node)
            i = j
        elif tok == "]":
            raise ValueError(f"unopened ] in {text!r}")
        elif tok == "...":
            if items and isinstance(items[-1], Choice) and items[-1].optional:
                items[-1] = ("repeat", items[-1])  # `[--fault SPEC]...`: given once here
            else:
                items.append("...")  # `--fault ...` or `[...]`: a placeholder
            i += 1
        elif tok == "|":
            if not items:
                raise ValueError(f"a | with nothing before it in {text!r}")
            prev = items.pop()
            nxt, i = _atom(toks, i + 1, text)
            if isinstance(prev, Choice) and not prev.optional:
                prev.options.append(nxt)
                items.append(prev)
            else:
                items.append(Choice([[prev] if not isinstance(prev, list) else prev, nxt]))
        else:
            items.append(tok)
            i += 1
    return items


def _nested(part) -> bool:
    return sum(t[0] == "[" for t in part) != sum(t[0] == "]" for t in part)


def _atom(toks, i, text) -> tuple[list, int]:
    if i >= len(toks):
        raise ValueError(f"a | with nothing after it in {text!r}")
    if toks[i][0] == "[":
        depth, j = 1, i + 1
        while depth:
            depth += toks[j][0] == "["
            depth -= toks[j][0] == "]"
            j += 1
        return _sequence(toks[i:j], text), j
    return [toks[i][0]], i + 1


def choices(tree) -> list[Choice]:
    out = []
    for item in tree:
        node = item[1] if isinstance(item, tuple) else item
        if isinstance(node, Choice):
            out.append(node)
            for option in node.options:
                out += choices(option)
    return out


def expand(tree, always: frozenset[str] = frozenset()) -> list[list[str]]:
    """The command lines of a form: for n = 0, 1, ... the line whose alternatives all take
    their n-th option (the last when they have fewer), once with the optional parts left out
    and once with all of them given; so every option of every choice appears at least once,
    and every alternative runs in its shortest form. An optional part that starts with a word
    of `always` is given in the short lines too."""
    points = choices(tree)
    widest = max((len(c.options) - c.optional for c in points), default=1)
    lines: list[list[str]] = []
    for given in (False, True):
        for n in range(max(widest, 1)):
            line = _render(tree, n, given, always)
            if line not in lines:
                lines.append(line)
    return lines


def _render(tree, n: int, given: bool, always: frozenset[str]) -> list[str]:
    out: list[str] = []
    for item in tree:
        node = item[1] if isinstance(item, tuple) else item
        if isinstance(node, Choice):
            if node.optional:
                first = node.options[1][0] if node.options[1] else None
                if not given and first not in always:
                    continue
                options = node.options[1:]
            else:
                options = node.options
            pick = options[min(n, len(options) - 1)]
            out += _render(pick, n, given, always)
        else:
            out.append(node)
    return out
