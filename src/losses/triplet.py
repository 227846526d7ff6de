"""Triplet loss of TS-Rep (paper Eq. 1) and T-Loss, a pure function of representations."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def triplet_loss(anchor: Tensor, positive: Tensor, negatives: Tensor) -> Tensor:
    """-mean_i log s(a_i.p_i) - mean_i mean_k log s(-a_i.n_ik); plain dot products.

    anchor, positive (B, L). negatives either (B, L): batch negatives, anchor i uses the
    rows j != i (the reference averages over B-1; the paper writes a sum), or (B, K, L):
    K negatives per anchor (T-Loss).
    """
    pos_term = -F.logsigmoid((anchor * positive).sum(-1)).mean()
    if negatives.ndim == 2:
        b = anchor.shape[0]
        if b < 2:
            raise ValueError("batch negatives need at least 2 anchors")
        logits = anchor @ negatives.T  # (B, B): a_i . n_j
        off_diag = ~torch.eye(b, dtype=torch.bool, device=anchor.device)
        neg_term = -(F.logsigmoid(-logits) * off_diag).sum(-1) / (b - 1)
    else:
        neg_term = -F.logsigmoid(-torch.einsum("bl,bkl->bk", anchor, negatives)).mean(-1)
    return pos_term + neg_term.mean()
