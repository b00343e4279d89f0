"""Decomposition of demonstrations into actions (thesis 5.3, (5.7)-(5.13), Algorithm 1).

One place for finding the k - 1 split points of a demonstration of a known sequence of k actions
(insertion: approach, rotate, insert, complete): an SVM classifies sliding windows of the
(synchronised) demonstration, and Algorithm 1 places each split where the evidence for "action q
before, q + 1 after" is largest. Features, classifier and search: docs/learning.md, section 2.

    dec = ActionDecomposer(["approach", "rotate", "insert", "complete"], window=31).fit(demos, labels)
    splits = dec.predict(demo)          # k - 1 sample indices
    segments = dec.decompose(demo)      # k arrays
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from sklearn.svm import SVC

from .dtw import as_demonstrations, as_series


def labels_from_splits(length: int, splits: Sequence[int]) -> np.ndarray:
    """Per-sample action indices 0..k-1 of a demonstration of `length` samples with these k - 1
    split points (sample p is the first of the next action)."""
    splits = np.asarray(splits, dtype=int)
    if np.any(np.diff(splits) <= 0) or (len(splits) and (splits[0] <= 0 or splits[-1] >= length)):
        raise ValueError(f"split points {splits.tolist()} are not increasing inside 1..{length - 1}")
    return np.searchsorted(splits, np.arange(length), side="right")


def splits_from_labels(labels: Sequence[int]) -> np.ndarray:
    """The split points of per-sample action indices (where the index changes)."""
    labels = np.asarray(labels)
    return np.flatnonzero(np.diff(labels) != 0) + 1


class ActionDecomposer:
    """SVM action classifier and the sliding-window split search of Algorithm 1.

    actions: the names of the task's actions, in the order they are performed.
    window: width of the sliding window, samples (odd: it is centred on a sample).
    feature_points: samples per channel the window is resampled to for the feature vector.
    C, kernel, gamma: the soft-margin SVM (5.11) (scikit-learn SVC).
    stride: classify every stride-th window position (1: every sample); positions in between take
    the nearest classified one.
    """

    def __init__(self, actions: Sequence[str], *, window: int = 31, feature_points: int = 8, C: float = 10.0,
                 kernel: str = "rbf", gamma="scale", stride: int = 1, training_stride: int = 2):
        actions = list(actions)
        if len(actions) < 2 or len(set(actions)) != len(actions):
            raise ValueError(f"actions: expected at least two distinct action names, got {actions}")
        for name, value in (("window", window), ("feature_points", feature_points), ("stride", stride),
                            ("training_stride", training_stride)):
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name}: {value!r}, expected an integer >= 1")
        if feature_points > window:
            raise ValueError(f"feature_points = {feature_points} is more than the window's {window} samples")
        if C <= 0:
            raise ValueError(f"C: {C}, must be > 0")
        self.actions = actions
        self.window = int(window)
        self.feature_points = int(feature_points)
        self.stride = int(stride)
        self.training_stride = int(training_stride)
        self.classifier = SVC(C=C, kernel=kernel, gamma=gamma)

    @property
    def num_actions(self) -> int:
        return len(self.actions)

    # ---- features (5.7)-(5.9)

    def _windows(self, x: np.ndarray, centres: np.ndarray) -> np.ndarray:
        """Feature vectors of the windows centred on `centres`: (len(centres), feature_points * d).
        Samples before the start or after the end repeat the first or last sample."""
        half = self.window // 2
        offsets = np.round(np.linspace(-half, self.window - 1 - half, self.feature_points)).astype(int)
        rows = np.clip(centres[:, None] + offsets[None, :], 0, len(x) - 1)       # (W, P)
        segments = (x[rows] - self.mean_) / self.spread_                           # (W, P, d)
        return segments.reshape(len(centres), -1)                                   # vec(T), sample after sample

    # ---- training

    def fit(self, demonstrations: Sequence, labels: Sequence) -> "ActionDecomposer":
        """Train the classifier on labelled demonstrations: labels[k] is, per sample of
        demonstration k, the index of its action (0..k-1), e.g. labels_from_splits(n, splits)."""
        demos = as_demonstrations(demonstrations)
        if len(labels) != len(demos):
            raise ValueError(f"{len(demos)} demonstrations but {len(labels)} label sequences")
        label_arrays = []
        for k, (x, y) in enumerate(zip(demos, labels)):
            y = np.asarray(y)
            if y.shape != (len(x),):
                raise ValueError(f"labels {k}: expected one action index per sample ({len(x)}), got shape {y.shape}")
            if not np.issubdtype(y.dtype, np.integer) or y.min() < 0 or y.max() >= self.num_actions:
                raise ValueError(f"labels {k}: expected action indices 0..{self.num_actions - 1}")
            label_arrays.append(y)
        present = set(np.concatenate(label_arrays).tolist())
        if len(present) != self.num_actions:
            missing = [self.actions[a] for a in range(self.num_actions) if a not in present]
            raise ValueError(f"the labelled demonstrations never show action(s) {', '.join(missing)}")
        pooled = np.concatenate(demos)
        self.mean_ = pooled.mean(axis=0)
        spread = pooled.std(axis=0)
        self.spread_ = np.where(spread > 0, spread, 1.0)
        self.channels_ = pooled.shape[1]
        features, targets = [], []
        for x, y in zip(demos, label_arrays):
            centres = np.arange(0, len(x), self.training_stride)
            features.append(self._windows(x, centres))
            targets.append(y[centres])
        self.classifier.fit(np.concatenate(features), np.concatenate(targets))
        return self

    # ---- Algorithm 1

    def _check(self, demonstration) -> np.ndarray:
        if not hasattr(self, "mean_"):
            raise ValueError("the decomposer is not trained: call fit() first")
        x = as_series(demonstration, "demonstration")
        if x.shape[1] != self.channels_:
            raise ValueError(f"demonstration has {x.shape[1]} channels, the training demonstrations had {self.channels_}")
        if len(x) < self.num_actions:
            raise ValueError(f"demonstration has {len(x)} samples, fewer than the {self.num_actions} actions")
        return x

    def classify(self, demonstration) -> np.ndarray:
        """The action index the sliding window gives each sample: (n,)."""
        x = self._check(demonstration)
        centres = np.arange(0, len(x), self.stride)
        labels = self.classifier.predict(self._windows(x, centres))
        nearest = np.clip(np.round(np.arange(len(x)) / self.stride).astype(int), 0, len(centres) - 1)
        return labels[nearest]

    def score_maps(self, demonstration) -> np.ndarray:
        """Algorithm 1's map scores: (k, n), row q is 1 where the window was classified as action q."""
        labels = self.classify(demonstration)
        return (labels[None, :] == np.arange(self.num_actions)[:, None]).astype(float)

    def predict(self, demonstration) -> np.ndarray:
        """The k - 1 split points of a demonstration (sample indices, increasing)."""
        scores = self.score_maps(demonstration)
        return split_points(scores)

    def decompose(self, demonstration) -> list[np.ndarray]:
        """The demonstration cut at its split points into k action segments A(p, f)."""
        x = as_series(demonstration, "demonstration")
        return np.split(x, self.predict(x))


def split_points(scores: np.ndarray) -> np.ndarray:
    """Algorithm 1's split search on score maps (k, n): iteration q places split q after split
    q - 1 at the centre of the run of positions p maximising E_q(p) (module docstring), leaving at
    least one sample for each later action."""
    k, n = scores.shape
    splits = []
    start = 0
    for q in range(k - 1):
        evidence = np.cumsum(scores[q, start:] - scores[q + 1, start:])   # E_q(start + 1 + i)
        last = n - (k - 1 - q)            # the latest split that leaves one sample per later action
        candidates = evidence[: last - start]  # p = start + 1 .. last
        best = np.flatnonzero(candidates == candidates.max())
        run = best[: np.argmax(np.diff(np.append(best, best[-1] + 2)) > 1) + 1]  # the first run of maxima
        p = start + 1 + int(round((run[0] + run[-1]) / 2))
        splits.append(p)
        start = p
    return np.array(splits, dtype=int)
