"""A family of robots for multi-robot reaching: ``robot="family"``.

Each episode the env draws a robot from the seeded random design family of
:func:`solver.designs.random_design` (2-4 nested stock Nitinol tubes, E 50-70 GPa, precurvature
2-25 1/m, curved lengths 20-150 mm, straight transmissions; ranges in :mod:`solver.designs`).

Designs. Design ``k`` of a family is the first design of the random stream
``numpy.random.default_rng([seed, k])`` that (1) has a tube count uniform in ``tubes`` (drawn
first, so every count is equally likely whatever the rejections below), (2) belongs to the
configured ``split`` and (3) is snap-free over the actuation range (``max_coupling``). So a
design is a pure function of (``seed``, ``k``, ``split``, the options) and an env seeded with
``reset(seed=)`` replays the same robots. With ``size`` the family is the finite set of designs
``0 .. size - 1`` (each episode picks one uniformly); without, the key is a 63-bit draw (a new
robot nearly every episode).

Split. :func:`design_split` puts a robot in ``"heldout"`` when the first 64 bits of the SHA-256
of its tube set (tube count; per tube outer and inner diameter, Young's and shear moduli,
straight and curved lengths, as float64) fall below ``heldout_fraction`` of the range, else in
``"train"``. The split is a property of the tubes themselves, not of the stream or seed they
came from, so no tube set can be drawn by both splits (disjoint by construction, whatever the
seeds); the precurvature is left out so that the snap-free scaling below cannot move a robot
across. Held-out robots come from the same distribution, which is what a generalisation test
needs.

Snap-free. Most designs of the random family are coupled past their bifurcation somewhere in
their actuation range (chi >= 0.9 for 36 of 50 two-tube designs, 44 of 50 three-tube and 49 of
50 four-tube ones: ``scripts/bench_family.py``), so rejecting them would leave few designs and
hardly any with four tubes.
Instead, with ``max_coupling`` (default 0.9) every precurvature of a design is scaled by one
factor f <= 1, the largest for which its pairwise coupling ratio chi = lambda / lambda* (paper
eq. 32 and 45, with the transmissions' torsional compliance; :func:`solver.designs.coupling`)
stays below ``max_coupling`` at the corners of the translation range (:func:`nesting_corners`)
and at ``coupling_samples`` random valid translations of the env's actuation range: the
pairwise estimate then predicts a single equilibrium at every rotation (chi < 1). lambda
scales with f and lambda* = arctan(1 / (f sqrt(a) l_eff)), so f follows from one coupling
evaluation per translation. For three and four tubes chi is an estimate (the other tubes'
torsion is ignored), hence the margin below 1. ``max_coupling=None`` keeps the family's
precurvatures (snapping designs too: the dynamics then snap at folds, as on the ``table1``
preset).

Padding. Spaces are sized for :data:`MAX_TUBES` tubes whatever the episode's robot: tube slot
``i`` is tube ``i`` counted from the innermost; slots beyond the robot's ``n`` are absent
(``mask`` 0), their actions ignored and their observation entries 0. :func:`tube_features`
gives the normalised tube parameters the observation carries (:data:`TUBE_FEATURES`).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from solver import Robot
from solver import designs as _designs
from solver.validation import check_integer, check_number

from .actuation import ActuationLimits

__all__ = ["FAMILY", "MAX_TUBES", "SPLITS", "TUBE_FEATURES", "FamilyConfig", "RobotFamily",
           "design_split", "tube_features", "max_design_length", "nesting_corners"]

#: The ``robot`` value that selects the family.
FAMILY = "family"
#: Tube slots of the padded spaces (the design family's largest robot).
MAX_TUBES = 4
SPLITS = ("train", "heldout")
#: Per-tube entries of the observation's tube block, each scaled by the family's largest value
#: (so within [0, 1] for every design of the family): curved length / 150 mm, straight length /
#: the longest tube the family can have (660 mm), precurvature / 25 1/m, the tube's share of
#: the bending stiffness EI_i / sum_k EI_k, outer diameter / the largest stock diameter (3 mm).
TUBE_FEATURES = ("curved_length", "straight_length", "precurvature", "bending_share",
                 "outer_diameter")


def max_design_length() -> float:
    """The longest tube a family design can have [m] (innermost tube of four: the outer tube's
    longest curved and straight parts, plus the largest extra length three times)."""
    return float(_designs.CURVED_LENGTH[1] + _designs.STRAIGHT_OUTER[1]
                 + (MAX_TUBES - 1) * _designs.EXTRA_LENGTH[1])


_SCALES = np.array([_designs.CURVED_LENGTH[1], max_design_length(), _designs.PRECURVATURE[1],
                    1.0, max(od for od, _ in _designs.STOCK_TUBES)])


@dataclass(frozen=True, kw_only=True)
class FamilyConfig:
    """Options of ``robot="family"`` (``EnvConfig(family={...})``; module docstring).

    Parameters
    ----------
    tubes : [low, high] of int
        Tube counts, uniform in [low, high], within [2, 4]; default [2, 4].
    split : {"train", "heldout"}
        Which robots the env draws (:func:`design_split`); default ``"train"``.
    heldout_fraction : float
        Share of the tube sets held out, in [0.01, 0.99]; default 0.2. Train and held-out envs
        must use the same value (it defines the split).
    seed : int
        Design stream, in [0, 2**32); default 0.
    size : int or None
        Number of designs (keys 0 .. size - 1), in [1, 10**6]; None (default): a new design
        nearly every episode.
    max_coupling : float or None
        Coupling ratio chi every design is kept below over its actuation range by scaling its
        precurvatures down, in (0, 10]; default 0.9 (snap-free); None: the family's own
        precurvatures (snapping designs too).
    coupling_samples : int
        Random valid translations the coupling is evaluated at (besides the corners), in
        [0, 256]; default 8.
    """

    tubes: Any = (2, 4)
    split: str = "train"
    heldout_fraction: float = 0.2
    seed: int = 0
    size: int | None = None
    max_coupling: float | None = 0.9
    coupling_samples: int = 8

    def __post_init__(self) -> None:
        try:
            lo, hi = (int(x) for x in self.tubes)
            ok = all(float(x) == int(x) for x in self.tubes)
        except (TypeError, ValueError):
            ok = False
        if not ok or not 2 <= lo <= hi <= MAX_TUBES:
            raise ValueError(f"family.tubes must be [low, high] tube counts with 2 <= low <= "
                             f"high <= {MAX_TUBES}, got {self.tubes!r}")
        object.__setattr__(self, "tubes", [lo, hi])
        if self.split not in SPLITS:
            raise ValueError(f"family.split must be one of {SPLITS}, got {self.split!r}")
        check_number("family.heldout_fraction", self.heldout_fraction, 0.01, 0.99)
        check_integer("family.seed", self.seed, 0, 2**32 - 1)
        if self.size is not None:
            check_integer("family.size", self.size, 1, 10**6)
        if self.max_coupling is not None:
            check_number("family.max_coupling", self.max_coupling, 0.0, 10.0, lo_open=True)
        check_integer("family.coupling_samples", self.coupling_samples, 0, 256)


def _parameters(robot: Robot) -> NDArray[np.float64]:
    rows = [float(robot.n)]
    for t in robot.tubes:
        rows += [t.outer_diameter, t.inner_diameter, t.youngs_modulus, t.shear,
                 t.straight_length, t.curved_length]
    return np.array(rows, dtype=np.float64)


def design_split(robot: Robot, heldout_fraction: float = 0.2) -> str:
    """``"heldout"`` or ``"train"``: the split a robot's tube set belongs to (module
    docstring; the precurvature does not enter)."""
    digest = hashlib.sha256(_parameters(robot).tobytes()).digest()
    u = int.from_bytes(digest[:8], "big") / 2.0**64
    return "heldout" if u < heldout_fraction else "train"


def tube_features(robot: Robot) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Normalised tube parameters and the tube mask, padded to :data:`MAX_TUBES`.

    Returns
    -------
    features : (MAX_TUBES, len(TUBE_FEATURES)) ndarray
        Row i: tube i (innermost first) in :data:`TUBE_FEATURES` order; zeros for absent tubes.
    mask : (MAX_TUBES,) ndarray
        1.0 for the robot's tubes, 0.0 for absent slots.
    """
    n = robot.n
    if n > MAX_TUBES:
        raise ValueError(f"robot has {n} tubes; the padded spaces hold {MAX_TUBES}")
    ei = robot.bending_stiffness
    feats = np.zeros((MAX_TUBES, len(TUBE_FEATURES)))
    for i, t in enumerate(robot.tubes):
        u = t.constant_precurvature
        kappa = float(np.hypot(u[0], u[1])) if u is not None else float(
            np.max(np.hypot(*t.precurvature_at(np.linspace(0.0, t.curved_length, 33)).T[:2])))
        feats[i] = [t.curved_length, t.straight_length, kappa, ei[i] / ei.sum(),
                    t.outer_diameter]
    feats[:n] /= _SCALES
    mask = np.zeros(MAX_TUBES)
    mask[:n] = 1.0
    return feats, mask


