"""Compiled torsional coupling of a discretised configuration (numba-compatible Python).

The definitions are :mod:`solver.designs`' (the paper's eq. 32 and 45 generalised to n tubes,
with the transmissions' bifurcation value); this is their one implementation, in loops so that
the batched kernels can gate each row on it without a round trip to Python.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import njit

#: chi below which the stable equilibrium is unique at every rotation and the torsion-free start
#: is kept (1 is the bifurcation of the pair model).
UNIQUE_COUPLING = 1.0


@njit
def pair_coupling(s, present, ustar, EI, GJ, beta):
    """(lambda_ij, lambda*_ij), each (n, n), on the grid s (M+1,) with present (M, n), ustar
    (M, 3, n, 3) [1/m] (the mid-step sample is used), EI, GJ (n,) and base positions beta (n,)
    [m].

    lambda_ij = sum over the steps where both tubes are present and curved of h sqrt(a_ij),
    a_ij = kappa_i kappa_j EI_i EI_j (1 / GJ_i + 1 / GJ_j) / sum_{k present} EI_k; lambda*_ij =
    arctan(1 / (sqrt(a) l_eff)) with the mean sqrt(a) over the coupled length and the effective
    compliant length l_eff from the bases to the first coupled step (pi / 2 for l_eff <= 0);
    NaN where lambda is 0.
    """
    M = s.size - 1
    n = EI.size
    lam = np.zeros((n, n))
    length = np.zeros((n, n))
    first = np.full((n, n), -1, dtype=np.int64)
    kap = np.zeros(n)
    for k in range(M):
        h = s[k + 1] - s[k]
        eis = 0.0
        for i in range(n):
            kap[i] = math.hypot(ustar[k, 1, i, 0], ustar[k, 1, i, 1])
            if present[k, i] > 0.5:
                eis += EI[i]
        for i in range(n):
            if not (present[k, i] > 0.5 and kap[i] > 0.0):
                continue
            for j in range(n):
                if j == i or not (present[k, j] > 0.5 and kap[j] > 0.0):
                    continue
                a = (kap[i] * EI[i] * kap[j] * EI[j] * (1.0 / GJ[i] + 1.0 / GJ[j])) / eis
                lam[i, j] += h * math.sqrt(a)
                length[i, j] += h
                if first[i, j] < 0:
                    first[i, j] = k
    crit = np.full((n, n), np.nan)
    for i in range(n):
        for j in range(n):
            if not lam[i, j] > 0.0:
                continue
            s0 = s[first[i, j]]
            li = s0 - beta[i]
            lj = s0 - beta[j]
            leff = (li * GJ[j] + lj * GJ[i]) / (GJ[i] + GJ[j])
            if leff > 0.0:
                x = (lam[i, j] / length[i, j]) * leff
                # tiny sqrt(a) l_eff: 1 / x overflows, and arctan(inf) = pi / 2 is the limit
                crit[i, j] = math.atan(1.0 / x) if x > 0.0 else math.pi / 2
            else:
                crit[i, j] = math.pi / 2
    return lam, crit


@njit
def max_ratio(s, present, ustar, EI, GJ, beta):
    """Largest chi_ij = lambda_ij / lambda*_ij (0 if no pair is coupled)."""
    lam, crit = pair_coupling(s, present, ustar, EI, GJ, beta)
    out = 0.0
    n = EI.size
    for i in range(n):
        for j in range(n):
            if lam[i, j] > 0.0:
                out = max(out, lam[i, j] / crit[i, j])
    return out


@njit
def unique_by_coupling(s, present, comp, ustar, EI, GJ, beta, trans):
    """Whether the torsion-free start is the default rule's answer candidate: a single tube,
    torsionally rigid tubes (no transmissions, ``trans`` 0, or nothing compliant in ``comp``), or
    every pair coupled below :data:`UNIQUE_COUPLING`."""
    if EI.size == 1 or trans == 0.0:
        return True
    rigid = True
    for k in range(comp.shape[0]):
        for i in range(comp.shape[1]):
            if comp[k, i] != 0.0:
                rigid = False
    if rigid:
        return True
    return max_ratio(s, present, ustar, EI, GJ, beta) < UNIQUE_COUPLING
