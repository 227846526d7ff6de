"""Experiment trackers of a run: Lightning's own loggers, chosen with `logger=...`.

    logger=tensorboard                    (default) <run>/tb, as before
    logger=csv                            <run>/csv/metrics.csv, hparams.yaml
    logger=mlflow                         an MLflow store, `sqlite:///mlruns/mlflow.db` by
                                          default (logger.mlflow.tracking_uri=... for another)
    logger=wandb                          Weights & Biases, offline: <run>/wandb/offline-run-*
    logger=[tensorboard,csv,mlflow]       several at once (Hydra's list of group options)
    logger=[]                             none

Each file of conf/logger/ holds one named entry (`csv: {_target_: ...}`), so a list of
options composes into a `logger` dict of named loggers; `logger.<name>=null` drops one.

Every logger gets the same things: the training scalars (Lightning's self.log and the
clusterability callback), the resolved config as hyperparameters (log_params), and at the end
(log_final) every numeric value of metrics.json at the run's last step, metrics.json itself
and the plots of src.evaluate (tsne.png, anomaly_roc.png, confusion_matrix.png) as artefacts
where the logger stores files (MLflow: log_artifact; W&B: images and saved files; CSV and
TensorBoard: nothing extra, the plots stay in the run folder and TensorBoard already holds the
figures written by src.run.scoring).

The hook in src.train: `loggers = build_loggers(cfg, run_dir)` before fit, and
`log_final(loggers, cfg, run_dir, metrics)` once metrics.json is complete.

TensorBoard's dashboard: build_loggers writes a custom-scalars layout (DASHBOARD) into tb/
once per run, opening on the training curves and the clusterability curves, with the
one-point final metrics in a later category; log_final adds every final number as
`final/<key>` (one point each, so no smoothing hides the last cluster/nmi value), and
dashboard_url gives a Time Series link with smoothing off and those curves pinned.
Evaluation events (src.run.scoring) go to tb/ only when a TensorBoard logger is configured:
evaluation_writer(cfg, run_dir) is that writer, or None.
"""

from __future__ import annotations

import json
import logging
import math
import os
import urllib.parse
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from src.io.files import write_json_atomic
from src.run.config_checks import ConfigError
from src.run.layout import RunDir

# The plots src.evaluation.tasks writes into the run folder.
PLOTS = ("tsne.png", "anomaly_roc.png", "confusion_matrix.png")
RUN_DIR_KEY = "${paths.output_dir}"  # a logger path below the run folder
log = logging.getLogger(__name__)
TRACKER_RUNS = "tracker_runs.json"  # {logger name: MLflow / W&B run id}, in the run folder
FINAL_PREFIX = "final/"  # log_final's TensorBoard tags: final/cluster/nmi, final/classify/acc

# TensorBoard custom-scalars layout: {category: {chart title: ["Multiline", [tag regexes]]}},
# categories in this order (the Custom Scalars tab opens on the first two).
DASHBOARD: dict[str, dict[str, list]] = {
    "1 training": {
        "train/loss": ["Multiline", [r"^train/loss$"]],
        "learning rate": ["Multiline", [r"^lr-"]],
        "other train/* scalars": ["Multiline", [r"^train/(?!loss$)"]],
    },
    "2 clusterability of the train representations (GMM)": {
        "cluster/nmi (higher is better)": ["Multiline", [r"^cluster/nmi$"]],
        "cluster/silhouette (higher is better)": ["Multiline", [r"^cluster/silhouette$"]],
        "cluster/dbi (lower is better)": ["Multiline", [r"^cluster/dbi$"]],
    },
    "3 final metrics (one point per run)": {
        "clusterability, train": ["Multiline", [r"^final/cluster/"]],
        "clusterability, test": ["Multiline", [r"^(final/)?cluster_test/"]],
        "classification": ["Multiline", [r"^(final/)?classify/"]],
        "anomaly detection": ["Multiline", [r"^(final/)?anomaly/"]],
        "times (s)": ["Multiline", [r"^final/.*_s$"]],
    },
}
# The Time Series cards dashboard_url pins (the learning-rate tag is added per optimizer).
PINNED = ("train/loss", "cluster/nmi", "cluster/silhouette", "cluster/dbi")


class LoggerConfigError(ConfigError):
    """A `logger` config that names no Lightning logger, or a tracker that is not installed
    (a ConfigError: the command line reports it as one line)."""


