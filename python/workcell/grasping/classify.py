"""workcell.grasping.classify: category classification by the warped templates, thesis (6.17)-(6.19).

Each template's source cloud X_k is warped onto the object's cloud Y by CPD, X'_k = T_k(X_k), and
the object gets the category whose warped template is least dissimilar:

    d(A, B) = 1/|A| sum_a min_b ||a - b||                          (6.17)
    D(X', Y) = d(X', Y) + d(Y, X')                                  (6.18)
    k* = argmin_k D(X'_k, Y)                                        (6.19)

Nearest neighbours come from scipy's cKDTree. The registration keeps what the thesis fixes
(beta = 2, lambda = 50) and adds what objects lying on a table need (REGISTRATION): a
pre-alignment by a rotation about the vertical, a uniform scale and a translation, tried from
eight headings. A template with views (workcell.grasping.templates) is registered view by view
and D is its best view's.

    python -m workcell.grasping.classify [--count 20] [--seed 8] [--json]

classifies the procedural test set (workcell.grasping.objects, each object placed at a random
heading and seen like the stereo camera sees it) and prints the confusion matrix (rows the true
category, columns the predicted, like Fig. 6.7), the accuracy and the CPD times; with --json the
last line is one JSON object with `accuracy`, `confusion`, `cpd_ms_mean` and `points_mean`.
"""
import argparse
import json
import sys
import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from . import objects
from .cpd import CpdError, NonRigidCpd, checked_cloud
from .templates import TemplateLibrary, default_library

# CPD settings of the classification and the transfer (docs/grasping.md says why each).
REGISTRATION = dict(beta=2.0, lam=50.0, w=0.0, tolerance=1e-3, normalize=True, prealign="yaw", yaw_starts=8)


def mean_nearest_distance(a, b):
    """d(A, B) of (6.17): the mean over a of the distance to the nearest point of b."""
    return float(cKDTree(b).query(a)[0].mean())


def dissimilarity(warped, target):
    """D(X', Y) of (6.18), symmetric in its arguments."""
    return mean_nearest_distance(warped, target) + mean_nearest_distance(target, warped)


def register_template(template, cloud, **registration):
    """Warp a GraspTemplate onto a cloud view by view (a template seen at several headings); returns
    the best view's fitted NonRigidCpd, its D(X', Y) and the mean time of one registration, ms."""
    settings = {**REGISTRATION, **registration}
    best, spent = None, []
    for view in template.clouds:
        start = time.perf_counter()
        reg = NonRigidCpd(**settings).fit(view, cloud)
        spent.append((time.perf_counter() - start) * 1e3)
        d = dissimilarity(reg.transformed_source, cloud)
        if best is None or d < best[1]:
            best = (reg, d)
    return best[0], best[1], float(np.mean(spent))


@dataclass
class Classification:
    category: str                 # k* of (6.19)
    dissimilarities: dict         # category -> D(X'_k, Y), m (of its best-fitting view)
    registrations: dict           # category -> the fitted NonRigidCpd of that view
    cpd_ms: dict                  # category -> wall time of one registration (mean over views), ms


def classify(cloud, library, **registration):
    """The category of an object cloud (n, 3) against a TemplateLibrary. registration: CPD
    settings over REGISTRATION. Raises CpdError for an unusable cloud."""
    if not isinstance(library, TemplateLibrary) or len(library) == 0:
        raise ValueError("library: expected a TemplateLibrary with at least one template")
    cloud = checked_cloud(cloud, "cloud")
    dissimilarities, registrations, times = {}, {}, {}
    for category, template in library.templates.items():
        registrations[category], dissimilarities[category], times[category] = register_template(
            template, cloud, **registration)
    best = min(dissimilarities, key=dissimilarities.get)
    return Classification(best, dissimilarities, registrations, times)


