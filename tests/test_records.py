"""Run records (src.experiments.records): a record round trip, export skipping unfinished and recorded
runs, a results=<campaign> multirun that records, skips and retrains on another code hash,
the report from records equal to the report from the run folders, the mixing warnings."""

from __future__ import annotations

import json
import multiprocessing
import shutil
from pathlib import Path
from unittest.mock import patch

import pytest

from src.experiments import records
from src.experiments.report import _read_run, from_records, report
from tests.conftest import REPO, multirun

# Smallest runs: one step, a one-layer CNN with L = 4, one thread, no downstream evaluation.
TINY = ["debug=tiny", "model/encoder=tiny_cnn", "trainer.max_steps=1", "eval.after_train=false"]
EXCLUDE = ("hydra.job.config.override_dirname.exclude_keys=[seed,results,results_root,"
           + ",".join(o.split("=")[0] for o in TINY) + "]")
HASH = "a" * 40  # the src/ + conf/ hash these tests pretend (other sessions edit the tree)


def _args(sweep_dir: Path, results: Path, seeds: str = "0,1") -> list[str]:
    return ["dataset=basicmotions", f"seed={seeds}", *TINY, "results=camp",
            f"results_root={results}", f"hydra.sweep.dir={sweep_dir}", EXCLUDE]


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """A 2-job multirun with results=camp under a temporary results root (module-wide:
    the later tests read it)."""
    base = tmp_path_factory.mktemp("records")
    with patch.object(records, "source_hash", lambda root=None: HASH):
        multirun(_args(base / "sweep", base / "results"))
    return base


def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_a_multirun_records_its_jobs_then_skips_them_and_retrains_on_other_code(campaign,
                                                                               capsys):
    runs = campaign / "results" / "camp" / "runs.jsonl"
    first = _lines(runs)
    assert [r["seed"] for r in first] == [0, 1]
    assert all(r["code"]["source_hash"] == HASH and r["campaign"] == "camp" for r in first)
    assert all(len(json.dumps(r)) < 8000 for r in first)  # compact: no checkpoint, no events
    assert not (REPO / "results" / "camp").exists()  # the repository's results/ untouched

    # the same sweep into a new folder (another machine, no outputs/): both jobs are skipped
    # by their records, without training
    with patch.object(records, "source_hash", lambda root=None: HASH):
        multirun(_args(campaign / "again", campaign / "results"))
    out = capsys.readouterr().out
    assert f"sweep: 2 jobs in {campaign / 'again'}; 0 already finished, skipped, 2 " \
           f"recorded in {runs}, skipped" in out
    assert f"skipped: record exists in {runs} (line 1)" in out
    assert f"skipped: record exists in {runs} (line 2)" in out
    assert "0 skipped (finished before), 2 skipped (recorded), 0 finished now, " \
           "0 not finished" in out
    assert not list((campaign / "again").rglob("metrics.json"))  # nothing trained
    assert not list((campaign / "again").rglob("checkpoints"))
    assert _lines(runs) == first

    # src/ or conf/ changed: the record is not this job's; it trains and is recorded anew
    with patch.object(records, "source_hash", lambda root=None: "b" * 40):
        multirun(_args(campaign / "new_code", campaign / "results", seeds="0"))
    out = capsys.readouterr().out
    assert f"not skipped: {runs} line 1 records this job with code aaaaaaaaaa" in out
    assert len(list((campaign / "new_code").rglob("metrics.json"))) == 1
    after = _lines(runs)
    assert len(after) == 3 and after[2]["code"]["source_hash"] == "b" * 40
    assert after[:2] == first


