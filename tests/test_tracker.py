"""The public branch tracker: one robot and the compiled batch form."""

from __future__ import annotations

import numpy as np
import pytest

from solver import BatchTracker, BranchTracker, Robot, TrackerOptions, presets, solve, track
from solver.tracker import STATUS_FOLLOWED, STATUS_TRACKED


def test_tracker_follows_the_branch_of_track_and_reports_the_fold():
    # Table 1 pair rotated from theta0 = 0: the stable branch ends at the fold at 192.29 deg
    robot = presets.get("table1").robot
    tr = BranchTracker(robot)
    assert tr.start([0.0, 0.0], [0.0, 0.0]).success
    phi = tr.distal_angles
    a_prev = np.zeros(2)
    snaps = []
    for th in np.radians(np.arange(5.0, 230.0, 5.0)):
        a = np.array([-th, 0.0])
        out = tr.step(a, [0.0, 0.0])
        assert out.success
        phi, ref_snaps = track(robot, phi, a, None, from_rotations=a_prev, max_step=tr.max_step)
        a_prev = a
        assert len(out.snaps) == len(ref_snaps)
        snaps += out.snaps
        ref = solve(robot, a, [0.0, 0.0], guess=phi, max_step=tr.max_step)
        # both converge to the same equilibrium, each to its Newton tolerance (1e-9 rad)
        np.testing.assert_allclose(out.tip_position, ref.tip_position, atol=1e-9)
    assert len(snaps) == 1 and snaps[0].energy_released > 0
    theta0 = snaps[0].rotations[1] - snaps[0].rotations[0]
    assert np.degrees(theta0) == pytest.approx(192.29, abs=0.01)  # fold_tol 1e-5 rad
    assert tr.stable()


def test_batch_rows_equal_single_trackers_bit_for_bit():
    # rows with different robots (scaled precurvature) and a row that folds and snaps
    base = presets.get("table1").robot
    t1 = base.tubes[1]
    pc = t1.precurvature
    softer = t1.with_(precurvature=pc * 0.8 if isinstance(pc, float) else tuple(
        0.8 * x for x in pc))
    robots = [base, Robot((base.tubes[0], softer), name="softer"), base]
    bt = BatchTracker(3)
    singles = [BranchTracker(r) for r in robots]
    starts = [np.zeros(2), np.array([0.0, 0.5]), np.array([1.0, 0.2])]
    for i, (r, a) in enumerate(zip(robots, starts, strict=True)):
        assert bt.start(i, r, a, np.zeros(2)).success
        assert singles[i].start(a, np.zeros(2)).success
    A = np.array(starts)
    B = np.zeros((3, 2))
    fallback = 0
    for _ in range(45):
        A = A + np.array([[-0.1, 0.0], [0.05, -0.02], [0.0, 0.03]])
        out = bt.step(A, B)
        for i in range(3):
            ref = singles[i].step(A[i], B[i])
            assert out.success[i] and ref.success
            assert out.status[i] == ref.status
            np.testing.assert_array_equal(out.tip_positions[i], ref.tip_position)
            np.testing.assert_array_equal(bt.distal_angles(i), singles[i].distal_angles)
            assert out.snaps[i] == len(ref.snaps)
        fallback += int((out.status == STATUS_TRACKED).sum())
    assert fallback > 0
    # a row's tracker (its backbone) is brought up to date from the batch state
    np.testing.assert_array_equal(bt.tracker(0).tip_position, singles[0].tip_position)
    assert bt.tracker(0).positions.shape == singles[0].positions.shape


def test_inactive_rows_keep_their_state():
    p = presets.get("three_tube")
    bt = BatchTracker(2)
    for i in range(2):
        bt.start(i, p.robot, np.zeros(3), p.beta())
    before = bt.tips.copy()
    out = bt.step(np.full((2, 3), 0.1), np.tile(p.beta(), (2, 1)), active=[True, False])
    assert out.status[0] == STATUS_FOLLOWED and out.fast_status[1] == -1
    np.testing.assert_array_equal(bt.tips[1], before[1])
    assert not np.array_equal(bt.tips[0], before[0])


def test_start_from_a_guess_needs_a_stable_state():
    # theta0 = 180 deg: the middle root (theta(L) = 180 deg) is a saddle
    robot = presets.get("table1").robot
    tr = BranchTracker(robot)
    saddle = solve(robot, [-np.pi, 0.0], None, guess=[0.0, np.pi])
    assert saddle.success and not saddle.stable
    out = tr.start([-np.pi, 0.0], [0.0, 0.0], guess=saddle.distal_angles)
    assert not out.success and "unstable" in out.message
    assert tr.start([-np.pi, 0.0], [0.0, 0.0]).success


