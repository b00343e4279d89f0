"""Scenario files and the planning problems of thesis chapter 7.

A scenario (YAML, format in docs/planning.md) names a start configuration, waypoints to pass and
stop at, the horizon and time step, the obstacles, the weights and limits, and d_min. `load_scenario`
reads it strictly through workcell.config and raises `ScenarioError` (`file:line: field 'a.b':
what`) for every mistake, an unknown field included, and for a start or waypoint that is closer
than d_min to an obstacle.

A scenario splits into one `TrajectoryProblem` per path segment (between consecutive waypoints):
the quadratic cost (7.1a), the linear constraints (7.1b) and the distance constraint (7.1d)
evaluated through the C++ core (`robot.distances`, `robot.distance_gradient`). The CFS solver and
the SQP baselines work on these same objects, so they solve the same problem.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from workcell.geometry import quaternion_matrix, rpy_matrix  # noqa: F401 (part of this module's API)
import scipy.sparse as sp

from workcell import _core, config


class ScenarioError(config.ConfigError):
    """A scenario is malformed or infeasible; the message is `file:line: field 'a.b': what`."""


def _vector(section, key, value, size, positive=False, line=None):
    """`value` (field `key` of `section`) as `size` finite numbers; an entry's fault names `key[i]`."""
    line = line or getattr(value, "line", 0) or None
    if not isinstance(value, list) or len(value) != size:
        got = f"{len(value)} entries" if isinstance(value, list) else repr(value)
        section.fail(key, f"must be a list of {size} numbers, got {got}", line=line)
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            section.fail(f"{key}[{i}]", f"must be a number, got {v!r}", line=line)
        if not math.isfinite(v):
            section.fail(f"{key}[{i}]", f"must be a finite number, got {v}", line=line)
        if positive and v <= 0:
            section.fail(f"{key}[{i}]", f"must be positive, got {v:g}", line=line)
    return np.array(value, dtype=float)


def _field_vector(section, key, size, positive=False):
    return _vector(section, key, section.raw(key), size, positive)


# ---------------------------------------------------------------------------------------------
# Poses and obstacles
# ---------------------------------------------------------------------------------------------

def _pose(section):
    """4x4 pose from `position` and an optional `rpy` (rad) or `quaternion` (w x y z)."""
    T = np.eye(4)
    T[:3, 3] = _field_vector(section, "position", 3)
    if section.has("rpy") and section.has("quaternion"):
        section.fail(None, "give either 'rpy' or 'quaternion', not both")
    if section.has("rpy"):
        T[:3, :3] = rpy_matrix(*_field_vector(section, "rpy", 3))
    elif section.has("quaternion"):
        q = _field_vector(section, "quaternion", 4)
        if np.linalg.norm(q) < 1e-9:
            section.fail("quaternion", "zero quaternion")
        T[:3, :3] = quaternion_matrix(*q)
    return T


# Per obstacle type: the size keys it needs. Every type takes name, type, position, rpy or
# quaternion, and ignore_capsules.
OBSTACLE_SIZE_KEYS = {
    "sphere": ("radius",),
    "capsule": ("radius", "half_length"),
    "cylinder": ("radius", "half_length"),
    "box": ("half_extents",),
    "plane": (),
}


@dataclass(frozen=True)
class NamedObstacle:
    """An obstacle primitive of the core, with its name and the robot capsules it is not checked
    against (the table under the base turret, say)."""
    name: str
    shape: str
    obstacle: _core.Obstacle
    ignore_capsules: tuple = ()


def read_obstacle(section, capsule_names):
    """One obstacle entry (a config.Section) -> NamedObstacle. A cylinder becomes its enclosing
    capsule (conservative, as the core represents cylinders)."""
    name = section.text("name")
    shape = section.text("type")
    if shape not in OBSTACLE_SIZE_KEYS:
        section.fail("type", f"unknown obstacle type {shape!r} (known: {', '.join(OBSTACLE_SIZE_KEYS)})")
    T = _pose(section)
    size = {k: _field_vector(section, k, 3, positive=True) if k == "half_extents" else section.positive(k)
            for k in OBSTACLE_SIZE_KEYS[shape]}
    if shape == "sphere":
        obstacle = _core.Obstacle.sphere(T[:3, 3], size["radius"])
    elif shape in ("capsule", "cylinder"):
        obstacle = _core.Obstacle.capsule(T, size["half_length"], size["radius"])
    elif shape == "box":
        obstacle = _core.Obstacle.box(T, size["half_extents"])
    else:
        obstacle = _core.Obstacle.plane(T)
    ignored = section.texts("ignore_capsules", [])
    for i, capsule in enumerate(ignored):
        if capsule not in capsule_names:
            section.fail(f"ignore_capsules[{i}]", f"no robot capsule {capsule!r} (known: {', '.join(capsule_names)})",
                         line=section.line_of("ignore_capsules"))
    section.finish()
    return NamedObstacle(name, shape, obstacle, tuple(ignored))


