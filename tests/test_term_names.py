"""Nothing outside ``mdfilm/forces`` names a term (issue 23): the engine, the exports and the
analysis ask terms what they are (``Term.is_probe``, ``Term.is_gravity``,
``Term.bath_stiffness``, ``Term.stencil``, ``Term.lammps``, ...), never which one they are.

The scan reads every ``mdfilm/**/*.py`` outside ``mdfilm/forces`` with :mod:`ast` (so comments
and docstrings do not count) and reports each string literal equal to a registered term's
name or its energy column ``e_<name>``, and each use of a term class's name (a name, an
attribute, an import). The few places that must name one are listed in :data:`ALLOWED`, by
file, enclosing function or class (``""``: module level) and the word, each with its reason.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

import mdfilm
from mdfilm.forces import TERMS
from mdfilm.forces.base import Term

PACKAGE = Path(mdfilm.__file__).resolve().parent

#: (file relative to mdfilm/, enclosing scope, word) -> why it may name a term
ALLOWED = {
    # config keys: the config's own tables and switches, which the terms read
    ("config.py", "", "indenter"): "the [indenter] table",
    ("config.py", "", "contact"): "the [physics] contact switch",
    ("config.py", "", "bending"): "the [physics] bending switch",
    ("config.py", "", "tension_field"): 'the film.model = "tension_field" choice',
    ("io/walltime.py", "", "tension_field"): 'the wall-time fit per film.model value (a '
                                             "config value)",
    ("scenes.py", "Groups.config", "indenter"): "the [indenter] table of the config it builds",
    ("bench.py", "bench_scene", "bending"): "a config-like parameter key of the scene record",
    ("bench.py", "bench_scene", "contact"): "a config-like parameter key of the scene record",
    # the benchmark's fixed scene, built term by term (scripts/bench_vs_lammps.py hands the
    # same one to LAMMPS)
    **{("bench.py", "bench_scene", c): "the benchmark scene's terms"
       for c in ("Stretch", "Bending", "LiquidSprings", "GravityLinear", "Contact",
                 "Indenter")},
    ("analysis/model_limits.py", "_area_pull", "AreaLiquid"):
        "the area liquid's own continuum limit, measured on that term",
    ("analysis/budget.py", "", "indenter"): "PROBE_ROLE: the budget's output key of the "
                                            "probe's part (docs/FORCE_BUDGET.md)",
    ("analysis/pictures.py", "sheet_side_view", "indenter"): "a plot legend's label",
}

#: Hits in files being changed elsewhere, to be cleared by their owner: none (the solver's
#: files, newton.py, precondition.py, simulation.py, protocols.py, relax.py, integrate.py,
#: ask the terms through probe_of, gravity_of and bath_stiffness already)
PENDING: dict = {}


def _term_classes() -> set[str]:
    """Names of the term classes of mdfilm.forces (every Term subclass defined there)."""
    out, todo = set(), list(Term.__subclasses__())
    while todo:
        c = todo.pop()
        todo += c.__subclasses__()
        if c.__module__.startswith("mdfilm.forces"):
            out.add(c.__name__)
    return out


def _docstrings(tree) -> set[int]:
    """ids of the docstring nodes of a module and its classes and functions."""
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value,
                                                                     ast.Constant):
                ids.add(id(body[0].value))
    return ids


def scan(path: Path, rel: str, names: set[str], classes: set[str]) -> list[tuple]:
    """(file, scope, word, line) of each term name or class named in ``path``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    docs = _docstrings(tree)
    words = names | {f"e_{n}" for n in names}
    hits = []

    def visit(node, scope):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            scope = f"{scope}.{node.name}" if scope else node.name
        word = None
        if isinstance(node, ast.Constant) and isinstance(node.value, str) \
                and id(node) not in docs and node.value in words:
            word = node.value
        elif isinstance(node, ast.Name) and node.id in classes:
            word = node.id
        elif isinstance(node, ast.Attribute) and node.attr in classes:
            word = node.attr
        elif isinstance(node, ast.alias) and node.name.split(".")[-1] in classes:
            word = node.name.split(".")[-1]
        if word is not None:
            hits.append((rel, scope, word, getattr(node, "lineno", 0)))
        for child in ast.iter_child_nodes(node):
            visit(child, scope)

    visit(tree, "")
    return hits


def find_hits(root: Path = PACKAGE) -> list[tuple]:
    names, classes = set(TERMS), _term_classes()
    hits = []
    for p in sorted(root.rglob("*.py")):
        rel = p.relative_to(root).as_posix()
        if rel.startswith("forces/") or "__pycache__" in p.parts:
            continue
        hits += scan(p, rel, names, classes)
    return hits


def test_nothing_outside_forces_names_a_term():
    hits = find_hits()
    bad = [h for h in hits if h[:3] not in ALLOWED and h[:3] not in PENDING]
    assert not bad, "terms named outside mdfilm/forces (ask the term instead):\n" + "\n".join(
        f"  mdfilm/{f}:{line} in {scope or '<module>'}: {w!r}" for f, scope, w, line in bad)


def test_every_allowance_is_still_needed():
    # an entry nothing matches any more is removed, so the list stays the exceptions there are
    found = {h[:3] for h in find_hits()}
    stale = sorted(k for k in list(ALLOWED) + list(PENDING) if k not in found)
    assert not stale, f"allowances that match nothing: {stale}"


@pytest.mark.parametrize("snippet, word", [
    ('def pick(terms):\n    return [t for t in terms if t.name == "contact"]\n', "contact"),
    ("from .forces import Indenter\n", "Indenter"),
    ('def energy(rec):\n    return rec["e_bending"]\n', "e_bending"),
    ('def k(terms):\n    return next(t for t in terms if type(t) is forces.LiquidSprings)\n',
     "LiquidSprings"),
])
def test_the_scan_catches_a_term_named_in_code_not_in_a_docstring(tmp_path, snippet, word):
    names, classes = set(TERMS), _term_classes()
    f = tmp_path / "sweep.py"
    f.write_text('"""Mentions contact, Indenter and e_bending in prose: not a hit."""\n'
                 "# a comment naming the contact term is not a hit either\n" + snippet)
    hits = scan(f, "sweep.py", names, classes)
    assert [h[2] for h in hits] == [word]
    assert ("sweep.py", hits[0][1], word) not in ALLOWED
