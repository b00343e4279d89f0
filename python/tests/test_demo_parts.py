"""The demo's lead_through and learning parts: what they compute without processes (the rows'
arithmetic, the configuration they write, the geometry they read from OBSTACLES)."""
import math

import numpy as np
import pytest
import yaml

from workcell.demo import PARTS, lead_through, learning
from workcell.paths import ROOT
from workcell.planning.node import RequestError


def _shipped_config():
    return yaml.safe_load((ROOT / "rt_controller" / "config" / "controller.yaml").read_text())


def test_designed_speed_is_the_damping_gain_beyond_the_deadband():
    config = _shipped_config()
    # Section 4.4: 0.07 m/(N s); the shipped deadband 2 N: 5 N gives 0.21 m/s, 4 N 0.14 m/s.
    assert lead_through.designed_speed(config, (0, 0, -5.0)) == pytest.approx(0.21)
    assert lead_through.designed_speed(config, (0, 4.0, 0)) == pytest.approx(0.14)
    assert lead_through.designed_speed(config, (1.0, 1.0, 0)) == 0.0


def test_lead_config_sets_the_filter_and_payload_and_leaves_the_rest():
    base = _shipped_config()
    doc = lead_through.lead_config(base, "/x/payload.yaml", enabled=False, relaxed=False)
    assert doc["payload_file"] == "/x/payload.yaml"
    assert doc["collision_filter"]["enabled"] is False and doc["collision_filter"]["relaxed"] is False
    assert doc["collision_filter"]["alpha"] == base["collision_filter"]["alpha"] == 6.0  # thesis 4.4
    assert doc["servo"] == base["servo"]
    assert base["collision_filter"]["enabled"] is True and "payload_file" not in base  # not changed


def test_integral_and_speed_on_simulated_time():
    utime = np.arange(0, 1_000_001, 10_000)  # 1 s at 100 Hz, microseconds
    assert lead_through.integral_of(utime, np.full(len(utime), 0.2)) == pytest.approx(0.2)
    assert lead_through.integral_of(utime[:1], [5.0]) == 0.0
    positions = np.outer(utime * 1e-6, [0.0, 0.0, -0.21]) + [0.4, 0.0, 0.5]
    assert lead_through.mean_speed_along(utime, positions, [0, 0, -2.0]) == pytest.approx(0.21)
    assert lead_through.mean_speed_along(utime, positions, [0, 0, 1.0]) == pytest.approx(-0.21)


def _obstacle(shape, position, orientation=(1.0, 0.0, 0.0, 0.0), radius=0.0, half_length=0.0):
    from workcell import lcmtypes
    o = lcmtypes.obstacle_t()
    o.id, o.shape, o.radius, o.half_length = "bar", shape, radius, half_length
    o.pose.position, o.pose.orientation = list(position), list(orientation)
    return o


def _list(obstacles):
    from workcell import lcmtypes
    msg = lcmtypes.obstacle_list_t()
    msg.seq, msg.frame, msg.num_obstacles, msg.obstacles = 1, "base_link", len(obstacles), obstacles
    return msg


def test_obstacles_read_as_the_controller_reads_them():
    _core = pytest.importorskip("workcell._core")
    c = math.sqrt(0.5)
    # cylinders_scenario_1's bar: along y (rpy 90 deg about x), 70 mm across, at z 0.343.
    CYLINDER, SPHERE = 2, 0  # obstacle_t's shapes
    bar = _obstacle(CYLINDER, (0.48, 0.0, 0.343), (c, c, 0.0, 0.0), radius=0.035, half_length=0.5)
    bad = _obstacle(SPHERE, (0, 0, 0), (0.0, 0.0, 0.0, 0.0), radius=0.1)  # no orientation
    with pytest.raises(RequestError, match="obstacle 1"):
        lead_through.core_obstacles(_list([bar, bad]))
    obstacles = lead_through.core_obstacles(_list([bar]))
    assert len(obstacles) == 1
    (o,) = obstacles
    assert o.radius == pytest.approx(0.035) and o.half_length == pytest.approx(0.5)
    assert np.allclose(o.pose[:3, 2], [0.0, -1.0, 0.0], atol=1e-12)  # its axis along y
    robot = _core.Robot()
    home = [0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0]  # the scene's start: the tool above the bar
    clearance = lead_through.min_clearance(robot, [home], obstacles)
    assert 0.0 < clearance < 0.2
    # Moving the bar into the TCP makes the distance negative (penetration).
    tcp = robot.frame_pose(np.array(home))[:3, 3]
    inside = _obstacle(CYLINDER, tcp, (c, c, 0.0, 0.0), radius=0.035, half_length=0.5)
    assert lead_through.min_clearance(robot, [home], lead_through.core_obstacles(_list([inside]))) < 0.0


def test_successes_needed_is_a_binomial_test_of_the_thesis_rate():
    # Fewer successes than this are significantly (5 %) below 96 %; the thesis's 48 of 50 is not.
    assert learning.successes_needed(50) == 46
    assert learning.successes_needed(12) == 10
    assert learning.successes_needed(2) == 1
    assert learning.successes_needed(12, 0.96, alpha=0.5) == 12  # no slack: the median count
    assert learning.successes_needed(20, 0.5) == 6               # P(X <= 5 | 20, 0.5) = 0.021
    assert learning.successes_needed(1, 1.0) == 1


def test_sizes_and_the_emulator_payload_line():
    full, quick = learning.size(False), learning.size(True)
    for count, labelled, trials in (full, quick):
        assert 1 <= labelled < count and trials >= 1  # at least one demonstration to decompose and score
    assert quick[0] <= full[0] and quick[2] <= full[2]
    text = ("sim_bridge: scene 'peg_hole'\n"
            "sim_bridge: beyond the F/T sensor: mass 0.6512 kg, centre of mass (0, 0, 0.05) m\n")
    assert learning.emulator_payload_mass(text) == pytest.approx(0.6512)
    assert learning.emulator_payload_mass("nothing here") is None


def test_failed_trials_are_summarised_by_kind():
    # Reasons as workcell.trials.insertion words them (state: tip above the bottom m, off the axis m, tilt).
    from workcell.trials import insertion
    jammed = insertion.explain_failure((0.0061, 0.000012, math.radians(3.6)), math.radians(0.3), 0.0232)
    face = insertion.explain_failure((0.0352, 0.00044, math.radians(0.1)), 0.0)
    wall = insertion.explain_penetration(0.000081, "the bore's wall", 1.2, 0.00005, (0.023, 0.00009, 0.003))
    off = insertion.explain_failure((0.00001, 0.00012, 0.0002), 0.0)
    assert learning.failure_kind(jammed) == "jammed" and learning.sideways_mm(jammed) == pytest.approx(23.2)
    assert learning.failure_kind(face) == "on the face" and learning.sideways_mm(face) is None
    assert learning.failure_kind(wall) == "into the wall" and learning.failure_kind(off) == "off the axis"
    assert learning.failure_kind("safety stop: workspace") == "safety stop"
    assert learning.failure_kind("cell: sim_bridge exited") == "cell error"
    assert learning.failure_kind("something new") == "other"


def test_the_parts_are_registered():
    names = [p.name for p in PARTS]
    assert "lead_through" in names and "learning" in names
    assert {p.name: p.run for p in PARTS}["lead_through"] is lead_through.run
    assert {p.name: p.run for p in PARTS}["learning"] is learning.run
