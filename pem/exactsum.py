"""Sums over column slabs that do not depend on how the slabs are grouped.

The PEM's statistics are sums over its pseudo-excitation columns (:mod:`pem.pseudo_excitation`).
The columns are integrated in slabs of a fixed width, and each slab's sums are formed in double
precision in a fixed order (:func:`pem.kernels.pem_step_sums`), so a slab's sums are the same
whatever run it belongs to. What is left is the sum over the slabs, which the chunks of a
parallel run form separately. Floating-point addition is not associative, so adding the
chunks' sums would make the last bits depend on the chunking. Here the slab sums are added
exactly instead: in integers, on a binary grid that does not depend on the data.

Binned integer sums
-------------------
The real line is cut into bins of ``BIN_BITS`` = b = 46 bits: bin i holds the binary digits of
weight 2^(b i) .. 2^(b (i + 1) - 1), and the digit of a value x in bin i is

    d_i(x) = trunc(x / 2^(b i)) - 2^b trunc(x / 2^(b (i + 1))),      |d_i(x)| < 2^b,

with the sign of x (x = sum_i d_i(x) 2^(b i) exactly). A set of values whose largest magnitude
lies in bin I is kept as the triple

    (I, H = sum_x d_I(x), L = sum_x d_(I-1)(x))                     H, L : int64,

and its sum is H 2^(b I) + L 2^(b (I - 1)), rounded once to double precision. Integer
addition is exact, so the triple does not depend on the order of the values; two triples merge
by moving the one with the smaller I to the larger (whole bins: H goes to L when the bins
differ by one, both are dropped when they differ by more), which gives the triple of the union.
So the sum over all slabs is the same number for any grouping of the slabs into chunks, any
order of the chunks and any number of them.

What is dropped are the digits below bin I - 1: less than 2^(b (I - 1)) per value, i.e. less
than 2^-46 = 1.4e-14 of the largest value each. In a step the digits of up to 128 slabs are
added in double precision (exact below 2^53) before they go to the integers; the integers hold
the digits of up to 2^17 slabs. Digits below :data:`FLOOR` = 2^(-46 * 22) ~ 2e-305 are dropped
too; a set with a NaN or an infinity sums to NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["BIN_BITS", "MAX_TERMS", "FLOOR", "BinnedSum"]

#: Bits per bin.
BIN_BITS = 46
#: Most values one binned sum may take (int64 digits: 2^17 * 2^46 < 2^63).
MAX_TERMS = 2 ** 17
_GROUP = 128  # digits added in double precision before they go to the integers (2^7 * 2^46 = 2^53)
_I_LO, _I_HI = -21, 22  # bins whose scale factors 2^(+-46 i) are normal doubles
_NAN = 127  # bin index of a sum with a non-finite value
#: The finest digit kept: each value loses less than max(2^-46 of the set's largest value, FLOOR).
FLOOR = 2.0 ** (BIN_BITS * (_I_LO - 1))
_SCALE = 2.0 ** (BIN_BITS * np.arange(_I_LO - 1, _I_HI + 1))  # 2^(b i), i = _I_LO - 1 .. _I_HI


@njit(cache=True, nogil=True)
def _deposit(part, idx, hi, lo):  # pragma: no cover (compiled)
    """The binned sums over the first axis of ``part`` (n_values, n) float64, into idx (n,)
    int8 and hi, lo (n,) int64 (overwritten)."""
    S, n = part.shape
    big = np.zeros(n)
    chk = np.zeros(n)
    for s in range(S):
        row = part[s]
        for j in range(n):
            a = abs(row[j])
            chk[j] += row[j] * 0.0  # NaN once a value is not finite
            if a > big[j]:
                big[j] = a
    # the bin of each set's largest value from its exponent bits (zero and subnormals: the
    # lowest bin), and the bins' scale factors built as exponent bits
    e_big = big.view(np.int64)
    bits = np.empty((3, n), np.int64)
    for j in range(n):
        i = min(max(((e_big[j] >> 52) - 1023) // BIN_BITS, _I_LO), _I_HI)
        idx[j] = i
        bits[0, j] = (1023 - BIN_BITS * i) << 52  # 2^(-b i)
        bits[1, j] = (1023 + BIN_BITS * i) << 52  # 2^(b i)
        bits[2, j] = (1023 - BIN_BITS * (i - 1)) << 52  # 2^(-b (i - 1))
    scale = bits.view(np.float64)
    sc0, e0, sc1 = scale[0], scale[1], scale[2]
    h = np.empty(n)
    g = np.empty(n)
    for j in range(n):
        hi[j] = 0
        lo[j] = 0
    for s0 in range(0, S, _GROUP):
        h[:] = 0.0
        g[:] = 0.0
        for s in range(s0, min(S, s0 + _GROUP)):
            row = part[s]
            for j in range(n):
                x = row[j]
                q0 = np.trunc(x * sc0[j])
                q1 = np.trunc((x - q0 * e0[j]) * sc1[j])
                h[j] += q0
                g[j] += q1
        for j in range(n):
            hi[j] += np.int64(h[j])
            lo[j] += np.int64(g[j])
    for j in range(n):
        if chk[j] != 0.0:  # NaN
            idx[j] = _NAN
            hi[j] = 0
            lo[j] = 0


@njit(inline="always")
def _merge_one(i1, h1, l1, i2, h2, l2):  # pragma: no cover (compiled)
    """The merge of two binned sums (see the module docstring): (idx, hi, lo)."""
    i1, i2 = np.int64(i1), np.int64(i2)
    if i1 == _NAN or i2 == _NAN:
        return _NAN, np.int64(0), np.int64(0)
    if i1 < i2:  # the larger bin first
        i1, h1, l1, i2, h2, l2 = i2, h2, l2, i1, h1, l1
    if i1 == i2:
        return i1, h1 + h2, l1 + l2
    if i1 == i2 + 1:
        return i1, h1, l1 + h2
    return i1, h1, l1


@njit(inline="always")
def _value_one(i, h, l, scale):  # pragma: no cover (compiled)
    """hi 2^(b i) + lo 2^(b (i - 1)) (NaN for the NaN bin); scale[i - (_I_LO - 1)] = 2^(b i)."""
    if i == _NAN:
        return np.nan
    k = i - (_I_LO - 1)
    return np.float64(h) * scale[k] + np.float64(l) * scale[k - 1]


@njit(cache=True, nogil=True)
def _merge(ia, ha, la, ib, hb, lb, idx, hi, lo):  # pragma: no cover (compiled)
    """Elementwise merge of two binned sums (flat arrays) into idx, hi, lo."""
    for j in range(ia.shape[0]):
        idx[j], hi[j], lo[j] = _merge_one(ia[j], ha[j], la[j], ib[j], hb[j], lb[j])


@njit(cache=True, nogil=True)
def _value(idx, hi, lo, scale, out):  # pragma: no cover (compiled)
    """The values of a binned sum (flat arrays), into out."""
    for j in range(idx.shape[0]):
        out[j] = _value_one(np.int64(idx[j]), hi[j], lo[j], scale)


@dataclass
class BinnedSum:
    """Exact sums of sets of double-precision values, elementwise over an array shape.

    ``idx`` (int8), ``hi`` and ``lo`` (int64), C-contiguous, have the shape of the sums: the bin
    of each set's largest value and the set's digits in that bin and the one below (see the
    module docstring). The sets of all the sums merged into one hold at most
    :data:`MAX_TERMS` values each.
    """

    idx: np.ndarray
    hi: np.ndarray
    lo: np.ndarray

    def __post_init__(self):
        for name in ("idx", "hi", "lo"):
            a = getattr(self, name)
            if not a.flags.c_contiguous or a.shape != self.idx.shape:
                raise ValueError(f"BinnedSum.{name}: must be C-contiguous, of shape {self.idx.shape}")

    @classmethod
    def zeros(cls, shape) -> "BinnedSum":
        """Empty sums (zero) of the given shape."""
        # np.full touches the pages now, in order: far cheaper than page faults one step at a time
        return cls(np.full(shape, _I_LO, np.int8), np.full(shape, 0, np.int64), np.full(shape, 0, np.int64))

    def deposit(self, row: int, values: np.ndarray) -> None:
        """Set the sums of row ``row`` of 2-D sums (n_rows, n) to the sums over the first axis of
        ``values`` (n_values, n) float64, n_values <= :data:`MAX_TERMS` (in place)."""
        if values.shape[0] > MAX_TERMS:
            raise ValueError(f"{values.shape[0]} values in one binned sum: at most {MAX_TERMS}")
        _deposit(values, self.idx[row], self.hi[row], self.lo[row])

    def _flat(self) -> tuple:
        return tuple(a.reshape(-1) for a in (self.idx, self.hi, self.lo))

    def merge(self, other: "BinnedSum") -> "BinnedSum":
        """The sums of the unions of the sets (exact; commutative and associative)."""
        out = BinnedSum(*(np.empty_like(a) for a in (self.idx, self.hi, self.lo)))
        _merge(*self._flat(), *other._flat(), *out._flat())
        return out

    def merge_into(self, other: "BinnedSum") -> "BinnedSum":
        """:meth:`merge` in place: these sums become those of the unions; returns them. (The
        merge is elementwise, so each element is read before it is written.)"""
        _merge(*self._flat(), *other._flat(), *self._flat())
        return self

    def value(self) -> np.ndarray:
        """The sums in double precision: hi 2^(46 i) + lo 2^(46 (i - 1)), each term and the sum
        rounded (exact digits, so the same number for any grouping of the sets; within one unit
        in the last place of the exact sum of the digits kept while |hi| < 2^53)."""
        out = np.empty(self.idx.shape)
        _value(*self._flat(), _SCALE, out.reshape(-1))
        return out

    def arrays(self) -> dict:
        """The three arrays by name (for saving and sending)."""
        return {"idx": self.idx, "hi": self.hi, "lo": self.lo}
