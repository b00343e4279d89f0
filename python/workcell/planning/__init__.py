"""Motion planning of thesis chapter 7: the fast robot motion planner (FRMP).

Two layers, each solved by the convex feasible set algorithm (CFS):

- `cfs`: trajectory planning (7.1)-(7.6), a collision-free joint trajectory on a fixed time step;
- `temporal`: temporal optimisation (7.7)-(7.9), the step durations along that trajectory.

`problem` holds the scenario files and the problem objects both layers share with the baselines
in `sqp` (scipy's and NLopt's SLSQP with exact gradients) and `ompl_baseline` (RRTConnect through
workcell._ompl, also CFS's fallback reference); `check` verifies any result against the exact
geometry, independently of the planner's knots and linearisation; `planner` plans a scenario's
segments with a chosen solver and checks them (the offline command `tools/workcell plan`,
workcell.cli.plan, is built on it); `moving` holds another arm's capsules over time as obstacles
(the pair set, CFS and the check take them at each knot's and sample's time) and `dual` the
coupled plan of two arms sharing the table (`plan_pair`, prioritised). docs/planning.md describes the method and the formats. The
planning code is transport-free; only `node` (the planner process) and `execute` (the executor of
the closed loop) touch LCM.
"""
