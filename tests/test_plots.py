"""The figures a user reads: evaluation plots (src.evaluation.plots), the report's bar charts
(src.experiments.report.bar_figure) and the search report's parameter panels (src.experiments.search_report)."""

from __future__ import annotations

from itertools import combinations
from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import to_rgb

from src.evaluation import plots
from src.experiments.report import bar_figure, value_limits
from src.experiments.search import Trial
from src.experiments.search_report import log_ticks, params_figure

WHO = plots.who_line("tsrep", "basicmotions", 3)


def _drawn(fig):
    fig.canvas.draw()
    return fig


# --- who made the figure ---------------------------------------------------------------------


def test_every_evaluation_figure_names_method_dataset_and_seed():
    assert WHO == "tsrep · basicmotions · seed 3"
    rng = np.random.default_rng(0)
    y_tr, y_te = np.repeat([0, 1, 2], 5), np.repeat([0, 1, 2], 3)
    z_tr, z_te = rng.normal(size=(15, 4)) + y_tr[:, None] * 5, rng.normal(size=(9, 4))
    figs = [plots.tsne_figure(z_tr, y_tr, z_te, y_te, ["a", "b", "c"], 0, who=WHO),
            plots.roc_figure(np.array([0, 0.5, 1]), np.array([0, 0.9, 1]), 0.7, 0.6, who=WHO),
            plots.confusion_figure(y_te, y_te, ["a", "b", "c"], who=WHO)]
    assert [f.get_suptitle() for f in figs] == [WHO] * 3
    assert plots.roc_figure(np.array([0, 1]), np.array([0, 1]), 0.5, 1.0).get_suptitle() == ""


# --- ROC --------------------------------------------------------------------------------------


def test_a_perfect_roc_curve_is_drawn_inside_the_frame_not_on_it():
    fig = _drawn(plots.roc_figure(np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 1.0]), 1.0, 0.0))
    ax = fig.axes[0]
    assert ax.get_xlim() == pytest.approx((-plots.ROC_PAD, 1 + plots.ROC_PAD))
    assert ax.get_ylim() == pytest.approx((-plots.ROC_PAD, 1 + plots.ROC_PAD))
    frame = ax.get_window_extent()
    left, top = ax.transData.transform([(0.0, 0.5), (0.5, 1.0)])
    assert left[0] - frame.x0 >= 3 and frame.y1 - top[1] >= 3  # pixels inside the frame
    curve = next(line for line in ax.get_lines() if line.get_label().startswith("AUROC"))
    assert curve.get_zorder() > max(s.get_zorder() for s in ax.spines.values())


# --- many classes ------------------------------------------------------------------------------


