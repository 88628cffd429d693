"""Segment distances and clearances of cannula_env.obstacles: brute-force sampling, closed forms,
degenerate and parallel segments, the channel, and the Obstacles container."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cannula_env.obstacles import (
    Obstacles,
    clearances,
    point_segment_distance,
    resample_polyline,
    segment_distance,
)


def brute(p0, p1, q0, q1, samples: int = 201) -> tuple[float, float]:
    """Min distance over ``samples`` equally spaced points on each segment, and the bound on its
    excess over the exact distance: the nearest grid points to the exact closest pair are at
    most half a grid step away on each segment, and the distance is 1-Lipschitz in each point."""
    s = np.linspace(0.0, 1.0, samples)[:, None]
    a, b = p0 + s * (p1 - p0), q0 + s * (q1 - q0)
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1).min()
    h = (np.linalg.norm(p1 - p0) + np.linalg.norm(q1 - q0)) / (2 * (samples - 1))
    return float(d), float(h)


def _cases(rng: np.random.Generator) -> list[tuple[np.ndarray, ...]]:
    cases = [tuple(rng.normal(0, 0.02, (4, 3))) for _ in range(40)]
    p0, d = rng.normal(0, 0.02, 3), rng.normal(0, 0.02, 3)
    off = np.cross(d, rng.normal(size=3))
    cases += [
        (p0, p0 + d, p0 + off, p0 + off + 0.5 * d),            # parallel, overlapping
        (p0, p0 + d, p0 + off + 1.5 * d, p0 + off + 2.5 * d),  # parallel, apart along them
        (p0, p0 + d, p0 + 1.2 * d, p0 + 3 * d),                # collinear, disjoint
        (p0, p0 + d, p0 + 0.3 * d, p0 + 0.6 * d),              # collinear, nested
        (p0, p0, p0 + off, p0 + off + d),                      # a point and a segment
        (p0 + off, p0 + off + d, p0, p0),                      # a segment and a point
        (p0, p0, p0 + off, p0 + off),                          # two points
        (p0, p0 + d, p0 + off, p0 + off + d * (1 + 1e-9)),     # nearly parallel
    ]
    return cases


def test_segment_distance_matches_brute_force_batched():
    cases = _cases(np.random.default_rng(0))
    p0, p1, q0, q1 = (np.array(c) for c in zip(*cases, strict=True))
    exact = segment_distance(p0, p1, q0, q1)
    assert exact.shape == (len(cases),)
    for k, c in enumerate(cases):
        d, h = brute(*c)
        # the exact value is a distance the sampling can only overestimate; rounding ~1e-17 m
        assert exact[k] <= d + 1e-15, k
        assert d - exact[k] <= h + 1e-15, (k, d - exact[k], h)
        # symmetric in the two segments and in each one's ends
        assert segment_distance(c[2], c[3], c[0], c[1]) == pytest.approx(exact[k], abs=1e-15)
        assert segment_distance(c[1], c[0], c[3], c[2]) == pytest.approx(exact[k], abs=1e-15)


def test_segment_distance_closed_forms():
    z = np.zeros(3)
    ex, ey, ez = np.eye(3)
    # perpendicular segments crossing over each other at height 0.3: 0.3
    assert segment_distance(-ex, ex, 0.3 * ez - ey, 0.3 * ez + ey) == pytest.approx(0.3,
                                                                                  rel=1e-15)
    # crossing segments: 0
    assert segment_distance(-ex, ex, -ey, ey) == 0.0
    # parallel overlapping at distance 0.2: 0.2 (any s is a minimiser)
    assert segment_distance(z, ex, 0.2 * ey + 0.5 * ex, 0.2 * ey + 3 * ex) == pytest.approx(
        0.2, rel=1e-15)
    # parallel, apart: the gap between the nearest ends, hypot(0.5, 0.2)
    assert segment_distance(z, ex, 0.2 * ey + 1.5 * ex, 0.2 * ey + 3 * ex) == pytest.approx(
        math.hypot(0.5, 0.2), rel=1e-15)
    # a skew pair whose line-closest points lie outside one segment: an end's projection
    assert segment_distance(z, ex, 2 * ex + ey + ez, 2 * ex + ey + 2 * ez) == pytest.approx(
        math.sqrt(3.0), rel=1e-15)
    # point to segment: interior projection and beyond an end
    assert point_segment_distance(0.4 * ex + 0.3 * ey, z, ex) == pytest.approx(0.3, rel=1e-15)
    assert point_segment_distance(1.3 * ex + 0.4 * ey, z, ex) == pytest.approx(0.5, rel=1e-15)
    # broadcasting: (5, 1, 3) against (1, 4, 3) -> (5, 4)
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(5, 1, 3)), rng.normal(size=(5, 1, 3))
    c, d = rng.normal(size=(1, 4, 3)), rng.normal(size=(1, 4, 3))
    out = segment_distance(a, b, c, d)
    assert out.shape == (5, 4)
    assert out[2, 3] == segment_distance(a[2, 0], b[2, 0], c[0, 3], d[0, 3])


def _straight(length: float, points: int = 50) -> np.ndarray:
    return np.stack([np.zeros(points), np.zeros(points), np.linspace(0, length, points)], 1)


def test_clearance_straight_tubes_beside_a_sphere_closed_form():
    # two tubes along z: the outer (radius 0.95 mm) to 30 mm, the inner (0.4 mm) to 50 mm
    radii = [0.4e-3, 0.95e-3]
    tubes = [_straight(0.05), _straight(0.03, 17)]
    x0, rad = 0.006, 0.002
    spheres = Obstacles.spheres([[x0, 0, 0.02], [0, x0, 0.04], [0.003, 0, 0.056]],
                                [rad, rad, rad])
    c = clearances(spheres, tubes, radii)
    # beside the outer tube; beside the inner tube only; beyond the tip (its end cap)
    expect = [x0 - rad - radii[1], x0 - rad - radii[0], math.hypot(0.003, 0.006) - rad
              - radii[0]]
    assert np.allclose(c, expect, rtol=0, atol=1e-15)
    # a capsule across the backbone: its core 2 mm from the axis at the closest point
    cap = Obstacles("capsules", [[0.002, -0.01, 0.01]], [[0.002, 0.01, 0.01]], [0.001])
    assert clearances(cap, tubes, radii)[0] == pytest.approx(0.002 - 0.001 - radii[1],
                                                             abs=1e-15)
    # overlap: negative, the penetration depth
    on = Obstacles.spheres([[0.0005, 0, 0.045]], [0.001])
    assert clearances(on, tubes, radii)[0] == pytest.approx(0.0005 - 0.001 - radii[0],
                                                            abs=1e-15)


def test_channel_clearance_closed_form():
    # a straight channel of radius 3 mm along z; the backbone parallel, 1 mm off its axis
    channel = Obstacles.channel(_straight(0.06, 7), 0.003)
    assert len(channel) == 6 and channel.kind == "channel"
    backbone = _straight(0.05) + [0.001, 0.0, 0.0]
    c = clearances(channel, [backbone], [0.4e-3])
    assert c.shape == (1,) and c[0] == pytest.approx(0.003 - 0.001 - 0.4e-3, abs=1e-15)
    # a backbone leaving through the end cap: the cap is a hemisphere about the last point
    out = np.vstack([_straight(0.06), [[0.0, 0.0, 0.065]]])
    assert clearances(channel, [out], [0.4e-3])[0] == pytest.approx(0.003 - 0.005 - 0.4e-3,
                                                                    abs=1e-15)


def test_resample_polyline_equal_arc_length():
    t = np.linspace(0, math.pi / 2, 400)
    arc = np.stack([np.sin(t), np.zeros_like(t), 1 - np.cos(t)], 1) * 0.1
    q = resample_polyline(arc, 5)
    assert np.allclose(q[0], arc[0]) and np.allclose(q[-1], arc[-1])
    steps = np.linalg.norm(np.diff(q, axis=0), axis=1)
    # equal arc-length spacing on a circle gives equal chords (to the input's chord error)
    assert np.ptp(steps) < 1e-6


def test_obstacles_validation_and_round_trip():
    sph = Obstacles.spheres([[0, 0, 0.05], [0.01, 0, 0.05]], [0.002, 0.003])
    back = Obstacles.from_value(sph.as_dict())
    assert np.array_equal(back.starts, sph.starts) and np.array_equal(back.radii, sph.radii)
    f = sph.features(4)
    assert f.shape == (4, 8) and np.array_equal(f[:, 7], [1, 1, 0, 0])
    assert np.array_equal(f[1], [0.01, 0, 0.05, 0.01, 0, 0.05, 0.003, 1])
    with pytest.raises(ValueError, match="radii"):
        Obstacles.spheres([[0, 0, 0]], [0.0])
    with pytest.raises(ValueError, match="kind"):
        Obstacles("boxes", [[0, 0, 0]], [[0, 0, 0]], [1.0])
    with pytest.raises(ValueError, match="spheres"):
        Obstacles("spheres", [[0, 0, 0]], [[0, 0, 1]], [1.0])
    with pytest.raises(ValueError, match="connected"):
        Obstacles("channel", [[0, 0, 0], [0, 0, 2]], [[0, 0, 1], [0, 0, 3]], [1.0, 1.0])
    with pytest.raises(ValueError, match="same k"):
        Obstacles("capsules", [[0, 0, 0]], [[0, 0, 1]], [1.0, 2.0])
    with pytest.raises(ValueError, match="do not fit"):
        sph.features(1)
    with pytest.raises(ValueError, match="keys"):
        Obstacles.from_value({"kind": "spheres"})
