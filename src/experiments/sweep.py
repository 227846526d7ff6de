"""Sweeps: which runs are finished, skipping them when a sweep is rerun, the job list of a
multirun, and the source guard of a multirun's jobs.

Resume: rerun the same multirun into the same folder (`hydra.sweep.dir=<folder>`); train.py's
main() asks `skip_finished` before training, so every job whose metrics.json is complete
returns at once, and `SweepCallback` (hydra.callbacks in each experiment) says how many.

One folder, one data: a finished folder whose run read other files than the job's
(other_data: src.experiments.sweep.data_identity, a fingerprint of the files) stops the job with one
line instead of being skipped as finished.

Dry run: `python -m src.sweep experiment=ablation dataset=wmr [hydra.sweep.dir=<folder>]`
lists the jobs of that multirun, their folders, and which are finished.

train.py hooks (the import also silences Hydra's schema warning for hydra/launcher=joblib):
    from src.experiments.sweep import check_job_source, skip_finished
    # main(), after run_dir = ...:
    if skip_finished(cfg, run_dir):
        return
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import warnings
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

import src.data.packed  # noqa: F401  (registers conf/dataset/packed.yaml's ${store:} resolver)
from src.evaluation.metrics import required_keys
from src.io.commands import python
from src.io.paths import CONF, PROJECT_ROOT
from src.models.kinds import is_learned
from src.run.layout import RunDir

# conf/hydra/launcher/joblib.yaml shares its name with the plugin's schema on purpose (Hydra
# then validates its keys); Hydra warns about that on every use.
warnings.filterwarnings("ignore", message=r"(?s).*is validated against ConfigStore schema")



class SweepError(ValueError):
    """A sweep that cannot give the table it is for (e.g. anomaly detection without a nominal
    class), raised before any job starts; or a job whose code or configs changed since its
    sweep started (check_source)."""


# What a job runs: the code it imports and the configs it composes from disk.
SOURCE_GLOBS = ("src/**/*.py", "conf/**/*.yaml")
SOURCE_FILE = ".sweep_source.json"  # in the sweep folder, written by SweepCallback


def source_fingerprint(root: str | Path = PROJECT_ROOT) -> dict[str, str]:
    """{path relative to root: sha1 of its bytes} for every file of SOURCE_GLOBS."""
    root = Path(root)
    return {str(p.relative_to(root)): hashlib.sha1(p.read_bytes()).hexdigest()
            for pattern in SOURCE_GLOBS for p in sorted(root.glob(pattern)) if p.is_file()}


# --- the data a run reads ------------------------------------------------------------------

# The dataset config keys that name the files a run reads (conf/dataset/*.yaml).
DATA_PATH_KEYS = ("root", "path", "test_path")
DATA_KEYS = tuple(f"dataset.{k}" for k in DATA_PATH_KEYS)
# Beyond this many bytes of one dataset's files, the rest are fingerprinted by their first
# and last MiB (and their size) instead of all their bytes.
DATA_HASH_BYTES = 2 << 30

_FILE_HASHES: dict[tuple[str, int, int, bool], str] = {}


def _file_hash(path: Path, whole: bool) -> str:
    """sha1 of a file's bytes (whole), else of its first and last MiB; cached per process by
    (path, size, modification time)."""
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns, whole)
    if key not in _FILE_HASHES:
        h = hashlib.sha1()
        with path.open("rb") as f:
            if whole:
                for block in iter(lambda: f.read(1 << 20), b""):
                    h.update(block)
            else:
                h.update(f.read(1 << 20))
                f.seek(max(st.st_size - (1 << 20), 0))
                h.update(f.read(1 << 20))
        _FILE_HASHES[key] = h.hexdigest()
    return _FILE_HASHES[key]


def _files_under(path: Path) -> list[tuple[str, Path]]:
    """(name relative to path, file): path itself when a file (name ""), else every file
    under it, links followed, hidden files and folders (.partial-*, .DS_Store) left out."""
    if path.is_file():
        return [("", path)]
    out = []
    for folder, dirs, names in os.walk(path, followlinks=True):
        dirs[:] = sorted(d for d in dirs if not d.startswith("."))
        out += [((Path(folder) / n).relative_to(path).as_posix(), Path(folder) / n)
                for n in names if not n.startswith(".")]
    return sorted(out)


def fingerprint(paths: dict[str, str]) -> dict[str, Any]:
    """{"fingerprint": sha1 over each path's role (root, path, test_path), its files' names
    relative to it, sizes and bytes (None when a path does not exist), "files": count,
    "bytes": total}. The path itself is not in it: one archive at two paths is one data."""
    listing: dict[str, list[tuple[str, int, str]]] = {}
    n_files = n_bytes = 0
    for role, given in sorted(paths.items()):
        path = Path(given)
        if not path.exists():
            return {"fingerprint": None, "files": None, "bytes": None}
        entries = []
        for name, file in _files_under(path):
            size = file.stat().st_size
            entries.append((name, size, _file_hash(file, n_bytes + size <= DATA_HASH_BYTES)))
            n_files, n_bytes = n_files + 1, n_bytes + size
        listing[role] = entries
    digest = hashlib.sha1(json.dumps(listing, sort_keys=True).encode()).hexdigest()
    return {"fingerprint": digest, "files": n_files, "bytes": n_bytes}


def _dataset_paths(cfg: Any, base: Path) -> dict[str, str]:
    """{key: absolute path} of the DATA_PATH_KEYS a config's `dataset` sets (interpolations
    resolved where they can be; relative paths taken from base, the folder runs start in)."""
    from omegaconf import OmegaConf

    node = cfg if isinstance(cfg, DictConfig) else OmegaConf.create(cfg or {})
    dataset = node.get("dataset")
    out = {}
    for key in DATA_PATH_KEYS if isinstance(dataset, DictConfig) else ():
        try:
            value = dataset.get(key)
        except Exception:  # an interpolation this process cannot resolve: the raw text
            value = OmegaConf.to_container(dataset, resolve=False).get(key)
        if isinstance(value, str) and value:
            path = Path(value).expanduser()
            out[key] = str(path if path.is_absolute() else (base / path).absolute())
    return out


def data_identity(cfg: Any, base: str | Path | None = None) -> dict[str, Any]:
    """What a run with config `cfg` (a DictConfig or its YAML dict) reads: {"paths": {key:
    absolute path} of dataset.root / path / test_path, "fingerprint", "files", "bytes"}
    (fingerprint). A dataset without paths (aeon's bundled ones) has {} and no fingerprint:
    its name says what it is. base: where relative paths start (default: the current
    folder, where src.train runs start: hydra.job.chdir is false)."""
    paths = _dataset_paths(cfg, Path(base) if base is not None else Path.cwd())
    return {"paths": paths, **(fingerprint(paths) if paths else
                               {"fingerprint": None, "files": None, "bytes": None})}


def data_text(data: dict[str, Any]) -> str:
    """A data in words: "files 1a2b3c4d5e at /data/a.npz" (or without the files)."""
    where = ", ".join(str(v) for _, v in sorted((data.get("paths") or {}).items()))
    files = f"files {data['fingerprint'][:10]}" if data.get("fingerprint") else ""
    return " at ".join(t for t in (files, where) if t) or "no data paths"


def same_data(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two `data` are the same data: equal fingerprints when both have one, else
    equal paths (a record without a fingerprint stands for the files at its paths)."""
    if a.get("fingerprint") and b.get("fingerprint"):
        return a["fingerprint"] == b["fingerprint"]
    return (a.get("paths") or {}) == (b.get("paths") or {})


def record_source(sweep_dir: str | Path, root: str | Path = PROJECT_ROOT) -> Path:
    """Write the source fingerprint a multirun starts with to sweep_dir/SOURCE_FILE."""
    path = Path(sweep_dir) / SOURCE_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"root": str(root), "files": source_fingerprint(root)},
                               indent=1))
    return path


