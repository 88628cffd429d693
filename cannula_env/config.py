"""Configuration of the reaching environments: one frozen, keyword-only dataclass.

Every field is JSON-serialisable (numbers, strings, lists, dicts, None), so the environments can be
registered and created with ``gym.make("cannula_env/CannulaReach-v0", **kwargs)``, pickled for
subprocess vector envs and written to a run folder. Validation names the field and its range.
Lengths are in metres, angles in radians.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from solver.validation import check_number as _finite

from .family import FAMILY, FamilyConfig

__all__ = ["EnvConfig", "Curriculum", "TipLoad", "PathConfig", "PoseConfig", "ConstrainedConfig",
           "PATHS", "COLLISION_MODES", "OBSTACLE_KINDS",
           "PLACEMENTS", "DR_KEYS", "DYNAMICS", "REWARD_TYPES",
           "INITIAL_STATES", "GOAL_SAMPLING", "STABILITY_TESTS"]

DYNAMICS = ("mujoco", "solver")
REWARD_TYPES = ("dense", "sparse")
INITIAL_STATES = ("random", "fixed")
GOAL_SAMPLING = ("workspace", "fixed")
STABILITY_TESTS = ("det", "full")
#: Tube parameters that domain randomisation may scale (relative half-widths).
DR_KEYS = ("youngs_modulus", "shear_modulus", "precurvature")
CURRICULUM_SCHEDULES = ("linear", "exponential")
#: Reference paths of ``CannulaPathFollow-v0``.
PATHS = ("line", "circle", "helix", "spline")
#: Where ``CannulaPathFollow-v0`` puts its path.
PLACEMENTS = ("start", "workspace", "fixed")


@dataclass(frozen=True, kw_only=True)
class Curriculum:
    """Tolerance curriculum: the success tolerance shrinks from ``start`` to ``end``.

    Parameters
    ----------
    start : float
        Tolerance at step 0 [m] (e.g. 0.02).
    end : float
        Final tolerance [m] (e.g. 0.001), 0 < end <= start.
    steps : int
        Environment steps (counted by each env instance, across episodes) over which the tolerance
        goes from ``start`` to ``end``; constant ``end`` afterwards.
    schedule : {"linear", "exponential"}
        Linear or geometric interpolation.
    """

    start: float = 0.02
    end: float = 0.001
    steps: int = 200_000
    schedule: str = "exponential"

    def __post_init__(self) -> None:
        _finite("tolerance_curriculum.start", self.start, 0.0, lo_open=True, unit=" [m]")
        _finite("tolerance_curriculum.end", self.end, 0.0, float(self.start), lo_open=True,
                unit=" [m]")
        if not isinstance(self.steps, int) or isinstance(self.steps, bool) or self.steps < 1:
            raise ValueError(f"tolerance_curriculum.steps must be an int >= 1, got {self.steps!r}")
        if self.schedule not in CURRICULUM_SCHEDULES:
            raise ValueError(f"tolerance_curriculum.schedule must be one of "
                             f"{CURRICULUM_SCHEDULES}, got {self.schedule!r}")

    def tolerance(self, step: int) -> float:
        """Tolerance [m] after ``step`` environment steps."""
        f = min(1.0, max(0.0, step / self.steps))
        if self.schedule == "linear":
            return self.start + f * (self.end - self.start)
        return self.start * (self.end / self.start) ** f


@dataclass(frozen=True, kw_only=True)
class TipLoad:
    """A tip-load disturbance: a wrench at the robot's distal end, in the base (exit) frame.

    Each episode the robot carries ``force + F`` and ``moment + M``, with F and M drawn once per
    reset uniformly in the balls of radius ``random_force`` and ``random_moment`` (tissue contact
    of unknown size and direction). The load is not observed; it is in ``info["tip_force"]`` and
    ``info["tip_moment"]``. Both dynamics carry it: the solver under the loads
    (:class:`solver.Loads`), the MuJoCo rod with ``set_tip_wrench``.

    Parameters
    ----------
    force : (3,) list of float
        Fixed tip force [N], |force| <= 10.
    moment : (3,) list of float
        Fixed tip moment [N m], |moment| <= 1.
    random_force : float
        Radius of the per-episode random force [N], in [0, 10].
    random_moment : float
        Radius of the per-episode random moment [N m], in [0, 1].
    """

    force: Any = (0.0, 0.0, 0.0)
    moment: Any = (0.0, 0.0, 0.0)
    random_force: float = 0.0
    random_moment: float = 0.0

    def __post_init__(self) -> None:
        for name, cap, unit in (("force", 10.0, "N"), ("moment", 1.0, "N m")):
            v = getattr(self, name)
            try:
                vals = tuple(float(x) for x in v)
            except TypeError:
                vals = ()
            if len(vals) != 3 or not all(math.isfinite(x) for x in vals):
                raise ValueError(f"tip_load.{name} must be 3 finite numbers [{unit}], got {v!r}")
            if math.hypot(*vals) > cap:
                raise ValueError(f"tip_load.{name} must have a norm <= {cap} [{unit}], got "
                                 f"{math.hypot(*vals):.3g}")
            object.__setattr__(self, name, vals)
        _finite("tip_load.random_force", self.random_force, 0.0, 10.0, unit=" [N]")
        _finite("tip_load.random_moment", self.random_moment, 0.0, 1.0, unit=" [N m]")

    @property
    def random(self) -> bool:
        """Whether a part is drawn per episode."""
        return self.random_force > 0 or self.random_moment > 0

    def sample(self, rng) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(tip force [N], tip moment [N m]) of one episode (``rng``: a numpy Generator; drawn
        from only where a random part is set)."""
        out = []
        for fixed, radius in ((self.force, self.random_force),
                              (self.moment, self.random_moment)):
            v = list(fixed)
            if radius > 0:
                d = rng.normal(size=3)
                d *= radius * rng.random() ** (1.0 / 3.0) / max(math.hypot(*d), 1e-300)
                v = [x + float(y) for x, y in zip(v, d, strict=True)]
            out.append(tuple(v))
        return out[0], out[1]


