"""TensorBoard dashboard of a run (src.run.loggers, src.evaluation.plots): the custom-scalars
layout that opens on the training and clusterability curves, the final metrics as one point
each, the projector's label metadata, the t-SNE image at a readable size, and no tb/ folder
without a TensorBoard logger. The event files are read back with TensorBoard's own reader."""

from __future__ import annotations

import json
import urllib.parse
import warnings
from pathlib import Path

import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensorboard.plugins.custom_scalar import layout_pb2

from src.evaluation import plots
from src.run import loggers
from src.train import train
from tests.conftest import compose_cfg

TINY = ["dataset=basicmotions", "debug=tiny", "model/encoder=tiny_cnn", "trainer.max_steps=4",
        "trainer.log_every_n_steps=1", "callbacks.clusterability.every_n_epochs=1"]
LAYOUT_TAG = "custom_scalars__config__"


def _events(folder: Path) -> EventAccumulator:
    ea = EventAccumulator(str(folder), size_guidance={"tensors": 0, "images": 0, "scalars": 0})
    ea.Reload()
    return ea


def _layouts(ea: EventAccumulator) -> list[layout_pb2.Layout]:
    tags = ea.Tags()["tensors"]
    if LAYOUT_TAG not in tags:
        return []
    return [layout_pb2.Layout.FromString(e.tensor_proto.string_val[0])
            for e in ea.Tensors(LAYOUT_TAG)]


def _scalars(ea: EventAccumulator, tag: str) -> list[tuple[int, float]]:
    return [(e.step, e.value) for e in ea.Scalars(tag)]


@pytest.fixture(scope="module")
def tb_run(tmp_path_factory, one_thread) -> tuple[Path, dict]:
    """(run folder, metrics.json) of one tiny run with the default TensorBoard logger."""
    run_dir = tmp_path_factory.mktemp("dash") / "run"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        metrics = train(compose_cfg(TINY), run_dir)
    return run_dir, metrics


def test_layout_opens_on_training_then_cluster_curves_with_final_metrics_last(tb_run):
    run_dir, _ = tb_run
    (layout,) = _layouts(_events(run_dir / "tb"))  # written once
    titles = [c.title for c in layout.category]
    assert titles == list(loggers.DASHBOARD)
    first, second, last = layout.category[0], layout.category[1], layout.category[-1]
    assert [c.multiline.tag for c in first.chart][:2] == [["^train/loss$"], ["^lr-"]]
    assert [c.multiline.tag[0] for c in second.chart] == [
        "^cluster/nmi$", "^cluster/silhouette$", "^cluster/dbi$"]
    assert all(t.startswith("^(final/)?") or t.startswith("^final/")
               for c in last.chart for t in c.multiline.tag)


def test_every_layout_regex_matches_a_tag_the_run_wrote(tb_run):
    import re

    run_dir, _ = tb_run
    tags = _events(run_dir / "tb").Tags()["scalars"]
    assert "train/loss" in tags and "lr-Adam" in tags
    for category in loggers.DASHBOARD.values():
        for title, (_, regexes) in category.items():
            if title == "other train/* scalars":  # TS-Rep logs only train/loss
                continue
            assert any(re.search(r, t) for r in regexes for t in tags), (title, regexes)


def test_final_metrics_are_one_point_each_and_extend_the_cluster_curve(tb_run):
    run_dir, metrics = tb_run
    ea = _events(run_dir / "tb")
    steps = metrics["steps"]
    for key in ("cluster/nmi", "cluster/dbi", "cluster_test/nmi", "classify/acc",
                "anomaly/auroc", "train_time_s"):
        (point,) = _scalars(ea, "final/" + key)
        assert point == (steps, pytest.approx(metrics[key], rel=1e-6))
    curve = _scalars(ea, "cluster/nmi")
    assert len(curve) >= 2 and curve[-1] == (steps, pytest.approx(metrics["cluster/nmi"],
                                                                   rel=1e-6))