def test_a_record_holds_what_the_run_folder_holds(campaign, tmp_path):
    run_dir = next((campaign / "sweep").rglob("seed1"))
    rec = records.record_of(run_dir, "c", "sweep/x/seed1")
    env = json.loads((run_dir / "environment.json").read_text())
    code = env.pop("code")
    assert rec["metrics"] == json.loads((run_dir / "metrics.json").read_text())
    assert rec["environment"] == env and rec["code"] == code
    assert code["source_hash"] == HASH and code["commit"]
    assert "seed=1" in rec["overrides"] and "results=camp" in rec["overrides"]
    assert rec["seed"] == 1 and rec["threads"] == 1 and rec["job"] == 1
    assert rec["choices"]["dataset"] == "basicmotions" and rec["choices"]["model"] == "tsrep"
    assert rec["environment"]["machine"]["cpu"]

    path = tmp_path / "c" / "runs.jsonl"
    assert records.append_record(path, rec)
    assert not records.append_record(path, dict(rec, recorded="later"))  # same identity
    (back,), problems = records.read_records(path)
    assert problems == [] and back.pop("_line") == 1 and back == rec
    # the report's view of the record is its view of the folder
    ours = _read_run(run_dir)
    theirs = from_records(tmp_path / "c")[0][0]
    for name in ("metrics", "overrides", "choices", "job_num", "report_metrics", "finished",
                 "environment", "code", "threads", "data"):
        assert getattr(theirs, name) == getattr(ours, name), name
    assert rec["data"] == {"paths": {}, "fingerprint": None, "files": None, "bytes": None}


def test_record_job_records_a_finished_run_once_and_no_unfinished_one(campaign, tmp_path,
                                                                     capsys):
    from omegaconf import OmegaConf

    cfg = OmegaConf.create({"results": "camp", "results_root": str(campaign / "results")})
    runs = campaign / "results" / "camp" / "runs.jsonl"
    before = runs.read_text()
    finished = next((campaign / "sweep").rglob("seed0"))
    with patch.object(records, "source_hash", lambda root=None: HASH):
        records.record_job(cfg, finished)  # what a rerun into its sweep folder does
        records.record_job(cfg, tmp_path)  # no metrics.json
        records.record_job(OmegaConf.create({"results": None}), finished)  # option off
    out = capsys.readouterr().out
    assert f"already recorded in {runs}: {finished}" in out
    assert f"not recorded in {runs} (unfinished: no metrics.json): {tmp_path}" in out
    assert runs.read_text() == before
    with pytest.raises(SystemExit, match="results=../x: campaign '../x'"):
        records.record_job(OmegaConf.create({"results": "../x"}), finished)


def test_export_skips_unfinished_and_recorded_runs(campaign, tmp_path, capsys):
    sweep = campaign / "sweep"
    # an unfinished job: Hydra's folder without metrics.json
    (sweep / "dataset=other" / "seed0" / ".hydra").mkdir(parents=True)
    try:
        records.main(["export", str(sweep), "--campaign", "exp", "--root", str(tmp_path)])
        out = capsys.readouterr().out
        assert "2 records added, 0 already there, 1 runs unfinished" in out
        assert "not exported (unfinished: no metrics.json)" in out and "dataset=other" in out
        path = tmp_path / "exp" / "runs.jsonl"
        exported = _lines(path)
        assert [r["seed"] for r in exported] == [0, 1]
        assert exported[0]["run"].startswith("sweep/") and exported[0]["campaign"] == "exp"

        records.main(["export", str(sweep), "--campaign", "exp", "--root", str(tmp_path)])
        assert "0 records added, 2 already there, 1 runs unfinished" in capsys.readouterr().out
        assert len(_lines(path)) == 2
    finally:
        import shutil

        shutil.rmtree(sweep / "dataset=other")
    with pytest.raises(SystemExit, match="campaign 'a/b'"):
        records.main(["export", str(sweep), "--campaign", "a/b", "--root", str(tmp_path)])


def test_the_report_from_records_equals_the_report_from_the_run_folders(campaign, tmp_path):
    folder = tmp_path / "from_records"
    out = records.export(campaign / "sweep", "from_records", tmp_path)
    assert len(out.written) == 2
    rows_runs = report(campaign / "sweep")
    rows_records = report(folder)
    assert [r.label for r in rows_records] == [r.label for r in rows_runs]
    table = (campaign / "sweep" / "report.csv").read_text()
    assert "cluster/nmi mean" in table
    assert (folder / "report.csv").read_text() == table
    md = (folder / "report.md").read_text()
    assert f"Runs from the records of {folder / 'runs.jsonl'}" in md
    assert "Warning" not in md  # one code version, one environment, one thread count
    assert (folder / "report_cluster_nmi.png").stat().st_size > 0