@dataclass(frozen=True, kw_only=True)
class EnvConfig:
    """Options of ``CannulaReach-v0`` and ``CannulaReachGoal-v0`` (see the env docstrings).

    Robot and dynamics
        robot : preset name (``solver.presets.NAMES``), default ``"three_tube"``.
        robot_file : path of a JSON robot file (overrides ``robot``; see
            :func:`solver.presets.load_file`).
        robot="family" : a new robot each episode from the seeded random design family
            (:mod:`cannula_env.family`), spaces padded to 4 tubes with the tube parameters and
            a tube mask in the observation; options in ``family``.
        family : None or a dict of :class:`cannula_env.family.FamilyConfig` fields (tube
            counts, ``split`` "train"/"heldout", design seed, number of designs, snap-free
            coupling bound); only with ``robot="family"``.
        dynamics : ``"mujoco"`` (MuJoCo rod model) or ``"solver"`` (quasi-static equilibria with
            branch following).
        segments_per_tube : MuJoCo rod resolution (segments over the longest exposed length),
            >= 4.
        mujoco_substeps : mj_steps per env step (frame skip; default 6). The rod is a damped
            dynamic system: it relaxes towards the commanded shape over a few env steps
            (``info["dynamics_settled"]``: tip speed below 1e-4 m/s at the end of the step).
        mujoco_settle : quasi-static MuJoCo dynamics instead: mj_step until the rod is static,
            up to ``mujoco_max_substeps`` (~5x slower; for sim-to-sim checks against the solver).
        mujoco_max_substeps : mj_step budget per env step with ``mujoco_settle`` (if the rod has
            not settled, ``info["dynamics_settled"]`` is False).
        mujoco_options : ``models.ModelOptions`` fields on top of the installed backend's
            dynamics defaults (``models.dynamics_options``: light, less damped vertices on the
            flex backend, MuJoCo 4; the backend's own masses on the cable backend, MuJoCo 3.x).
        solver_max_step : solver integration step [m] (solver dynamics and goal sampling);
            None (default): the solver's default for the robot (``solver.problem.auto_step``,
            ~1e-8 m tip error); 0.01 m stays within 1 um of it and is faster.
        solver_tolerance : Newton tolerance on the proximal residual [rad].
        solver_stability : ``"det"`` (sign of the Jacobian determinant along the followed branch)
            or ``"full"`` (the solver's conjugate-point test every step; slower).
    Actions and limits
        max_rotation_step : largest rotation increment per step [rad] (action 1 maps to it).
        max_translation_step : largest translation increment per step [m].
        rotation_limits : None (unlimited) or [low, high] for every tube, or one pair per tube
            [rad].
        translation_limits : None (the robot's own range, -L_i <= beta_i <= 0) or one [low, high]
            pair per tube [m], intersected with it. Nesting constraints always apply.
        min_tube_extension : every tube's tip stays at least this far beyond the exit [m].
    Episodes and goals
        initial_state : ``"random"`` (a random valid actuation each reset) or ``"fixed"``.
        initial_rotations : (n,) start rotations [rad] for ``"fixed"`` (default zeros).
        initial_translations : preset translation-set name or (n,) start translations [m]
            (default: the preset's default set).
        goal_sampling : ``"workspace"`` (tip of a random valid actuation) or ``"fixed"``.
        goal : (3,) goal [m] for ``goal_sampling="fixed"``.
        goal_max_steps : a sampled goal's actuation is at most this many env steps from the
            start actuation at the largest action (every joint moving at its max step along
            the straight line between them, which stays valid; an unlimited rotation the
            shorter way round: ``ActuationLimits.steps_between``); farther draws are drawn
            again, so every goal can be reached in time along that line (noise and snaps
            aside). The default, 80 of the registered 100-step episodes: without it 1.6 % of
            ``robot="table2"``'s and 3 % of the family's goals need more than 100 steps
            (translation ranges of 0.3 m and more at 2 mm per step); of 1,000 seeded
            ``"three_tube"`` and ``"table1"`` goals one each needs more than 80. None: any
            valid actuation.
        goal_tolerance : success distance [m] (default 1 mm).
        tolerance_curriculum : None or a dict of :class:`Curriculum` fields.
        terminate_on_success : end the episode (terminated) when the tip is within tolerance.
        observe_branch : append cos and sin of each outer tube's distal twist relative to the
            innermost tube's (n - 1 each) to the observation: the equilibrium branch the robot
            is on (the stable states of one actuation differ in it; a snap jumps it).
        observe_goal_delta : goal envs only: add the key ``"goal_delta"`` (desired_goal -
            achieved_goal, float32) to the Dict observation, so a policy sees its goal error
            directly rather than as the difference of two absolute positions. HER relabelling
            recomputes it (:class:`cannula_env.sb3.ConsistentHerReplayBuffer`).
        observe_model_step : goal envs with a point goal only: add the keys ``"model_inverse"``
            (the least-squares inverse P of the solver's tip Jacobian per action unit, (2 slots,
            3) flattened [action units per m]) and ``"model_step"`` (clip(P (desired_goal -
            achieved_goal), -1, 1): the resolved-rate action toward the goal), so that a policy
            starts from the model's step and learns what it misses (limits, the rod's dynamics,
            the last millimetre). The model uses only what the policy observes: the nominal
            robot (not its domain randomisation), the measured actuation, no loads, and its
            own equilibrium branch (``CannulaReachBase.model_jacobian``); P is zero where it
            finds no stable equilibrium. With ``robot="family"`` it is the episode's design.
            HER relabelling recomputes the step from P. It costs one solve and one Jacobian
            per step (~1.4 ms for three tubes).
        observe_stability : with ``observe_model_step``: add the key ``"model_stability"``
            (the model's stability determinant, 0 at a fold where the robot snaps, and its
            gradient per action unit, (1 + 2 slots,)) and keep the observed ``model_step``
            away from the fold to first order (:func:`cannula_env.safety.safe_step`). 2n extra
            solves per step while the determinant is below
            :data:`cannula_env.safety.STABILITY`'s influence.
        safety_filter : apply each action through the model's safety filter
            (``CannulaReachBase.safe_action``): where a margin is within its damper's
            influence, projected onto the model's linearised obstacle clearances (where there
            are obstacles) and stability determinant (where the robot is coupled past its
            bifurcation), and checked on the model's equilibrium after the step (tightened,
            halved, else held still where the check fails); each step's report is
            ``info["safety_filter"]``. The policy need not observe the margins.
            Single envs only (the native vector env refuses it).
    Reward
        reward_type : ``"dense"`` or ``"sparse"``.
        reward_dist_weight : dense reward per metre of tip error [1/m] (reward = -w d).
        reward_ctrl_weight : weight of the squared action norm.
        reward_success_bonus : added when within tolerance.
        snap_penalty : subtracted per snap event.
        limit_penalty : subtracted when an action was limited by the actuation constraints.
    Noise and domain randomisation
        observation_noise_tip : std of Gaussian noise on the observed tip position [m].
        observation_noise_rotation, observation_noise_translation : std of noise on the observed
            actuation [rad], [m].
        actuation_noise_rotation, actuation_noise_translation : std of the execution error of
            each increment [rad], [m] (the robot really moves by the perturbed amount).
        domain_randomization : {parameter: relative half-width} for parameters in ``DR_KEYS``,
            each tube's value scaled by U(1 - w, 1 + w) at every reset.
    Loads
        tip_load : None or a dict of :class:`TipLoad` fields: a tip-load disturbance (fixed
            and/or drawn per episode), in ``info["tip_force"]``/``info["tip_moment"]``.
            About 10x the cost per step with the solver dynamics.
    Rendering
        render_width, render_height : rgb_array size [px].
    """

    robot: str = "three_tube"
    robot_file: str | None = None
    family: Any = None
    dynamics: str = "mujoco"
    segments_per_tube: int = 20
    mujoco_substeps: int = 6
    mujoco_settle: bool = False
    mujoco_max_substeps: int = 60
    mujoco_options: dict | None = None
    solver_max_step: float | None = None
    solver_tolerance: float = 1e-9
    solver_stability: str = "det"
    max_rotation_step: float = 0.1
    max_translation_step: float = 2e-3
    rotation_limits: Any = None
    translation_limits: Any = None
    min_tube_extension: float = 1e-3
    initial_state: str = "random"
    initial_rotations: Any = None
    initial_translations: Any = "default"
    goal_sampling: str = "workspace"
    goal: Any = None
    goal_max_steps: int | None = 80
    goal_tolerance: float = 1e-3
    tolerance_curriculum: Any = None
    terminate_on_success: bool = False
    observe_branch: bool = False
    observe_goal_delta: bool = False
    observe_model_step: bool = False
    observe_stability: bool = False
    safety_filter: bool = False
    reward_type: str = "dense"
    reward_dist_weight: float = 100.0
    reward_ctrl_weight: float = 0.0
    reward_success_bonus: float = 0.0
    snap_penalty: float = 0.0
    limit_penalty: float = 0.0
    observation_noise_tip: float = 0.0
    observation_noise_rotation: float = 0.0
    observation_noise_translation: float = 0.0
    actuation_noise_rotation: float = 0.0
    actuation_noise_translation: float = 0.0
    domain_randomization: dict = field(default_factory=dict)
    tip_load: Any = None
    render_width: int = 480
    render_height: int = 480

    def __post_init__(self) -> None:
        from solver import presets

        if self.robot_file is None and self.robot not in presets.NAMES + (FAMILY,):
            raise ValueError(f"robot must be one of {presets.NAMES + (FAMILY,)} (or give "
                             f"robot_file), got {self.robot!r}")
        if self.robot == FAMILY and self.robot_file is None:
            self._check_family()
        elif self.family is not None:
            raise ValueError(f"family is only used with robot={FAMILY!r}; got family="
                             f"{self.family!r} with robot={self.robot!r}")
        if self.robot_file is not None and not isinstance(self.robot_file, str):
            raise ValueError(f"robot_file must be a path string, got {self.robot_file!r}")
        self._choice("dynamics", DYNAMICS)
        self._choice("solver_stability", STABILITY_TESTS)
        self._choice("initial_state", INITIAL_STATES)
        self._choice("goal_sampling", GOAL_SAMPLING)
        self._choice("reward_type", REWARD_TYPES)
        for name, low in (("segments_per_tube", 4), ("mujoco_max_substeps", 1),
                          ("mujoco_substeps", 1),
                          ("render_width", 16), ("render_height", 16)):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < low:
                raise ValueError(f"{name} must be an int >= {low}, got {v!r}")
        if self.solver_max_step is not None:
            _finite("solver_max_step", self.solver_max_step, 0.0, 0.05, lo_open=True,
                    unit=" [m]")
        _finite("solver_tolerance", self.solver_tolerance, 0.0, 1e-4, lo_open=True, unit=" [rad]")
        _finite("max_rotation_step", self.max_rotation_step, 0.0, math.pi, lo_open=True,
                unit=" [rad]")
        _finite("max_translation_step", self.max_translation_step, 0.0, 0.05, lo_open=True,
                unit=" [m]")
        _finite("min_tube_extension", self.min_tube_extension, 0.0, 0.1, unit=" [m]")
        _finite("goal_tolerance", self.goal_tolerance, 0.0, 1.0, lo_open=True, unit=" [m]")
        for name in ("reward_dist_weight", "reward_ctrl_weight", "reward_success_bonus",
                     "snap_penalty", "limit_penalty"):
            _finite(name, getattr(self, name), 0.0)
        for name in ("observation_noise_tip", "observation_noise_translation",
                     "actuation_noise_translation"):
            _finite(name, getattr(self, name), 0.0, 0.05, unit=" [m]")
        for name in ("observation_noise_rotation", "actuation_noise_rotation"):
            _finite(name, getattr(self, name), 0.0, math.pi, unit=" [rad]")
        if not isinstance(self.mujoco_settle, bool):
            raise ValueError(f"mujoco_settle must be a bool, got {self.mujoco_settle!r}")
        if not isinstance(self.observe_branch, bool):
            raise ValueError(f"observe_branch must be a bool, got {self.observe_branch!r}")
        for name in ("observe_goal_delta", "observe_model_step", "observe_stability",
                     "safety_filter"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        if self.observe_stability and not self.observe_model_step:
            raise ValueError("observe_stability needs observe_model_step=True (it constrains "
                             "the observed model step)")
        if not isinstance(self.terminate_on_success, bool):
            raise ValueError(f"terminate_on_success must be a bool, got "
                             f"{self.terminate_on_success!r}")
        if self.goal_max_steps is not None:
            from solver.validation import check_integer

            check_integer("goal_max_steps", self.goal_max_steps, 1, 1_000_000)
        if self.goal_sampling == "fixed":
            self._vector("goal", self.goal, 3, " [m]")
        elif self.goal is not None:
            raise ValueError("goal is only used with goal_sampling='fixed'; got goal="
                             f"{self.goal!r} with goal_sampling={self.goal_sampling!r}")
        if self.initial_rotations is not None:
            self._vector("initial_rotations", self.initial_rotations, None, " [rad]")
        if not isinstance(self.initial_translations, str):
            self._vector("initial_translations", self.initial_translations, None, " [m]")
        if self.rotation_limits is not None:
            self._pairs("rotation_limits", self.rotation_limits, " [rad]")
        if self.translation_limits is not None:
            self._pairs("translation_limits", self.translation_limits, " [m]", per_tube=True)
        if self.mujoco_options is not None and not isinstance(self.mujoco_options, dict):
            raise ValueError(f"mujoco_options must be a dict of models.ModelOptions fields, got "
                             f"{self.mujoco_options!r}")
        if not isinstance(self.domain_randomization, dict):
            raise ValueError("domain_randomization must be a dict {parameter: relative "
                             f"half-width}}, got {self.domain_randomization!r}")
        for k, v in self.domain_randomization.items():
            if k not in DR_KEYS:
                raise ValueError(f"domain_randomization key {k!r} unknown; choose from {DR_KEYS}")
            _finite(f"domain_randomization[{k!r}]", v, 0.0, 0.9)
        if self.tolerance_curriculum is not None:
            object.__setattr__(self, "tolerance_curriculum",
                               _sub_config("tolerance_curriculum", self.tolerance_curriculum,
                                           Curriculum))
        if self.tip_load is not None:
            norm = _sub_config("tip_load", self.tip_load, TipLoad)
            object.__setattr__(self, "tip_load", {k: list(v) if isinstance(v, tuple) else v
                                                  for k, v in norm.items()})

    def _check_family(self) -> None:
        """Options that name one robot's tubes cannot apply to a family of tube counts."""
        object.__setattr__(self, "family", _sub_config("family", self.family or {},
                                                       FamilyConfig))
        fixed = {"initial_rotations": None, "initial_translations": "default",
                 "translation_limits": None}
        for name, default in fixed.items():
            if getattr(self, name) != default:
                raise ValueError(f"{name} names one robot's tubes; robot={FAMILY!r} draws "
                                 f"robots of 2-4 tubes (leave it at {default!r})")
        if self.initial_state != "random":
            raise ValueError(f"robot={FAMILY!r} needs initial_state='random' (a fixed start "
                             f"names one robot's tubes), got {self.initial_state!r}")
        if self.rotation_limits is not None and not _is_pair(self.rotation_limits):
            raise ValueError(f"with robot={FAMILY!r} rotation_limits must be one [low, high] "
                             f"pair for every tube [rad], got {self.rotation_limits!r}")

    @property
    def family_config(self) -> FamilyConfig | None:
        """The robot family's options (``robot="family"``), or None."""
        return None if self.family is None else FamilyConfig(**self.family)

    def _choice(self, name: str, options: tuple[str, ...]) -> None:
        v = getattr(self, name)
        if v not in options:
            raise ValueError(f"{name} must be one of {options}, got {v!r}")

    @staticmethod
    def _vector(name: str, v: Any, size: int | None, unit: str) -> None:
        try:
            vals = [float(x) for x in v]
        except TypeError:
            raise ValueError(f"{name} must be a list of numbers{unit}, got {v!r}") from None
        if size is not None and len(vals) != size:
            raise ValueError(f"{name} must have {size} entries{unit}, got {v!r}")
        if not all(math.isfinite(x) for x in vals):
            raise ValueError(f"{name} must be finite{unit}, got {v!r}")

    @staticmethod
    def _pairs(name: str, v: Any, unit: str, per_tube: bool = False) -> None:
        try:
            arr = [[float(x) for x in p] for p in v] if not _is_pair(v) else [[float(x)
                                                                               for x in v]]
        except TypeError:
            raise ValueError(f"{name} must be [low, high] or a list of [low, high] pairs{unit}, "
                             f"got {v!r}") from None
        if per_tube and _is_pair(v):
            raise ValueError(f"{name} must be one [low, high] pair per tube{unit}, got {v!r}")
        for p in arr:
            if len(p) != 2 or not all(math.isfinite(x) for x in p) or p[0] > p[1]:
                raise ValueError(f"{name} entries must be finite [low, high] with low <= high"
                                 f"{unit}, got {v!r}")

    @property
    def load(self) -> TipLoad | None:
        """The tip-load disturbance, or None."""
        return None if self.tip_load is None else TipLoad(**self.tip_load)

    @property
    def curriculum(self) -> Curriculum | None:
        """The tolerance curriculum, or None."""
        if self.tolerance_curriculum is None:
            return None
        return Curriculum(**self.tolerance_curriculum)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable keyword arguments that recreate this config."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


def _sub_config(name: str, value: Any, cls: type) -> dict[str, Any]:
    """A nested option given as a dict of ``cls``'s fields (or a ``cls``), validated by ``cls``
    and returned as a plain dict (JSON-serialisable: the env kwargs stay JSON)."""
    keys = [f.name for f in dataclasses.fields(cls)]
    if isinstance(value, cls):
        value = dataclasses.asdict(value)
    if not isinstance(value, dict):
        raise ValueError(f"{name} must be None or a dict with keys {', '.join(keys)}; got "
                         f"{value!r}")
    unknown = set(value) - set(keys)
    if unknown:
        raise ValueError(f"{name} has unknown keys {sorted(unknown)}; allowed: "
                         f"{', '.join(keys)}")
    return dataclasses.asdict(cls(**value))  # validates


def _is_pair(v: Any) -> bool:
    try:
        return len(v) == 2 and all(isinstance(x, int | float) for x in v)
    except TypeError:
        return False


@dataclass(frozen=True, kw_only=True)
class PathConfig:
    """Task options of ``CannulaPathFollow-v0`` (the robot's are :class:`EnvConfig`'s).

    Parameters
    ----------
    path : {"line", "circle", "helix", "spline"}
        Reference path (default ``"circle"``).
    radius : float
        Circle and helix radius [m], in (0, 0.05]; default 0.01 (a 20 mm diameter).
    length : float
        Line length [m], in (0, 0.1]; default 0.02.
    pitch : float
        Helix rise per turn along its axis [m], in (0, 0.05]; default 0.005.
    turns : float
        Turns of the circle and the helix, in (0, 10]; default 1.
    speed : float
        Speed of the reference point along the path [m/s], in (0, 0.1]; default 0.005.
    control_period : float
        Time per env step [s], in (0, 10]; default 0.1 (the reference moves ``speed *
        control_period`` = 0.5 mm per step). The robot is quasi-static: this is the task's clock.
    placement : {"start", "workspace", "fixed"}
        ``"start"`` (default): the path begins at the tip of the start state (zero error at
        reset); ``"workspace"``: its centre (line midpoint, circle or helix centre, spline
        start) is the tip of a random valid actuation; ``"fixed"``: its centre is ``center``
        (line, circle, helix).
    center : (3,) list of float or None
        Path centre [m] for ``placement="fixed"`` (|center| <= 1).
    axis : (3,) list of float or None
        Circle normal, helix axis (the helix rises along it) or line direction (normalised);
        None: +z for the circle and the helix, +x for the line.
    spline_points : int
        Control points of the spline, in [2, 20]; default 5.
    spline_rotation_step, spline_translation_step : float
        The spline's control points are the tips of a random walk of valid actuations from
        the start (or the sampled) actuation, each step uniform in +-these per tube [rad], [m];
        in (0, pi] and (0, 0.05]; defaults 0.3 rad and 3 mm.
    lookahead : int
        Future reference points (1, 2, ... steps ahead) in the observation, in [0, 50];
        default 3.
    reward_tracking_weight : float
        Reward per metre of tracking error [1/m], >= 0 (reward_tracking = -w e); default 100.
    reachability_points : int
        Points along the path (evenly spaced in arc length up to its end, after its start) that
        a reset checks, with its start, can be reached in turn from the start actuation within
        the actuation limits
        (:func:`cannula_env.goals.trace_points`, under the episode's loads), in [0, 200]; a
        path that fails is drawn again (``info["placement_redraws"]``) with a new random start,
        family design, or path (placement ``"workspace"``, splines); with none of these to
        draw (a start given in ``reset(options=)``, or ``initial_state="fixed"`` with a
        line, circle or helix at the start or a fixed centre) the reset raises
        :class:`cannula_env.goals.PlacementError`. 0 (default): no check, and some paths leave
        the robot's reach in part (about a third of the default circles).
    reachability_tolerance : float
        Distance [m] within which a checked point counts as reached, in (0, 0.01]; default
        1e-4.
    """

    path: str = "circle"
    radius: float = 0.01
    length: float = 0.02
    pitch: float = 0.005
    turns: float = 1.0
    speed: float = 0.005
    control_period: float = 0.1
    placement: str = "start"
    center: Any = None
    axis: Any = None
    spline_points: int = 5
    spline_rotation_step: float = 0.3
    spline_translation_step: float = 0.003
    lookahead: int = 3
    reward_tracking_weight: float = 100.0
    reachability_points: int = 0
    reachability_tolerance: float = 1e-4

    def __post_init__(self) -> None:
        from solver.validation import check_integer

        if self.path not in PATHS:
            raise ValueError(f"path must be one of {PATHS}, got {self.path!r}")
        if self.placement not in PLACEMENTS:
            raise ValueError(f"placement must be one of {PLACEMENTS}, got {self.placement!r}")
        _finite("radius", self.radius, 0.0, 0.05, lo_open=True, unit=" [m]")
        _finite("length", self.length, 0.0, 0.1, lo_open=True, unit=" [m]")
        _finite("pitch", self.pitch, 0.0, 0.05, lo_open=True, unit=" [m]")
        _finite("turns", self.turns, 0.0, 10.0, lo_open=True)
        _finite("speed", self.speed, 0.0, 0.1, lo_open=True, unit=" [m/s]")
        _finite("control_period", self.control_period, 0.0, 10.0, lo_open=True, unit=" [s]")
        _finite("spline_rotation_step", self.spline_rotation_step, 0.0, math.pi, lo_open=True,
                unit=" [rad]")
        _finite("spline_translation_step", self.spline_translation_step, 0.0, 0.05,
                lo_open=True, unit=" [m]")
        _finite("reward_tracking_weight", self.reward_tracking_weight, 0.0, unit=" [1/m]")
        check_integer("spline_points", self.spline_points, 2, 20)
        check_integer("lookahead", self.lookahead, 0, 50)
        check_integer("reachability_points", self.reachability_points, 0, 200)
        _finite("reachability_tolerance", self.reachability_tolerance, 0.0, 0.01, lo_open=True,
                unit=" [m]")
        if self.placement == "fixed":
            if self.path == "spline":
                raise ValueError("placement='fixed' needs a line, circle or helix path (a spline "
                                 "is built from the robot's own tips: placement 'start' or "
                                 "'workspace')")
            EnvConfig._vector("center", self.center, 3, " [m]")
            if math.hypot(*(float(x) for x in self.center)) > 1.0:
                raise ValueError(f"center must lie within 1 m of the exit [m], got "
                                 f"{self.center!r}")
        elif self.center is not None:
            raise ValueError(f"center is only used with placement='fixed'; got center="
                             f"{self.center!r} with placement={self.placement!r}")
        if self.axis is not None:
            EnvConfig._vector("axis", self.axis, 3, "")
            if math.hypot(*(float(x) for x in self.axis)) < 1e-9:
                raise ValueError(f"axis must be a non-zero 3-vector, got {self.axis!r}")


@dataclass(frozen=True, kw_only=True)
class PoseConfig:
    """Task options of ``CannulaReachPose-v0`` (the position tolerance is
    :class:`EnvConfig`'s ``goal_tolerance``, 1 mm, with its curriculum).

    Parameters
    ----------
    angle_tolerance : float
        Success angle between the tip tangent and the goal direction [rad], in (0, pi];
        default 5 degrees (0.0873 rad).
    reward_angle_weight : float
        Dense reward per radian of direction error [1/rad], >= 0 (reward_angle = -w theta);
        default 1 (5 degrees cost about as much as 1 mm at ``reward_dist_weight`` = 100 /m).
    """

    angle_tolerance: float = math.radians(5.0)
    reward_angle_weight: float = 1.0

    def __post_init__(self) -> None:
        _finite("angle_tolerance", self.angle_tolerance, 0.0, math.pi, lo_open=True,
                unit=" [rad]")
        _finite("reward_angle_weight", self.reward_angle_weight, 0.0, unit=" [1/rad]")


def split_config(kwargs: dict[str, Any], task: type, env_id: str,
                 unused: tuple[str, ...] = ()) -> tuple[EnvConfig, Any]:
    """(EnvConfig, task config) from an env's flat keyword arguments; ``unused`` names
    EnvConfig fields that mean nothing for the task (an error if given)."""
    names = {f.name for f in dataclasses.fields(task)}
    bad = sorted(set(kwargs) & set(unused))
    if bad:
        raise ValueError(f"{', '.join(bad)}: not an option of {env_id} (its task options: "
                         f"{', '.join(sorted(names))})")
    env_kw = {k: v for k, v in kwargs.items() if k not in names}
    task_kw = {k: v for k, v in kwargs.items() if k in names}
    return EnvConfig(**env_kw), task(**task_kw)


#: How ``CannulaReachConstrained-v0`` treats a collision.
COLLISION_MODES = ("penalty", "terminate")
#: Obstacle kinds of ``CannulaReachConstrained-v0``: capsules the backbone must stay out of
#: (``"spheres"``, ``"capsules"``) or a channel it must stay inside.
OBSTACLE_KINDS = ("spheres", "capsules", "channel")


def _range(name: str, v: Any, lo: float, hi: float, unit: str) -> tuple[float, float]:
    """A [low, high] pair within [lo, hi] with low <= high, as a tuple."""
    if not _is_pair(v):
        raise ValueError(f"{name} must be a [low, high] pair{unit}, got {v!r}")
    a = _finite(f"{name}[0]", v[0], lo, hi, unit=unit)
    b = _finite(f"{name}[1]", v[1], lo, hi, unit=unit)
    if a > b:
        raise ValueError(f"{name} must have low <= high{unit}, got {v!r}")
    return a, b


@dataclass(frozen=True, kw_only=True)
class ConstrainedConfig:
    """Task options of ``CannulaReachConstrained-v0`` (the robot's are :class:`EnvConfig`'s).

    Clearances count the tubes' outer radii: the clearance of a tube from an obstacle is the
    distance from its backbone polyline to the obstacle's surface minus the tube's outer radius.

    Parameters
    ----------
    obstacles : {"spheres", "capsules", "channel"}
        ``"spheres"`` (default) or ``"capsules"`` beside the straight path from the start tip to
        the goal; or a ``"channel"`` (a tube of ``channel_radius`` around the goal's backbone)
        that the whole backbone must stay inside.
    count : [low, high] of int
        Obstacles per episode, uniform in [low, high], within [1, 8]; default [1, 3]
        (spheres and capsules).
    radius : [low, high] of float
        Sphere and capsule radii [m], within [1e-4, 0.05]; default [0.002, 0.006].
    capsule_length : [low, high] of float
        Capsule core lengths [m], within [0, 0.1]; default [0.01, 0.03].
    path_clearance : [low, high] of float
        Clearance of the straight tip path (start tip to goal, with the innermost tube's
        radius) from each obstacle's surface [m], within [-0.02, 0.05]; default [0, 0.004]
        (negative: the obstacle blocks the straight path).
    path_fraction : [low, high] of float
        Where along the straight tip path each obstacle stands (0 the start tip, 1 the goal),
        within [0, 1]; default [0.2, 0.8].
    margin : float
        Least clearance [m] of every obstacle (or the channel's wall) from the start backbone
        and from the goal's backbone (the solver's equilibrium at the goal actuation), in
        [0, 0.02]; default 0.001. So the goal is reachable without collision, and the episode
        starts without one.
    channel_radius : float
        Channel radius [m], in (0, 0.05]; default 0.005. It must exceed the outermost tube's
        radius plus ``margin``.
    channel_points : int
        Points of the channel's centreline (equally spaced in arc length along the goal's
        backbone), in [2, 64]; default 16.
    channel_rotation_offset, channel_translation_offset : float
        With a channel, the goal actuation is the start's plus offsets uniform in +-these per
        tube [rad], [m] (stopped at the actuation limits), redrawn until the start backbone
        fits in the channel with ``margin``; in [0, pi] and [0, 0.05]; defaults 0.6 rad, 10 mm
        (goals a median 4.4 mm from the start tip, ~8 draws per reset on ``three_tube``).
    collision : {"penalty", "terminate"}
        A collision (clearance < 0 at the end of a step) costs ``collision_penalty`` for that
        step (``"penalty"``, default) or also ends the episode (``"terminate"``).
    collision_penalty : float
        Reward per step in collision, >= 0 (reward_collision = -collision_penalty); default 1.
        With ``"terminate"`` and the sparse reward it should exceed the steps left (e.g. 100),
        or ending the episode early pays.
    placement_tries : int
        Goal and obstacle draws before reset gives up (RuntimeError), in [1, 10000]; default
        200.
    observe_clearance : bool
        With ``observe_model_step``: add the key ``"model_clearance"`` (per obstacle row the
        model's clearance [m] and its gradient per action unit [m]: the linearised whole-body
        constraints) and keep the observed ``model_step`` clear of the obstacles to first order
        (:func:`cannula_env.safety.safe_step`). 2n extra solves per step while an obstacle is
        within :data:`cannula_env.safety.CLEARANCE`'s influence of the model's body. Default
        False.
    """

    obstacles: str = "spheres"
    count: Any = (1, 3)
    radius: Any = (0.002, 0.006)
    capsule_length: Any = (0.01, 0.03)
    path_clearance: Any = (0.0, 0.004)
    path_fraction: Any = (0.2, 0.8)
    margin: float = 0.001
    channel_radius: float = 0.005
    channel_points: int = 16
    channel_rotation_offset: float = 0.6
    channel_translation_offset: float = 0.01
    collision: str = "penalty"
    collision_penalty: float = 1.0
    placement_tries: int = 200
    observe_clearance: bool = False

    def check_with(self, config: EnvConfig) -> None:
        """Raise ValueError for an option that conflicts with the env's ``config`` (the one
        check of the env and of :func:`cannula_env.validate_env_kwargs`)."""
        if self.observe_clearance and not config.observe_model_step:
            raise ValueError("observe_clearance needs observe_model_step=True (it constrains "
                             "the observed model step)")

    def __post_init__(self) -> None:
        from solver.validation import check_integer

        if self.obstacles not in OBSTACLE_KINDS:
            raise ValueError(f"obstacles must be one of {OBSTACLE_KINDS}, got "
                             f"{self.obstacles!r}")
        if self.collision not in COLLISION_MODES:
            raise ValueError(f"collision must be one of {COLLISION_MODES}, got "
                             f"{self.collision!r}")
        if not _is_pair(self.count):
            raise ValueError(f"count must be a [low, high] pair of integers, got {self.count!r}")
        lo = check_integer("count[0]", self.count[0], 1, 8)
        hi = check_integer("count[1]", self.count[1], 1, 8)
        if lo > hi:
            raise ValueError(f"count must have low <= high, got {self.count!r}")
        object.__setattr__(self, "count", (lo, hi))
        for name, a, b, unit in (("radius", 1e-4, 0.05, " [m]"),
                                 ("capsule_length", 0.0, 0.1, " [m]"),
                                 ("path_clearance", -0.02, 0.05, " [m]"),
                                 ("path_fraction", 0.0, 1.0, "")):
            object.__setattr__(self, name, _range(name, getattr(self, name), a, b, unit))
        _finite("margin", self.margin, 0.0, 0.02, unit=" [m]")
        _finite("channel_radius", self.channel_radius, 0.0, 0.05, lo_open=True, unit=" [m]")
        check_integer("channel_points", self.channel_points, 2, 64)
        _finite("channel_rotation_offset", self.channel_rotation_offset, 0.0, math.pi,
                unit=" [rad]")
        _finite("channel_translation_offset", self.channel_translation_offset, 0.0, 0.05,
                unit=" [m]")
        _finite("collision_penalty", self.collision_penalty, 0.0)
        check_integer("placement_tries", self.placement_tries, 1, 10000)
        if not isinstance(self.observe_clearance, bool):
            raise ValueError(f"observe_clearance must be a bool, got {self.observe_clearance!r}")

    @property
    def rows(self) -> int:
        """Obstacle rows of the observation: the most obstacles, or the channel's segments."""
        return self.channel_points - 1 if self.obstacles == "channel" else self.count[1]
