r"""Waves along a viaduct's chain of piers: how far the piers carry a span's motion.

A viaduct of equal simply supported spans (:mod:`pem.viaduct`) repeats itself every span pitch p.
Its spans touch one another only through the pier tops: the bearings of span n are tied to the
tops of piers n − 1 and n (:mod:`pem.bridge_fe`), and a pier's column hangs from its own top.  So
with every DOF but the pier tops' condensed out, the finite-element model's equations couple each
pier top to its two neighbours alone.  At the circular frequency ω, with the model's Rayleigh
damping C = a0 M + a1 K (:mod:`pem.bridge`), the dynamic stiffness is

    D(ω) = (1 + i ω a1) K − (ω² − i ω a0) M,                                       (C.1)

and its condensation onto the pier tops (the decks and columns responding freely) gives, at a
pier n away from the viaduct's ends, the row

    A u_(n−1) + B u_n + C u_(n+1) = 0,                                             (C.2)

u_n the six DOFs of pier top n and A, B, C the same 6 × 6 blocks at every such pier.  A free wave
u_n = λⁿ φ solves the quadratic eigenproblem

    (A + λ B + λ² C) φ = 0,                                                        (C.3)

whose eigenvalues come in pairs λ, 1/λ: a wave and its counterpart in the other direction (the
model is reciprocal).  A pier top reaches its neighbours only through the DOFs that its spans'
bearings tie, so C has the rank of that coupling and only as many pairs are waves; the other
eigenvalues are λ = 0 and ∞ (as near as the rounding comes), no wave at all.  Written
λ = exp(−α − i θ), α is the wave's attenuation (nepers per span: its amplitude falls by the
factor e^(−α) from one pier to the next) and θ its phase per span.  Without damping a chain passes waves unattenuated (α = 0, λ on the unit circle) in its pass bands
and attenuates every wave in its stop bands.  Damping gives a pass band's wave, at first order,

    α = c(ω) / (2 v_g),   c(ω) = a0 + a1 ω²,   v_g = dω/dθ,                        (C.4)

v_g the group velocity in spans per second: the wave travels v_g spans a second while it decays as
a mode of frequency ω does, as exp(−c t / 2) (the damping is proportional, so every undamped wave
keeps its shape).  The model is symmetric about its vertical plane, so (C.3) splits into the
in-plane DOFs (ux, uz, ry) and the out-of-plane ones (uy, rx, rz)
(:func:`pem.bridge_fe.plane_partitions`).  In plane a neighbour is reached through the bearings'
vertical DOF alone (each span slides on one of its two piers, and its axial motion is not its
bending), so one wave each way; out of plane through their lateral and torsional DOFs, so two
(tests/test_chain_waves.py).

The cell is the finite-element model itself (every element mode, not only those below the
modal cut-off): (C.2) is read at the middle pier of two spans between two end piers.  A pass band
narrower than the default grid's spacing (about 1.2 % of the frequency) can slip between its
points, but such a band carries its waves slowly (v_g of the order of its width), so that by
(C.4) its attenuation is far above a wide band's.

What it says of a window
------------------------
A window (:mod:`pem.viaduct`) ends on a pier where the viaduct goes on, and the wave the train
sends along the piers comes back from that end: w = ``bridge.window_spans`` spans out and w back
from the spans under the train, diminished on the way by the factor

    r(w) = exp(−2 α_min w),                                                        (C.5)

α_min the least attenuation of a plane's waves over the frequencies the model holds (up to
``mode_cutoff``), and by what the end reflects (under a harmonic load at a pier, the error of a
chain cut w spans on each side falls by r(1) for each span added on each side,
tests/test_chain_waves.py).  A window whose r(w) is not small reads those waves otherwise than
the viaduct; where r(w) is negligible, no wave of that plane returns.  r(w)
says where a window can be trusted, not by how much it errs: that depends on the share of an
output the waves carry and on the end's reflection (docs/error_estimate.md measures both
together).  The reach 1/α_min is the number of spans over which the least attenuated wave falls
by e.  Which outputs the waves carry depends on the plane: the out-of-plane waves the lateral and
torsional motion of the deck, and through the track's eccentricity the deck's vertical
acceleration under the track; the in-plane waves its vertical motion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd
import scipy.linalg as sla
from scipy.optimize import minimize_scalar

from .bridge_fe import BridgeParameters, SpanSection, build_fe, plane_partitions, rayleigh_coefficients

__all__ = ["ChainCell", "ChainWaves", "PLANES", "chain_waves"]

#: The planes of the waves: in-plane (ux, uz, ry) and out-of-plane (uy, rx, rz).
PLANES = ("in-plane", "out-of-plane")
_PARTITION = {"in-plane": "in", "out-of-plane": "out"}

#: The attenuations of a wave's pair λ, 1/λ agree to this (relative, or absolute below 1 Np):
#: the eigensolver resolves the pairs of the paper's and of stiff piers to 2e-6 or better (up to
#: 22 Np per span), while the rounding's unpaired 0 and ∞ lie 5e-3 or more apart.
PAIRED = 1e-4

#: A local least of the grid within this factor of the grid's least is refined: a band's
#: least moves between grid points by far less.
CONTENDER = 1.5

#: Grid of the default frequencies: from this (Hz) to the modal cut-off, log-spaced.
LOWEST_FREQUENCY = 0.1
GRID_POINTS = 600


@dataclass(frozen=True)
class ChainWaves:
    """The free waves of a viaduct's chain of piers (module docstring), per frequency and plane.

    ``attenuation[k, j]`` holds the three attenuations α (nepers per span, ascending; inf where
    the plane has fewer waves, module docstring) of plane ``PLANES[j]`` at ``frequencies_hz[k]``,
    and ``phase`` the phases per span |θ| (rad) of the same waves.  ``least[plane]`` is (α_min, f): the least
    attenuation of the plane over the frequencies, refined between the grid's points, and where it
    is (Hz).  ``damped`` says whether the model's Rayleigh damping is in (C.1)."""

    frequencies_hz: np.ndarray
    attenuation: np.ndarray
    phase: np.ndarray
    least: dict
    damped: bool = True

    def reach(self, plane: str) -> float:
        """1 / α_min, spans: over how many spans the plane's least attenuated wave falls by e."""
        alpha = self.least[_plane(plane)][0]
        return math.inf if alpha == 0 else 1.0 / alpha

    def returned(self, plane: str, window_spans) -> np.ndarray:
        """r(w) of Eq. (C.5): the factor by which the plane's least attenuated wave is diminished
        on its way to a window's end ``window_spans`` spans beyond the spans under the train and
        back."""
        return np.exp(-2.0 * self.least[_plane(plane)][0] * np.asarray(window_spans, dtype=float))

    def window_spans_for(self, plane: str, share: float) -> int | float:
        """The least ``bridge.window_spans`` w whose r(w) (Eq. (C.5)) is at most ``share`` (inf
        for an unattenuated wave)."""
        if not 0.0 < share < 1.0:
            raise ValueError(f"share = {share!r}: must be in (0, 1)")
        alpha = self.least[_plane(plane)][0]
        return math.inf if alpha == 0 else max(0, math.ceil(math.log(1.0 / share) / (2.0 * alpha)))

    def to_dataframe(self) -> pd.DataFrame:
        """One row per frequency, plane and wave: frequency_hz, plane, wave (1, 2, 3 by
        attenuation), attenuation_per_span (nepers) and phase_per_span (rad)."""
        n_f, n_p, n_w = self.attenuation.shape
        f, j, w = np.meshgrid(self.frequencies_hz, np.arange(n_p), np.arange(n_w), indexing="ij")
        return pd.DataFrame({"frequency_hz": f.ravel(), "plane": np.array(PLANES)[j.ravel()],
                             "wave": w.ravel() + 1, "attenuation_per_span": self.attenuation.ravel(),
                             "phase_per_span": self.phase.ravel()})


