# The scripted operator of the kinesthetic-teaching demo and test (workcell.programming.teach,
# docs/programming.md "The operator script"): from the home pose (TCP at 0.47, 0, 0.559 m, tool
# down) the operator leads the handle around a square in the horizontal plane with a rounded
# corner, lowers it, turns the wrist on the spot, and closes and opens the gripper on the way.
# Forces in N at the handle, base axes: 5 N is 3 N beyond the 2 N deadband, 0.21 m/s at the
# compliance's 0.07 m/(N s) (rt_controller/config/controller.yaml, lead_through).
name: teach_square
scene: empty_cell
script:
  - {rest: 0.5}                                # hands on the handle, the arm at rest
  - {force: [0, 5, 0], duration: 0.6}          # left along +y, about 0.11 m
  - {rest: 0.5}                                # a pause: a corner the operator means
  - {force: [5, 0, 0], duration: 0.5}          # forward along +x
  - {mark: front_left}                         # an explicit waypoint while moving on
  - {force: [5, 0, 0], duration: 0.2}
  - {rest: 0.5}
  # a rounded corner: the push turns from -y to -x in steps, the arm follows smoothly
  - {force: [0, -5, 0], duration: 0.3}
  - {force: [-1.9, -4.6, 0], duration: 0.15}
  - {force: [-3.5, -3.5, 0], duration: 0.15}
  - {force: [-4.6, -1.9, 0], duration: 0.15}
  - {force: [-5, 0, 0], duration: 0.35}
  - {rest: 0.5}
  - {gripper: close}
  - {force: [0, 0, -5], duration: 0.4}         # down
  - {rest: 0.4}
  - {torque: [0, 0, 2.2], duration: 1.2}       # turn the tool about z on the spot (0.12 rad/s)
  - {rest: 0.4}
  - {gripper: open}
  - {force: [0, 5, 3.5], duration: 0.5}        # back up and left, diagonally
  - {rest: 0.6}