def test_the_report_warns_about_mixed_tables_and_bad_lines(campaign, tmp_path, capsys):
    rec = records.record_of(next((campaign / "sweep").rglob("seed0")), "mix", "s/seed0")
    other = json.loads(json.dumps(rec))
    other.update(seed=1, threads=2, run="s/seed1", code=dict(rec["code"], source_hash="c" * 40))
    other["metrics"]["seed"] = 1
    other["environment"]["torch"] = "0.0.1"
    other["environment"]["machine"]["cpu"] = "Other CPU"
    path = tmp_path / "mix" / "runs.jsonl"
    path.parent.mkdir()
    path.write_text(json.dumps(rec) + "\n{not json\n" + json.dumps(other) + "\n[1, 2]\n")
    rows = report(path.parent)
    assert len(rows) == 1 and len(rows[0].runs) == 2  # the table is still made
    md = (path.parent / "report.md").read_text()
    err = capsys.readouterr().err
    for text in (f"{path}:2: not valid JSON", f"{path}:4: not a run record",
                 "mixes code versions (src/ + conf/ hash): aaaaaaaaaa",
                 "cccccccccc (commit", "mixes library versions: torch", "torch 0.0.1: 1 run;",
                 "mixes CPU models", "Other CPU: 1 run", "mixes thread counts: 1: 1 run; "
                 "2: 1 run; rows mixing them"):
        assert text in md and text in err, text
    # a record from other libraries is not this job's either
    match = records.find_job([records.normalise(other) | {"_line": 3}], other["overrides"],
                             1, "c" * 40)
    assert match.found is None and "torch 0.0.1 there" in match.other[0][1]
    assert records.find_job([records.normalise(rec) | {"_line": 1}], rec["overrides"], 0,
                            HASH).found is not None


def test_identity_ignores_order_launcher_threads_and_data_paths():
    a = ["dataset=uci_robot", "seed=0", "threads=1", "dataset.root=/a", "results=x",
         "model.bank.mode=online"]
    b = ["+model.bank.mode=online", "threads=2", "dataset.root=/elsewhere", "dataset=uci_robot"]
    assert records.identity_overrides(a) == records.identity_overrides(b) == (
        "dataset=uci_robot", "model.bank.mode=online")
    assert records.identity_overrides(a) != records.identity_overrides(["dataset=uci_robot"])


def test_first_format_records_are_read_and_never_matched():
    found, problems = records.read_records(REPO / "results" / "bank_modes" / "runs.jsonl")
    assert problems == [] and len(found) == 44  # 45 lines less one duplicate (a0a6025)
    assert {r["code"]["commit"] for r in found} == {"2a30956", "9a52f11"}
    assert all(r["code"]["source_hash"] is None and r["threads"] == 1 for r in found)
    seed0 = [r for r in found if r["seed"] == 0]
    match = records.find_job(seed0, seed0[0]["overrides"], 0, records.source_hash())
    assert match.found is None and match.other


def _append_many(args: tuple[Path, int]) -> None:
    path, worker = args
    for i in range(25):
        records.append_record(path, {"overrides": [f"w={worker}"], "seed": i,
                                     "code": {"source_hash": "x"}, "metrics": {"v": "y" * 500}})


def test_parallel_appends_keep_every_line_whole(tmp_path):
    path = tmp_path / "runs.jsonl"
    with multiprocessing.get_context("fork").Pool(4) as pool:
        pool.map(_append_many, [(path, w) for w in range(4)] * 2)  # each worker twice
    found, problems = records.read_records(path)
    assert problems == []
    assert sorted((r["overrides"][0], r["seed"]) for r in found) == sorted(
        (f"w={w}", i) for w in range(4) for i in range(25))


