"""pytest plugin: a design's safety as a test.

Installed with pemvbi (entry point ``pytest11``, beside the accuracy gates of
:mod:`montecarlo.pytest_plugin`, whose ``--pemvbi-case``, ``--pemvbi-set`` and ``--pemvbi-jobs``
it shares); inert unless its fixture is used::

    pytest --pemvbi-case my_design.toml --pemvbi-speeds 250:350:50 test_my_design.py

    def test_design_is_safe(pemvbi_safety):
        assert pemvbi_safety.first_passage_max() < 1e-4   # every factor, every speed

``pemvbi_safety`` (session scope) is the :class:`reliability.safety.SafetyCheck` of the case at
the speeds of ``--pemvbi-speeds`` (km/h: numbers or START:STOP:STEP; default the case's speed).
When an assertion on one of its numbers fails, the report names the governing factor, speed,
wheelset and side, its extreme value against the limit, and lists every factor at every speed.

The fixture imports the model where it runs: pytest loads this plugin in every session of an
environment where pemvbi is installed, and a session that uses none of it should not pay for
the model's import.
"""

from __future__ import annotations

import sys

import pytest


def pytest_addoption(parser):
    g = parser.getgroup("pemvbi", "pemvbi accuracy gates")
    g.addoption("--pemvbi-speeds", nargs="+", default=None, metavar="KMH",
                help="speeds of pemvbi_safety in km/h: numbers or START:STOP:STEP (default: the case's speed)")


@pytest.fixture(scope="session")
def pemvbi_safety(pemvbi_case, request):
    from reliability.safety import safety_check  # the model's import, only where the fixture is used

    o = request.config.option
    speeds = o.pemvbi_speeds
    if speeds is not None and len(speeds) == 1 and ":" in speeds[0]:
        speeds = speeds[0]
    return safety_check(pemvbi_case, speeds, n_jobs=o.pemvbi_jobs)


def pytest_assertrepr_compare(config, op, left, right):
    """A failed comparison of a :class:`reliability.safety.Governing` number: what governs it, and
    every factor at every speed."""
    safety = sys.modules.get("reliability.safety")  # loaded when such a number exists
    if safety is None or not any(isinstance(x, safety.Governing) for x in (left, right)):
        return None
    g = left if isinstance(left, safety.Governing) else right
    other = right if g is left else left
    lines = [f"{float(g):.3g} {op} {other!r} fails for the {g.what}:", g.explain(), "", "every factor at every speed:"]
    return lines + list(g.context)
