# fig7_8: the planning scenario of thesis section 7.4 (Figs. 7.7, 7.8; Tables 7.1-7.3).
#
# The thesis gives no coordinates, so the waypoints and obstacles are CHOSEN to reproduce the
# structure of Fig. 7.8: five path segments between waypoints, 95 steps in all (19 per segment),
# the robot stops at every waypoint, paths 1, 2 and 5 are collision-free and paths 3 and 4 are
# blocked by the two obstacles (on the straight joint-space reference the tool passes 6 cm deep
# into the pink box on path 3 and into the black cylinder on path 4). The obstacles are those of
# the emulator scene sim_bridge/scenes/kinect_obstacles.yaml (the same places and sizes), so the
# closed loop with Kinect obstacle detection plans in the same cell. Format: docs/planning.md.
# Units: SI (m, rad, s). Frame: base_link, the table top at z = 0.
name: fig7_8
description: Five segments, 95 steps, paths 3 and 4 blocked by the pink box and the black cylinder (thesis Fig. 7.8).

# Home: upper arm vertical, forearm horizontal, tool pointing down; TCP at (0.47, 0, 0.559).
start: [0.0, 0.0, 0.0, 0.0, -1.5707963, 0.0]

# TCP poses with the tool pointing down (pitch pi) and turned with the base (yaw = atan2(y, x)),
# solved by IK nearest the previous waypoint.
waypoints:
  - {position: [0.35, 0.40, 0.40], rpy: [0.0, 3.141592654, 0.851966]}    # 1: above the pink box's far side
  - {position: [0.50, 0.40, 0.15], rpy: [0.0, 3.141592654, 0.674741]}    # 2: down, left of the pink box
  - {position: [0.50, 0.00, 0.15], rpy: [0.0, 3.141592654, 0.0]}         # 3: between the obstacles (through the pink box)
  - {position: [0.50, -0.40, 0.15], rpy: [0.0, 3.141592654, -0.674741]}  # 4: right of the black cylinder (through it)
  - {position: [0.30, -0.30, 0.45], rpy: [0.0, 3.141592654, -0.785398]}  # 5: up and back

horizon: 95        # steps over all segments, split evenly: 19 per segment
dt: 0.158          # s per step before temporal optimisation: 95 x 0.158 = 15.01 s (Table 7.3: 15.00 s)
d_min: 0.03        # m, safety margin between the robot's capsules and every obstacle

obstacles:
  - name: table                     # the table top; the turret stands on it by construction
    type: plane
    position: [0.0, 0.0, 0.0]
    ignore_capsules: [turret]
  - name: pink_box                  # 100 x 100 x 300 mm on the table
    type: box
    position: [0.50, 0.25, 0.15]
    half_extents: [0.05, 0.05, 0.15]
  - name: black_cylinder            # diameter 100 x 300 mm; planned as its enclosing capsule
    type: cylinder
    position: [0.50, -0.25, 0.15]
    radius: 0.05
    half_length: 0.15

weights:
  w1: 1.0          # (7.1a) deviation from the reference, 1/rad^2
  w2: 0.001        # (7.1a) input (joint acceleration), s^4/rad^2
  w3: 1.0          # (7.8a) operational time, 1/s
  w4: 0.001        # (7.8a) acceleration, s^4/rad^2
  Q: [1, 1, 1, 1, 1, 1]
  R: [1, 1, 1, 1, 1, 1]

limits:
  velocity_scale: 0.5                     # of the robot's joint speed limits (model/)
  acceleration: [5.0, 5.0, 6.0, 8.0, 8.0, 10.0]   # rad/s^2, CHOSEN: the model has none

solver:
  max_iterations: 30