def check_source(sweep_dir: str | Path, root: str | Path = PROJECT_ROOT) -> None:
    """Raise SweepError when src/ or conf/ under root differ from what the multirun in
    sweep_dir started with (its SOURCE_FILE), naming the changed files. Without a recorded
    fingerprint (a multirun without SweepCallback) nothing is checked."""
    path = Path(sweep_dir) / SOURCE_FILE
    if not path.exists():
        return
    try:
        recorded = json.loads(path.read_text())["files"]
    except (OSError, ValueError, KeyError):
        raise SweepError(f"{path} is not a sweep source record; delete it and rerun the "
                         "sweep") from None
    now = source_fingerprint(root)
    changed = sorted(f for f in recorded.keys() & now.keys() if recorded[f] != now[f])
    changed += [f"{f} (new)" for f in sorted(now.keys() - recorded.keys())]
    changed += [f"{f} (deleted)" for f in sorted(recorded.keys() - now.keys())]
    if changed:
        shown = ", ".join(changed[:5]) + (f" and {len(changed) - 5} more" if len(changed) > 5
                                          else "")
        raise SweepError(
            f"the code or configs in {root} changed since this multirun started ({shown}); "
            f"this job would run with them, unlike the jobs before it. Rerun the sweep (its "
            f"finished jobs are skipped), or run sweeps from a frozen copy of the tree "
            f"(docs/experiments.md, Resume); sweep_source_check=false turns this off")