# ---------------------------------------------------------------------------------------------
# The scenario
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Weights:
    """w1..w4 of (7.1a) and (7.8a); Q and R are the diagonals of the weighting matrices."""
    w1: float
    w2: float
    w3: float
    w4: float
    Q: np.ndarray
    R: np.ndarray


@dataclass(frozen=True)
class Limits:
    """Joint limits (7.1b): positions from the robot model, velocity and acceleration bounds."""
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


@dataclass(frozen=True)
class SolverSettings:
    """Iteration limits and tolerances shared by CFS and the baselines (docs/planning.md)."""
    max_iterations: int = 30
    cost_tolerance: float = 1e-4        # relative cost change between iterates
    step_tolerance: float = 1e-4        # rad, largest joint change between iterates
    violation_tolerance: float = 1e-3   # m, exact distance below d_min that still counts as met
    activation_distance: float = 0.15   # m above d_min: closer pairs get a linearised constraint
    time_limit_s: float = 0.0           # 0: none
    temporal_max_iterations: int = 30
    min_step_s: float = 0.004           # shortest time step the temporal layer may choose
    ompl_time_limit_s: float = 1.0      # RRTConnect's budget (baseline, and the CFS fallback)
    ompl_seed: int = 1                  # OMPL's random seed (> 0): the same seed, the same path
    ompl_range_rad: float = 0.25        # RRTConnect's longest tree edge (0: OMPL's default, ~3.5 rad here)
    between_knots: bool = True          # keep d_min between the knots too (the dense check's samples; cfs.py)
    qp_solver: str = "banded"           # CFS's QP solver: "banded" (qp.py) or "osqp" (the reference)


SETTINGS_KEYS = tuple(SolverSettings.__dataclass_fields__)
QP_SOLVERS = ("banded", "osqp")


@dataclass(frozen=True)
class Scenario:
    """A checked scenario: waypoints[0] is the start; segment i goes waypoints[i] -> [i+1]."""
    name: str
    source: str
    waypoints: np.ndarray         # (segments + 1) x dof, rad
    segment_steps: tuple          # steps per segment; they sum to the horizon
    dt: float
    d_min: float
    obstacles: tuple              # NamedObstacle
    weights: Weights
    limits: Limits
    settings: SolverSettings = field(default_factory=SolverSettings)
    description: str = ""
    moving: tuple = ()            # moving.MovingArm: other arms, on the clock of start_time
    start_time: float = 0.0       # s: when the first segment starts on the moving arms' clock

    @property
    def num_segments(self):
        return len(self.waypoints) - 1

    def segment(self, robot, i):
        """The TrajectoryProblem of segment i (0-based). With moving arms, segment i starts when
        the earlier ones end at the fixed step (they are not retimed: planner.plan_segment)."""
        return TrajectoryProblem(robot, self.waypoints[i], self.waypoints[i + 1], self.segment_steps[i], self.dt,
                                 self.obstacles, self.weights, self.limits, self.d_min, moving=self.moving,
                                 start_time=self.start_time + self.dt * sum(self.segment_steps[:i]))


def load_scenario(path, robot=None):
    """Read, parse and check a scenario file; ScenarioError `file:line: field 'a.b': what`."""
    try:
        return _read_scenario(config.load(path), robot or _core.Robot())
    except config.ConfigError as error:
        raise ScenarioError(str(error)) from None


def parse_scenario(data, source, robot):
    """A scenario from its parsed form (a dict, as in the file); `source` names it in errors."""
    try:
        return _read_scenario(config.Section(source, data, ""), robot)
    except config.ConfigError as error:
        raise ScenarioError(str(error)) from None


def _read_scenario(top, robot):
    model = robot.model
    dof = model.dof
    capsule_names = [c.name for c in model.capsules]

    start = _field_vector(top, "start", dof)
    raw_waypoints = top.raw("waypoints")
    if not isinstance(raw_waypoints, list) or not raw_waypoints:
        top.fail("waypoints", "must be a non-empty list of waypoints (joint lists or TCP poses)")
    configurations = [start]
    lines = [top.line_of("start")]
    for i, raw in enumerate(raw_waypoints):
        lines.append(getattr(raw, "line", 0) or top.line_of("waypoints"))
        configurations.append(_waypoint(top, i, raw, lines[-1], robot, configurations[-1]))
    waypoints = np.array(configurations)

    segments = len(raw_waypoints)
    horizon = top.integer("horizon")
    if horizon < 2 * segments:
        top.fail("horizon", f"must be >= {2 * segments} (two steps per segment), got {horizon}")
    obstacles = tuple(read_obstacle(o, capsule_names) for o in top.sections("obstacles"))
    names = [o.name for o in obstacles]
    for i, name in enumerate(names):
        if name in names[:i]:
            top.fail(f"obstacles[{i}].name", f"obstacle name {name!r} used twice")
    description = top.raw("description", "")
    if not isinstance(description, str):
        top.fail("description", f"must be text, got {description!r}")

    scenario = Scenario(
        name=top.text("name", Path(top.file).stem),
        description=description,
        source=top.file,
        waypoints=waypoints,
        segment_steps=_split_horizon(horizon, segments),
        dt=top.positive("dt"),
        d_min=top.number("d_min", low=0.0),
        obstacles=obstacles,
        weights=_weights(top.section("weights"), dof),
        limits=_limits(top.section("limits"), model),
        settings=_settings(top.section("solver", None)),
    )
    top.finish()
    _check_waypoints(scenario, robot, top, lines)
    return scenario


