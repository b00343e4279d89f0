"""Writes the seed corpora of the fuzz targets: one folder OUT_DIR/<what>_<name> per seed kind.

    python fuzz/make_seeds.py OUT_DIR KIND...

A target's seeds (the third column of targets.tsv, or a Python target's kind) are
  message:all     the seeds of every type together;
  message:<type>  encoded messages of that type: the default message, every array of it filled
                  with 1 and with 3 elements (found from the generated class's own field tables,
                  so a new type gets seeds with no edit here), and for the types the processes
                  validate, the messages they accept (a trajectory from home, a skill model of
                  each kind, obstacles, an amplifier command, a cloud of objects on a table);
  file:<kind>     the project's shipped files of that kind (launch/, sim_bridge/scenes/, model/,
                  rt_controller/config/, fuzz/seeds/), and for lcm_log a small log of seed
                  messages, whole and cut short.
Seeds are whole packets or whole files, as the targets take them. The message classes are those of
the build in $WORKCELL_BUILD_DIR (the fuzz build generates them too). A kind this script does not
know stops it: every target must have seeds.
"""
from __future__ import annotations

import hashlib
import math
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HOME = [0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0]
JOINTS = [f"joint_{i}" for i in range(1, 7)]

# The shipped files of each kind (globs from the top of the checkout).
FILES = {
    "controller_config": ["rt_controller/config/*.yaml"],
    "scene": ["sim_bridge/scenes/*.yaml"],
    "payload": ["fuzz/seeds/payload/*.yaml"],
    "urdf": ["model/*.urdf"],
    "drivetrain": ["model/*_drivetrain.yaml"],
    "collision": ["model/*_collision.yaml"],
    "launch": ["launch/*.yaml"],
    "skill_model_file": ["fuzz/seeds/skill_model_file/*"],
    "config_yaml": ["rt_controller/config/*.yaml", "model/*.yaml", "sim_bridge/scenes/*.yaml", "launch/*.yaml"],
    "scenario": ["python/workcell/planning/scenarios/*.yaml"],
}


def _lcmtypes():
    sys.path.insert(0, str(ROOT / "python"))
    from workcell import lcmtypes  # noqa: PLC0415 (needs the build's folder on the package path)
    return lcmtypes


def _array(typename, dims, counts, make):
    """A value of dimensions `dims` (ints or count-field names) with the element from make()."""
    size = dims[0] if isinstance(dims[0], int) else counts
    if len(dims) == 1 and typename == "byte":
        return bytes(range(1, size + 1))
    if len(dims) == 1:
        return [make() for _ in range(size)]
    return [_array(typename, dims[1:], counts, make) for _ in range(size)]


def filled(cls, lcmtypes, counts):
    """An instance of `cls` whose every variable-length array has `counts` elements (nested types
    likewise), every count field saying so, and every value plausible."""
    msg = cls()
    count_fields = {d for dims in cls.__dimensions__ if dims for d in dims if isinstance(d, str)}
    for name, typename, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
        if typename.startswith("workcell."):
            nested = lcmtypes.TYPES[typename.split(".", 1)[1]]
            make = lambda nested=nested: filled(nested, lcmtypes, counts)  # noqa: E731
        elif typename == "string":
            make = lambda name=name: name  # noqa: E731
        elif typename == "boolean":
            make = lambda: True  # noqa: E731
        elif typename in ("double", "float"):
            make = lambda: 0.5  # noqa: E731
        elif typename == "byte":
            make = lambda: 1  # noqa: E731
        else:  # integers
            make = lambda name=name: counts if name in count_fields else 1  # noqa: E731
        setattr(msg, name, make() if dims is None else _array(typename, dims, counts, make))
    return msg


def pose(x, y, z, w=1.0, qx=0.0, qy=0.0, qz=0.0, lcmtypes=None):
    p = lcmtypes.pose_t()
    p.position = [x, y, z]
    p.orientation = [w, qx, qy, qz]
    return p


