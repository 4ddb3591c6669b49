"""Rigid-body railway car: car body, two bogies, four wheelsets.

Zhang et al. (2021), Table 2 (parameters) and Eqs. (3)-(8), (15)-(21) (coupling);
model conventions of docs/paper_corrections.md, section 3.

Bodies and degrees of freedom
-----------------------------
Axes: x forward, y to the left, z up. Each rigid body ``b`` (car body, front bogie, rear
bogie) has five DOFs measured from static equilibrium,

    q_b = [y, z, r_x, r_y, r_z]      (m, m, rad, rad, rad)

(lateral, vertical, roll, pitch, yaw; no longitudinal DOF: the speed V is constant).
A point at offset r = (a, b, c) from the body's centre of mass moves by u = u_cm + theta x r:

    u_x =           c r_y - b r_z
    u_y = y - c r_x       + a r_z
    u_z = z + b r_x - a r_y                                                    (V.1)

Wheelsets follow the rail vertically and in roll (assumption A2): their vertical
displacement and roll are *prescribed*, z_w = z_rail + delta, r_x,w = r_x,rail + beta.
Their lateral displacement y_w is a DOF, coupled to the rail by creep damping (A3): the
lateral force of the rail on each wheel is

    Q = c_c (y_rail' + eps' - y_w'),   c_c = f22 / V                             (V.2)

(Eq. (15) with the alignment term of Eq. (7); f22 the lateral Kalker coefficient).
Wheelset pitch and yaw are not modelled (zero).

Each car therefore has 19 free DOFs (3 x 5 body DOFs + 4 wheelset lateral DOFs) and, per
wheelset, three prescribed "contact" coordinates ``[z_w, r_x,w, y_rail]``. This module builds
the car's *extended* mass, damping and stiffness matrices over [free | prescribed]
(19 + 12 coordinates). They are constant in time: the time variance of the coupled
system lives only in the map from bridge modes to the prescribed coordinates
(:mod:`pem.system`).

Suspension
----------
Every spring/damper acts in one global direction d between a point of body A and a point
of body B; its elongation is e = d . (u_B - u_A) = L . X, and it adds k L L^T to K and
c L L^T to C. The primary suspension has one spring per axle box (two per wheelset) in
x, y, z; the secondary one per side of each bogie, in x, y, z (the Table 2 values are per
side: docs/paper_corrections.md, section 3). Geometry (Table 2): wheelsets at +-d1 from the bogie centre,
bogies at +-l2 from the car centre, springs at +-b1, +-b2 laterally; the secondary
suspension is ``car_body_cg_to_secondary`` below the car body's centre of mass and
``secondary_to_bogie_cg`` above the bogie's; the primary suspension is
``bogie_cg_to_primary`` below the bogie's centre of mass and ``primary_above_axle``
above the axle.

Contact forces
--------------
With X the extended coordinates from static equilibrium, the generalized contact forces
on the prescribed coordinates of a wheelset are

    lambda = lambda_0 + (M_e X'' + C_e X' + K_e X)_p                              (V.3)

with lambda_0 the static reaction. Per wheelset lambda = [P_L + P_R, (g0/2)(P_L - P_R), 2Q],
so (Eqs. (19)-(21), with the velocities of docs/paper_corrections.md, section 1)

    P_L = lambda_z / 2 + lambda_rx / g0,   P_R = lambda_z / 2 - lambda_rx / g0,   Q = lambda_y / 2.

The moment r0*Q of the lateral contact forces about the axle is neglected, as in Eqs. (20)-(21).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import scipy.linalg as sla

__all__ = [
    "VehicleParameters",
    "VehicleUnit",
    "car_unit",
    "moving_load_unit",
    "point_map",
    "BODY_DOFS",
    "CONTACT_COMPONENTS",
    "vehicle_modes",
]

BODY_DOFS = ("y", "z", "rx", "ry", "rz")
#: Order of the three prescribed contact coordinates of each wheelset.
CONTACT_COMPONENTS = ("z", "rx", "y_rail")


@dataclass(frozen=True)
class VehicleParameters:
    """Parameters of one car (Zhang et al. (2021), Table 2); SI units, see ``paper.toml``."""

    car_body_mass: float = 40000.0
    car_body_roll_inertia: float = 1.0e5
    car_body_pitch_inertia: float = 2.0e6
    car_body_yaw_inertia: float = 2.0e6
    bogie_mass: float = 3000.0
    bogie_roll_inertia: float = 3000.0
    bogie_pitch_inertia: float = 3000.0
    bogie_yaw_inertia: float = 3000.0
    wheelset_mass: float = 2000.0
    wheelset_roll_inertia: float = 1000.0
    wheel_radius: float = 0.43
    half_wheelbase: float = 1.25
    half_bogie_spacing: float = 8.75
    half_primary_spacing: float = 1.0
    half_secondary_spacing: float = 1.0
    car_body_cg_to_secondary: float = 0.80
    secondary_to_bogie_cg: float = 0.20
    bogie_cg_to_primary: float = 0.10
    primary_above_axle: float = 0.0
    primary_stiffness_x: float = 1.0e6
    primary_stiffness_y: float = 1.0e6
    primary_stiffness_z: float = 1.0e6
    primary_damping_x: float = 1.0e3
    primary_damping_y: float = 1.0e3
    primary_damping_z: float = 2.0e4
    secondary_stiffness_x: float = 2.0e5
    secondary_stiffness_y: float = 2.0e5
    secondary_stiffness_z: float = 2.0e5
    secondary_damping_x: float = 6.0e4
    secondary_damping_y: float = 6.0e4
    secondary_damping_z: float = 1.0e4
    contact_spacing: float = 1.5
    lateral_creep_coefficient: float = 1.0e7

    @classmethod
    def of(cls, values) -> "VehicleParameters":
        """The parameters of a mapping with (at least) every field's key, e.g. a case's ``[vehicle]``
        table or a vehicle type's parameters (:attr:`pem.case.VehicleType.parameters`)."""
        return cls(**{f.name: float(values[f.name]) for f in fields(cls)})

    @classmethod
    def from_case(cls, case: dict) -> "VehicleParameters":
        """The parameters of a case's ``[vehicle]`` table (the short form's car; a mixed consist's
        types: :func:`pem.model.case_vehicle_units`)."""
        return cls.of(case["vehicle"])


