"""One place for random planning scenarios: a seeded generator of feasible scenarios for the
benchmark (`tools/workcell bench plan --random N --seed S`, issue 21).

Scenario `index` of seed `seed` is drawn from its own numpy Generator, seeded with
SeedSequence([seed, index]): the same (seed, index) gives the same scenario whatever N is, so a
failing scenario can be made again alone (`random_scenario(seed, index, robot)`) and written as
a scenario file (`to_yaml`) for `tools/workcell plan`.

A scenario is built like the cell of fig7_8 (same horizon per segment, time step, d_min,
weights and limits; the table plane, ignoring the turret):
- waypoints: the start and 3-5 TCP poses in the reachable workspace over the table (tool
  roughly down), each solved by IK nearest the previous one, so every waypoint is a joint
  configuration within the limits;
- blocking obstacles: for a share of the segments (`block_probability`) an obstacle is placed on
  a point of the robot's capsules at a configuration of the straight joint-space line, so that the
  line collides (`check_path` finds contact) -- the case CFS has to solve;
- clutter: a few more obstacles anywhere in the workspace;
- every obstacle a box, cylinder, sphere or capsule standing on the table or floating above it,
  kept only when the start and every waypoint stay at least d_min + clearance_margin from it
  (the core's distances through PairSet);
- with `require_path` (the default), every segment must have a collision-free joint path (OMPL's
  RRTConnect finds one within path_time_limit_s), else the scenario is drawn again: a scenario is
  feasible, not merely valid at its waypoints. The description says which draw it is.
Each scenario is a normal `Scenario`, made by `parse_scenario` from the dict a file would give.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import yaml

from workcell.geometry import rpy_matrix

from .check import check_path
from .problem import PairSet, parse_scenario, read_obstacle
from workcell import config

HOME = (0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0)      # fig7_8's start: the IK seed of the first pose


@dataclass(frozen=True)
class GeneratorSettings:
    """What the generator draws from; the cell's numbers are those of fig7_8.yaml."""
    segments: tuple = (3, 5)                 # segments per scenario, inclusive range
    steps_per_segment: int = 19
    dt: float = 0.158
    d_min: float = 0.03
    clearance_margin: float = 0.01           # waypoints clear of every obstacle by d_min + this (m)
    block_probability: float = 0.8           # chance that a segment is tried for an obstacle on its line
    block_tries: int = 60                    # draws of that obstacle (about half of them succeed: ~55 % blocked)
    clutter: tuple = (1, 3)                  # further obstacles per scenario, inclusive range
    tcp_radius: tuple = (0.28, 0.68)         # m from the base axis
    tcp_azimuth: float = 2.2                 # rad either side of +x
    tcp_height: tuple = (0.10, 0.55)         # m over the table
    tcp_step: tuple = (0.15, 0.60)           # m between consecutive waypoints' TCPs
    tilt: float = 0.3                        # rad of roll and pitch away from tool-down
    require_path: bool = True                # every segment solvable by OMPL (see the module docstring)
    # OMPL's only stop is its clock, so a draw whose path takes longer than this is refused on a slow
    # machine and kept on a fast one: the limit is far above the searches seen (<= 0.25 s unloaded,
    # 0.5 s was exceeded under load 2-3 and changed 2 of 200 scenarios), so the seed decides, not the load.
    path_time_limit_s: float = 5.0
    attempts: int = 20                       # draws of a whole scenario before giving up


@dataclass
class RandomScenario:
    """A generated scenario: its dict (a scenario file's content), the parsed Scenario, and which
    segments' straight joint-space lines collide."""
    seed: int
    index: int
    data: dict
    scenario: object
    blocked: list                            # per segment: the straight line is in contact

    @property
    def name(self):
        return self.data["name"]


class GeneratorError(RuntimeError):
    """No feasible scenario within the settings' attempts, or OMPL missing with require_path."""


# ---------------------------------------------------------------------------------------------
# Small helpers
# ---------------------------------------------------------------------------------------------

def _r(values, digits=6):
    """Plain floats rounded to `digits` (the dict is what a YAML file holds; the scenario is
    parsed from the rounded numbers, so the checks here and in parse_scenario see the same)."""
    if np.ndim(values) == 0:
        return round(float(values), digits)
    return [round(float(v), digits) for v in values]


def _named(robot, data):
    """The NamedObstacle of an obstacle dict (through the scenario reader, so the same shapes)."""
    capsules = [c.name for c in robot.model.capsules]
    return read_obstacle(config.Section("<random>", dict(data), "obstacle"), capsules)


def _clear(robot, obstacle, configurations, distance):
    """Every configuration at least `distance` from `obstacle` (its ignored capsules left out)."""
    pairs = PairSet(robot, [obstacle])
    if not len(pairs):
        return True
    return bool(pairs.distances_many(np.asarray(configurations)).min() >= distance)


def _line(a, b, steps):
    s = np.linspace(0.0, 1.0, steps + 1)[:, None]
    return (1 - s) * a + s * b


# ---------------------------------------------------------------------------------------------
# Waypoints
# ---------------------------------------------------------------------------------------------

