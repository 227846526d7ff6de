"""The stored anomaly detector (numpy decision function = sklearn's, files without pickle,
written by the scoring of a run with a nominal class) and the online monitor
(`python -m src.monitor`) on replays: its alarms are the windows the offline computation
scores outside the bounds, its delay and false-alarm counts follow their definitions."""

from __future__ import annotations

import io
import json
import shutil
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import torch
from sklearn.preprocessing import normalize
from sklearn.svm import OneClassSVM

from src.data.series import DataError
from src.evaluation.anomaly import detect_anomalies
from src.evaluation.detector import JSON, NPZ, Detector, fit_detector
from tests.conftest import REPO

pytestmark = pytest.mark.usefixtures("one_thread")

W, EVERY = 100, 5


# ---------------------------------------------------------------- the detector


@pytest.mark.parametrize("seed", [0, 1])
def test_numpy_decision_function_equals_sklearn(seed):
    rng = np.random.default_rng(seed)
    z = rng.normal(size=(40, 6)) + [2, 0, 0, 0, 0, 1]
    x = normalize(z)
    ocsvm = OneClassSVM(kernel="rbf", gamma="scale", nu=0.5).fit(x)
    det = fit_detector(z, "a", 0)
    q = rng.normal(size=(25, 6)) * 1.5
    np.testing.assert_allclose(det.decision_function(q), ocsvm.decision_function(normalize(q)),
                               rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(det.score(q), -ocsvm.score_samples(normalize(q)),
                               rtol=1e-10, atol=1e-12)
    train = -ocsvm.score_samples(x)
    assert det.bounds == pytest.approx((train.mean() - 3 * train.std(),
                                        train.mean() + 3 * train.std()))
    assert det.n_train == 40 and det.nominal_class == "a"


def test_detect_anomalies_carries_the_detector_of_its_scores(tmp_path):
    rng = np.random.default_rng(2)
    z_train, z_test = rng.normal(size=(30, 4)), rng.normal(size=(20, 4))
    y_train, y_test = np.arange(30) % 2, np.arange(20) % 2
    z_test[y_test == 1] += 3.0
    result = detect_anomalies(z_train, y_train, z_test, y_test, nominal=0)
    np.testing.assert_allclose(result.detector.score(z_test), result.scores, rtol=1e-10)
    assert result.detector.bounds == result.bounds
    result.detector.save(tmp_path)
    with np.load(tmp_path / NPZ, allow_pickle=False) as f:  # plain arrays only
        assert sorted(f.files) == ["dual_coef", "support_vectors"]
    loaded = Detector.load(tmp_path)
    np.testing.assert_array_equal(loaded.score(z_test), result.detector.score(z_test))
    np.testing.assert_array_equal(loaded.is_anomalous(result.scores), result.predicted)


def test_scoring_stores_the_detector_with_a_nominal_class(tmp_path):
    from src.evaluation.tasks import evaluate_representations

    rng = np.random.default_rng(3)
    z, y = rng.normal(size=(24, 3)), np.arange(24) % 2
    cfg = {"nominal_class": "b", "classify": False, "cv10": False}
    evaluate_representations(z, y, z + 1.0, y, ["a", "b"], cfg, seed=0, out_dir=tmp_path,
                             plots=False)
    det = Detector.load(tmp_path)
    assert det.nominal_class == "b" and det.nominal_index == 1
    ref = detect_anomalies(z, y, z + 1.0, y, nominal=1)
    np.testing.assert_allclose(det.score(z + 1.0), ref.scores, rtol=1e-10)
    (tmp_path / NPZ).unlink()
    evaluate_representations(z, y, z, y, ["a", "b"], {**cfg, "nominal_class": None}, seed=0,
                             out_dir=tmp_path, plots=False)
    assert not (tmp_path / NPZ).exists()  # no nominal class: no detector


@pytest.mark.parametrize("damage, fragment", [
    ("missing", "not found"), ("format", "not a tsrep-detector/1 file"),
    ("shapes", "do not match"), ("json", "not readable JSON"), ("npz", "damaged detector")])
def test_a_bad_stored_detector_is_refused(tmp_path, damage, fragment):
    fit_detector(np.random.default_rng(0).normal(size=(10, 3))).save(tmp_path)
    meta = json.loads((tmp_path / JSON).read_text())
    if damage == "missing":
        (tmp_path / NPZ).unlink()
    elif damage == "format":
        (tmp_path / JSON).write_text(json.dumps({**meta, "format": "other"}))
    elif damage == "shapes":
        np.savez(tmp_path / NPZ, support_vectors=np.zeros((3, 3)), dual_coef=np.zeros(2))
    elif damage == "json":
        (tmp_path / JSON).write_text("{")
    else:
        (tmp_path / NPZ).write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(DataError, match=fragment):
        Detector.load(tmp_path)


# ---------------------------------------------------------------- the monitor


@pytest.fixture(scope="module")
def scored_run(trained_run, tmp_path_factory):
    """The tiny BasicMotions run (nominal class standing) scored by src.evaluate, which
    stores its detector."""
    from src.evaluate import main

    run = tmp_path_factory.mktemp("scored") / "run"
    shutil.copytree(trained_run, run)
    main([f"run_dir={run}", "eval.plots=false", "dataset.eval.classify=false"])
    assert (run / NPZ).is_file() and (run / JSON).is_file()
    return run


@pytest.fixture(scope="module")
def replay():
    """BasicMotions test series end to end: standing x3, running, standing x2 (600 steps at
    10 Hz), with time and label columns."""
    from src.data.aeon_bundled import load_aeon

    s = load_aeon("BasicMotions").test
    names = s.class_names
    by = {c: [i for i in range(len(s)) if names[s.labels[i]] == c] for c in names}
    order = by["standing"][:3] + by["running"][:1] + by["standing"][3:5]
    x = np.concatenate([s.series[i] for i in order]).astype(np.float64)
    labels = np.concatenate([[names[s.labels[i]]] * len(s.series[i]) for i in order])
    frame = pd.DataFrame(x, columns=[f"c{j}" for j in range(x.shape[1])])
    frame.insert(0, "time", np.round(np.arange(len(x)) * 0.1, 3))
    frame["label"] = labels
    return frame


def _run(argv: list[str], capsys) -> tuple[list[dict], dict]:
    from src.monitor import main

    main(argv)
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert lines[-1]["event"] == "summary"
    return [e for e in lines if e["event"] == "alarm"], lines[-1]


def _offline_scores(run, frame: pd.DataFrame) -> np.ndarray:
    """Scores of the windows ending at W - 1, W - 1 + EVERY, ..., computed offline: the
    whole replay encoded at once, the windowed max of its features, the stored detector."""
    from src.api import TSRep

    est = TSRep.from_run(run)
    x = frame[[c for c in frame.columns if c.startswith("c")]].to_numpy()
    xs = torch.from_numpy(((x - est.mean_) / est.std_).astype(np.float32))[None]
    with torch.no_grad():
        h = est.encoder_.features(xs)[0]
        pts = np.arange(W - 1, len(x), EVERY)
        win = torch.stack([h[:, t - W + 1:t + 1].amax(1) for t in pts])
        z = est.encoder_.linear(win).numpy()
    return Detector.load(run).score(z)


def test_monitor_replay_alarms_are_the_offline_windows_outside_the_bounds(
        scored_run, replay, tmp_path, capsys):
    path = tmp_path / "replay.csv"
    replay.to_csv(path, index=False)
    alarms, summary = _run([f"run_dir={scored_run}", f"input={path}", f"window={W}",
                            f"every={EVERY}", "label_column=label"], capsys)
    scores = _offline_scores(scored_run, replay)
    low, high = Detector.load(scored_run).bounds
    expected = np.flatnonzero((scores < low) | (scores > high))
    assert [a["sample"] for a in alarms] == list(W - 1 + EVERY * expected)
    np.testing.assert_allclose([a["score"] for a in alarms], scores[expected], atol=2e-6)
    assert alarms and alarms[0]["line"] == alarms[0]["sample"] + 2  # header is line 1
    assert summary["samples"] == summary["encoded"] == 600
    assert summary["windows_scored"] == len(scores) == 101
    assert summary["alarms"] == len(alarms)
    lab = summary["labelled"]
    assert (lab["anomalies"], lab["anomalous_samples"], lab["nominal"]) == (1, 100, "standing")

    # delay and false alarms from their definitions, on a threshold that gives both
    threshold = float(np.quantile(scores, 0.7))
    alarms, summary = _run([f"run_dir={scored_run}", f"input={path}", f"window={W}",
                            f"every={EVERY}", "label_column=label",
                            f"threshold={threshold}"], capsys)
    at = W - 1 + EVERY * np.flatnonzero(scores > threshold)
    assert [a["sample"] for a in alarms] == list(at)
    anomalous = (replay["label"] != "standing").to_numpy()
    a, b = np.flatnonzero(anomalous)[[0, -1]]
    hits = at[(at >= a) & (at <= b + W - 1)]
    false = sum(not anomalous[t - W + 1:t + 1].any() for t in at)
    lab = summary["labelled"]
    if len(hits):
        assert lab["delay_samples"] == [int(hits.min() - a)]
        assert lab["delay_s"] == [pytest.approx((hits.min() - a) * 0.1, abs=1e-6)]
    else:
        assert lab["missed"] == 1
    assert lab["false_alarms"] == false
    assert lab["false_alarms_per_hour"] == pytest.approx(false / (500 * 0.1 / 3600), rel=1e-3)


def test_monitor_parquet_npz_and_stdin_agree(scored_run, replay, tmp_path, capsys):
    csv_path, pq = tmp_path / "r.csv", tmp_path / "r.parquet"
    replay.to_csv(csv_path, index=False)
    replay.to_parquet(pq)
    args = [f"run_dir={scored_run}", f"window={W}", f"every={EVERY}", "label_column=label"]
    from_csv, _ = _run([*args, f"input={csv_path}"], capsys)
    from_pq, _ = _run([*args, f"input={pq}"], capsys)
    assert [a["score"] for a in from_pq] == [a["score"] for a in from_csv]
    # .npz: two series, the stream resets between them
    x = replay[[f"c{j}" for j in range(6)]].to_numpy()
    npz = tmp_path / "r.npz"
    np.savez(npz, data=np.stack([x[:300], x[300:]]))
    from_npz, summary = _run([*args[:3], f"input={npz}"], capsys)
    assert summary["series"] == 2 and summary["windows_scored"] == 2 * len(range(W - 1, 300, EVERY))
    text = csv_path.read_text().splitlines()
    res = subprocess.run([sys.executable, "-m", "src.monitor", *args, "input=-"], cwd=REPO,
                         input="\n".join(text[:301]) + "\n", capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    events = [json.loads(line) for line in res.stdout.splitlines()]
    streamed = [e["score"] for e in events if e["event"] == "alarm"]
    assert streamed == [a["score"] for a in from_csv if a["sample"] < 300]
    assert events[-1]["samples"] == 300


def test_monitor_bad_rows(scored_run, replay, tmp_path, capsys):
    frame = replay.iloc[:300].drop(columns="label")
    frame = frame.astype({"c1": object})
    frame.loc[10, "c1"] = "x"
    frame.loc[20, "c2"] = np.nan
    frame.loc[30, "time"] = 1.0  # backwards
    frame.loc[200:, "time"] += 60.0  # a gap of a minute
    path = tmp_path / "bad.csv"
    frame.to_csv(path, index=False)
    _, summary = _run([f"run_dir={scored_run}", f"input={path}", f"window={W}",
                       f"every={EVERY}"], capsys)
    assert summary["skipped"] == {"bad_value": 2, "time_not_increasing": 1}
    assert summary["gaps_reset"] == 1 and summary["encoded"] == 297
    # after the reset at row 200, the first window is full 100 samples later
    assert summary["windows_scored"] == len(range(W - 1, 197, EVERY)) + len(range(W - 1, 100,
                                                                                   EVERY))
    from src.monitor import main

    with pytest.raises(SystemExit, match=r"^error: .*bad.csv line 12: column 'c1' is 'x'"):
        main([f"run_dir={scored_run}", f"input={path}", f"window={W}", "bad_rows=error"])
    lines = path.read_text().splitlines()
    lines[5] += ",1.5"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(SystemExit, match=r"line 6: 8 cells, the header has 7"):
        main([f"run_dir={scored_run}", f"input={path}", f"window={W}"])


def test_monitor_help_and_usage(capsys):
    from src.monitor import main

    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0 and "python -m src.monitor" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="^error: missing run_dir=..., input=..., window="):
        main([])


def test_emit_json_is_one_line_per_event():
    from src.stream.monitor import emit_json

    out = io.StringIO()
    emit_json({"event": "alarm", "score": 1.5}, out)
    emit_json({"event": "summary"}, out)
    assert [json.loads(x)["event"] for x in out.getvalue().splitlines()] == ["alarm", "summary"]


def test_monitor_context_window_scores_each_window_encoded_alone(scored_run, replay, tmp_path,
                                                                 capsys):
    """context=window: the score of the window ending at t is the stored detector's score of
    encode([x[t - W + 1 : t + 1]]), the offline protocol's representation of that window."""
    from src.api import TSRep

    path = tmp_path / "replay.csv"
    replay.iloc[:300].to_csv(path, index=False)
    threshold = -1e9  # every window alarms: every score is printed
    alarms, summary = _run([f"run_dir={scored_run}", f"input={path}", f"window={W}",
                            f"every={EVERY}", "label_column=label", "context=window",
                            f"threshold={threshold}"], capsys)
    x = replay[[f"c{j}" for j in range(6)]].to_numpy()[:300]
    pts = np.arange(W - 1, 300, EVERY)
    z = TSRep.from_run(scored_run).encode([x[t - W + 1:t + 1] for t in pts])
    expected = Detector.load(scored_run).score(z)
    assert [a["sample"] for a in alarms] == list(pts)
    np.testing.assert_allclose([a["score"] for a in alarms], expected, atol=2e-6)
    assert summary["windows_scored"] == len(pts)
    full, _ = _run([f"run_dir={scored_run}", f"input={path}", f"window={W}", f"every={EVERY}",
                    "label_column=label", f"threshold={threshold}"], capsys)
    full = np.array([a["score"] for a in full])
    assert full[0] == pytest.approx(expected[0], abs=2e-6)  # the first window starts at 0
    assert np.abs(full[1:] - expected[1:]).max() > 1e-4  # later ones see their past


def test_monitor_calibrated_on_a_nominal_replay_uses_its_3_sigma_bounds(
        scored_run, replay, tmp_path, capsys):
    """calibrate=<file>: the bounds are the 3-sigma rule on the scores of that replay's
    windows, streamed as the input is; the alarms are the input's windows outside them."""
    from src.evaluation.detector import three_sigma_bounds

    nominal = replay[replay["label"] == "standing"].iloc[:300].drop(columns="label")
    nominal = nominal.reset_index(drop=True)
    nominal["time"] = np.round(np.arange(len(nominal)) * 0.1, 3)
    calib, path = tmp_path / "nominal.csv", tmp_path / "replay.csv"
    nominal.to_csv(calib, index=False)
    replay.drop(columns="label").to_csv(path, index=False)
    alarms, summary = _run([f"run_dir={scored_run}", f"input={path}", f"window={W}",
                            f"every={EVERY}", f"calibrate={calib}"], capsys)
    low, high = three_sigma_bounds(_offline_scores(scored_run, nominal))
    assert summary["bounds"] == [pytest.approx(low, abs=1e-5), pytest.approx(high, abs=1e-5)]
    assert (low, high) != pytest.approx(Detector.load(scored_run).bounds)
    assert summary["rule"].startswith("score outside the 3-sigma bounds of the calibration")
    scores = _offline_scores(scored_run, replay)
    expected = np.flatnonzero((scores < low) | (scores > high))
    assert [a["sample"] for a in alarms] == list(W - 1 + EVERY * expected)

    from src.monitor import main

    for extra, message in ((["threshold=1.0", f"calibrate={calib}"], "give one"),
                           (["calibrate=-"], "must be a file"),
                           ([f"calibrate={tmp_path / 'none.csv'}"], "not found")):
        with pytest.raises(SystemExit, match=message):
            main([f"run_dir={scored_run}", f"input={path}", f"window={W}", *extra])