def check_job_source(cfg: DictConfig) -> None:
    """For train.py's main(): check_source for a multirun job (see SweepCallback)."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if not HydraConfig.initialized() or HydraConfig.get().mode != RunMode.MULTIRUN:
        return
    if cfg.get("sweep_source_check", True):
        check_source(HydraConfig.get().sweep.dir)


def load_run_config(run_dir: str | Path) -> DictConfig | None:
    """The config a run folder was made with (RunDir.config), or None."""
    path = RunDir(run_dir).config
    return OmegaConf.load(path) if path.exists() else None


def missing(run_dir: str | Path, cfg: DictConfig | None = None) -> list[str]:
    """Why the run in run_dir is not finished: the missing metrics.json keys, or a one-item
    list naming the problem; [] for a finished run. cfg defaults to the run's saved config."""
    run_dir = Path(run_dir)
    path = RunDir(run_dir).metrics
    if not path.exists():
        return ["no metrics.json"]
    try:
        metrics = json.loads(path.read_text())
    except (OSError, ValueError):
        return ["metrics.json is not valid JSON"]
    cfg = cfg if cfg is not None else load_run_config(run_dir)
    if cfg is None:
        return [f"no {RunDir(run_dir).config.name}"]
    absent = sorted(required_keys(cfg) - set(metrics) - set(metrics.get("skipped_metrics") or {}))
    if absent:
        return absent
    if metrics.get("pruned_at_step") is not None:
        return [f"pruned at step {metrics['pruned_at_step']} by the search's pruner"]
    max_steps = int(cfg.trainer.get("max_steps", -1) or -1)
    if is_learned(cfg) and max_steps > 0 and int(metrics["steps"] or 0) < max_steps:
        return [f"steps {metrics['steps']} < trainer.max_steps {max_steps}"]
    return []


def finished(run_dir: str | Path, cfg: DictConfig | None = None) -> bool:
    """Whether run_dir holds a complete metrics.json: every key of required_keys(cfg), and for
    a trained model steps >= trainer.max_steps (when max_steps > 0). cfg defaults to the
    run's saved .hydra/config.yaml."""
    return not missing(run_dir, cfg)


def other_data(run_dir: str | Path, cfg: DictConfig) -> str | None:
    """Why the run in run_dir is not of the data `cfg` reads (None when it is): its saved
    config reads other files (data_identity: another fingerprint, else other paths), or its
    metrics.json's `data` (written at training time) has a fingerprint other than that of
    cfg's files now (the files at that path changed)."""
    saved = load_run_config(run_dir)
    if saved is None:
        return None
    want = data_identity(cfg)
    have = data_identity(saved)
    try:
        recorded = json.loads(RunDir(run_dir).metrics.read_text()).get("data")
    except (OSError, ValueError, AttributeError):
        recorded = None
    if isinstance(recorded, dict) and recorded.get("fingerprint"):
        have = recorded
    return None if same_data(have, want) else \
        f"it holds a run on other data ({data_text(have)}, not {data_text(want)})"