def _waypoint(top, i, raw, line, robot, previous):
    """A joint list, or a TCP pose {position, rpy|quaternion} solved by IK nearest the previous one."""
    dof = robot.model.dof
    key = f"waypoints[{i}]"
    if isinstance(raw, list):
        return _vector(top, key, raw, dof, line=line)
    if not isinstance(raw, dict):
        top.fail(key, f"must be {dof} joint angles or a TCP pose {{position, rpy}}, got {raw!r}", line=line)
    pose = config.Section(top.file, raw, key)
    T = _pose(pose)
    pose.finish()
    q = robot.ik_nearest(T, previous)
    if q is None:
        top.fail(key, "TCP pose not reachable (no IK solution within the joint limits)", line=line)
    return np.asarray(q)


def _split_horizon(horizon, segments):
    """Equal steps per segment; the first segments take the remainder."""
    base, extra = divmod(horizon, segments)
    return tuple(base + (1 if i < extra else 0) for i in range(segments))


def _weights(section, dof):
    w = {k: section.positive(k) for k in ("w1", "w2", "w3", "w4")}
    Q = _field_vector(section, "Q", dof, positive=True) if section.has("Q") else np.ones(dof)
    R = _field_vector(section, "R", dof, positive=True) if section.has("R") else np.ones(dof)
    return Weights(Q=Q, R=R, **w)


def _limits(section, model):
    dof = model.dof
    velocity = (_field_vector(section, "velocity", dof, positive=True)
                if section.has("velocity") else np.array(model.velocity_limits))
    if np.any(velocity > model.velocity_limits + 1e-9):
        j = int(np.argmax(velocity - model.velocity_limits))
        section.fail(f"velocity[{j}]", f"{velocity[j]} rad/s exceeds the robot's limit {model.velocity_limits[j]:.4f}",
                     line=section.line_of("velocity"))
    if section.has("velocity_scale"):
        scale = section.positive("velocity_scale")
        if scale > 1:
            section.fail("velocity_scale", f"must be <= 1, got {scale:g}")
        velocity = velocity * scale
    acceleration = _field_vector(section, "acceleration", dof, positive=True)
    return Limits(np.array(model.lower_limits), np.array(model.upper_limits), velocity, acceleration)


def _settings(section):
    """The solver's settings: every field optional, its default the SolverSettings one."""
    if section is None:
        return SolverSettings()
    values = {}
    for key in SETTINGS_KEYS:
        default = SolverSettings.__dataclass_fields__[key].default
        if isinstance(default, bool):
            values[key] = section.boolean(key, default)
        elif isinstance(default, str):
            values[key] = section.choice(key, QP_SOLVERS, default)
        elif isinstance(default, int):
            values[key] = section.integer(key, default, low=1)
        else:
            values[key] = section.number(key, default, low=0.0)
    return SolverSettings(**values)


def _check_waypoints(scenario, robot, top, lines):
    """Every waypoint within the joint limits and at least d_min from every obstacle."""
    limits = scenario.limits
    pairs = PairSet(robot, scenario.obstacles)
    for i, q in enumerate(scenario.waypoints):
        key = "start" if i == 0 else f"waypoints[{i - 1}]"
        below, above = q < limits.lower - 1e-9, q > limits.upper + 1e-9
        if below.any() or above.any():
            j = int(np.argmax(below | above))
            top.fail(key, f"joint_{j + 1} = {q[j]:.4f} rad is outside its limits "
                          f"[{limits.lower[j]:.4f}, {limits.upper[j]:.4f}]", line=lines[i])
        d = pairs.distances(q)
        if d.size and d.min() < scenario.d_min:
            k = int(np.argmin(d))
            top.fail(key, f"in collision: capsule '{pairs.capsule_name(k)}' is {d[k]:.4f} m from obstacle "
                          f"'{pairs.obstacle_name(k)}' (d_min {scenario.d_min} m)", line=lines[i])


