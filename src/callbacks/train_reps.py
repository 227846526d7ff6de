"""Train-set representations at the current step, shared by the callbacks that need them."""

from __future__ import annotations

import lightning as L
import numpy as np
import torch

from src.data.packed import PackedSeries
from src.data.series import SeriesSet
from src.models.represent import encode_set
from src.systems.gather import gather_rows


def train_representations(trainer: L.Trainer, pl_module: L.LightningModule) -> np.ndarray:
    """(N_train, L) representations of the standardised train set with the current weights.

    Encoded once per global step however many callbacks ask (eval mode, no grad). Under DDP
    each rank encodes a shard (padded to equal size by repeating indices, as a distributed
    sampler does), the shards are gathered and the duplicates dropped, so every rank holds
    the same table; this is collective: every rank must call it.
    """
    cache = getattr(pl_module, "_train_reps_cache", None)
    if cache is not None and cache[0] == trainer.global_step:
        return cache[1]
    dm = trainer.datamodule
    train: SeriesSet = dm.train_set
    n, world = len(train), trainer.world_size
    if world == 1:
        z = encode_set(pl_module.encoder, train, dm.eval_batch_size)
    else:
        per_rank = -(-n // world)
        shard = (torch.arange(per_rank) * world + trainer.global_rank) % n  # pads by repeating
        mine = train.take(shard.numpy()) if isinstance(train, PackedSeries) else SeriesSet(
            [train.series[i] for i in shard], None, [], train.source)  # packed: read lazily
        part = encode_set(pl_module.encoder, mine, dm.eval_batch_size)
        device = pl_module.device
        index, rows = gather_rows(pl_module, shard.to(device), torch.from_numpy(part).to(device), n)
        if len(index) != n:
            raise RuntimeError(f"gathered {len(index)} of {n} train representations")
        z = np.empty((n, part.shape[1]), dtype=np.float32)
        z[index.cpu().numpy()] = rows.cpu().numpy()
    pl_module._train_reps_cache = (trainer.global_step, z)
    return z
