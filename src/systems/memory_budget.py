"""Training memory, estimated before the first step, and refused when it cannot fit.

SeriesDataModule.setup (when the Trainer sets it up, the system attached) calls
`check_training_memory`: the step of the worst batch (the `batch_size` longest train series)
is estimated from its parts, and a run whose estimate exceeds the memory available is refused
with one line that gives the estimate and the option that fixes it.

Parts of a step (bytes): the padded batch (B, T_1, C) float32 and the views (V, T_v, C)
(src.sampling.views.gather_crops: once, or 3x on the one-gather path of short crops), both
INPUT_COPIES times (Lightning fetches the next batch before the step; the length buckets copy
the views); the encoder's activations, row-steps x bytes per row-step x ACTIVATION_FACTOR;
STEP_OVERHEAD (the training loop, the optimiser's state, the allocator). The row-steps
follow the system's length buckets (src.models.buckets.plan_buckets on the views' length
bounds, the sampler's `view_length_bounds`); a bucket of more than the encoder's chunk_steps
row-steps (src.models.encoder) holds one chunk at a time plus the carried contexts. Bytes
per row-step are measured on the encoder itself: the tensors autograd saves in a forward
pass on two probe lengths (each storage once), their slope.

Available: TSREP_MEMORY_BUDGET_GB when set (bytes of extra memory a run may use, e.g. on a
shared machine), else MemAvailable of /proc/meminfo (and the cgroup's memory.max less
memory.current when lower), less RESERVE.
"""

from __future__ import annotations

import copy
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from src.data.series import ConfigError, SeriesSet
from src.models.buckets import plan_buckets
from src.sampling.views import GATHER_ROW_STEPS

log = logging.getLogger(__name__)

BUDGET_ENV = "TSREP_MEMORY_BUDGET_GB"
# A step's peak over the activations autograd saves (the gradients of the backward pass;
# measured: docs/performance.md, "Memory on long series").
ACTIVATION_FACTOR = 2.0
INPUT_COPIES = 2
STEP_OVERHEAD = 256 << 20  # measured: 1,000-step series, 365 MiB over setup, 191 MiB of parts
RESERVE = 0.1  # of the available memory, left to the rest of the process and the system
PROBE_STEPS = (2560, 3584)  # one row: every tap of the paper's encoder (dilation 1024) live
GIB = 1 << 30


@dataclass
class Estimate:
    """Bytes of one training step of the worst batch, by part, and what it is."""

    batch: int
    views: int
    activations: int
    rows: int            # series in the worst batch
    longest: int         # steps of its longest series
    row_steps: int       # encoder row-steps held at once (a chunk's when chunked)

    @property
    def total(self) -> int:
        return INPUT_COPIES * (self.batch + self.views) + self.activations + STEP_OVERHEAD

    def describe(self) -> str:
        return (f"{_gib(self.total)} (batches {_gib(INPUT_COPIES * self.batch)}, views "
                f"{_gib(INPUT_COPIES * self.views)}, encoder activations "
                f"{_gib(self.activations)} for {self.row_steps:,} row-steps)")


def _gib(n: float) -> str:
    return f"{n / GIB:.2f} GiB"


def available_bytes() -> int:
    """Bytes a run may still allocate: TSREP_MEMORY_BUDGET_GB, else MemAvailable (or the
    cgroup's free share when lower), less RESERVE."""
    value = os.environ.get(BUDGET_ENV)
    if value:
        try:
            gb = float(value)
        except ValueError:
            raise ConfigError(f"{BUDGET_ENV}={value!r} is not a number of GiB") from None
        if not gb > 0:
            raise ConfigError(f"{BUDGET_ENV}={value!r} must be > 0 GiB")
        return int(gb * GIB)
    free = _meminfo_available()
    cgroup = _cgroup_free()
    if cgroup is not None:
        free = min(free, cgroup)
    return int(free * (1 - RESERVE))


def _meminfo_available() -> int:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 1 << 62  # unknown: no refusal


def _cgroup_free() -> int | None:
    root = Path("/sys/fs/cgroup")
    try:
        limit = (root / "memory.max").read_text().strip()
        if limit == "max":
            return None
        return int(limit) - int((root / "memory.current").read_text())
    except (OSError, ValueError):
        return None


def bytes_per_row_step(encoder: nn.Module, n_channels: int) -> float:
    """Bytes autograd saves per row-step of `encoder` (training, unchunked): the slope of the
    saved tensors' bytes (each storage once) between the PROBE_STEPS lengths of one row.
    Measured on a copy in train mode, every parameter trainable (a system's `encoder` may be
    a frozen average of the trained network, as TS2Vec's), with the random state restored:
    the encoder, its buffers (batch-norm statistics) and the run's random draws are left as
    they were."""
    probe = copy.deepcopy(encoder).train().requires_grad_(True)  # e.g. TS2Vec's averaged copy
    if getattr(probe, "chunk_steps", None) is not None:
        probe.chunk_steps = None  # the one-pass cost per step
    device = next(probe.parameters()).device
    with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
        saved = [_saved_bytes(probe, t, n_channels) for t in PROBE_STEPS]
    return max(saved[1] - saved[0], 0) / (PROBE_STEPS[1] - PROBE_STEPS[0])


def _saved_bytes(encoder: nn.Module, t: int, n_channels: int) -> int:
    storages: dict[int, int] = {}

    def pack(x: Tensor) -> Tensor:
        s = x.untyped_storage()
        storages[s.data_ptr()] = s.nbytes()
        return x

    param = next(encoder.parameters())
    x = torch.zeros(1, t, n_channels, dtype=param.dtype, device=param.device)
    with torch.enable_grad(), torch.autograd.graph.saved_tensors_hooks(pack, lambda x: x):
        encoder(x, torch.tensor([t], device=param.device))
    return sum(storages.values())