@pytest.mark.parametrize(("field", "value"), [("tol", 0.0), ("max_jump", -1.0),
                                             ("stability", "exact"), ("model", "planar"),
                                             ("maxiter", 0), ("max_step", 1e-9)])
def test_bad_options_name_the_field(field, value):
    with pytest.raises(ValueError, match=field if field != "model" else "planar"):
        TrackerOptions(**{field: value})


# ---- under external loads ------------------------------------------------------------------

def _lateral_tip_load(robot, a, b, frac=0.03):
    """A tip force across the tip tangent deflecting the tip by ``frac`` of the exposed length
    (sized from the solver's compliance), as the load tests do."""
    from solver import Loads, jacobian

    r0 = solve(robot, a, b)
    t = r0.tip_frame[:, 2]
    d = np.cross(t, np.cross(t, [0.0, 0.0, 1.0]))
    d /= np.linalg.norm(d)
    C = jacobian(r0).compliance[:3, :3]
    F = frac * float(r0.s[-1]) / np.linalg.norm(C @ d)
    return Loads(tip_force=tuple(F * d))


def test_loaded_tracker_agrees_with_follow_under_the_same_load():
    # the Table 1 pair rotated through its fold under a lateral tip force: the tracker's
    # fast path (Newton from the previous loaded state) and full tracker against solver.follow
    from solver import follow

    robot = presets.get("table1").robot
    b = np.zeros(2)
    loads = _lateral_tip_load(robot, np.zeros(2), b)
    tr = BranchTracker(robot)
    start = tr.start([0.0, 0.0], b, loads=loads)
    assert start.success and tr.loads is loads
    ref0 = solve(robot, [0.0, 0.0], b, loads=loads)
    # one equilibrium, each side converged to the Newton tolerance
    np.testing.assert_allclose(tr.tip_position, ref0.tip_position, atol=1e-9)
    ths = np.radians(np.arange(0.0, 235.0, 5.0))
    rot = np.stack([-ths, np.zeros_like(ths)], axis=1)
    fr = follow(robot, (rot, np.zeros_like(rot)), loads=loads, start=ref0)
    assert fr.success
    snaps, followed = 0, 0
    for k in range(1, len(ths)):
        out = tr.step(rot[k], b)
        assert out.success, out.message
        snaps += len(out.snaps)
        followed += out.status == STATUS_FOLLOWED
        # the same branch (the same equilibrium to the Newton tolerances, 1e-9 rad)
        np.testing.assert_allclose(out.tip_position, fr.states[k].tip_position, atol=1e-8)
    assert snaps == len(fr.snaps) == 1  # the fold survives a 3 % lateral load
    assert followed >= len(ths) - 4  # the fast path carries the steps away from the fold
    assert tr.stable()


def test_unloaded_start_after_a_loaded_one_is_the_plain_tracker():
    robot = presets.get("three_tube").robot
    b = presets.get("three_tube").beta()
    a = np.array([0.3, 1.0, -0.5])
    tr, plain = BranchTracker(robot), BranchTracker(robot)
    assert tr.start(a, b, loads=_lateral_tip_load(robot, a, b)).success
    loaded_tip = tr.tip_position
    assert tr.start(a, b).success and tr.loads is None
    assert plain.start(a, b).success
    assert np.linalg.norm(loaded_tip - plain.tip_position) > 1e-4  # the load did deflect
    a2 = a + 0.05
    out, ref = tr.step(a2, b), plain.step(a2, b)
    assert out.status == STATUS_FOLLOWED
    np.testing.assert_array_equal(out.tip_position, ref.tip_position)


def test_batch_with_loaded_rows_equals_single_trackers():
    robot = presets.get("three_tube").robot
    b = presets.get("three_tube").beta()
    starts = np.array([[0.3, 1.0, -0.5], [0.0, 0.5, 0.2], [1.0, -0.4, 0.3]])
    loads = [None, _lateral_tip_load(robot, starts[1], b), None]
    bt = BatchTracker(3)
    singles = [BranchTracker(robot) for _ in range(3)]
    for i in range(3):
        assert bt.start(i, robot, starts[i], b, loads=loads[i]).success
        assert singles[i].start(starts[i], b, loads=loads[i]).success
    A, B = starts.copy(), np.tile(b, (3, 1))
    for _ in range(5):
        A = A + np.array([0.05, -0.05, 0.02])
        out = bt.step(A, B)
        for i in range(3):
            ref = singles[i].step(A[i], B[i])
            assert out.success[i] and ref.success
            np.testing.assert_array_equal(out.tip_positions[i], ref.tip_position)
            np.testing.assert_array_equal(bt.tracker(i).positions, singles[i].positions)
    assert bt.tracker(1).loads is loads[1]
