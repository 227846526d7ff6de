"""Figures of an evaluation (t-SNE, ROC, confusion matrix) as PNG files and TensorBoard entries.

Figures are built on matplotlib's Agg canvas directly (no pyplot, no global backend state).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from sklearn.manifold import TSNE
from sklearn.metrics import confusion_matrix

MAX_TSNE_POINTS = 5000


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _subsample(n: int, max_points: int, seed: int) -> np.ndarray:
    if n <= max_points:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, max_points, replace=False))


def tsne_2d(z: np.ndarray, seed: int) -> np.ndarray:
    """(N, L) -> (N, 2) t-SNE (PCA init, perplexity min(30, (N - 1) / 3)), seeded."""
    z = np.asarray(z, dtype=np.float64)
    perplexity = max(1.0, min(30.0, (len(z) - 1) / 3))
    return TSNE(n_components=2, perplexity=perplexity, init="pca", random_state=seed).fit_transform(z)


def tsne_figure(z_train: np.ndarray, y_train: np.ndarray, z_test: np.ndarray, y_test: np.ndarray,
                class_names: list[str], seed: int, max_points: int = MAX_TSNE_POINTS) -> Figure:
    """Two panels, train and test, of one joint t-SNE of both sets, coloured by class.

    Each set is randomly subsampled (seeded) to at most max_points points.
    """
    i_tr = _subsample(len(z_train), max_points, seed)
    i_te = _subsample(len(z_test), max_points, seed + 1)
    xy = tsne_2d(np.concatenate([z_train[i_tr], z_test[i_te]]), seed)
    panels = [("train", xy[: len(i_tr)], np.asarray(y_train)[i_tr]),
              ("test", xy[len(i_tr):], np.asarray(y_test)[i_te])]
    fig = _figure(11, 5)
    axes = fig.subplots(1, 2, sharex=True, sharey=True)
    colours = _class_colours(len(class_names))
    for ax, (title, points, labels) in zip(axes, panels, strict=True):
        for k, name in enumerate(class_names):
            sel = labels == k
            if sel.any():
                ax.scatter(points[sel, 0], points[sel, 1], s=10, color=colours[k], label=name)
        ax.set_title(f"t-SNE, {title} ({len(labels)} series)")
        ax.set_xticks([])
        ax.set_yticks([])
    axes[1].legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=8, title="class")
    return fig


def _class_colours(n: int) -> np.ndarray:
    from matplotlib import colormaps

    cmap = colormaps["tab10" if n <= 10 else "tab20" if n <= 20 else "turbo"]
    return cmap(np.arange(n) % cmap.N if n <= 20 else np.linspace(0, 1, n))


def roc_figure(fpr: np.ndarray, tpr: np.ndarray, auroc: float, fpr95: float,
               title: str = "Anomaly detection ROC (test)") -> Figure:
    """ROC curve of the anomaly detector with AUROC and the FPR at 95 % TPR marked."""
    fig = _figure(5, 5)
    ax = fig.subplots()
    ax.plot(fpr, tpr, lw=2, label=f"AUROC {auroc:.3f}")
    ax.plot([0, 1], [0, 1], ls="--", lw=1, color="grey")
    ax.scatter([fpr95], [0.95], color="red", zorder=3, label=f"FPR at 95% TPR {fpr95:.3f}")
    ax.set_xlabel("false positive rate")
    ax.set_ylabel("true positive rate (anomalous = positive)")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.01)
    ax.legend(loc="lower right")
    ax.set_title(title)
    return fig


def confusion_figure(y_true: np.ndarray, y_pred: np.ndarray, class_names: list[str],
                     title: str = "Classification (test)") -> Figure:
    """Confusion matrix, rows = true class, columns = predicted class, counts in the cells."""
    k = len(class_names)
    cm = confusion_matrix(y_true, y_pred, labels=np.arange(k))
    size = max(4.0, 0.5 * k + 2)
    fig = _figure(size + 1, size)
    ax = fig.subplots()
    im = ax.imshow(cm, cmap="Blues")
    fig.colorbar(im, ax=ax, shrink=0.8)
    ax.set_xticks(np.arange(k), class_names, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(np.arange(k), class_names, fontsize=8)
    for i in range(k):
        for j in range(k):
            ax.text(j, i, str(cm[i, j]), ha="center", va="center", fontsize=7,
                    color="white" if cm[i, j] > cm.max() / 2 else "black")
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    acc = np.trace(cm) / max(cm.sum(), 1)
    ax.set_title(f"{title}: accuracy {acc:.3f}")
    return fig


def save_figure(fig: Figure, path: str | Path) -> Path:
    """Write fig as PNG to path (parents created); return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


def log_figure(writer, tag: str, fig: Figure, step: int = 0) -> None:
    """Add fig as an image to a torch.utils.tensorboard.SummaryWriter."""
    writer.add_figure(tag, fig, global_step=step, close=False)


def log_embedding(writer, z: np.ndarray, labels: np.ndarray, class_names: list[str],
                  tag: str = "test_representations", step: int = 0) -> None:
    """Add (N, L) representations with their class names to TensorBoard's embedding projector."""
    metadata = [class_names[int(k)] for k in labels]
    writer.add_embedding(np.asarray(z, dtype=np.float32), metadata=metadata, tag=tag,
                         global_step=step)
