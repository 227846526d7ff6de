"""The triplet system of TS-Rep and T-Loss: encoder, pure triplet loss, NN positive bank."""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable

import torch
from torch import Tensor, nn

from src.data.sampling_order import step_generator
from src.models.bank import BANK_MODES, NNBank
from src.models.buckets import encode_bucketed
from src.sampling.views import TripletViews
from src.systems.base import RepresentationSystem
from src.systems.finite_loss import require_finite
from src.systems.gather import gather_rows

log = logging.getLogger(__name__)

WARMUP_RULES = ("paper", "reference")


class TripletSystem(RepresentationSystem):
    """Trains `encoder` on TripletViews with `loss(anchor, positive, negatives)`.

    Nearest-neighbour positive (paper §2.2): from epoch `nn_warmup_epochs` on, with
    probability `nn_p` (one draw per batch, or per sample when `nn_per_sample`), z_pos is
    replaced by its L1 nearest neighbour in the bank, excluding the series itself and the
    rest of the batch; the replacement is a stored, detached vector. bank_mode "epoch": the
    bank holds the train-set representations of the previous epoch end (refreshed by
    BankRefresh); "online": the reference's per-batch write of positive-crop representations.
    All views of a step go through the encoder together, in at most `length_buckets` groups
    of similar length (exact; see src.models.buckets). Under DDP, batch negatives are the
    rank's own by default; `gather_negatives` gathers them from every rank, with gradients.
    """

    data_args = ("n_train",)  # the NN bank holds one row per train series

    def __init__(self, encoder: nn.Module, loss: Callable[[Tensor, Tensor, Tensor], Tensor],
                 optimizer: Callable[..., torch.optim.Optimizer], n_train: int, nn_enabled: bool,
                 nn_p: float, nn_per_sample: bool, nn_warmup_epochs: int, bank_mode: str,
                 bank_chunk_size: int, bank_search: str, length_buckets: int, seed: int,
                 gather_negatives: bool = False, nn_warmup_rule: str = "paper",
                 nn_warmup_steps: int | None = None):
        super().__init__(encoder, loss, optimizer)
        if bank_mode not in BANK_MODES:
            raise ValueError(f"bank mode must be one of {BANK_MODES}; got {bank_mode!r}")
        if nn_warmup_rule not in WARMUP_RULES:
            raise ValueError(f"warm-up rule must be one of {WARMUP_RULES}; got "
                             f"{nn_warmup_rule!r}")
        self.nn_enabled = nn_enabled
        self.nn_p = nn_p
        self.nn_per_sample = nn_per_sample
        self.nn_warmup_epochs = nn_warmup_epochs
        self.bank_mode = bank_mode
        self.length_buckets = length_buckets
        self.gather_negatives = gather_negatives
        self.nn_warmup_rule = nn_warmup_rule
        if nn_warmup_steps is not None and nn_warmup_steps < 0:
            raise ValueError(f"model.bank.warmup_steps must be >= 0 or null; got {nn_warmup_steps}")
        self.nn_warmup_steps = nn_warmup_steps
        self.nn_announced = False
        self.bank = NNBank(n_train, encoder.out_dim, bank_chunk_size, bank_search)
        # previous_epoch: this epoch's positive-crop representations, the bank at its end
        self.staging = (NNBank(n_train, encoder.out_dim, bank_chunk_size, bank_search)
                        if bank_mode == "previous_epoch" else None)
        self.seed = seed

    @property
    def nn_start_epoch(self) -> int:
        """The first (0-based) epoch with the NN positive: warmup_epochs (paper: after that
        many full epochs), or one earlier (reference: its loss gets epochs + 1 >= 30)."""
        return self.nn_warmup_epochs - (self.nn_warmup_rule == "reference")

    def nn_active(self) -> bool:
        """Whether this step may use the NN positive: from global step `nn_warmup_steps` when
        set (for data too large for the epoch-based warm-up), else from `nn_start_epoch`."""
        if not self.nn_enabled:
            return False
        if self.nn_warmup_steps is not None:
            return self.global_step >= self.nn_warmup_steps
        return self.current_epoch >= self.nn_start_epoch

    def nn_start_step(self, steps_per_epoch: int) -> int:
        """The first (0-based) global step of the NN positive."""
        if self.nn_warmup_steps is not None:
            return self.nn_warmup_steps
        return self.nn_start_epoch * steps_per_epoch

    def on_train_start(self) -> None:
        """Warn when the NN positive would never start within trainer.max_steps."""
        if not self.nn_enabled or self._trainer is None:
            return
        per_epoch = int(self.trainer.num_training_batches)
        start, max_steps = self.nn_start_step(per_epoch), int(self.trainer.max_steps)
        if max_steps > 0 and start >= max_steps:
            how = (f"model.bank.warmup_steps={self.nn_warmup_steps}"
                   if self.nn_warmup_steps is not None else
                   f"model.bank.warmup_epochs={self.nn_warmup_epochs} x {per_epoch} steps per "
                   "epoch")
            warnings.warn(f"the nearest-neighbour positive starts at step {start} ({how}), "
                          f"after trainer.max_steps={max_steps}: it will never be used. Set "
                          "model.bank.warmup_steps (e.g. 30 % of max_steps) for data this "
                          "large, or model.bank.enabled=false to say so", stacklevel=1)

    def nearest_positive(self, z_pos: Tensor, index: Tensor) -> tuple[Tensor, Tensor]:
        """Replace a Bernoulli(nn_p) selection of z_pos (B, L) rows by their bank neighbours.

        Returns the new positives (B, L) and a (B,) bool mask of the replaced rows.
        """
        b = z_pos.shape[0]
        generator = step_generator(self.seed, 2, self.global_step, self.global_rank)
        draws = torch.rand(b if self.nn_per_sample else 1, generator=generator)
        pick = (draws < self.nn_p).expand(b)
        if not pick.any():  # a CPU draw: no device sync
            return z_pos, pick.to(z_pos.device)
        pick = pick.to(z_pos.device, non_blocking=True)
        nearest = self.bank.nearest(z_pos, exclude=index)
        pick = pick & (nearest >= 0)
        replacement = self.bank.values[nearest.clamp(min=0)]  # a buffer: no gradient
        return torch.where(pick[:, None], replacement, z_pos), pick

    def compute_loss(self, views: TripletViews) -> tuple[Tensor, Tensor]:
        """Loss of one batch of views and the (B,) mask of NN-replaced positives."""
        z = encode_bucketed(self.encoder, views.x, views.lengths, self.length_buckets,
                            views.host_lengths)
        z_anc, z_pos, z_neg = views.split(z)
        index = views.batch.index
        replaced = torch.zeros(len(index), dtype=torch.bool, device=z.device)
        if self.nn_enabled and self.bank_mode != "epoch":  # online / previous_epoch writes
            target = self.bank if self.staging is None else self.staging
            target.update(*gather_rows(self, index, z_pos.detach(), target.values.shape[0]))
        if self.nn_active():
            if not self.nn_announced:
                self.nn_announced = True
                log.info("nearest-neighbour positive from step %d (epoch %d) on",
                         self.global_step + 1, self.current_epoch)
            z_pos, replaced = self.nearest_positive(z_pos, index)
        if self.gather_negatives and z_neg.ndim == 2 and self.trainer.world_size > 1:
            from src.systems.gather import gather_with_grad

            own = torch.arange(len(z_anc), device=z_anc.device) + self.global_rank * len(z_neg)
            z_neg = gather_with_grad(z_neg)  # (world * B, L), differentiable
            return self.loss(z_anc, z_pos, z_neg, own=own), replaced
        return self.loss(z_anc, z_pos, z_neg), replaced

    def training_step(self, views: TripletViews, batch_idx: int) -> Tensor:
        loss, replaced = self.compute_loss(views)
        index = views.batch.index
        require_finite(loss, self)
        self.log("train/loss", loss, prog_bar=True, batch_size=len(index))
        self.log("train/nn_fraction", replaced.float().mean(), batch_size=len(index))
        return loss