def skip_finished(cfg: DictConfig, run_dir: str | Path) -> bool:
    """For train.py's main(): True (after printing why) when this is a multirun job whose run
    folder is already finished on the job's data, so the job can return without training.
    Single runs (their folder is new) and `resume=true` runs are never skipped. A folder
    finished on other data (other_data) is an error: training would replace that run, and
    skipping would report it as this job's."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if not HydraConfig.initialized() or HydraConfig.get().mode != RunMode.MULTIRUN:
        return False
    if cfg.get("resume") or not finished(run_dir, cfg):
        return False
    why = other_data(run_dir, cfg)
    if why:
        raise SystemExit(f"error: {run_dir} is finished, but {why}; this job would replace "
                         f"or pool with it. Folder names leave out {', '.join(DATA_KEYS)}: "
                         "give each data its own hydra.sweep.dir (or move that run away)")
    print(f"skipped (finished): {run_dir}", flush=True)
    return True


# Other reasons a multirun job returns without training, for SweepCallback's counts: each
# takes a Job and gives a short reason or None. src.experiments.records (imported by src.train) adds
# "recorded in <campaign file>" for results=<campaign>.
SKIP_CHECKS: list[Callable[[Job], str | None]] = []


def skip_reason(job: Job) -> str | None:
    """The first reason of SKIP_CHECKS why `job` will not train, or None."""
    return next((why for check in SKIP_CHECKS if (why := check(job))), None)


@dataclass
class Job:
    """One job of a multirun: its overrides, its run folder, its composed config."""

    overrides: list[str]
    run_dir: Path
    cfg: DictConfig

    @property
    def finished(self) -> bool:
        return finished(self.run_dir, self.cfg)


def sweep_jobs(config: DictConfig, config_loader) -> list[Job]:
    """The jobs Hydra's basic sweeper launches for the multirun master `config` (the
    experiment's hydra.sweeper.params, then the command line, a later key replacing an
    earlier one), each composed as the launcher composes it."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    params = config.hydra.sweeper.get("params") or {}
    arguments = [f"{k}={v}" for k, v in params.items()]
    arguments += list(config.hydra.overrides.task)
    parser = OverridesParser.create(config_loader=config_loader)
    batches = BasicSweeper.split_arguments(parser.parse_overrides(arguments), None)
    sweep_dir = Path(str(config.hydra.sweep.dir))
    jobs = []
    for overrides in batches[0]:
        job_cfg = config_loader.load_sweep_config(config, list(overrides))
        run_dir = sweep_dir / str(job_cfg.hydra.sweep.subdir)
        jobs.append(Job(list(overrides), run_dir, job_cfg))
    return jobs


def check_requirements(jobs: list[Job], require: list[str]) -> None:
    """Raise SweepError naming the first job where a config key of `require` is null/false."""
    for job in jobs:
        for key in require:
            if not OmegaConf.select(job.cfg, key, default=None):
                raise SweepError(
                    f"this sweep needs {key} to be set, and it is "
                    f"{OmegaConf.select(job.cfg, key, default=None)!r} for the job "
                    f"{' '.join(job.overrides)}; add {key}=<value> to the command")


def check_folders(jobs: list[Job]) -> None:
    """Raise SweepError when two jobs share a run folder: their overrides differ only in
    keys that folder names leave out (e.g. dataset.path=a.npz,b.npz), and the second would
    be skipped as finished (or race the first) instead of training on its own data."""
    seen: dict[Path, Job] = {}
    for job in jobs:
        first = seen.setdefault(job.run_dir, job)
        if first is not job:
            raise SweepError(
                f"two jobs of this multirun write into one run folder, {job.run_dir}: "
                f"{' '.join(first.overrides)} and {' '.join(job.overrides)} (folder names "
                f"leave out {', '.join(DATA_KEYS)}, threads and results). Run one multirun "
                "per data, each with its own hydra.sweep.dir, or name the folders by job: "
                "hydra.sweep.subdir='job${hydra.job.num}'")