def controller_commands(t):
    def command(mode):
        c = t.controller_command_t()
        c.seq, c.session, c.mode, c.speed_scale = 1, 1, mode, 1.0
        return c

    out = [command(t.controller_command_t.MODE_HOLD)]
    c = command(t.controller_command_t.MODE_JOINT_TARGET)
    c.num_joints, c.joint_target = 6, [0.2, 0.1, -0.1, 0.3, -1.4, 0.5]
    out.append(c)
    c = command(t.controller_command_t.MODE_JOINT_TRAJECTORY)
    tr = c.trajectory
    tr.num_joints, tr.num_knots, tr.joint_names = 6, 11, list(JOINTS)
    tr.time_from_start = [0.05 * k for k in range(11)]
    tr.positions = [[q + (0.1 * math.sin(0.1 * k) if i == 0 else 0.0) for i, q in enumerate(HOME)] for k in range(11)]
    tr.velocities = [[0.0] * 6 for _ in range(11)]
    tr.accelerations = [[0.0] * 6 for _ in range(11)]
    out.append(c)
    c = command(t.controller_command_t.MODE_CARTESIAN_PATH)
    c.num_path_points = 2
    c.path = [pose(0.45, 0.0, 0.4, 0.0, 1.0, 0.0, 0.0, lcmtypes=t), pose(0.45, 0.08, 0.4, 0.0, 1.0, 0.0, 0.0, lcmtypes=t)]
    c.path_time = [0.0, 0.0]
    out.append(c)
    c = command(t.controller_command_t.MODE_CARTESIAN_VELOCITY)
    c.twist = [0.02, 0.0, 0.0, 0.0, 0.0, 0.0]
    out.append(c)
    out.append(command(t.controller_command_t.MODE_LEAD_THROUGH))
    c = command(t.controller_command_t.MODE_HYBRID_FORCE)
    c.force_axes = [False, False, True, False, False, False]
    c.force_reference = [0.0, 0.0, 5.0, 0.0, 0.0, 0.0]
    out.append(c)
    c = command(t.controller_command_t.MODE_HOLD)
    c.alarm_reset = True
    c.mac_length, c.mac = 32, bytes(range(32))
    out.append(c)
    return out


def skill_models(t):
    wrench = t.skill_model_t()
    wrench.name, wrench.frame, wrench.seq = "peg", "tool", 1
    wrench.num_components, wrench.input_dim, wrench.output_dim, wrench.dim = 2, 6, 6, 12
    wrench.variable_names = ["fx", "fy", "fz", "tx", "ty", "tz", "vx", "vy", "vz", "wx", "wy", "wz"]
    wrench.weights = [0.5, 0.5]
    wrench.means = [[0.1 * (k + 1)] * 12 for k in range(2)]
    wrench.covariances = [[[1.0 if i == j else 0.1 for j in range(12)] for i in range(12)] for _ in range(2)]
    force = t.skill_model_t()
    force.name, force.frame, force.seq = "grinding", "base_link", 7
    force.num_components, force.input_dim, force.output_dim, force.dim = 1, 2, 1, 3
    force.variable_names = ["x", "y", "fz"]
    force.weights = [1.0]
    force.means = [[0.4, 0.0, 10.0]]
    force.covariances = [[[0.01, 0.0, 0.01], [0.0, 0.01, 0.0], [0.01, 0.0, 1.01]]]
    return [wrench, force]


def obstacle_lists(t):
    lst = t.obstacle_list_t()
    lst.frame = "base_link"
    for k, shape in enumerate((t.obstacle_t.SHAPE_SPHERE, t.obstacle_t.SHAPE_CAPSULE, t.obstacle_t.SHAPE_CYLINDER,
                               t.obstacle_t.SHAPE_BOX, t.obstacle_t.SHAPE_PLANE)):
        o = t.obstacle_t()
        o.id, o.shape, o.radius, o.half_length = f"obstacle_{k}", shape, 0.05, 0.1
        o.half_extents = [0.05, 0.05, 0.05]
        o.pose = pose(0.45, -0.3 + 0.15 * k, 0.35, lcmtypes=t)
        lst.obstacles.append(o)
    lst.num_obstacles = len(lst.obstacles)
    return [lst]


def dsa_commands(t):
    c = t.dsa_command_t()
    c.status_seq, c.session, c.num_axes, c.mode = 1, 0x5E55, 6, t.dsa_command_t.MODE_TORQUE
    c.motor_torque, c.motor_current = [0.5] * 6, [0.0] * 6
    c.servo_on, c.brake_release, c.motor_position_reference = True, [True] * 6, [0.0] * 6
    reset = t.dsa_command_t()
    for name in c.__slots__:
        setattr(reset, name, getattr(c, name))
    reset.alarm_reset, reset.session, reset.mode = True, 0x1234, t.dsa_command_t.MODE_CURRENT
    return [c, reset]


def point_clouds(t):
    cloud = t.point_cloud_t()
    cloud.frame = "base_link"
    table = [[0.5 + 0.01 * i, 0.01 * j, 0.0] for i in range(-10, 11) for j in range(-10, 11)]
    box = [[0.5 + 0.004 * i, 0.004 * j, 0.02 + 0.004 * k] for i in range(5) for j in range(5) for k in range(5)]
    cloud.xyz = table + box
    cloud.num_points = len(cloud.xyz)
    cloud.num_colors = cloud.num_points
    cloud.rgb = [bytes([200, 100, 50])] * cloud.num_points
    return [cloud]