@dataclass(frozen=True)
class VehicleUnit:
    """Extended matrices of one vehicle unit (a car, or a set of moving loads).

    Coordinates are ``[free (n_free) | prescribed (3 per axle)]``; the prescribed block of
    axle k is ``[z_w, r_x,w, y_rail]`` at rows ``n_free + 3k .. n_free + 3k + 2``.

    Attributes
    ----------
    M, C, K : (n, n) arrays
        Extended mass (kg, kg m^2), damping (N s/m ...) and stiffness (N/m ...) matrices.
    axle_offsets : (n_axles,) array
        Longitudinal position of each axle relative to the unit's reference point, m,
        positive forward; axles ordered front to rear.
    static_reaction : (3 n_axles,) array
        lambda_0 of Eq. (V.3): static contact forces [N, N m, N] per axle.
    free_labels : tuple of str
        Names of the free coordinates, e.g. ``"body.z"``, ``"bogie1.rx"``, ``"ws3.y"``.
    weight : float
        Total weight of the unit, N.
    """

    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    axle_offsets: np.ndarray
    static_reaction: np.ndarray
    free_labels: tuple[str, ...]
    weight: float
    contact_spacing: float = 1.5

    @property
    def n_free(self) -> int:
        return len(self.free_labels)

    @property
    def n_axles(self) -> int:
        return len(self.axle_offsets)

    @property
    def n_prescribed(self) -> int:
        return 3 * self.n_axles

    def free_index(self, label: str) -> int:
        return self.free_labels.index(label)


def point_map(a: float, b: float, c: float) -> np.ndarray:
    """Map (3, 5) from body DOFs [y, z, rx, ry, rz] to the displacement of point (a, b, c), Eq. (V.1)."""
    return np.array(
        [
            [0.0, 0.0, 0.0, c, -b],
            [1.0, 0.0, -c, 0.0, a],
            [0.0, 1.0, b, -a, 0.0],
        ]
    )


