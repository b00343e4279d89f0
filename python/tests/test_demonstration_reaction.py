"""Tests of the demonstrator's reactive hand (workcell.demonstration.reaction): the law on arrays
(the contact wrench from an F/T reading, giving way along the force and turning with the moment
about the TCP, the deadband, the limits, holding and forgetting the correction), the insertion
script's aiming error and reactive phases, and the wiring in the demonstrator on an in-memory bus:
an HDD_WRENCH reading moves the commanded target only while the script's hand goes by feel."""
import math

import lcm
import numpy as np
import pytest

from workcell.demonstration import demonstrator, reaction, scripts

DEVICE = reaction.DeviceGeometry(mass=0.8, com=(0.0, 0.0, 0.04), tcp_offset=(0.0, 0.0, 0.150))
G = reaction.ReactionGains()


def tilted(angle_deg, axis=(1.0, 0.0, 0.0)):
    """A device orientation: upright (z down), turned by angle about a base axis."""
    R_up = scripts.quat_to_matrix(scripts.UPRIGHT)
    return reaction.rotation_matrix(math.radians(angle_deg) * np.asarray(axis)) @ R_up


def reading(R, contact_force_tool=(0, 0, 0), contact_torque_tcp=(0, 0, 0)):
    """The HDD_WRENCH reading of a device at R with a contact wrench (tool axes, at the TCP):
    the inverse of contact_wrench, built by hand from the weight at the centre of mass."""
    weight = R.T @ np.array([0.0, 0.0, -DEVICE.mass * reaction.GRAVITY])
    f = np.asarray(contact_force_tool, float)
    t_sensor = np.asarray(contact_torque_tcp, float) - np.cross(-np.asarray(DEVICE.tcp_offset), f)
    return f + weight, t_sensor + np.cross(DEVICE.com, weight)


def run(hand, R, wrench, seconds, dt=0.005, active=True):
    for _ in range(int(round(seconds / dt))):
        hand.update(dt, wrench, R, active)


@pytest.mark.parametrize("angle", [0.0, 7.0, 20.0])
def test_weight_alone_is_no_contact_and_moves_nothing(angle):
    hand = reaction.ReactiveHand(DEVICE)
    R = tilted(angle, (0.3, 1.0, 0.0))
    f, t = reading(R)
    wrench = hand.contact_wrench(f, t, R)
    np.testing.assert_allclose(wrench, 0.0, atol=1e-12)
    run(hand, R, wrench, 1.0)
    np.testing.assert_allclose(hand.offset, 0.0)
    np.testing.assert_allclose(hand.rotation, np.eye(3))


def test_contact_wrench_undoes_the_reading():
    hand = reaction.ReactiveHand(DEVICE)
    R = tilted(5.0, (0.0, 1.0, 0.0))
    f, t = reading(R, (0.4, -0.2, -3.0), (0.02, 0.01, -0.003))
    np.testing.assert_allclose(hand.contact_wrench(f, t, R), [0.4, -0.2, -3.0, 0.02, 0.01, -0.003], atol=1e-12)


def test_the_hand_gives_way_along_a_lateral_force_at_the_gain_beyond_the_deadband():
    hand = reaction.ReactiveHand(DEVICE)
    R = tilted(0.0)
    push = np.array([0.3, 0.0, -2.0, 0.0, 0.0, 0.0])   # 0.3 N along tool x, 2 N along the axis
    run(hand, R, push, 1.0)                              # the feeling has settled (5 filter constants)
    twist = hand.update(0.005, push, R, True)
    assert twist[0] == pytest.approx(G.linear_gain * (0.3 - G.force_deadband), rel=1e-3)
    assert twist[1] == twist[2] == 0.0
    # The TCP moved along tool x (base_link -x for the upright device) and nowhere else.
    direction = hand.offset / np.linalg.norm(hand.offset)
    np.testing.assert_allclose(direction, R[:, 0], atol=1e-9)
    # ... by about the integral of that speed (the filter's 0.05 s delay aside).
    expected = G.linear_gain * (0.3 - G.force_deadband) * (1.0 - G.filter_s)
    assert np.linalg.norm(hand.offset) == pytest.approx(expected, rel=0.05)


