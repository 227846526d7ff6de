"""Triplet loss of TS-Rep (paper Eq. 1) and T-Loss, a pure function of representations."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def triplet_loss(anchor: Tensor, positive: Tensor, negatives: Tensor,
                 own: Tensor | None = None) -> Tensor:
    """-mean_i log s(a_i.p_i) - mean_i mean_k log s(-a_i.n_ik); plain dot products.

    anchor, positive (B, L). negatives either (M, L): batch negatives, anchor i uses every
    row but its own series' row own[i] (default own[i] = i, M = B; rows gathered from other
    ranks make M > B), averaged over M - 1 as the reference does (the paper writes a sum);
    or (B, K, L): K negatives per anchor (T-Loss).
    """
    pos_term = -F.logsigmoid((anchor * positive).sum(-1)).mean()
    if negatives.ndim == 2:
        b, m = anchor.shape[0], negatives.shape[0]
        if m < 2:
            raise ValueError("batch negatives need at least 2 series")
        own = torch.arange(b, device=anchor.device) if own is None else own
        logits = anchor @ negatives.T  # (B, M): a_i . n_j
        others = torch.ones(b, m, dtype=torch.bool, device=anchor.device)
        others[torch.arange(b, device=anchor.device), own] = False
        neg_term = -(F.logsigmoid(-logits) * others).sum(-1) / (m - 1)
    else:
        neg_term = -F.logsigmoid(-torch.einsum("bl,bkl->bk", anchor, negatives)).mean(-1)
    return pos_term + neg_term.mean()