def test_tsne_image_is_written_at_a_size_that_reads(tb_run):
    run_dir, _ = tb_run
    ea = _events(run_dir / "tb")
    (image,) = ea.Images("eval/tsne")
    assert image.width == 11 * plots.TB_DPI and image.width >= 1000
    assert image.height == 5 * plots.TB_DPI
    (roc,) = ea.Images("eval/anomaly_roc")
    assert roc.width >= 700  # a 5-inch figure: 750 px


def test_projector_metadata_has_a_label_header_and_the_class_names(tb_run):
    run_dir, _ = tb_run
    config = (run_dir / "tb" / "projector_config.pbtxt").read_text()
    assert 'metadata_path: "' in config
    (meta,) = (run_dir / "tb").glob("*/test_representations/metadata.tsv")
    rows = [line.split("\t") for line in meta.read_text().splitlines()]
    assert rows[0] == ["label", "class_index"]
    names = {"standing", "running", "walking", "badminton"}
    assert {r[0] for r in rows[1:]} == names
    assert len(rows) - 1 == 40  # one row per test series of BasicMotions
    by_index = {int(r[1]): r[0] for r in rows[1:]}
    assert len(by_index) == 4  # each index one name


def test_write_dashboard_layout_round_trips(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    with SummaryWriter(str(tmp_path)) as w:
        loggers.write_dashboard(w)
    (layout,) = _layouts(_events(tmp_path))
    got = {c.title: {ch.title: list(ch.multiline.tag) for ch in c.chart} for c in layout.category}
    assert got == {cat: {t: r for t, (_, r) in charts.items()}
                   for cat, charts in loggers.DASHBOARD.items()}


def test_log_embedding_header_and_figure_pixels(tmp_path):
    from torch.utils.tensorboard import SummaryWriter

    fig = plots._figure(11, 5)
    fig.subplots().plot([0, 1], [0, 1])
    assert plots.figure_pixels(fig, 100).shape == (500, 1100, 3)
    with SummaryWriter(str(tmp_path)) as w:
        plots.log_embedding(w, np.zeros((3, 2)), np.array([1, 0, 1]), ["a", "b"])
    text = (tmp_path / "00000" / "test_representations" / "metadata.tsv").read_text()
    assert text == "label\tclass_index\nb\t1\na\t0\nb\t1\n"


def test_tensorboard_dir_follows_the_logger_config(tmp_path):
    assert loggers.tensorboard_dir(compose_cfg([]), tmp_path) == tmp_path / "tb"
    assert loggers.tensorboard_dir(compose_cfg(["logger=csv"]), tmp_path) is None
    assert loggers.tensorboard_dir(compose_cfg(["logger=[]"]), tmp_path) is None
    assert loggers.evaluation_writer(compose_cfg(["logger=csv"]), tmp_path) is None
    assert not (tmp_path / "tb").exists()
    cfg = compose_cfg(["logger=[csv,tensorboard]", "logger.tensorboard.version=v2"])
    assert loggers.tensorboard_dir(cfg, tmp_path) == tmp_path / "tb" / "v2"


def test_dashboard_url_turns_smoothing_off_and_pins_the_curves():
    url = loggers.dashboard_url(compose_cfg(["model=ts2vec"]))
    parts = urllib.parse.urlsplit(url)
    query = dict(urllib.parse.parse_qsl(parts.query))
    assert parts.fragment == "timeseries" and query["smoothing"] == "0"
    tags = [c["tag"] for c in json.loads(query["pinnedCards"])]
    assert tags == ["train/loss", "lr-AdamW", "cluster/nmi", "cluster/silhouette",
                    "cluster/dbi"]


def test_csv_logger_leaves_no_tensorboard_folder(tmp_path, one_thread):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        metrics = train(compose_cfg([*TINY, "logger=csv"]), tmp_path / "run")
    assert not (tmp_path / "run" / "tb").exists()
    assert (tmp_path / "run" / "tsne.png").is_file() and metrics["classify/acc"] > 0