def test_one_source_hash_from_two_commits_is_one_code_version(campaign, tmp_path):
    from src.experiments.report import group, mixing

    rec = records.record_of(next((campaign / "sweep").rglob("seed0")), "same", "s/seed0")
    later = json.loads(json.dumps(rec))
    later.update(seed=1, run="s/seed1", code=dict(rec["code"], commit="fffffff", dirty=False))
    later["metrics"]["seed"] = 1
    path = tmp_path / "same" / "runs.jsonl"
    path.parent.mkdir()
    path.write_text(json.dumps(rec) + "\n" + json.dumps(later) + "\n")
    runs, problems = from_records(path.parent)
    assert problems == [] and mixing(group(runs, path.parent)) == []
    later["code"]["source_hash"] = None  # a record without a hash cannot be said the same
    path.write_text(json.dumps(rec) + "\n" + json.dumps(later) + "\n")
    (warning,) = mixing(group(from_records(path.parent)[0], path.parent))
    assert "commit fffffff (no source hash): 1 run" in warning
    assert f"aaaaaaaaaa (commit {rec['code']['commit']}" in warning


def test_the_report_keeps_only_the_runs_where_asked(campaign, tmp_path):
    """--where model.bank.mode=online: the rows of the other modes go, the cells of the kept
    rows are those of their own runs, and the header says what was kept."""
    rec = records.record_of(next((campaign / "sweep").rglob("seed0")), "modes", "s/seed0")
    lines = []
    for i, (mode, nmi) in enumerate([("online", 0.5), ("epoch", 0.9), ("online", 0.7)]):
        r = json.loads(json.dumps(rec))
        r.update(seed=i, run=f"s/{mode}/seed{i}",
                 overrides=[o for o in r["overrides"] if not o.startswith("seed=")]
                 + [f"model.bank.mode={mode}", f"seed={i}"])
        r["metrics"].update({"seed": i, "cluster/nmi": nmi})
        lines.append(json.dumps(r))
    folder = tmp_path / "modes"
    folder.mkdir()
    (folder / "runs.jsonl").write_text("\n".join(lines) + "\n")
    assert len(report(folder, metrics=["cluster/nmi"])) == 2
    rows = report(folder, metrics=["cluster/nmi"], where=["model.bank.mode=online"])
    assert len(rows) == 1 and [r.metrics["cluster/nmi"] for r in rows[0].runs] == [0.5, 0.7]
    assert "only those with model.bank.mode=online" in (folder / "report.md").read_text()
    assert "0.600 ± 0.141 (n=2)" in (folder / "report.md").read_text()
    with pytest.raises(SystemExit, match="none of the 3 runs"):
        report(folder, where=["model.bank.mode=bogus"])
    rows = report(folder, metrics=["cluster/nmi"], where=["model.bank.mode!=online"])
    assert len(rows) == 1 and [r.metrics["cluster/nmi"] for r in rows[0].runs] == [0.9]
    with pytest.raises(SystemExit, match="none of the 3 runs"):  # every run sets the mode
        report(folder, where=["!model.bank.mode"])
    rows = report(folder, metrics=["cluster/nmi"], where=["!dataset.problems", "!+x"])
    assert sorted(m.metrics["cluster/nmi"] for r in rows for m in r.runs) == [0.5, 0.7, 0.9]
    with pytest.raises(SystemExit, match="key!=value or !key"):
        report(folder, where=["model.bank.mode"])


