"""workcell.grasping.cpd: coherent point drift registration, thesis (6.3)-(6.13).

One place for the map T between two clouds that grasp transfer goes through: NonRigidCpd (the
E-step in C++, workcell._kernels; in the fast mode the whole EM loop), RigidCpd and AffineCpd as
its pre-alignment, the low-rank kernel, the sampled path of large clouds. The API says `source` and
`target` (pycpd has them the other way round); normalisation, pre-alignment, the fast mode, large
clouds and convergence: docs/grasping.md, section 3.

    reg = NonRigidCpd(beta=2.0, lam=50.0, w=0.0).fit(source, target)
    reg.transformed_source        # T(source), (6.13)
    reg.transform(points)         # T(z) for any points z: z + G(z, source) W
    reg.jacobian(points)          # dT/dz, (k, 3, 3): what pose transfer (6.14)-(6.16) needs
"""
from dataclasses import dataclass

import numpy as np
from scipy import linalg

from .. import _kernels


class CpdError(ValueError):
    """Bad input to a registration (the text names the argument and what is wrong)."""


MIN_POINTS = 3  # a rotation in 3-D needs three points that are not on one line
START_POINTS = 150  # points of each cloud in the pre-alignment's starts


def checked_cloud(points, name, min_points=MIN_POINTS):
    """points as a float (n, 3) array, or CpdError naming `name` and what is wrong with it."""
    try:
        a = np.asarray(points, dtype=float)
    except (TypeError, ValueError) as e:
        raise CpdError(f"{name}: not an array of numbers ({e})") from None
    if a.ndim != 2 or a.shape[1] != 3:
        raise CpdError(f"{name}: expected points of shape (n, 3), got shape {a.shape}")
    if len(a) < min_points:
        raise CpdError(f"{name}: {len(a)} point(s); a registration needs at least {min_points}")
    bad = ~np.isfinite(a).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise CpdError(f"{name}: point {i} is not finite ({a[i, 0]}, {a[i, 1]}, {a[i, 2]}); "
                       f"{int(bad.sum())} such point(s)")
    spread = np.linalg.svd(a - a.mean(axis=0), compute_uv=False)
    if spread[1] <= 1e-9 * max(spread[0], 1e-300):
        raise CpdError(f"{name}: the points lie on one line or in one place (no spread across it)")
    return np.ascontiguousarray(a)


def _checked_parameter(value, name, low=0.0, high=np.inf, low_open=True, high_open=False):
    ok = isinstance(value, (int, float, np.floating, np.integer)) and np.isfinite(value)
    ok = ok and (value > low if low_open else value >= low) and (value < high if high_open else value <= high)
    if not ok:
        span = f"{'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"
        raise CpdError(f"{name}: {value!r}, expected a number in {span}")
    return float(value)


def initial_sigma2(target, moving):
    """sum over all pairs of |x - y|^2 / (D M N), pycpd's start, in O((M + N) D)."""
    n, d = target.shape
    m = len(moving)
    dx, dy = target - target.mean(axis=0), moving - moving.mean(axis=0)
    between = target.mean(axis=0) - moving.mean(axis=0)
    total = m * np.sum(dx * dx) + n * np.sum(dy * dy) + m * n * between @ between
    return total / (d * m * n)


@dataclass
class Similarity:
    """z -> scale * z @ rotation.T + translation (rotation may be any matrix: affine)."""
    matrix: np.ndarray
    translation: np.ndarray

    @staticmethod
    def identity(d=3):
        return Similarity(np.eye(d), np.zeros(d))

    def apply(self, points):
        return points @ self.matrix.T + self.translation

    def then(self, other):
        """other after self."""
        return Similarity(other.matrix @ self.matrix, other.matrix @ self.translation + other.translation)

    def inverse(self):
        inv = np.linalg.inv(self.matrix)
        return Similarity(inv, -inv @ self.translation)


def normalization(points, unit=None):
    """The similarity that centres the points and divides them by `unit` (a length), by default
    their RMS radius (unit RMS radius after it)."""
    mean = points.mean(axis=0)
    scale = np.sqrt(np.mean(np.sum((points - mean) ** 2, axis=1))) if unit is None else unit
    return Similarity(np.eye(3) / scale, -mean / scale)


