"""Bad-input rows of issue 31: records_config (tests/test_bad_input.py runs them)."""

from __future__ import annotations

from tests.bad_input.kit import Case

CASES: list[Case] = []

# ---- config, export, api
# Rows cfg-*, exp-*, api-31-*, svm-*: config values refused by their own definitions (the
# sampler's bounds, the classes' parameters, the accepted choices), crops clamped to 1 step
# warned about, an unwritable MLflow store, a checkpoint of another encoder size, the
# TorchScript export's gradients and lengths, text numbers and bad paths in the API, a C of
# the SVM grid that cannot be fitted.


def _cfg_untrained(ctx, _) -> None:
    written = [p.name for p in ctx.run_dir.glob("*") if not p.name.startswith(".")]
    assert written == [], f"a refused config wrote {written}"


def _cfg_trained(ctx, _) -> None:
    from tests.bad_input.kit import _metrics

    m = _metrics(ctx)
    assert m["steps"] == 4 and 0.0 <= m["classify/acc"] <= 1.0


def _cfg_unwritable_store(ctx):
    from tests.bad_input.kit import npz_run

    (ctx.tmp / "plain").write_text("x")
    return npz_run(ctx, "logger=mlflow", "eval.after_train=false",
                   f"logger.mlflow.tracking_uri=sqlite:///{ctx.tmp / 'plain' / 'mlflow.db'}")


def _cfg_store_untouched(ctx, _) -> None:
    assert (ctx.tmp / "plain").read_text() == "x"
    assert not (ctx.run_dir / "checkpoints" / "last.ckpt").exists()


def _cfg_resize(ctx, key: str, old: int, new: int):
    """The finished run's config with model.encoder.<key> changed: its checkpoint is then
    one of another encoder size. Returns the run folder (metrics.json kept aside)."""
    from omegaconf import OmegaConf

    for path in (ctx.run / "run_config.yaml", ctx.run / ".hydra" / "config.yaml"):
        if path.exists():
            cfg = OmegaConf.load(path)
            assert cfg.model.encoder[key] == old
            cfg.model.encoder[key] = new
            OmegaConf.save(cfg, path)
    ctx.kept = (ctx.run / "metrics.json").read_text()
    return ctx.run


def _cfg_run_unchanged(ctx, _) -> None:
    assert (ctx.run / "metrics.json").read_text() == ctx.kept
    assert not (ctx.tmp / "z.npy").exists()


def _exp_script(ctx):
    """The finished run exported by src.export to e.pt; (module, x (3, 30, 6) float32)."""
    import numpy as np
    import torch

    from src.export import main

    out = ctx.tmp / "e.pt"
    main([f"run_dir={ctx.run}", f"output={out}"])
    x = np.random.default_rng(0).normal(size=(3, 30, 6)).astype(np.float32)
    return torch.jit.load(str(out)), x


def _exp_documented(ctx):
    """docs/usage_python.md's lines verbatim, then .numpy(): z and the API's encoding."""
    import numpy as np
    import torch

    def go():
        _, x = _exp_script(ctx)
        lengths = [30, 12, 1]
        x[1, 12:] = 0.0
        x[2, 1:] = 0.0
        m = torch.jit.load(str(ctx.tmp / "e.pt")); z = m(torch.from_numpy(x), torch.tensor(lengths))  # noqa: E702
        return z.numpy(), [x[0], x[1, :12], x[2, :1]], np

    return go


def _exp_documented_right(ctx, result) -> None:
    from tests.bad_input.kit import _from_run

    z, series, np = result
    assert z.shape == (3, 4) and np.isfinite(z).all()
    np.testing.assert_allclose(z, _from_run(ctx.ckpt).transform(series), atol=1e-5)


def _exp_refused(ctx, lengths: list[int]):
    """The exported module called with `lengths`: the error's message (its last line: a
    TorchScript error carries the TorchScript call stack above it)."""
    import torch

    def go():
        m, x = _exp_script(ctx)
        try:
            z = m(torch.from_numpy(x), torch.tensor(lengths))
        except torch.jit.Error as e:  # not a RuntimeError subclass; its last line is
            return str(e).strip().splitlines()[-1]
        raise AssertionError(f"lengths {lengths} accepted: {z}")

    return go


