"""The demo's planning part (thesis chapter 7, the closed loop of Fig. 7.10), from
launch/demo_planning.yaml: rt_controller, sim_bridge with the kinect_obstacles scene (lockstep),
perception, the planner process and the executor (`workcell.cli.execute`). Perception finds
the pink box and the black cylinder in the Kinect's images, the planner plans the five segments of
the Fig. 7.8 scenario around them, rt_controller executes each, and the executor measures the
motion against the scene's true geometry.
"""
from workcell.demo.part import launch


def run(ctx):
    return launch(ctx, "demo_planning.yaml", ctx.run_dir / "planning_results.json", "planning", 120)
