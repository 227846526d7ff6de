"""Run records: one JSON line per finished run in results/<campaign>/runs.jsonl (committed).

    python -m src.records export <outputs or sweep folder> --campaign <name> [--root <dir>]
    python -m src.train -m <sweep> results=<campaign>   # skips recorded jobs, records new ones
    python -m src.report results/<campaign>             # tables from the records alone

A record (FORMAT 2) holds what a table needs and what says where the numbers come from, no
checkpoint or event file (a few kB): `campaign`, `run` (<sweep folder name>/<job folder>),
`recorded` (UTC time), `overrides` (the run's .hydra/overrides.yaml without Hydra's own
keys), `seed`, `choices` (Hydra's config group choices), `job` (the job number in its
sweep), `report_metrics` (the experiment's report columns), `threads` (torch threads the
run trained with), `metrics` (metrics.json), `environment` (environment.json: Python,
library versions, platform, CPU) and `code` (`commit`, `dirty`: src/ or conf/ differ from
it, `source_hash`: a sha1 over the src.experiments.sweep.source_fingerprint of src/**/*.py and
conf/**/*.yaml, the code and configs the run was made with).

A record also holds `data`: what the run read (data_identity: the dataset's file paths
and a fingerprint of the files' names, sizes and bytes), so that two runs of one loader on
two archives are two datasets, never pooled (the same archive at another path is the same
data). Records without it (older ones) stand for the data at their overrides' paths.

A run's identity is its overrides without IDENTITY_IGNORED (launcher, results, thread and
data-path keys; sorted, so their order does not count), its seed, its code's source_hash
and its data (same_data): `export` never appends a second record of one identity. A sweep
job with `results=<campaign>` is skipped when the campaign holds a record of its identity made with
the same library versions; a record of the same job from other code or other library
versions is not used (the job trains anew, and the report warns that its table mixes
them). Records of the first, hand-written format (results/bank_modes, results/fidelity:
`code` a commit string, no source hash) are read as they are and never match a job.

The records root is `results_root` (conf/config.yaml) or $TSREP_RESULTS_ROOT, else the
repository's results/ (tests point it elsewhere).
"""

from __future__ import annotations

import argparse
import fcntl
import hashlib
import json
import math
import os
import platform
import re
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from omegaconf import DictConfig

from src.experiments.sweep import (
    DATA_PATH_KEYS,
    PROJECT_ROOT,
    SKIP_CHECKS,
    Job,
    data_identity,
    data_text,
    missing,
    same_data,
    source_fingerprint,
)
from src.run.layout import RunDir

FORMAT = 2
RUNS_FILE = "runs.jsonl"
RESULTS_ENV = "TSREP_RESULTS_ROOT"
# Overrides that change neither what a job computes nor its numbers' meaning: how it is
# launched and where it writes or reads its files. threads is recorded apart (`threads`)
# and the report warns when one table mixes thread counts.
IDENTITY_IGNORED = ("results", "results_root", "threads", "resume", "overwrite",
                    "sweep_source_check", "dataset.root", "dataset.path", "dataset.test_path",
                    "eval.svm_jobs", "callbacks.progress", "checkpoint.every_n_steps",
                    "checkpoint.every_minutes")
# environment.json keys that are not library versions
NOT_LIBRARIES = ("platform", "machine", "code")
CAMPAIGN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")


class RecordError(ValueError):
    """A record that cannot be made or read: a bad campaign name, a run folder without
    metrics.json, a runs.jsonl line that is not a record."""


# --- where records live ----------------------------------------------------------------------

def results_root(cfg: DictConfig | None = None) -> Path:
    """The folder holding results/<campaign>/: cfg.results_root, else $TSREP_RESULTS_ROOT,
    else <repository>/results."""
    given = cfg.get("results_root") if cfg is not None else None
    return Path(given or os.environ.get(RESULTS_ENV) or PROJECT_ROOT / "results")


def campaign_file(campaign: str, root: str | Path | None = None) -> Path:
    """root/<campaign>/runs.jsonl; RecordError for a name that is not one folder name."""
    if not isinstance(campaign, str) or not CAMPAIGN.fullmatch(campaign):
        raise RecordError(f"campaign {campaign!r}: use letters, digits, '_', '.' and '-' "
                          "(one folder name under results/)")
    return Path(root if root is not None else results_root()) / campaign / RUNS_FILE