def _exp_says(*fragments: str):
    def check(ctx, message) -> None:
        for fragment in fragments:
            assert fragment in message, message
    return check


def _exp_onnx(ctx):
    """The run exported to ONNX, run by onnx's reference evaluator on lengths 30, 0, 31 and
    on 30, 12, 1 (valid): (bad rows, valid rows, TorchScript's valid rows)."""
    import numpy as np
    import torch
    from onnx.reference import ReferenceEvaluator

    from src.export import main

    def go():
        m, x = _exp_script(ctx)
        out = ctx.tmp / "e.onnx"
        main([f"run_dir={ctx.run}", f"output={out}"])
        rt = ReferenceEvaluator(str(out))
        with np.errstate(invalid="ignore"):
            bad = rt.run(None, {"x": x, "lengths": np.array([30, 0, 31])})[0]
        good = rt.run(None, {"x": x, "lengths": np.array([30, 12, 1])})[0]
        return bad, good, m(torch.from_numpy(x), torch.tensor([30, 12, 1])).numpy()

    return go


def _exp_onnx_nan_rows(ctx, result) -> None:
    import numpy as np

    bad, good, script = result
    assert np.isfinite(bad[0]).all() and np.isnan(bad[1:]).all()  # rows of length 0 and T+1
    np.testing.assert_allclose(good, script, atol=1e-5)
    np.testing.assert_allclose(bad[0], script[0], atol=1e-5)


def _api_save(ctx, where: str):
    from tests.bad_input.kit import _from_run

    model = _from_run(ctx.ckpt)
    if where == "under-file":
        (ctx.tmp / "plain").write_text("x")
        return lambda: model.save(ctx.tmp / "plain" / "m.pt")
    (ctx.tmp / "out").mkdir()
    return lambda: model.save(ctx.tmp / "out")


def _api_nothing_written(ctx, _) -> None:
    plain, out = ctx.tmp / "plain", ctx.tmp / "out"
    assert (plain.read_text() == "x") if plain.exists() else list(out.iterdir()) == []


def _api_resized_save(ctx):
    """A TSRep.save file of the run whose model_config says channels 16 (the weights: 8)."""
    import torch

    from tests.bad_input.kit import _from_run, _load

    path = _from_run(ctx.ckpt).save(ctx.tmp / "m.pt")
    state = torch.load(path, weights_only=True)
    state["model_config"]["encoder"]["channels"] = 16
    torch.save(state, path)
    return lambda: _load(path)


def _svm_reps(seed: int, n: int = 60):
    """Representations on which C = inf cannot be fitted (tests/conftest.py svm_near_pairs)."""
    from tests.conftest import svm_near_pairs

    return svm_near_pairs(seed, n)


def _svm_grid(ctx, kernel: str):
    from src.evaluation.tasks import evaluate_representations

    def go():
        (z, y), (zt, yt) = _svm_reps(1), _svm_reps(11)
        notes: dict[str, str] = {}
        skipped: dict[str, str] = {}
        metrics = evaluate_representations(
            z, y, zt, yt, ["a", "b"], {"nominal_class": None, "classify": True, "cv10": False},
            seed=0, skipped=skipped, notes=notes, plots=False, svm_kernel=kernel)
        return metrics, notes, skipped, (z, y, zt, yt)

    return go


