"""TS-TCC's losses (Eldele et al. 2021): temporal contrast (InfoNCE of the cross-view
predictions) in both directions plus contextual contrast (NT-Xent); pure functions."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor


def temporal_contrast_loss(preds: Tensor, targets: Tensor) -> Tensor:
    """InfoNCE over the batch: preds, targets (K, B, C) -> ().

    For horizon k and series i, the logits of target z_ik against every prediction p_jk of the
    batch are z_ik . p_jk; the loss is -log softmax_j at j = i, averaged over k and i.
    """
    logits = targets @ preds.transpose(1, 2)  # (K, B, B): [k, i, j] = z_ik . p_jk
    return -torch.diagonal(F.log_softmax(logits, dim=-1), dim1=1, dim2=2).mean()


def nt_xent_loss(z1: Tensor, z2: Tensor, temperature: float) -> Tensor:
    """NT-Xent of two views z1, z2 (B, D) -> (): cosine similarities / temperature, each of
    the 2B rows against the 2B - 1 others, its positive the other view of the same series."""
    z = F.normalize(torch.cat([z1, z2]), dim=-1)
    b = z1.shape[0]
    sim = (z @ z.T) / temperature
    sim = sim.masked_fill(torch.eye(2 * b, dtype=torch.bool, device=z.device), float("-inf"))
    positive = torch.cat([torch.arange(b, 2 * b), torch.arange(b)]).to(z.device)
    return F.cross_entropy(sim, positive)


def tstcc_loss(preds_ws: Tensor, targets_ws: Tensor, preds_sw: Tensor, targets_sw: Tensor,
               proj_w: Tensor, proj_s: Tensor, temperature: float, tc_weight: float,
               cc_weight: float) -> Tensor:
    """tc_weight (TC(weak -> strong) + TC(strong -> weak)) + cc_weight NT-Xent(proj_w, proj_s).

    preds_ws/targets_ws (K, B, C): the weak view's context predicting the strong view's
    features, preds_sw/targets_sw the reverse; proj_w, proj_s (B, D) the projected contexts.
    """
    tc = temporal_contrast_loss(preds_ws, targets_ws) + temporal_contrast_loss(preds_sw, targets_sw)
    return tc_weight * tc + cc_weight * nt_xent_loss(proj_w, proj_s, temperature)
