"""An exact streaming encoder: samples in, the representation after each sample out.

    enc = TSRep.from_run("outputs/run").stream()          # or .stream(window=2048)
    z = enc.push(x)        # x (n, C) the next n samples -> z (n, L), n = 1 or any chunk
    enc.reset()            # a new series

The encoder (src/models/encoder.py) is causal and pools with a max, so the representation of
a series cut at step t can be updated sample by sample. Each dilated convolution keeps the
last `span` = (k - 1) * dilation inputs it reads (zeros before the start), in a buffer of
span + BUFFER_STEPS steps written in place and shifted back once full (a copy of `span`
steps every BUFFER_STEPS samples); the pool keeps a running max. So with no window, row t of
push's output equals encode([x[:t+1]]) = encode([x], per_timestep=True) row t (to float32
rounding: tests/test_streaming.py checks rtol 1e-5), for any split of x into chunks. Work per
sample: every convolution's k taps, O(depth * k * C^2), whatever the stream's length; the
state (`state_bytes`) is fixed when the object is made.

window=W: row t is Linear(max over s in (t - W, t] of h_s), where h_s (reduced_size,) are the
network's features at step s computed with the stream's whole causal past (the same h as in
the offline encode: CausalCNNEncoder.features(x)[:, :, s]); for t < W the window holds steps
0..t, so the row equals the unwindowed one. This is NOT encode([x[t-W+1 : t+1]]): encoding
the cropped window alone gives its first R - 1 steps zero left context (R = the receptive
field, 1 + sum of the spans: `receptive_field`), so the features of those steps differ, and
the two agree only where the max is reached at later steps. With the paper's encoder (depth
10, k 3) R = 8189 steps, more than a typical window: the windowed stream is then the
"max over the recent W steps of features that see the whole past", a representation of
recent behaviour in context, not the representation of a short series (see
docs/usage_python.md, Streaming). The max over the window is exact and O(reduced_size)
per sample (amortised): features are kept in blocks of W steps aligned on multiples of W;
a window is the suffix max of the previous block (computed once per block) with the running
prefix max of the current one.

Inputs are standardised with the training statistics (float64 arithmetic, float32 result:
as TSRep.encode). The weight normalisation is folded once: the effective weights g v / |v|
are read when the object is made (as src.export.fold_weight_norm folds them).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor

from src.models.encoder import CausalCNNEncoder

# Steps a convolution's buffer holds beyond the span it must keep: chunks are encoded in
# pieces of at most this many steps, and the buffer shifts back once every this many steps.
BUFFER_STEPS = 256


class _Conv:
    """One folded causal convolution with its input buffer (span + BUFFER_STEPS, C_in),
    time-major (a step's inputs are one contiguous row)."""

    def __init__(self, weight: np.ndarray, bias: np.ndarray, dilation: int):
        c_out, c_in, k = weight.shape
        # (C_out, k * C_in), tap-major: row i of a tap block x[t - (k - 1 - j) d] for j = 0..k-1
        self.flat = np.ascontiguousarray(weight.transpose(0, 2, 1).reshape(c_out, k * c_in).T)
        self.bias = bias  # (C_out,)
        self.k = k
        self.dilation = dilation
        self.span = (k - 1) * dilation
        self.buffer = np.zeros((self.span + BUFFER_STEPS, c_in), dtype=np.float32)
        self.fill = self.span  # steps in the buffer: the span of zeros before the start

    def reset(self) -> None:
        self.buffer[:] = 0.0
        self.fill = self.span

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """x (n, C_in), n <= BUFFER_STEPS, the next n inputs -> outputs (n, C_out)."""
        n = x.shape[0]
        if self.fill + n > self.buffer.shape[0]:  # shift the last span steps to the front
            if self.span:
                self.buffer[:self.span] = self.buffer[self.fill - self.span:self.fill].copy()
            self.fill = self.span
        end = self.fill + n
        self.buffer[self.fill:end] = x
        self.fill = end
        if n == 1:  # the k taps of one step: a strided view of k rows
            taps = self.buffer[end - 1 - self.span:end:self.dilation].reshape(1, -1)
        else:  # tap j of the n steps: n contiguous rows, (k - 1 - j) * dilation back
            first = end - n - self.span
            taps = np.concatenate([self.buffer[first + j * self.dilation:
                                               first + j * self.dilation + n]
                                   for j in range(self.k)], axis=1)
        out = taps @ self.flat
        out += self.bias
        return out


class StreamingEncoder:
    """Stateful exact encoder of one stream (module docstring).

    push(x (n, C)) -> (n, out_dim) float32 numpy; reset(); state_bytes; window; t (samples
    pushed since the start or the last reset); receptive_field.
    """

    def __init__(self, encoder: CausalCNNEncoder, mean: np.ndarray | None = None,
                 std: np.ndarray | None = None, window: int | None = None):
        if not isinstance(encoder, CausalCNNEncoder):
            raise TypeError(f"streaming needs a CausalCNNEncoder, not {type(encoder).__name__}")
        if window is not None and (isinstance(window, bool) or not isinstance(window, int)
                                   or window < 1):
            raise ValueError(f"window={window!r}: must be a positive number of steps or None")
        self.in_channels = int(encoder.in_channels)
        self.out_dim = int(encoder.out_dim)
        self.window = window
        self.mean = None if mean is None else np.asarray(mean, dtype=np.float64).reshape(-1)
        self.std = None if std is None else np.asarray(std, dtype=np.float64).reshape(-1)
        for name, v in (("mean", self.mean), ("std", self.std)):
            if v is not None and v.shape != (self.in_channels,):
                raise ValueError(f"{name} has shape {v.shape}; expected ({self.in_channels},)")
        self.blocks = []

        def arr(t: Tensor) -> np.ndarray:  # a weight-normalised weight: g v / |v|, once
            return t.detach().cpu().numpy().astype(np.float32)

        for block in encoder.network:
            convs = tuple(_Conv(arr(c.conv.weight), arr(c.conv.bias), c.dilation)
                          for c in (block.conv1, block.conv2))
            res = block.residual
            proj = (None if isinstance(res, torch.nn.Identity)
                    else (np.ascontiguousarray(arr(res.weight)[:, :, 0].T), arr(res.bias)))
            self.blocks.append((convs, proj, float(block.negative_slope)))
        self.head_w = np.ascontiguousarray(arr(encoder.linear.weight).T)  # (R, L)
        self.head_b = arr(encoder.linear.bias)
        r = self.head_w.shape[0]
        self.width = r
        self.running = np.full((1, r), -np.inf, dtype=np.float32)
        if window is not None:
            self.current = np.full((window, r), -np.inf, dtype=np.float32)  # this block's
            self.suffix = np.full((window + 1, r), -np.inf, dtype=np.float32)  # previous's
            self.prefix = np.full((1, r), -np.inf, dtype=np.float32)  # max of this block
        self.t = 0

    # ------------------------------------------------------------ construction

    @classmethod
    def from_tsrep(cls, model: Any, window: int | None = None) -> StreamingEncoder:
        """The streaming encoder of a fitted TSRep (its encoder and training statistics)."""
        return cls(model.encoder_, model.mean_, model.std_, window=window)

    # ------------------------------------------------------------ state

    def _state(self) -> list[np.ndarray]:
        out = [c.buffer for convs, _, _ in self.blocks for c in convs] + [self.running]
        if self.window is not None:
            out += [self.current, self.suffix, self.prefix]
        return out

    @property
    def state_bytes(self) -> int:
        """Bytes of the state (convolution buffers, pooling state), fixed at construction."""
        return sum(s.nbytes for s in self._state())

    @property
    def receptive_field(self) -> int:
        """Input steps a feature reads: 1 + the sum of the convolutions' spans."""
        return 1 + sum(c.span for convs, _, _ in self.blocks for c in convs)

    def reset(self) -> None:
        """Start a new series: zero context, empty pool."""
        for convs, _, _ in self.blocks:
            for c in convs:
                c.reset()
        self.running[:] = -np.inf
        if self.window is not None:
            for a in (self.current, self.suffix, self.prefix):
                a[:] = -np.inf
        self.t = 0

    # ------------------------------------------------------------ pushing samples

    def push(self, x: Any) -> np.ndarray:
        """The next samples x (n, C) (or (C,) for one) -> (n, out_dim) float32: row i is the
        representation after sample i (module docstring). ValueError for another channel
        count or a non-finite value (naming the row and channel); the state is then
        unchanged."""
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 1:
            x = x[None, :]
        if x.ndim != 2 or x.shape[1] != self.in_channels:
            raise ValueError(f"push expects samples (n, {self.in_channels}); got shape "
                             f"{x.shape}")
        bad = ~np.isfinite(x)
        if bad.any():
            i, c = map(int, np.argwhere(bad)[0])
            raise ValueError(f"push: sample {self.t + i} (row {i} of this chunk), channel {c} "
                             f"is {x[i, c]}: every value must be finite")
        if self.mean is not None:
            x = (x - self.mean) / self.std
        x = x.astype(np.float32)
        out = np.empty((x.shape[0], self.out_dim), dtype=np.float32)
        for start in range(0, x.shape[0], BUFFER_STEPS):
            stop = min(start + BUFFER_STEPS, x.shape[0])
            pooled = self._pool(self._features(x[start:stop]))  # (m, R)
            out[start:stop] = pooled @ self.head_w + self.head_b
        return out

    def _features(self, h: np.ndarray) -> np.ndarray:
        """h (m, C) standardised inputs -> the network's features (m, R)."""
        for (c1, c2), proj, slope in self.blocks:
            a = _leaky(c1(h), slope)
            a = _leaky(c2(a), slope)
            if proj is None:
                a += h
            else:
                a += h @ proj[0]
                a += proj[1]
            h = a
        return h

    def _pool(self, h: np.ndarray) -> np.ndarray:
        """Features (m, R) of the next m steps -> the pooled features (m, R) after each."""
        m = h.shape[0]
        if self.window is None:
            pooled = h if m == 1 else np.maximum.accumulate(h, axis=0)
            np.maximum(pooled, self.running, out=pooled)
            self.running[0] = pooled[-1]
            self.t += m
            return pooled
        w, out, i = self.window, np.empty_like(h), 0
        while i < m:
            p = self.t % w  # offset of step t in its block
            n = min(m - i, w - p)
            seg = h[i:i + n]
            self.current[p:p + n] = seg
            pre = np.maximum.accumulate(seg, axis=0) if n > 1 else seg.copy()
            np.maximum(pre, self.prefix, out=pre)
            self.prefix[0] = pre[-1]
            # the window (t - W, t] starts at offset p + 1 of the previous block
            np.maximum(pre, self.suffix[p + 1:p + 1 + n], out=out[i:i + n])
            if p + n == w:  # block complete: its suffix maxima serve the next block
                self.suffix[:w] = np.maximum.accumulate(self.current[::-1], axis=0)[::-1]
                self.prefix[:] = -np.inf
            self.t += n
            i += n
        return out


def _leaky(v: np.ndarray, slope: float) -> np.ndarray:
    """LeakyReLU in place: v if v > 0 else slope * v (max(v, slope v) for 0 <= slope <= 1)."""
    if 0.0 <= slope <= 1.0:
        return np.maximum(v, v * np.float32(slope), out=v)
    return np.where(v > 0, v, v * np.float32(slope)).astype(np.float32)