def _svm_grid_right(ctx, result) -> None:
    """classify/acc is there and is what GridSearchCV(SVC, C_GRID, cv=StratifiedKFold(5))
    gives (its error_score=nan ranks the failing C last, as the reference's protocol); C = inf
    really fails on these representations; metric_notes names the skipped C."""
    import warnings

    import numpy as np
    from sklearn.model_selection import GridSearchCV, StratifiedKFold
    from sklearn.svm import SVC

    from src.evaluation.classify import C_GRID, MAX_ITER, NOT_FINITE

    metrics, notes, skipped, (z, y, zt, yt) = result
    assert "classify/acc" in metrics and "classify/acc" not in skipped, skipped
    failures = 0
    for fit, _ in StratifiedKFold(5).split(z, y):
        try:
            SVC(C=np.inf, gamma="scale", max_iter=MAX_ITER).fit(z[fit], y[fit])
        except ValueError as e:
            failures += NOT_FINITE in str(e)
    assert failures >= 1 and np.abs(z).max() < 5
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        grid = GridSearchCV(SVC(kernel="rbf", gamma="scale", max_iter=MAX_ITER),
                            {"C": list(C_GRID)}, cv=StratifiedKFold(5)).fit(z, y)
    assert np.isnan(grid.cv_results_["mean_test_score"][-1])  # C = inf failed there too
    assert metrics["classify/acc"] == grid.score(zt, yt)
    assert "C in [inf] skipped" in notes.get("classify/acc", ""), notes
    assert f"chosen among the rest: C {float(grid.best_params_['C'])}" in notes["classify/acc"]


