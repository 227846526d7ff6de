"""The project's Hydra sweeper: Optuna's ask/tell on a persistent study, trials launched
through Hydra's configured launcher.

    python -m src.train -m hparams_search=<method> dataset=<name> [hydra.sweeper.n_trials=N]

conf/hparams_search/common.yaml configures it (hydra.sweeper._target_ = PLUGIN: Hydra
instantiates sweepers only from the hydra_plugins namespace, so register_plugin, called by
src.experiments.sweep.SweepCallback.on_multirun_start before Hydra instantiates the sweeper,
registers a subclass under that name with Hydra's Plugins.register). Each round the sweeper asks the study for a trial, turns its
parameters into overrides (plus hparams.trial / hparams.study / hparams.storage, which the
job's pruning callback, src.callbacks.pruning, uses to report to the same trial), launches
the job with Hydra's launcher (basic, joblib or submitit: the run folders, records and
hydra.callbacks work as in any multirun) and tells the study the job's value, PRUNED when
the job's metrics.json says it was pruned, FAIL when the job failed or its value is NaN.

The study lives in an RDB storage: by default sqlite:///<sweep dir>/optuna.db, study name
the sweep folder relative to paths.root (so `hparams.storage=<url>` can hold many). The same
command again continues it: the finished trials (complete, pruned, failed) count against
n_trials, a trial left RUNNING by a killed worker (a dead process on this host, or a stale
heartbeat) is marked failed and its parameters asked again. Several workers running the same
command pull trials from the one study until n_trials are finished.

The search-space syntax is Hydra's sweep grammar, as the old hydra-optuna-sweeper read it:
choice(a, b, ...), range(a, b[, step]), interval(a, b), int(interval(a, b)) and
tag(log, interval(a, b)); a plain value is fixed for every trial; null drops a key.
`trainer.max_steps: choice(...)` is capped at `max_steps` (values above become the cap).
"""

from __future__ import annotations

import json
import math
import os
import random
import socket
import threading
import time
import warnings
from pathlib import Path
from typing import Any

from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import ChoiceSweep, IntervalSweep, Override, RangeSweep
from hydra.core.utils import JobStatus
from hydra.plugins.sweeper import Sweeper
from hydra.types import HydraContext, TaskFunction
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from sqlalchemy.exc import SQLAlchemyError

from src.callbacks.pruning import PRUNED_KEY  # metrics.json of a pruned trial

RESULTS = "optimization_results.yaml"
DB_FILE = "optuna.db"
STEPS_KEY = "trainer.max_steps"
# The overrides the sweeper adds to each trial (hparams.*: left out of best_overrides.txt).
TRIAL_KEYS = ("hparams.trial", "hparams.study", "hparams.storage")
WORKER_ATTR = "worker"          # "<host>:<pid>" of the sweeper that asked the trial
OVER_BUDGET = "over_budget"     # asked by two workers at once past n_trials: not run
HEARTBEAT_S = 60                # a RUNNING trial of another host is stale after 3 beats


class SearchSpaceError(ValueError):
    """A search space the sweeper cannot turn into Optuna distributions."""


def default_storage(sweep_dir: str | Path) -> str:
    """sqlite:///<sweep dir>/optuna.db (absolute)."""
    return f"sqlite:///{Path(sweep_dir).resolve() / DB_FILE}"


def study_name(sweep_dir: str | Path, root: str | Path | None) -> str:
    """The sweep folder relative to paths.root (its absolute path when outside)."""
    sweep, base = Path(sweep_dir).resolve(), Path(root).resolve() if root else None
    try:
        return str(sweep.relative_to(base)) if base else str(sweep)
    except ValueError:
        return str(sweep)


def distribution(override: Override, cap: int | None = None) -> Any:
    """The Optuna distribution of one parsed sweep override (None for a plain value)."""
    import optuna.distributions as d

    value, key = override.value(), override.get_key_element()
    if isinstance(value, ChoiceSweep):
        choices = [c for c in value.list]
        if key == STEPS_KEY and cap is not None:
            choices = sorted({min(int(c), cap) for c in choices})
        return d.CategoricalDistribution(choices)
    if isinstance(value, RangeSweep):
        start, stop, step = value.start, value.stop, value.step
        if all(isinstance(v, int) for v in (start, stop, step)):
            return d.IntDistribution(start, stop - step, step=step)
        return d.CategoricalDistribution(list(override.sweep_iterator()))
    if isinstance(value, IntervalSweep):
        log = "log" in value.tags
        if isinstance(value.start, int) and isinstance(value.end, int):
            return d.IntDistribution(value.start, value.end, log=log)
        return d.FloatDistribution(float(value.start), float(value.end), log=log)
    if override.is_sweep_override():
        raise SearchSpaceError(f"{key}: unsupported sweep {override.input_line}")
    return None


