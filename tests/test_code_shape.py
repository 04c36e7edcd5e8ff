"""Code shape (issue 18): no function longer than 60 lines or taking more than 8 positional
arguments, unless a comment at its head says why it must.

The head is the line above the ``def`` (above its decorators) or a comment line of the header,
before the first statement of the body: ``# long: WHY`` exempts the length, ``# args: WHY`` the
positional arguments (WHY must be said). Length counts every line from ``def`` to the last line
of the body, docstring included (as issue 18 counts them); positional arguments are ``def``'s
positional parameters, a method's ``self``/``cls`` not counted.

The whole package (furprt/, groundtruth/, reports/) is checked; :data:`EXPECTED` (empty) would
list known offenders still to be fixed: a new offender fails, and so does an entry of it that is no
longer one.
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("furprt", "groundtruth", "reports")
MAX_LINES = 60
MAX_POSITIONAL = 8
_TAG = {"lines": re.compile(r"^\s*#\s*long:\s*\S"), "args": re.compile(r"^\s*#\s*args:\s*\S")}

#: Known offenders still to be fixed ("path::qualname": the rules broken); empty once every area is
#: fixed: a new offender fails, and so does an entry here that is no longer one.
EXPECTED: dict = {}


def _length(fn) -> int:
    """Lines from ``def`` to the end of the body (docstring included)."""
    return fn.end_lineno - fn.lineno + 1


def offences(source: str, path: str = "<src>") -> dict:
    """``{"path::qualname": ("lines" and/or "args")}`` of the functions of ``source`` that break a rule
    without a head comment saying why."""
    lines = source.splitlines()
    tree = ast.parse(source)
    out = {}

    def head_says(fn, kind) -> bool:
        first = min([fn.lineno] + [d.lineno for d in fn.decorator_list])
        above = lines[first - 2] if first >= 2 else ""
        header = lines[fn.lineno - 1:fn.body[0].lineno - 1]       # the def's lines and comments before the body
        return any(_TAG[kind].match(x) for x in [above] + header)

    def visit(node, prefix, in_class):
        for ch in ast.iter_child_nodes(node):
            if isinstance(ch, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = prefix + ch.name
                pos = [a.arg for a in ch.args.posonlyargs + ch.args.args]
                if in_class and pos and pos[0] in ("self", "cls"):
                    pos = pos[1:]
                broken = []
                if _length(ch) > MAX_LINES and not head_says(ch, "lines"):
                    broken.append("lines")
                if len(pos) > MAX_POSITIONAL and not head_says(ch, "args"):
                    broken.append("args")
                if broken:
                    out[f"{path}::{name}"] = tuple(broken)
                visit(ch, name + ".", False)
            elif isinstance(ch, ast.ClassDef):
                visit(ch, prefix + ch.name + ".", True)
            else:
                visit(ch, prefix, in_class)
    visit(tree, "", False)
    return out


def _tree_offences() -> dict:
    out = {}
    for folder in FOLDERS:
        for p in sorted((ROOT / folder).rglob("*.py")):
            rel = p.relative_to(ROOT).as_posix()
            out.update(offences(p.read_text(), rel))
    return out


def _body(n: int) -> str:
    return "".join(f"    x{i} = {i}\n" for i in range(n))


@pytest.mark.parametrize("src, want", [
    # the smallest changes the rule sees: 60 lines pass, 61 fail; 8 positional arguments pass, 9 fail
    ("def f():\n" + _body(59), {}),
    ("def f():\n" + _body(60), {"<src>::f": ("lines",)}),
    ('def f():\n    """A docstring\n    of two lines."""\n' + _body(58), {"<src>::f": ("lines",)}),  # it counts
    ("def f(a, b, c, d, e, f, g, h):\n    pass\n", {}),
    ("def f(a, b, c, d, e, f, g, h, i):\n    pass\n", {"<src>::f": ("args",)}),
    ("def f(a, b, c, d, e, f, g, h, *, i, j):\n    pass\n", {}),                  # keyword-only: not positional
    ("def f(a, b, c, d, e, f, g, h, /, i):\n    pass\n", {"<src>::f": ("args",)}),  # positional-only count
    ("class C:\n    def m(self, a, b, c, d, e, f, g, h):\n        pass\n", {}),    # self is not counted
    ("class C:\n    def m(self, a, b, c, d, e, f, g, h, i):\n        pass\n", {"<src>::C.m": ("args",)}),
    # a head comment that says why exempts; one without a reason, or of the other rule, does not
    ("# long: a Dr.Jit loop body\ndef f():\n" + _body(60), {}),
    ("def f():\n    # long: a Dr.Jit loop body\n" + _body(60), {}),
    ("# long:\ndef f():\n" + _body(60), {"<src>::f": ("lines",)}),
    ("# args: the kernel's lane state\ndef f():\n" + _body(60), {"<src>::f": ("lines",)}),
    ("# long: one table\n@staticmethod\ndef f():\n" + _body(60), {}),
    ("def f():\n    x = 1\n    # long: too late, not at the head\n" + _body(60), {"<src>::f": ("lines",)}),
    ("def outer():\n    def inner(a, b, c, d, e, f, g, h, i):\n        pass\n", {"<src>::outer.inner": ("args",)}),
])
def test_the_rule_sees_the_smallest_offence_and_the_exemption(src, want):
    assert offences(src) == want


def test_no_function_breaks_the_rules_but_the_expected_ones():
    found = _tree_offences()
    new = {k: v for k, v in found.items() if EXPECTED.get(k) != v}
    assert not new, ("functions longer than 60 lines or with more than 8 positional arguments, without a head "
                     "comment ('# long: WHY' / '# args: WHY'): " + "; ".join(f"{k} {v}" for k, v in sorted(new.items())))
    stale = sorted(set(EXPECTED) - set(found))
    assert not stale, f"no longer offenders (remove them from EXPECTED): {stale}"