@dataclass
class EStep:
    """The posterior sums of one E-step (workcell._kernels.cpd_e_step)."""
    p1: np.ndarray
    pt1: np.ndarray
    px: np.ndarray
    np: float
    x_pt1_x: float
    sum_log_den: float
    pairs: int

    @staticmethod
    def of(target, moving, sigma2, w, cutoff, threads, precision="double"):
        return EStep(*_kernels.cpd_e_step(target, moving, sigma2, w, cutoff=cutoff, threads=threads,
                                          precision=precision))


def negative_log_likelihood(e_step, sigma2, n_target, dims=3):
    """The CPD objective up to a constant: -sum_n log(den_n) + N D / 2 log sigma^2."""
    return -e_step.sum_log_den + 0.5 * n_target * dims * np.log(sigma2)


class _Em:
    """Shared settings and bookkeeping of the three registrations."""

    def __init__(self, w, max_iterations, tolerance, cutoff, threads, precision="double"):
        self.w = _checked_parameter(w, "w", 0.0, 1.0, low_open=False, high_open=True)
        if precision not in ("double", "single"):
            raise CpdError(f"precision: {precision!r}, expected 'double' or 'single'")
        self.precision = precision
        if not isinstance(max_iterations, (int, np.integer)) or max_iterations < 0:
            raise CpdError(f"max_iterations: {max_iterations!r}, expected an integer >= 0")
        self.max_iterations = int(max_iterations)
        self.tolerance = _checked_parameter(tolerance, "tolerance", 0.0, low_open=False)
        self.cutoff = None if cutoff is None else _checked_parameter(cutoff, "cutoff")
        self.threads = int(threads)
        self.iterations = 0
        self.sigma2 = None
        self.pairs_evaluated = 0

    def _e_step(self, target, moving):
        e = EStep.of(target, moving, self.sigma2, self.w, self.cutoff, self.threads, self.precision)
        self.pairs_evaluated += e.pairs
        return e


class RigidCpd(_Em):
    """Rigid CPD (the paper's Fig. 2): rotation, uniform scale (`scale=True`) and translation.

    fit(source, target) moves source onto target; transform(z) = s R z + t. rotation="yaw" keeps
    R a rotation about z (an object resting on a table, turned on it): the M-step then maximises
    tr(A^T Rz(theta)) in closed form, theta = atan2(A_10 - A_01, A_00 + A_11). No normalisation of
    its own: NonRigidCpd calls it on normalised clouds.
    """

    def __init__(self, w=0.0, max_iterations=100, tolerance=1e-5, scale=True, rotation="any", cutoff=None,
                 threads=1, precision="double"):
        super().__init__(w, max_iterations, tolerance, cutoff, threads, precision)
        self.scale = bool(scale)
        if rotation not in ("any", "yaw"):
            raise CpdError(f"rotation: {rotation!r}, expected 'any' or 'yaw'")
        self.rotation = rotation

    def fit(self, source, target, initial=None):
        """The EM loop is one C++ call (workcell._kernels.cpd_rigid_em): per iteration the E-step,
        mu_x = PX^T 1 / N_P, mu_y = Y^T P1 / N_P, A = X^T P^T Y_hat (X centred), R from A (above),
        s = tr(A^T R) / sum P1 |y_hat|^2, t = mu_x - s R mu_y and the paper's sigma^2 update; it
        stops when the negative log-likelihood changes by at most `tolerance` relative."""
        source, target = checked_cloud(source, "source"), checked_cloud(target, "target")
        start = Similarity.identity() if initial is None else initial
        y0 = np.ascontiguousarray(start.apply(source))
        R, s, t, moved, self.sigma2, self.objective, self.iterations, pairs = _kernels.cpd_rigid_em(
            target, y0, initial_sigma2(target, y0), self.w, yaw_only=self.rotation == "yaw", scale=self.scale,
            tolerance=self.tolerance, max_iterations=self.max_iterations, cutoff=self.cutoff, threads=self.threads,
            precision=self.precision)
        self.pairs_evaluated += pairs
        self.transformation = start.then(Similarity(s * R, t))
        self.transformed_source = moved
        return self

    def transform(self, points):
        return self.transformation.apply(np.asarray(points, dtype=float))


class AffineCpd(RigidCpd):
    """Affine CPD (the paper's Fig. 3): transform(z) = B z + t."""

    def fit(self, source, target, initial=None):
        source, target = checked_cloud(source, "source"), checked_cloud(target, "target")
        start = Similarity.identity() if initial is None else initial
        y0 = start.apply(source)
        B, t = np.eye(3), np.zeros(3)
        moved = y0
        self.sigma2 = initial_sigma2(target, moved)
        objective_change, previous = np.inf, np.inf
        self.iterations = 0
        while self.iterations < self.max_iterations and objective_change > self.tolerance:
            e = self._e_step(target, moved)
            if e.np <= 0.0:
                break
            mu_x = e.px.sum(axis=0) / e.np
            mu_y = e.p1 @ y0 / e.np
            y_hat = y0 - mu_y
            A = e.px.T @ y_hat - np.outer(mu_x, e.p1 @ y_hat)
            YPY = (y_hat * e.p1[:, None]).T @ y_hat
            B = np.linalg.solve(YPY.T, A.T).T  # A YPY^-1
            t = mu_x - B @ mu_y
            moved = y0 @ B.T + t
            x_px = e.x_pt1_x - e.np * mu_x @ mu_x
            self.sigma2 = max((x_px - np.trace(A @ B.T)) / (e.np * 3), 1e-12)
            objective = negative_log_likelihood(e, self.sigma2, len(target))
            objective_change = abs(objective - previous) / max(abs(objective), 1.0)
            previous = objective
            self.iterations += 1
        self.transformation = start.then(Similarity(B, t))
        self.objective = negative_log_likelihood(self._e_step(target, moved), self.sigma2, len(target))
        self.transformed_source = moved
        return self


def rotation_about_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class _FarthestPoints:
    """Points spread over a cloud, each the farthest from those chosen before, starting from the
    point nearest the centroid (deterministic); `first(count)` extends the choice as needed."""

    def __init__(self, points):
        self.points = points - points.mean(axis=0)
        self.squares = np.einsum("ij,ij->i", self.points, self.points)
        self.chosen = [int(np.argmin(self.squares))]
        self.nearest = self._distances2(self.chosen[0])

    def _distances2(self, i):
        p = self.points[i]
        return self.squares - 2.0 * (self.points @ p) + p @ p

    def first(self, count):
        count = min(count, len(self.points))
        while len(self.chosen) < count:
            i = int(np.argmax(self.nearest))
            self.chosen.append(i)
            np.minimum(self.nearest, self._distances2(i), out=self.nearest)
        return np.array(self.chosen[:count])


def farthest_points(points, count):
    """Indices of `count` points spread over the cloud: _FarthestPoints's choice, computed in C++
    (workcell._kernels.farthest_points; the tests hold the two to the same indices)."""
    return _kernels.farthest_points(points, count)


@dataclass
class LowRankKernel:
    """G ~ Q diag(values) Q^T with Q orthonormal (N x K), values in decreasing order."""
    vectors: np.ndarray
    values: np.ndarray

    @property
    def rank(self):
        return len(self.values)

    def times(self, W):
        return self.vectors @ (self.values[:, None] * (self.vectors.T @ W))