class _Assembler:
    """Accumulates springs and dampers between body points into extended K and C."""

    def __init__(self, n: int):
        self.K = np.zeros((n, n))
        self.C = np.zeros((n, n))
        self.n = n

    def point_rows(self, body_dofs, r) -> np.ndarray:
        """(3, n) map from extended coordinates to the displacement of a body point.

        ``body_dofs`` lists, for [y, z, rx, ry, rz], the extended index or None (held at zero).
        """
        P = np.zeros((3, self.n))
        Pb = point_map(*r)
        for j, idx in enumerate(body_dofs):
            if idx is not None:
                P[:, idx] += Pb[:, j]
        return P

    def link(self, dofs_a, r_a, dofs_b, r_b, stiffness, damping) -> None:
        """Springs (k_x, k_y, k_z) and dampers (c_x, c_y, c_z) from a point of A to a point of B."""
        D = self.point_rows(dofs_b, r_b) - self.point_rows(dofs_a, r_a)
        for i in range(3):
            L = D[i]
            if stiffness[i]:
                self.K += stiffness[i] * np.outer(L, L)
            if damping[i]:
                self.C += damping[i] * np.outer(L, L)


def car_unit(p: VehicleParameters, speed: float, gravity: float = 9.81) -> VehicleUnit:
    """Extended matrices of one car at train speed ``speed`` (m/s; sets c_c = f22/V).

    The unit's reference point is the car body's centre; axles at
    ``+-half_bogie_spacing +- half_wheelbase``, front to rear.
    """
    if speed <= 0:
        raise ValueError(f"speed = {speed}: must be > 0 (m/s)")
    n_free = 15 + 4
    n = n_free + 12
    body = [0, 1, 2, 3, 4]
    bogies = [[5, 6, 7, 8, 9], [10, 11, 12, 13, 14]]
    bogie_x = [p.half_bogie_spacing, -p.half_bogie_spacing]
    axle_x_local = [p.half_wheelbase, -p.half_wheelbase]

    def wheelset_dofs(k):
        z, rx, _ = n_free + 3 * k, n_free + 3 * k + 1, n_free + 3 * k + 2
        return [15 + k, z, rx, None, None]

    asm = _Assembler(n)
    k2 = (p.secondary_stiffness_x, p.secondary_stiffness_y, p.secondary_stiffness_z)
    c2 = (p.secondary_damping_x, p.secondary_damping_y, p.secondary_damping_z)
    k1 = (p.primary_stiffness_x, p.primary_stiffness_y, p.primary_stiffness_z)
    c1 = (p.primary_damping_x, p.primary_damping_y, p.primary_damping_z)
    axle_offsets = []
    for ib, (bdofs, xb) in enumerate(zip(bogies, bogie_x)):
        for side in (1.0, -1.0):
            asm.link(
                body, (xb, side * p.half_secondary_spacing, -p.car_body_cg_to_secondary),
                bdofs, (0.0, side * p.half_secondary_spacing, p.secondary_to_bogie_cg),
                k2, c2,
            )
        for iw, xw in enumerate(axle_x_local):
            k = 2 * ib + iw
            axle_offsets.append(xb + xw)
            for side in (1.0, -1.0):
                asm.link(
                    bdofs, (xw, side * p.half_primary_spacing, -p.bogie_cg_to_primary),
                    wheelset_dofs(k), (0.0, side * p.half_primary_spacing, p.primary_above_axle),
                    k1, c1,
                )
            # creep damper between wheelset lateral DOF and the rail's lateral coordinate (Eq. V.2)
            cc2 = 2.0 * p.lateral_creep_coefficient / speed
            L = np.zeros(n)
            L[15 + k] = -1.0
            L[n_free + 3 * k + 2] = 1.0
            asm.C += cc2 * np.outer(L, L)

    masses = np.zeros(n)
    masses[0:5] = [p.car_body_mass, p.car_body_mass, p.car_body_roll_inertia,
                   p.car_body_pitch_inertia, p.car_body_yaw_inertia]
    for b in bogies:
        masses[b] = [p.bogie_mass, p.bogie_mass, p.bogie_roll_inertia,
                     p.bogie_pitch_inertia, p.bogie_yaw_inertia]
    masses[15:19] = p.wheelset_mass
    for k in range(4):
        masses[n_free + 3 * k] = p.wheelset_mass
        masses[n_free + 3 * k + 1] = p.wheelset_roll_inertia
    M = np.diag(masses)

    labels = tuple(
        [f"body.{d}" for d in BODY_DOFS]
        + [f"bogie1.{d}" for d in BODY_DOFS]
        + [f"bogie2.{d}" for d in BODY_DOFS]
        + [f"ws{k + 1}.y" for k in range(4)]
    )
    # gravity on the vertical coordinates of every body and wheelset
    g_ext = np.zeros(n)
    g_ext[[1, 6, 11]] = -gravity * np.array([p.car_body_mass, p.bogie_mass, p.bogie_mass])
    for k in range(4):
        g_ext[n_free + 3 * k] = -gravity * p.wheelset_mass
    lam0 = _static_reaction(asm.K, g_ext, n_free)
    weight = gravity * (p.car_body_mass + 2 * p.bogie_mass + 4 * p.wheelset_mass)
    return VehicleUnit(M=M, C=asm.C, K=asm.K, axle_offsets=np.array(axle_offsets),
                       static_reaction=lam0, free_labels=labels, weight=weight,
                       contact_spacing=p.contact_spacing)