def _cfg_rows() -> list[Case]:
    import pytest

    from tests.bad_input.kit import _checkpoint_error, _enc, _tsrep, _x, api, npz_run

    try:
        import mlflow  # noqa: F401
        no_mlflow = False
    except ImportError:
        no_mlflow = True
    try:
        import onnx  # noqa: F401
        import onnxscript  # noqa: F401
        no_onnx = False
    except ImportError:
        no_onnx = True
    refused = "TSRepSampler refuses it: need 0 < min_frac <= max_frac < 1"
    return [
        Case("cfg-sampler-max-frac-one", "train",
             lambda c: npz_run(c, "model.sampler.max_frac=1.0"),
             (f"model.sampler (min_frac=0.3, max_frac=1.0): {refused}; got 0.3, 1.0",),
             check=_cfg_untrained),
        Case("cfg-sampler-max-frac-just-below-one", "train",
             lambda c: npz_run(c, "model.sampler.max_frac=0.999"), raises=None,
             check=_cfg_trained),
        Case("cfg-sampler-min-frac-zero", "train",
             lambda c: npz_run(c, "model.sampler.min_frac=0.0"),
             (f"model.sampler (min_frac=0.0, max_frac=0.7): {refused}",), check=_cfg_untrained),
        Case("cfg-api-max-frac-one", "api", api(lambda c: _tsrep(max_frac=1.0).fit(_x())),
             (f"TSRep(max_frac=1.0): model.sampler (min_frac=0.3, max_frac=1.0): {refused}",),
             raises=ValueError),
        Case("cfg-crops-clamped-to-one-step", "train", lambda c: npz_run(
            c, "model.sampler.min_frac=0.01", "model.sampler.max_frac=0.02"), raises=None,
             warns="model.sampler.min_frac=0.01, max_frac=0.02 on the shortest train series "
                   "d.npz[", check=_cfg_trained),
        Case("cfg-encoder-unknown-key", "train", lambda c: npz_run(c, "+model.encoder.foo=1"),
             ("model.encoder.foo: not a parameter of src.models.encoder.CausalCNNEncoder; "
              "model.encoder takes in_channels, channels, depth, reduced_size, out_dim, "
              "kernel_size, negative_slope",), check=_cfg_untrained),
        Case("cfg-bank-mode-junk", "train", lambda c: npz_run(c, "model.bank.mode=junk"),
             ("model.bank.mode='junk': expected one of epoch, online, previous_epoch",),
             check=_cfg_untrained),
        Case("cfg-mlflow-store-unwritable", "train", _cfg_unwritable_store,
             ("logger.mlflow.tracking_uri=sqlite:///", "cannot write the MLflow store in",
              "plain is a file, not a folder"), check=_cfg_store_untouched,
             marks=(pytest.mark.skipif(no_mlflow, reason="mlflow is not installed"),)),
        Case("cfg-checkpoint-other-encoder-size-evaluate", "evaluate",
             lambda c: [f"run_dir={_cfg_resize(c, 'channels', 8, 16)}"],
             ("last.ckpt: the encoder weights do not fit the run's model.encoder config "
              "(channels 16 in the run config, 8 in the checkpoint)", "weights differ in shape",
              "network.0.conv1.conv.bias: [8] in the checkpoint, [16] for the run config"),
             forbid=("size mismatch",), check=_cfg_run_unchanged),
        Case("cfg-checkpoint-other-encoder-size-encode", "encode",
             lambda c: (_cfg_resize(c, "depth", 3, 5), _enc(c))[1],
             ("last.ckpt: the encoder weights do not fit the run's model.encoder config "
              "(depth 5 in the run config, 3 in the checkpoint)", "missing, e.g. network.4."),
             forbid=("size mismatch",), check=_cfg_run_unchanged),
        Case("api-31-load-save-file-of-another-size", "api", _api_resized_save,
             ("m.pt: the encoder weights do not fit", "channels 16 in the run config, 8 in "
              "the checkpoint"), raises=_checkpoint_error()),
        Case("exp-torchscript-documented-usage", "api", _exp_documented, raises=None,
             check=_exp_documented_right),
        Case("exp-torchscript-length-zero", "api", lambda c: _exp_refused(c, [30, 0, 1]),
             raises=None, check=_exp_says("lengths[1] = 0: each length must lie in [1, T] = "
                                          "[1, 30]")),
        Case("exp-torchscript-length-above-t", "api", lambda c: _exp_refused(c, [31, 5, 1]),
             raises=None, check=_exp_says("lengths[0] = 31: each length must lie in [1, T] "
                                          "= [1, 30]")),
        Case("exp-onnx-bad-lengths-give-nan-rows", "api", _exp_onnx, raises=None,
             check=_exp_onnx_nan_rows,
             marks=(pytest.mark.skipif(no_onnx, reason="onnx/onnxscript not installed"),)),
        Case("api-31-numeric-strings", "api", api(lambda c: _tsrep().fit(_x().astype(str))),
             ("X is not numeric: it holds text ('0.12573022", "dtype <U32",
              "as by the npz loader"), raises=ValueError),
        Case("api-31-numeric-strings-in-a-list", "api",
             api(lambda c: _tsrep().fit([_x()[0], _x()[1].astype(str)])),
             ("X[1] is not numeric: it holds text",), raises=ValueError),
        Case("api-31-save-under-a-file", "api", lambda c: _api_save(c, "under-file"),
             ("plain/m.pt'): ", "plain is a file, not a folder"), raises=ValueError,
             check=_api_nothing_written),
        Case("api-31-save-onto-a-folder", "api", lambda c: _api_save(c, "folder"),
             ("out is a folder; name a file in it, e.g. ", "out/tsrep.pt"), raises=ValueError,
             check=_api_nothing_written),
        Case("svm-grid-c-inf-unfittable-precomputed", "api", lambda c: _svm_grid(c, "precomputed"),
             raises=None, check=_svm_grid_right),
        Case("svm-grid-c-inf-unfittable-libsvm", "api", lambda c: _svm_grid(c, "libsvm"),
             raises=None, check=_svm_grid_right),
    ]


CASES += _cfg_rows()
# ---- end config, export, api

# ---- records and report
# Rows rec-*: the data a run read is part of its record (src.experiments.records.data_identity) and
# src.experiments.report keeps different data in different rows; a runs.jsonl never hides the run
# folders beside it; an unreadable metrics.json is named, never a row.

_REC_PAIR: dict[str, object] = {}


