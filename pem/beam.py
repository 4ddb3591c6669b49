"""3D Euler–Bernoulli beam element (12 DOFs) for the bridge model of pemvbi.

Units: SI (m, kg, s, N, rad).  Local axes: x' along the element from node i to node j,
y' and z' the principal axes of the section.  Nodal DOFs, in this order at each node:

    u (along x'), v (along y'), w (along z'), θx (torsion), θy, θz      -> 12 DOFs [node i, node j]

Right-handed small rotations: the displacement of a section point at offset r from the centroid is
u + θ × r.  For an Euler–Bernoulli beam this gives the sign conventions

    dw/dx = −θy      (bending in the x'–z' plane, about y', stiffness EI_y)
    dv/dx = +θz      (bending in the x'–y' plane, about z', stiffness EI_z)

For a span element (along global x, y' = global y, z' = global z) bending about y' is the
*vertical* bending and bending about z' the *lateral* bending.

Stiffness (Przemieniecki, "Theory of Matrix Structural Analysis", McGraw-Hill 1968, Ch. 5,
stiffness of the 3D beam element; also Cook, Malkus, Plesha & Witt, "Concepts and Applications of
Finite Element Analysis", 4th ed., Wiley 2002), L = element length::

    axial    (u_i, u_j):            EA/L · [[1, −1], [−1, 1]]
    torsion  (θx_i, θx_j):          GJ/L · [[1, −1], [−1, 1]]
    bending about z' (v_i, θz_i, v_j, θz_j):
        EI_z/L³ · [[ 12,   6L,  −12,   6L ],
                   [ 6L,  4L²,  −6L,  2L² ],
                   [−12,  −6L,   12,  −6L ],
                   [ 6L,  2L²,  −6L,  4L² ]]
    bending about y' (w_i, θy_i, w_j, θy_j): the same matrix with EI_y and the sign of every
        w–θ coupling term reversed (because dw/dx = −θy).

Consistent mass (Przemieniecki 1968, Ch. 11, inertia properties of the beam element; Cook et al.
2002), m = mass per length,
I_m = torsional mass moment of inertia per length (kg m²/m)::

    axial    (u_i, u_j):            mL/6 · [[2, 1], [1, 2]]
    torsion  (θx_i, θx_j):          I_m L/6 · [[2, 1], [1, 2]]
    transverse (v_i, θz_i, v_j, θz_j):
        mL/420 · [[ 156,   22L,   54,  −13L ],
                  [ 22L,   4L²,  13L,  −3L² ],
                  [  54,   13L,  156,  −22L ],
                  [−13L,  −3L², −22L,   4L² ]]
    transverse (w_i, θy_i, w_j, θy_j): the same with the w–θ coupling signs reversed.

Assumptions: Euler–Bernoulli kinematics (no shear deformation), rotary inertia of bending
neglected, uniform section, shear centre = centroid (no coupling of torsion and bending),
principal axes y', z'.

Rotation to global axes: with R the 3×3 matrix whose rows are the local unit vectors x', y', z'
expressed in global coordinates, u_local = Λ u_global with Λ = blockdiag(R, R, R, R), and
K_global = Λᵀ K_local Λ (same for M).  Choice of y': y' = ẑ × x' / |ẑ × x'| for elements not
parallel to global z (an element along global x gets y' = ŷ, z' = ẑ: R = I); for an element along
global z (a pier, from base to top) y' = ŷ and z' = x' × y' = −x̂.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "COMPONENTS",
    "local_stiffness",
    "local_mass",
    "local_stiffness_components",
    "local_axes",
    "transformation",
    "to_global",
    "element_matrices",
]

#: Names of the stiffness components returned by :func:`local_stiffness_components`.
#: "vertical" is bending about local y' (w, θy), "lateral" bending about local z' (v, θz).
COMPONENTS = ("axial", "torsion", "vertical", "lateral")

# local DOF indices
_U = (0, 6)
_TX = (3, 9)
_W_TY = (2, 4, 8, 10)   # w_i, θy_i, w_j, θy_j
_V_TZ = (1, 5, 7, 11)   # v_i, θz_i, v_j, θz_j


def _bending_stiffness(L: float, EI: float) -> np.ndarray:
    """4×4 bending stiffness in (v_i, θz_i, v_j, θz_j), i.e. the dv/dx = +θ convention."""
    return EI / L**3 * np.array([
        [12.0, 6.0 * L, -12.0, 6.0 * L],
        [6.0 * L, 4.0 * L**2, -6.0 * L, 2.0 * L**2],
        [-12.0, -6.0 * L, 12.0, -6.0 * L],
        [6.0 * L, 2.0 * L**2, -6.0 * L, 4.0 * L**2],
    ])


def _bending_mass(L: float, m: float) -> np.ndarray:
    """4×4 consistent transverse mass in (v_i, θz_i, v_j, θz_j)."""
    return m * L / 420.0 * np.array([
        [156.0, 22.0 * L, 54.0, -13.0 * L],
        [22.0 * L, 4.0 * L**2, 13.0 * L, -3.0 * L**2],
        [54.0, 13.0 * L, 156.0, -22.0 * L],
        [-13.0 * L, -3.0 * L**2, -22.0 * L, 4.0 * L**2],
    ])


# sign flip for the x'-z' plane: θy = −dw/dx
_FLIP = np.diag([1.0, -1.0, 1.0, -1.0])


def _place(target: np.ndarray, block: np.ndarray, idx) -> None:
    ix = np.asarray(idx)
    target[np.ix_(ix, ix)] += block


def local_stiffness_components(L: float, EA: float, GJ: float, EI_y: float, EI_z: float
                               ) -> dict[str, np.ndarray]:
    """Local 12×12 stiffness split into its four parts (they sum to :func:`local_stiffness`).

    Keys (see :data:`COMPONENTS`): "axial" (EA), "torsion" (GJ), "vertical" (bending about y',
    EI_y, DOFs w, θy) and "lateral" (bending about z', EI_z, DOFs v, θz).  The strain energy of
    a component for a nodal displacement vector d is ½ dᵀ K_c d.
    """
    if L <= 0.0:
        raise ValueError("element length must be positive")
    bar = np.array([[1.0, -1.0], [-1.0, 1.0]])
    out = {c: np.zeros((12, 12)) for c in COMPONENTS}
    _place(out["axial"], EA / L * bar, _U)
    _place(out["torsion"], GJ / L * bar, _TX)
    _place(out["vertical"], _FLIP @ _bending_stiffness(L, EI_y) @ _FLIP, _W_TY)
    _place(out["lateral"], _bending_stiffness(L, EI_z), _V_TZ)
    return out


def local_stiffness(L: float, EA: float, GJ: float, EI_y: float, EI_z: float) -> np.ndarray:
    """Local 12×12 stiffness matrix of the 3D Euler–Bernoulli beam (Przemieniecki 1968, Ch. 5)."""
    return sum(local_stiffness_components(L, EA, GJ, EI_y, EI_z).values())


def local_mass(L: float, m: float, I_m: float) -> np.ndarray:
    """Local 12×12 consistent mass matrix: translational mass m (kg/m) in all three directions,
    torsional mass moment I_m (kg m²/m) for θx, no rotary inertia of bending."""
    if L <= 0.0:
        raise ValueError("element length must be positive")
    bar = np.array([[2.0, 1.0], [1.0, 2.0]]) / 6.0
    M = np.zeros((12, 12))
    _place(M, m * L * bar, _U)
    _place(M, I_m * L * bar, _TX)
    _place(M, _FLIP @ _bending_mass(L, m) @ _FLIP, _W_TY)
    _place(M, _bending_mass(L, m), _V_TZ)
    return M


def local_axes(xi, xj) -> np.ndarray:
    """3×3 matrix R whose rows are the local unit vectors x', y', z' in global coordinates.

    x' = (xj − xi)/|xj − xi|; y' = ẑ × x' normalised, or ŷ if the element is parallel to ẑ;
    z' = x' × y'.  Along global x: R = I.  Along global +z: x' = ẑ, y' = ŷ, z' = −x̂.
    """
    d = np.asarray(xj, float) - np.asarray(xi, float)
    length = np.linalg.norm(d)
    if length <= 0.0:
        raise ValueError("coincident element nodes")
    ex = d / length
    ey = np.cross([0.0, 0.0, 1.0], ex)
    n = np.linalg.norm(ey)
    if n < 1e-9:
        ey = np.array([0.0, 1.0, 0.0])
    else:
        ey = ey / n
    ez = np.cross(ex, ey)
    return np.vstack([ex, ey, ez])


def transformation(R: np.ndarray) -> np.ndarray:
    """12×12 Λ = blockdiag(R, R, R, R): u_local = Λ u_global."""
    Lam = np.zeros((12, 12))
    for b in range(4):
        Lam[3 * b:3 * b + 3, 3 * b:3 * b + 3] = R
    return Lam


def to_global(A_local: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Λᵀ A Λ."""
    Lam = transformation(R)
    return Lam.T @ A_local @ Lam


def element_matrices(xi, xj, EA: float, GJ: float, EI_y: float, EI_z: float, m: float, I_m: float
                     ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Global (K, M, K_components) of the element between points xi and xj (global coordinates)."""
    R = local_axes(xi, xj)
    L = float(np.linalg.norm(np.asarray(xj, float) - np.asarray(xi, float)))
    comps = {c: to_global(Kc, R) for c, Kc in local_stiffness_components(L, EA, GJ, EI_y, EI_z).items()}
    K = sum(comps.values())
    M = to_global(local_mass(L, m, I_m), R)
    return K, M, comps
