"""Every dataset and model config composes and instantiates."""

from __future__ import annotations

import pytest
from hydra.utils import instantiate

from tests.conftest import CONF, compose_cfg

DATASETS = sorted(p.stem for p in (CONF / "dataset").glob("*.yaml"))
MODELS = sorted(p.stem for p in (CONF / "model").glob("*.yaml"))
BUNDLED = {"basicmotions": (40, 40, 6, 4), "japanesevowels": (270, 370, 12, 9)}


@pytest.mark.parametrize("name", DATASETS)
def test_dataset_config_composes_and_instantiates(name):
    cfg = compose_cfg([f"dataset={name}"])
    assert cfg.dataset.name
    assert cfg.dataset.batch_size >= 1
    assert set(cfg.dataset.eval) >= {"nominal_class", "classify", "cv10"}
    loader = instantiate(cfg.dataset.loader)
    assert callable(loader)
    if name in BUNDLED:
        splits = loader()
        n_train, n_test, channels, classes = BUNDLED[name]
        assert (len(splits.train), len(splits.test)) == (n_train, n_test)
        assert splits.train.n_channels == channels and splits.train.n_classes == classes
        assert cfg.dataset.eval.nominal_class in splits.train.class_names


@pytest.mark.parametrize("name", MODELS)
def test_model_config_composes_and_instantiates(name):
    import torch

    cfg = compose_cfg([f"model={name}"])
    assert cfg.model.name == name
    if cfg.model.get("system") is None:
        assert cfg.model.get("featurizer") is not None
        instantiate(cfg.model.featurizer)
        return
    encoder = instantiate(cfg.model.encoder)(in_channels=3)
    factory = instantiate(cfg.model.system)
    data = {"n_train": 10}
    system = factory(encoder=encoder, loss=instantiate(cfg.model.loss),
                     optimizer=instantiate(cfg.model.optimizer),
                     **{k: data[k] for k in factory.func.data_args})
    z = system(torch.randn(2, 50, 3), torch.tensor([50, 20]))
    assert z.shape == (2, cfg.model.encoder.out_dim)
    assert isinstance(system.configure_optimizers(), torch.optim.Optimizer)


def test_tsrep_defaults_are_the_papers():
    m = compose_cfg().model
    assert (m.encoder.channels, m.encoder.depth, m.encoder.kernel_size) == (40, 10, 3)
    assert (m.encoder.reduced_size, m.encoder.out_dim, m.encoder.negative_slope) == (80, 100, 0.01)
    assert (m.sampler.min_frac, m.sampler.max_frac) == (0.3, 0.7)
    assert (m.bank.p, m.bank.warmup_epochs, m.bank.mode, m.bank.per_sample) == (0.6, 30, "online", False)
    assert m.optimizer.lr == 1e-3 and list(m.optimizer.betas) == [0.9, 0.999]
    assert compose_cfg().trainer.max_steps == 2000


def test_every_range_key_exists_in_some_config_and_the_api_shares_the_ranges():
    """src/checks.py RANGES is the one table of numeric limits: each key is a real config key
    (a typo would never be checked), and every numeric TSRep argument sets one of them."""
    from omegaconf import OmegaConf

    from src.api import PARAMS, TYPES
    from src.checks import _ABSENT, RANGES

    configs = [compose_cfg([f"model={m}"]) for m in MODELS]
    for key in RANGES:
        assert any(OmegaConf.select(c, key, default=_ABSENT) is not _ABSENT
                   for c in configs), key
    assert all(PARAMS[name] in RANGES for name in PARAMS if name not in TYPES)


@pytest.mark.parametrize(("key", "value", "message"), [
    ("model.encoder.negative_slope", -0.1, "must lie in [0, inf] (the LeakyReLU slope)"),
    ("model.sampler.min_frac", 0.0, "must lie in (0, 1]"),
    ("model.bank.p", 1.5, "must lie in [0, 1]"),
    ("model.optimizer.lr", 0.0, "must lie in (0, inf]"),
    ("model.encoder.depth", 2.0, "must be an integer"),
    ("seed", True, "must be an integer"),
    ("model.optimizer.lr", float("nan"), "must be finite"),
    ("model.bank.p", float("inf"), "must be finite"),
    ("threads", None, None),
    ("model.bank.warmup_steps", None, None),
])
def test_check_config_refuses_out_of_range_values(key, value, message):
    import re

    from omegaconf import OmegaConf

    from src.api import PARAMS, TSRep
    from src.checks import ConfigError, check_config

    cfg = compose_cfg(["model=tsrep"])
    OmegaConf.update(cfg, key, value, merge=False)
    if message is None:
        check_config(cfg)
        return
    with pytest.raises(ConfigError) as info:
        check_config(cfg)
    assert str(info.value).startswith(f"{key}={value!r}: {message}")
    api_name = {v: k for k, v in PARAMS.items()}
    if key in api_name:  # the API refuses the same value with the same words
        with pytest.raises(ValueError, match=re.escape(message)):
            TSRep(**{api_name[key]: value}).config()