# --- the code and library versions -----------------------------------------------------------

def source_hash(root: str | Path = PROJECT_ROOT) -> str:
    """sha1 of src.experiments.sweep.source_fingerprint(root): every src/**/*.py and conf/**/*.yaml."""
    files = source_fingerprint(root)
    return hashlib.sha1(json.dumps(files, sort_keys=True).encode()).hexdigest()


def _git(root: Path, *args: str) -> str | None:
    try:
        res = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True,
                             timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout.strip() if res.returncode == 0 else None


def code_version(root: str | Path = PROJECT_ROOT) -> dict[str, Any]:
    """{"commit": HEAD's short sha (None outside git), "dirty": whether src/ or conf/ differ
    from it (None outside git), "source_hash": source_hash(root)}; written into each run's
    environment.json by src.train."""
    root = Path(root)
    commit = _git(root, "rev-parse", "--short=7", "HEAD")
    status = _git(root, "status", "--porcelain", "--", "src", "conf") if commit else None
    return {"commit": commit, "dirty": bool(status) if status is not None else None,
            "source_hash": source_hash(root)}


def library_differences(env: dict[str, Any]) -> list[str]:
    """How the Python and library versions of a record's environment differ from this
    interpreter's ("torch 2.12.0 there, 2.13.0 here"); [] when they are the same."""
    from importlib import metadata

    out = []
    for name, version in env.items():
        if name in NOT_LIBRARIES:
            continue
        if name == "python":
            here: str | None = platform.python_version()
        else:
            try:
                here = metadata.version(name)
            except metadata.PackageNotFoundError:
                here = None
        if here != version:
            out.append(f"{name} {version} there, {here} here")
    return out


def libraries(env: dict[str, Any]) -> dict[str, Any]:
    """The Python and library versions of an environment.json object."""
    return {k: v for k, v in env.items() if k not in NOT_LIBRARIES}


# --- identity --------------------------------------------------------------------------------

def override_key(override: str) -> str:
    """"+a.b=1" -> "a.b" (Hydra's +/~ prefixes dropped)."""
    return override.lstrip("+~").partition("=")[0]


def identity_overrides(overrides: list[str]) -> tuple[str, ...]:
    """A run's overrides as its identity counts them: without seed, Hydra's keys and
    IDENTITY_IGNORED, a leading "+" dropped, sorted."""
    kept = {o.lstrip("+") for o in overrides
            if override_key(o) != "seed" and not override_key(o).startswith("hydra")
            and override_key(o) not in IDENTITY_IGNORED}
    return tuple(sorted(kept))


def identity(record: dict[str, Any]) -> tuple[tuple[str, ...], Any, str | None]:
    """(identity_overrides, seed, code source_hash) of a record (same_run adds its data)."""
    return (identity_overrides(record.get("overrides") or []), record.get("seed"),
            (record.get("code") or {}).get("source_hash"))