def test_under_the_deadband_the_hand_feels_nothing():
    hand = reaction.ReactiveHand(DEVICE)
    R = tilted(3.0)
    run(hand, R, np.array([0.9 * G.force_deadband, 0, -5.0, 0.9 * G.torque_deadband, 0, 0.2]), 2.0)
    np.testing.assert_allclose(hand.offset, 0.0)
    np.testing.assert_allclose(hand.rotation, np.eye(3))


def test_a_moment_turns_the_device_about_the_tcp_with_the_moment():
    hand = reaction.ReactiveHand(DEVICE)
    R = tilted(0.0)
    run(hand, R, np.array([0, 0, 0, 0.0, 0.05, 0]), 0.5)      # a moment about tool y
    angle = reaction.rotation_vector(hand.rotation)
    np.testing.assert_allclose(angle / np.linalg.norm(angle), R[:, 1], atol=1e-9)
    assert np.linalg.norm(angle) > 0.5 * G.angular_gain * (0.05 - G.torque_deadband) * 0.4
    # Turning happens about the TCP: the corrected target keeps the TCP where it was.
    position = np.array([0.45, 0.0, 0.3])
    q = scripts.UPRIGHT
    new_position, new_q = hand.apply(position, q)
    tcp = position + scripts.quat_to_matrix(q) @ np.array(DEVICE.tcp_offset)
    new_tcp = new_position + scripts.quat_to_matrix(new_q) @ np.array(DEVICE.tcp_offset)
    np.testing.assert_allclose(new_tcp, tcp, atol=1e-12)
    assert not np.allclose(new_position, position)


def test_speed_and_correction_are_limited_and_held_until_reset():
    hand = reaction.ReactiveHand(DEVICE)
    R = tilted(0.0)
    hard = np.array([50.0, 0, 0, 0, 5.0, 0])
    run(hand, R, hard, 0.5)
    twist = hand.update(0.005, hard, R, True)
    assert np.linalg.norm(twist[:3]) == pytest.approx(G.max_speed)
    assert np.linalg.norm(twist[3:]) == pytest.approx(G.max_angular_speed)
    run(hand, R, hard, 10.0)
    assert np.linalg.norm(hand.offset) == pytest.approx(G.max_offset)
    assert np.linalg.norm(reaction.rotation_vector(hand.rotation)) == pytest.approx(G.max_angle)
    held = hand.offset.copy()
    run(hand, R, hard, 1.0, active=False)                     # not reacting: held, not undone
    np.testing.assert_array_equal(hand.offset, held)
    run(hand, R, None, 1.0)                                   # no fresh reading: held
    np.testing.assert_array_equal(hand.offset, held)
    hand.reset()
    np.testing.assert_array_equal(hand.offset, np.zeros(3))
    np.testing.assert_array_equal(hand.felt, np.zeros(6))


def test_gains_must_be_finite_and_not_negative():
    with pytest.raises(ValueError, match="linear_gain"):
        reaction.ReactionGains(linear_gain=-1.0)
    with pytest.raises(ValueError, match="filter_s"):
        reaction.ReactionGains(filter_s=math.nan)


def test_quaternion_round_trip():
    rng = np.random.default_rng(4)
    for _ in range(50):
        R = reaction.rotation_matrix(rng.normal(size=3))
        np.testing.assert_allclose(scripts.quat_to_matrix(reaction.matrix_to_quat(R)), R, atol=1e-12)


# ---- the script's side -------------------------------------------------------------------------

def test_insertion_reacts_in_align_and_insert_and_grinding_never():
    ins = scripts.insertion_script(5)
    names = [ins.phases[p] for p in sorted(ins.reacts_in)]
    assert names == ["align", "insert"]
    assert not scripts.grinding_script(5).reacts_in
    assert demonstrator.hand_for(scripts.grinding_script(5)) is None
    assert isinstance(demonstrator.hand_for(ins), reaction.ReactiveHand)