def _plane(plane: str) -> str:
    if plane not in PLANES:
        raise ValueError(f"plane = {plane!r}: must be one of {', '.join(PLANES)}")
    return plane


class ChainCell:
    """The blocks A, B, C of Eq. (C.2) at any frequency, per plane, from the model of two spans
    between two end piers (its middle pier is a viaduct's).

    The interior (every DOF but the pier tops') is condensed through its own modes, K_ii Ψ =
    M_ii Ψ Ω², Ψᵀ M_ii Ψ = I: with the proportional damping of (C.1) its dynamic stiffness is
    diagonal in them, D_ii⁻¹ = Ψ diag(1 / ((1 + i ω a1) Ω_k² − ω² + i ω a0)) Ψᵀ, exactly, so the
    condensation D_tt − D_ti D_ii⁻¹ D_it takes a few products per frequency."""

    def __init__(self, parameters: BridgeParameters, section: SpanSection, damped: bool):
        if parameters.girders or (parameters.span_lengths and len(set(parameters.span_lengths)) > 1):
            raise ValueError("the chain of piers needs equal simply supported spans")
        p = replace(parameters, n_spans=2, span_lengths=(), girders=(), end_piers=(True, True))
        fe = build_fe(p, section)
        self.a0, self.a1 = rayleigh_coefficients(p.damping_ratio, *p.rayleigh_frequencies) if damped else (0.0, 0.0)
        reduced = -np.ones(fe.n_full, dtype=int)
        reduced[fe.master_dofs] = np.arange(fe.master_dofs.size)
        tops = sorted((int(nodes[-1]) for nodes in fe.pier_nodes), key=lambda n: fe.nodes[n, 0])
        every_top = np.array([reduced[6 * t + d] for t in tops for d in range(6)])  # pier-major
        partitions = plane_partitions(fe)

        def block(A, rows, cols):
            return A[rows][:, cols].toarray()

        self.planes = {}
        for plane in PLANES:
            dofs = partitions[_PARTITION[plane]]
            top = every_top[np.isin(every_top, dofs)]  # the plane's 3 DOFs of each of the 3 piers
            mid = top[3:6]
            interior = np.setdiff1d(dofs, top)
            omega2, psi = sla.eigh(block(fe.K, interior, interior), block(fe.M, interior, interior))
            self.planes[plane] = dict(
                Ktt=block(fe.K, mid, top), Mtt=block(fe.M, mid, top), omega2=omega2,
                Kmid=block(fe.K, mid, interior) @ psi, Mmid=block(fe.M, mid, interior) @ psi,
                Kall=block(fe.K, top, interior) @ psi, Mall=block(fe.M, top, interior) @ psi)

    def blocks(self, plane: str, f_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C) of Eq. (C.2) for ``plane`` at ``f_hz``, 3 × 3 each."""
        c = self.planes[plane]
        w = 2.0 * math.pi * float(f_hz)
        k, m = 1.0 + 1j * w * self.a1, w * w - 1j * w * self.a0
        d = k * c["omega2"] - m
        Dc = k * c["Ktt"] - m * c["Mtt"] - ((k * c["Kmid"] - m * c["Mmid"]) / d) @ (k * c["Kall"] - m * c["Mall"]).T
        return Dc[:, 0:3], Dc[:, 3:6], Dc[:, 6:9]

    def waves(self, plane: str, f_hz: float) -> tuple[np.ndarray, np.ndarray]:
        """The six eigenvalues λ of Eq. (C.3) (the waves' reciprocal pairs, and 0 and ∞ as near
        as the rounding comes for the DOFs no neighbour reaches) and their eigenvectors φ
        (columns)."""
        A, B, C = self.blocks(plane, f_hz)
        # the DOFs' units differ (m, rad): scaled by |B_ii|^-1/2, which leaves λ as it is
        b = np.abs(np.diag(B))
        s = 1.0 / np.sqrt(np.where(b > 0, b, 1.0))
        A, B, C = (s[:, None] * X * s[None, :] for X in (A, B, C))
        Z, I = np.zeros((3, 3)), np.eye(3)
        lam, V = sla.eig(np.block([[Z, I], [-A, -B]]), np.block([[I, Z], [Z, C]]))
        return lam, s[:, None] * V[:3]

    def attenuations(self, plane: str, f_hz: float) -> tuple[np.ndarray, np.ndarray]:
        """The attenuations of the plane's waves and their phases, three each (ascending; inf
        beyond the plane's waves).  A wave is a pair λ, 1/λ that the eigensolver resolves, the two
        attenuations equal to :data:`PAIRED`; the unpaired eigenvalues are the 0 and ∞ of the
        DOFs no neighbour reaches."""
        lam = self.waves(plane, f_hz)[0]
        finite = np.isfinite(lam) & (lam != 0)
        alpha = np.abs(np.log(np.abs(lam[finite])))
        theta = np.abs(np.angle(lam[finite]))
        order = np.argsort(alpha, kind="stable")
        alpha, theta = alpha[order], theta[order]
        out_a, out_t = np.full(3, np.inf), np.zeros(3)
        k = n = 0
        while k + 1 < alpha.size and n < 3:
            if alpha[k + 1] - alpha[k] <= PAIRED * max(alpha[k + 1], 1.0):
                out_a[n], out_t[n] = alpha[k], theta[k]
                n, k = n + 1, k + 2
            else:
                k += 1
        return out_a, out_t


def chain_waves(parameters: BridgeParameters, section: SpanSection, frequencies_hz=None,
                damped: bool = True) -> ChainWaves:
    """The free waves of a viaduct's chain of spans and piers (module docstring, Eqs. (C.1)–(C.3)).

    Parameters
    ----------
    parameters : pem.bridge_fe.BridgeParameters
        The viaduct: its equal simply supported spans, piers, bearings and damping (its span
        count is not used: the chain is read from two spans).
    section : pem.bridge_fe.SpanSection
        The span section, e.g. a calibrated bridge's ``section``.
    frequencies_hz : array_like, optional
        Increasing frequencies, Hz; by default :data:`GRID_POINTS` log-spaced from
        :data:`LOWEST_FREQUENCY` to ``parameters.mode_cutoff``.
    damped : bool
        With the model's Rayleigh damping in (C.1) (default), or without it.

    Returns
    -------
    ChainWaves
        The attenuations and phases per frequency, plane and wave, and each plane's least
        attenuation: the least of the grid's local leasts within :data:`CONTENDER` times its
        least, each refined between its grid neighbours (bounded scalar minimisation).
    """
    cell = ChainCell(parameters, section, damped)
    f = (np.geomspace(LOWEST_FREQUENCY, parameters.mode_cutoff, GRID_POINTS) if frequencies_hz is None
         else np.asarray(frequencies_hz, dtype=float).ravel())
    if f.size == 0 or not np.all(f > 0) or not np.all(np.diff(f) > 0):
        raise ValueError("frequencies_hz must be positive and increasing")
    alpha = np.empty((f.size, len(PLANES), 3))
    theta = np.empty_like(alpha)
    least = {}
    for j, plane in enumerate(PLANES):
        for k, fk in enumerate(f):
            alpha[k, j], theta[k, j] = cell.attenuations(plane, fk)
        a = alpha[:, j, 0]
        k0 = int(np.argmin(a))
        best = (float(a[k0]), float(f[k0]))
        inner = np.arange(1, f.size - 1)
        local = (a[inner] <= a[inner - 1]) & (a[inner] <= a[inner + 1]) & (a[inner] <= CONTENDER * a[k0])
        for k in inner[local]:
            res = minimize_scalar(_least_of(cell, plane), bounds=(f[k - 1], f[k + 1]), method="bounded",
                                  options={"xatol": 1e-6 * f[k]})
            if res.fun < best[0]:
                best = (float(res.fun), float(res.x))
        least[plane] = best
    return ChainWaves(frequencies_hz=f, attenuation=alpha, phase=theta, least=least, damped=damped)


def _least_of(cell: ChainCell, plane: str):
    """The least attenuation of ``plane`` as a function of the frequency (Hz)."""
    return lambda f_hz: cell.attenuations(plane, f_hz)[0][0]
