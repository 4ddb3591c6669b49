r"""Calibration of the span section: the span stiffnesses that give the bridge its target
frequencies (Zhang et al. (2021), Table 3).

The model is the finite-element bridge of :mod:`pem.bridge_fe`. Start (simply supported closed forms, docs/paper_corrections.md, section 4; L the
bearing-to-bearing span):

    f_n = (n²π / (2L²)) √(EI/m)   →   EI = m (2 L² f_1 / π)²
    f_n = (n / (2L)) √(GJ/I_m)    →   GJ = I_m (2 L f_1)²

A mode is assigned to a strain-energy class by its fractions φᵀK_cφ / φᵀKφ over the classes
"span axial", "span torsion", "span vertical bending", "span lateral bending" (the span
components, all spans together) and "pier" (all pier components together); it is "of class c" if
c has the largest fraction and that fraction exceeds ½.  The target mode of a class is the lowest
mode of that class.  The lowest modes of the assembled model are pier sway modes near 2.6 Hz
(strain energy in the piers): they are never taken as span modes.

Then EI_vertical, GJ, EI_lateral are scaled (EI ← s·EI) until the target mode of each class has
the target frequency to ``tol`` (relative) on the assembled model: Gauss–Seidel sweeps of 1-D
solves, each a secant iteration on ln f against ln s whose first step is the fixed point
EI ← EI (f_target/f_model)² (exponent ½ of an isolated span), safeguarded by bisection once the
target is bracketed.  The class frequency is piecewise continuous in s: it jumps where the lowest
mode of the class loses its majority of strain energy to the piers.  If a bracket closes on such a
jump, the target cannot be met on the assembled model by that definition ("infeasible"), and that
stiffness is calibrated instead on one span on rigid bearings (same mesh and overhangs), recorded
in :func:`calibration_report` (and shown by ``pemvbi case check``) rather than warned about.  For the paper bridge this happens for
the lateral class: with 15 m × 4 m piers the lowest lateral-bending mode is a coupled span–pier
mode (≈ 40 % of its strain energy in the piers) that saturates near 22 Hz as EI_lateral grows, and
then a pier-dominated mode takes its place.  ``basis="span"`` calibrates all three on the single
span.

Every span has the same section.  On a bridge of unequal spans or continuous girders the target
of a class is still its lowest mode on the assembled model, which lies in the longest span; the
closed-form start and the single span on rigid bearings take the longest span.  A stiffness given
in the parameters (``EI_vertical``, ``GJ``, ``EI_lateral``: the case key ``bridge.section``) is not
calibrated: its class is left out of the sweeps, and its status is "given".
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import scipy.sparse as sp

from .bridge_fe import (CLASS_NAMES, CLASSES, BridgeModelError, BridgeParameters, FEModel, SpanSection, build_fe,
                        dense_block, eigenmodes, first_of_class, plane_partitions, span_closed_form_section,
                        strain_energy_fractions)

__all__ = ["calibrate", "calibrate_section", "calibration_report", "clear_cache"]

_TARGETS = (("span_vertical", "EI_vertical", "vertical_frequency"),
            ("span_torsion", "GJ", "torsional_frequency"),
            ("span_lateral", "EI_lateral", "lateral_frequency"))
_SPAN_CLASSES = tuple(c for c, _, _ in _TARGETS)
#: The search for the lowest mode of a class stops at this multiple of the highest target.
_SEARCH_FACTOR = 8.0
#: The parameters besides its target that decide whether a class can be calibrated: the span
#: (its length, inertia and mesh) and the piers that it rests on.
_DECIDING = {
    "span_vertical": ("span_length", "mass_per_length", "elements_per_span", "pier_height",
                      "pier_diameter", "pier_youngs_modulus"),
    "span_torsion": ("span_length", "torsional_inertia_per_length", "elements_per_span", "pier_height",
                     "pier_diameter", "pier_youngs_modulus"),
    "span_lateral": ("span_length", "mass_per_length", "elements_per_span", "pier_height",
                     "pier_diameter", "pier_youngs_modulus"),
}


def _calibration_error(p: BridgeParameters, classes, reason: str) -> BridgeModelError:
    """The BridgeModelError of the bridge `p` whose classes (indices into _TARGETS) cannot be
    calibrated; the pier parameters are named only for a bridge with piers."""
    targets = tuple(_TARGETS[c][2] for c in classes)
    deciding = tuple(k for c in classes for k in _DECIDING[_SPAN_CLASSES[c]]
                     if p.n_spans > 1 or not k.startswith("pier_"))
    return BridgeModelError(tuple(dict.fromkeys(targets + deciding)), reason)


# which partition holds each target class
_CLASS_PART = {"span_vertical": "in", "span_torsion": "out", "span_lateral": "out"}


class _Evaluator:
    """Class frequencies as a function of the log-scales u, solving only the partition that holds
    the class (memoised per partition and per relevant scale)."""

    def __init__(self, fe: FEModel, targets: np.ndarray, history: list, bridge: BridgeParameters,
                 label: str = "the assembled model"):
        self.fe, self.targets, self.history = fe, targets, history
        self.bridge, self.label = bridge, label  # the bridge calibrated, and what fe models of it
        self.parts = plane_partitions(fe)
        self.sub = {}
        for name, idx in self.parts.items():
            comps = {c: dense_block(fe.K_components[c], idx) for c in CLASSES}
            M = dense_block(fe.M, idx)
            self.sub[name] = (comps, {c: sp.csr_matrix(v) for c, v in comps.items()}, M, sp.csr_matrix(M))
        self._memo: dict = {}
        self.n_solves = 0

    def _part_of(self, c: int) -> str:
        return _CLASS_PART[_SPAN_CLASSES[c]] if "all" not in self.parts else "all"

    def _solve_part(self, name: str, u: np.ndarray) -> dict[int, tuple]:
        comps, comps_sp, M, M_sp = self.sub[name]
        s = np.exp(u)
        scaled = {"span_axial": comps["span_axial"], "pier": comps["pier"]}
        scaled_sp = {"span_axial": comps_sp["span_axial"], "pier": comps_sp["pier"]}
        for cls, si in zip(_SPAN_CLASSES, s):
            scaled[cls] = si * comps[cls]
            scaled_sp[cls] = si * comps_sp[cls]
        K = sum(scaled.values())
        K_sp = sum(scaled_sp.values())
        classes = [c for c in range(3) if self._part_of(c) == name]
        f_max = 3.0 * max(self.targets[c] for c in classes)
        while True:
            f, phi = eigenmodes(K, M, f_max, K_sp, M_sp)
            self.n_solves += 1
            fr = strain_energy_fractions(scaled_sp, phi)
            idx = {c: first_of_class(fr, _SPAN_CLASSES[c]) for c in classes}
            if all(i is not None for i in idx.values()) or f_max >= _SEARCH_FACTOR * self.targets.max():
                break
            f_max *= 2.0
        out = {}
        for c, i in idx.items():
            j = CLASSES.index(_SPAN_CLASSES[c])
            out[c] = (f[i], fr[i, j], i) if i is not None else (np.nan, np.nan, None)
        return out

    def value(self, u: np.ndarray, c: int) -> float:
        name = self._part_of(c)
        rel = [k for k in range(3) if self._part_of(k) == name]
        key = (name,) + tuple(float(np.round(u[k], 15)) for k in rel)
        if key not in self._memo:
            res = self._solve_part(name, u)
            self._memo[key] = res
            self.history.append(dict(partition=name, scale=np.exp(u).copy(),
                                     frequencies={_SPAN_CLASSES[k]: v[0] for k, v in res.items()},
                                     fractions={_SPAN_CLASSES[k]: v[1] for k, v in res.items()}))
        return self._memo[key][c][0]

    def fraction(self, u: np.ndarray, c: int) -> float:
        self.value(u, c)
        name = self._part_of(c)
        rel = [k for k in range(3) if self._part_of(k) == name]
        return self._memo[(name,) + tuple(float(np.round(u[k], 15)) for k in rel)][c][1]

    def __call__(self, u: np.ndarray) -> np.ndarray:
        return np.array([self.value(u, c) for c in range(3)])


def _solve_1d(ev: _Evaluator, u: np.ndarray, c: int, tol: float, max_iter: int):
    """Solve f_c(u) = target_c for u[c] (others fixed): secant on ln f vs ln s, first step with the
    simply supported exponent ½ (the fixed point EI ← EI (f_t/f)²), bisection once bracketed and
    the secant leaves the bracket.  The class frequency can jump where the lowest mode of the class
    changes identity; if the bracket closes on such a jump the target is infeasible.
    Returns (u, status) with status "converged", "infeasible" or "not converged"."""
    u = u.copy()
    lt = math.log(ev.targets[c])
    lo = hi = prev = None
    for _ in range(max_iter):
        f = ev.value(u, c)
        if not np.isfinite(f):
            raise _calibration_error(
                ev.bridge, [c], f"no mode of {ev.label} below {_SEARCH_FACTOR * ev.targets.max():.4g} Hz has most of "
                     f"its strain energy in {CLASS_NAMES[_SPAN_CLASSES[c]]}, whose frequency the "
                     f"calibration sets")
        if abs(f / ev.targets[c] - 1.0) < tol:
            return u, "converged"
        g = math.log(f)
        if g < lt:
            lo = (u[c], g)
        else:
            hi = (u[c], g)
        slope = 0.5
        if prev is not None and abs(u[c] - prev[0]) > 0.0:
            slope = float(np.clip((g - prev[1]) / (u[c] - prev[0]), 0.05, 1.0))
        cand = u[c] + (lt - g) / slope
        if lo is not None and hi is not None:
            a, b = sorted((lo[0], hi[0]))
            width = b - a
            steep = (hi[1] - lo[1]) / width
            if steep > 20.0 and width < 0.05:
                return u, "infeasible"
            if not (a < cand < b) or steep > 2.0:
                cand = 0.5 * (a + b)
        prev = (u[c], g)
        u[c] = cand
    return u, "not converged"


def _solve_scales(ev: _Evaluator, active: list, u0: np.ndarray, tol: float, max_iter: int):
    """Gauss–Seidel sweeps of 1-D solves over the active classes (vertical bending is decoupled
    from torsion and lateral bending by the symmetry of the model about the x–z plane; torsion and
    lateral bending couple weakly through the piers).  Returns (u, status per class); on the first
    infeasible class it returns at once, with that class's scale unchanged."""
    u = u0.copy()
    status = {c: ("active" if a else "fixed") for c, a in enumerate(active)}

    def result():
        return u, [("converged" if s == "active" else s) for s in status.values()]

    for _ in range(max_iter):
        f = ev(u)
        todo = [c for c, s in status.items() if s == "active"
                and abs(f[c] / ev.targets[c] - 1.0) >= tol]
        if not todo:
            return result()
        for c in todo:
            u_new, st = _solve_1d(ev, u, c, tol, max_iter)
            if st == "infeasible":
                status[c] = "infeasible"
                return result()
            if st == "not converged":
                raise _calibration_error(ev.bridge, [c], f"the calibration on {ev.label} does not converge in "
                                              f"{max_iter} iterations")
            u = u_new
    raise _calibration_error(ev.bridge, [c for c, a in enumerate(active) if a],
                             f"the calibration sweeps on {ev.label} do not converge in {max_iter} sweeps")


