"""The demonstrator's reactive hand: what a person does with what the HDD's sensor makes them feel.

One place for the hand's reaction to contact (thesis ch. 5: a demonstrator gives way to the
contact): pushed sideways by a wall the hand drifts with the push, twisted by a two-point contact
the wrist turns with the twist — in tool x and y at the TCP, a gain times the low-passed contact
wrench beyond a deadband, integrated into a bounded offset over the script's target; the tool
axis is left to the script. Transport-free; the demonstrator (workcell.demonstration.demonstrator)
feeds it each HDD_WRENCH reading. The law, its gains and limits: docs/demonstration.md, "The
reactive hand".

    hand = ReactiveHand(DeviceGeometry(mass=0.8, com=(0, 0, 0.04), tcp_offset=(0, 0, 0.150)))
    wrench = hand.contact_wrench(force, torque, R_device)   # at the TCP, tool (= device) axes
    hand.update(dt, wrench, R_device, active=True)           # integrates the correction
    position, orientation = hand.apply(position, orientation)
"""
import dataclasses
import math

import numpy as np

from workcell.demonstration.scripts import GRAVITY, quat_to_matrix


@dataclasses.dataclass(frozen=True)
class DeviceGeometry:
    """What the hand knows of the device it holds: its weight and where the tool centre point is,
    in the device (F/T sensing) frame."""
    mass: float          # kg
    com: tuple           # m, device frame
    tcp_offset: tuple    # m, the TCP in the device frame


@dataclasses.dataclass(frozen=True)
class ReactionGains:
    """The reactive law's constants (module docstring). CHOSEN: see there."""
    linear_gain: float = 0.004          # m/(N s)
    angular_gain: float = 0.12          # rad/(N m s)
    # Under these the hand feels nothing: the sensor's noise and the device's own inertia while
    # the script moves it (0.05-0.1 N, 0.005-0.012 N m at the TCP in the insertion's free motion).
    force_deadband: float = 0.08        # N
    torque_deadband: float = 0.008      # N m
    max_speed: float = 0.006            # m/s
    max_angular_speed: float = math.radians(4.0)  # rad/s
    max_offset: float = 0.002           # m
    max_angle: float = math.radians(4.0)
    filter_s: float = 0.05              # s, the hand's feeling (a first-order low-pass)

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError("ReactionGains.%s = %r: give a finite number >= 0" % (f.name, value))


def deadzone(vector, width):
    """The vector shortened by `width` (zero inside it): a feeling that starts at a threshold."""
    norm = float(np.linalg.norm(vector))
    if norm <= width:
        return np.zeros_like(vector)
    return vector * (1.0 - width / norm)


def saturate(vector, limit):
    norm = float(np.linalg.norm(vector))
    return vector if norm <= limit else vector * (limit / norm)


def rotation_matrix(rotvec):
    """Rodrigues: the rotation by |rotvec| about rotvec."""
    rotvec = np.asarray(rotvec, float)
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-15:
        return np.eye(3)
    k = rotvec / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def rotation_vector(R):
    """The inverse of rotation_matrix for angles below pi."""
    cos = max(-1.0, min(1.0, (np.trace(R) - 1) / 2))
    angle = math.acos(cos)
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-12:
        return 0.5 * axis
    return axis * (angle / (2 * math.sin(angle)))


def matrix_to_quat(R):
    """w x y z of a rotation matrix (Shepperd's method: stable for every rotation)."""
    R = np.asarray(R, float)
    t = np.trace(R)
    if t > 0:
        s = 2 * math.sqrt(1 + t)
        q = [s / 4, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2 * math.sqrt(1 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0] * 4
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = s / 4
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.array(q)
    return q / np.linalg.norm(q) * (1 if q[0] >= 0 else -1)


class ReactiveHand:
    """The reactive law (module docstring) and the pose correction it has built up."""

    def __init__(self, device, gains=ReactionGains()):
        self.device = device
        self.gains = gains
        self._com = np.asarray(device.com, float)
        self._tcp = np.asarray(device.tcp_offset, float)
        self.reset()

    def reset(self):
        """Forget the correction and the feeling (a new demonstration)."""
        self.offset = np.zeros(3)          # m, the TCP's shift, base_link
        self.rotation = np.eye(3)          # the turn about the TCP, base_link
        self.felt = np.zeros(6)            # the low-passed contact wrench, tool axes at the TCP
        self.twist_tool = np.zeros(6)      # the last correction velocity [v; w], tool axes

    def contact_wrench(self, force, torque, R_device):
        """What the work exerts on the tool, at the TCP in tool (= device) axes, from one HDD_WRENCH
        reading (what the tool side exerts on the sensor, the device's weight included): the weight
        m g at the centre of mass taken out, the torque moved from the sensor to the TCP."""
        weight = np.asarray(R_device, float).T @ np.array([0.0, 0.0, -self.device.mass * GRAVITY])
        f = np.asarray(force, float) - weight
        t = np.asarray(torque, float) - np.cross(self._com, weight)
        return np.concatenate([f, t + np.cross(-self._tcp, f)])

    def update(self, dt, wrench_tool, R_device, active):
        """One step of dt s. `wrench_tool` is contact_wrench(...) or None (no fresh reading: the hand
        feels nothing new and does not move); while not `active` the correction is held."""
        g = self.gains
        if wrench_tool is not None:
            a = dt / (g.filter_s + dt) if g.filter_s > 0 else 1.0
            self.felt = self.felt + a * (np.asarray(wrench_tool, float) - self.felt)
        if not active or wrench_tool is None:
            self.twist_tool = np.zeros(6)
            return self.twist_tool
        v = saturate(g.linear_gain * deadzone(self.felt[0:2], g.force_deadband), g.max_speed)
        w = saturate(g.angular_gain * deadzone(self.felt[3:5], g.torque_deadband), g.max_angular_speed)
        self.twist_tool = np.array([v[0], v[1], 0.0, w[0], w[1], 0.0])
        R = np.asarray(R_device, float)
        self.offset = saturate(self.offset + R @ self.twist_tool[:3] * dt, g.max_offset)
        turned = rotation_matrix(R @ self.twist_tool[3:] * dt) @ self.rotation
        self.rotation = rotation_matrix(saturate(rotation_vector(turned), g.max_angle))
        return self.twist_tool

    def apply(self, position, orientation):
        """The script's target (device frame: position, w x y z quaternion) with the correction: the
        TCP shifted by `offset` and the device turned by `rotation` about the TCP."""
        R = quat_to_matrix(orientation)
        tcp = np.asarray(position, float) + R @ self._tcp
        R_new = self.rotation @ R
        return tcp + self.offset - R_new @ self._tcp, matrix_to_quat(R_new)
