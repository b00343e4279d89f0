"""workcell.programming: the three ways a person programs the cell (thesis chapter 3) and the
program files they write.

- imitation: the robot follows the person's arm seen by the Kinect (section 3.2: the kinematic
  scheme of Fig. 3.3 and the dynamic scheme of Fig. 3.5, with the skeleton's latency predicted
  away);
- teaching: kinesthetic teaching, recorded while the operator leads the arm and reduced to key
  points (section 3.3, Figs. 3.11-3.12);
- teleop: a target stream from an input device (section 3.4, Figs. 3.13-3.15);
- program: the one YAML format for what was taught, read strictly, run through the controller.

docs/programming.md says how a person uses each.
"""
