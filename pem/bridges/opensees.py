r"""A modal file from a user's OpenSeesPy model (the optional extra ``pemvbi[opensees]``).

The user's script builds the bridge in OpenSeesPy's domain (SI units, x along the track, z up)
and names its deck nodes: one list of node tags per girder (deck piece), in order along the
track, on the section centre line. :func:`modes_of_model` solves the eigenproblem of the model
as it stands (``eigen('-genBandArpack', n)``, whose eigenvectors OpenSees returns
mass-normalised, phi^T M phi = 1, also with consistent element masses) and reads the six components of every mode at the deck nodes
(``nodeEigenvector``: ux, uy, uz, rx, ry, rz, the signs of :mod:`pem.deck_line`). The modes'
damping ratios are the user's: one ratio for every mode, or Rayleigh damping

    zeta_i = a0 / (2 omega_i) + a1 omega_i / 2,   a0 = 2 zeta w1 w2 / (w1 + w2),
    a1 = 2 zeta / (w1 + w2),

with zeta at the two frequencies f1, f2 (w = 2 pi f). :func:`modal_file_from_script` runs a
script (:func:`runpy.run_path`), which defines ``DECK_NODES`` and ``BEARINGS`` (x of the two
bearings of each span) unless they are given, and optionally ``RAIL_NODES``: nodes at the rail
top, one for each deck node in the same order, whose lateral displacement becomes the file's
``uy_rail`` (a model whose rails are not rigidly on the section); then it writes the modal file
(:mod:`pem.bridges.modal_file`). OpenSeesPy needs the system's BLAS and LAPACK libraries
(Debian: ``libblas3``, ``liblapack3``).
"""

from __future__ import annotations

import hashlib
import math
import os
import runpy
from pathlib import Path

import numpy as np

from ..bridge_fe import rayleigh_coefficients
from ..case import CaseError
from .modal_file import bridge_from_dataset, dataset_of_arrays
from ..io import atomic_save_netcdf

__all__ = ["rayleigh_ratios", "modes_of_model", "rail_lateral_of_model", "modal_file_from_script"]


def rayleigh_ratios(frequencies_hz, damping_ratio: float, f1: float, f2: float) -> np.ndarray:
    """Rayleigh damping ratios zeta_i of modes at ``frequencies_hz`` with ``damping_ratio`` at the
    frequencies ``f1`` and ``f2`` (Hz; module docstring)."""
    a0, a1 = rayleigh_coefficients(damping_ratio, f1, f2)
    w = 2 * math.pi * np.asarray(frequencies_hz, float)
    return a0 / (2 * w) + a1 * w / 2


def _ops():
    try:
        import openseespy.opensees as ops  # the optional extra, imported where it is used
    except Exception as exc:  # ImportError, or openseespy's RuntimeError without BLAS/LAPACK
        raise CaseError(f"openseespy cannot be imported ({exc}): install pemvbi[opensees], and on Debian the "
                        "packages libblas3 and liblapack3") from None
    return ops


def modes_of_model(deck_nodes, n_modes: int):
    """Frequencies (Hz) and the deck nodes' stations of the model in OpenSeesPy's domain.

    Parameters
    ----------
    deck_nodes : sequence of sequences of int
        Node tags of each girder, in order along the track.
    n_modes : int
        How many of the lowest modes to solve for.

    Returns
    -------
    frequency : ndarray (n_modes,)
    x : ndarray (n_stations,)
        The deck nodes' x (m).
    piece : ndarray (n_stations,)
    shapes : ndarray (n_stations, 6, n_modes)
        ux, uy, uz (m kg^-1/2), rx, ry, rz (rad kg^-1/2) of each mode at each deck node.
    """
    ops = _ops()
    tags = [int(t) for nodes in deck_nodes for t in nodes]
    piece = np.concatenate([np.full(len(nodes), k) for k, nodes in enumerate(deck_nodes)])
    known = set(ops.getNodeTags())
    missing = [t for t in tags if t not in known]
    if missing:
        raise CaseError(f"deck node {missing[0]}: not a node of the OpenSees model")
    lam = np.asarray(ops.eigen("-genBandArpack", int(n_modes)), float)
    if lam.size < n_modes or np.any(lam <= 0):
        raise CaseError(f"OpenSees eigen({n_modes}): {lam.size} modes, {int(np.sum(lam <= 0))} not positive; the "
                        "model must be supported (no rigid-body motion) and have at least that many DOFs")
    x = np.array([ops.nodeCoord(t)[0] for t in tags])
    shapes = np.array([[ops.nodeEigenvector(t, m + 1) for m in range(lam.size)] for t in tags])  # (station, mode, 6)
    if shapes.shape[-1] != 6:
        raise CaseError(f"the OpenSees model has {shapes.shape[-1]} DOFs per node: must be a 3-D model of 6")
    return np.sqrt(lam) / (2 * math.pi), x, piece, shapes.transpose(0, 2, 1)