def test_over_pools_the_folds_of_a_kfold_protocol_into_one_row(campaign, tmp_path):
    """--over dataset.fold: the runs that differ only in their fold are one row, its cells
    mean ± std over the folds; another configuration stays its own row; a fold recorded twice
    is warned about, one seed over five folds is not."""
    rec = records.record_of(next((campaign / "sweep").rglob("seed0")), "folds", "s/seed0")
    lines = []
    jobs = [("tsrep_l100", f, 0.9 + 0.01 * f) for f in range(5)] + [("tsrep_l512", 0, 0.5)]
    for cls, fold, acc in jobs:
        r = json.loads(json.dumps(rec))
        r.update(seed=0, run=f"s/{cls}/fold{fold}",
                 overrides=[o for o in r["overrides"] if not o.startswith("seed=")]
                 + [f"classification={cls}", f"dataset.fold={fold}", "seed=0"])
        r["metrics"].update({"seed": 0, "classify/acc": acc})
        lines.append(json.dumps(r))
    folder = tmp_path / "folds"
    folder.mkdir()
    (folder / "runs.jsonl").write_text("\n".join(lines) + "\n")
    assert len(report(folder, metrics=["classify/acc"])) == 6  # one row per fold
    rows = report(folder, metrics=["classify/acc"], over=["dataset.fold"])
    assert [len(r.runs) for r in rows] == [5, 1]
    mean, std, n = rows[0].stats("classify/acc")
    assert (round(mean, 6), round(std, 6), n) == (0.92, round(0.01 * (2.5 ** 0.5), 6), 5)
    text = (folder / "report.md").read_text()
    assert "0.920 ± 0.016 (n=5)" in text and "the values of dataset.fold" in text
    assert "more than once" not in text
    (folder / "runs.jsonl").write_text("\n".join([*lines, lines[3]]) + "\n")  # fold 3 twice
    report(folder, metrics=["classify/acc"], over=["dataset.fold"])
    assert "holds seed 0 dataset.fold=3 more than once" in (folder / "report.md").read_text()
    # a key that no run sets (a typo) is an error, not a table that silently pools nothing
    with pytest.raises(SystemExit, match=r"--over dataset.folds: none of the 7 runs"):
        report(folder, metrics=["classify/acc"], over=["dataset.folds"])


# --- the data a run read (issue 31) -----------------------------------------------------------

def _rec(seed: int = 0, data: dict | None = None, root: str | None = None,
         nmi: float = 0.5) -> dict:
    """A minimal record of a uci_robot run: `data` as given (None: an older record without
    it), `root` as its dataset.root override."""
    overrides = ["dataset=uci_robot", f"seed={seed}", *([f"dataset.root={root}"] if root else [])]
    rec = {"format": 2, "overrides": overrides, "seed": seed, "code": {"source_hash": HASH},
           "metrics": {"dataset": "uci_robot", "seed": seed, "cluster/nmi": nmi,
                       "train_time_s": 1.0}, "run": f"s/seed{seed}-{nmi}"}
    return rec if data is None else rec | {"data": data}


def _data(fp: str | None, root: str = "/x") -> dict:
    return {"paths": {"root": root}, "fingerprint": fp, "files": 1, "bytes": 1}


def test_data_identity_fingerprints_names_sizes_and_bytes_not_the_path(tmp_path):
    from omegaconf import OmegaConf

    root = tmp_path / "logs"
    (root / "fault").mkdir(parents=True)
    (root / "fault" / "s0.csv").write_text("time,fx\n0,1\n")
    (root / ".partial-123").mkdir()  # hidden: a killed pack's leftovers are not data
    (root / ".partial-123" / "x.npy").write_text("junk")

    def ident(where: Path | str, base: Path = tmp_path) -> dict:
        cfg = OmegaConf.create({"dataset": {"name": "folder", "root": str(where)}})
        return records.data_identity(cfg, base=base)

    first = ident(root)
    assert first["paths"] == {"root": str(root)} and first["files"] == 1
    assert first["bytes"] == len("time,fx\n0,1\n") and len(first["fingerprint"]) == 40
    assert ident("logs")["paths"] == first["paths"]  # relative: from the base folder
    (root / ".partial-123" / "x.npy").write_text("other junk")
    assert ident(root)["fingerprint"] == first["fingerprint"]
    shutil.copytree(root, tmp_path / "moved", ignore=shutil.ignore_patterns(".*"))
    assert ident(tmp_path / "moved")["fingerprint"] == first["fingerprint"]  # same archive
    (root / "fault" / "s0.csv").write_text("time,fx\n0,2\n")  # same size, one byte changed
    changed = ident(root)["fingerprint"]
    assert changed != first["fingerprint"]
    (root / "fault").rename(root / "normal")  # a class renamed: other labels, other data
    assert ident(root)["fingerprint"] not in (first["fingerprint"], changed)
    gone = ident(tmp_path / "nowhere")
    assert gone["fingerprint"] is None and gone["paths"] == {"root": str(tmp_path / "nowhere")}
    bundled = records.data_identity(OmegaConf.create({"dataset": {"name": "basicmotions"}}))
    assert bundled == {"paths": {}, "fingerprint": None, "files": None, "bytes": None}


