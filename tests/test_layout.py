"""The layout the problem interface promises: generic packages name no problem and import none of
a problem's modules; each problem is one folder; docs/problems.md holds the code's table;
experiments/ is imported by nothing in src/."""

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

from pdejepa.problem import PACKAGES, PROBLEMS, problem_table

ROOT = Path(__file__).resolve().parent.parent
SRC = ROOT / "src" / "pdejepa"
GENERIC = ("model", "train", "plan", "eval", "data", "reproduce")
PROBLEM_WORDS = re.compile(r"\b(ns2d|transport1d|NS2D|TRANSPORT1D|cavity|Cavity|lid|transport|Transport)\b")


def _docstring_nodes(tree) -> set[int]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                out.add(id(first.value))
    return out


def generic_violations(path: Path) -> list[str]:
    """What in ``path``'s code names a problem: an import of a problem's module, a string (not a
    docstring) or a name that says a problem's name."""
    tree = ast.parse(path.read_text())
    docs = _docstring_nodes(tree)
    out = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            modules = [node.module] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names]
            for m in filter(None, modules):
                if m.split(".")[:2] == ["pdejepa", "problems"]:  # the interface is pdejepa.problem, .plant, ...
                    out.append(f"{path.name}:{node.lineno} imports {m}")
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            if PROBLEM_WORDS.search(node.value):
                out.append(f"{path.name}:{node.lineno} says {node.value[:60]!r}")
        elif isinstance(node, ast.Name) and PROBLEM_WORDS.search(node.id):
            out.append(f"{path.name}:{node.lineno} names {node.id}")
    return out


@pytest.mark.parametrize("package", GENERIC)
def test_generic_packages_name_no_problem(package):
    bad = [v for f in sorted((SRC / package).rglob("*.py")) for v in generic_violations(f)]
    assert not bad, bad


def test_the_scan_catches_a_problem_named_in_generic_code(tmp_path):
    """The scan above is not vacuous: each kind of naming it looks for is caught."""
    f = tmp_path / "m.py"
    f.write_text('"""A docstring may say ns2d."""\nfrom pdejepa.problems.ns2d.solver import rollout\n'
                 'from pdejepa.problem import Problem\nX = "ns2d"\nNS2D = 1\n')
    got = generic_violations(f)
    assert len(got) == 3 and "imports pdejepa.problems.ns2d.solver" in got[0]


def test_each_problem_is_one_folder_named_after_it():
    for name, problem in PROBLEMS.items():
        folder = SRC / "problems" / name
        assert (folder / "__init__.py").is_file() and problem.name == name
        assert PACKAGES[name] == f"pdejepa.problems.{name}"  # its one registry line
        assert problem.make_plant().problem is problem  # its plant is its own
    assert sorted(p.name for p in (SRC / "problems").iterdir() if p.is_dir() and p.name != "__pycache__") \
        == sorted(PROBLEMS)


def test_docs_problems_holds_the_codes_table():
    text = (ROOT / "docs" / "problems.md").read_text()
    assert problem_table() in text, "docs/problems.md's table is stale: paste `python -m pdejepa.problems`"


def test_the_table_command_prints_the_table():
    out = subprocess.run([sys.executable, "-m", "pdejepa.problems"], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == problem_table()


def test_nothing_in_src_imports_experiments_or_tests():
    for f in SRC.rglob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                modules = [node.module or ""] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names]
                assert not any(m.split(".")[0] in ("experiments", "tests") or m.endswith("_gym_loop")
                               for m in modules), f


@pytest.mark.parametrize("doc", ["README.md", "docs/data.md"])
def test_the_docs_python_snippets_import_what_exists(doc):
    """Each name a documented snippet imports from pdejepa exists where it says (a module moved
    or renamed breaks the user's first copy-paste; running the snippets is an episode's time)."""
    import importlib

    blocks = re.findall(r"```python\n(.*?)```", (ROOT / doc).read_text(), re.S)
    imports = [node for block in blocks for node in ast.walk(ast.parse(block))
               if isinstance(node, ast.ImportFrom) and node.module.startswith("pdejepa")]
    assert imports, f"{doc} has no python snippet importing pdejepa"
    for node in imports:
        module = importlib.import_module(node.module)
        missing = [a.name for a in node.names if not hasattr(module, a.name)]
        assert not missing, f"{doc}: from {node.module} import {', '.join(missing)}: no such name"
