"""The Python side of the cell during bench_rt: the load a learner and a planner put on the machine.

A workcell node on the benchmark's bus that decodes what the Python processes will read —
CONTROLLER_STATUS, FT_WRENCH at 1 kHz, OBSTACLES — evaluates a 10-component GMR on each wrench
as the learner's monitor would, and ten times a second solves a planning-sized dense problem
(a 300 x 300 system and a 96 x 6 trajectory update), as the CFS planner will. bench_rt starts it
with --python and stops it with SIGTERM; it prints what it handled.
"""
import argparse
import sys

import numpy as np

from workcell import lcmtypes
from workcell.node import Node, add_node_arguments


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_node_arguments(parser, default_name="bench_python_load")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(1)
    means, inverse = rng.normal(size=(10, 12)), np.array([np.eye(12)] * 10)
    A = rng.normal(size=(300, 300)) + 300 * np.eye(300)
    work = {"wrenches": 0, "statuses": 0, "plans": 0}

    def on_wrench(msg):
        x = np.concatenate([msg.force, msg.torque, np.zeros(6)])
        d = x - means
        np.exp(-0.5 * np.einsum("ki,kij,kj->k", d, inverse, d))
        work["wrenches"] += 1

    def plan():
        np.linalg.solve(A, rng.normal(size=300))
        trajectory = rng.normal(size=(96, 6))
        np.cumsum(trajectory, axis=0)
        work["plans"] += 1

    with Node(args.name, args.lcm_url, follow_sim_clock=False) as node:
        node.subscribe("FT_WRENCH", lcmtypes.wrench_t, on_wrench)
        node.subscribe("CONTROLLER_STATUS", lcmtypes.controller_status_t,
                       lambda _: work.__setitem__("statuses", work["statuses"] + 1))
        node.subscribe("OBSTACLES", lcmtypes.obstacle_list_t, lambda _: None)
        node.every(0.1, plan)
        node.spin()
    print(f"python load: {work['wrenches']} wrenches with GMR, {work['statuses']} statuses, {work['plans']} plans, "
          f"{node.packets_refused} packets refused", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
