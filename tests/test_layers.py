"""The packages' structure: one-way layers, no import cycles, no private names across modules,
imports at module level, and entry points that start without the heavy modules.

The layers and the cycles are import-linter contracts in ``pyproject.toml``; the rest is read
from the sources here.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("pem", "montecarlo", "reliability")

#: Imports inside functions, by module, and why each is not at module level:
#: - xarray and pandas in the model's modules: the worker processes that integrate chunks and
#:   batches import those modules and never convert a result (xarray and pandas would add
#:   about half the modules' import time to every worker's start);
#: - joblib, tqdm and dask in pem.parallel: the command line reads available_cores from it to
#:   build its parser; dask is optional;
#: - numba (pem.kernels) in pem.deck: the case validation reads the deck filter's cut-off rule;
#: - everything in the pytest plugin: pytest loads it in every session where pemvbi is
#:   installed.
LAZY = {
    "pem/deck.py": {"kernels"},
    "pem/discretisation.py": {"pandas"},
    "pem/io.py": {"xarray", "pandas"},
    "pem/model.py": {"xarray", "pandas"},
    "pem/outputs.py": {"pandas"},
    "pem/pseudo_excitation.py": {"xarray"},
    "pem/results.py": {"xarray"},
    "pem/bridges/modal_file.py": {"xarray"},
    "pem/bridges/opensees.py": {"openseespy.opensees"},
    "montecarlo/runner.py": {"xarray"},
    "pem/parallel.py": {"joblib", "joblib.externals.loky", "tqdm.auto", "dask", "dask.distributed"},
    "montecarlo/pytest_plugin.py": {"pem.case", "pem.pseudo_excitation", "montecarlo.runner", "montecarlo.gates"},
    "reliability/pytest_plugin.py": {"reliability.safety"},
}


def sources():
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            yield path.relative_to(REPO).as_posix(), ast.parse(path.read_text(encoding="utf-8"))


def module_name(rel: str) -> str:
    name = rel[:-3].replace("/", ".")
    return name[: -len(".__init__")] if name.endswith(".__init__") else name


def absolute(rel: str, node: ast.ImportFrom) -> str:
    """The module an ``ImportFrom`` reads from, made absolute."""
    if not node.level:
        return node.module or ""
    parts = module_name(rel).split(".")
    if not rel.endswith("__init__.py"):
        parts = parts[:-1]
    parts = parts[: len(parts) - node.level + 1]
    return ".".join(parts + ([node.module] if node.module else []))


def private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def lint_imports(root: Path) -> subprocess.CompletedProcess:
    """import-linter on the packages under ``root`` with ``root/pyproject.toml``'s contracts."""
    code = ("import sys; from importlinter.cli import lint_imports; "
            "sys.exit(lint_imports(config_filename='pyproject.toml', no_cache=True, no_logo=True))")
    return subprocess.run([sys.executable, "-c", code], cwd=root, env=dict(os.environ, PYTHONPATH=str(root)),
                          capture_output=True, text=True, timeout=300)


def test_import_linter_contracts_are_kept():
    """pyproject.toml's contracts: reliability above montecarlo above pem, the command line on
    top of reliability, and no import cycles among the modules of any package."""
    r = lint_imports(REPO)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "3 kept, 0 broken" in r.stdout


@pytest.mark.parametrize("module, line", [
    ("pem/spectra.py", "import reliability.sweep"),     # a layer imports one above it
    ("reliability/sweep.py", "from . import report"),   # report -> sweep -> report
])
def test_contracts_catch_a_bad_import(tmp_path, module, line):
    """Power check: a copy of the packages with one bad import breaks a contract."""
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir()
        for path in (REPO / pkg).glob("*.py"):
            (tmp_path / pkg / path.name).write_text(path.read_text(encoding="utf-8"), encoding="utf-8")
    bad = tmp_path / module
    bad.write_text(bad.read_text(encoding="utf-8") + f"\n{line}  # noqa\n", encoding="utf-8")
    (tmp_path / "pyproject.toml").write_text((REPO / "pyproject.toml").read_text(encoding="utf-8"), encoding="utf-8")
    r = lint_imports(tmp_path)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "BROKEN" in r.stdout


def test_no_private_name_is_used_across_modules():
    """No module imports another module's private name or reads one as an attribute."""
    found = []
    for rel, tree in sources():
        here = module_name(rel)
        aliases = {}  # local name -> project module
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                base = absolute(rel, node)
                for a in node.names:
                    if base.split(".")[0] in PACKAGES and private(a.name) and base != here:
                        found.append(f"{rel}: from {base} import {a.name}")
                    if base.split(".")[0] in PACKAGES:
                        aliases[a.asname or a.name] = f"{base}.{a.name}"
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.split(".")[0] in PACKAGES:
                        aliases[a.asname or a.name.split(".")[0]] = a.asname and a.name or a.name.split(".")[0]
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and private(node.attr)):
                found.append(f"{rel}:{node.lineno}: {node.value.id}.{node.attr}")
    assert not found, found


def test_imports_are_at_module_level_unless_listed():
    """An import inside a function is one of :data:`LAZY`, each with its reason; the command
    line's computing modules load through ``reliability.cli.computing_module``."""
    found = []
    for rel, tree in sources():
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom):
                    names = [absolute(rel, node)]
                else:
                    continue
                for name in names:
                    short = name.removeprefix("pem.") if rel.startswith("pem/") else name
                    if short not in LAZY.get(rel, ()) and name not in LAZY.get(rel, ()):
                        found.append(f"{rel}:{node.lineno}: {fn.name} imports {name}")
    assert not found, found


HEAVY = ("numba", "matplotlib", "xarray", "pandas", "joblib", "dask", "pem.model", "pem.kernels")


@pytest.mark.parametrize("module, absent", [
    ("reliability.cli", HEAVY),
    ("montecarlo.pytest_plugin", HEAVY),
    ("reliability.pytest_plugin", HEAVY),
    ("pem", HEAVY + ("pem.case",)),
    ("reliability", HEAVY),
    ("montecarlo", HEAVY),
    ("pem.pseudo_excitation", ("matplotlib", "xarray", "pandas", "joblib", "dask")),
    ("montecarlo.runner", ("matplotlib", "xarray", "pandas", "joblib", "dask")),
])
def test_entry_points_start_without_heavy_modules(module, absent):
    """What an entry point's import loads: the command line, the pytest plugin and the package
    roots load no computing module; a worker's task modules load no xarray, pandas or plotting."""
    code = f"import sys, {module}; print(' '.join(m for m in {absent!r} if m in sys.modules))"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO)] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == []
