"""Skill models by Gaussian mixture regression (thesis 5.3 "Data Regression", eqs. (5.14)-(5.17)).

A Gaussian mixture over [perception x; policy y] is fitted here by EM (scikit-learn's
GaussianMixture, on standardised variables); the regression — predict, responsibilities, support,
input_box, correction — is rt_controller's own C++ GmrModel (kernels/, `workcell._kernels.GmrModel`),
so a model answers the same here and in the 1 kHz loop, and is accepted by the same rules.

    skill = GmrSkill(n_components="bic").fit(X, Y)    # or n_components=8
    y = skill.predict(x)                               # (dy,) for one x, (N, dy) for N rows

See docs/learning.md ("GMR").
"""
from __future__ import annotations

import warnings

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture

from workcell import _kernels

MAX_COMPONENTS = _kernels.GmrModel.max_components   # rt_controller's GmrModel::kMaxComponents
MAX_DIM = _kernels.GmrModel.max_dim                 # input_dim + output_dim


def validate_mixture(weights, means, covariances, input_dim: int):
    """The mixture as float arrays (K,), (K, D), (K, D, D), checked by rt_controller's own rules
    (GmrModel::configure): finite weights >= 0 summing to 1, finite means, symmetric
    positive-definite covariances whose input block is not numerically singular, at most
    MAX_COMPONENTS components over MAX_DIM variables. ValueError naming the component otherwise."""
    w, mu, S = _mixture_arrays(weights, means, covariances, input_dim)
    _kernels.GmrModel(w, mu, S, input_dim)
    return w, mu, S


def _mixture_arrays(weights, means, covariances, input_dim: int):
    w = np.asarray(weights, dtype=np.float64)
    mu = np.asarray(means, dtype=np.float64)
    S = np.asarray(covariances, dtype=np.float64)
    if w.ndim != 1 or len(w) < 1:
        raise ValueError(f"weights: expected K >= 1 numbers, got shape {w.shape}")
    K = len(w)
    if mu.ndim != 2 or mu.shape[0] != K:
        raise ValueError(f"means: expected {K} rows (one per component), got shape {mu.shape}")
    D = mu.shape[1]
    if S.shape != (K, D, D):
        raise ValueError(f"covariances: expected shape ({K}, {D}, {D}), got {S.shape}")
    if not 1 <= input_dim < D:
        raise ValueError(f"input_dim = {input_dim}: must be >= 1 and leave at least one output of the {D} variables")
    if K > MAX_COMPONENTS or D > MAX_DIM:
        raise ValueError(f"{K} components over {D} variables: rt_controller's GMR takes at most {MAX_COMPONENTS} "
                         f"components and {MAX_DIM} variables")
    return w, mu, S


def _as_rows(a, what: str, columns: int | None = None, vector_is_row: bool = False) -> np.ndarray:
    """a as a finite (N, columns) float array. A 1-D a is one row (a single query) when
    vector_is_row, else one column (N samples of one variable)."""
    try:
        x = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{what}: not an array of numbers ({e})") from None
    if x.ndim == 1:
        x = x[None, :] if vector_is_row else x[:, None]
    if x.ndim != 2:
        raise ValueError(f"{what}: expected a 2-D array (samples x variables), got shape {x.shape}")
    if columns is not None and x.shape[1] != columns:
        raise ValueError(f"{what}: expected {columns} variables per row, got {x.shape[1]}")
    bad = np.argwhere(~np.isfinite(x))
    if len(bad):
        raise ValueError(f"{what}: non-finite value at row {bad[0][0]}, column {bad[0][1]}")
    return x


def _standardisation(Z: np.ndarray, input_dim: int):
    """Per-variable mean and spread of Z; ValueError for a variable that never changes."""
    center = Z.mean(axis=0)
    spread = Z.std(axis=0)
    constant = np.flatnonzero(spread == 0.0)
    if len(constant):
        c = constant[0]
        side, index = ("input", c) if c < input_dim else ("output", c - input_dim)
        raise ValueError(f"{side} variable {index} is the same ({Z[0, c]:g}) in every sample: a Gaussian over it "
                         f"is singular and it carries no information; leave it out")
    return center, spread


class GmrSkill:
    """A skill model: a GMM over [perception; policy] and its regression (5.14)-(5.17).

    n_components: the number of Gaussians, or "bic" to pick it among 1..max_components by the
    Bayesian information criterion (bic_ then holds every candidate's value).
    reg_covar: added to the diagonal of each covariance of the standardised variables.
    """

    def __init__(self, n_components: int | str = 5, *, max_components: int = 10, reg_covar: float = 1e-6,
                 max_iter: int = 300, n_init: int = 1, tol: float = 1e-4, random_state: int = 0):
        if not (n_components == "bic" or (isinstance(n_components, (int, np.integer)) and n_components >= 1)):
            raise ValueError(f"n_components: {n_components!r}, expected an integer >= 1 or 'bic'")
        if reg_covar < 0:
            raise ValueError(f"reg_covar: {reg_covar}, must be >= 0")
        self.n_components = n_components
        self.max_components = max_components
        self.reg_covar = reg_covar
        self.max_iter = max_iter
        self.n_init = n_init
        self.tol = tol
        self.random_state = random_state
        self.bic_: dict[int, float] = {}

    # ---- fitting

    def fit(self, X, Y) -> "GmrSkill":
        """Fit the mixture to perceptions X (N, dx) and policies Y (N, dy), row by row."""
        X = _as_rows(X, "X")
        Y = _as_rows(Y, "Y")
        if len(X) != len(Y):
            raise ValueError(f"X has {len(X)} rows and Y {len(Y)}: one policy per perception")
        Z = np.hstack([X, Y])
        center, spread = _standardisation(Z, X.shape[1])
        Zs = (Z - center) / spread
        if self.n_components == "bic":
            candidates = range(1, min(self.max_components, len(Z)) + 1)
            fits = {k: self._em(Zs, k) for k in candidates}
            self.bic_ = {k: float(gm.bic(Zs)) for k, gm in fits.items()}
            gm = fits[min(self.bic_, key=self.bic_.get)]
        else:
            if len(Z) < self.n_components:
                raise ValueError(f"{len(Z)} samples cannot fit {self.n_components} Gaussian components")
            gm = self._em(Zs, int(self.n_components))
            self.bic_ = {int(self.n_components): float(gm.bic(Zs))}
        self.converged_ = bool(gm.converged_)
        # Back to the original units: z = center + spread * z_s.
        means = center + gm.means_ * spread
        covariances = gm.covariances_ * np.outer(spread, spread)[None]
        self._set_mixture(gm.weights_, means, covariances, X.shape[1])
        return self

    def _em(self, Zs: np.ndarray, k: int) -> GaussianMixture:
        gm = GaussianMixture(n_components=k, covariance_type="full", init_params="kmeans",
                             reg_covar=self.reg_covar, max_iter=self.max_iter, n_init=self.n_init,
                             tol=self.tol, random_state=self.random_state)
        with warnings.catch_warnings():
            # A slow convergence is reported by converged_, not as a warning in the middle of a command's output.
            warnings.simplefilter("ignore", ConvergenceWarning)
            gm.fit(Zs)
        return gm

    @classmethod
    def from_mixture(cls, weights, means, covariances, input_dim: int) -> "GmrSkill":
        """A skill from a given mixture (e.g. a loaded skill model): K weights, (K, D) means,
        (K, D, D) covariances, the first input_dim variables the inputs. ValueError if the mixture is
        not one rt_controller would accept (validate_mixture)."""
        skill = cls(n_components=len(np.atleast_1d(weights)))
        skill._set_mixture(weights, means, covariances, input_dim)
        return skill

    def _set_mixture(self, weights, means, covariances, input_dim: int) -> None:
        w, mu, S = _mixture_arrays(weights, means, covariances, input_dim)
        self._model = _kernels.GmrModel(w, mu, S, input_dim)   # checks it as the controller does
        self.weights_, self.means_, self.covariances_ = w, mu, 0.5 * (S + np.swapaxes(S, 1, 2))
        self.input_dim_, self.output_dim_ = input_dim, mu.shape[1] - input_dim

    # ---- regression

    def fitted(self) -> bool:
        return hasattr(self, "weights_")

    def responsibilities(self, X) -> np.ndarray:
        """h_k(x) for each row of X: (N, K) (components with weight 0 left out), rows summing to 1."""
        X = self._check_queries(X)
        return self._model.responsibilities(X)

    def predict(self, X) -> np.ndarray:
        """The policy (5.17) for each perception: X (N, dx) gives (N, dy); one x (dx,) gives (dy,)."""
        single = np.ndim(X) == 1
        X = self._check_queries(X)
        y = self._model.predict(X)
        return y[0] if single else y

    # ---- where the model is backed by data

    def support_radius(self) -> float:
        """The radius of the mixture's support in Mahalanobis distance: the ellipsoid that holds
        99.73 % of a component in input_dim dimensions (what +-3 sigma holds in one)."""
        self._require_fitted()
        return self._model.support_radius()

    def mahalanobis(self, X):
        """The smallest Mahalanobis distance of each perception to a component's input Gaussian:
        how far it lies from the data the mixture was learned on. (N,) for X (N, dx); a float for one x."""
        return self._per_row("mahalanobis", X)

    def support(self, X):
        """How much of the policy at each perception is backed by demonstrations: 1 within
        support_radius() of some component, exp(-(d^2 - r^2) / 2) beyond. rt_controller weighs the
        corrective twist of a wrench -> twist skill by it (the push alone acts where it is 0).
        (N,) for X (N, dx); a float for one x."""
        return self._per_row("support", X)

    def input_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) per input: the smallest mu - 3 sigma and the largest mu + 3 sigma over the
        weighted components, the box rt_controller clamps its queries into."""
        self._require_fitted()
        return self._model.input_box()

    def correction(self, X) -> np.ndarray:
        """What rt_controller applies of a wrench -> twist skill at each perception: the policy at
        the perception clamped into input_box(), weighed by support() at the perception itself.
        Shaped like predict()."""
        single = np.ndim(X) == 1
        X = self._check_queries(X)
        y = self._model.correction(X)
        return y[0] if single else y

    def _per_row(self, method: str, X):
        single = np.ndim(X) == 1
        X = self._check_queries(X)
        d = getattr(self._model, method)(X)
        return float(d[0]) if single else d

    def _require_fitted(self) -> None:
        if not self.fitted():
            raise ValueError("the skill model is not fitted: call fit() or from_mixture() first")

    def _check_queries(self, X) -> np.ndarray:
        self._require_fitted()
        return _as_rows(X, "x", columns=self.input_dim_, vector_is_row=True)