def _run_calibration(p: BridgeParameters, tol: float, max_iter: int, basis: str = "assembled"):
    if basis not in ("assembled", "span"):
        raise ValueError("basis must be 'assembled' or 'span'")
    sec0 = span_closed_form_section(p)
    targets = np.array([getattr(p, tf) for _, _, tf in _TARGETS], dtype=float)
    history: list = []
    fe = build_fe(p, sec0)
    ev = _Evaluator(fe, targets, history, p)
    f_closed_form = ev(np.zeros(3)).copy()
    ev1 = None
    u1 = np.zeros(3)

    def span_level(classes):
        nonlocal ev1, u1
        if ev1 is None:
            ev1 = _Evaluator(build_fe(p.one_span(), sec0), targets, [], p,
                             label="one span on rigid bearings")
        u1, st1 = _solve_scales(ev1, classes, u1, tol, max_iter)
        failed = [c for c, (s, b) in enumerate(zip(st1, classes)) if b and s != "converged"]
        if failed:
            also = "" if basis == "span" or p.n_spans == 1 else " (as on the assembled model)"
            raise _calibration_error(
                p, failed, f"out of reach on one span on rigid bearings{also}: the frequency of the "
                        f"lowest mode of its class jumps past the target as the stiffness grows")
        return u1

    # a stiffness given in p is not calibrated: its class keeps the closed form's scale 1
    given = [name in p.given_section for _, name, _ in _TARGETS]
    bad = [basis == "span" and not g for g in given]
    u = span_level(bad) if any(bad) else np.zeros(3)
    while True:
        u, status = _solve_scales(ev, [not (b or g) for b, g in zip(bad, given)], u, tol, max_iter)
        new = [s == "infeasible" for s in status]
        if not any(new):
            break
        # The lowest mode of this class cannot reach the target on the assembled model: calibrate
        # the class on one span on rigid bearings instead, then the others again.
        bad = [b or n for b, n in zip(bad, new)]
        u = np.where(bad, span_level(bad), u)
    fallback = {c: "single span on rigid bearings" for c, b in zip(_SPAN_CLASSES, bad) if b}
    span_level_status = "span-level" + (" (assembled-model target infeasible)" if basis == "assembled" else "")
    status = ["given" if g else span_level_status if b else s for s, b, g in zip(status, bad, given)]
    s = np.exp(u)
    section = dataclasses.replace(sec0, EI_vertical=float(sec0.EI_vertical * s[0]),
                                  GJ=float(sec0.GJ * s[1]), EI_lateral=float(sec0.EI_lateral * s[2]))
    f_final = ev(u)
    frac_final = [ev.fraction(u, c) for c in range(3)]
    info = dict(
        basis=basis,
        iterations=len(history) + (len(ev1.history) if ev1 is not None else 0),
        eigen_solutions=ev.n_solves + (ev1.n_solves if ev1 is not None else 0),
        history=history,
        status=dict(zip(_SPAN_CLASSES, status)),
        fallback=fallback,
        closed_form=sec0,
        scale=dict(zip(_SPAN_CLASSES, s)),
        uncalibrated_frequencies=dict(zip(_SPAN_CLASSES, f_closed_form)),
        calibrated_frequencies=dict(zip(_SPAN_CLASSES, f_final)),
        calibrated_fractions=dict(zip(_SPAN_CLASSES, frac_final)),
    )
    # A fallback is part of the result: it is recorded in ``info["fallback"]`` (shown by
    # ``pemvbi case check``) rather than warned about on every run.
    return section, info


