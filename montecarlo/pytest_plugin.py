"""pytest plugin: PEM-vs-Monte-Carlo accuracy gates on your own case.

Installed with pemvbi (entry point ``pytest11``); options and fixtures are inert unless used::

    pytest --pemvbi-case my_case.toml --pemvbi-samples 100 --pemvbi-seed 1 tests_of_mine.py

Fixtures (session scope): ``pemvbi_case`` (the validated case), ``pemvbi_pem`` (PEMResult),
``pemvbi_mc`` (MCResult on the PEM's grid), ``pemvbi_gates`` (one GateResult per output with a
kept history; see :mod:`montecarlo.gates`). A gate test of one's own is then::

    def test_pem_matches_mc(pemvbi_gates):
        failed = [g.output for g in pemvbi_gates if not g.passed]
        assert not failed, failed

The fixtures import the model where they run: pytest loads this plugin in every session of an
environment where pemvbi is installed, and a session that uses none of them should not pay for
the model's import.
"""

from __future__ import annotations

import pytest

from pem.parallel import available_cores


def pytest_addoption(parser):
    g = parser.getgroup("pemvbi", "pemvbi accuracy gates")
    g.addoption("--pemvbi-case", default="paper", help="case: 'paper' or a TOML path (default paper)")
    g.addoption("--pemvbi-set", action="append", default=[], metavar="KEY=VALUE",
                help="case override (repeatable)")
    g.addoption("--pemvbi-samples", type=int, default=100, help="Monte Carlo samples (default 100)")
    g.addoption("--pemvbi-seed", type=int, default=0, help="Monte Carlo seed (default 0)")
    g.addoption("--pemvbi-jobs", type=int, default=available_cores(),
                help="parallel workers (default: every core this process may use)")
    g.addoption("--pemvbi-alpha", type=float, default=1e-3, help="false-alarm level per output")


@pytest.fixture(scope="session")
def pemvbi_case(request):
    from pem.case import load_case

    o = request.config.option
    return load_case(o.pemvbi_case, o.pemvbi_set)


@pytest.fixture(scope="session")
def pemvbi_pem(pemvbi_case, request):
    from pem.pseudo_excitation import run_pem

    return run_pem(pemvbi_case, n_jobs=request.config.option.pemvbi_jobs)


@pytest.fixture(scope="session")
def pemvbi_mc(pemvbi_case, request):
    from montecarlo.runner import run_mc

    o = request.config.option
    return run_mc(pemvbi_case, o.pemvbi_samples, o.pemvbi_seed, n_jobs=o.pemvbi_jobs)


@pytest.fixture(scope="session")
def pemvbi_gates(pemvbi_pem, pemvbi_mc, request):
    from montecarlo.gates import accuracy_gates

    return accuracy_gates(pemvbi_pem, pemvbi_mc, alpha=request.config.option.pemvbi_alpha)