def context_bytes_per_row(encoder: nn.Module) -> int:
    """Bytes of the left contexts a chunked encoder carries per row and chunk (0 without)."""
    from src.models.encoder import CausalConv1d

    param = next(encoder.parameters())
    return sum(m.span * m.conv.in_channels * param.element_size() for m in encoder.modules()
               if isinstance(m, CausalConv1d))


def encoder_row_steps(encoder: nn.Module, views: Tensor, length_buckets: int
                      ) -> tuple[int, int]:
    """(row-steps held at once, bytes of carried contexts) when encoding views of lengths
    (V,) in the system's length buckets; a chunked bucket holds one chunk at a time."""
    buckets = plan_buckets(views, length_buckets) if length_buckets > 1 else [
        torch.arange(len(views))]
    chunk = getattr(encoder, "chunk_steps", None)
    held, biggest_chunk, contexts = 0, 0, 0
    for rows in buckets:
        n, top = len(rows), int(views[rows].max())
        if chunk is not None and n * top > chunk:
            per_row = encoder.chunk_length(n)
            biggest_chunk = max(biggest_chunk, n * per_row)
            contexts += n * -(-top // per_row) * context_bytes_per_row(encoder)
        else:
            held += n * top
    return held + biggest_chunk, contexts


def estimate_training(train: SeriesSet, batch_size: int, sampler, encoder: nn.Module,
                      length_buckets: int) -> Estimate:
    """The step of the worst batch: the batch_size longest train series (module docstring)."""
    lengths = np.sort(np.asarray(train.lengths, dtype=np.int64))[-batch_size:]
    c = train.n_channels
    lens = torch.from_numpy(lengths.copy())
    bounds = getattr(sampler, "view_length_bounds", None)
    views = bounds(lens) if bounds is not None else lens
    v, t_v = len(views), int(views.max())
    view_bytes = v * t_v * c * 4 * (1 if v * t_v > GATHER_ROW_STEPS else 3)
    row_steps, contexts = encoder_row_steps(encoder, views, length_buckets)
    act = ACTIVATION_FACTOR * bytes_per_row_step(encoder, c) * row_steps + contexts
    return Estimate(batch=len(lengths) * int(lengths[-1]) * c * 4, views=view_bytes,
                    activations=int(act), rows=len(lengths), longest=int(lengths[-1]),
                    row_steps=row_steps)


def check_training_memory(train: SeriesSet, batch_size: int, sampler, encoder: nn.Module,
                          length_buckets: int) -> Estimate:
    """Refuse (ConfigError, one line) a run whose worst step does not fit the memory
    available, with the estimate and the option that fixes it; else return the estimate."""
    est = estimate_training(train, batch_size, sampler, encoder, length_buckets)
    free = available_bytes()
    if est.total <= free:
        return est
    longest = int(np.argmax(train.lengths))
    raise ConfigError(
        f"training would need about {est.describe()} more memory at its largest batch "
        f"({est.rows} series, series {train.name(longest)} of {est.longest:,} steps), and "
        f"{_gib(free)} is available ({BUDGET_ENV} or the free memory); "
        f"{_fix(train, batch_size, sampler, encoder, length_buckets, free)}")


def _fix(train: SeriesSet, batch_size: int, sampler, encoder: nn.Module, length_buckets: int,
         free: int) -> str:
    """The option that makes the estimate fit, with the estimate it gives."""
    from src.models.encoder import CHUNK_STEPS

    chunk = getattr(encoder, "chunk_steps", "absent")
    if chunk != "absent":
        for steps in (CHUNK_STEPS, CHUNK_STEPS // 4, CHUNK_STEPS // 16):
            if chunk is not None and steps >= chunk:
                continue
            encoder.chunk_steps = steps
            try:
                est = estimate_training(train, batch_size, sampler, encoder, length_buckets)
            finally:
                encoder.chunk_steps = chunk
            if est.total <= free:
                return (f"set model.encoder.chunk_steps={steps} (exact time chunks; about "
                        f"{_gib(est.total)})")
    b = batch_size
    while b > 2:
        b = max(2, b // 2)
        est = estimate_training(train, b, sampler, encoder, length_buckets)
        if est.total <= free:
            return f"set dataset.batch_size={b} (about {_gib(est.total)})"
    return ("no model.encoder.chunk_steps or dataset.batch_size (down to 2) fits: free memory, "
            f"raise {BUDGET_ENV}, or cut the longest series into shorter ones")


def check_memory(datamodule, system: nn.Module) -> None:
    """check_training_memory of the worst training step of `system` (its encoder and length
    buckets) on `datamodule`'s train set, batch size and view sampler; once per system.

    Raises ConfigError (one line: the estimate and the option that fixes it) when the step
    cannot fit. The system's setup calls it when Trainer.fit starts; a caller that writes
    files before fit (src.train) calls it first, so that a refused run leaves nothing behind."""
    encoder = getattr(system, "encoder", None)
    if getattr(system, "_memory_checked", False) or not isinstance(encoder, nn.Module):
        return
    system._memory_checked = True
    try:
        est = check_training_memory(datamodule.train_set, datamodule.batch_size,
                                    datamodule.view_sampler, encoder,
                                    int(getattr(system, "length_buckets", 1)))
    except (RuntimeError, TypeError, NotImplementedError) as e:  # the probe cannot run
        log.info("training memory not estimated: %s", e)
        return
    log.info("training memory, worst step: about %s", est.describe())
