"""workcell.view: the browser view of the cell, the one place where the cell is seen and driven
by a person — a live 3D scene of what the bus says (`tools/workcell view`), the same scene played
back from a log (`tools/workcell view LOG`), and the teleoperation gizmo and buttons, which send
through the same channels and checks as every other client.

- state.py: CellState, what the view knows of the cell, built from messages alone (live or logged);
  a RobotView per robot, a cell of several arms (LEFT_, RIGHT_ channels) kept apart
- scene.py: SceneView, a CellState drawn into a viser server (the robot, obstacles, clouds, paths,
  the collision filter's control points, the wrench, grasps, the skeleton, the side panel)
- live.py: LiveView, the view on the bus (a workcell Node, the render thread, the action queue)
- drive.py: DrivePanel, the gizmo, deadman, waypoint, replay, stop, reset and jog controls (and
  the Robot menu of a cell of several arms)
- playback.py: Playback, a log behind the time slider (seek, play, speed, jump to an event)
- browser.py: the one headless Chromium through Playwright (screenshots, the browser tests)
- operator.py: the scripted browser operator (the mouse and clicks of the demo and the browser tests)

viser serves its own bundled client, nothing is fetched at run time, and the server binds
127.0.0.1 unless the user asks otherwise: LCM has no authentication and the view can command the
robot. docs/view.md.
"""