def low_rank_kernel(points, beta, rank=None, rtol=1e-8, landmarks=None, threads=1):
    """The leading eigenpairs of the Gaussian Gram matrix of `points`.

    A Nystroem approximation G ~ C Wl^-1 C^T on farthest-point landmarks L (C = G(points, L),
    Wl = G(L, L)) is factored as F F^T with F = C V s^-1/2 (Wl = V s V^T); the eigenpairs of
    F^T F = Z Lambda Z^T give G ~ Q Lambda Q^T with Q = F Z Lambda^-1/2 orthonormal. Eigenvalues
    below rtol times the largest are dropped, or all but the `rank` largest when `rank` is given.
    landmarks: how many; by default 64, doubled while fewer than 1.5 times as many as Wl has
    eigenvalues above rtol times its largest (G's spectrum is not resolved yet; with 64 landmarks
    G of the bench's and the templates' clouds is reproduced to the rtol truncation's 7e-7, as
    with 128)."""
    n = len(points)
    m = min(n, landmarks or max(64, 2 * (rank or 0)))
    while True:
        idx = _kernels.farthest_points(points, m)
        Wl = _kernels.gaussian_kernel(points[idx], points[idx], beta, threads=threads)
        s, V = np.linalg.eigh(Wl)
        needed = rank if rank is not None else int(np.sum(s >= rtol * s[-1]))
        if landmarks is not None or m == n or 3 * needed <= 2 * m:
            break
        m = min(n, 2 * m)
    keep = s > s[-1] * 1e-13  # Wl's numerically null directions carry no information
    F = _kernels.gaussian_kernel(points, points[idx], beta, threads=threads) @ (V[:, keep] / np.sqrt(s[keep]))
    values, Z = np.linalg.eigh(F.T @ F)
    values, Z = values[::-1], Z[:, ::-1]
    k = rank if rank is not None else int(np.sum(values >= rtol * values[0]))
    k = max(1, min(k, len(values)))
    return LowRankKernel(F @ (Z[:, :k] / np.sqrt(values[:k])), values[:k])


@dataclass
class _Trial:
    """One non-rigid registration from one pre-alignment."""
    pre: Similarity
    prealignment: object
    centres: np.ndarray
    kernel: object
    W: np.ndarray
    moved: np.ndarray
    sigma2: float
    sigma2_history: list
    iterations: int
    converged: bool
    objective: float
    pairs: int