def frame_lists(t):
    lst = t.frame_list_t()
    lst.source = "sim_bridge"
    for parent, child in (("base_link", "kinect"), ("kinect", "kinect_depth_optical"),
                          ("base_link", "stereo"), ("stereo", "stereo_depth_optical")):
        f = t.frame_transform_t()
        f.parent, f.child = parent, child
        f.pose = pose(0.1, 0.2, 1.5, 0.5, 0.5, -0.5, 0.5, lcmtypes=t)
        lst.frames.append(f)
    lst.num_frames = len(lst.frames)
    return [lst]


def teleop_targets(t):
    """The stream's targets as a device sends them: joints, a reachable pose, one out of reach, the
    deadman released."""
    def target(kind, seq, deadman=True):
        m = t.teleop_target_t()
        m.seq, m.session, m.kind, m.deadman = seq, 1, kind, deadman
        m.pose = pose(0.45, 0.0, 0.4, 0.0, 1.0, 0.0, 0.0, lcmtypes=t)
        return m

    out = []
    m = target(t.teleop_target_t.TARGET_JOINTS, 2)
    m.num_joints, m.joints, m.joint_velocities = 6, [0.2, 0.1, -0.1, 0.3, -1.4, 0.5], [0.0] * 6
    out.append(m)
    out.append(target(t.teleop_target_t.TARGET_POSE, 4))
    m = target(t.teleop_target_t.TARGET_POSE, 6)
    m.pose = pose(2.0, 0.0, 0.4, 0.0, 1.0, 0.0, 0.0, lcmtypes=t)
    out.append(m)
    out.append(target(t.teleop_target_t.TARGET_POSE, 8, deadman=False))
    return out


SAMPLES = {
    "controller_command_t": controller_commands,
    "teleop_target_t": teleop_targets,
    "skill_model_t": skill_models,
    "obstacle_list_t": obstacle_lists,
    "dsa_command_t": dsa_commands,
    "point_cloud_t": point_clouds,
    "frame_list_t": frame_lists,
}


def message_seeds(lcmtypes, type_name):
    cls = lcmtypes.TYPES[type_name]
    messages = [cls(), filled(cls, lcmtypes, 1), filled(cls, lcmtypes, 3)]
    if type_name in SAMPLES:
        messages += SAMPLES[type_name](lcmtypes)
    return [m.encode() for m in messages]


def lcm_log_seeds(lcmtypes):
    """Small lcm-logger files of the seed messages: whole, and cut inside its last event."""
    import lcm  # noqa: PLC0415
    import tempfile  # noqa: PLC0415
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "seed.lcmlog"
        log = lcm.EventLog(str(path), "w", overwrite=True)
        for k, (channel, type_name) in enumerate((("DSA_STATUS", "dsa_status_t"), ("CONTROLLER_COMMAND", "controller_command_t"),
                                                  ("DSA_STATUS", "dsa_status_t"), ("FT_WRENCH", "wrench_t"))):
            log.write_event(1_000_000 + 1000 * k, channel, message_seeds(lcmtypes, type_name)[1 + k % 2])
        log.close()
        whole = path.read_bytes()
    return [whole, whole[:-7]]


def file_seeds(kind):
    if kind not in FILES:
        sys.exit(f"make_seeds: no seed files for the kind '{kind}' (add it to FILES)")
    paths = sorted({p for pattern in FILES[kind] for p in ROOT.glob(pattern) if p.is_file()})
    if not paths:
        sys.exit(f"make_seeds: the kind '{kind}' has no seed file ({', '.join(FILES[kind])})")
    return [p.read_bytes() for p in paths]


def main(argv):
    if len(argv) < 3:
        sys.exit(__doc__)
    out, kinds = Path(argv[1]), sorted(set(argv[2:]))
    lcmtypes = None
    for kind in kinds:
        what, _, name = kind.partition(":")
        if what == "message":
            lcmtypes = lcmtypes or _lcmtypes()
            names = lcmtypes.TYPE_NAMES if name == "all" else [name]
            seeds = [data for n in names for data in message_seeds(lcmtypes, n)]
        elif kind == "file:lcm_log":
            lcmtypes = lcmtypes or _lcmtypes()
            seeds = lcm_log_seeds(lcmtypes)
        else:
            seeds = file_seeds(name)
        folder = out / kind.replace(":", "_")
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir(parents=True)
        for data in seeds:  # named by content, as libFuzzer names its corpus files
            (folder / hashlib.sha1(data).hexdigest()).write_bytes(data)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
