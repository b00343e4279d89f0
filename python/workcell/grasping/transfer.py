"""workcell.grasping.transfer: grasp pose transfer through the CPD map, thesis (6.14)-(6.16).

One place for carrying a demonstrated grasp (t, R) onto a new object: t' = T(t) (6.14) and R' the
nearest proper rotation to grad T(t) R by the SVD (6.15)-(6.16), the last singular direction
flipped when a warp mirrors, `TransferredGrasp.degenerate` when it collapses a direction.
`evaluate_object` and `summarise` compare transferred grasps with an object's own
(`tools/workcell grasp transfer`). Details and measured errors: docs/grasping.md, sections 4 and 8.
"""
from dataclasses import dataclass

import numpy as np

from .cpd import CpdError
from .objects import Grasp


class TransferError(ValueError):
    """A grasp or a Jacobian that cannot be transferred (the text says which and why)."""


def nearest_rotation(M):
    """The proper rotation nearest to the 3 x 3 matrix M (Frobenius norm): U diag(1, 1, d) V^T with
    M = U S V^T and d = det(U V^T). Always det +1, also for reflections and singular M (the zero
    matrix gives the identity). Raises TransferError for a non-finite or wrongly shaped M."""
    M = np.asarray(M, dtype=float)
    if M.shape != (3, 3):
        raise TransferError(f"expected a 3 x 3 matrix, got shape {M.shape}")
    if not np.isfinite(M).all():
        raise TransferError("the matrix is not finite")
    U, _, Vt = np.linalg.svd(M)
    d = 1.0 if np.linalg.det(U @ Vt) > 0 else -1.0
    R = (U * np.array([1.0, 1.0, d])) @ Vt
    # The SVD's own rounding: re-orthonormalise once, which also fixes det to +1 to 1e-16.
    U2, _, Vt2 = np.linalg.svd(R)
    return U2 @ Vt2


@dataclass
class TransferredGrasp:
    grasp: Grasp                # the grasp on the target
    source: Grasp               # the demonstrated grasp it came from
    stretch: np.ndarray         # singular values of grad T at t (scale of the warp there)
    reflected: bool             # det(grad T R) < 0: the warp mirrors there
    degenerate: bool            # grad T R is (nearly) rank deficient: the rotation is a choice


def transfer_grasp(registration, grasp):
    """One grasp through a fitted registration (anything with transform(points) and
    jacobian(points), e.g. cpd.NonRigidCpd), (6.14)-(6.16)."""
    t = np.asarray(grasp.position, dtype=float)
    R = np.asarray(grasp.rotation, dtype=float)
    if t.shape != (3,) or not np.isfinite(t).all():
        raise TransferError(f"grasp '{grasp.name}': the position must be 3 finite numbers")
    if R.shape != (3, 3) or not np.isfinite(R).all():
        raise TransferError(f"grasp '{grasp.name}': the rotation must be a finite 3 x 3 matrix")
    try:
        t_new = registration.transform(t[None, :])[0]
        J = registration.jacobian(t[None, :])[0]
    except CpdError as e:
        raise TransferError(f"grasp '{grasp.name}': {e}") from None
    M = J @ R
    s = np.linalg.svd(M, compute_uv=False)
    return TransferredGrasp(
        grasp=Grasp(grasp.name, t_new, nearest_rotation(M)),
        source=grasp,
        stretch=np.linalg.svd(J, compute_uv=False),
        reflected=bool(np.linalg.det(M) < 0),
        degenerate=bool(s[-1] <= 1e-9 * max(s[0], 1e-300)),
    )


def transfer_grasps(registration, grasps):
    """Every grasp of a template through the registration, in order."""
    if len(grasps) == 0:
        raise TransferError("no grasps to transfer: the template has no demonstrated grasps")
    return [transfer_grasp(registration, g) for g in grasps]


# --------------------------------------------------------------------------------------------
# The transfer over the test set


def grasp_errors(moved, truth):
    """(centre error m, grasp-axis angle rad, approach angle rad) of a transferred grasp against the
    object's own one."""
    position = float(np.linalg.norm(moved.position - truth.position))
    axis = float(np.arccos(min(1.0, abs(moved.rotation[:, 1] @ truth.rotation[:, 1]))))
    approach = float(np.arccos(np.clip(moved.rotation[:, 2] @ truth.rotation[:, 2], -1.0, 1.0)))
    return position, axis, approach


def evaluate_object(placed, template, robot=None, **registration):
    """Transfer a template's grasps onto one objects.PlacedObject and score them (module docstring)."""
    from .classify import register_template
    from .orientation import choose_grasp
    from .quality import grasp_quality

    reg, _, cpd_ms = register_template(template, placed.cloud, **registration)
    truth = {g.name: g for g in placed.grasps()}
    rows = []
    for moved in transfer_grasps(reg, template.grasps):
        g = moved.grasp
        position, axis, approach = grasp_errors(g, truth[g.name]) if g.name in truth else (np.nan,) * 3
        rows.append({"name": g.name, "position_error": position, "axis_error": axis, "approach_error": approach,
                     "quality": grasp_quality(g, placed.cloud).index, "grasp": g})
    good = [r for r in rows if r["quality"] >= 0]
    best = max(good, key=lambda r: r["quality"]) if good else None
    feasible = chosen = None
    if robot is not None:
        choice, index = choose_grasp([r["grasp"] for r in rows], [r["quality"] for r in rows], placed.cloud,
                                     robot=robot, table_height=0.0)
        feasible, chosen = choice is not None, (rows[index]["name"] if choice is not None else None)
    return {"object": placed.name, "category": placed.category, "points": len(placed.cloud), "cpd_ms": cpd_ms,
            "grasps": rows, "best": best, "feasible": feasible, "chosen": chosen}


def summarise(results):
    """Per category: the figures of the module docstring over its objects."""
    out = {}
    for category in dict.fromkeys(r["category"] for r in results):
        mine = [r for r in results if r["category"] == category]
        rows = [g for r in mine for g in r["grasps"]]
        best = [r["best"] for r in mine if r["best"] is not None]
        feasible = [r["feasible"] for r in mine if r["feasible"] is not None]
        position = np.array([g["position_error"] for g in rows])
        out[category] = {
            "objects": len(mine),
            "grasps": len(rows),
            "position_error_mm_median": float(np.nanmedian(position) * 1e3),
            "position_error_mm_p90": float(np.nanpercentile(position, 90) * 1e3),
            "axis_error_deg_median": float(np.degrees(np.nanmedian([g["axis_error"] for g in rows]))),
            "approach_error_deg_median": float(np.degrees(np.nanmedian([g["approach_error"] for g in rows]))),
            "good_fraction": float(np.mean([g["quality"] >= 0 for g in rows])),
            "best_within_5mm": sum(b["position_error"] <= 0.005 for b in best),
            "without_good_grasp": len(mine) - len(best),
            "feasible": int(sum(feasible)) if feasible else None,
            "cpd_ms_mean": float(np.mean([r["cpd_ms"] for r in mine])),
            "points_mean": float(np.mean([r["points"] for r in mine])),
        }
    return out
