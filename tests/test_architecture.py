"""The layout of src/ and its import graph (issues 15 and 33).

- The top level of src/ holds only entry points (a module with an `if __name__ ==
  "__main__":` guard), `__init__.py` and the public API (src/api.py).
- No module imports an entry point; the entry points are found from their guards.
- Every package sits in a declared layer and imports only from its own layer and below.
- No circle. Every import counts, those inside functions included: an import placed in a
  function to dodge a circle is still a circle."""

from __future__ import annotations

import ast
from pathlib import Path

from tests.conftest import REPO

# src's packages, lowest first: a package imports only from its own layer and the ones below
# it (docs/architecture.md draws the same list). Entry points and the public API sit on top.
LAYERS: list[set[str]] = [
    {"io", "machine"},     # console lines, atomic files, the project's paths; threads, CPU
    {"data"},              # loaders, series sets, standardisation, packed stores, batches
    {"sampling"},          # the views each method trains on
    {"models"},            # encoders, featurizers, the NN bank, encoding a series set
    {"losses"},            # the methods' loss functions
    {"evaluation"},        # the downstream tasks, the metric schema, figures
    {"systems"},           # LightningModules: encoder + loss + views
    {"callbacks"},         # the bank refresh, clusterability, checkpoints, progress
    {"run"},               # one run: build, check, load, score, its folder and trackers
    {"api"},               # src/api.py, the public API (TSRep): a module at the top of src/
    {"experiments"},       # sweeps, records, searches, reports, the paper's numbers
    {"stream"},            # the streaming encoder and the online monitor
    {"benchmarks"},        # the benchmarks behind `python -m src.bench`
]
PUBLIC_API = {"src", "src.api"}


def layer_of(module: str) -> int:
    """The layer index of a src module; top-level modules (entry points, the public API)
    sit above every package."""
    parts = module.split(".")
    if module == "src.api":  # the public API: above one run, below what uses it
        parts = ["src", "api", "api"]
    if len(parts) == 2 and (REPO / "src" / parts[1]).is_dir():  # a package's __init__
        parts = [*parts, "__init__"]
    if len(parts) <= 2:
        return len(LAYERS)
    for i, layer in enumerate(LAYERS):
        if parts[1] in layer:
            return i
    raise AssertionError(f"{module}: package src.{parts[1]} is in no layer of LAYERS")


def entry_points() -> set[str]:
    """The modules with an `if __name__ == "__main__":` guard at their top level."""
    found = set()
    for name, path in _modules().items():
        for node in ast.parse(path.read_text()).body:
            if (isinstance(node, ast.If) and isinstance(node.test, ast.Compare)
                    and isinstance(node.test.left, ast.Name) and node.test.left.id == "__name__"
                    and any(isinstance(c, ast.Constant) and c.value == "__main__"
                            for c in node.test.comparators)):
                found.add(name)
    return found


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
    assert "src.evaluation.metrics" in graph["src.run.scoring"]  # a top-level import
    # src.evaluation.tasks imports src.evaluation.cluster only inside _clusterability():
    assert "src.evaluation.cluster" in graph["src.evaluation.tasks"]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_entry_points_are_found_from_their_guards():
    found = entry_points()
    documented = {"src.train", "src.evaluate", "src.encode", "src.export", "src.report",
                  "src.bench", "src.records", "src.sweep", "src.doc_tables",
                  "src.data.download", "src.data.pack", "src.data.verify"}
    assert documented <= found
    assert "src.api" not in found and "src.experiments.report" not in found


def test_no_module_imports_an_entry_point():
    graph = import_graph()
    entries = entry_points()
    upward = sorted((m, t) for m, targets in graph.items() for t in targets & entries)
    assert upward == []


def test_the_top_level_holds_only_entry_points_and_the_public_api():
    top = {m for m in _modules() if m.count(".") == 1 and not (REPO / "src" / m[4:]).is_dir()}
    assert top - entry_points() - PUBLIC_API == set(), (
        "a library module at the top of src/: move it into the package of its role "
        "(tests/test_architecture.py LAYERS, docs/architecture.md)")


def test_every_package_imports_only_from_its_layer_and_below():
    graph = import_graph()
    upward = sorted((m, t) for m, targets in graph.items() for t in targets
                    if layer_of(t) > layer_of(m))
    assert upward == []


def test_the_layer_check_sees_an_upward_import():
    assert layer_of("src.data.series") < layer_of("src.models.encoder") < layer_of("src.train")
    assert layer_of("src.io.console") == layer_of("src.machine.threads") == 0
    assert layer_of("src.run") == layer_of("src.run.scoring")
    assert layer_of("src.run.load") < layer_of("src.api") < layer_of("src.stream.replay")


def test_every_model_declares_its_kind_and_offers_what_the_kind_promises():
    from hydra.utils import get_class
    from omegaconf import OmegaConf

    from src.models.kinds import FEATURIZER, KINDS, LEARNED, PREDICTOR, Featurizer, Predictor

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

    from src.models.kinds import FEATURIZER, LEARNED, PREDICTOR, model_kind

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


def test_every_key_value_command_line_has_help(capsys):
    import pytest

    from src import encode, evaluate, export

    for module in (evaluate, encode, export):
        with pytest.raises(SystemExit) as e:
            module.main(["--help"])
        assert e.value.code == 0
        out = capsys.readouterr().out
        assert f"python -m src.{module.__name__.split('.')[-1]} run_dir=" in out


def test_docs_architecture_lists_every_module_in_its_layer():
    """docs/architecture.md's layer table shows the tree as it is: each package row lists
    exactly that package's modules, in the layer LAYERS gives it."""
    import re

    text = (REPO / "docs" / "architecture.md").read_text()
    rows = re.findall(r"^\| (\d+|top) \| `?([\w.]+)`?[^|]*\| ([^|]+) \|$", text, re.M)
    documented: dict[str, tuple[str, set[str]]] = {}
    for layer, package, names in rows:
        documented[package if layer != "top" else "top"] = (
            layer, {n.strip().split(" ")[0].strip("`") for n in names.split(",")})
    mods = _modules()
    top = {m for m in mods if m.count(".") == 1 and mods[m].name != "__init__.py"}
    assert documented["top"][1] == top
    for i, layer in enumerate(LAYERS):
        for package in layer:
            inside = {m.split(".", 2)[2] for m in mods if m.startswith(f"src.{package}.")}
            if not inside:
                continue
            assert documented.get(f"src.{package}") == (str(i), inside), package


def test_every_command_line_answers_help(capsys):
    """Each entry point found from its guard (but src.train, whose --help is Hydra's, and
    the documented `--help` of src.bench's benchmarks) prints its usage and exits 0."""
    import importlib

    import pytest

    for name in sorted(entry_points() - {"src.train"}):
        module = importlib.import_module(name)
        with pytest.raises(SystemExit) as e:
            module.main(["--help"])
        assert e.value.code in (0, None), name
        assert "python -m" in capsys.readouterr().out, name
    for flag in ("--scale", "--busy", "--memory", "--ab", "--svm"):
        with pytest.raises(SystemExit) as e:
            importlib.import_module("src.bench").main([flag, "--help"])
        assert e.value.code == 0, flag
        assert "usage:" in capsys.readouterr().out, flag