class NonRigidCpd:
    """Non-rigid CPD (6.3)-(6.13) with a Gaussian kernel of width beta and regulariser lam.

    Parameters
    ----------
    beta, lam : the kernel width and the smoothness weight (thesis: 2 and 50; pycpd's beta, alpha)
    w : weight of the uniform outlier distribution (6.5), in [0, 1)
    max_iterations, tolerance : EM stops when |change of sigma^2| <= tolerance, or after
        max_iterations
    normalize : True: centre each cloud and scale it to unit RMS radius; a length (m): centre each
        cloud and measure in that unit (0.01: centimetres); False: use the clouds as they are
    prealign : None, "rigid", "yaw" or "affine": a CPD of that kind first ("yaw": rigid with the
        rotation about z only, for objects resting on a table)
    yaw_starts : the pre-alignment is tried from this many rotations about z, evenly spaced
    candidates : the best this many pre-alignment starts each get the non-rigid registration; the
        one of least negative log-likelihood is kept (a guard against CPD's local optima)
    low_rank : None (exact G), an int K (the K leading eigenpairs) or "auto" (eigenvalues down to
        low_rank_rtol of the largest)
    cutoff : E-step pruning (None: exact), see workcell._kernels.cpd_e_step
    threads : E-step threads (0: all cores)
    precision : "double", or "single" for the E-step's distances and exponentials (posterior
        errors of a few 1e-6, cutoff at most 87)
    sigma2 : the initial variance; None: pycpd's (mean squared distance over all pairs)
    downsample, downsample_above : None, or a sample size: when either cloud has more than
        downsample_above points (default: downsample), the EM first runs on seeded random samples of
        `downsample` points of each, and the field fitted on them, z + G(z, sampled source) W,
        carries every source point (the Gaussian-process interpolation of BCPD++); with a low-rank
        kernel the EM then goes on from there on the full clouds until it converges (one or two
        iterations; docs/grasping.md, section 3)
    coarse : None (0: the same), or a share in (0, 0.5] (with low_rank and precision="single"): the
        first EM iterations, while sigma^2 is over COARSE_RATIO times the clusters' mean squared
        radius, run their E-step on that share of the target points as clusters (their means
        weighted by their counts; workcell._kernels.cpd_low_rank_em's coarse phase), the rest on
        every point. Off in the fast mode: measured, it saved at most 10 % at 1000 points and moved
        D by up to 4e-3 (300 points, share 0.5) where the fast mode keeps 1e-7
    mode : "exact" (the defaults above) or "fast": low_rank="auto", cutoff=15 (terms below
        e^-15 ~ 3e-7 of the kernel's peak left out), precision="single", downsample=1500 above 5000
        points, unless given otherwise
    """

    FAST = dict(low_rank="auto", cutoff=15.0, precision="single", downsample=1500, downsample_above=5000)
    # The coarse phase's length: its error is second order in the clusters' radius over sigma
    # (share 0.25 at 1000 points: D within 5e-5 of the exact mode's at 40, 3e-4 at 20, 6e-4 at 10).
    COARSE_RATIO = 40.0

    def __init__(self, beta=2.0, lam=50.0, w=0.0, max_iterations=100, tolerance=1e-3, normalize=True,
                 prealign=None, yaw_starts=1, candidates=1, low_rank=None, low_rank_rtol=1e-8, cutoff=None,
                 threads=1, precision=None, sigma2=None, downsample=None, downsample_above=None, mode="exact",
                 coarse=None):
        if mode not in ("exact", "fast"):
            raise CpdError(f"mode: {mode!r}, expected 'exact' or 'fast'")
        fast = mode == "fast"
        low_rank = self.FAST["low_rank"] if fast and low_rank is None else low_rank
        cutoff = self.FAST["cutoff"] if fast and cutoff is None else cutoff
        precision = (self.FAST["precision"] if fast else "double") if precision is None else precision
        coarse = None if coarse == 0 else coarse
        if not (coarse is None or (isinstance(coarse, (int, float)) and 0.0 < coarse <= 0.5)):
            raise CpdError(f"coarse: {coarse!r}, expected None or a share in (0, 0.5]")
        self.coarse = None if coarse is None else float(coarse)
        if fast and downsample is None:
            downsample = self.FAST["downsample"]
            downsample_above = self.FAST["downsample_above"] if downsample_above is None else downsample_above
        for name, value in (("downsample", downsample), ("downsample_above", downsample_above)):
            if not (value is None or (isinstance(value, (int, np.integer)) and value >= MIN_POINTS)):
                raise CpdError(f"{name}: {value!r}, expected None or an integer >= {MIN_POINTS}")
        self.downsample = None if downsample is None else int(downsample)
        self.downsample_above = self.downsample if downsample_above is None else int(downsample_above)
        self.mode = mode
        self.beta = _checked_parameter(beta, "beta")
        self.lam = _checked_parameter(lam, "lam")
        self._em = _Em(w, max_iterations, tolerance, cutoff, threads, precision)
        if not (isinstance(normalize, bool) or (isinstance(normalize, (int, float)) and normalize > 0)):
            raise CpdError(f"normalize: {normalize!r}, expected True, False or a length unit > 0")
        self.normalize = normalize
        if prealign not in (None, "rigid", "yaw", "affine"):
            raise CpdError(f"prealign: {prealign!r}, expected None, 'rigid', 'yaw' or 'affine'")
        self.prealign = prealign
        for name, value in (("yaw_starts", yaw_starts), ("candidates", candidates)):
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise CpdError(f"{name}: {value!r}, expected an integer >= 1")
        self.yaw_starts, self.candidates = int(yaw_starts), int(candidates)
        if not (low_rank is None or low_rank == "auto" or (isinstance(low_rank, (int, np.integer)) and low_rank >= 1)):
            raise CpdError(f"low_rank: {low_rank!r}, expected None, 'auto' or an integer >= 1")
        self.low_rank = low_rank
        self.low_rank_rtol = _checked_parameter(low_rank_rtol, "low_rank_rtol", 0.0, 1.0, high_open=True)
        self.initial_sigma2 = None if sigma2 is None else _checked_parameter(sigma2, "sigma2")

    w = property(lambda self: self._em.w)
    max_iterations = property(lambda self: self._em.max_iterations)
    tolerance = property(lambda self: self._em.tolerance)

    def fit(self, source, target):
        """Register source onto target; returns self. Raises CpdError for unusable clouds."""
        source, target = checked_cloud(source, "source"), checked_cloud(target, "target")
        unit = None if self.normalize is True else self.normalize
        identity = Similarity.identity()
        self._to_source_units = normalization(source, unit) if self.normalize is not False else identity
        to_target_units = normalization(target, unit) if self.normalize is not False else identity
        self._from_target_units = to_target_units.inverse()
        x = np.ascontiguousarray(to_target_units.apply(target))  # the fixed data, in CPD's units
        y = self._to_source_units.apply(source)
        self.sampled_ = self.downsample is not None and max(len(x), len(y)) > self.downsample_above
        full_x, full_y = x, y
        if self.sampled_:
            x, y = x[sample(len(x), self.downsample)], y[sample(len(y), self.downsample)]
            x = np.ascontiguousarray(x)
        best = None
        for start in self._starts(y, x):
            trial = self._register(y, x, start)
            if best is None or trial.objective < best.objective:
                best = trial
        self._trial = best
        self.source_ = source
        if self.sampled_ and self.low_rank is not None:
            self._trial = self._refine(best, full_y, full_x)
        self.transformed_source = self._from_target_units.apply(self._trial.moved)
        return self

    # --- the steps of fit

    def _prealigner(self, **overrides):
        settings = {"w": self.w, "cutoff": self._em.cutoff, "threads": self._em.threads,
                    "precision": self._em.precision, **overrides}
        if self.prealign == "affine":
            return AffineCpd(**settings)
        return RigidCpd(rotation="yaw" if self.prealign == "yaw" else "any", **settings)

    def _starts(self, y, x):
        """The initial headings of the pre-alignment: with yaw_starts > 1 each heading is tried on
        at most START_POINTS farthest-point samples of both clouds, and the `candidates` best by
        the CPD objective are kept."""
        if self.prealign is None:
            return [Similarity.identity()]
        # Both clouds are centred; the starts also scale the source to the target's RMS radius (a
        # no-op with normalize=True, the right start in a fixed unit).
        size = np.sqrt(np.mean(np.sum(x * x, axis=1)) / np.mean(np.sum(y * y, axis=1)))
        if self.yaw_starts == 1:
            return [Similarity(size * np.eye(3), np.zeros(3))]
        ys, xs = y[farthest_points(y, START_POINTS)], x[farthest_points(x, START_POINTS)]
        tried = []
        for k in range(self.yaw_starts):
            heading = Similarity(size * rotation_about_z(2 * np.pi * k / self.yaw_starts), np.zeros(3))
            reg = self._prealigner(tolerance=1e-4).fit(ys, xs, initial=heading)
            tried.append((reg.objective, k, reg.transformation))
        tried.sort(key=lambda t: (t[0], t[1]))
        return [t[2] for t in tried[:self.candidates]]

    def _register(self, y, x, start):
        pre, prealignment = Similarity.identity(), None
        if self.prealign is not None:
            prealignment = self._prealigner().fit(y, x, initial=start)
            pre = prealignment.transformation
        y0 = np.ascontiguousarray(pre.apply(y))  # the kernel centres
        em = self._em
        if self.low_rank is None:
            G, kernel = _kernels.gaussian_kernel(y0, y0, self.beta, threads=em.threads), None
        else:
            rank = None if self.low_rank == "auto" else int(self.low_rank)
            G, kernel = None, low_rank_kernel(y0, self.beta, rank=rank, rtol=self.low_rank_rtol, threads=em.threads)
        sigma2 = initial_sigma2(x, y0) if self.initial_sigma2 is None else self.initial_sigma2
        if kernel is not None:  # the whole EM loop in C++, the steps of the loop below
            moved, W, history, iterations, converged, pairs = _kernels.cpd_low_rank_em(
                x, y0, kernel.vectors, kernel.values, self.lam, sigma2, self.w, tolerance=em.tolerance,
                max_iterations=em.max_iterations, cutoff=em.cutoff, threads=em.threads, precision=em.precision,
                coarse_clusters=0 if self.coarse is None else int(self.coarse * len(x)), coarse_ratio=self.COARSE_RATIO)
            em.sigma2, em.pairs_evaluated = history[-1], pairs
            objective = (negative_log_likelihood(em._e_step(x, moved), em.sigma2, len(x)) if self.candidates > 1
                         else np.nan)
            return _Trial(pre, prealignment, y0, kernel, W, moved, em.sigma2, list(history), iterations, converged,
                          objective, em.pairs_evaluated)
        step = None
        moved = y0
        em.sigma2, em.pairs_evaluated = sigma2, 0
        history, iterations, change = [sigma2], 0, np.inf
        while iterations < em.max_iterations and change > em.tolerance:
            e = em._e_step(x, moved)
            B = e.px - e.p1[:, None] * y0
            step = _m_step(G, kernel, e.p1, B, self.lam * sigma2)
            moved = y0 + step.displacement
            # sigma^2 update, the paper's eq. 23 (pycpd's update_variance)
            previous = sigma2
            sigma2 = (e.x_pt1_x - 2 * np.sum(moved * e.px) + e.p1 @ np.sum(moved * moved, axis=1)) / (e.np * 3)
            if sigma2 <= 0:
                sigma2 = em.tolerance / 10
            em.sigma2 = sigma2
            change = abs(sigma2 - previous)
            iterations += 1
            history.append(sigma2)
        objective = negative_log_likelihood(em._e_step(x, moved), sigma2, len(x)) if self.candidates > 1 else np.nan
        W = step.W if step is not None else np.zeros_like(y0)
        return _Trial(pre, prealignment, y0, kernel, W, moved, sigma2, history, iterations, change <= em.tolerance,
                      objective, em.pairs_evaluated)

    def _refine(self, trial, y, x):
        """The registration of samples carried on to the full clouds (y the source, x the target, in
        CPD's units): the sampled field at every source point starts the EM on all points with the
        samples' last sigma^2, which takes it to the resolution of the full clouds in an iteration or
        two (the samples' spacing is coarser, so their variance stops higher)."""
        em = self._em
        y0 = np.ascontiguousarray(trial.pre.apply(y))
        start = y0 + self._field(trial, y0)
        rank = None if self.low_rank == "auto" else int(self.low_rank)
        kernel = low_rank_kernel(y0, self.beta, rank=rank, rtol=self.low_rank_rtol, threads=em.threads)
        moved, W, history, iterations, converged, pairs = _kernels.cpd_low_rank_em(
            x, y0, kernel.vectors, kernel.values, self.lam, trial.sigma2, self.w, tolerance=em.tolerance,
            max_iterations=max(1, em.max_iterations - trial.iterations), cutoff=em.cutoff, threads=em.threads,
            precision=em.precision, start=start)
        return _Trial(trial.pre, trial.prealignment, y0, kernel, W, moved, history[-1],
                      trial.sigma2_history + list(history[1:]), trial.iterations + iterations, converged,
                      trial.objective, trial.pairs + pairs)

    def _field(self, trial, u):
        """G(u, centres) W in slices of rows, so that the kernel rows stay small for large sets."""
        rows = max(1, 4_000_000 // len(trial.centres))
        out = np.empty_like(u)
        for i in range(0, len(u), rows):
            out[i:i + rows] = _kernels.gaussian_kernel(u[i:i + rows], trial.centres, self.beta,
                                                       threads=self._em.threads) @ trial.W
        return out

    # --- the result

    def _fitted(self):
        if not hasattr(self, "_trial"):
            raise CpdError("this registration has not been fitted: call fit(source, target) first")
        return self._trial

    iterations = property(lambda self: self._fitted().iterations)
    sigma2 = property(lambda self: self._fitted().sigma2)
    sigma2_history_ = property(lambda self: self._fitted().sigma2_history)
    converged_ = property(lambda self: self._fitted().converged)
    pairs_evaluated = property(lambda self: self._fitted().pairs)
    prealignment_ = property(lambda self: self._fitted().prealignment)
    kernel_ = property(lambda self: self._fitted().kernel)
    W_ = property(lambda self: self._fitted().W)
    centres_ = property(lambda self: self._fitted().centres)

    def _in_kernel_frame(self, points):
        """Points in the kernel's frame: in CPD's units as the source, then pre-aligned."""
        return self._fitted().pre.apply(self._to_source_units.apply(points))

    def transform(self, points):
        """T(z) for points z (k, 3): the pre-alignment, then u + G(u, centres) W (6.11), (6.13)."""
        trial = self._fitted()
        z = _checked_points(points)
        u = self._in_kernel_frame(z)
        return self._from_target_units.apply(u + self._field(trial, u) if len(u) else u)

    def jacobian(self, points):
        """dT/dz at points z (k, 3) as (k, 3, 3), rows the output coordinates.

        d/du [u + sum_n w_n g(u - u_n)] = I - 1/beta^2 sum_n g(u - u_n) w_n (u - u_n)^T, chained
        with the linear parts of the unit changes and the pre-alignment."""
        trial = self._fitted()
        z = _checked_points(points)
        u = self._in_kernel_frame(z)
        g = _kernels.gaussian_kernel(u, trial.centres, self.beta) if len(u) else np.zeros((0, len(trial.centres)))
        a = g @ trial.W                                              # sum_n g_n w_n, (k, 3)
        b = np.einsum("kn,ni,nj->kij", g, trial.W, trial.centres)     # sum_n g_n w_n u_n^T
        field = np.eye(3) - (a[:, :, None] * u[:, None, :] - b) / self.beta ** 2
        inner = trial.pre.matrix @ self._to_source_units.matrix
        return self._from_target_units.matrix @ field @ inner


def sample(count, size, seed=0):
    """`size` of range(count) in increasing order, drawn without replacement by a generator seeded
    with `seed` (the same clouds give the same sample); all of them when size >= count."""
    if size >= count:
        return np.arange(count)
    return np.sort(np.random.default_rng(seed).choice(count, size, replace=False))


def _checked_points(points):
    try:
        z = np.asarray(points, dtype=float)
    except (TypeError, ValueError) as e:
        raise CpdError(f"points: not an array of numbers ({e})") from None
    if z.ndim != 2 or z.shape[1] != 3:
        raise CpdError(f"points: expected shape (k, 3), got {z.shape}")
    if not np.isfinite(z).all():
        raise CpdError("points: not finite")
    return z


class _MStep:
    """The M-step's displacement G W, and W itself on demand (only the last one is needed)."""

    def __init__(self, displacement, weights):
        self.displacement = displacement
        self._weights = weights

    @property
    def W(self):
        return self._weights()


def _m_step(G, kernel, p1, B, lam_sigma2):
    """W of (d(P1) G + lam sigma^2 I) W = P X - d(P1) Y (the paper's eq. 22), and G W.

    Exact G: with S = d(P1)^1/2, H = S G W solves the symmetric positive definite system
    (lam sigma^2 I + S G S) H = S G B and W = (B - S H) / (lam sigma^2): a Cholesky factor
    instead of an LU, and no division by small P1. Low rank G ~ Q L Q^T (the paper's section 7.2):
    the Woodbury identity gives W = (B - d(P1) Q h) / (lam sigma^2) with the K x K system
    (lam sigma^2 L^-1 + Q^T d(P1) Q) h = Q^T B, and then Q^T W = L^-1 h, so that the displacement
    Q L Q^T W is simply Q h: O(N K^2) a step."""
    if G is not None:
        s = np.sqrt(p1)
        A = s[:, None] * G * s[None, :]
        A[np.diag_indices_from(A)] += lam_sigma2
        H = linalg.cho_solve(linalg.cho_factor(A, lower=True, check_finite=False), s[:, None] * (G @ B),
                             check_finite=False)
        W = (B - s[:, None] * H) / lam_sigma2
        return _MStep(G @ W, lambda: W)
    Q, values = kernel.vectors, kernel.values
    small = (Q.T * p1) @ Q
    small[np.diag_indices_from(small)] += lam_sigma2 / values
    h = np.linalg.solve(small, Q.T @ B)
    Qh = Q @ h
    return _MStep(Qh, lambda: (B - p1[:, None] * Qh) / lam_sigma2)
