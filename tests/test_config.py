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
    """src/run/config_checks.py RANGES is the one table of numeric limits: each key is a real config key
    (a typo would never be checked), and every numeric TSRep argument sets one of them."""
    from omegaconf import OmegaConf

    from src.api import PARAMS, TYPES
    from src.run.config_checks import _ABSENT, RANGES

    configs = [compose_cfg([f"model={m}"]) for m in MODELS]
    for key in RANGES:
        assert any(OmegaConf.select(c, key, default=_ABSENT) is not _ABSENT
                   for c in configs), key
    assert all(PARAMS[name] in RANGES for name in PARAMS if name not in TYPES)


@pytest.mark.parametrize(("key", "value", "message"), [
    ("model.encoder.negative_slope", -0.1, "must lie in [0, inf] (the LeakyReLU slope)"),
    ("model.sampler.min_frac", "x", "must be a number"),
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
    from src.run.config_checks import ConfigError, check_config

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


EDGES = (-0.1, 0.0, 1e-9, 0.3, 0.5, 1.0 - 1e-9, 1.0, 1.0 + 1e-9, 2.0)


@pytest.mark.parametrize("min_frac", EDGES)
@pytest.mark.parametrize("max_frac", EDGES)
def test_the_sampler_bounds_are_the_checks_bounds(min_frac, max_frac):
    """check_config accepts exactly the crop fractions the TS-Rep sampler accepts, at and
    around the edges 0 and 1 (the check builds the sampler: one definition)."""
    from omegaconf import OmegaConf

    from src.api import TSRep
    from src.run.config_checks import ConfigError, check_config
    from src.sampling.tsrep import TSRepSampler

    try:
        TSRepSampler(min_frac, max_frac)
        sampler_ok = True
    except ValueError:
        sampler_ok = False
    cfg = compose_cfg(["model=tsrep"])
    OmegaConf.update(cfg, "model.sampler.min_frac", min_frac, merge=False)
    OmegaConf.update(cfg, "model.sampler.max_frac", max_frac, merge=False)
    try:
        check_config(cfg)
        check_ok = True
    except ConfigError as e:
        check_ok = False
        assert f"min_frac={min_frac!r}" in str(e) or "exceeds" in str(e)
    assert check_ok == sampler_ok
    try:
        TSRep(min_frac=min_frac, max_frac=max_frac).config()
        api_ok = True
    except ValueError:
        api_ok = False
    assert api_ok == sampler_ok
    assert sampler_ok == (0.0 < min_frac <= max_frac < 1.0)


@pytest.mark.parametrize("model", MODELS)
def test_every_shipped_config_passes_the_key_and_choice_checks(model):
    """check_keys finds no unknown key in any shipped model (and dataset) config: the check
    names only keys the user added."""
    from src.run.config_checks import check_choices, check_keys

    for dataset in DATASETS:
        cfg = compose_cfg([f"model={model}", f"dataset={dataset}",
                           "logger=[tensorboard,csv,mlflow,wandb]"])
        check_keys(cfg)
        check_choices(cfg)


@pytest.mark.parametrize(("override", "message"), [
    ("+model.encoder.foo=1", "model.encoder.foo: not a parameter of "
                             "src.models.encoder.CausalCNNEncoder; model.encoder takes "),
    ("+model.sampler.bar=2", "model.sampler.bar: not a parameter of "
                             "src.sampling.tsrep.TSRepSampler"),
    ("+trainer.foo=1", "trainer.foo: not a parameter of lightning.pytorch.Trainer"),
    ("model.bank.mode=junk", "model.bank.mode='junk': expected one of epoch, online, "
                             "previous_epoch"),
    ("model.bank.search=x", "model.bank.search='x': expected one of torch, faiss"),
    ("model.bank.warmup=x", "model.bank.warmup='x': expected one of paper, reference"),
])
def test_unknown_keys_and_values_are_one_line_errors(override, message):
    from src.run.config_checks import ConfigError, check_config

    with pytest.raises(ConfigError) as info:
        check_config(compose_cfg(["model=tsrep", override]))
    assert str(info.value).startswith(message) and "\n" not in str(info.value)


@pytest.mark.parametrize(("fracs", "shortest", "warned"), [
    ((0.01, 0.02), 20, "ask for crops of 0..0 steps: batches holding it crop 1..1 step(s)"),
    ((0.01, 0.7), 20, "ask for crops of 0..14 steps: batches holding it crop 1..14 step(s)"),
    ((0.3, 0.7), 20, None),
    ((0.3, 0.7), 3, "ask for crops of 0..2 steps: batches holding it crop 1..2 step(s)"),
    ((0.05, 0.1), 20, None),  # int(0.05 x 20) = 1: no clamping
])
def test_crops_clamped_to_one_step_are_warned(fracs, shortest, warned):
    import numpy as np

    from src.data.series import SeriesSet
    from src.run.config_checks import crop_warning
    from src.sampling.tsrep import TSRepSampler

    sampler = TSRepSampler(*fracs)
    train = SeriesSet([np.zeros((40, 2)), np.zeros((shortest, 2))], None, [], source="d.npz",
                      names=["d.npz[0]", "d.npz[1]"])
    message = crop_warning(sampler, train)
    if warned is None:
        assert message is None
        return
    low, high = sampler.positive_length_range(shortest)
    assert f"crop {low}..{high} step(s)" in message and low == 1
    assert message.startswith(f"model.sampler.min_frac={fracs[0]}, max_frac={fracs[1]} on the "
                              f"shortest train series d.npz[1] ({shortest} steps) {warned}")
    assert crop_warning(TSRepSampler(*fracs, positive="inside"), train) is None  # unused


# (target, key): a YAML value that is meant to differ from the Python default, and why
INTENDED = {
    ("src.data.borealtc.load_borealtc", "classes"): "the config lists the five terrains; "
                                                     "Python's None reads them from the folder",
    ("src.experiments.sweep.SweepCallback", "require"): "each experiment names its own keys",
}


def _targets(node, path: str):
    if isinstance(node, dict):
        if "_target_" in node:
            yield path, node
        for k, v in node.items():
            yield from _targets(v, f"{path}.{k}")
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _targets(v, f"{path}[{i}]")


def test_a_yaml_value_and_the_python_default_of_our_targets_agree():
    """docs/architecture.md, "Defaults": where conf/ sets a key of one of our `_target_`s
    that also has a Python default, the two are equal (or the difference is INTENDED)."""
    import inspect

    from hydra.utils import get_object
    from omegaconf import OmegaConf

    differ = []
    for file in sorted(CONF.rglob("*.yaml")):
        tree = OmegaConf.to_container(OmegaConf.load(file), resolve=False)
        for where, node in _targets(tree, file.stem):
            target = str(node["_target_"])
            if not target.startswith("src."):
                continue
            params = inspect.signature(get_object(target)).parameters
            for key, value in node.items():
                p = params.get(key)
                if (key.startswith("_") or p is None or p.default is inspect.Parameter.empty
                        or isinstance(value, str) and value.startswith("${")):
                    continue
                if value != p.default and (target, key) not in INTENDED:
                    differ.append(f"{file.relative_to(CONF)}: {where}.{key} = {value!r}, "
                                  f"Python default {p.default!r}")
    assert differ == []
