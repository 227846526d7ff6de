"""Exact 1-nearest-neighbour search under DTW (full window), in numba, for the DTW-1NN
reference row.

The same distance as aeon's `dtw_distance` (window None): the cumulative squared Euclidean
cost of the best warping path, channels summed per step, unequal lengths as they are. Two
exact shortcuts make the search faster than aeon's classifier (15x on BorealTC's
windows, 38x on JapaneseVowels; docs/performance.md), without changing which
neighbour wins (ties: the lowest train index, as a stable sort would):

- candidates are visited in order of a cheap proxy (the Euclidean distance when the lengths
  are equal: the diagonal is a warping path, so it is an upper bound of DTW; otherwise the
  cost of the first and last steps), so a close neighbour is found early;
- a DTW computation stops as soon as every cell of a row of its cost matrix exceeds the best
  distance so far: costs only grow along a path, so that candidate cannot win.

Series are packed as one (sum T_i, C) float64 array with offsets (ragged).
"""

from __future__ import annotations

import numpy as np
from numba import njit


def pack(series: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Series (T_i, C) each as one flat float64 array holding each series transposed,
    (C, T_i) C-contiguous, one after another, and (N + 1,) int64 offsets in time steps."""
    lengths = np.array([len(s) for s in series], dtype=np.int64)
    offsets = np.zeros(len(series) + 1, dtype=np.int64)
    np.cumsum(lengths, out=offsets[1:])
    flat = np.concatenate([np.ascontiguousarray(s.T, dtype=np.float64).ravel() for s in series])
    return flat, offsets


@njit(cache=True)
def _series(flat: np.ndarray, offsets: np.ndarray, n_ch: int, b: int) -> np.ndarray:
    """Series b of a pack, transposed: (C, T_b), C-contiguous."""
    return flat[n_ch * offsets[b]:n_ch * offsets[b + 1]].reshape((n_ch, offsets[b + 1] - offsets[b]))


@njit(cache=True)
def dtw_bounded(xt: np.ndarray, yt: np.ndarray, best: float) -> float:
    """DTW of x and y given transposed, xt (C, Tx) and yt (C, Ty), or inf once a whole row
    of the cost matrix exceeds `best` (the distance must then exceed it too). A value above
    `best` may also come back exact: only a returned value <= best is a candidate. Each row's local costs are summed over the channels in order (as aeon does),
    vectorised over the row."""
    tx, ty, n_ch = xt.shape[1], yt.shape[1], xt.shape[0]
    prev = np.full(ty + 1, np.inf)
    cur = np.full(ty + 1, np.inf)
    local = np.empty(ty)
    diag_up = np.empty(ty)
    prev[0] = 0.0
    for i in range(tx):
        local[:] = 0.0
        for c in range(n_ch):
            xc = xt[c, i]
            for j in range(ty):
                diff = xc - yt[c, j]
                local[j] += diff * diff
        for j in range(ty):  # the steps from the previous row, vectorised
            up = prev[j] if prev[j] < prev[j + 1] else prev[j + 1]
            diag_up[j] = local[j] + up
        cur[0] = np.inf
        row_min = np.inf
        for j in range(ty):  # then the step along the row: the one serial dependency
            left = local[j] + cur[j]
            v = diag_up[j] if diag_up[j] < left else left
            cur[j + 1] = v
            if v < row_min:
                row_min = v
        if row_min > best:
            return np.inf
        prev, cur = cur, prev
    return prev[ty]


@njit(cache=True)
def _proxy(xt: np.ndarray, yt: np.ndarray) -> float:
    tx, ty = xt.shape[1], yt.shape[1]
    d = 0.0
    if tx == ty:
        for c in range(xt.shape[0]):
            for i in range(tx):
                diff = xt[c, i] - yt[c, i]
                d += diff * diff
        return d
    for c in range(xt.shape[0]):
        a = xt[c, 0] - yt[c, 0]
        b = xt[c, tx - 1] - yt[c, ty - 1]
        d += a * a + b * b
    return d


@njit(cache=True)
def nearest(q_flat: np.ndarray, q_offsets: np.ndarray, t_flat: np.ndarray,
            t_offsets: np.ndarray, n_ch: int) -> tuple[np.ndarray, np.ndarray]:
    """For every query series: (index of its DTW-nearest train series, that distance).
    Queries and train series as `pack` gives them, of n_ch channels. An index of -1 means no
    finite distance (NaN in the values)."""
    nq, nt = q_offsets.shape[0] - 1, t_offsets.shape[0] - 1
    idx = np.empty(nq, dtype=np.int64)
    dist = np.empty(nq)
    proxy = np.empty(nt)
    for a in range(nq):
        xt = _series(q_flat, q_offsets, n_ch, a)
        for b in range(nt):
            proxy[b] = _proxy(xt, _series(t_flat, t_offsets, n_ch, b))
        best, best_b = np.inf, -1
        for b in np.argsort(proxy, kind="mergesort"):
            d = dtw_bounded(xt, _series(t_flat, t_offsets, n_ch, b), best)
            if d < best or (d == best and b < best_b):
                best, best_b = d, b
        idx[a], dist[a] = best_b, best
    return idx, dist