def logger_configs(cfg: DictConfig) -> dict[str, DictConfig]:
    """{name: config} of the run's loggers: the `logger` node as a dict of named configs
    (null entries left out), or the single-logger form of older run folders (a node with
    `_target_`, named by its class)."""
    node = cfg.get("logger")
    if not node:
        return {}
    if not isinstance(node, Mapping):
        raise LoggerConfigError(f"logger must be a mapping of named loggers, got {node!r}")
    if "_target_" in node:
        return {str(node._target_).rsplit(".", 1)[-1]: node}
    out = {}
    for name, sub in node.items():
        if sub is None:
            continue
        if not isinstance(sub, Mapping) or "_target_" not in sub:
            raise LoggerConfigError(f"logger.{name} has no _target_ (a Lightning logger class, "
                                    "e.g. lightning.pytorch.loggers.CSVLogger)")
        out[str(name)] = sub
    return out


def _in_run(raw: Any, run_dir: Path) -> Any:
    """A raw (unresolved) config value with `${paths.output_dir}` replaced by run_dir: the
    run folder is known to train() even outside a Hydra app, where that interpolation
    cannot resolve."""
    if isinstance(raw, str) and RUN_DIR_KEY in raw:
        return raw.replace(RUN_DIR_KEY, str(run_dir))
    if isinstance(raw, dict):
        return {k: _in_run(v, run_dir) for k, v in raw.items()}
    if isinstance(raw, list):
        return [_in_run(v, run_dir) for v in raw]
    return raw


def _mlflow_store(args: dict[str, Any]) -> None:
    """Prepare MLflow's local stores: the folder of a sqlite:/// database is created and its
    artefacts go beside it (<folder>/artifacts) unless `artifact_location` is given; a
    `file:` store (MLflow's old filesystem backend, in maintenance mode and refused by MLflow
    3 unless MLFLOW_ALLOW_FILE_STORE=true) is allowed, since the user named it."""
    uri = str(args.get("tracking_uri") or "")
    if uri.startswith("sqlite:///"):
        db = Path(uri[len("sqlite:///"):])
        _writable_folder(db.parent, uri)
        if not args.get("artifact_location"):
            args["artifact_location"] = str((db.parent / "artifacts").resolve())
    elif uri.startswith("file:") or (not uri and args.get("save_dir")):
        os.environ.setdefault("MLFLOW_ALLOW_FILE_STORE", "true")
        folder = uri[len("file:"):].removeprefix("//") if uri else str(args["save_dir"])
        _writable_folder(Path(folder), uri or f"save_dir={folder}")


def _writable_folder(folder: Path, uri: str) -> None:
    """Create `folder` and write a file into it; LoggerConfigError naming the MLflow store
    when that fails (before MLflow retries opening it for minutes and prints tracebacks)."""
    import tempfile

    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-test-"):
            pass
    except OSError as e:
        blocker = next((p for p in (folder, *folder.parents) if p.exists()), folder)
        why = (f"{blocker} is a file, not a folder" if blocker.is_file() else
               f"{e.strerror or type(e).__name__}: {e.filename or folder}")
        raise LoggerConfigError(f"logger.mlflow.tracking_uri={uri}: cannot write the MLflow "
                                f"store in {folder} ({why}); name a writable place, e.g. "
                                "sqlite:///mlruns/mlflow.db") from None


def _require(name: str, target: str) -> None:
    module = {"MLFlowLogger": "mlflow", "WandbLogger": "wandb"}.get(target.rsplit(".", 1)[-1])
    if module is None:
        return
    try:
        __import__(module)
    except ImportError:
        raise LoggerConfigError(
            f"logger.{name} needs the {module} package, which is not installed: "
            f"pip install -e '.[tracking]' (or pip install {module})") from None


def _tracker_id(lg: Any) -> str | None:
    """The id of the tracker run a logger writes to (MLflow run id, W&B run id), else None."""
    kind = type(lg).__name__
    if kind == "MLFlowLogger":
        return str(lg.run_id)
    if kind == "WandbLogger":
        return str(lg.experiment.id)
    return None


def _instantiate(name: str, args: dict[str, Any]) -> Any:
    """The logger of config `args`; LoggerConfigError (one line, the innermost cause) when
    its constructor fails (a store that cannot be opened, a bad argument)."""
    try:
        return instantiate(args)
    except Exception as e:  # Hydra wraps whatever the logger (MLflow, W&B, ...) raises
        while e.__cause__ is not None:
            e = e.__cause__
        first = str(e).splitlines()[0] if str(e) else ""
        where = args.get("tracking_uri") or args.get("save_dir")
        raise LoggerConfigError(f"logger.{name}: cannot start {str(args['_target_']).rsplit('.', 1)[-1]}"
                                f"{f' ({where})' if where else ''}: {type(e).__name__}: "
                                f"{first}") from None


