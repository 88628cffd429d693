"""Multiple equilibria, stability and snapping (Section 4.3)."""

from __future__ import annotations

import numpy as np
import pytest

from solver import presets
from solver.continuation import follow, rotation_sweep, track
from solver.equilibria import equilibria
from solver.units import DEG


def theta_L(r):
    return r.theta_tip / DEG


@pytest.fixture(scope="module")
def table1():
    return presets.get("table1").robot


def test_all_roots_at_180(table1):
    eq = equilibria(table1, [-np.pi, 0.0])
    got = sorted((round(theta_L(r), 2), r.stable) for r in eq)
    # README reference numbers: 84.07 and 275.93 deg stable, the untwisted 180 deg a saddle
    # (Fig. 3-4)
    assert got == [(84.07, True), (180.0, False), (275.93, True)]


def test_single_equilibrium_below_bifurcation():
    # shorten the overlap so that L sqrt(a) < pi/2 (eq. 45): one equilibrium for every theta0
    p = presets.get("table1")
    short = type(p.robot)(tuple(t.with_(curved_length=0.06) for t in p.robot.tubes))
    for th in (0.0, 90.0, 180.0, 270.0):
        eq = equilibria(short, [-th * DEG, 0.0])
        assert len(eq) == 1 and eq[0].stable


def test_stability_matches_energy_landscape(table1):
    """Stable solutions are energy minima and unstable ones saddles of eq. 6.

    Independent check of the conjugate-point test: perturb the twist field of each equilibrium
    by a smooth variation that keeps the base angles fixed, and evaluate eq. 6 on the perturbed
    field with a direct quadrature (no ODE). Minima rise for every variation; the saddle falls
    along the variation that unwinds it.
    """
    eq = equilibria(table1, [-np.pi, 0.0])
    EI, GJ = table1.bending_stiffness, table1.torsional_stiffness
    k = np.array([13.8, 9.9])

    def energy(s, psi):
        # psi (2, m) on s in [0, 0.14], wire alone beyond stores no psi-dependent energy
        dpsi = np.gradient(psi, s, axis=1)
        w = k[:, None, None] * np.stack([np.cos(psi), np.sin(psi)], axis=1)  # (2, 2, m)
        ub = (EI[:, None, None] * w).sum(0) / EI.sum()
        bend = 0.5 * (EI[:, None] * ((ub[None] - w) ** 2).sum(1)).sum(0)
        tors = 0.5 * (GJ[:, None] * dpsi**2).sum(0)
        return np.trapezoid(bend + tors, s)

    s = np.linspace(0.0, 0.14, 2001)
    for r in eq:
        base = np.array([np.interp(s, r.s, r.twist[i]) for i in range(2)])
        e0 = energy(s, base)
        # variation vanishing at s = 0 (Dirichlet, alpha fixed), free at the tip
        shape = np.sin(0.5 * np.pi * s / 0.14)
        de = []
        for a, b in ((1, -1), (1, 1), (1, 0), (0, 1)):
            for eps in (0.05, -0.05):
                pert = base + eps * np.array([a, b])[:, None] * shape[None]
                de.append(energy(s, pert) - e0)
        de = np.array(de)
        # O(eps^2) energy changes are ~1e-4 J here; quadrature error of the reference ~1e-9 J
        if r.stable:
            assert np.all(de > 0.0)
        else:
            assert np.any(de < -1e-5)


def test_follow_finds_fold_and_lands_on_other_branch(table1):
    ang = -np.linspace(0.0, 200.0, 41) * DEG
    fr = follow(table1, rotation_sweep(table1, 0, ang))
    assert fr.success and fr.start_unique
    assert len(fr.snaps) == 1
    sn = fr.snaps[0]
    fold = (sn.rotations[1] - sn.rotations[0]) / DEG
    # README reference numbers: the stable branch ends at 192.29 deg (fold_tol 1e-6 rad = 6e-5 deg)
    assert fold == pytest.approx(192.29, abs=0.01)
    # the landing state is on the other stable branch (theta_L ~ 290 deg) and is stable
    assert 285.0 < theta_L(sn.after) < 295.0 and sn.after.stable
    assert sn.energy_released > 0.0
    # after the snap the path continues on that branch to 200 deg
    assert theta_L(fr.states[-1]) == pytest.approx(theta_L(equilibria(
        table1, [-200 * DEG, 0.0])[0]), abs=1e-6)


def test_hysteresis_on_the_way_back(table1):
    # 0 -> 360 -> 0 deg: the way back snaps at 360 - 192.29 = 167.71 deg (mirror symmetry)
    ang = -np.r_[np.linspace(0, 360, 37), np.linspace(360, 0, 37)[1:]] * DEG
    fr = follow(table1, rotation_sweep(table1, 0, ang))
    folds = [(s.rotations[1] - s.rotations[0]) / DEG for s in fr.snaps]
    assert folds == pytest.approx([192.29, 167.71], abs=0.01)


def test_track_lean_step(table1):
    start = equilibria(table1, [0.0, 0.0])[0]
    phi, snaps = track(table1, start, [-170 * DEG, 0.0], None)
    assert not snaps
    from solver import solve

    r = solve(table1, [-170 * DEG, 0.0], guess=phi)
    assert theta_L(r) == pytest.approx(72.422, abs=0.01)


def test_three_tube_equilibria_are_distinct_and_sorted():
    p = presets.get("three_tube")
    eq = equilibria(p.robot, [0.0, 2.5, -2.0], p.beta())
    assert len(eq) >= 1
    energies = [e.energy for e in eq]
    assert energies == sorted(energies)
    assert eq[0].stable
    for a in range(len(eq)):
        for b in range(a):
            assert np.max(np.abs(eq[a].distal_angles - eq[b].distal_angles)) > 1e-6


def test_coarse_first_search_finds_what_fine_newton_from_every_seed_finds():
    """equilibria() runs Newton from the lattice seeds on the coarse grid and refines only the
    distinct coarse roots on the fine grid. Reference: Newton on the fine grid from every seed.
    Strongly coupled seeded designs (chi 2.5-4.5: 3-7 equilibria, most seeds lead nowhere);
    the roots agree to 1e-8 rad (both are fine-grid Newton solutions, tol 1e-10)."""
    import solver._kernels as K
    from solver.designs import random_configuration
    from solver.equilibria import _args, lattice_seeds
    from solver.problem import build_problem
    from solver.solve import _coarse

    rng = np.random.default_rng(5)
    designs = [random_configuration(rng, 3) for _ in range(7)]
    checked = 0
    for d in (designs[2], designs[4], designs[6]):
        prob = build_problem(d.robot, d.rotations, d.translations)
        seeds = lattice_seeds(_coarse(prob), 24)
        phis, status = K.newton_many(seeds, *_args(prob), 1e-10, 30)
        ref: list[np.ndarray] = []
        for phi, st in zip(phis, status, strict=True):
            if st == K.STATUS_SUCCESS and all(np.max(np.abs(phi - q)) > 1e-6 for q in ref):
                ref.append(phi)
        got = [r.distal_angles for r in equilibria(d.robot, d.rotations, d.translations)]
        assert len(got) == len(ref) >= 3, (len(got), len(ref))
        for phi in ref:
            assert min(np.max(np.abs(phi - g)) for g in got) < 1e-8
        checked += len(ref)
    assert checked >= 10