@functools.lru_cache(maxsize=32)
def _run_calibration_cached(p: BridgeParameters, tol: float, max_iter: int, basis: str):
    try:
        return _run_calibration(p, tol, max_iter, basis)
    except BridgeModelError as exc:  # as much a result of the parameters as a section: kept too
        return exc


def calibrate(p: BridgeParameters, tol: float, max_iter: int, basis: str):
    """(section, report) of :func:`_run_calibration`, cached; a BridgeModelError, cached, raised anew."""
    result = _run_calibration_cached(p, float(tol), int(max_iter), str(basis))
    if isinstance(result, BridgeModelError):
        raise BridgeModelError(result.keys, result.reason)
    return result


def calibrate_section(p: BridgeParameters, tol: float = 1e-8, max_iter: int = 30,
                      basis: str = "assembled") -> SpanSection:
    """Span section whose model meets the three target frequencies to ``tol`` (relative).

    basis="assembled" (default): on the assembled bridge (the lowest mode of each strain-energy
    class); a class whose target cannot be reached that way is calibrated on one span on rigid
    bearings instead, recorded in :func:`calibration_report`.  basis="span": all
    three on one span on rigid bearings (the span-level reading of "frequencies are assigned to
    the span beams", Zhang et al. 2021, Section 3)."""
    return calibrate(p, tol, max_iter, basis)[0]


def calibration_report(p: BridgeParameters, tol: float = 1e-8, max_iter: int = 30,
                       basis: str = "assembled") -> dict:
    """Details of :func:`calibrate_section`: number of eigen-solutions, history (scale factors on
    the closed-form stiffnesses and class frequencies/energy fractions per partition solve), status
    per class, fallbacks, the closed-form section, and the class frequencies of the assembled model
    with the closed-form section and after calibration."""
    return calibrate(p, tol, max_iter, basis)[1]


def clear_cache() -> None:
    """Forget the calibrations made so far (for timing a model built from nothing)."""
    _run_calibration_cached.cache_clear()