def _tcp_pose(rng, g):
    radius, azimuth = rng.uniform(*g.tcp_radius), rng.uniform(-g.tcp_azimuth, g.tcp_azimuth)
    T = np.eye(4)
    T[:3, 3] = [radius * math.cos(azimuth), radius * math.sin(azimuth), rng.uniform(*g.tcp_height)]
    # Tool down (pitch pi) turned with the base (yaw = azimuth), tilted and turned a little.
    T[:3, :3] = rpy_matrix(rng.uniform(-g.tilt, g.tilt), math.pi + rng.uniform(-g.tilt, g.tilt),
                           azimuth + rng.uniform(-0.5, 0.5))
    return T


def _waypoints(rng, robot, g, table, count):
    """`count` joint configurations (start first): TCP poses by IK nearest the previous one, each
    clear of the table by d_min + margin, consecutive TCPs tcp_step apart."""
    configurations, tcps = [], []
    previous = np.array(HOME)
    for _ in range(200 * count):
        if len(configurations) == count:
            break
        T = _tcp_pose(rng, g)
        if tcps and not g.tcp_step[0] <= np.linalg.norm(T[:3, 3] - tcps[-1]) <= g.tcp_step[1]:
            continue
        q = robot.ik_nearest(T, previous)
        if q is None:
            continue
        q = np.array(_r(q))
        if np.any(q < robot.model.lower_limits) or np.any(q > robot.model.upper_limits):
            continue
        if not _clear(robot, table, [q], g.d_min + g.clearance_margin):
            continue
        configurations.append(q)
        tcps.append(T[:3, 3])
        previous = q
    if len(configurations) < count:
        raise GeneratorError(f"no {count} reachable waypoints in the workspace settings")
    return np.array(configurations)


# ---------------------------------------------------------------------------------------------
# Obstacles
# ---------------------------------------------------------------------------------------------

SHAPES = ("box", "cylinder", "sphere", "capsule")


def _obstacle_at(rng, name, p):
    """A random obstacle dict of a random type around the point p (on or above the table; p inside
    it or near, the caller checks what it blocks)."""
    shape = SHAPES[int(rng.integers(len(SHAPES)))]
    size = rng.uniform(0.04, 0.10)
    centre = np.array(p, dtype=float) + rng.uniform(-0.5, 0.5, 3) * size
    yaw = rng.uniform(-math.pi, math.pi)
    if shape == "sphere":
        centre[2] = max(centre[2], size)
        return {"name": name, "type": "sphere", "position": _r(centre), "radius": _r(size)}
    if shape == "capsule":                   # a bar at a random angle, its lowest point above the table
        radius, half = rng.uniform(0.025, 0.06), rng.uniform(0.08, 0.25)
        roll, pitch = rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi, math.pi)
        axis = rpy_matrix(roll, pitch, yaw)[:, 2]
        centre[2] = max(centre[2], abs(axis[2]) * half + radius)
        return {"name": name, "type": "capsule", "position": _r(centre), "rpy": _r([roll, pitch, yaw]),
                "radius": _r(radius), "half_length": _r(half)}
    standing = rng.random() < 0.6            # from the table up past p, else floating
    if standing:
        top = max(centre[2], 0.0) + rng.uniform(0.02, 0.12)
        half_z, centre[2] = top / 2, top / 2
    else:
        half_z = rng.uniform(0.03, 0.10)
        centre[2] = max(centre[2], half_z)
    if shape == "cylinder":                  # vertical; the core plans it as its enclosing capsule
        return {"name": name, "type": "cylinder", "position": _r(centre), "radius": _r(size),
                "half_length": _r(half_z)}
    return {"name": name, "type": "box", "position": _r(centre), "rpy": _r([0.0, 0.0, yaw]),
            "half_extents": _r([rng.uniform(0.03, 0.10), rng.uniform(0.03, 0.10), half_z])}


def _blocking_obstacle(rng, robot, g, name, a, b, waypoints):
    """An obstacle that the straight joint-space line a -> b runs into and that leaves every
    waypoint clear, or None after g.block_tries draws."""
    capsules = robot.model.capsules
    # Mostly the distal capsules: an obstacle at the upper arm's height blocks little else.
    names = {"tool": 0.45, "wrist": 0.2, "forearm": 0.35}
    choices = [i for i, c in enumerate(capsules) if c.name in names]
    weights = np.array([names[capsules[i].name] for i in choices])
    for _ in range(g.block_tries):
        q = a + rng.uniform(0.3, 0.7) * (b - a)
        capsule = capsules[choices[int(rng.choice(len(choices), p=weights / weights.sum()))]]
        T = robot.link_poses(q)[capsule.link]
        point = T[:3, :3] @ (np.asarray(capsule.a) + rng.random() * (np.asarray(capsule.b) - np.asarray(capsule.a)))
        data = _obstacle_at(rng, name, point + T[:3, 3])
        obstacle = _named(robot, data)
        if not _clear(robot, obstacle, waypoints, g.d_min + g.clearance_margin):
            continue
        if check_path(robot, [obstacle], _line(a, b, g.steps_per_segment)).collision_free:
            continue                          # it missed the line
        return data
    return None


