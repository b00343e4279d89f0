"""Synchronisation of demonstrations by dynamic time warping (thesis 5.3, eqs. (5.1)-(5.6)).

Every demonstration is an (n, d) array — n samples of d channels, e.g. the HDD's position,
orientation and wrench — and each is warped onto one reference demonstration that the user picks.
The warping itself is the C++ kernel `workcell._kernels.dtw`: the local cost is the Euclidean norm
of (5.1) over all channels at once (motion and force together), inside the Sakoe-Chiba band
|i - j| <= r of (5.6).

Channels have different units (m, rad, N), so the distance is taken on scaled channels: by default
each channel is divided by its standard deviation over all demonstrations, so that none dominates
because of its unit. The aligned arrays come back in the original units, one sample per reference
sample: sample i of an aligned demonstration is the mean of the samples the path matched to
reference sample i.

    sync = synchronise(demos, reference=0, window=80)
    sync.aligned[k]          # (n_ref, d), demonstration k on the reference's time axis
    sync.stacked()           # (N, n_ref, d)
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from workcell import _kernels

LOCAL_COSTS = ("euclidean", "squared_euclidean")


@dataclass(frozen=True)
class Warp:
    """The optimal warping of a series onto a reference: total cost (5.1) and the path, (K, 2)
    pairs (reference sample, series sample) from (0, 0) to the last samples of both."""

    cost: float
    path: np.ndarray


@dataclass(frozen=True)
class Synchronisation:
    """Demonstrations warped onto the reference demonstration's time axis."""

    reference: int                # index of the reference demonstration
    aligned: list[np.ndarray]     # per demonstration: (n_ref, d), original units
    warps: list[Warp]             # per demonstration: the warp onto the reference
    scale: np.ndarray             # (d,) what each channel was divided by for the distance

    def stacked(self) -> np.ndarray:
        """All aligned demonstrations as one (N, n_ref, d) array."""
        return np.stack(self.aligned)

    @property
    def costs(self) -> np.ndarray:
        return np.array([w.cost for w in self.warps])


def as_series(x, what: str = "series") -> np.ndarray:
    """x as a float64 (n, d) array (a 1-D x is one channel); ValueError naming `what` when it is not
    a non-empty, finite series."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{what}: not an array of numbers ({e})") from None
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise ValueError(f"{what}: expected shape (n,) or (n, d), got {a.shape}")
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise ValueError(f"{what}: empty (shape {a.shape})")
    bad = np.argwhere(~np.isfinite(a))
    if len(bad):
        raise ValueError(f"{what}: non-finite value at sample {bad[0][0]}, channel {bad[0][1]}")
    return np.ascontiguousarray(a)


def as_demonstrations(demonstrations: Sequence, what: str = "demonstration") -> list[np.ndarray]:
    """Every demonstration as an (n_k, d) series with the same d; ValueError naming the first that
    is not."""
    demos = [as_series(x, f"{what} {k}") for k, x in enumerate(demonstrations)]
    if not demos:
        raise ValueError("no demonstrations")
    d = demos[0].shape[1]
    for k, x in enumerate(demos):
        if x.shape[1] != d:
            raise ValueError(f"{what} {k} has {x.shape[1]} channels, {what} 0 has {d}: all must record the same channels")
    return demos


def channel_scale(demonstrations: Sequence[np.ndarray]) -> np.ndarray:
    """Per channel, the standard deviation over all samples of all demonstrations; 1 for a channel
    that never changes (it adds nothing to any distance)."""
    pooled = np.concatenate(demonstrations, axis=0)
    s = pooled.std(axis=0)
    return np.where(s > 0.0, s, 1.0)


def _resolve_scale(scale, demos: list[np.ndarray]) -> np.ndarray:
    d = demos[0].shape[1]
    if scale is None:
        return np.ones(d)
    if isinstance(scale, str):
        if scale != "std":
            raise ValueError(f"scale: '{scale}', expected 'std', None or {d} positive numbers")
        return channel_scale(demos)
    s = np.asarray(scale, dtype=np.float64).reshape(-1)
    if s.shape != (d,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ValueError(f"scale: expected 'std', None or {d} positive finite numbers, got {np.asarray(scale).tolist()}")
    return s


def warp(reference, series, *, window: int | None = None, local_cost: str = "euclidean") -> Warp:
    """The DTW warp of `series` onto `reference` (both (n, d), already scaled as wanted)."""
    cost, path = _kernels.dtw(reference, series, window=window, local_cost=local_cost)
    return Warp(cost=cost, path=path)


def resample_onto_reference(series: np.ndarray, path: np.ndarray, reference_length: int) -> np.ndarray:
    """series on the reference's time axis: per reference sample, the mean of the series samples
    the path matches to it (every reference sample is matched at least once, (5.2)-(5.5))."""
    ref_index, series_index = path[:, 0], path[:, 1]
    counts = np.bincount(ref_index, minlength=reference_length).astype(np.float64)
    out = np.zeros((reference_length, series.shape[1]))
    np.add.at(out, ref_index, series[series_index])
    return out / counts[:, None]


def synchronise(demonstrations: Sequence, reference: int = 0, *, window: int | None = None,
                scale="std", local_cost: str = "euclidean") -> Synchronisation:
    """Warp every demonstration onto demonstration `reference` by DTW (5.1)-(5.6).

    window: the band r of (5.6) in samples, or None for no band; it must be at least the length
    difference between the reference and every demonstration (else no path reaches both ends).
    scale: "std" (each channel divided by its standard deviation over all demonstrations), None
    (raw units), or d positive numbers to divide the channels by (a larger number, a smaller say).
    local_cost: "euclidean" (5.1), or "squared_euclidean".
    Raises ValueError naming the demonstration for different channel counts, NaN, a bad reference
    index or a window too narrow for its length.
    """
    demos = as_demonstrations(demonstrations)
    if not isinstance(reference, (int, np.integer)) or not 0 <= reference < len(demos):
        raise ValueError(f"reference: {reference!r} is not the index of one of the {len(demos)} demonstrations")
    if window is not None and (not isinstance(window, (int, np.integer)) or window < 0):
        raise ValueError(f"window: {window!r}, expected None or a number of samples >= 0")
    if local_cost not in LOCAL_COSTS:
        raise ValueError(f"local_cost: '{local_cost}', expected one of {', '.join(LOCAL_COSTS)}")
    s = _resolve_scale(scale, demos)
    ref = demos[reference]
    ref_scaled = np.ascontiguousarray(ref / s)
    aligned, warps = [], []
    for k, x in enumerate(demos):
        if window is not None and window < abs(len(x) - len(ref)):
            raise ValueError(f"window: r = {window} samples is narrower than the length difference between demonstration "
                             f"{k} ({len(x)} samples) and the reference ({len(ref)}): use r >= {abs(len(x) - len(ref))}")
        w = warp(ref_scaled, np.ascontiguousarray(x / s), window=window, local_cost=local_cost)
        warps.append(w)
        aligned.append(resample_onto_reference(x, w.path, len(ref)))
    return Synchronisation(reference=int(reference), aligned=aligned, warps=warps, scale=s)