def build_loggers(cfg: DictConfig, run_dir: str | Path, resume: bool = False) -> list[Any]:
    """The run's Lightning loggers, instantiated, with the resolved config logged as their
    hyperparameters; [] when `logger` is null or empty.

    String fields holding `${paths.output_dir}` (save_dir of tensorboard, csv and wandb) point
    into run_dir. The MLflow and W&B run ids are kept in run_dir/tracker_runs.json; with
    `resume` (resume=true) those loggers continue their runs instead of starting new ones
    (a resumed MLflow run keeps the parameters it started with: MLflow refuses to change
    one, such as trainer.max_steps). Raises LoggerConfigError for a config without
    `_target_` or a tracker that is not installed."""
    run_dir = Path(run_dir)
    ids_path = run_dir / TRACKER_RUNS
    old_ids = {}
    if resume and ids_path.is_file():
        old_ids = json.loads(ids_path.read_text())
    built: list[tuple[str, Any]] = []  # (name, logger)
    for name, node in logger_configs(cfg).items():
        args = _resolved(cfg, name, node, run_dir)
        target = str(args["_target_"])
        if target.endswith("MLFlowLogger"):
            _mlflow_store(args)
            if name in old_ids:
                args["run_id"] = old_ids[name]
        if target.endswith("WandbLogger") and name in old_ids:
            args.update(id=old_ids[name], resume="allow")
        built.append((name, _instantiate(name, args)))
    params = run_params(cfg, run_dir)
    ids = {}
    for name, lg in built:
        if _is_tensorboard(lg) and not resume and _rank_zero():
            write_dashboard(lg.experiment)
            log.info("TensorBoard: .venv/bin/tensorboard --logdir %s, then open %s (Custom Scalars tab: "
                     "the training and cluster curves)", Path(lg.log_dir), dashboard_url(cfg))
        if not (name in old_ids and type(lg).__name__ == "MLFlowLogger"):
            lg.log_hyperparams(params)
        run_id = _tracker_id(lg)
        if run_id is not None:
            ids[name] = run_id
    if ids:
        write_json_atomic(ids_path, ids)
    return [lg for _, lg in built]


def _resolved(cfg: DictConfig, name: str, node: DictConfig, run_dir: Path) -> dict[str, Any]:
    """The constructor arguments of logger `name`, resolved: `${paths.output_dir}` is
    run_dir, the other interpolations (${dataset.name}, ${seed}) resolve against cfg."""
    raw = OmegaConf.to_container(node, resolve=False)
    _require(name, str(raw["_target_"]))
    parent = OmegaConf.create(OmegaConf.to_container(cfg, resolve=False))
    OmegaConf.update(parent, "paths.output_dir", str(run_dir), force_add=True)
    parent.logger = {name: OmegaConf.create(_in_run(raw, run_dir))}
    return OmegaConf.to_container(parent.logger[name], resolve=True)


def _rank_zero() -> bool:
    """Whether this process is rank 0 (the other ranks of a DDP run, started by Lightning
    with LOCAL_RANK / NODE_RANK set, must not write into the run folder at build time)."""
    return all(os.environ.get(k, "0") == "0" for k in ("LOCAL_RANK", "NODE_RANK"))


def _is_tensorboard(lg: Any) -> bool:
    from lightning.pytorch.loggers import TensorBoardLogger

    return isinstance(lg, TensorBoardLogger)


def tensorboard_dir(cfg: DictConfig, run_dir: str | Path) -> Path | None:
    """The folder the run's TensorBoard logger writes to (<run>/tb with
    conf/logger/tensorboard.yaml), or None when the run has no TensorBoard logger
    (logger=csv, logger=[]). A `version: null` logger (version_N folders) gives its
    save_dir/name."""
    run_dir = Path(run_dir)
    for name, node in logger_configs(cfg).items():
        if not str(node.get("_target_", "")).endswith("TensorBoardLogger"):
            continue
        args = _resolved(cfg, name, node, run_dir)
        version = args.get("version")
        folder = Path(str(args.get("save_dir") or run_dir)) / str(args.get("name") or "")
        return folder / version if isinstance(version, str) and version else folder
    return None


