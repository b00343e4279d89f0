"""workcell.view.scene: the one place where a CellState is drawn into a viser server — `SceneView`,
the 3D scene (robot, obstacles, clouds, paths, control points, wrench, grasps, skeleton, camera)
and the side panel (controller mode and state, rejections, safety limits, timing, heartbeats).

    scene = SceneView(server, robot)      # adds the robot, the layer toggles and the panel
    scene.draw(state)                     # re-sends only the items whose version changed

The scene's root is base_link — or, with robots under channel prefixes (a cell of two arms), the
world, each robot drawn at its base pose (CellState.robots; its URDF under `/robot_<name>`, its
fingers, executed path, control points, wrench and capsules under names ending `_<name>`), the
panel a block per robot. `draw` holds `state.lock` and touches only items whose
`state.versions[item]` moved since it last drew them, and reuses handles (a new pose, new points)
wherever viser lets it, so a 30 Hz render loop costs nothing while the cell is still and an 80k
cloud costs one float32 buffer when it changes. A hidden layer is not drawn at all; it catches up
when it is shown again. The robot is the URDF's primitive visuals (viser.extras.ViserUrdf through
yourdfpy: plain meshes, no Draco, nothing fetched); the collision capsules come from the robot
model the controller uses. What it draws, in which colours: docs/view.md.
"""
from __future__ import annotations

import math
import re
import zlib
from collections import Counter
from pathlib import Path
from typing import Optional

import numpy as np

import workcell
from workcell.view.state import CellState, transform_points

URDF_FILE = "lrmate200id7l.urdf"

# Layers: the toggle's label -> the scene group holding it, and whether it starts shown.
LAYERS = {
    "capsules": ("/capsules", False),
    "planner obstacles": ("/obstacles", True),
    "truth": ("/truth", False),
    "clouds": ("/clouds", True),
    "paths": ("/paths", True),
    "control points": ("/control_points", True),
    "grasps": ("/grasps", True),
    "skeleton": ("/skeleton", True),
    "wrench": ("/wrench", True),
    "camera": ("/camera", True),
}
# Which layer an item of CellState.versions is drawn in (the robot, fingers and panel always are).
ITEM_LAYER = {"obstacles": "planner obstacles", "truth": "truth", "cloud": "clouds",
              "object_clouds": "clouds", "plan": "paths", "executed": "paths",
              "control_points": "control points", "grasps": "grasps", "skeleton": "skeleton",
              "wrench": "wrench", "frustum": "camera"}

# Colours (RGB 0..255).
CAPSULE_COLOR = (80, 160, 255)
CAPSULE_OPACITY = 0.35
FINGER_COLOR = (60, 62, 68)
OBSTACLE_COLOR = (235, 90, 40)
OBSTACLE_OPACITY = 0.5
TRUTH_COLOR = (40, 200, 90)
CLOUD_LOW, CLOUD_HIGH = np.array([40, 90, 200]), np.array([230, 230, 240])  # by height, no colours
PLAN_COLOR = (40, 110, 255)
EXECUTED_COLOR = (255, 140, 0)
FORCE_COLOR = (220, 30, 30)
TORQUE_COLOR = (150, 40, 200)
SKELETON_COLOR = (0, 190, 200)
FRUSTUM_COLOR = (60, 60, 60)
ACTIVE_LINE_COLOR = (230, 0, 60)
INACTIVE_LINE_COLOR = (150, 150, 150)
PALETTE = np.array([(228, 26, 28), (55, 126, 184), (77, 175, 74), (152, 78, 163), (255, 127, 0),
                    (166, 86, 40), (247, 129, 191), (0, 160, 160)])

# Sizes.
POINT_SIZE = 0.004            # m
OBJECT_POINT_SIZE = 0.005
PATH_THICKNESS = 0.004
FORCE_SCALE = 0.01            # m per N: 10 N is a 0.1 m arrow
TORQUE_SCALE = 0.2            # m per N m
CONTROL_POINT_RADIUS = (0.008, 0.015)  # m: inactive, active
GRASP_AXES = 0.04
FRUSTUM_SCALE = 0.15
PLANE_SIDE = 1.6              # m: a plane obstacle is drawn as a square this wide
FINGER_SIZE = (0.018, 0.008, 0.05)     # m: across, thick (along the closing y), long (along z)
MAX_DRAWN = 256               # obstacles or bodies drawn as their own nodes (lists are untrusted)
MAX_GRASPS = 32               # the best ones

