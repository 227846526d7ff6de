"""Speed options that must not change a number: multi-tensor Adam."""

from __future__ import annotations

import pytest
import torch
from hydra.utils import instantiate

from src.models.encoder import CausalCNNEncoder
from tests.conftest import compose_cfg

MODELS = ("tsrep", "tloss", "ts2vec", "tstcc", "incr_vae")


@pytest.mark.parametrize("model", MODELS)
def test_every_trained_model_uses_the_multi_tensor_optimizer(model):
    opt = instantiate(compose_cfg([f"model={model}"]).model.optimizer)
    assert opt.keywords["foreach"] is True


@pytest.mark.parametrize("cls,kwargs", [(torch.optim.Adam, {"lr": 1e-3}),
                                        (torch.optim.AdamW, {"lr": 1e-3, "weight_decay": 0.01}),
                                        (torch.optim.Adam, {"lr": 3e-4, "weight_decay": 3e-4})])
def test_foreach_adam_equals_the_for_loop_adam_bit_for_bit(cls, kwargs):
    """foreach=True changes how Adam is computed, not its values: 5 steps of the TS-Rep
    encoder end with identical weights."""
    weights = []
    for foreach in (False, True):
        torch.manual_seed(0)
        enc = CausalCNNEncoder(3, 8, 3, 16, 10, 3, 0.01)
        opt = cls(enc.parameters(), foreach=foreach, **kwargs)
        g = torch.Generator().manual_seed(1)
        for _ in range(5):
            x = torch.randn(4, 30, 3, generator=g)
            opt.zero_grad()
            enc(x, torch.full((4,), 30)).square().sum().backward()
            opt.step()
        weights.append([p.detach().clone() for p in enc.parameters()])
    assert all(torch.equal(a, b) for a, b in zip(*weights, strict=True))