# ---------------------------------------------------------------------------------------------
# Robot-obstacle pairs
# ---------------------------------------------------------------------------------------------

class PairSet:
    """The (capsule, obstacle) pairs that are checked, in the core's capsule-major order with the
    ignored pairs left out. Distances and gradients come from the C++ core, many configurations
    per call (`robot.pair_distances`): one FK per configuration and no Python loop over pairs.

    With `moving` (moving.MovingArm: another arm's capsules over time) the set also holds a pair
    per robot capsule and capsule of each moving arm, after the static pairs (indices
    `num_static` on). Their distances depend on time as well: every call then takes `times`, the
    time of each configuration (or of each knot of a path), and evaluates the moving arms'
    capsules at those times (through `robot.pair_distances_at`, one call for all configurations,
    the obstacles differing per time). Gradients are always wrt the planned robot's q only."""

    def __init__(self, robot, obstacles, moving=()):
        self.robot = robot
        self.named = tuple(obstacles)
        self.obstacles = [o.obstacle for o in self.named]
        self.capsules = [c.name for c in robot.model.capsules]
        n_obs = len(self.obstacles)
        self.pairs = [(c, o) for c, name in enumerate(self.capsules) for o in range(n_obs)
                      if name not in self.named[o].ignore_capsules]
        self.index_pairs = np.array(self.pairs, dtype=np.int32).reshape(-1, 2)   # P x 2 (capsule, obstacle)
        self.num_static = len(self.pairs)
        self._arms = robot.lever_arms()
        self.moving = tuple(moving)
        # Moving pairs (capsule, arm, arm's capsule); `_block` places arm m's capsule j in the
        # concatenation of every arm's capsules at one time.
        offsets = np.cumsum([0] + [len(a) for a in self.moving])
        self._block_size = int(offsets[-1])
        self.moving_pairs = [(c, m, j) for c in range(len(self.capsules)) for m, arm in enumerate(self.moving)
                             for j in range(len(arm))]
        mp = np.array(self.moving_pairs, dtype=np.int64).reshape(-1, 3)
        self._moving_capsule = mp[:, 0]
        self._moving_arm = mp[:, 1]
        self._block = offsets[mp[:, 1]] + mp[:, 2] if len(mp) else np.zeros(0, dtype=np.int64)

    def __len__(self):
        return self.num_static + len(self.moving_pairs)

    def capsule_name(self, k):
        if k >= self.num_static:
            return self.capsules[self.moving_pairs[k - self.num_static][0]]
        return self.capsules[self.pairs[k][0]]

    def obstacle_name(self, k):
        if k >= self.num_static:
            _, m, j = self.moving_pairs[k - self.num_static]
            return f"{self.moving[m].name}:{self.moving[m].capsule_names[j]}"
        return self.named[self.pairs[k][1]].name

    def _times(self, times, count, what):
        if not self.moving:
            return None
        if times is None:
            raise ValueError(f"{what}: the pair set has moving obstacles, so every configuration needs its time")
        times = np.asarray(times, dtype=float).reshape(-1)
        if len(times) != count:
            raise ValueError(f"{what}: {len(times)} times for {count} configurations")
        return times

    # -- the moving pairs -------------------------------------------------------------------
    def _moving_at(self, knots, steps, s, t, pairs):
        """(D (M,), G (M x dof)) of moving pair pairs[i] (an index into moving_pairs) at the point
        s[i] of step steps[i] of the path through `knots`, the moving arms at time t[i]: one core
        call, the obstacle list holding every arm's capsules at each distinct time."""
        if not len(steps):
            return np.zeros(0), np.zeros((0, self.robot.model.dof))
        unique, which = np.unique(t, return_inverse=True)
        per_arm = [arm.obstacles_many(unique) for arm in self.moving]
        # Only the (time, capsule) obstacles some entry needs go to the core (CFS asks for the few
        # pairs that come near): fewer to convert and check per call.
        used, slot = np.unique(which * self._block_size + self._block[pairs], return_inverse=True)
        flat = [[o for arm in per_arm for o in arm[u]] for u in range(len(unique))] if len(self.moving) > 1 \
            else per_arm[0]
        B = self._block_size
        obstacles = [flat[k // B][k % B] for k in used.tolist()]
        table = np.column_stack([self._moving_capsule[pairs], slot]).astype(np.int32)
        return self.robot.pair_distances_at(np.ascontiguousarray(knots, dtype=float), obstacles, table,
                                            np.ascontiguousarray(steps, dtype=np.int64),
                                            np.ascontiguousarray(s, dtype=float),
                                            np.arange(len(steps), dtype=np.int64))

    def _moving_many(self, Q, times):
        """Moving pairs at each row of Q at its time: D (m x Pm), G (m x Pm x dof)."""
        m, Pm = len(Q), len(self.moving_pairs)
        knots = np.vstack([Q, Q[-1:]]) if m else Q
        rows, pairs = np.repeat(np.arange(m), Pm), np.tile(np.arange(Pm), m)
        D, G = self._moving_at(knots, rows, np.zeros(len(rows)), times[rows], pairs)
        return D.reshape(m, Pm), G.reshape(m, Pm, -1)

    def moving_sweeps(self, knots, times):
        """Per step of the path through `knots` at `times` and moving arm: how far the arm's points
        may move during the step (its speed bound times the step's duration), K x arms."""
        t0, t1 = times[:-1], times[1:]
        return np.column_stack([a.speed_bound(t0, t1) * (t1 - t0) for a in self.moving]) if self.moving \
            else np.zeros((len(t0), 0))

    def sweeps(self, knots, times=None):
        """Per step of the path through `knots` and pair: a bound on how much the pair's distance
        can change along the step, K x pairs (m): the robot's travel lever_arms . |dq| for every
        pair, plus the moving arm's own travel for its pairs (K x 1 without moving arms: the same
        for every pair)."""
        knots = np.asarray(knots, dtype=float)
        own = np.abs(np.diff(knots, axis=0)) @ self._arms
        if not self.moving_pairs:
            return own[:, None]
        out = np.repeat(own[:, None], len(self), axis=1)
        times = self._times(times, len(knots), "sweeps")
        out[:, self.num_static:] += self.moving_sweeps(knots, times)[:, self._moving_arm]
        return out

    def _moving_step_minima(self, knots, times, resolution_m, steps, pairs, above):
        """step_minima for moving pairs (indices into moving_pairs): each step sampled at
        s = i / c_k, c_k from moving.sample_counts (both arms' travel), at the times
        t_k + s (t_{k+1} - t_k); with `above`, a (step, pair) whose bound (D_k + D_{k+1} -
        sweep) / 2 exceeds it is not sampled, as in the core's step_minima."""
        from .moving import sample_counts

        K, n = len(knots) - 1, self.robot.model.dof
        Pm = len(pairs)
        D, S, G = np.full((K, Pm), math.inf), np.full((K, Pm), -1.0), np.zeros((K, Pm, n))
        if K < 1 or Pm == 0:
            return D, S, G
        mask = np.ones(K, dtype=bool) if steps is None else np.asarray(steps, dtype=bool)
        own = np.abs(np.diff(knots, axis=0)) @ self._arms
        other = self.moving_sweeps(knots, times)                       # K x arms
        sweep = own[:, None] + other[:, self._moving_arm[pairs]]       # K x Pm
        active = np.repeat(mask[:, None], Pm, axis=1)
        if above is not None and math.isfinite(above):
            knot_steps = np.r_[np.arange(K), K - 1]
            rows = np.repeat(knot_steps, Pm)
            at = np.r_[np.zeros(K), 1.0]
            dk, _ = self._moving_at(knots, rows, np.repeat(at, Pm), np.repeat(times, Pm), np.tile(pairs, K + 1))
            dk = dk.reshape(K + 1, Pm)
            bound = 0.5 * (dk[:-1] + dk[1:] - sweep)
            far = active & (bound > above)
            D[far] = bound[far]
            active &= ~far
        counts = sample_counts(own, np.max(other, axis=1) if other.size else 0.0, resolution_m)
        k_idx, p_idx = np.nonzero(active)
        if not len(k_idx):
            return D, S, G
        c = counts[k_idx]
        total = int(np.sum(c + 1))
        entry = np.repeat(np.arange(len(k_idx)), c + 1)                 # which (step, pair) each sample is
        first = np.cumsum(np.r_[0, c + 1])[:-1]
        i = np.arange(total) - first[entry]
        s = i / c[entry]
        k = k_idx[entry]
        t = times[k] + s * (times[k + 1] - times[k])
        d, g = self._moving_at(knots, k, s, t, pairs[p_idx[entry]])
        # The smallest sample of each (step, pair), the first (smallest s) among equal ones.
        order = np.lexsort((s, d, entry))
        starts = np.r_[0, np.flatnonzero(np.diff(entry[order])) + 1]
        best = order[starts]
        D[k_idx, p_idx], S[k_idx, p_idx], G[k_idx, p_idx] = d[best], s[best], g[best]
        return D, S, G

    # -- distances ----------------------------------------------------------------------------
    def distances(self, q, time=None):
        """Signed distance of every checked pair at configuration q (m), at `time` with moving arms."""
        return self.distances_many(np.reshape(q, (1, -1)), None if time is None else [time])[0]

    def distances_many(self, Q, times=None):
        """Signed distances at each row of Q (m x dof), row i at times[i]: m x pairs (m)."""
        Q = np.ascontiguousarray(Q, dtype=float)
        D = self.robot.pair_distances(Q, self.obstacles, self.index_pairs)
        if not self.moving_pairs:
            return D
        Dm, _ = self._moving_many(Q, self._times(times, len(Q), "distances_many"))
        return np.hstack([D, Dm])

    def gradients_many(self, Q, times=None):
        """(D, G) at each row of Q: D m x pairs, G m x pairs x dof (d D / dq)."""
        Q = np.ascontiguousarray(Q, dtype=float)
        D, G = self.robot.pair_distances(Q, self.obstacles, self.index_pairs, True)
        if not self.moving_pairs:
            return D, G
        Dm, Gm = self._moving_many(Q, self._times(times, len(Q), "gradients_many"))
        return np.hstack([D, Dm]), np.concatenate([G, Gm], axis=1)

    def step_minima(self, knots, resolution_m, steps=None, pairs=None, above=None, times=None):
        """Per step of the joint path through `knots` ((K+1) x dof) and pair: the smallest signed
        distance on the dense check's samples of the step, its s in [0, 1] and the gradient there:
        (D K x pairs, S K x pairs, G K x pairs x dof). `steps` (K bools) samples only those steps;
        the others return D = inf, S = -1, G = 0. `pairs` (indices into this set) evaluates only
        those pairs, in that order. With `above` (m), a step and pair provably farther than that
        all along the step is not sampled: D is that lower bound, S = -1, G = 0. With moving arms,
        `times` ((K+1,) s) are the knots' times; their pairs are sampled by both arms' travel
        (moving.sample_counts), the static ones by the core's step_minima as without them."""
        knots = np.ascontiguousarray(knots, dtype=float)
        if steps is not None:
            steps = np.ascontiguousarray(steps, dtype=bool)
        if not self.moving_pairs:
            index_pairs = self.index_pairs if pairs is None else np.ascontiguousarray(self.index_pairs[pairs])
            return self.robot.step_minima(knots, self.obstacles, index_pairs, resolution_m, steps, above)
        selected = np.arange(len(self)) if pairs is None else np.asarray(pairs, dtype=np.int64)
        times = self._times(times, len(knots), "step_minima")
        K, n = max(len(knots) - 1, 0), self.robot.model.dof
        D, S, G = np.full((K, len(selected)), math.inf), np.full((K, len(selected)), -1.0), \
            np.zeros((K, len(selected), n))
        is_static = selected < self.num_static
        if is_static.any():
            D[:, is_static], S[:, is_static], G[:, is_static] = self.robot.step_minima(
                knots, self.obstacles, np.ascontiguousarray(self.index_pairs[selected[is_static]]), resolution_m,
                steps, above)
        if (~is_static).any():
            D[:, ~is_static], S[:, ~is_static], G[:, ~is_static] = self._moving_step_minima(
                knots, times, resolution_m, steps, selected[~is_static] - self.num_static, above)
        return D, S, G

    def distances_at(self, knots, steps, s, pairs, times=None):
        """(D, G) of pair pairs[i] at the point s[i] of step steps[i] of the path through `knots`,
        (1 - s) knots[steps[i]] + s knots[steps[i] + 1]: D (M,), G (M x dof); with moving arms at
        the time t_k + s (t_{k+1} - t_k) of the knots' `times`."""
        knots = np.ascontiguousarray(knots, dtype=float)
        steps = np.ascontiguousarray(steps, dtype=np.int64)
        s = np.ascontiguousarray(s, dtype=float)
        pairs = np.ascontiguousarray(pairs, dtype=np.int64)
        if not self.moving_pairs:
            return self.robot.pair_distances_at(knots, self.obstacles, self.index_pairs, steps, s, pairs)
        times = self._times(times, len(knots), "distances_at")
        D, G = np.zeros(len(steps)), np.zeros((len(steps), self.robot.model.dof))
        static = pairs < self.num_static
        if static.any():
            D[static], G[static] = self.robot.pair_distances_at(knots, self.obstacles, self.index_pairs, steps[static],
                                                                s[static], pairs[static])
        if (~static).any():
            k, u = steps[~static], s[~static]
            D[~static], G[~static] = self._moving_at(knots, k, u, times[k] + u * (times[k + 1] - times[k]),
                                                     pairs[~static] - self.num_static)
        return D, G

    def gradient(self, q, k):
        """(distance, d distance / dq) of static pair k at q."""
        c, o = self.pairs[k]
        result, grad = self.robot.distance_gradient(q, c, self.obstacles[o])
        return result.distance, grad


# ---------------------------------------------------------------------------------------------
# Trajectory planning problem (7.1) for one segment
# ---------------------------------------------------------------------------------------------

class _SegmentMatrices:
    """What a segment's QP matrices depend on besides its end points (steps, dof, dt, weights,
    limits): built once and shared by every segment of that shape (see TrajectoryProblem)."""

    def __init__(self, steps, dof, dt, weights, limits):
        N, n, m = steps, dof, steps - 1
        # u_t = (x_{t+1} - 2 x_t + x_{t-1}) / dt^2 inside; at the ends, where the robot is at rest,
        # u_0 = 2 (x_1 - x_0) / dt^2 and u_N = 2 (x_{N-1} - x_N) / dt^2 (the velocity changes over
        # half a step): the acceleration of the temporal layer (temporal.py) at equal steps.
        D = sp.diags([np.ones(N), np.full(N + 1, -2.0), np.ones(N)], [-1, 0, 1], shape=(N + 1, N + 1)).toarray()
        D[0, 1] = D[N, N - 1] = 2.0
        D /= dt**2
        U = sp.kron(sp.csr_matrix(D[:, 1:-1]), sp.identity(n), format="csc")
        self.u_first, self.u_last = D[:, :1], D[:, -1:]            # u_fixed = outer(.., x_end)
        # Step velocities (x_{t+1} - x_t) / dt, t = 0..N-1.
        Dv = sp.diags([-np.ones(N), np.ones(N)], [0, 1], shape=(N, N + 1)).toarray() / dt
        V = sp.kron(sp.csr_matrix(Dv[:, 1:-1]), sp.identity(n), format="csc")
        self.v_first, self.v_last = Dv[:, :1], Dv[:, -1:]
        self.U_interior = U
        self.Q_diag = np.tile(weights.Q, m)
        self.R_diag = np.tile(weights.R, N + 1)
        self.P = (2.0 * (weights.w1 * sp.diags(self.Q_diag) + weights.w2 * U.T @ sp.diags(self.R_diag) @ U)).tocsc()
        self.UtR = (U.T @ sp.diags(self.R_diag)).tocsr()
        self.A_linear = sp.vstack([V, U]).tocsc()
        self.linear_bound = np.concatenate([np.tile(limits.velocity, N), np.tile(limits.acceleration, N + 1)])
        self.lower_bounds = np.tile(limits.lower, m)
        self.upper_bounds = np.tile(limits.upper, m)

    _cache: dict = {}

    @classmethod
    def get(cls, steps, dof, dt, weights, limits):
        key = (steps, dof, dt, weights.w1, weights.w2, weights.Q.tobytes(), weights.R.tobytes(),
               limits.lower.tobytes(), limits.upper.tobytes(), limits.velocity.tobytes(), limits.acceleration.tobytes())
        if key not in cls._cache:
            if len(cls._cache) > 32:
                cls._cache.clear()
            cls._cache[key] = cls(steps, dof, dt, weights, limits)
        return cls._cache[key]


class TrajectoryProblem:
    """One segment of (7.1): knots x_0..x_N on the time step dt, x_0 and x_N fixed (the robot stops
    at the waypoints), the interior knots z = [x_1; ...; x_{N-1}] the variables.

    The input u_t = (x_{t+1} - 2 x_t + x_{t-1}) / dt^2 (t = 0..N; at the ends, from and to rest,
    u_0 = 2 (x_1 - x_0) / dt^2 and u_N = 2 (x_{N-1} - x_N) / dt^2) is the joint acceleration of a
    double integrator, so the dynamics (7.1c) are linear and substituted; the cost (7.1a) is then the quadratic
    J(z) = w1 ||x - x^r||^2_Q + w2 ||u||^2_R = 1/2 z'Pz + q'z + c, x^r the straight line between
    the waypoints (or, `with_reference`, the OMPL fallback's collision-free path). (7.1b): joint
    position, velocity and acceleration bounds, linear in z.
    (7.1d): d(x_t) >= d_min for every checked capsule-obstacle pair at every interior knot.

    With `moving` (moving.MovingArm) the other arms' capsules are obstacles too, knot t meeting
    them at its time start_time + t dt (`knot_times`): the thesis's (7.1d) d(x_t, O_t) >= d_min
    with O_t, the obstacles at time t, holding the other arms where they are then; the gradient is
    wrt x_t only (the other arm's motion is given). The distance methods below pass the times on,
    so that CFS and the baselines need not know.
    """

    def __init__(self, robot, x_start, x_goal, steps, dt, obstacles, weights, limits, d_min, reference=None,
                 moving=(), start_time=0.0):
        self.robot = robot
        self.x_start = np.asarray(x_start, dtype=float)
        self.x_goal = np.asarray(x_goal, dtype=float)
        self.steps = int(steps)
        self.dt = float(dt)
        self.dof = len(self.x_start)
        self.weights = weights
        self.limits = limits
        self.d_min = float(d_min)
        self.pairs = PairSet(robot, obstacles, moving)
        self.start_time = float(start_time)
        self.knot_times = self.start_time + self.dt * np.arange(self.steps + 1)
        s = np.linspace(0.0, 1.0, self.steps + 1)[:, None]
        self.reference = (1 - s) * self.x_start + s * self.x_goal   # x^r, (N+1) x dof
        if reference is not None:                                   # another x^r (the OMPL fallback's)
            self.reference = np.array(reference, dtype=float).reshape(self.steps + 1, self.dof)
        self.num_knots = self.steps - 1                              # interior knots
        self.num_vars = self.num_knots * self.dof
        M = _SegmentMatrices.get(self.steps, self.dof, self.dt, weights, limits)
        self._matrices = M
        # The end points enter u and the step velocities as constants.
        self._u_fixed = (M.u_first * self.x_start + M.u_last * self.x_goal).ravel()
        v_fixed = (M.v_first * self.x_start + M.v_last * self.x_goal).ravel()
        zr = self.initial_guess()
        w = weights
        self.P = M.P
        self.q = -2.0 * w.w1 * M.Q_diag * zr + 2.0 * w.w2 * (M.UtR @ self._u_fixed)
        self._c = w.w1 * zr @ (M.Q_diag * zr) + w.w2 * self._u_fixed @ (M.R_diag * self._u_fixed)
        self.A_linear = M.A_linear
        offset = np.concatenate([v_fixed, self._u_fixed])
        self.linear_lower = -M.linear_bound - offset
        self.linear_upper = M.linear_bound - offset
        self.lower_bounds = M.lower_bounds
        self.upper_bounds = M.upper_bounds

    def with_reference(self, reference):
        """The same segment with the reference x^r replaced by `reference` ((N+1) x dof knots from
        x_start to x_goal): CFS then starts there and the cost measures the deviation from it."""
        return TrajectoryProblem(self.robot, self.x_start, self.x_goal, self.steps, self.dt, self.pairs.named,
                                 self.weights, self.limits, self.d_min, reference, self.pairs.moving, self.start_time)

    # -- knots <-> variables ----------------------------------------------------------------
    def knots(self, z):
        """All N+1 knots, (N+1) x dof, from the interior variables z."""
        return np.vstack([self.x_start, np.reshape(z, (self.num_knots, self.dof)), self.x_goal])

    def initial_guess(self):
        """z of the reference x^r (the start of CFS, Algorithm 2: z^(0) = z^r)."""
        return self.reference[1:-1].ravel().copy()

    # -- cost (7.1a) ------------------------------------------------------------------------
    def cost(self, z):
        """J(z) of (7.1a)."""
        return float(0.5 * z @ (self.P @ z) + self.q @ z + self._c)

    def cost_gradient(self, z):
        return self.P @ z + self.q

    def accelerations(self, z):
        """u_t, (N+1) x dof, rad/s^2."""
        return np.reshape(self._matrices.U_interior @ z + self._u_fixed, (self.steps + 1, self.dof))

    def velocities(self, z):
        """Step velocities (x_{t+1} - x_t) / dt, N x dof, rad/s."""
        return np.diff(self.knots(z), axis=0) / self.dt

    # -- distance constraints (7.1d) --------------------------------------------------------
    def distances(self, z):
        """Exact signed distances at the interior knots: num_knots x num_pairs (m)."""
        return self.pairs.distances_many(np.reshape(z, (self.num_knots, self.dof)), self.knot_times[1:-1])

    def distance_jacobian(self, z):
        """Distances and their gradients at every interior knot and pair: (D, G) with D
        num_knots x num_pairs and G num_knots x num_pairs x dof (d D[t, k] / d x_t)."""
        return self.pairs.gradients_many(np.reshape(z, (self.num_knots, self.dof)), self.knot_times[1:-1])

    def end_distances(self):
        """The distances at the fixed end knots x_0 and x_N (at their times): 2 x num_pairs."""
        return self.pairs.distances_many(np.vstack([self.x_start, self.x_goal]), self.knot_times[[0, -1]])

    # -- between the knots: the path through all N+1 knots, step t at knot_times[t]..[t+1] ----
    def step_minima(self, knots, resolution_m, steps=None, pairs=None, above=None):
        """PairSet.step_minima of the path through `knots` at this problem's knot times."""
        return self.pairs.step_minima(knots, resolution_m, steps, pairs, above, self.knot_times)

    def distances_at(self, knots, steps, s, pairs):
        """PairSet.distances_at of the path through `knots` at this problem's knot times."""
        return self.pairs.distances_at(knots, steps, s, pairs, self.knot_times)

    def step_sweeps(self, knots):
        """PairSet.sweeps: per step and pair, how much its distance may change along the step."""
        return self.pairs.sweeps(knots, self.knot_times)

    def min_distance(self, z):
        d = self.distances(z)
        return float(d.min()) if d.size else math.inf