def _flat(params: Any, prefix: str = "") -> dict[str, Any]:
    """{dotted key: expression}: a space given as hydra.sweeper.params.a.b=... nests."""
    out: dict[str, Any] = {}
    for k, v in dict(params).items():
        if isinstance(v, dict | DictConfig):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def parse_space(params: dict[str, Any], arguments: list[str], parser: OverridesParser,
                cap: int | None) -> tuple[dict[str, Any], list[str]]:
    """(Optuna distributions by key, fixed overrides) from hydra.sweeper.params and the
    command line's arguments (a sweep on the command line joins the space)."""
    lines = [f"{k}={v}" for k, v in _flat(params or {}).items() if v is not None]
    space: dict[str, Any] = {}
    fixed: list[str] = []
    for o in parser.parse_overrides(lines + list(arguments)):
        dist = distribution(o, cap)
        key = o.get_key_element()
        if dist is None:
            fixed.append(o.input_line)
            space.pop(key, None)
        else:
            space[key] = dist
    return space, fixed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _quote(value: Any) -> str:
    """A trial value as an override value (strings quoted: a path, a URL)."""
    if isinstance(value, str):
        return "'" + value.replace("\\", "\\\\").replace("'", "\\'") + "'"
    return str(value)


class StudySweeper(Sweeper):
    """Hydra sweeper on Optuna's ask/tell with an RDB study (see the module docstring).

    direction: maximize | minimize; n_trials: the study's budget (finished trials, all
    workers together); n_jobs: trials launched together per round (the joblib launcher
    runs them in parallel); max_steps: the cap of a trainer.max_steps choice; storage /
    study_name: null = sqlite:///<sweep dir>/optuna.db and the sweep folder's name;
    sampler / pruner: Hydra-instantiable Optuna objects (pruner null: no pruning)."""

    def __init__(self, direction: str, n_trials: int, n_jobs: int = 1,
                 max_steps: int | None = None, storage: str | None = None,
                 study_name: str | None = None, sampler: Any = None, pruner: Any = None,
                 params: dict[str, Any] | None = None) -> None:
        self.direction = direction
        self.n_trials = int(n_trials)
        self.n_jobs = max(1, int(n_jobs))
        self.max_steps = None if max_steps is None else int(max_steps)
        self.storage = storage
        self.study_name = study_name
        self.sampler_cfg = sampler
        self.pruner_cfg = pruner
        self.params = dict(params or {})
        self.config: DictConfig | None = None
        self.launcher: Any = None
        self.hydra_context: HydraContext | None = None

    def setup(self, *, hydra_context: HydraContext, task_function: TaskFunction,
              config: DictConfig) -> None:
        from hydra.core.plugins import Plugins

        self.hydra_context, self.config = hydra_context, config
        self.launcher = Plugins.instance().instantiate_launcher(
            hydra_context=hydra_context, task_function=task_function, config=config)

    # --- the study -------------------------------------------------------------------
    def open_study(self, sweep_dir: Path, space: dict[str, Any]) -> Any:
        """Create or load the study; refuse one started with another objective or space."""
        import optuna

        url = self.storage or default_storage(sweep_dir)
        name = self.study_name or study_name(sweep_dir, OmegaConf.select(
            self.config, "paths.root", default=None))
        kwargs = {"connect_args": {"timeout": 120}} if url.startswith("sqlite") else {}
        sampler = _built(self.sampler_cfg)
        pruner = _built(self.pruner_cfg) or optuna.pruners.NopPruner()
        for attempt in range(10):  # workers starting together race to create the tables
            try:
                with warnings.catch_warnings():  # heartbeats: "experimental" since Optuna 2.8
                    warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                    storage = optuna.storages.RDBStorage(
                        url, engine_kwargs=kwargs, heartbeat_interval=HEARTBEAT_S,
                        heartbeat_stale_trial_callback=retry())
                study = optuna.create_study(storage=storage, study_name=name, sampler=sampler,
                                            pruner=pruner, direction=self.direction,
                                            load_if_exists=True)
                break
            except (SQLAlchemyError, optuna.exceptions.DuplicatedStudyError):
                if attempt == 9:
                    raise
                time.sleep(0.2 + random.random())
        objective = str(OmegaConf.select(self.config, "hparams.objective", default=""))
        signature = {"objective": objective, "direction": self.direction,
                     "space": {k: optuna.distributions.distribution_to_json(v)
                               for k, v in sorted(space.items())}}
        saved = study.user_attrs.get("search")
        if saved is None:
            study.set_user_attr("search", signature)
        elif saved != signature:
            what = [k for k in signature if saved.get(k) != signature[k]]
            raise SearchSpaceError(
                f"the study {name} in {url} was started with another {' and '.join(what)}; "
                f"continue it with the same command, or start another with "
                f"hydra.sweep.dir=<new folder>")
        self.storage_url, self.name = url, name
        return study

    def fail_abandoned(self, study: Any) -> list[int]:
        """Mark FAIL (and enqueue their parameters again) the RUNNING trials whose sweeper
        process is dead on this host; a stale heartbeat does it for other hosts. Returns
        the trial numbers failed here."""
        import optuna
        from optuna.trial import TrialState

        host = socket.gethostname()
        failed = []
        for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            worker = str(t.user_attrs.get(WORKER_ATTR, ""))
            h, _, pid = worker.rpartition(":")
            if h == host and pid.isdigit() and not _alive(int(pid)):
                try:
                    study._storage.set_trial_state_values(t._trial_id, state=TrialState.FAIL)
                except optuna.exceptions.UpdateFinishedTrialError:
                    continue
                retry()(study, study._storage.get_trial(t._trial_id))  # asked again
                failed.append(t.number)
        optuna.storages.fail_stale_trials(study)  # other hosts: RetryFailedTrialCallback
        return failed

    def used(self, study: Any) -> int:
        """Trials that count against n_trials: finished (except those failed by a kill and
        asked again) and running."""

        return len(self.counted(study))

    @staticmethod
    def counted(study: Any) -> list[int]:
        """The numbers of the trials that count against n_trials (see used)."""
        from optuna.trial import TrialState

        trials = study.get_trials(deepcopy=False)
        retried = {n for t in trials for n in t.system_attrs.get("retry_history", [])}
        running = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING)
        return [t.number for t in trials
                if t.state in running or (t.state == TrialState.FAIL and t.number not in retried
                                          and not t.user_attrs.get(OVER_BUDGET))]

    # --- the sweep -------------------------------------------------------------------
    def sweep(self, arguments: list[str]) -> list[Any]:
        import optuna
        from optuna.trial import TrialState

        assert self.config is not None and self.launcher is not None
        assert self.hydra_context is not None
        parser = OverridesParser.create(config_loader=self.hydra_context.config_loader)
        space, fixed = parse_space(self.params, arguments, parser, self.max_steps)
        sweep_dir = Path(str(self.config.hydra.sweep.dir))
        sweep_dir.mkdir(parents=True, exist_ok=True)
        OmegaConf.save(self.config, sweep_dir / "multirun.yaml")
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        study = self.open_study(sweep_dir, space)
        again = self.fail_abandoned(study)
        done = self.used(study)
        print(f"search: study {self.name} in {self.storage_url}: {done} of {self.n_trials} "
              f"trials finished or running"
              + (f"; trials {again} were running when killed: asked again" if again else ""),
              flush=True)
        worker = f"{socket.gethostname()}:{os.getpid()}"
        returns = []
        while True:
            n = min(self.n_jobs, self.n_trials - self.used(study))
            if n <= 0:
                break
            trials = []
            for _ in range(n):
                trial = study.ask(space)
                trial.set_user_attr(WORKER_ATTR, worker)
                mine = [k for k in self.counted(study) if k <= trial.number]
                if len(mine) > self.n_trials:  # another worker asked the last one first
                    trial.set_user_attr(OVER_BUDGET, True)
                    study.tell(trial, state=TrialState.FAIL)
                    continue
                trials.append(trial)
            if not trials:
                break
            batch = [fixed + [f"{k}={_quote(v)}" for k, v in t.params.items()]
                     + [f"hparams.trial={t.number}", f"hparams.study={_quote(self.name)}",
                        f"hparams.storage={_quote(self.storage_url)}"] for t in trials]
            beats = [_heartbeat(study, t._trial_id) for t in trials]
            try:
                results = self.launcher.launch(batch, initial_job_idx=trials[0].number)
            finally:
                for stop in beats:
                    stop.set()
            for trial, ret in zip(trials, results, strict=True):
                self.tell(study, trial, ret)
            returns.append(results)
        self.write_results(sweep_dir, study)
        return returns

    def tell(self, study: Any, trial: Any, ret: Any) -> None:
        """Tell the study one job's outcome (COMPLETE, PRUNED or FAIL) and print it."""
        from optuna.trial import TrialState

        if ret.status != JobStatus.COMPLETED:
            study.tell(trial, state=TrialState.FAIL)
            print(f"search: trial {trial.number} failed: {ret._return_value!r}", flush=True)
            return
        metrics_path = Path(str(ret.hydra_cfg.hydra.runtime.output_dir)) / "metrics.json"
        metrics = json.loads(metrics_path.read_text()) if metrics_path.is_file() else {}
        if metrics.get(PRUNED_KEY) is not None:
            study.tell(trial, state=TrialState.PRUNED)
            print(f"search: trial {trial.number} pruned at step {metrics[PRUNED_KEY]}",
                  flush=True)
            return
        value = ret.return_value
        if value is None or not math.isfinite(float(value)):
            study.tell(trial, state=TrialState.FAIL)
            return
        study.tell(trial, float(value))

    def write_results(self, sweep_dir: Path, study: Any) -> None:
        """optimization_results.yaml (as the old Optuna sweeper wrote it), plus the study's
        storage, name and trial counts by state."""
        from collections import Counter

        import yaml

        counts = Counter(t.state.name for t in study.get_trials(deepcopy=False))
        out: dict[str, Any] = {"name": "optuna", "study": self.name,
                               "storage": self.storage_url, "trials": dict(counts)}
        try:
            out["best_params"] = dict(study.best_params)
            out["best_value"] = float(study.best_value)
            out["best_trial"] = int(study.best_trial.number)
        except ValueError:  # no complete trial
            pass
        (sweep_dir / RESULTS).write_text(yaml.safe_dump(out, sort_keys=False))


