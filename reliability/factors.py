"""Running-safety factors and their distributions at each time step.

Zhang et al. (2021), Eqs. (22)-(27); the limits of docs/theory.md (Limits). For wheel s (left, right) of
wheelset j, with P_s the vertical and Q the lateral wheel-rail force (N; Q on one wheel, + to the
left, :mod:`pem.outputs`) and P0 the static wheel load:

    derailment coefficient      DR_s = Q / P_s                                  (22)
    wheel unloading rate        OL_s = 1 - P_s / P0                             (23)
    lateral wheel-axle force    FAY  = 2 Q          (one value per wheelset)    (24)

P and Q are Gaussian (linear response to Gaussian irregularity), so

    OL_s ~ N(1 - mu_P / P0, sigma_P / P0),   FAY ~ N(2 mu_Q, 2 sigma_Q),        (25)-(26)

and DR_s has the ratio distribution of correlated normals (Hinkley 1969; Eq. (27) corrected,
:mod:`reliability.distributions`) with rho = cov(P_s, Q) / (sigma_P sigma_Q) from the PEM's
pseudo-responses. Car-body accelerations a_z, a_y are Gaussian too (comfort limits), and so is
the filtered vertical deck acceleration of each span (the deck-acceleration check of EN 1990
A2.4.4.2.1(4)P, :mod:`pem.deck`).

One interface for the family: :class:`FactorDistribution` holds the distribution of one factor
for every wheelset, side and time, and gives ``cdf``, ``sf``, ``ppf`` and ``exceedance`` whatever
the kind (normal or ratio). Where the PEM sigma is zero (e.g. a wheel still at rest) the factor
is a point mass at its mean.

Exceedance of a limit L: P(DR > L or DR < -L) and P(FAY > L or FAY < -L) (both tails, the means
are near zero), P(OL > L) (one tail: unloading), P(|a| > L) for car-body and deck accelerations.

A distribution's rows are wheelsets, cars or spans (``rows``); :meth:`FactorDistribution.row_labels`
names a row in the tables' columns ``wheelset``, ``car`` and ``span``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import special

from pem.outputs import deck_output_names
from pem.model import case_units

from . import distributions as dist

__all__ = ["FACTORS", "ROW_KINDS", "FactorDistribution", "factor_distributions", "acceleration_distributions",
           "deck_outputs", "sample_factors", "static_loads", "factor_limits"]

#: name -> (symbol, units, sides, two-sided exceedance, report label)
FACTORS = {
    "derailment_coefficient": ("DR", "-", ("left", "right"), True, "derailment coefficient Q/P"),
    "wheel_unloading_rate": ("OL", "-", ("left", "right"), False, "wheel unloading rate 1 - P/P0"),
    "lateral_axle_force": ("FAY", "N", ("axle",), True, "lateral wheel-axle force 2Q"),
}


#: What the rows of a distribution are, and the tables' column that numbers them.
ROW_KINDS = ("wheelset", "car", "span")


@dataclass(frozen=True)
class FactorDistribution:
    """Distribution of one factor: parameter arrays of shape (n_rows, n_sides, n_time), a row per
    wheelset, car or span (``rows``, one of :data:`ROW_KINDS`).

    ``kind`` "normal": parameters ``mean``, ``std``. ``kind`` "ratio": ``mean_num``, ``std_num``,
    ``mean_den``, ``std_den``, ``rho`` (numerator Q, denominator P).
    """

    name: str
    kind: str
    sides: tuple[str, ...]
    two_sided: bool
    limit: float
    params: dict
    rows: str = "wheelset"

    def row_labels(self, row: int) -> dict:
        """The table columns ``wheelset``, ``car``, ``span`` of row ``row`` (0-based): its number
        (1-based) in the column of its kind, NaN in the others."""
        return {k: row + 1 if k == self.rows else np.nan for k in ROW_KINDS}

    def with_params(self, **params) -> "FactorDistribution":
        """The same factor with other parameter arrays."""
        return FactorDistribution(self.name, self.kind, self.sides, self.two_sided, self.limit, params,
                                  self.rows)

    @property
    def shape(self):
        return next(iter(self.params.values())).shape

    def _degenerate(self):
        if self.kind == "normal":
            return ~(self.params["std"] > 0)
        return ~((self.params["std_num"] > 0) & (self.params["std_den"] > 0))

    def _safe(self):
        """Parameters with unit std where degenerate (results there are overwritten)."""
        bad = self._degenerate()
        p = dict(self.params)
        for k in ("std", "std_num", "std_den"):
            if k in p:
                p[k] = np.where(bad, 1.0, p[k])
        if "rho" in p:
            p["rho"] = np.where(bad, 0.0, np.clip(p["rho"], -0.999999, 0.999999))
        return p, bad

    def point_value(self):
        """The value of the point mass (mean, or mean ratio) where the distribution degenerates."""
        if self.kind == "normal":
            return self.params["mean"]
        return self.params["mean_num"] / self.params["mean_den"]

    def cdf(self, x):
        x = np.asarray(x, float)
        p, bad = self._safe()
        if self.kind == "normal":
            out = special.ndtr((x - p["mean"]) / p["std"])
        else:
            out = dist.ratio_normal_cdf(x, p["mean_num"], p["std_num"], p["mean_den"], p["std_den"], p["rho"])
        return np.where(bad, (x >= self.point_value()).astype(float), out)

    def sf(self, x):
        x = np.asarray(x, float)
        p, bad = self._safe()
        if self.kind == "normal":
            out = special.ndtr((p["mean"] - x) / p["std"])
        else:
            out = dist.ratio_normal_sf(x, p["mean_num"], p["std_num"], p["mean_den"], p["std_den"], p["rho"])
        return np.where(bad, (x < self.point_value()).astype(float), out)

    def ppf(self, q):
        """Quantile at probability q (scalar or broadcastable to the parameters)."""
        q = np.asarray(q, float)
        p, bad = self._safe()
        if self.kind == "normal":
            out = p["mean"] + p["std"] * special.ndtri(q)
        else:
            out = dist.ratio_normal_ppf(q, p["mean_num"], p["std_num"], p["mean_den"], p["std_den"], p["rho"])
        return np.where(bad, self.point_value(), out)

    def standard_quantiles(self, k):
        """Values at Phi(k) for each k (axis inserted before time): mu + k sigma for normal
        factors, F^-1(Phi(k)) for the derailment coefficient (Zhang et al. (2021), Table 6)."""
        k = np.asarray(k, float)
        q = special.ndtr(k)[:, None]  # (n_k, 1) against (..., n_time)
        return np.stack([self.ppf(qi) for qi in q], axis=-2)

    def exceedance(self, limit=None):
        """P(factor beyond its limit) at every wheelset, side and time (module docstring); ``limit``
        (default the case's) may be an array broadcasting against the parameters."""
        lim = self.limit if limit is None else np.asarray(limit, float)
        up = self.sf(lim)
        return up + self.cdf(-lim) if self.two_sided else up

    def select(self, wheelset: int) -> "FactorDistribution":
        """The distribution of one wheelset (1-based), shape (1, n_sides, n_time)."""
        return self.with_params(**{k: v[wheelset - 1:wheelset] for k, v in self.params.items()})


def static_loads(case: dict) -> tuple[np.ndarray, np.ndarray]:
    """Static wheel load P0 and static axle load P_st of every wheelset (N), front first, from each
    car's model (:func:`pem.model.case_units`: a mixed consist's cars have their own)."""
    axle = np.concatenate([u.static_reaction.reshape(-1, 3)[:, 0] for u in case_units(case)])
    return axle / 2.0, axle


def factor_limits(case: dict) -> dict:
    """Limits of the case's named set (docs/theory.md, Limits), SI: DR, OL dimensionless, FAY in N
    (factor * (15 kN + P_st / 3) with P_st the static axle load), car-body and deck accelerations
    m/s^2."""
    lim = case["limits"]
    _, p_st = static_loads(case)
    return {
        "derailment_coefficient": float(lim["derailment_coefficient"]),
        "wheel_unloading_rate": float(lim["wheel_unloading_rate"]),
        "lateral_axle_force": float(lim["lateral_axle_force_factor"]) * (15e3 + float(p_st.max()) / 3.0),
        "car_body_acc_vertical": float(lim["car_body_acc_vertical"]),
        "car_body_acc_lateral": float(lim["car_body_acc_lateral"]),
        "deck_acceleration": float(lim["deck_acceleration"]),
    }


def _wheel_arrays(pem, n_ws):
    idx = {s: [pem.index(f"ws{j + 1}_force_z_{s}") for j in range(n_ws)] for s in ("left", "right")}
    iq = [pem.index(f"ws{j + 1}_force_y") for j in range(n_ws)]
    mP = np.stack([pem.mean[idx["left"]], pem.mean[idx["right"]]], axis=1)  # (n_ws, 2, n_t)
    sP = np.stack([pem.std[idx["left"]], pem.std[idx["right"]]], axis=1)
    return mP, sP, pem.mean[iq], pem.std[iq]


def factor_distributions(pem, case: dict) -> dict[str, FactorDistribution]:
    """The three safety factors of every wheelset from a :class:`pem.pseudo_excitation.PEMResult`
    (Zhang et al. (2021), Eqs. (25)-(27)), with the case's limits."""
    P0, _ = static_loads(case)
    n_ws = len(P0)
    lim = factor_limits(case)
    mP, sP, mQ, sQ = _wheel_arrays(pem, n_ws)
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = np.where((sP > 0) & (sQ[:, None] > 0), pem.pq_cov / (sP * sQ[:, None]), 0.0)
    mOL, sOL = dist.unloading_rate_moments(mP, sP, P0[:, None, None])
    mFAY, sFAY = dist.lateral_axle_force_moments(mQ[:, None], sQ[:, None])
    mk = lambda name, kind, **p: FactorDistribution(name, kind, FACTORS[name][2], FACTORS[name][3],
                                                    lim[name], p)
    return {
        "derailment_coefficient": mk("derailment_coefficient", "ratio",
                                     mean_num=np.broadcast_to(mQ[:, None], mP.shape),
                                     std_num=np.broadcast_to(sQ[:, None], mP.shape),
                                     mean_den=mP, std_den=sP, rho=rho),
        "wheel_unloading_rate": mk("wheel_unloading_rate", "normal", mean=mOL, std=sOL),
        "lateral_axle_force": mk("lateral_axle_force", "normal", mean=mFAY, std=sFAY),
    }


def deck_outputs(case: dict) -> list[str]:
    """The filtered deck accelerations of every span (:mod:`pem.outputs`); none on rigid track."""
    return [] if case["bridge"]["rigid"] else deck_output_names(case["bridge"]["n_spans"])


def acceleration_distributions(pem, case: dict) -> dict[str, FactorDistribution]:
    """Vertical and lateral car-body accelerations (one row per car) against the comfort limits,
    and the filtered vertical deck acceleration (one row per span) against the deck limit
    (EN 1990 A2.4.4.2.1(4)P; not on rigid track): Gaussian, two-sided."""
    lim = factor_limits(case)
    n_cars = int(case["train"]["n_cars"])
    rows = {"car_body_acc_vertical": ("car", [f"car{c + 1}_acc_z" for c in range(n_cars)]),
            "car_body_acc_lateral": ("car", [f"car{c + 1}_acc_y" for c in range(n_cars)])}
    deck = deck_outputs(case)
    if deck:
        rows["deck_acceleration"] = ("span", deck)
    out = {}
    for name, (kind, names) in rows.items():
        idx = [pem.index(n) for n in names]
        out[name] = FactorDistribution(name, "normal", ("body",) if kind == "car" else ("deck",), True,
                                       lim[name], {"mean": pem.mean[idx][:, None], "std": pem.std[idx][:, None]},
                                       kind)
    return out


def sample_factors(P_left, P_right, Q, static_wheel_load) -> dict[str, np.ndarray]:
    """Safety factors of sampled force histories (Eqs. (22)-(24)), each (..., n_sides, n_time).

    P_left, P_right, Q: arrays (..., n_time) of one wheelset (N); static_wheel_load: P0 (N).
    """
    P = np.stack([np.asarray(P_left, float), np.asarray(P_right, float)], axis=-2)
    Q = np.asarray(Q, float)[..., None, :]
    return {
        "derailment_coefficient": Q / P,
        "wheel_unloading_rate": 1.0 - P / float(static_wheel_load),
        "lateral_axle_force": 2.0 * Q,
    }
