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


# ---------------------------------------------------------------------------- docstrings (issue 18 item 6)
#: Public functions whose docstring still lacks a section ("path::qualname": the sections); kept EMPTY:
#: a new offender fails, and so does an entry here that is no longer one.
DOC_EXPECTED: dict = {}
_SECTION = {name: re.compile(rf"^\s*{name}\n\s*-{{{len(name)}}}\s*$", re.M)
            for name in ("Parameters", "Attributes", "Returns", "Yields")}


def _returns_value(fn) -> bool:
    """Whether ``fn`` itself (not a function nested in it) returns a value other than None, or yields."""
    todo = list(fn.body)
    while todo:
        n = todo.pop()
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
            continue
        if isinstance(n, (ast.Yield, ast.YieldFrom)):
            return True
        if isinstance(n, ast.Return) and n.value is not None and not (isinstance(n.value, ast.Constant)
                                                                         and n.value.value is None):
            return True
        todo.extend(ast.iter_child_nodes(n))
    return False


def doc_offences(source: str, path: str = "<src>") -> dict:
    """``{"path::qualname": missing sections}`` of the public functions, public classes and their public
    methods of ``source``: a docstring; ``Parameters`` where it takes arguments (``self``/``cls`` aside;
    a class: its annotated fields or ``__init__``'s arguments, ``Attributes`` also serves); ``Returns``
    (or ``Yields``) where it returns a value. A property needs only its docstring."""
    out = {}

    def check_class(node):
        doc = ast.get_docstring(node)
        init = next((m for m in node.body if isinstance(m, ast.FunctionDef) and m.name == "__init__"), None)
        takes = any(isinstance(m, ast.AnnAssign) for m in node.body) or (
            init is not None and len(init.args.args) + len(init.args.kwonlyargs) > 1)
        if not doc:
            out[f"{path}::{node.name}"] = ("docstring",)
        elif takes and not (_SECTION["Parameters"].search(doc) or _SECTION["Attributes"].search(doc)):
            out[f"{path}::{node.name}"] = ("Parameters",)

    def check(fn, qual):
        doc = ast.get_docstring(fn)
        decos = {d.id if isinstance(d, ast.Name) else getattr(d, "attr", "") for d in fn.decorator_list}
        a = fn.args
        args = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs] + [x.arg for x in (a.vararg, a.kwarg) if x]
        args = [x for x in args if x not in ("self", "cls")]
        plain = not decos & {"property", "setter", "cached_property"}
        missing = [] if doc else ["docstring"]
        if doc and plain and args and not _SECTION["Parameters"].search(doc):
            missing.append("Parameters")
        gives = _SECTION["Returns"].search(doc or "") or _SECTION["Yields"].search(doc or "")
        if doc and plain and _returns_value(fn) and not gives:
            missing.append("Returns")
        if missing:
            out[f"{path}::{qual}"] = tuple(missing)

    for node in ast.parse(source).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not node.name.startswith("_"):
            check(node, node.name)
        elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            check_class(node)
            for m in node.body:
                if isinstance(m, (ast.FunctionDef, ast.AsyncFunctionDef)) and not m.name.startswith("_"):
                    check(m, f"{node.name}.{m.name}")
    return out


_SECTIONS = '\n\n    Parameters\n    ----------\n    a : int\n\n    Returns\n    -------\n    int\n    """\n'


@pytest.mark.parametrize("src, want", [
    ('def f(a):\n    """F.' + _SECTIONS + "    return a\n", {}),
    ("def f(a):\n    return a\n", {"<src>::f": ("docstring",)}),                               # no docstring
    ('def f(a):\n    """F: a one-liner."""\n    return a\n', {"<src>::f": ("Parameters", "Returns")}),
    ('def f():\n    """F: no argument, no value."""\n', {}),
    ('def f(a):\n    """F.\n\n    Returns\n    -------\n    int\n    """\n    return a\n', {"<src>::f": ("Parameters",)}),
    ('def f():\n    """F."""\n    yield 1\n', {"<src>::f": ("Returns",)}),                  # a generator's Yields
    ('def f():\n    """F."""\n    def g():\n        return 1\n    return None\n', {}),      # a nested return is g's
    ('def _f(a):\n    return a\n', {}),                                                        # private: not checked
    ('class C:\n    """C."""\n    def m(self):\n        """M."""\n        return 1\n', {"<src>::C.m": ("Returns",)}),
    ('class C:\n    """C."""\n    @property\n    def p(self):\n        """P."""\n        return 1\n', {}),
    ('class C:\n    """C."""\n    @property\n    def p(self):\n        return 1\n', {"<src>::C.p": ("docstring",)}),
    ('class _C:\n    def m(self, a):\n        return a\n', {}),
    ('class C:\n    x: int\n', {"<src>::C": ("docstring",)}),
    ('class C:\n    """C."""\n    x: int\n', {"<src>::C": ("Parameters",)}),                  # a dataclass's fields
    ('class C:\n    """C.\n\n    Attributes\n    ----------\n    x : int\n    """\n    x: int\n', {}),
    ('class C:\n    """C."""\n    def __init__(self, a):\n        """Init."""\n', {"<src>::C": ("Parameters",)}),
    ('class E(Exception):\n    """E: no field."""\n', {}),
])
def test_the_docstring_rule_sees_each_missing_section(src, want):
    assert doc_offences(src) == want


def test_every_public_function_has_its_numpydoc_sections():
    found = {}
    for folder in FOLDERS:
        for p in sorted((ROOT / folder).rglob("*.py")):
            rel = p.relative_to(ROOT)
            if any(part.startswith("_") and part != "__init__.py" for part in rel.parts):
                continue                                     # a private module (e.g. __main__.py)
            found.update(doc_offences(p.read_text(), rel.as_posix()))
    new = {k: v for k, v in found.items() if DOC_EXPECTED.get(k) != v}
    assert not new, "public functions whose docstring lacks a section: " + "; ".join(f"{k} {v}" for k, v in sorted(new.items()))
    stale = sorted(set(DOC_EXPECTED) - set(found))
    assert not stale, f"no longer offenders (remove them from DOC_EXPECTED): {stale}"