def only_hydras_files(run_dir: Path, log_name: str) -> bool:
    """Whether the folder run_dir holds nothing but what Hydra writes into a job's folder
    before the job runs: `.hydra/` with Hydra's config files (src.run.guard.HYDRA_FILES)
    and the job's log file `log_name` (<hydra.job.name>.log)."""
    from src.run.guard import HYDRA_FILES

    for entry in run_dir.iterdir():
        if entry.is_symlink() or not (entry.is_dir() if entry.name == ".hydra"
                                      else entry.is_file() and entry.name == log_name):
            return False
        if entry.name == ".hydra" and any(f.is_symlink() or not f.is_file() or
                                          f.name not in HYDRA_FILES for f in entry.iterdir()):
            return False
    return True


def remove_empty_up_to(folder: Path, top: Path) -> None:
    """Remove folder and each of its parents below top while they are empty."""
    while folder != top and top in folder.parents and folder.is_dir() and \
            not any(folder.iterdir()):
        folder.rmdir()
        folder = folder.parent


# What a multirun writes into its sweep folder before a job runs: Hydra's multirun.yaml and
# SweepCallback's source record.
SWEEP_FILES = ("multirun.yaml", SOURCE_FILE)


class SweepCallback(Callback):
    """Checks a multirun before it starts and reports how many of its jobs are skipped.

    on_multirun_start: records the source fingerprint of src/ and conf/ in the sweep folder
    (each job refuses to start if it changed: check_job_source), composes every job (as the
    basic sweeper will), raises SweepError if a key of `require` is unset in one (e.g.
    dataset.eval.nominal_class for paper_anomaly) or two jobs share a folder (check_folders),
    and prints how many jobs are already finished in the sweep folder (skipped by train.py).
    Hydra turns an exception of a callback into a warning and launches the jobs anyway: a
    job of a shared folder then stops in skip_finished (other_data).
    on_job_end: a job skipped as recorded (results=<campaign>, skip_reason) leaves nothing
    behind: its folder, when this multirun made it and it holds only Hydra's files
    (only_hydras_files), is removed, with the parent folders that this leaves empty.
    on_multirun_end: prints how many jobs were skipped, finished now, and are still
    unfinished; removes the sweep folder when this multirun made it and it holds nothing but
    SWEEP_FILES (every job was skipped as recorded), and says so.
    """

    def __init__(self, require: list[str] | None = None):
        self.require = list(require or [])
        self.jobs: list[Job] = []
        self.done_before: set[Path] = set()
        self.skipped: dict[Path, str] = {}  # jobs skip_reason skips: their reasons
        self.existed: set[Path] = set()  # the job folders there before the multirun
        self.new_sweep_dir = False  # whether the multirun made its sweep folder

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        from hydra.core.global_hydra import GlobalHydra

        from src.experiments.optuna_sweeper import PLUGIN, register_plugin

        if OmegaConf.select(config, "hydra.sweeper._target_") == PLUGIN:
            register_plugin()  # before Hydra instantiates the sweeper (it calls us first)

        self.new_sweep_dir = not Path(str(config.hydra.sweep.dir)).exists()
        record_source(config.hydra.sweep.dir)
        if not str(config.hydra.sweeper.get("_target_", "")).endswith("BasicSweeper"):
            return  # another sweeper chooses its jobs itself
        self.jobs = sweep_jobs(config, GlobalHydra.instance().config_loader())
        check_requirements(self.jobs, self.require)
        check_folders(self.jobs)
        self.done_before = {j.run_dir for j in self.jobs if j.finished}
        self.skipped = {j.run_dir: why for j in self.jobs
                        if j.run_dir not in self.done_before and (why := skip_reason(j))}
        self.existed = {j.run_dir for j in self.jobs if j.run_dir.exists()}
        reasons = "".join(f", {n} {why}, skipped" for why, n in
                          Counter(self.skipped.values()).items())
        print(f"sweep: {len(self.jobs)} jobs in {config.hydra.sweep.dir}; "
              f"{len(self.done_before)} already finished, skipped{reasons}", flush=True)

    def on_job_end(self, config: DictConfig, job_return: Any = None, **kwargs: Any) -> None:
        """Remove the folder of a job skipped as recorded (see the class)."""
        from hydra.core.utils import JobStatus

        run_dir = Path(os.path.abspath(str(config.hydra.runtime.output_dir)))
        job = next((j for j in self.jobs if Path(os.path.abspath(j.run_dir)) == run_dir), None)
        if job is None or job.run_dir not in self.skipped or job.run_dir in self.existed or \
                getattr(job_return, "status", None) != JobStatus.COMPLETED:
            return
        if run_dir.is_dir() and only_hydras_files(run_dir, f"{config.hydra.job.name}.log"):
            shutil.rmtree(run_dir)
            remove_empty_up_to(run_dir.parent, Path(os.path.abspath(str(config.hydra.sweep.dir))))

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        if not self.jobs:
            return
        open_jobs = [j for j in self.jobs if not j.finished and j.run_dir not in self.skipped]
        new = len(self.jobs) - len(open_jobs) - len(self.done_before) - len(self.skipped)
        other = f", {len(self.skipped)} skipped (recorded)" if self.skipped else ""
        print(f"sweep: {len(self.jobs)} jobs: {len(self.done_before)} skipped (finished "
              f"before){other}, {new} finished now, {len(open_jobs)} not finished", flush=True)
        for j in open_jobs:
            print(f"  not finished ({', '.join(missing(j.run_dir, j.cfg))}): {j.run_dir}")
        sweep_dir = Path(str(config.hydra.sweep.dir))
        if self.new_sweep_dir and sweep_dir.is_dir() and \
                all(p.name in SWEEP_FILES and p.is_file() for p in sweep_dir.iterdir()):
            shutil.rmtree(sweep_dir)
            why = "; ".join(sorted(set(self.skipped.values()))) or "every job skipped"
            print(f"sweep: no job wrote a run ({why}): removed the sweep folder {sweep_dir}",
                  flush=True)


