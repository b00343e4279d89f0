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

`evaluate` classifies the procedural test set (workcell.grasping.objects, each object placed at a
random heading and seen like the stereo camera sees it) into a confusion matrix (rows the true
category, columns the predicted, like Fig. 6.7); `tools/workcell grasp classify` prints it.
"""
import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .cpd import NonRigidCpd, checked_cloud
from .templates import TemplateLibrary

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