def rail_lateral_of_model(rail_nodes, n_modes: int) -> np.ndarray:
    """(n_stations, n_modes) lateral displacement uy (m kg^-1/2) of the first ``n_modes`` modes
    (solved by :func:`modes_of_model`) at the rail nodes, one list of node tags per girder."""
    ops = _ops()
    tags = [int(t) for nodes in rail_nodes for t in nodes]
    known = set(ops.getNodeTags())
    missing = [t for t in tags if t not in known]
    if missing:
        raise CaseError(f"rail node {missing[0]}: not a node of the OpenSees model")
    return np.array([[ops.nodeEigenvector(t, m + 1, 2) for m in range(int(n_modes))] for t in tags])


def modal_file_from_script(script, out_path, *, n_modes: int = 200, damping_ratio: float = 0.01,
                           rayleigh_frequencies: tuple[float, float] | None = None, deck_nodes=None,
                           bearings=None, name: str | None = None) -> Path:
    """Run the OpenSeesPy ``script`` and write the modal file of the model it builds.

    Parameters
    ----------
    script : path
        A Python script that builds the model in OpenSeesPy's domain and, unless the arguments
        give them, defines ``DECK_NODES`` and ``BEARINGS``.
    out_path : path
        The modal file to write (atomically).
    n_modes : int
        The lowest modes to keep (a case's ``bridge.mode_cutoff`` keeps those below it).
    damping_ratio : float
        Every mode's damping ratio, or with ``rayleigh_frequencies`` (Hz) Rayleigh damping of that
        ratio at the two frequencies.
    deck_nodes, bearings
        The girders' node tags and the spans' bearings (x, m); default the script's.
    name : str
        The bridge's name (default the script's file name).

    Returns
    -------
    pathlib.Path
        ``out_path``.
    """
    script = Path(script)
    if not script.is_file():
        raise CaseError(f"OpenSees script {os.fspath(script)!r}: file not found")
    try:
        namespace = runpy.run_path(str(script), run_name="__pemvbi_opensees__")
    except Exception as exc:  # the user's script failed: one line, as any bad input
        raise CaseError(f"OpenSees script {os.fspath(script)!r}: {type(exc).__name__}: {exc}") from None
    deck_nodes = namespace.get("DECK_NODES") if deck_nodes is None else deck_nodes
    bearings = namespace.get("BEARINGS") if bearings is None else bearings
    if deck_nodes is None or bearings is None:
        raise CaseError(f"OpenSees script {os.fspath(script)!r}: defines no DECK_NODES or no BEARINGS; give "
                        "--deck-nodes and --bearings")
    f, x, piece, shapes = modes_of_model(deck_nodes, n_modes)
    rail_nodes = namespace.get("RAIL_NODES")
    rail = None
    if rail_nodes is not None:
        if [len(r) for r in rail_nodes] != [len(d) for d in deck_nodes]:
            raise CaseError(f"OpenSees script {os.fspath(script)!r}: RAIL_NODES must have one node for each of "
                            "DECK_NODES, girder by girder")
        rail = rail_lateral_of_model(rail_nodes, len(f))
    zeta = (np.full(f.shape, float(damping_ratio)) if rayleigh_frequencies is None
            else rayleigh_ratios(f, damping_ratio, *rayleigh_frequencies))
    ds = dataset_of_arrays(frequency=f, damping_ratio=zeta, x=x, piece=piece, shapes=shapes,
                           bearings=np.asarray(bearings, float).reshape(-1, 2), name=name or script.stem,
                           source=f"OpenSeesPy script {script.name}",
                           source_hash=hashlib.sha256(script.read_bytes()).hexdigest()[:16], rail=rail)
    try:  # the file must be one that the reader takes
        bridge_from_dataset(ds, eccentricity=0.0, track_height=0.0)
    except CaseError as exc:
        raise CaseError(f"the modes of OpenSees script {os.fspath(script)!r} make no valid modal file: {exc}") from None
    return atomic_save_netcdf(out_path, ds)