def test_lab_conversion_matches_the_reference_values():
    lab = plots._lab(np.array([[1.0, 1.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    assert lab == pytest.approx(np.array([[100, 0, 0], [53.24, 80.09, 67.20], [0, 0, 0]]),
                                abs=0.05)


@pytest.mark.parametrize("n", [3, 10, 17, 30])
def test_every_class_gets_its_own_style_and_colours_stay_apart(n):
    styles = plots.class_styles(n)
    assert len(styles) == n and len(set(styles)) == n  # (colour, marker) pairs differ
    colours = np.array([c for c, _ in styles])
    assert len({tuple(np.round(c, 6)) for c in colours}) == n  # and up to 30, colours alone
    lab = plots._lab(colours)
    closest = min(np.linalg.norm(lab[i] - lab[j]) for i, j in combinations(range(n), 2))
    assert closest >= 25  # CIE76; tab20 has a pair at 16.6 among 17, turbo 6.3 among 30
    assert np.allclose(colours[: min(n, 10)], [to_rgb(f"C{k}") for k in range(min(n, 10))])
    assert {m for _, m in styles} == set(plots.MARKERS[: (n - 1) // 10 + 1])


def test_tsne_draws_each_class_in_its_style():
    rng = np.random.default_rng(0)
    k = 12
    y = np.arange(2 * k) % k
    z = rng.normal(size=(2 * k, 3)) + y[:, None] * 4
    fig = plots.tsne_figure(z, y, z, y, [f"c{i}" for i in range(k)], 0)
    styles = plots.class_styles(k)
    for ax in fig.axes:
        faces = [tuple(np.round(c.get_facecolor()[0][:3], 6)) for c in ax.collections]
        assert faces == [tuple(np.round(c, 6)) for c, _ in styles]


# --- confusion matrix --------------------------------------------------------------------------


def test_confusion_matrix_is_normalised_per_true_class():
    # 100 series of a, 4 of b (3 right), 4 of c (all called a), none of d
    y_true = np.array([0] * 100 + [1] * 4 + [2] * 4)
    y_pred = np.array([0] * 99 + [1] + [1, 1, 1, 0] + [0] * 4)
    fig = plots.confusion_figure(y_true, y_pred, ["a", "b", "c", "d"])
    ax = fig.axes[0]
    image = ax.get_images()[0]
    shown = image.get_array()
    assert shown[0, 0] == pytest.approx(0.99) and shown[1, 1] == pytest.approx(0.75)
    assert shown[2, 0] == pytest.approx(1.0) and shown[1, 0] == pytest.approx(0.25)
    assert np.ma.getmaskarray(shown)[3].all()  # no test series of d: an empty row, not 0 or NaN
    assert image.get_clim() == (0, 1)
    bar = fig.axes[1]
    assert bar.get_ylim() == pytest.approx((0, 1))
    texts = {t.get_text() for t in ax.texts}
    assert {"0.99\n(99)", "0.75\n(3)", "0.25\n(1)", "1.00\n(4)"} <= texts
    assert not any(t.startswith("0.00") for t in texts)  # empty cells stay blank
    assert [t.get_text() for t in ax.get_yticklabels()] == ["a (n=100)", "b (n=4)", "c (n=4)",
                                                            "d (n=0)"]
    assert "accuracy 0.944, mean recall per class 0.580" in ax.get_title()
    raw = plots.confusion_figure(y_true, y_pred, ["a", "b", "c", "d"], normalize=False)
    assert raw.axes[0].get_images()[0].get_array()[0, 0] == 99


def test_row_fractions_sum_to_one_per_row_with_a_sample():
    cm = np.array([[5, 5, 0], [0, 0, 0], [1, 2, 7]])
    frac = plots.row_fractions(cm)
    assert frac[[0, 2]].sum(axis=1) == pytest.approx([1, 1]) and np.isnan(frac[1]).all()


# --- report bar charts -------------------------------------------------------------------------


def test_value_axis_zooms_to_close_values_and_keeps_the_error_bars():
    lo, hi, zoomed = value_limits(np.array([0.798, 0.803]), np.array([0.802, 0.809]))
    assert zoomed and 0.79 < lo < 0.798 and 0.809 < hi < 0.815
    assert value_limits(np.array([0.25, 0.85]), np.array([0.35, 0.95]))[::2] == (0.0, False)
    lo, hi, zoomed = value_limits(np.array([-0.2, 0.1]), np.array([-0.1, 0.3]))
    assert not zoomed and lo < -0.2 and hi > 0.3
    lo, hi, zoomed = value_limits(np.array([-0.9]), np.array([-0.8]))
    assert zoomed and hi < 0


def _overlap(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def test_bar_chart_zooms_says_so_and_keeps_the_legend_off_the_bars():
    fig = _drawn(bar_figure(["model=tsrep", "model=tloss", "model=raw"],
                            np.array([0.800, 0.806, np.nan]), np.array([0.002, 0.003, np.nan]),
                            "cluster/nmi", "cluster/nmi — outputs", [(0, 0.81)]))
    ax = fig.axes[0]
    lo, hi = ax.get_xlim()
    assert 0.79 < lo < 0.798 and 0.81 < hi < 0.82  # error bars and the paper marker inside
    assert "not 0" in ax.get_xlabel() and f"{lo:.4g}" in ax.get_xlabel()
    assert "no value" in {t.get_text() for t in ax.texts}
    legend = fig.legends[0]
    assert not _overlap(legend.get_window_extent(), ax.get_window_extent())
    assert [t.get_text() for t in ax.get_yticklabels()] == ["model=tsrep", "model=tloss",
                                                            "model=raw"]
    wide = _drawn(bar_figure(["a", "b"], np.array([0.3, 0.9]), np.array([0.05, 0.02]),
                             "classify/acc", "t"))
    assert wide.axes[0].get_xlim()[0] == 0 and "not 0" not in wide.axes[0].get_xlabel()


# --- search report ------------------------------------------------------------------------------


@pytest.mark.parametrize(("lo", "hi", "expected"), [
    (2e-4, 8e-4, [2e-4, 3e-4, 4e-4, 6e-4, 8e-4]),
    (1e-4, 3e-3, [1e-4, 2e-4, 5e-4, 1e-3, 2e-3]),
    (1e-6, 1e-1, [1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1]),
    (1.1e-3, 1.3e-3, [1.1e-3, 1.15e-3, 1.2e-3, 1.25e-3, 1.3e-3]),
    (1.16e-3, 1.45e-3, [1.2e-3, 1.3e-3, 1.4e-3]),
])
def test_log_ticks_label_every_range(lo, hi, expected):
    assert log_ticks(lo, hi) == pytest.approx(expected)


def _trial(i: int, lr: float, batch: int, value: float) -> Trial:
    return Trial(i, Path(f"trial{i}"), [], {"model.optimizer.lr": lr, "dataset.batch_size": batch},
                 value, "cluster_test/nmi", "maximize", "tsrep")


def test_learning_rate_panel_has_readable_tick_labels():
    done = [_trial(0, 2.1e-4, 8, 0.61), _trial(1, 4.5e-4, 16, 0.72), _trial(2, 7.9e-4, 8, 0.7)]
    fig = _drawn(params_figure(done, {"model.optimizer.lr"}))
    lr, batch = fig.axes[:2]
    assert lr.get_xscale() == "log" and batch.get_xscale() == "linear"
    lo, hi = lr.get_xlim()
    assert lo < 2.1e-4 and hi > 7.9e-4
    labels = [t.get_text() for t in lr.get_xticklabels() if lo <= t.get_position()[0] <= hi]
    assert labels == ["0.0002", "0.0003", "0.0004", "0.0006", "0.0008"]
    boxes = [t.get_window_extent() for t in lr.get_xticklabels()
             if lo <= t.get_position()[0] <= hi]
    assert not any(_overlap(a, b) for a, b in combinations(boxes, 2))


def test_a_narrow_learning_rate_range_still_gets_three_labels():
    done = [_trial(0, 1.25e-3, 8, 0.9), _trial(1, 1.36e-3, 8, 0.95)]
    fig = _drawn(params_figure(done, {"model.optimizer.lr"}))
    lr = fig.axes[0]
    lo, hi = lr.get_xlim()
    labels = [t.get_text() for t in lr.get_xticklabels() if lo <= t.get_position()[0] <= hi]
    assert labels == ["0.0012", "0.0013", "0.0014"]