def _rec_pair(ctx):
    """ctx.tmp/pair: sweep/{a,b}/seed0, two tiny dataset=npz runs with seed 0 on a.npz and
    b.npz (other numbers, same shape: same file size), each with the .hydra/overrides.yaml
    Hydra writes (the data paths are not in a configuration). Trained once per session."""
    import shutil

    import numpy as np
    import yaml

    from src.train import run
    from tests.bad_input.kit import TINY
    from tests.conftest import compose_cfg

    if "base" not in _REC_PAIR:
        base = ctx.request.getfixturevalue("tmp_path_factory").mktemp("rec_pair")
        for name, seed in (("a", 0), ("b", 1)):
            path = base / "data" / f"{name}.npz"
            path.parent.mkdir(exist_ok=True)
            np.savez(path, data=np.random.default_rng(seed).normal(size=(12, 20, 2)),
                     labels=np.array(list("aabbcc" * 2)))
            overrides = ["dataset=npz", f"dataset.path={path}", *TINY]
            run_dir = base / "sweep" / name / "seed0"
            run(compose_cfg(["paths.output_dir=unused", *overrides]), run_dir)
            (run_dir / ".hydra").mkdir()
            (run_dir / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
        _REC_PAIR["base"] = base
    shutil.copytree(_REC_PAIR["base"], ctx.tmp / "pair")
    return ctx.tmp / "pair"


def _rec_metrics(run_dir):
    import json

    return json.loads((run_dir / "metrics.json").read_text())


def _rec_table(folder):
    import pandas as pd

    return pd.read_csv(folder / "report.csv")


def _rec_row_is_its_run(row, metrics) -> None:
    """A report.csv row of one run: every `<metric> mean` is that run's number, n = 1."""
    import math

    for column in [c for c in row.index if c.endswith(" mean")]:
        metric = column.removesuffix(" mean")
        value = metrics.get(metric)
        if isinstance(value, (int, float)) and math.isfinite(value):
            assert math.isclose(row[column], value, rel_tol=1e-9), (metric, row[column], value)
            assert row[f"{metric} n"] == 1


def _rec_two_rows(ctx, _) -> None:
    folder = ctx.tmp / "pair" / "sweep"
    table = _rec_table(folder)
    assert list(table["runs"]) == [1, 1], table
    assert sorted(table["dataset"]) == ["npz (a.npz)", "npz (b.npz)"]
    assert "classify/acc mean" in table.columns
    for name in "ab":
        (row,) = [r for _, r in table.iterrows() if r["dataset"] == f"npz ({name}.npz)"]
        _rec_row_is_its_run(row, _rec_metrics(folder / name / "seed0"))
    assert "more than once" not in (folder / "report.md").read_text()


def _rec_moved(ctx):
    """The pair, plus run a's copy as seed 1 (classify/acc 0.25) on a copy of a.npz at
    another path (another machine): the same bytes, so the same data as run a."""
    import json
    import shutil

    import yaml
    from omegaconf import OmegaConf

    pair = _rec_pair(ctx)
    moved = ctx.tmp / "elsewhere" / "a_copy.npz"
    moved.parent.mkdir()
    shutil.copy(pair / "data" / "a.npz", moved)
    a2 = pair / "sweep" / "a2" / "seed1"
    shutil.copytree(pair / "sweep" / "a" / "seed0", a2)
    cfg = OmegaConf.load(a2 / "run_config.yaml")
    cfg.dataset.path, cfg.seed = str(moved), 1
    OmegaConf.save(cfg, a2 / "run_config.yaml")
    overrides = [f"dataset.path={moved}" if o.startswith("dataset.path=") else o
                 for o in yaml.safe_load((a2 / ".hydra" / "overrides.yaml").read_text())]
    (a2 / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump([*overrides, "seed=1"]))
    m = _rec_metrics(a2)
    m.update(seed=1, **{"classify/acc": 0.25})
    (a2 / "metrics.json").write_text(json.dumps(m))
    return [str(pair / "sweep")]


def _rec_moved_pooled(ctx, _) -> None:
    import math

    folder = ctx.tmp / "pair" / "sweep"
    table = _rec_table(folder)
    assert sorted(table["runs"]) == [1, 2]
    assert sorted(table["dataset"]) == ["npz (a.npz)", "npz (b.npz)"]
    assert "stands for 2 different data" in (folder / "report.md").read_text()  # not 3
    a = _rec_metrics(folder / "a" / "seed0")["classify/acc"]
    two = table[table["runs"] == 2].iloc[0]
    assert math.isclose(two["classify/acc mean"], (a + 0.25) / 2) and two["classify/acc n"] == 2


def _rec_export(ctx):
    from src.experiments import records, report

    def go():
        pair = _rec_pair(ctx)
        root = ctx.tmp / "results"
        first = records.export(pair / "sweep", "two", root)
        again = records.export(pair / "sweep", "two", root)
        rows = report.report(root / "two")
        return first, again, rows

    return go


def _rec_exported(ctx, result) -> None:
    from src.experiments import records

    first, again, rows = result
    assert len(first.written) == 2 and again.written == [] and len(again.present) == 2
    found, problems = records.read_records(first.path)
    assert problems == [] and len(found) == 2
    prints = [r["data"]["fingerprint"] for r in found]
    assert all(prints) and prints[0] != prints[1]  # two data, though the same file size
    assert [r["data"]["files"] for r in found] == [1, 1]
    assert sorted(r.dataset for r in rows) == ["npz (a.npz)", "npz (b.npz)"]
    for row in rows:
        name = row.dataset.removeprefix("npz (").removesuffix(".npz)")
        want = _rec_metrics(ctx.tmp / "pair" / "sweep" / name / "seed0")["classify/acc"]
        assert len(row.runs) == 1 and row.stats("classify/acc")[0] == want


def _rec_boreal_roots(ctx):
    """data_identity of dataset=borealtc on archive A, on B (one file's numbers changed)
    and on a copy of A at another path."""
    import shutil
    from types import SimpleNamespace

    from src.experiments.records import data_identity
    from tests.bad_input.kit import boreal
    from tests.conftest import compose_cfg

    def go():
        roots = {k: ctx.tmp / k for k in ("A", "B")}
        for k, root in roots.items():
            root.mkdir()
            boreal(SimpleNamespace(tmp=root), None if k == "A" else
                   "time,wx,wy,wz,ax,ay,az\n" + "".join(f"{t / 100:.2f},9,1,2,3,4,5\n"
                                                      for t in range(300)))
        shutil.copytree(roots["A"], ctx.tmp / "moved" / "A")
        roots["C"] = ctx.tmp / "moved" / "A"
        return {k: data_identity(compose_cfg(["dataset=borealtc", f"dataset.root={r}"]))
                for k, r in roots.items()}

    return go


def _rec_boreal_checked(ctx, ids) -> None:
    assert ids["A"]["fingerprint"] != ids["B"]["fingerprint"]
    assert ids["A"]["fingerprint"] == ids["C"]["fingerprint"]  # one archive, two paths
    assert ids["A"]["paths"] == {"root": str(ctx.tmp / "A")} != ids["C"]["paths"]
    assert ids["A"]["files"] == 12 and ids["A"]["bytes"] > 0


def _rec_beside(ctx):
    """camp/: runs.jsonl holding run r0 (cluster/nmi 0.5); beside it r0 and r1 (seed 1,
    cluster/nmi 0.7), r1 not recorded."""
    import json
    import shutil

    from src.experiments import records

    camp = ctx.tmp / "camp"
    for name, seed, nmi in (("r0", 0, 0.5), ("r1", 1, 0.7)):
        shutil.copytree(ctx.run, camp / name)
        m = _rec_metrics(camp / name)
        m.update(seed=seed, **{"cluster/nmi": nmi})
        (camp / name / "metrics.json").write_text(json.dumps(m))
        if name == "r0":
            records.export(camp, "camp", ctx.tmp)
    return [str(camp)]


def _rec_beside_checked(ctx, _) -> None:
    import shlex

    from src.experiments import records, report

    camp = ctx.tmp / "camp"
    table = _rec_table(camp)
    assert list(table["runs"]) == [1] and table["cluster/nmi mean"][0] == 0.5
    text = (camp / "report.md").read_text()
    hint = text.split("python -m src.records ")[1].split("`")[0]
    records.main(shlex.split(hint))  # the command the warning gives
    rows = report.report(camp)
    assert len(rows) == 1 and sorted(r.metrics["seed"] for r in rows[0].runs) == [0, 1]
    assert abs(rows[0].stats("cluster/nmi")[0] - 0.6) < 1e-12
    assert "not in its records" not in (camp / "report.md").read_text()


def _rec_broken(ctx, good: bool = True):
    import json
    import shutil

    folder = ctx.tmp / "multirun"
    if good:
        shutil.copytree(ctx.run, folder / "good")
        m = _rec_metrics(folder / "good")
        m["cluster/nmi"] = 0.5
        (folder / "good" / "metrics.json").write_text(json.dumps(m))
    shutil.copytree(ctx.run, folder / "broken")
    (folder / "broken" / "metrics.json").write_text('{"steps": 6, "data')
    return [str(folder)]


def _rec_broken_left_out(ctx, _) -> None:
    folder = ctx.tmp / "multirun"
    table = _rec_table(folder)
    assert list(table["runs"]) == [1] and table["cluster/nmi mean"][0] == 0.5
    assert "broken" not in "".join(map(str, table["configuration"]))
    assert f"{folder / 'broken' / 'metrics.json'} is not valid JSON" in \
        (folder / "report.md").read_text()


def _rec_multirun(ctx):
    """-m dataset.path=a.npz,b.npz seed 0: both jobs map to one folder (dataset=npz/seed0)."""
    import numpy as np

    from tests.bad_input.kit import TINY

    for name, seed in (("a", 0), ("b", 1)):
        np.savez(ctx.tmp / f"{name}.npz", labels=np.array(list("aabbcc" * 2)),
                 data=np.random.default_rng(seed).normal(size=(12, 20, 2)))
    return ["-m", "dataset=npz", f"dataset.path={ctx.tmp / 'a.npz'},{ctx.tmp / 'b.npz'}",
            f"hydra.sweep.dir={ctx.tmp / 'sweep'}", "sweep_source_check=false", *TINY]


def _rec_multirun_kept_a(ctx, _) -> None:
    """Job b stopped; the folder still holds job a's run, trained on a.npz."""
    from omegaconf import OmegaConf

    (found,) = list((ctx.tmp / "sweep").rglob("metrics.json"))
    assert OmegaConf.load(found.parent / "run_config.yaml").dataset.path == \
        str(ctx.tmp / "a.npz")
    assert _rec_metrics(found.parent)["steps"] == 4


CASES += [
    Case("rec-multirun-two-data-files-one-folder", "cli", _rec_multirun,
         ("is finished, but it holds a run on other data (files ", "b.npz)",
          "give each data its own hydra.sweep.dir"), check=_rec_multirun_kept_a),
    Case("rec-report-two-npz-files-two-rows", "report", lambda c: [str(_rec_pair(c) / "sweep")],
         ("dataset npz stands for 2 different data here, kept in different rows",
          "npz (a.npz): files"), raises=None, check=_rec_two_rows),
    Case("rec-report-same-archive-moved-one-row", "report", _rec_moved, raises=None,
         check=_rec_moved_pooled),
    Case("rec-export-two-npz-files-two-records", "api", _rec_export, raises=None,
         check=_rec_exported),
    Case("rec-borealtc-another-root-other-data", "api", _rec_boreal_roots, raises=None,
         check=_rec_boreal_checked),
    Case("rec-report-run-folders-beside-records", "report", _rec_beside,
         ("1 run folder under", "is not in its records and not in this report",
          "python -m src.records export"), raises=None, check=_rec_beside_checked),
    Case("rec-report-broken-metrics-json", "report", _rec_broken,
         ("broken/metrics.json is not valid JSON", "broken left out of the report"),
         raises=None, check=_rec_broken_left_out),
    Case("rec-report-only-broken-metrics-json", "report", lambda c: _rec_broken(c, good=False),
         ("error: no readable run under", "broken/metrics.json is not valid JSON")),
]
# ---- end records and report