def _static_reaction(K: np.ndarray, g_ext: np.ndarray, n_free: int) -> np.ndarray:
    """lambda_0 = K_pf x_f0 - g_p with K_ff x_f0 = g_f (prescribed coordinates held at zero).

    K_ff is singular in the lateral drift mode (no lateral stiffness to the rail, A3); gravity
    is orthogonal to it, so the minimum-norm solution is the static deflection.
    """
    Kff = K[:n_free, :n_free]
    xf, *_ = np.linalg.lstsq(Kff, g_ext[:n_free], rcond=None)
    return K[n_free:, :n_free] @ xf - g_ext[n_free:]


def moving_load_unit(loads, offsets) -> VehicleUnit:
    """A unit of massless constant vertical forces (N, downward), for closed-form checks.

    ``offsets`` are the positions of the loads relative to the unit's reference point, m.
    """
    loads = np.asarray(loads, dtype=float)
    n_axles = len(loads)
    n = 3 * n_axles
    lam0 = np.zeros(n)
    lam0[0::3] = loads
    Z = np.zeros((n, n))
    return VehicleUnit(M=Z, C=Z.copy(), K=Z.copy(), axle_offsets=np.asarray(offsets, dtype=float),
                       static_reaction=lam0, free_labels=(), weight=float(loads.sum()))


_DOF_WORDS = {
    "body.y": "car body lateral", "body.z": "car body bounce", "body.rx": "car body roll",
    "body.ry": "car body pitch", "body.rz": "car body yaw",
    "y": "bogie lateral", "z": "bogie bounce", "rx": "bogie roll", "ry": "bogie pitch", "rz": "bogie yaw",
}


def vehicle_modes(unit: VehicleUnit) -> tuple[np.ndarray, tuple[str, ...]]:
    """Undamped natural frequencies (Hz) of one unit on rigid track, with descriptions.

    Each mode is named after the coordinate holding most of its kinetic energy (for example
    "car body bounce", "bogie pitch", "wheelset lateral"). The zero-frequency lateral drift of
    the whole car (no lateral stiffness to the rail, assumption A3) is named as such.
    """
    nf = unit.n_free
    if nf == 0:
        return np.zeros(0), ()
    M, K = unit.M[:nf, :nf], unit.K[:nf, :nf]
    w2, phi = sla.eigh(K, M)
    f = np.sqrt(np.clip(w2, 0.0, None)) / (2 * np.pi)
    energy = (phi * (M @ phi)).T  # kinetic-energy distribution per mode
    names = []
    for i, e in enumerate(energy):
        if f[i] < 1e-6 * max(f.max(), 1.0):
            names.append("rigid lateral drift (no lateral stiffness to the rail, A3)")
            continue
        label = unit.free_labels[int(np.argmax(e))]
        body, _, dof = label.partition(".")
        if body == "body":
            names.append(_DOF_WORDS[label])
        elif body.startswith("bogie"):
            names.append(_DOF_WORDS[dof])
        else:
            names.append("wheelset lateral")
    return f, tuple(names)