def plan(overrides: list[str], config_dir: str | Path | None = None) -> list[Job]:
    """The jobs of `python -m src.train -m <overrides>`, composed without running anything."""
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.types import RunMode

    config_dir = Path(config_dir or CONF)
    with initialize_config_dir(config_dir=str(config_dir), version_base="1.3"):
        loader = GlobalHydra.instance().config_loader()
        master = loader.load_configuration("config", overrides, run_mode=RunMode.MULTIRUN)
        return sweep_jobs(master, loader)


def main(argv: list[str] | None = None) -> None:
    """List the jobs of a multirun and whether each is finished; run nothing."""
    argv = sys.argv[1:] if argv is None else argv
    usage = (f"usage: {python()} -m src.sweep <the overrides of a multirun> "
             "[hydra.sweep.dir=<folder>]  (lists its jobs; runs nothing)")
    if argv and argv[0] in ("-h", "--help"):
        print(usage)
        raise SystemExit(0)
    if not argv:
        raise SystemExit(usage)
    jobs = plan(argv)
    for callback in (jobs[0].cfg.hydra.get("callbacks") or {}).values() if jobs else []:
        if str(callback.get("_target_", "")).endswith("SweepCallback"):
            try:
                check_requirements(jobs, list(callback.get("require") or []))
            except SweepError as e:
                raise SystemExit(f"error: {e}") from None
    for j in jobs:
        print(f"{'finished' if j.finished else 'to run  '}  {j.run_dir}")
    done = sum(j.finished for j in jobs)
    print(f"{len(jobs)} jobs, {done} finished, {len(jobs) - done} to run")
