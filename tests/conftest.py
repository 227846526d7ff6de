"""Shared test fixtures: the real config, small encoders, random ragged series."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "conf"
SHARED_DATA = REPO.parent / "shared" / "data"


def compose_cfg(overrides: list[str] | None = None):
    """Compose the real conf/config.yaml with overrides (no Hydra run)."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="config", overrides=overrides or [])


@pytest.fixture
def small_encoder():
    from src.models.encoder import CausalCNNEncoder

    torch.manual_seed(0)
    return CausalCNNEncoder(in_channels=3, channels=8, depth=4, reduced_size=12, out_dim=5,
                            kernel_size=3, negative_slope=0.01)