def same_run(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two records are of one run: one identity and the same data (same_data)."""
    return identity(a) == identity(b) and same_data(data_of(a), data_of(b))


# --- the data a run read ---------------------------------------------------------------------

def data_of_overrides(overrides: list[str]) -> dict[str, Any]:
    """The data of a record without `data` (older records): the paths its overrides name,
    no fingerprint."""
    paths = {override_key(o).removeprefix("dataset."): o.partition("=")[2] for o in overrides
             if override_key(o) in {f"dataset.{k}" for k in DATA_PATH_KEYS}}
    return {"paths": {k: v for k, v in paths.items() if v and v != "null"},
            "fingerprint": None, "files": None, "bytes": None}


def data_of(record: dict[str, Any]) -> dict[str, Any]:
    """A record's `data`, else (older records) data_of_overrides of its overrides."""
    data = record.get("data")
    return data if isinstance(data, dict) else data_of_overrides(
        [str(o) for o in record.get("overrides") or []])


def data_key(data: dict[str, Any]) -> str:
    """One string per distinct data: "files <fingerprint>", else "at <paths>" (paths
    without a fingerprint: older records, files not found)."""
    if data.get("fingerprint"):
        return f"files {data['fingerprint']}"
    return "at " + json.dumps(data.get("paths") or {}, sort_keys=True)


# --- one record ------------------------------------------------------------------------------

def _strict(value: Any) -> Any:
    """JSON-safe: NaN / inf become null, at every depth."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict(v) for v in value]
    return value


def read_json(path: Path) -> dict[str, Any]:
    try:
        obj = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise RecordError(f"{path} is not valid JSON ({e})") from None
    if not isinstance(obj, dict):
        raise RecordError(f"{path} holds a {type(obj).__name__}, not a JSON object")
    return obj


def _read_yaml(path: Path) -> Any:
    """A YAML file's contents (None when absent); RecordError naming it when unreadable."""
    if not path.is_file():
        return None
    try:
        return yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise RecordError(f"{path} is not readable YAML ({str(e).splitlines()[0]})") from None


def threads_of(cfg_threads: Any, env: dict[str, Any]) -> int | None:
    """The torch threads a run trained with: its `threads`, else (threads=null) the count
    torch had when environment.json was written."""
    if isinstance(cfg_threads, int) and cfg_threads > 0:
        return cfg_threads
    value = (env.get("machine") or {}).get("torch_threads")
    return value if isinstance(value, int) else None


def record_of(run_dir: str | Path, campaign: str | None = None,
              run: str | None = None) -> dict[str, Any]:
    """The record of the run in run_dir (see the module docstring); RecordError when it has
    no readable metrics.json. run: its label (default: the folder's last two parts)."""
    files = RunDir(run_dir)
    if not files.metrics.is_file():
        raise RecordError(f"{files.metrics} not found: the run did not finish")
    metrics = read_json(files.metrics)
    env = read_json(files.environment) if files.environment.is_file() else {}
    code = env.pop("code", None) or {"commit": None, "dirty": None, "source_hash": None}
    overrides = [str(o) for o in _read_yaml(files.overrides) or []
                 if not override_key(str(o)).startswith("hydra")]
    cfg = _read_yaml(files.config) or {}
    hydra = (_read_yaml(files.hydra / "hydra.yaml") or {}).get("hydra") or {}
    choices = {k: str(v) for k, v in ((hydra.get("runtime") or {}).get("choices") or {}).items()
               if v is not None and not k.startswith("hydra/")}
    job = (hydra.get("job") or {}).get("num")
    report = cfg.get("report") or {}
    seed = metrics.get("seed", cfg.get("seed"))
    path = Path(run_dir)
    data = metrics.get("data")  # written at training time where src.train does
    data = data if isinstance(data, dict) else data_identity(cfg)
    return _strict({
        "format": FORMAT, "campaign": campaign,
        "run": run or "/".join(path.absolute().parts[-2:]),
        "recorded": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "overrides": overrides, "seed": seed, "choices": choices,
        "job": job if isinstance(job, int) else None,
        "report_metrics": [str(m) for m in (report.get("metrics") or [])],
        "threads": threads_of(cfg.get("threads"), env),
        "metrics": metrics, "environment": env, "code": code, "data": data,
    })


# --- a runs.jsonl file -----------------------------------------------------------------------

def normalise(record: dict[str, Any]) -> dict[str, Any]:
    """A record of any format as FORMAT 2 (records of the first format: `code` a commit
    string, no seed, choices or threads of their own)."""
    rec = dict(record)
    code = rec.get("code")
    if not isinstance(code, dict):
        commit, _, note = str(code or "").partition(" ")
        rec["code"] = {"commit": commit or None, "dirty": None, "source_hash": None,
                       **({"note": note.strip("() ")} if note else {})}
    rec.setdefault("seed", (rec.get("metrics") or {}).get("seed"))
    if rec.get("threads") is None:
        given = [o.partition("=")[2] for o in rec.get("overrides") or [] if override_key(o) == "threads"]
        rec["threads"] = int(given[-1]) if given and given[-1].isdigit() else None
    rec.setdefault("environment", {})
    rec["data"] = data_of(rec)
    return rec


def parse_lines(text: str, path: Path) -> tuple[list[dict[str, Any]], list[str]]:
    """The records of a runs.jsonl text and, for every line that is not one, a problem
    naming the file and line (blank lines are allowed)."""
    records, problems = [], []
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except ValueError as e:
            problems.append(f"{path}:{number}: not valid JSON ({e}); line ignored")
            continue
        if not isinstance(rec, dict) or not isinstance(rec.get("metrics"), dict) \
                or not isinstance(rec.get("overrides", []), list):
            problems.append(f"{path}:{number}: not a run record (a JSON object with a "
                            "'metrics' object and an 'overrides' list); line ignored")
            continue
        rec = normalise(rec)
        rec["_line"] = number
        records.append(rec)
    return records, problems


def read_records(path: str | Path) -> tuple[list[dict[str, Any]], list[str]]:
    """(records, problems) of a runs.jsonl file (both empty when it does not exist); each
    record normalised, with `_line`: its line number."""
    path = Path(path)
    if not path.exists():
        return [], []
    return parse_lines(path.read_text(), path)


def _dumps(record: dict[str, Any]) -> str:
    clean = {k: v for k, v in record.items() if not k.startswith("_")}
    return json.dumps(_strict(clean), sort_keys=True, allow_nan=False)


def append_record(path: str | Path, record: dict[str, Any]) -> bool:
    """Append record as one line to path under an exclusive lock (fcntl; joblib runs jobs
    in parallel processes), unless a record of the same identity is there already; True
    when written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a+") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            f.seek(0)
            text = f.read()
            existing, _ = parse_lines(text, path)
            if any(same_run(r, record) for r in existing):
                return False
            f.write(("\n" if text and not text.endswith("\n") else "") + _dumps(record) + "\n")
            f.flush()
            os.fsync(f.fileno())
            return True
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


# --- export ----------------------------------------------------------------------------------

def run_folders(folder: str | Path) -> list[Path]:
    """Every run folder under `folder` (or folder itself): a folder with metrics.json or
    .hydra/, outside hidden folders such as .submitit; sorted."""
    folder = Path(folder)
    found = {p.parent for p in folder.rglob("metrics.json")}
    found |= {p.parent for p in folder.rglob(".hydra") if p.is_dir()}
    return sorted(p for p in found
                  if not any(part.startswith(".") for part in p.relative_to(folder).parts))


@dataclass
class Export:
    """What `export` did: the run folders recorded, already recorded, and not finished
    (with why), and the problems of the existing file."""

    path: Path
    written: list[Path] = field(default_factory=list)
    present: list[Path] = field(default_factory=list)
    unfinished: list[tuple[Path, str]] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)


def export(folder: str | Path, campaign: str, root: str | Path | None = None) -> Export:
    """Append the record of every finished run under `folder` to <root>/<campaign>/runs.jsonl,
    skipping the runs recorded there already (same identity) and unfinished ones."""
    folder = Path(folder)
    path = campaign_file(campaign, root)
    if not folder.is_dir():
        raise RecordError(f"{folder} is not a folder")
    out = Export(path)
    _, out.problems = read_records(path)
    for run_dir in run_folders(folder):
        why = missing(run_dir)
        if why:
            out.unfinished.append((run_dir, ", ".join(why)))
            continue
        rel = run_dir.relative_to(folder)
        label = "/".join((folder.absolute().name, *rel.parts))
        written = append_record(path, record_of(run_dir, campaign, label))
        (out.written if written else out.present).append(run_dir)
    return out


# --- the sweep option: results=<campaign> ----------------------------------------------------

def _job() -> tuple[list[str], str | None]:
    """The overrides of this Hydra job and its label (<sweep folder>/<job folder> in a
    multirun, the run folder's name otherwise); ([], None) outside Hydra."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if not HydraConfig.initialized():
        return [], None
    hc = HydraConfig.get()
    overrides = [str(o) for o in hc.overrides.task]
    if hc.mode == RunMode.MULTIRUN:
        return overrides, f"{Path(str(hc.sweep.dir)).name}/{hc.sweep.subdir}"
    return overrides, Path(str(hc.runtime.output_dir)).name


@dataclass
class Match:
    """A job's record in a campaign (`found`), and its records from other code or
    libraries (`other`: (record, why))."""

    found: dict[str, Any] | None
    other: list[tuple[dict[str, Any], str]]


def find_job(records: list[dict[str, Any]], overrides: list[str], seed: Any,
             code_hash: str, data: dict[str, Any] | None = None) -> Match:
    """The record among `records` of the job with these overrides and seed made by the code
    code_hash with this interpreter's library versions, on `data` (data_identity of the
    job's config; None: not compared)."""
    want = identity_overrides(overrides)
    found, other = None, []
    for rec in records:
        if identity_overrides(rec.get("overrides") or []) != want or rec.get("seed") != seed:
            continue
        theirs_data = data_of(rec)
        if data is not None and not same_data(theirs_data, data):
            other.append((rec, f"other data ({data_text(theirs_data)}, not {data_text(data)})"))
            continue
        theirs = rec["code"].get("source_hash")
        if theirs != code_hash:
            why = (f"code {theirs[:10]} (commit {rec['code'].get('commit')})" if theirs else
                   f"code of unknown source hash (commit {rec['code'].get('commit')})")
            other.append((rec, f"{why}, not {code_hash[:10]}"))
            continue
        diff = library_differences(rec.get("environment") or {})
        if diff:
            other.append((rec, "other libraries: " + "; ".join(diff)))
            continue
        found = found or rec
    return Match(found, other)


def _campaign_path(cfg: DictConfig) -> Path:
    """The runs.jsonl of cfg.results; SystemExit with one line for a bad campaign name."""
    try:
        return campaign_file(str(cfg.results), results_root(cfg))
    except RecordError as e:
        raise SystemExit(f"error: results={cfg.results}: {e}") from None


def _recorded(job: Job) -> str | None:
    """For src.experiments.sweep.SweepCallback's counts (src.experiments.sweep.SKIP_CHECKS): "recorded in <file>"
    when skip_recorded will skip this job."""
    cfg = job.cfg
    if not cfg.get("results"):
        return None
    try:
        path = campaign_file(str(cfg.results), results_root(cfg))
    except RecordError:
        return None  # the job says why
    found, _ = read_records(path)
    hit = find_job(found, job.overrides, cfg.get("seed"), source_hash(),
                   data_identity(cfg)).found
    return f"recorded in {path}" if hit is not None else None


SKIP_CHECKS.append(_recorded)


def skip_recorded(cfg: DictConfig) -> bool:
    """For train.py's main(): with `results=<campaign>`, True (after saying so) when the
    campaign holds this job's record (same overrides but IDENTITY_IGNORED, seed, source
    hash of src/ + conf/ and library versions), so the job returns without training."""
    if not cfg.get("results"):
        return False
    path = _campaign_path(cfg)
    records, problems = read_records(path)
    for p in problems:
        print(f"warning: {p}", file=sys.stderr, flush=True)
    overrides, _ = _job()
    match = find_job(records, overrides, cfg.get("seed"), source_hash(), data_identity(cfg))
    if match.found is not None:
        print(f"skipped: record exists in {path} (line {match.found['_line']})", flush=True)
        return True
    for rec, why in match.other:
        print(f"not skipped: {path} line {rec['_line']} records this job with {why}; "
              "training anew", flush=True)
    return False


def record_job(cfg: DictConfig, run_dir: str | Path) -> None:
    """For train.py's main(): with `results=<campaign>`, append the finished run's record to
    the campaign (once per identity); an unfinished run is not recorded, and says why."""
    if not cfg.get("results"):
        return
    path = _campaign_path(cfg)
    why = missing(run_dir)
    if why:
        print(f"not recorded in {path} (unfinished: {', '.join(why)}): {run_dir}", flush=True)
        return
    _, label = _job()
    if append_record(path, record_of(run_dir, str(cfg.results), label)):
        print(f"recorded in {path}: {run_dir}", flush=True)
    else:
        print(f"already recorded in {path}: {run_dir}", flush=True)


# --- command line ----------------------------------------------------------------------------

def main(argv: list[str] | None = None) -> None:
    """`python -m src.records export <folder> --campaign <name> [--root <dir>]`."""
    parser = argparse.ArgumentParser(prog="python -m src.records",
                                     description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    ex = sub.add_parser("export", help="append the records of the finished runs of a folder")
    ex.add_argument("folder", type=Path, help="an outputs/ or multirun folder, or one run")
    ex.add_argument("--campaign", required=True, help="results/<campaign>/runs.jsonl")
    ex.add_argument("--root", type=Path, default=None,
                    help=f"the results folder (default ${RESULTS_ENV} or <repo>/results)")
    args = parser.parse_args(argv)
    try:
        out = export(args.folder, args.campaign, args.root)
    except RecordError as e:
        raise SystemExit(f"error: {e}") from None
    for p in out.problems:
        print(f"warning: {p}", file=sys.stderr)
    for run_dir, why in out.unfinished:
        print(f"not exported (unfinished: {why}): {run_dir}")
    for run_dir in out.present:
        print(f"already recorded: {run_dir}")
    print(f"{out.path}: {len(out.written)} records added, {len(out.present)} already there, "
          f"{len(out.unfinished)} runs unfinished")
