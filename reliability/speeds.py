"""The speeds of a study: a case at another speed, the speed lists of the command line and the
sweep, and the folder that holds one speed's runs.

Speeds are given in km/h at this surface (engineering practice); the case stores
``analysis.speed_kmh`` and every computation uses m/s (:func:`pem.case.speed_ms`).
"""

from __future__ import annotations

import copy

import numpy as np

from pem import case as case_mod

__all__ = ["case_at_speed", "parse_speeds", "speed_folder"]


def case_at_speed(case: dict, speed_kmh: float) -> dict:
    """A validated copy of ``case`` at another speed (km/h; the time-step check applies)."""
    c = copy.deepcopy(case)
    c["analysis"]["speed_kmh"] = float(speed_kmh)
    try:
        return case_mod.validate_case(c)
    except case_mod.CaseError as exc:
        raise case_mod.ParameterError([("speeds_kmh", f"{speed_kmh:g}")], str(exc)) from None


def speed_folder(speed_kmh: float) -> str:
    """The folder name of one speed's runs: ``v300``, ``v287p5`` for 287.5 km/h."""
    return f"v{speed_kmh:g}".replace(".", "p")


def parse_speeds(spec) -> list[float]:
    """Speeds in km/h from ``"200:400:10"`` (start:stop:step, stop included) or numbers."""
    if isinstance(spec, str):
        parts = spec.split(":")
        try:
            nums = [float(p) for p in parts]
        except ValueError:
            raise case_mod.ParameterError([("speeds_kmh", repr(spec))], "must be START:STOP:STEP in km/h, or numbers") from None
        if len(nums) != 3:
            raise case_mod.ParameterError([("speeds_kmh", repr(spec))], "must be START:STOP:STEP in km/h, or numbers")
        a, b, s = nums
        if not (a > 0 and b >= a and s > 0):
            raise case_mod.ParameterError([("speeds_kmh", repr(spec))], "need 0 < START <= STOP and STEP > 0 (km/h)")
        n = int(np.floor((b - a) / s + 1e-9)) + 1
        return [round(a + i * s, 9) for i in range(n)]
    return [float(v) for v in spec]
