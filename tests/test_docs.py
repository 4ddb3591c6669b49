"""The documentation: the case reference is the schema's own table, the performance table is the
committed benchmark result's, the page against the paper is the committed study's, the README is a front door whose links resolve, and Sphinx builds
the pages offline with warnings as errors."""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pem.case import schema_markdown

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
DOCS = REPO / "docs"
LINK = re.compile(r"\]\(([^)#:]+)(#[^)]*)?\)")


def bench_module(name: str):
    """The benchmark script ``benchmarks/<name>.py`` as a module (the folder on sys.path first,
    where the scripts find their shared ``_results``)."""
    spec = importlib.util.spec_from_file_location(f"bench_{name}", REPO / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def between(text: str, name: str) -> str:
    begin, end = f"<!-- {name}:begin -->\n", f"<!-- {name}:end -->"
    assert begin in text and end in text
    return text.split(begin, 1)[1].split(end, 1)[0].strip()


def test_case_reference_matches_schema():
    assert between((DOCS / "case_reference.md").read_text(encoding="utf-8"), "case-reference") == \
        schema_markdown().strip()


def test_performance_table_is_the_committed_benchmark_result():
    results = bench_module("_results")
    table = results.performance_markdown(results.load("pem")).strip()
    assert between((DOCS / "performance.md").read_text(encoding="utf-8"), "performance") == table


def test_viaduct_table_is_the_committed_benchmark_result():
    results = bench_module("_results")
    table = results.viaduct_markdown(results.load("viaduct")).strip()
    assert between((DOCS / "performance.md").read_text(encoding="utf-8"), "viaduct") == table


def test_window_table_is_the_committed_study_result(monkeypatch):
    """docs/error_estimate.md shows the window table that benchmarks/study_window.py renders from
    its committed result, as its replace_block writes it."""
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    study = bench_module("study_window")
    block = study.markdown(bench_module("_results").load("window"))
    page = (DOCS / "error_estimate.md").read_text(encoding="utf-8")
    assert between(page, "window") == block.strip()
    assert study.replace_block(page, block) == page


def test_against_the_paper_page_is_the_committed_study_result(monkeypatch):
    """docs/against_the_paper.md shows the tables that benchmarks/study_paper_findings.py renders
    from its committed result."""
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    study = bench_module("study_paper_findings")
    data = bench_module("_results").load("paper_findings")["results"]
    page = (DOCS / "against_the_paper.md").read_text(encoding="utf-8")
    assert between(page, "findings") == study.markdown(data).strip()
    # and the page's block is what replace_block writes
    assert study.replace_block(page, study.markdown(data)) == page


def test_readme_is_a_front_door():
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 200
    assert "make report" in text and "make test" in text
    for heading in ("## Install", "## Quick start", "## Command line", "## Python", "## Outputs and conventions",
                    "## Known limitations", "## Documentation"):
        assert heading in text


@pytest.mark.parametrize("page", [README, *sorted(DOCS.glob("*.md"))], ids=lambda p: p.name)
def test_relative_links_resolve(page):
    missing = [m.group(1) for m in LINK.finditer(page.read_text(encoding="utf-8"))
               if not (page.parent / m.group(1)).exists()]
    assert not missing, missing


def test_api_reference_lists_every_module():
    text = (DOCS / "api.rst").read_text(encoding="utf-8")
    listed = set(re.findall(r"^   ([a-z_.]+)$", text, flags=re.M))
    modules = {".".join(p.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__")
               for pkg in ("pem", "montecarlo", "reliability") for p in (REPO / pkg).rglob("*.py")}
    assert listed == modules


@pytest.mark.slow
def test_sphinx_builds_offline_with_warnings_as_errors(tmp_path):
    """The build of ``make docs`` on a copy of docs/ (autosummary writes its pages into the
    source folder): no warning, and the API reference documents the public functions."""
    src = tmp_path / "docs"
    shutil.copytree(DOCS, src, ignore=shutil.ignore_patterns("_build", "generated"))
    env = dict(os.environ, PEMVBI_ROOT=str(REPO))
    r = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                        "-d", str(tmp_path / "doctrees"), str(src), str(tmp_path / "html")],
                       env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-4000:]
    api = (tmp_path / "html" / "generated" / "pem.pseudo_excitation.html").read_text(encoding="utf-8")
    assert "run_pem" in api and "plan_pem" in api
    assert (tmp_path / "html" / "theory.html").exists() and (tmp_path / "html" / "index.html").exists()
