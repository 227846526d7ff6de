"""The import graph of src/: no circle, and no module imports an entry point (issue 15).

Every import counts, those inside functions included: an import placed in a function to
dodge a circle is still a circle."""

from __future__ import annotations

import ast
from pathlib import Path

from tests.conftest import REPO, train_cli

# The command-line entry points: they sit on top and only import downwards.
ENTRY_POINTS = {"src.train", "src.evaluate", "src.encode", "src.export", "src.report",
                "src.bench", "src.bench_ab", "src.data.download", "src.doc_tables"}


def _modules() -> dict[str, Path]:
    mods = {}
    for path in sorted((REPO / "src").rglob("*.py")):
        parts = path.relative_to(REPO).with_suffix("").parts
        mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return mods


def import_graph() -> dict[str, set[str]]:
    """{module: the src modules it imports anywhere in its file}."""
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                graph[name] |= {a.name for a in node.names if a.name in mods}
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    kept = package.split(".")[:len(package.split(".")) - node.level + 1]
                    base = ".".join(kept + ([base] if base else []))
                for alias in node.names:
                    target = f"{base}.{alias.name}"
                    if target in mods or base in mods:
                        graph[name].add(target if target in mods else base)
        graph[name].discard(name)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_import_graph_has_no_circle():
    assert _cycles(import_graph()) == []


def test_the_graph_walk_sees_imports_inside_functions():
    graph = import_graph()
    assert "src.sweep" in graph["src.scoring"]  # a top-level import
    # src.evaluation.tasks imports src.evaluation.cluster only inside _evaluate():
    assert "src.evaluation.cluster" in graph["src.evaluation.tasks"]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_module_imports_an_entry_point():
    graph = import_graph()
    assert ENTRY_POINTS <= set(graph)
    upward = sorted((m, t) for m, targets in graph.items() for t in targets & ENTRY_POINTS
                    if m not in ENTRY_POINTS)
    assert upward == []


def test_every_model_declares_its_kind_and_offers_what_the_kind_promises():
    from hydra.utils import get_class
    from omegaconf import OmegaConf

    from src.kinds import FEATURIZER, KINDS, LEARNED, PREDICTOR, Featurizer, Predictor

    kinds = {}
    for path in sorted((REPO / "conf" / "model").glob("*.yaml")):
        cfg = OmegaConf.load(path)
        kinds[cfg.name] = cfg.get("kind")
        assert cfg.get("kind") in KINDS, path
        if cfg.kind == LEARNED:
            assert "system" in cfg and "featurizer" not in cfg, path
        else:
            cls = get_class(cfg.featurizer._target_)
            protocol = {FEATURIZER: Featurizer, PREDICTOR: Predictor}[cfg.kind]
            missing = [m for m in ("fit", "transform", "predict", "clone")
                       if hasattr(protocol, m) and not hasattr(cls, m)]
            assert missing == [], (path, missing)
    assert kinds["dtw_knn"] == PREDICTOR and kinds["raw"] == kinds["minirocket"] == FEATURIZER
    assert {kinds[m] for m in ("tsrep", "tloss", "ts2vec", "tstcc", "incr_vae")} == {LEARNED}


def test_run_configs_without_a_kind_keep_their_old_meaning():
    from omegaconf import OmegaConf

    from src.kinds import FEATURIZER, LEARNED, PREDICTOR, model_kind

    def old(model: dict) -> str:
        return model_kind(OmegaConf.create({"model": model}))

    assert old({"name": "tsrep", "system": {}}) == LEARNED
    assert old({"name": "raw", "featurizer": {"_target_": "x"}}) == FEATURIZER
    assert old({"name": "dtw_knn", "featurizer": {"_target_": "x"}}) == PREDICTOR