_SAFE = re.compile(r"[^A-Za-z0-9_\-]")
_MARKDOWN = re.compile(r"([\\`*_{}\[\]<>()#+\-!|~])")


def _safe(name: str) -> str:
    return _SAFE.sub("_", name)[:60] or "_"


def _wxyz(R) -> np.ndarray:
    from workcell.geometry import matrix_quaternion
    return np.asarray(matrix_quaternion(R), dtype=float)


def _z_to(direction) -> np.ndarray:
    """A rotation taking z onto `direction` (unit)."""
    z = np.asarray(direction, dtype=float)
    x = np.cross([0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _quaternion_product(a, b) -> np.ndarray:
    """a b of two quaternions w x y z."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def distance_color(distance: float, d0: float) -> np.ndarray:
    """Red at contact, yellow at d0 / 2, green at d0 (a control point's colour)."""
    s = float(np.clip(distance / d0, 0.0, 1.0))
    return np.array([255, int(255 * 2 * s), 0]) if s < 0.5 else np.array([int(255 * 2 * (1 - s)), 200, 0])


def _names(cls, prefix):
    return {getattr(cls, n): n[len(prefix):] for n in dir(cls) if n.startswith(prefix)}


def _limit_names(bits) -> list:
    from workcell.programming.imitation_node import limit_names
    return limit_names(bits)


class SceneView:
    """A CellState drawn into a viser server (see the module docstring)."""

    def __init__(self, server, robot, *, state_toggles=True, urdf=None):
        from workcell import controller_command_t, controller_status_t, node_status_t

        self.server = server
        self.robot = robot
        self.draws = Counter()              # item -> times drawn (what a still cell must not grow)
        self._drawn = {}                    # item -> (state uid, version) drawn
        self._panel = ""
        self._nodes_panel = ""
        self._mode_names = _names(controller_command_t, "MODE_")
        self._state_names = _names(controller_status_t, "STATE_")
        self._node_states = _names(node_status_t, "STATE_")

        scene = server.scene
        scene.set_up_direction("+z")
        server.initial_camera.position = (1.7, -1.5, 1.25)
        server.initial_camera.look_at = (0.35, 0.0, 0.4)
        scene.add_grid("/table", width=2.0, height=2.0, cell_size=0.1, section_size=0.5,
                       plane="xy", position=(0.0, 0.0, 0.0))
        self._groups = {label: scene.add_frame(node, show_axes=False, visible=on)
                        for label, (node, on) in LAYERS.items()}

        self._urdf_path = Path(urdf) if urdf is not None else Path(workcell.MODEL_DIR) / URDF_FILE
        self._robots_visible = True
        self._robot_nodes = {}              # channel prefix -> _RobotNodes
        # The unprefixed robot, as the view always had it (a single arm, shown from the start).
        first = self._add_robot("")
        self._robot_frame, self._urdf, self._joint_frames = first.frame, first.urdf, first.joint_frames
        self._capsules, self._fingers_frame, self._fingers = first.capsules, first.fingers_frame, first.fingers

        self._obstacle_nodes = {}           # group -> {id: (key, handle)}
        self._plan_lines = set()            # the plan lines ever drawn (one per arm)
        self._nodes = {}                    # single handles by name
        self._object_clouds = {}            # id -> handle
        self._frustums = {}                 # camera -> (key, handle)

        self._toggles = {}
        with server.gui.add_folder("Cell"):
            self._panel_handle = server.gui.add_markdown("no CONTROLLER_STATUS yet")
            self._nodes_handle = server.gui.add_markdown("no heartbeats yet")
        if state_toggles:
            with server.gui.add_folder("Layers"):
                for label, (_, on) in LAYERS.items():
                    box = server.gui.add_checkbox(label, initial_value=on)
                    box.on_update(lambda event, label=label: self.set_layer(label, event.target.value))
                    self._toggles[label] = box

    # -- what tests and the other view parts read ------------------------------------------------
    def show_robot(self, visible: bool) -> None:
        """Show or hide the whole robot, every robot of the cell (a render without it is what the
        browser tests compare)."""
        self._robots_visible = bool(visible)
        for nodes in self._robot_nodes.values():
            nodes.frame.visible = bool(visible) and nodes.shown

    def robot_joints_shown(self, prefix: str = "") -> Optional[np.ndarray]:
        """The joints the robot (of channel prefix `prefix`) was last drawn at (None before its
        first status)."""
        nodes = self._robot_nodes.get(prefix)
        return None if nodes is None or nodes.joints_shown is None else nodes.joints_shown.copy()

    def robot_base_shown(self, prefix: str = "") -> Optional[np.ndarray]:
        """The pose (4x4, in the scene's root) the robot of `prefix` is drawn at; None for none."""
        nodes = self._robot_nodes.get(prefix)
        return None if nodes is None else nodes.base.copy()

    def robot_nodes(self, prefix: str = ""):
        """The scene nodes of the robot of `prefix` (tests), None before it was drawn."""
        return self._robot_nodes.get(prefix)

    def panel_text(self) -> str:
        """The side panel's markdown as last sent (status, then heartbeats)."""
        return self._panel + "\n\n" + self._nodes_panel

    def layer_visible(self, label: str) -> bool:
        return self._groups[label].visible

    def set_layer(self, label: str, visible: bool) -> None:
        """Shows or hides a layer (what its checkbox does); a shown layer catches up at the next draw."""
        self._groups[label].visible = bool(visible)
        toggle = self._toggles.get(label)
        if toggle is not None and toggle.value != bool(visible):
            toggle.value = bool(visible)

    def handle(self, name: str):
        """The scene handle of a single item by its node name (tests), or None."""
        return self._nodes.get(name)

    # -- drawing -----------------------------------------------------------------------------------
    def draw(self, state: CellState) -> None:
        # atomic: the browser applies one draw at once (the fingers with the arm), and viser wakes
        # its event loop once per draw instead of once per message (most of a draw's cost)
        with state.lock, self.server.atomic():
            self._draw_robots(state)
            for item, draw in (("status", self._draw_panel), ("heartbeats", self._draw_nodes),
                               ("obstacles", self._draw_obstacles), ("truth", self._draw_truth),
                               ("cloud", self._draw_cloud), ("object_clouds", self._draw_object_clouds),
                               ("plan", self._draw_plan), ("grasps", self._draw_grasps),
                               ("skeleton", self._draw_skeleton), ("frustum", self._draw_frustums)):
                version = (state.uid, state.versions[item])
                if item == "heartbeats":
                    # ages change with the clock: redrawn once a second as well
                    version += (None if state.now is None else math.floor(state.now),)
                if item == "status":
                    # the panel has a block per robot: one whose robots came or went is redrawn
                    version += (tuple(r.prefix for r in state.shown_robots()),)
                if item == "plan":
                    # each plan is drawn at its arm's base: redrawn when that moves
                    version += (tuple((p, _base_version(state, p)) for p in state.plans),)
                if self._drawn.get(item) == version:
                    continue
                layer = ITEM_LAYER.get(item)
                if layer is not None and not self._groups[layer].visible:
                    continue
                draw(state)
                self._drawn[item] = version
                self.draws[item] += 1

    # the robots
    def _add_robot(self, prefix):
        """The scene nodes of the robot of channel prefix `prefix`: "" is today's single robot
        (/robot, /fingers, /paths/executed, ...), "LEFT_" the same names ending in _left."""
        from viser.extras import ViserUrdf
        import yourdfpy
        scene = self.server.scene
        nodes = _RobotNodes(prefix)
        sfx = nodes.suffix
        nodes.frame = scene.add_frame(f"/robot{sfx}", show_axes=False)
        model = yourdfpy.URDF.load(str(self._urdf_path), build_scene_graph=True, load_meshes=True,
                                   build_collision_scene_graph=False, load_collision_meshes=False)
        nodes.urdf = ViserUrdf(self.server, model, root_node_name=f"/robot{sfx}")
        nodes.urdf.update_cfg(np.zeros(len(nodes.urdf.get_actuated_joint_names())))  # places every frame once
        nodes.joint_frames = self._actuated_frames(model, nodes.urdf)
        nodes.capsules = self._add_capsules(sfx)
        nodes.fingers_frame = scene.add_frame(f"/fingers{sfx}", show_axes=False, visible=False)
        nodes.fingers = [scene.add_box(f"/fingers{sfx}/{side}", color=FINGER_COLOR, dimensions=FINGER_SIZE)
                         for side in ("left", "right")]
        self._robot_nodes[prefix] = nodes
        return nodes

    def _draw_robots(self, state):
        """Each robot's items (arm, fingers, executed path, control points, wrench, capsules) where
        its own versions or its base moved; a robot the state does not show is hidden."""
        shown = {r.prefix: r for r in state.shown_robots()}
        for prefix in shown:
            if prefix not in self._robot_nodes:
                self._add_robot(prefix).frame.visible = self._robots_visible
        for prefix, nodes in self._robot_nodes.items():
            r = shown.get(prefix)
            if (r is not None) != nodes.shown:
                nodes.shown = r is not None
                nodes.frame.visible = nodes.shown and self._robots_visible
                if not nodes.shown:
                    nodes.fingers_frame.visible = False
                    for name in (nodes.executed, nodes.points, nodes.lines, nodes.arrows):
                        self._hide(name)
                    for _, _, h in nodes.capsules:
                        h.visible = False
                    nodes.drawn.clear()
                else:
                    for _, _, h in nodes.capsules:
                        h.visible = True
            if r is None:
                continue
            base = r.versions["base"]
            if nodes.drawn.get("base") != (state.uid, base):
                if not np.array_equal(r.base, nodes.base):
                    nodes.base = r.base.copy()
                    nodes.frame.wxyz, nodes.frame.position = _wxyz(r.base[:3, :3]), r.base[:3, 3]
                nodes.drawn["base"] = (state.uid, base)
            for item, draw in (("robot", self._draw_robot), ("gripper", self._draw_fingers),
                               ("executed", self._draw_executed), ("control_points", self._draw_control_points),
                               ("wrench", self._draw_wrench)):
                version = (state.uid, r.versions[item], base)
                if nodes.drawn.get(item) == version:
                    continue
                layer = ITEM_LAYER.get(item)
                if layer is not None and not self._groups[layer].visible:
                    continue
                draw(r, nodes, state)
                nodes.drawn[item] = version
                self.draws[item] += 1
            robot = (state.uid, r.versions["robot"], base)
            if self._groups["capsules"].visible and nodes.drawn.get("capsules") != robot:
                if r.joints is not None:
                    self._place_capsules(r.joints, nodes)
                    self.draws["capsules"] += 1
                nodes.drawn["capsules"] = robot

    def _add_capsules(self, suffix=""):
        import trimesh
        handles = []
        for c in self.robot.model.capsules:
            a, b = np.asarray(c.a, dtype=float), np.asarray(c.b, dtype=float)
            length = float(np.linalg.norm(b - a))
            local = np.eye(4)
            local[:3, 3] = 0.5 * (a + b)
            if length > 1e-9:
                local[:3, :3] = _z_to((b - a) / length)
                mesh = trimesh.creation.capsule(height=length, radius=c.radius, count=[16, 16])
            else:
                mesh = trimesh.creation.icosphere(subdivisions=2, radius=c.radius)
            name = f"/capsules/{suffix[1:]}_{_safe(c.name)}" if suffix else f"/capsules/{_safe(c.name)}"
            h = self.server.scene.add_mesh_simple(name, mesh.vertices, mesh.faces,
                                                  color=CAPSULE_COLOR, opacity=CAPSULE_OPACITY)
            handles.append((c.link, local, h))
        return handles

    def _actuated_frames(self, model, urdf):
        """(origin rotation as w x y z, unit axis, frame handle) of each revolute joint, in the
        robot's joint order; None when ViserUrdf does not expose its joint frames.

        ViserUrdf.update_cfg re-sends the pose of every joint frame, fixed ones included: two
        websocket messages per frame, 5 ms a draw here. A revolute joint's frame only turns about
        its axis, so one rotation message per actuated joint is all a new configuration needs.
        The frames are ViserUrdf's own (viser 1.1.1, pinned: `_joint_frames` follows
        `urdf.joint_map`); another version without them falls back to update_cfg."""
        frames = getattr(urdf, "_joint_frames", None)
        joints = list(model.joint_map.values())
        if frames is None or len(frames) != len(joints):
            return None
        by_name = dict(zip((j.name for j in joints), zip(joints, frames)))
        out = []
        for name in self.robot.model.joint_names:
            joint, frame = by_name[name]
            if joint.type not in ("revolute", "continuous"):
                return None
            axis = np.asarray(joint.axis, dtype=float)
            out.append((_wxyz(joint.origin[:3, :3]), axis / np.linalg.norm(axis), frame))
        return out

    def _place_capsules(self, q, nodes):
        links = self.robot.link_poses(q)
        for link, local, h in nodes.capsules:
            T = nodes.base @ links[link] @ local
            h.wxyz, h.position = _wxyz(T[:3, :3]), T[:3, 3]

    def _draw_robot(self, r, nodes, state):
        if r.joints is None:
            return
        q = np.asarray(r.joints, dtype=float)
        if nodes.joint_frames is None:
            nodes.urdf.update_cfg(q)
        else:
            for (origin, axis, frame), angle in zip(nodes.joint_frames, q):
                frame.wxyz = _quaternion_product(origin, np.concatenate(
                    [[math.cos(0.5 * angle)], math.sin(0.5 * angle) * axis]))
        nodes.joints_shown = q.copy()
        self._draw_fingers(r, nodes, state)

    def _draw_fingers(self, r, nodes, state):
        if r.tcp is None or r.gripper_width is None:
            nodes.fingers_frame.visible = False
            return
        T = nodes.base @ r.tcp
        nodes.fingers_frame.wxyz, nodes.fingers_frame.position = _wxyz(T[:3, :3]), T[:3, 3]
        # the fingers close along the TCP's y; the TCP sits between the fingertips (z = 0)
        offset = 0.5 * r.gripper_width + 0.5 * FINGER_SIZE[1]
        for sign, h in zip((1.0, -1.0), nodes.fingers):
            h.position = (0.0, sign * offset, -0.5 * FINGER_SIZE[2] + 0.005)
        nodes.fingers_frame.visible = True

    # the panel
    def _draw_panel(self, state):
        robots = state.shown_robots()
        lines = []
        if any(r.prefix for r in robots):
            # a cell of several arms: a block per robot, named, its channels' prefix in what is missing
            for r in robots:
                lines.append(f"**{_escape(r.label)}**")
                lines.extend(self._robot_lines(r, f"{r.prefix}CONTROLLER_STATUS"))
        else:
            r = state.robot_view("")
            lines.extend(self._robot_lines(r, "CONTROLLER_STATUS") if r is not None else ["no CONTROLLER_STATUS yet"])
        if state.plan is not None:
            arm = f" ({state.plan.robot[:-1].lower()})" if state.plan.robot else ""
            lines.append(f"plan {state.plan.request_seq}{arm}: status {state.plan.status}"
                         + (f" — {_escape(state.plan.message)}" if state.plan.message else ""))
        refused = sum(state.refused.values())
        if refused:
            lines.append(f"view refused {refused}: {_escape(state.last_refusal)}")
        self._panel = "\n\n".join(lines)
        self._panel_handle.content = self._panel

    def _robot_lines(self, r, channel):
        """The panel's lines on one robot: its controller's status, then its gripper."""
        s = r.status
        lines = []
        if s is None:
            lines.append(f"no {channel} yet")
        else:
            lines.append(f"cycle {s.seq}")     # a paragraph of its own: the latency bench finds it
            lines.append(f"**{self._mode_names.get(s.mode, s.mode)}** · "
                         f"{self._state_names.get(s.state, s.state)} · command {s.command_seq}")
            limits = _limit_names(s.safety_limits)
            lines.append("limits: " + (", ".join(limits) if limits else "none")
                         + (f" — {_escape(s.safety_text)}" if s.safety_text else ""))
            if s.rejection:
                lines.append(f"rejected command {s.rejected_seq}: {_escape(s.rejection)}")
            if s.stream_rejection:
                lines.append(f"stream refused {s.stream_refused}: {_escape(s.stream_rejection)}")
            clearance = "∞" if math.isinf(s.clearance) else f"{1000 * s.clearance:.0f} mm"
            lines.append(f"clearance {clearance}, filter {'ACTIVE' if s.filter_active else 'off'}")
            lines.append(f"loop {s.cycle_time_mean_us:.0f}/{s.cycle_time_max_us:.0f} µs mean/max, "
                         f"p99 {s.cycle_time_p99_us:.0f} µs; latency p50 {s.latency_p50_us:.0f}, "
                         f"p99 {s.latency_p99_us:.0f} µs; overruns {s.overruns}")
        if r.gripper_width is not None:
            lines.append(f"gripper {1000 * r.gripper_width:.1f} mm")
        return lines

    def _draw_nodes(self, state):
        if not state.heartbeats:
            self._nodes_panel = "no heartbeats yet"
            self._nodes_handle.content = self._nodes_panel
            return
        now = state.now if state.now is not None else 0.0
        rows = ["| node | age | state |", "|---|---|---|"]
        for name in sorted(state.heartbeats):
            t, h = state.heartbeats[name]
            text = self._node_states.get(h.state, str(h.state)).lower()
            if h.packets_refused:
                text += f", refused {h.packets_refused}"
            rows.append(f"| {_escape(name)} | {max(0.0, now - t):.0f} s | {_escape(text)} |")
        self._nodes_panel = "\n".join(rows)
        self._nodes_handle.content = self._nodes_panel

    # obstacles and truth
    def _draw_obstacles(self, state):
        self._draw_shapes("/obstacles", state.obstacles or (), OBSTACLE_COLOR, False)

    def _draw_truth(self, state):
        shapes = []
        for body in state.truth or ():
            shapes.append(body.shape if body.shape is not None else body)
        self._draw_shapes("/truth", shapes, TRUTH_COLOR, True)

    def _draw_shapes(self, group, items, color, wireframe):
        """One node per obstacle id: moved when only its pose changed, re-added when its shape did."""
        nodes = self._obstacle_nodes.setdefault(group, {})
        seen = set()
        for i, o in enumerate(items[:MAX_DRAWN]):
            name = getattr(o, "id", None) or o.name
            if name in seen:
                name = f"{name}#{i}"
            seen.add(name)
            key = self._shape_key(o)
            entry = nodes.get(name)
            if entry is not None and entry[0] != key:
                entry[1].remove()
                entry = None
            T = o.pose
            if entry is None:
                entry = (key, self._add_shape(f"{group}/{len(nodes)}_{_safe(name)}_{i}", o, color, wireframe))
                nodes[name] = entry
            entry[1].wxyz, entry[1].position = _wxyz(T[:3, :3]), T[:3, 3]
        for name in list(nodes):
            if name not in seen:
                nodes.pop(name)[1].remove()

    @staticmethod
    def _shape_key(o):
        shape = getattr(o, "shape", None)
        if not isinstance(shape, str):
            return ("marker",)
        return (shape, round(o.radius, 6), round(o.half_length, 6), tuple(round(x, 6) for x in o.half_extents))

    def _add_shape(self, name, o, color, wireframe):
        import trimesh
        scene = self.server.scene
        shape = getattr(o, "shape", None)
        opacity = None if wireframe else OBSTACLE_OPACITY
        if shape == "sphere":
            return scene.add_icosphere(name, radius=o.radius, color=color, wireframe=wireframe, opacity=opacity)
        if shape == "box":
            return scene.add_box(name, color=color, dimensions=tuple(2 * x for x in o.half_extents),
                                 wireframe=wireframe, opacity=opacity)
        if shape == "cylinder":
            return scene.add_cylinder(name, radius=o.radius, height=2 * o.half_length, color=color,
                                      wireframe=wireframe, opacity=opacity)
        if shape == "capsule":
            mesh = trimesh.creation.capsule(height=2 * o.half_length, radius=o.radius, count=[16, 16])
            return scene.add_mesh_simple(name, mesh.vertices, mesh.faces, color=color,
                                         wireframe=wireframe, opacity=opacity)
        if shape == "plane":                # the free side is +z: the square's top face at z = 0
            mesh = trimesh.creation.box(extents=(PLANE_SIDE, PLANE_SIDE, 0.002))
            mesh.apply_translation((0.0, 0.0, -0.001))
            return scene.add_mesh_simple(name, mesh.vertices, mesh.faces, color=color,
                                         wireframe=wireframe, opacity=0.25)
        return scene.add_frame(name, axes_length=0.08, axes_radius=0.004)   # a body of unknown shape

    # clouds
    def _single(self, name, add, **props):
        """The handle `name`, added by add() the first time and updated by props afterwards."""
        h = self._nodes.get(name)
        if h is None:
            h = self._nodes[name] = add()
        else:
            for key, value in props.items():
                setattr(h, key, value)
            h.visible = True
        return h

    def _hide(self, name):
        h = self._nodes.get(name)
        if h is not None:
            h.visible = False

    def _draw_cloud(self, state):
        c = state.camera_cloud
        if c is None or len(c.xyz) == 0:
            return self._hide("/clouds/camera")
        colors = c.colors if c.colors is not None else _height_colors(c.xyz)
        self._single("/clouds/camera",
                     lambda: self.server.scene.add_point_cloud(
                         "/clouds/camera", c.xyz, colors, point_size=POINT_SIZE, precision="float32",
                         point_shape="square", point_shading="flat"),
                     points=c.xyz, colors=colors)

    def _draw_object_clouds(self, state):
        seen = set()
        for o in state.object_clouds or ():
            if o.id in seen or len(seen) >= MAX_DRAWN:
                continue
            seen.add(o.id)
            color = PALETTE[zlib.crc32(o.id.encode()) % len(PALETTE)]
            h = self._object_clouds.get(o.id)
            if h is None:
                self._object_clouds[o.id] = self.server.scene.add_point_cloud(
                    f"/clouds/objects/{len(self._object_clouds)}_{_safe(o.id)}", o.xyz, tuple(int(x) for x in color),
                    point_size=OBJECT_POINT_SIZE, precision="float32", point_shading="flat")
            else:
                h.points = o.xyz
        for name in list(self._object_clouds):
            if name not in seen:
                self._object_clouds.pop(name).remove()

    # paths
    def _draw_line(self, name, points, color):
        if points is None or len(points) < 2:
            return self._hide(name)
        segments = np.stack([points[:-1], points[1:]], axis=1).astype(np.float32)
        self._single(name, lambda: self.server.scene.add_line_segments(
            name, segments, color, thickness=PATH_THICKNESS), points=segments)

    def _draw_plan(self, state):
        """The latest plan of each arm, at its base (an arm the view has not heard: at the root)."""
        drawn = set()
        for prefix, plan in state.plans.items():
            name = "/paths/plan" + _RobotNodes(prefix).suffix
            robot = state.robot_view(prefix)
            tcp = plan.tcp
            if robot is not None and not np.array_equal(robot.base, np.eye(4)):
                tcp = transform_points(robot.base, tcp.astype(np.float32))
            self._draw_line(name, tcp, PLAN_COLOR)
            drawn.add(name)
        for name in self._plan_lines - drawn:
            self._hide(name)
        self._plan_lines |= drawn
        if "/paths/plan" not in drawn:
            self._hide("/paths/plan")

    def _draw_executed(self, r, nodes, state):
        self._draw_line(nodes.executed, nodes.moved(r.executed_tcp), EXECUTED_COLOR)

    # the collision filter
    def _draw_control_points(self, r, nodes, state):
        points = r.control_points or []
        name, lines = nodes.points, nodes.lines
        if not points:
            self._hide(name)
            return self._hide(lines)
        positions = nodes.moved(np.array([p.point for p in points], dtype=np.float32))
        colors = np.array([distance_color(p.distance, state.d0) for p in points], dtype=np.uint8)
        scales = np.array([CONTROL_POINT_RADIUS[bool(p.active)] for p in points], dtype=np.float32)
        wxyzs = np.tile(np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32), (len(points), 1))
        h = self._nodes.get(name)
        if h is not None and len(h.batched_positions) != len(points):
            h.remove()                          # a new count: batched arrays are re-sized by a re-add
            self._nodes.pop(name)
        if name not in self._nodes:
            import trimesh
            ball = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
            self._nodes[name] = self.server.scene.add_batched_meshes_simple(
                name, ball.vertices, ball.faces, batched_wxyzs=wxyzs, batched_positions=positions,
                batched_scales=scales, batched_colors=colors)
        else:
            h = self._nodes[name]
            h.batched_positions, h.batched_scales, h.batched_colors = positions, scales, colors
            h.visible = True
        segments = np.array([[p.point, p.obstacle_point] for p in points], dtype=np.float32)
        segments = nodes.moved(segments.reshape(-1, 3)).reshape(-1, 2, 3)
        line_colors = np.array([[ACTIVE_LINE_COLOR if p.active else INACTIVE_LINE_COLOR] * 2 for p in points],
                               dtype=np.uint8)
        self._single(lines, lambda: self.server.scene.add_line_segments(
            lines, segments, line_colors, thickness=0.002), points=segments, colors=line_colors)

    # the wrench
    def _draw_wrench(self, r, nodes, state):
        w = r.wrench
        name = nodes.arrows
        if w is None:
            return self._hide(name)
        o = w.origin
        arrows = np.array([[o, o + FORCE_SCALE * w.force], [o, o + TORQUE_SCALE * w.torque]], dtype=np.float32)
        arrows = nodes.moved(arrows.reshape(-1, 3)).reshape(-1, 2, 3)
        self._single(name, lambda: self.server.scene.add_arrows(
            name, arrows, np.array([FORCE_COLOR, TORQUE_COLOR], dtype=np.uint8),
            shaft_radius=0.004, head_radius=0.01, head_length=0.02), points=arrows)

    # grasps
    def _draw_grasps(self, state):
        grasps = list(state.grasps or ())[:MAX_GRASPS]
        axes, spans = "/grasps/axes", "/grasps/spans"
        h = self._nodes.get(axes)
        if h is not None and len(h.batched_positions) != len(grasps):
            h.remove()
            self._nodes.pop(axes)
        if not grasps:
            return self._hide(spans)
        wxyzs = np.array([_wxyz(g.pose[:3, :3]) for g in grasps], dtype=np.float32)
        positions = np.array([g.pose[:3, 3] for g in grasps], dtype=np.float32)
        self._single(axes, lambda: self.server.scene.add_batched_axes(
            axes, wxyzs, positions, axes_length=GRASP_AXES, axes_radius=0.002),
            batched_wxyzs=wxyzs, batched_positions=positions)
        # the finger span of each grasp (along its y), green for a high score, red for a low one
        segments = np.array([[g.pose[:3, 3] + s * 0.5 * g.width * g.pose[:3, 1] for s in (-1, 1)] for g in grasps],
                            dtype=np.float32)
        colors = np.array([[distance_color(g.score, 1.0)] * 2 for g in grasps], dtype=np.uint8)
        self._single(spans, lambda: self.server.scene.add_line_segments(
            spans, segments, colors, thickness=0.003), points=segments, colors=colors)

    # the skeleton
    def _draw_skeleton(self, state):
        bones, joints = [], []
        for sk in state.skeletons.values():
            bones += [[sk.joints[a], sk.joints[b]] for a, b in sk.bones]
            joints += list(sk.joints.values())
        if not joints:
            self._hide("/skeleton/bones")
            return self._hide("/skeleton/joints")
        xyz = np.array(joints, dtype=np.float32)
        self._single("/skeleton/joints", lambda: self.server.scene.add_point_cloud(
            "/skeleton/joints", xyz, SKELETON_COLOR, point_size=0.03, point_shape="circle",
            precision="float32"), points=xyz)
        if bones:
            segments = np.array(bones, dtype=np.float32)
            self._single("/skeleton/bones", lambda: self.server.scene.add_line_segments(
                "/skeleton/bones", segments, SKELETON_COLOR, thickness=0.012), points=segments)
        else:
            self._hide("/skeleton/bones")

    # the camera
    def _draw_frustums(self, state):
        for camera, f in state.frustums.items():
            k = f.intrinsics
            key = (k.width, k.height, k.fx, k.fy)
            entry = self._frustums.get(camera)
            if entry is not None and entry[0] != key:
                entry[1].remove()
                entry = None
            if entry is None:
                fov = 2.0 * math.atan2(0.5 * k.height, k.fy)
                entry = (key, self.server.scene.add_camera_frustum(
                    f"/camera/{_safe(camera)}", fov=fov, aspect=k.width / k.height, scale=FRUSTUM_SCALE,
                    color=FRUSTUM_COLOR, thickness=0.004))
                self._frustums[camera] = entry
            entry[1].wxyz, entry[1].position = _wxyz(f.pose[:3, :3]), f.pose[:3, 3]
        for camera in list(self._frustums):
            if camera not in state.frustums:
                self._frustums.pop(camera)[1].remove()


def _base_version(state, prefix):
    robot = state.robot_view(prefix)
    return None if robot is None else robot.versions["base"]


class _RobotNodes:
    """The scene nodes of one robot (SceneView._add_robot) and what was drawn of it."""

    def __init__(self, prefix):
        self.prefix = prefix
        name = prefix[:-1].lower()
        self.suffix = f"_{name}" if name else ""
        self.executed = f"/paths/executed{self.suffix}"
        self.points = f"/control_points/points{self.suffix}"
        self.lines = f"/control_points/lines{self.suffix}"
        self.arrows = f"/wrench/arrows{self.suffix}"
        self.base = np.eye(4)               # the pose it is drawn at, in the scene's root
        self.shown = True
        self.joints_shown = None
        self.drawn = {}                     # item -> (state uid, version, base version) drawn
        self.frame = self.urdf = self.joint_frames = self.fingers_frame = None
        self.capsules, self.fingers = [], []

    def moved(self, xyz):
        """Points of the robot's base frame in the scene's root (unchanged at identity)."""
        if xyz is None or np.array_equal(self.base, np.eye(4)):
            return xyz
        return transform_points(self.base, np.asarray(xyz, dtype=np.float32))


def _height_colors(xyz) -> np.ndarray:
    """Colours by height for a cloud without its own: blue low, white high (over its own z range)."""
    z = xyz[:, 2]
    lo, hi = float(z.min()), float(z.max())
    s = ((z - lo) / (hi - lo) if hi > lo else np.zeros_like(z))[:, None]
    return (CLOUD_LOW + s * (CLOUD_HIGH - CLOUD_LOW)).astype(np.uint8)


def _escape(text: str) -> str:
    """Bus text shown as text: markdown and HTML characters escaped, one line."""
    return _MARKDOWN.sub(r"\\\1", str(text).replace("\n", " "))
