"""One place for the convex QP solves of trajectory optimisation (Contract 1 of issue 21).

    min 1/2 x'Px + q'x   subject to   l <= Ax <= u

in OSQP's conventions, so that either solver is a drop-in for the other:

    solver = make_qp_solver("banded", eps=1e-6)     # or "osqp"
    solver.setup(P, q, A, l, u)    # P scipy CSC, upper triangle only, positive definite; A scipy CSC
    solver.update(q=..., l=..., u=..., Px=..., Ax=...)   # Px/Ax in the CSC data order of setup's P/A
    result = solver.solve()        # QpResult

- "banded" (the default): workcell._kernels.BandedQp, the Goldfarb–Idnani dual active-set method
  with a banded Cholesky of P (kernels/include/workcell/kernels/banded_qp.hpp). It ends on an
  active set, so x satisfies the KKT conditions to rounding whatever eps is (eps is accepted for the
  interface); it is warm-started from the previous solve's active rows.
- "osqp": the reference, set up as CFS set it up before this module (warm starting on, polishing
  off, eps_abs = eps_rel = eps, at most 20000 iterations).

The duals y have OSQP's sign: Px + q + A'y = 0, y_i < 0 where the lower bound is active, > 0 where
the upper bound is, 0 for an inactive row.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SOLVER_NAMES = ("banded", "osqp")


@dataclass
class QpResult:
    """One solve: x (n,), duals y (m,) with OSQP's sign, whether it solved, the solver's status
    ("solved", "primal infeasible", "max iterations", "not positive definite", or OSQP's own
    status words) and its iterations (add/drop steps for "banded", ADMM steps for "osqp")."""
    x: np.ndarray
    y: np.ndarray
    solved: bool
    status: str
    iterations: int


def make_qp_solver(name="banded", eps=1e-6):
    """A new solver by name ("banded" or "osqp"); ValueError for another name or an eps <= 0."""
    if not (isinstance(eps, (int, float)) and eps > 0):
        raise ValueError(f"eps: must be a number > 0, got {eps!r}")
    if name == "banded":
        return BandedQpSolver(eps)
    if name == "osqp":
        return OsqpSolver(eps)
    raise ValueError(f"QP solver: '{name}', expected one of {', '.join(SOLVER_NAMES)}")


class BandedQpSolver:
    """Contract 1 over workcell._kernels.BandedQp (setup may allocate; update and solve do not).
    warm_start=False: every solve starts without preferring the previous active rows (for the
    bench's measure of what the warm start is worth)."""

    name = "banded"

    def __init__(self, eps=1e-6, warm_start=True):
        from workcell import _kernels
        self.eps = eps
        self.warm_start = warm_start
        self._qp = _kernels.BandedQp()

    def setup(self, P, q, A, l, u):
        self._qp.setup(P, q, A, l, u, warm_start=self.warm_start)

    def update(self, q=None, l=None, u=None, Px=None, Ax=None):
        self._qp.update(q=q, l=l, u=u, Px=Px, Ax=Ax)

    def solve(self):
        status = self._qp.solve()
        return QpResult(self._qp.x, self._qp.y, status == "solved", status, self._qp.iterations)

    @property
    def half_bandwidth(self):
        return self._qp.half_bandwidth


class OsqpSolver:
    """Contract 1 over OSQP, as the reference."""

    name = "osqp"

    def __init__(self, eps=1e-6):
        import osqp
        self._osqp_module = osqp
        self._solved = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        self.eps = eps
        self._osqp = None

    def setup(self, P, q, A, l, u):
        self._osqp = self._osqp_module.OSQP()
        self._osqp.setup(P=P, q=q, A=A, l=l, u=u, verbose=False, warm_starting=True, polishing=False,
                         eps_abs=self.eps, eps_rel=self.eps, max_iter=20000)

    def update(self, q=None, l=None, u=None, Px=None, Ax=None):
        if self._osqp is None:
            raise ValueError("update: setup() first")
        given = {k: v for k, v in (("q", q), ("l", l), ("u", u), ("Px", Px), ("Ax", Ax)) if v is not None}
        if given:
            self._osqp.update(**given)

    def solve(self):
        if self._osqp is None:
            raise ValueError("solve: setup() first")
        result = self._osqp.solve(raise_error=False)
        return QpResult(result.x, result.y, result.info.status_val in self._solved, result.info.status,
                        int(result.info.iter))