def nesting_corners(limits: ActuationLimits) -> list[NDArray[np.float64]]:
    """The 2^n vertices of a robot's valid translations without translation limits [m]: the
    outermost base at either end of its range, each inner base level with the next one's or
    behind it by the pair's length difference (tips level). The coupling ratio is largest at
    one of them in every one of 8 random designs checked against 300 random valid translations
    (2-4 tubes; where the largest sample came within 5 % of it or below)."""
    n, L = limits.n, limits.lengths
    gaps = L[:-1] - L[1:]
    out = []
    for code in range(2 ** n):
        b = np.empty(n)
        b[-1] = limits.trans_low[-1] if code & 1 else limits.trans_high[-1]
        for i in range(n - 2, -1, -1):
            b[i] = b[i + 1] - (gaps[i] if code >> (i + 1) & 1 else 0.0)
        out.append(b)
    return out


class RobotFamily:
    """The designs of one :class:`FamilyConfig` (module docstring), for an env.

    Parameters
    ----------
    config : FamilyConfig
    min_extension : float
        The env's ``min_tube_extension`` [m]: the actuation range the coupling is checked over.
    """

    #: Draws per design before giving up (the split keeps ``heldout_fraction`` or the rest).
    MAX_DRAWS = 10_000

    def __init__(self, config: FamilyConfig, min_extension: float = 1e-3):
        self.config = config
        self.min_extension = float(min_extension)
        self._cache: dict[int, Robot] = {}

    def curvature_scale(self, robot: Robot, rng: np.random.Generator) -> float:
        """The factor f in (0, 1] on every precurvature that keeps the coupling ratio chi below
        ``max_coupling`` at the corners of the translation range (:func:`nesting_corners`) and
        at ``coupling_samples`` random valid translations (drawn from ``rng``); 1 if it is
        already below."""
        limits = ActuationLimits(robot, None, None, self.min_extension)
        betas = nesting_corners(limits)
        if self.config.coupling_samples:
            betas += list(limits.sample(rng, count=self.config.coupling_samples)[1])
        lam, q = [], []
        for b in betas:
            c = _designs.coupling(robot, b)
            on = c.lam > 0
            lam.append(c.lam[on])
            q.append(1.0 / np.tan(c.critical[on]))  # sqrt(a) l_eff at f = 1
        lam_all, q_all = np.concatenate(lam), np.maximum(np.concatenate(q), 0.0)
        target = float(self.config.max_coupling)

        def chi(f: float) -> float:  # arctan2(1, x) = arctan(1 / x), pi / 2 at x = 0
            return float(np.max(f * lam_all / np.arctan2(1.0, f * q_all)))

        if lam_all.size == 0 or chi(1.0) < target:
            return 1.0
        lo, hi = 0.0, 1.0  # chi grows with f: bisection, 1e-12 relative
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if chi(mid) < target else (lo, mid)
        return lo

    def design(self, key: int) -> Robot:
        """Design ``key`` (deterministic; cached)."""
        key = int(key)
        if key in self._cache:
            return self._cache[key]
        cfg = self.config
        rng = np.random.default_rng([cfg.seed, key])
        lo, hi = cfg.tubes
        n = int(rng.integers(lo, hi + 1))
        for _ in range(self.MAX_DRAWS):
            robot = _designs.random_design(rng, n)
            if design_split(robot, cfg.heldout_fraction) == cfg.split:
                break
        else:  # pragma: no cover - a split of probability >= 1e-3 is hit long before
            raise RuntimeError(f"family: no {cfg.split} design in {self.MAX_DRAWS} draws")
        f = 1.0 if cfg.max_coupling is None else self.curvature_scale(robot, rng)
        tubes = tuple(t if f == 1.0 else t.with_(precurvature=float(t.precurvature) * f)
                      for t in robot.tubes)
        robot = Robot(tubes, name=f"family_{cfg.split}_{cfg.seed}_{key}")
        if len(self._cache) >= 4096:
            self._cache.pop(next(iter(self._cache)))
        self._cache[key] = robot
        return robot

    def sample_key(self, rng: np.random.Generator) -> int:
        """The next episode's design key (``size`` keys, or a 63-bit draw)."""
        size = self.config.size
        return int(rng.integers(size if size is not None else 2**63 - 1))