def test_a_record_of_other_data_is_another_run_and_never_skips_a_job(tmp_path):
    path = tmp_path / "runs.jsonl"
    assert records.append_record(path, _rec(data=_data("f1")))
    assert not records.append_record(path, _rec(data=_data("f1", root="/moved")))
    assert records.append_record(path, _rec(data=_data("f2")))  # same overrides, other data
    found, _ = records.read_records(path)
    assert len(found) == 2
    hit = records.find_job(found, ["dataset=uci_robot", "seed=0"], 0, HASH, _data("f2", "/y"))
    assert hit.found is not None and hit.found["_line"] == 2
    miss = records.find_job(found, ["dataset=uci_robot", "seed=0"], 0, HASH, _data("f3"))
    assert miss.found is None and len(miss.other) == 2
    assert "other data (files f1 at /x, not files f3 at /x)" == miss.other[0][1]
    # an older record (no data): it stands for the files at its paths, so old campaigns
    # still skip their jobs there, and only there
    old = [records.normalise(_rec(root="/x")) | {"_line": 1}]
    assert records.find_job(old, old[0]["overrides"], 0, HASH, _data("f1")).found is not None
    assert records.find_job(old, old[0]["overrides"], 0, HASH, _data("f1", "/y")).found is None


def test_the_report_keeps_other_data_apart_and_older_records_with_theirs(tmp_path):
    from src.experiments.report import group, mixing

    folder = tmp_path / "c"
    folder.mkdir()
    lines = [_rec(0, root="/x", nmi=0.5),  # older record, files at /x
             _rec(1, data=_data("f1"), nmi=0.7),  # the same files at /x, fingerprinted
             _rec(0, data=_data("f2", "/y"), nmi=0.1)]  # another archive
    (folder / "runs.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines))
    rows = sorted(report(folder, metrics=["cluster/nmi"]), key=lambda r: r.dataset)
    assert [(r.dataset, len(r.runs)) for r in rows] == [("uci_robot (x)", 2),
                                                      ("uci_robot (y)", 1)]
    assert abs(rows[0].stats("cluster/nmi")[0] - 0.6) < 1e-12
    assert rows[1].stats("cluster/nmi")[0] == 0.1
    text = (folder / "report.md").read_text()
    assert "dataset uci_robot stands for 2 different data here, kept in different rows: " \
           "uci_robot (y): files f2 at /y, 1 run; uci_robot (x): files f1 at /x, 2 runs" in text
    assert "more than once" not in text
    # two archives of one file name: the fingerprint tells them apart in the dataset column
    lines[2]["data"] = _data("f2" + "0" * 38, "/z/x")
    (folder / "runs.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines))
    runs, _ = from_records(folder)
    names = sorted(r.dataset for r in group(runs, folder))
    assert names == ["uci_robot (x, files f1)", "uci_robot (x, files f2000000)"]
    assert len(mixing(group(runs, folder))) == 1


def test_the_committed_records_keep_one_data_per_dataset_name():
    """results/: every dataset name is one data (the docs tables keep their names)."""
    from src.experiments.report import group

    for path in sorted((REPO / "results").glob("*/runs.jsonl")):
        runs, problems = from_records(path.parent)
        rows = group(runs, path.parent)
        assert problems == [] and all(not r.shown for r in rows), path