def _built(obj: Any) -> Any:
    """A sampler / pruner: Hydra has usually instantiated it already; a config is built."""
    return instantiate(obj) if isinstance(obj, DictConfig | dict) else obj


def retry() -> Any:
    """The callback that asks a failed (killed) trial's parameters again, without limit."""
    import optuna

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.storages.RetryHeartbeatStaleTrialCallback(max_retry=None)


def _heartbeat(study: Any, trial_id: int) -> threading.Event:
    """Record the trial's heartbeat every HEARTBEAT_S seconds until the event is set."""
    stop = threading.Event()

    def beat() -> None:
        while not stop.is_set():
            try:
                study._storage.record_heartbeat(trial_id)
            except Exception:  # a storage hiccup must not stop the search
                pass
            stop.wait(HEARTBEAT_S)

    threading.Thread(target=beat, daemon=True).start()
    return stop


# conf/hparams_search/common.yaml's hydra.sweeper._target_: the name Hydra looks the sweeper
# up by (a plugin must be named inside the hydra_plugins namespace)
PLUGIN = "hydra_plugins.tsrep_optuna_sweeper.TSRepOptunaSweeper"
_plugin_class: type | None = None


def register_plugin() -> type:
    """Register StudySweeper with Hydra as PLUGIN (once per process): a subclass whose
    module is named `hydra_plugins.tsrep_optuna_sweeper`, given to Hydra's documented
    Plugins.instance().register. No folder of that name is needed."""
    global _plugin_class
    if _plugin_class is None:
        import sys
        import types

        import hydra_plugins
        from hydra.core.plugins import Plugins

        module, _, name = PLUGIN.rpartition(".")
        _plugin_class = type(name, (StudySweeper,), {"__module__": module,
                                                     "__doc__": StudySweeper.__doc__})
        # Hydra also imports the class by its name: a module object of that name holds it
        alias = types.ModuleType(module, "src.experiments.optuna_sweeper, for Hydra")
        setattr(alias, name, _plugin_class)
        sys.modules[module] = alias
        setattr(hydra_plugins, module.rpartition(".")[2], alias)
        Plugins.instance().register(_plugin_class)
    return _plugin_class