def test_every_encoder_meets_the_encoder_contract():
    import torch
    from hydra.utils import instantiate

    from src.models.contracts import Encoder, PerStepEncoder
    from tests.conftest import compose_cfg

    per_step = {}
    for model in ("tsrep", "tloss", "ts2vec", "tstcc", "incr_vae"):
        cfg = compose_cfg([f"model={model}"])
        encoder = instantiate(cfg.model.encoder)(in_channels=3)
        assert isinstance(encoder, Encoder), model
        z = encoder(torch.randn(2, 40, 3), torch.tensor([40, 25]))
        assert (encoder.in_channels, z.shape) == (3, (2, cfg.model.encoder.out_dim)), model
        per_step[model] = isinstance(encoder, PerStepEncoder)
    assert per_step == {"tsrep": True, "tloss": True, "ts2vec": True, "tstcc": False,
                        "incr_vae": False}


NEW_METHOD = '''
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from src.data.batch import SeriesBatch
from src.systems.base import RepresentationSystem


def ntxent(z1: Tensor, z2: Tensor, temperature: float) -> Tensor:
    z = F.normalize(torch.cat([z1, z2]), dim=1)
    sim = z @ z.T / temperature
    sim.fill_diagonal_(float("-inf"))
    b = len(z1)
    return F.cross_entropy(sim, torch.cat([torch.arange(b, 2 * b), torch.arange(b)]))


@dataclass
class JitterPair:
    x1: Tensor
    x2: Tensor
    lengths: Tensor
    batch: SeriesBatch


class JitterSampler:
    def __init__(self, sigma: float):
        self.sigma = sigma

    def __call__(self, batch, generator, pool):
        mask = (torch.arange(batch.x.shape[1])[None, :] < batch.lengths[:, None])[..., None]
        noise = [torch.randn(batch.x.shape, generator=generator) * self.sigma for _ in "ab"]
        return JitterPair(batch.x + noise[0] * mask, batch.x + noise[1] * mask, batch.lengths,
                          batch)


class NTXentSystem(RepresentationSystem):
    def compute_loss(self, views):
        return self.loss(self.encoder(views.x1, views.lengths),
                         self.encoder(views.x2, views.lengths))
'''

NEW_CONFIG = """
defaults:
  - encoder: causal_cnn
  - _self_
name: ntxent
kind: learned
sampler: {_target_: newmethod.JitterSampler, sigma: 0.1}
loss: {_target_: newmethod.ntxent, _partial_: true, temperature: 0.1}
optimizer: {_target_: torch.optim.Adam, _partial_: true, lr: 1.0e-3}
system: {_target_: newmethod.NTXentSystem, _partial_: true}
"""


def test_a_new_method_is_its_loss_views_system_and_config(tmp_path, monkeypatch):
    """docs/architecture.md's worked example, for real: a method written outside src/ and
    conf/ (its module on PYTHONPATH, its config on Hydra's search path) trains, checkpoints
    and is scored by the unchanged src.train."""
    import json

    (tmp_path / "newmethod.py").write_text(NEW_METHOD)
    (tmp_path / "conf" / "model").mkdir(parents=True)
    (tmp_path / "conf" / "model" / "ntxent.yaml").write_text(NEW_CONFIG)
    run = tmp_path / "run"
    monkeypatch.syspath_prepend(str(tmp_path))  # newmethod.py importable, as by PYTHONPATH
    res = train_cli(
        f"hydra.searchpath=[file://{tmp_path / 'conf'}]",
        "model=ntxent", "trainer.max_steps=4", "model.encoder.channels=8",
        "model.encoder.depth=2", "model.encoder.reduced_size=8", "model.encoder.out_dim=4",
        "dataset.batch_size=8", "threads=1", "callbacks.clusterability=null",
        "eval.plots=false", f"hydra.run.dir={run}")
    assert res.returncode == 0, res.stderr[-3000:]
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["model"] == "ntxent" and metrics["steps"] == 4
    assert {"cluster/nmi", "anomaly/auroc", "classify/acc"} <= set(metrics)
    assert (run / "checkpoints" / "last.ckpt").is_file()


def test_every_key_value_command_line_has_help(capsys):
    import pytest

    from src import encode, evaluate, export

    for module in (evaluate, encode, export):
        with pytest.raises(SystemExit) as e:
            module.main(["--help"])
        assert e.value.code == 0
        out = capsys.readouterr().out
        assert f"python -m src.{module.__name__.split('.')[-1]} run_dir=" in out
