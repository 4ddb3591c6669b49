"""Model summary for ``pemvbi case check``: DOF counts, natural frequencies and track spectra.

It builds everything of the model that the case's values can make fail (the calibrated bridge
modes, the user's PSD tables), so that ``case check`` reports such a failure as ``pemvbi: error``.
"""

from __future__ import annotations

from .chain_waves import PLANES, chain_waves
from .model import case_bridge, case_car, case_vehicle_units, check_case_time_step
from .spectra import TabulatedSpectrum, track_spectra
from .vehicle import vehicle_modes
from .viaduct import Viaduct

__all__ = ["model_summary"]


def model_summary(case: dict) -> list[tuple[str, str]]:
    """Label/value lines: the track spectra, vehicle and bridge DOFs, modes kept, calibrated span
    frequencies, lowest bridge mode, car-body bounce and pitch frequencies.

    Raises :class:`pem.case.CaseError` for a bridge that cannot be calibrated, a PSD table that
    cannot be used or a time step beyond the scheme's step limit
    (:func:`pem.model.check_case_time_step`)."""
    check_case_time_step(case, case_bridge(case))
    lines = []
    for name, spectrum in track_spectra(case, roll=False).items():
        if isinstance(spectrum, TabulatedSpectrum):
            text = (f"table {case['track'][name + '_psd_file']} ({len(spectrum.n)} rows, "
                    f"n = {spectrum.n[0]:g} - {spectrum.n[-1]:g} 1/m)")
        else:
            text = spectrum.name
        lines.append((f"{name.replace('_', '-')} spectrum", text))
    unit = case_car(case)
    n_cars = int(case["train"]["n_cars"])
    lines += [
        ("vehicle DOFs per car", f"{unit.n_free} free (car body, 2 bogies: y z rx ry rz; "
                                 f"4 wheelset y) + {unit.n_prescribed} contact coordinates"),
        ("vehicle DOFs, train", f"{unit.n_free * n_cars}"),
    ]
    for k, (t, u) in enumerate(case_vehicle_units(case), 1):
        f, names = vehicle_modes(u)
        of = f", vehicle type {k} ({t.name})" if "vehicles" in case["train"] else ""
        for wanted in ("car body bounce", "car body pitch", "car body roll"):
            if wanted in names:
                lines.append((wanted + of, f"{f[names.index(wanted)]:.3f} Hz"))
    if case["bridge"]["rigid"]:
        lines.append(("bridge", "rigid track (no bridge DOFs)"))
        lines.append(("system DOFs", f"{unit.n_free * n_cars}"))
        return lines
    bm = case_bridge(case)
    if case["bridge"]["source"] == "modal":
        lines.append(("bridge", f"modal file {case['bridge']['modal_file']} ({bm.name}; {len(bm.deck.x)} "
                                f"stations; content hash {bm.content_hash[:16]})"))
    elif isinstance(bm, Viaduct):
        fe = bm.modes.fe
        lines.append(("viaduct window", f"{bm.n_window} of {bm.n_spans} spans, moving with the train "
                                        f"(bridge.window_spans = {bm.window_spans}); {bm.n_modes} modal coordinates"))
        lines.append(("window FE DOFs", f"{fe.n_reduced} between two piers (after bearing constraints; "
                                        f"{fe.n_full} nodal)"))
        waves = chain_waves(bm.parameters, bm.section)
        lines.append(("chain of piers", "; ".join(
            f"{plane} waves fall by e over {waves.reach(plane):.3g} spans (at {waves.least[plane][1]:.3g} Hz), "
            f"back from the window's ends at r(w) = {100 * float(waves.returned(plane, bm.window_spans)):.2g} %"
            for plane in PLANES) + " (pem.chain_waves)"))
    else:
        fe = bm.fe
        lines.append(("bridge FE DOFs", f"{fe.n_reduced} (after bearing constraints; {fe.n_full} nodal)"))
    lines += [
        ("bridge modes kept", f"{bm.n_modes} below {case['bridge']['mode_cutoff']:g} Hz"),
        ("system DOFs", f"{unit.n_free * n_cars + bm.n_modes}"),
        ("lowest bridge mode", f"{bm.frequencies_hz[0]:.3f} Hz ({bm.descriptions[0]})"),
    ]
    cal = getattr(bm, "calibration", None) or {}
    for cls, fr in (cal.get("calibrated_frequencies") or {}).items():
        note = (cal.get("fallback") or {}).get(cls)
        extra = (f" (assembled model; stiffness calibrated on the {note} instead: the target is "
                 f"out of reach with these piers, see the README's known limitations)") if note else ""
        lines.append((f"first {cls.replace('_', ' ')} mode", f"{fr:.3f} Hz{extra}"))
    return lines
