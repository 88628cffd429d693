"""Property-based fuzzing of the solver's public API (hypothesis).

Random robots (1-4 nested tubes, random diameters, moduli, lengths, constant precurvatures as
floats, 2- and 3-vectors) and random actuations and options, valid and invalid. The contract:

* valid input: ``solve`` returns either ``success=True`` with a finite shape (frames orthonormal,
  pose at the exit = identity, tip = last node) or ``success=False`` with a NaN shape and a
  message; never an exception;
* invalid input: a ValueError (``ActuationError`` is one) whose message names an offending field;
* never any other exception (numpy / scipy / numba internals).

Validity is decided here independently of ``solver.validate_actuation`` (README rules), so the
test also checks that the solver neither rejects a valid actuation nor accepts an invalid one.
Invalid ``Tube`` / ``Robot`` parameters must raise ValueError naming the field.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from _fuzz import examples
from hypothesis import event, given, settings
from hypothesis import strategies as st

from solver import ActuationError, Robot, Tube, solve, solve_batch
from solver.units import MM

EPS = 1e-12  # the solver's tolerance on the actuation rules [m]
MARGIN = 1e-9  # violations of a rule by less than this are not judged (the solver allows 1e-12)
# The default run draws a fixed, derandomised sample (tests/conftest.py, profile "ci");
# `make fuzz` draws random examples, many more of them.
SETTINGS = settings(max_examples=examples(300))
# the fuzzed rotations span +-50 rad on purpose; the degrees warning is tested in test_solver_core
pytestmark = pytest.mark.filterwarnings("ignore::solver.tubes.RotationUnitsWarning")
MODELS = ("torsion", "transmission", "bending", "planar")

finite_kappa = st.floats(-40.0, 40.0, allow_nan=False)
precurvatures = st.one_of(
    finite_kappa,
    st.tuples(finite_kappa, finite_kappa),
    st.tuples(finite_kappa, finite_kappa, st.floats(-30.0, 30.0)),
)


@st.composite
def tube_kwargs(draw, inner_diameter: float):
    wall = draw(st.floats(0.05 * MM, 0.4 * MM))
    kw = dict(
        outer_diameter=inner_diameter + 2.0 * wall,
        inner_diameter=inner_diameter,
        youngs_modulus=draw(st.floats(10e9, 250e9)),
        straight_length=draw(st.sampled_from([0.0]) | st.floats(0.0, 0.25)),
        curved_length=draw(st.sampled_from([0.0]) | st.floats(0.0, 0.2)),
        precurvature=draw(precurvatures),
    )
    if kw["straight_length"] + kw["curved_length"] < 1 * MM:
        kw["curved_length"] += 1 * MM
    if draw(st.booleans()):
        kw["shear_modulus"] = draw(st.floats(5e9, 100e9))
    else:
        kw["poisson_ratio"] = draw(st.floats(-0.9, 0.5))
    return kw


@st.composite
def robots(draw, ordered=False):
    n = draw(st.integers(1, 4))
    idia = draw(st.sampled_from([0.0]) | st.floats(0.1 * MM, 0.6 * MM))
    kws = []
    for _ in range(n):
        kw = draw(tube_kwargs(idia))
        kws.append(kw)
        idia = kw["outer_diameter"] + draw(st.floats(0.02 * MM, 0.3 * MM))
    if ordered or draw(st.integers(0, 3)) > 0:  # lengths non-increasing outwards (usually)
        pairs = sorted(((k["straight_length"], k["curved_length"]) for k in kws),
                       key=lambda p: -(p[0] + p[1]))
        for k, (ls, lc) in zip(kws, pairs, strict=True):
            k["straight_length"], k["curved_length"] = ls, lc
    return Robot(tuple(Tube(**kw) for kw in kws))


def valid_translations(draw, L, tip_at_exit=True):
    """Spread over the valid set, endpoints included (bases at 0, inner and outer tips level,
    and with ``tip_at_exit`` the outermost tip exactly at the exit)."""
    n = L.size
    ends = [0.0, 1.0] if tip_at_exit else [0.0]
    u = draw(st.lists(st.sampled_from(ends) | st.floats(0.0, 1.0 if tip_at_exit else 0.999),
                      min_size=n, max_size=n))
    b = np.empty(n)
    b[-1] = -u[-1] * L[-1]
    for i in range(n - 2, -1, -1):
        lo = max(-L[i], b[i + 1] + L[i + 1] - L[i])
        hi = b[i + 1]
        b[i] = min(max(lo + u[i] * (hi - lo), lo), hi)
    return b


special = st.sampled_from([math.nan, math.inf, -math.inf])


@st.composite
def cases(draw):
    robot = draw(robots())
    n, L = robot.n, robot.lengths
    # rotations: usually n finite angles (sometimes multiples of pi, for the planar model)
    kind = draw(st.integers(0, 9))
    if kind == 0:
        rot = draw(st.lists(st.floats(-7.0, 7.0), min_size=0, max_size=6))
    elif kind == 1:
        rot = [draw(st.floats(-7.0, 7.0) | special) for _ in range(n)]
    elif kind < 4:
        rot = [math.pi * draw(st.integers(-3, 3)) for _ in range(n)]
    else:
        rot = draw(st.lists(st.floats(-50.0, 50.0), min_size=n, max_size=n))
    # translations: None, valid (when the lengths allow), or arbitrary
    kind = draw(st.integers(0, 9))
    if kind == 0:
        tr = None
    elif kind < 6 and np.all(np.diff(L) <= 0.0):
        tr = valid_translations(draw, L).tolist()
    elif kind == 6:
        tr = draw(st.lists(st.floats(-0.6, 0.05) | special, min_size=0, max_size=6))
    else:
        tr = draw(st.lists(st.floats(-0.6, 0.02), min_size=n, max_size=n))
    model = draw(st.sampled_from(MODELS) | st.just("elastic"))
    max_step = draw(st.sampled_from([None, None, 2e-3, 5e-3, 1e-3, 0.0, -1e-3, math.nan]))
    guess = draw(st.none() | st.lists(st.floats(-7.0, 7.0) | special, min_size=n - 1,
                                      max_size=n + 1))
    return robot, rot, tr, model, max_step, guess


def expected_problems(robot, rot, tr, model, max_step, guess):
    """Fields that are invalid (a set), or None if the input is within MARGIN of a boundary."""
    n, L = robot.n, robot.lengths
    bad = set()
    if model not in MODELS:
        bad.add("model")
    if max_step is not None and not (math.isfinite(max_step) and max_step > 0.0):
        bad.add("max_step")  # None = automatic step
    a = np.asarray(rot, dtype=float)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        bad.add("rotations")
    b = np.zeros(n) if tr is None else np.asarray(tr, dtype=float)
    if b.shape != (n,) or not np.all(np.isfinite(b)):
        bad.add("translations")
    else:
        tips = b + L
        margins = [-b, tips]  # >= 0 required
        if n > 1:
            margins += [b[1:] - b[:-1], tips[:-1] - tips[1:]]
        m = np.concatenate(margins)
        if np.any(m <= -MARGIN):
            bad.add("translations")
        elif np.any(m < -1e-3 * EPS):
            return None  # violates a rule by (1e-15, 1e-9) m, around the solver's eps: not judged
    if model == "planar" and not bad & {"rotations", "model"}:
        # planar needs uy = uz = 0 and base angles 0 or pi; values within (1e-12, 1e-6) of that
        # are left unjudged (the solver's own thresholds are relative, ~1e-12 and 1e-9)
        for t, ai in zip(robot.tubes, a, strict=True):
            u = t.constant_precurvature
            off = max(abs(u[1]), abs(u[2]), abs(abs(math.cos(ai)) - 1.0))
            if 1e-12 < off < 1e-6:
                return None
            if off >= 1e-6:
                bad.add("model")
    if guess is not None:
        g = np.asarray(guess, dtype=float)
        if g.shape != (n,) or not np.all(np.isfinite(g)):
            bad.add("guess")
    return bad


def check_result(res, robot):
    n = robot.n
    m = res.s.size
    assert res.positions.shape == (m, 3)
    assert res.frames.shape == (m, 3, 3)
    assert res.twist.shape == (n, m)
    assert isinstance(res.message, str) and res.message
    if res.success:
        assert res.status == 0
        assert np.all(np.isfinite(res.positions)) and np.all(np.isfinite(res.frames))
        assert res.s[0] == 0.0 and np.all(np.diff(res.s) > 0.0)
        np.testing.assert_array_equal(res.positions[0], np.zeros(3))
        np.testing.assert_allclose(res.frames[0], np.eye(3), atol=1e-15)
        ortho = np.einsum("mij,mik->mjk", res.frames, res.frames) - np.eye(3)
        assert np.abs(ortho).max() < 1e-9
        assert np.all(np.abs(np.linalg.det(res.frames) - 1.0) < 1e-9)
        np.testing.assert_array_equal(res.tip_position, res.positions[-1])
        # the backbone is arc-length parametrised: chords never exceed the arc (up to the
        # round-off of positions ~ 1e-16 * |p|, which matters for sub-nanometre sections)
        chord = np.linalg.norm(np.diff(res.positions, axis=0), axis=1)
        scale = 1e-15 * max(1.0, float(np.abs(res.positions).max()))
        assert np.all(chord <= np.diff(res.s) * (1 + 1e-9) + scale)
        assert res.residual <= 1e-9
    else:
        assert res.status in (1, 2, 3)
        assert np.all(np.isnan(res.positions)) and np.all(np.isnan(res.tip_position))


@SETTINGS
@given(cases())
def test_solve_any_inputs(case):
    robot, rot, tr, model, max_step, guess = case
    bad = expected_problems(robot, rot, tr, model, max_step, guess)
    try:
        res = solve(robot, rot, tr, model=model, max_step=max_step, guess=guess)
    except ValueError as exc:  # ActuationError included
        msg = str(exc)
        event(f"ValueError: {sorted(bad) if bad else bad}")
        assert bad is None or bad, f"valid input rejected: {type(exc).__name__}: {msg}"
        if bad:
            assert any(f in msg for f in bad), (bad, msg)
        if isinstance(exc, ActuationError):
            assert "rotations" in msg or "translations" in msg
        return
    assert bad is None or not bad, f"invalid input {bad} accepted"
    event(f"solved n={robot.n}: success={res.success}")
    check_result(res, robot)


@st.composite
def valid_cases(draw):
    robot = draw(robots(ordered=True))
    n, L = robot.n, robot.lengths
    if draw(st.booleans()):
        rot = [math.pi * draw(st.integers(-3, 3)) for _ in range(n)]
    else:
        rot = draw(st.lists(st.floats(-50.0, 50.0), min_size=n, max_size=n))
    # tips exactly at the exit are excluded here (known failure, see the xfail test below)
    tr = None if draw(st.integers(0, 5)) == 0 else valid_translations(draw, L, False).tolist()
    model = draw(st.sampled_from(["torsion", "torsion", "transmission", "bending"]))
    max_step = draw(st.sampled_from([None, None, 2e-3, 4e-3]))
    guess = draw(st.none() | st.lists(st.floats(-7.0, 7.0), min_size=n, max_size=n))
    return robot, rot, tr, model, max_step, guess


@SETTINGS
@given(valid_cases())
def test_solve_valid_inputs(case):
    """Valid input never raises: success with a finite shape, or failure with NaNs."""
    robot, rot, tr, model, max_step, guess = case
    assert expected_problems(robot, rot, tr, model, max_step, guess) == set()
    res = solve(robot, rot, tr, model=model, max_step=max_step, guess=guess)
    event(f"n={robot.n}: success={res.success}")
    check_result(res, robot)


@settings(max_examples=examples(100))
@given(valid_cases(), st.integers(1, 3))
def test_batch_matches_single(case, size):
    """``solve_batch`` (compiled, parallel) gives the tips of ``solve`` (default guess) at the
    same step (their default steps differ: solve_batch returns tips only and may step coarser)."""
    robot, rot, tr, model, max_step, _ = case
    max_step = 4e-3 if max_step is None else max_step
    rots = np.array([rot] * size, dtype=float) + np.arange(size)[:, None] * 0.37
    trs = None if tr is None else np.array([tr] * size, dtype=float)
    batch = solve_batch(robot, rots, trs, model=model, max_step=max_step)
    for k in range(size):
        one = solve(robot, rots[k], None if trs is None else trs[k], model=model,
                    max_step=max_step)
        assert bool(batch.success[k]) == one.success
        if one.success:
            np.testing.assert_allclose(batch.tip_positions[k], one.tip_position, atol=1e-12,
                                       rtol=0)
            assert bool(batch.stable[k]) == one.stable
        else:
            assert np.all(np.isnan(batch.tip_positions[k]))


# ---------------------------------------------------------------------------------------------
# invalid Tube / Robot parameters
# ---------------------------------------------------------------------------------------------
GOOD = dict(outer_diameter=1.0 * MM, inner_diameter=0.6 * MM, youngs_modulus=60e9,
            poisson_ratio=0.33, straight_length=0.05, curved_length=0.05, precurvature=10.0)
NONFINITE = [math.nan, math.inf, -math.inf]
BAD_FIELDS = {
    "outer_diameter": [-1.0 * MM, 0.0, *NONFINITE],
    "inner_diameter": [-0.1 * MM, 1.0 * MM, 1.5 * MM, *NONFINITE],  # negative, = OD, > OD
    "youngs_modulus": [0.0, -60e9, *NONFINITE],
    "poisson_ratio": [-1.0, -1.5, 0.51, *NONFINITE],
    "straight_length": [-1e-3, *NONFINITE],
    "curved_length": [-1e-3, *NONFINITE],
    "precurvature": [math.nan, (1.0, math.inf), (1.0, 2.0, math.nan), (1.0, 2.0, 3.0, 4.0), (),
                     lambda t: (1.0, 2.0, 3.0, 4.0), lambda t: (math.nan, 0.0),
                     lambda: (1.0, 0.0)],
}


@settings(max_examples=examples(60))
@given(st.sampled_from(sorted(BAD_FIELDS)).flatmap(
    lambda f: st.tuples(st.just(f), st.sampled_from(BAD_FIELDS[f]))))
def test_invalid_tube_names_field(field_value):
    field, value = field_value
    kw = dict(GOOD, **{field: value})
    with pytest.raises(ValueError, match=field):
        Tube(**kw)


@pytest.mark.parametrize("value", [0.0, -21.5e9, *NONFINITE])
def test_invalid_shear_modulus(value):
    kw = dict(GOOD, shear_modulus=value)
    del kw["poisson_ratio"]
    with pytest.raises(ValueError, match="shear_modulus"):
        Tube(**kw)


def test_both_or_neither_shear_and_poisson():
    with pytest.raises(ValueError, match="shear_modulus.*poisson_ratio"):
        Tube(**dict(GOOD, shear_modulus=21.5e9))
    kw = dict(GOOD)
    del kw["poisson_ratio"]
    with pytest.raises(ValueError, match="shear_modulus.*poisson_ratio"):
        Tube(**kw)


def test_zero_total_length():
    with pytest.raises(ValueError, match="straight_length"):
        Tube(**dict(GOOD, straight_length=0.0, curved_length=0.0))


@settings(max_examples=examples(40))
@given(st.sampled_from([0.0]) | st.floats(0.0, 0.3 * MM), st.integers(0, 1))
def test_non_nesting_robot_names_diameters(overlap, k):
    """Tube k+1's inner diameter must exceed tube k's outer diameter (strictly)."""
    tubes = []
    idia = 0.0
    for _ in range(3):
        od = idia + 0.4 * MM
        tubes.append(Tube(**dict(GOOD, outer_diameter=od, inner_diameter=idia)))
        idia = od + 0.1 * MM
    # tube k+1's bore touches (overlap 0) or cuts into tube k
    tubes[k + 1] = tubes[k + 1].with_(inner_diameter=tubes[k].outer_diameter - overlap)
    with pytest.raises(ValueError, match=rf"tubes\[{k}\]\.outer_diameter.*inner_diameter"):
        Robot(tuple(tubes))


def test_robot_listed_outermost_first():
    wire = Tube(**dict(GOOD, outer_diameter=0.4 * MM, inner_diameter=0.0))
    with pytest.raises(ValueError, match="innermost first"):
        Robot((Tube(**GOOD), wire))


def test_empty_robot():
    with pytest.raises(ValueError, match="tubes"):
        Robot(())


# ---------------------------------------------------------------------------------------------
# A tube whose tip lies exactly at the exit is a valid actuation (validate_actuation accepts
# beta_i + L_i = 0): the solver must solve it (a zero-length section).
# ---------------------------------------------------------------------------------------------
def test_outer_tip_at_exit_is_solvable():
    from solver import presets

    p = presets.get("three_tube")
    beta = [-0.20, -0.15, -p.robot.lengths[2]]  # outer tube fully retracted: tip at s = 0
    res = solve(p.robot, [0.0, 1.0, 2.0], beta)
    near = solve(p.robot, [0.0, 1.0, 2.0], [-0.20, -0.15, -p.robot.lengths[2] + 1e-9])
    assert near.success
    assert res.success, res.message
    assert np.linalg.norm(res.tip_position - near.tip_position) < 1e-8