def evaluation_writer(cfg: DictConfig, run_dir: str | Path):
    """A torch SummaryWriter into the TensorBoard logger's folder for src.run.scoring's
    evaluation events (figures, projector, final scalars), or None when no TensorBoard
    logger is configured: `logger=csv` leaves no tb/ folder."""
    folder = tensorboard_dir(cfg, run_dir)
    if folder is None:
        return None
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(log_dir=str(folder))


def write_dashboard(writer: Any) -> None:
    """Write DASHBOARD, the custom-scalars layout, through a torch SummaryWriter."""
    writer.add_custom_scalars(DASHBOARD)
    writer.flush()


def lr_tag(cfg: DictConfig) -> str:
    """The tag LearningRateMonitor gives the learning rate: "lr-<optimizer class>"."""
    target = str(OmegaConf.select(cfg, "model.optimizer._target_", default="") or "")
    return f"lr-{target.rsplit('.', 1)[-1]}" if target else "lr-Adam"


def dashboard_url(cfg: DictConfig, base: str = "http://localhost:6006/") -> str:
    """A TensorBoard Time Series link with smoothing off (an 8-point cluster/nmi curve
    keeps its last point) and the training and clusterability curves pinned on top."""
    cards = [{"plugin": "scalars", "tag": t} for t in (PINNED[0], lr_tag(cfg), *PINNED[1:])]
    query = urllib.parse.urlencode({"smoothing": "0",
                                    "pinnedCards": json.dumps(cards, separators=(",", ":"))})
    return f"{base}?{query}#timeseries"


def run_params(cfg: DictConfig, run_dir: str | Path) -> dict[str, Any]:
    """The run's config, resolved (`paths.output_dir` = run_dir), without the logger configs:
    what every logger records as hyperparameters (they flatten it as model/optimizer/lr)."""
    c = OmegaConf.create(OmegaConf.to_container(cfg, resolve=False))
    OmegaConf.update(c, "paths.output_dir", str(run_dir), force_add=True)
    c.pop("logger", None)
    return OmegaConf.to_container(c, resolve=True, throw_on_missing=False)


def final_scalars(metrics: Mapping[str, Any]) -> dict[str, float]:
    """The finite numbers of a metrics.json object (booleans and text left out)."""
    return {k: float(v) for k, v in metrics.items()
            if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)}


def artefacts(run_dir: str | Path) -> list[Path]:
    """metrics.json and the plots (PLOTS) present in run_dir."""
    run_dir = Path(run_dir)
    paths = [RunDir(run_dir).metrics, *(run_dir / p for p in PLOTS)]
    return [p for p in paths if p.is_file()]


def log_final(loggers: list[Any], run_dir: str | Path, metrics: Mapping[str, Any],
              step: int | None = None) -> None:
    """At the end of a run: each logger gets metrics.json's numbers at `step` (default
    metrics["steps"]) and, where it stores files, metrics.json and the plots; then it is
    closed (W&B's run finished, CSV written). TensorBoard gets them as `final/<key>` (one
    point each, in DASHBOARD's final category; src.run.scoring's own evaluation events keep
    the plain keys, extending the cluster/* curves)."""
    run_dir = Path(run_dir)
    step = int(metrics.get("steps") or 0) if step is None else step
    scalars = final_scalars(metrics)
    files = artefacts(run_dir)
    for lg in loggers:
        if scalars:
            lg.log_metrics({FINAL_PREFIX + k: v for k, v in scalars.items()} if
                           _is_tensorboard(lg) else scalars, step=step)
        kind = type(lg).__name__
        if kind == "MLFlowLogger":
            for path in files:
                lg.experiment.log_artifact(lg.run_id, str(path))
        elif kind == "WandbLogger":
            images = [p for p in files if p.suffix == ".png"]
            for p in images:
                lg.log_image(key=f"plots/{p.stem}", images=[str(p)], step=step)
            for p in files:
                lg.experiment.save(str(p), base_path=str(run_dir), policy="now")
        lg.finalize("success")
        if kind == "WandbLogger":
            lg.experiment.finish()


def log_final_scores(cfg: DictConfig, run_dir: str | Path, metrics: Mapping[str, Any]) -> None:
    """After a rescoring (src.evaluate): metrics.json's numbers as `final/<key>` points in
    the run's tb/ (when its config has a TensorBoard logger), as log_final does at the end of
    src.train."""
    writer = evaluation_writer(cfg, run_dir)
    if writer is None:
        return
    step = int(metrics.get("steps") or 0)
    try:
        for key, value in final_scalars(metrics).items():
            writer.add_scalar(FINAL_PREFIX + key, value, step)
    finally:
        writer.close()