def _clutter_obstacle(rng, robot, g, name, waypoints, tries=20):
    """An obstacle somewhere in the workspace that leaves every waypoint clear, or None."""
    for _ in range(tries):
        radius, azimuth = rng.uniform(0.25, 0.85), rng.uniform(-math.pi, math.pi)
        point = [radius * math.cos(azimuth), radius * math.sin(azimuth), rng.uniform(0.0, 0.6)]
        data = _obstacle_at(rng, name, point)
        if _clear(robot, _named(robot, data), waypoints, g.d_min + g.clearance_margin):
            return data
    return None


# ---------------------------------------------------------------------------------------------
# Scenarios
# ---------------------------------------------------------------------------------------------

TABLE = {"name": "table", "type": "plane", "position": [0.0, 0.0, 0.0], "ignore_capsules": ["turret"]}


def _cell(name, description, waypoints, obstacles, g):
    """The scenario dict: fig7_8's weights, limits and solver settings around the drawn geometry."""
    segments = len(waypoints) - 1
    return {
        "name": name,
        "description": description,
        "start": _r(waypoints[0]),
        "waypoints": [_r(q) for q in waypoints[1:]],
        "horizon": g.steps_per_segment * segments,
        "dt": g.dt,
        "d_min": g.d_min,
        "obstacles": [dict(TABLE)] + obstacles,
        "weights": {"w1": 1.0, "w2": 0.001, "w3": 1.0, "w4": 0.001, "Q": [1.0] * 6, "R": [1.0] * 6},
        "limits": {"velocity_scale": 0.5, "acceleration": [5.0, 5.0, 6.0, 8.0, 8.0, 10.0]},
        "solver": {"max_iterations": 30},
    }


def blocked_segments(scenario, robot):
    """Per segment: the straight joint-space line between its waypoints is in contact with an
    obstacle (the dense check is not collision-free), as bench_planning counts blocked paths."""
    return [not check_path(robot, scenario.obstacles, scenario.segment(robot, i).reference).collision_free
            for i in range(scenario.num_segments)]


def _paths_exist(scenario, robot, g):
    """Every segment has a collision-free joint path (OMPL, seeded, within path_time_limit_s)."""
    from .ompl_baseline import OmplError, plan_path
    for i in range(scenario.num_segments):
        try:
            if not plan_path(scenario.segment(robot, i), scenario.settings, g.path_time_limit_s).solved:
                return False
        except OmplError as error:
            raise GeneratorError(f"require_path needs OMPL: {error}") from None
    return True


def random_scenario(seed, index, robot, settings: GeneratorSettings | None = None) -> RandomScenario:
    """Scenario `index` of seed `seed` (both non-negative integers); see the module docstring.
    Raises GeneratorError when no feasible scenario is found within settings.attempts draws."""
    for key, value in (("seed", seed), ("index", index)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
            raise ValueError(f"random_scenario: {key} must be a non-negative integer, got {value!r}")
    g = settings or GeneratorSettings()
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(index)]))
    table = _named(robot, TABLE)
    for attempt in range(g.attempts):
        segments = int(rng.integers(g.segments[0], g.segments[1] + 1))
        waypoints = _waypoints(rng, robot, g, table, segments + 1)
        obstacles = []
        for i in range(segments):
            if rng.random() < g.block_probability:
                data = _blocking_obstacle(rng, robot, g, f"block_{i + 1}", waypoints[i], waypoints[i + 1], waypoints)
                if data is not None:
                    obstacles.append(data)
        for k in range(int(rng.integers(g.clutter[0], g.clutter[1] + 1))):
            data = _clutter_obstacle(rng, robot, g, f"clutter_{k + 1}", waypoints)
            if data is not None:
                obstacles.append(data)
        name = f"random_s{seed}_i{index}"
        description = (f"Random scenario {index} of seed {seed} (workcell.planning.random_scenarios, draw "
                       f"{attempt + 1}): {segments} segments, {len(obstacles)} obstacles and the table.")
        data = _cell(name, description, waypoints, obstacles, g)
        scenario = parse_scenario(data, name, robot)
        if g.require_path and not _paths_exist(scenario, robot, g):
            continue
        return RandomScenario(int(seed), int(index), data, scenario, blocked_segments(scenario, robot))
    raise GeneratorError(f"random scenario {index} of seed {seed}: no feasible draw in {g.attempts} attempts")


def random_scenarios(count, seed, robot, settings: GeneratorSettings | None = None, first=0):
    """Scenarios first .. first + count - 1 of seed `seed`, as a list of RandomScenario."""
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
        raise ValueError(f"random_scenarios: count must be a non-negative integer, got {count!r}")
    return [random_scenario(seed, first + i, robot, settings) for i in range(count)]


def to_yaml(data):
    """A scenario dict as scenario-file YAML (load_scenario reads it back to the same scenario)."""
    header = (f"# {data.get('name', 'random scenario')}: written by workcell.planning.random_scenarios.\n"
              "# Format: docs/planning.md. Units: SI (m, rad, s). Frame: base_link, the table top at z = 0.\n")
    return header + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=120)