def evaluate(library, placed, progress=None, **registration):
    """Classify every objects.PlacedObject; returns the confusion matrix over the library's
    categories (rows true, columns predicted), the misclassified names and the CPD times."""
    categories = library.categories
    confusion = np.zeros((len(categories), len(categories)), dtype=int)
    wrong, times, points = [], [], []
    for item in placed:
        result = classify(item.cloud, library, **registration)
        confusion[categories.index(item.category), categories.index(result.category)] += 1
        if result.category != item.category:
            wrong.append((item.name, result.category))
        times.extend(result.cpd_ms.values())
        points.append(len(item.cloud))
        if progress:
            progress(item.name, result.category)
    return confusion, wrong, np.array(times), np.array(points)


def progress_printer(total):
    """A progress bar on stderr: call it with (name, what) after each of `total` items."""
    done = [0]

    def show(name, what):
        done[0] += 1
        bar = "#" * (30 * done[0] // total)
        print(f"\r[{bar:<30}] {done[0]}/{total} {name} -> {what}    ", end="", file=sys.stderr, flush=True)
        if done[0] == total:
            print(file=sys.stderr)
    return show


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="python -m workcell.grasping.classify",
        description="Classify the procedural test objects by the dissimilarity of the warped templates "
                    "(thesis (6.17)-(6.19)); prints the confusion matrix and the accuracy.")
    parser.add_argument("--count", type=int, default=20, help="test objects per category (default 20)")
    parser.add_argument("--seed", type=int, default=8, help="seed of the test set (default 8)")
    parser.add_argument("--templates", help="a template library file (default: the procedural source objects)")
    parser.add_argument("--mode", choices=("exact", "fast"), default="fast",
                        help="CPD mode: fast (low-rank kernel, pruned single-precision E-step; the default) or exact")
    parser.add_argument("--plots", metavar="DIR", help="write the confusion matrix (Fig. 6.7) to DIR/confusion.png")
    parser.add_argument("--json", action="store_true", help="end with one JSON line of the figures")
    args = parser.parse_args(argv)
    if args.count < 1:
        parser.error(f"--count: {args.count}, must be >= 1")
    try:
        library = TemplateLibrary.load(args.templates) if args.templates else default_library()
    except ValueError as e:
        print(f"classify: {e}", file=sys.stderr)
        return 1
    placed = [p for p in objects.placed_test_set(args.count, args.seed) if p.category in library.templates]
    if not placed:
        print("classify: the library has none of the test set's categories", file=sys.stderr)
        return 1
    try:
        confusion, wrong, times, points = evaluate(library, placed, progress_printer(len(placed)), mode=args.mode)
    except CpdError as e:
        print(f"classify: {e}", file=sys.stderr)
        return 1
    accuracy = np.trace(confusion) / confusion.sum()
    categories = library.categories
    width = max(len(c) for c in categories)
    print(f"{'':{width}}  " + " ".join(f"{c[:6]:>6}" for c in categories) + "   (rows: true, columns: predicted)")
    for c, row in zip(categories, confusion):
        print(f"{c:{width}}  " + " ".join(f"{v:6d}" for v in row))
    print(f"accuracy {accuracy * 100:.2f} % ({np.trace(confusion)}/{confusion.sum()}); CPD {times.mean():.1f} ms "
          f"on average per template at {points.mean():.0f} points per object")
    if wrong:
        print("misclassified: " + ", ".join(f"{n} as {c}" for n, c in wrong))
    if args.plots:
        from pathlib import Path
        from .plots import confusion_figure
        Path(args.plots).mkdir(parents=True, exist_ok=True)
        confusion_figure(confusion, categories, Path(args.plots) / "confusion.png")
        print(f"confusion matrix: {Path(args.plots) / 'confusion.png'}")
    if args.json:
        print(json.dumps({"accuracy": accuracy, "mode": args.mode, "correct": int(np.trace(confusion)), "total": int(confusion.sum()),
                          "categories": categories, "confusion": confusion.tolist(),
                          "misclassified": [{"object": n, "predicted": c} for n, c in wrong],
                          "cpd_ms_mean": float(times.mean()), "points_mean": float(points.mean())}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