def test_the_aiming_error_covers_the_reproduction_starts_and_only_once_in_the_hole():
    made = [scripts.insertion_script(seed) for seed in range(60)]
    offsets = [s.info["aim_offset_mm"] for s in made]
    tilts = [s.info["aim_tilt_deg"] for s in made]
    assert max(offsets) <= 1e3 * scripts.MAX_AIM_OFFSET and max(offsets) > 0.5
    assert max(tilts) <= math.degrees(scripts.MAX_AIM_TILT) and max(tilts) > 0.9 * math.degrees(scripts.MAX_AIM_TILT)
    # The reproduction's 1-degree starts lie within what the hands aimed off by (at the H7/h7 fit an
    # aim beyond about 1.3 degrees jams where the hand's reaction does not free it).
    assert scripts.MAX_AIM_OFFSET >= 0.0006 and math.radians(1.0) <= scripts.MAX_AIM_TILT <= math.radians(1.3)
    # At rest at the end the peg's axis is off the vertical by the aiming error (and the tremor).
    for s in made[:10]:
        end = s.sample(s.duration)
        tool_axis = scripts.quat_to_matrix(end.orientation)[:, 2]
        tilt = math.degrees(math.acos(-tool_axis[2]))
        assert tilt == pytest.approx(s.info["aim_tilt_deg"], abs=0.1)


# ---- the demonstrator's wiring -----------------------------------------------------------------

def _wrench(types, utime, R, force_tool):
    msg = types.wrench_t()
    msg.utime, msg.seq, msg.frame = utime, 0, "hdd"
    f, t = reading(R, force_tool)
    msg.force, msg.torque = [float(v) for v in f], [float(v) for v in t]
    return msg


def _clock(types, utime):
    msg = types.sim_clock_t()
    msg.utime, msg.seq = utime, utime // 1000
    return msg


def test_the_demonstrator_gives_way_to_hdd_wrench_only_in_the_reactive_phases():
    from workcell.bus import message_types
    from workcell.node import Node
    types = message_types(RuntimeError)
    bus = lcm.LCM("memq://")
    script = scripts.insertion_script(7)
    align_start = next(t for t, _, name in script.phase_changes if name == "align")
    sent = {"plain": [], "reacting": []}
    with Node("reactive-test", lcm_instance=bus, handle_signals=False) as node:
        plain = demonstrator.Demonstrator(node, script, 0)               # the script alone
        demo = demonstrator.Demonstrator(node, script, 0, hand=demonstrator.hand_for(script))
        plain.publish_command = sent["plain"].append
        demo.publish_command = sent["reacting"].append
        t0 = 1_000_000
        plain.start_utime = demo.start_utime = t0
        for step in range(int((align_start + 0.4) / demo.period_s)):
            utime = t0 + int(round(step * demo.period_s * 1e6))
            bus.publish("SIM_CLOCK", _clock(types, utime).encode())
            R = demo._commanded_R if demo._commanded_R is not None else np.eye(3)
            # A steady 0.5 N sideways along tool y, as a wall would push the peg.
            bus.publish(demonstrator.HDD_WRENCH, _wrench(types, utime, R, (0.0, 0.5, 0.0)).encode())
            node.spin_once(0.0)
            assert node.clock.utime() == utime
            plain.step()
            demo.step()
    phases = [t.phase for t in sent["plain"]]
    shifts = [np.subtract(r.position, p.position) for p, r in zip(sent["plain"], sent["reacting"])]
    before = [np.linalg.norm(s) for s, phase in zip(shifts, phases) if phase == 0]
    assert max(before) < 1e-12                  # approaching by eye: no reaction
    assert demo.reactive_steps > 0 and phases[-1] == 1
    # 0.4 s into the align the hand has given way along the push (tool y), and only along it.
    R_end = demo._commanded_R
    along = shifts[-1] @ R_end[:, 1]
    assert along > 0.3 * G.linear_gain * (0.5 - G.force_deadband) * 0.4
    assert abs(shifts[-1] @ R_end[:, 0]) < 0.1 * along
