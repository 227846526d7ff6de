"""The fitted anomaly detector of a run, stored without pickle (REFERENCE.md §4's protocol).

The detector of src/evaluation/anomaly.py: a OneClassSVM (rbf, gamma "scale", nu 0.5) on the
L2-normalised nominal train representations, anomaly score = -score_samples, and the 3-sigma
bounds of the nominal train scores. Stored in a run folder as two files:

    anomaly_detector.npz   support_vectors (n_sv, L) float64, dual_coef (n_sv,) float64
                           (np.load with allow_pickle=False)
    anomaly_detector.json  format, gamma, offset, bounds [low, high], nominal_class (name),
                           nominal_index, out_dim, n_train, nu, kernel

Its decision function is reimplemented in numpy (tests/test_monitor.py checks it equal to
sklearn's OneClassSVM.decision_function): for L2-normalised rows x,
    score_samples(x) = sum_i dual_coef_i exp(-gamma |x - sv_i|^2),
    decision_function(x) = score_samples(x) - offset,   anomaly score = -score_samples(x).
A score outside [low, high] is anomalous (three_sigma_predict).
"""

from __future__ import annotations

import json
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from src.data.series import DataError

FORMAT = "tsrep-detector/1"
NPZ, JSON = "anomaly_detector.npz", "anomaly_detector.json"


def three_sigma_bounds(train_scores: np.ndarray) -> tuple[float, float]:
    """(mean - 3 std, mean + 3 std) of the nominal train scores (population std)."""
    mean, std = float(np.mean(train_scores)), float(np.std(train_scores))
    return mean - 3 * std, mean + 3 * std


@dataclass
class Detector:
    """A fitted one-class detector on L2-normalised representations (module docstring)."""

    support_vectors: np.ndarray  # (n_sv, L) float64
    dual_coef: np.ndarray  # (n_sv,) float64
    gamma: float
    offset: float
    bounds: tuple[float, float]  # 3-sigma bounds of the nominal train anomaly scores
    nominal_class: str | None = None
    nominal_index: int | None = None
    n_train: int = 0
    nu: float = 0.5

    @property
    def out_dim(self) -> int:
        return int(self.support_vectors.shape[1])

    @classmethod
    def from_ocsvm(cls, ocsvm: Any, train_scores: np.ndarray, nominal_class: str | None = None,
                   nominal_index: int | None = None) -> Detector:
        """The detector of a fitted sklearn OneClassSVM (rbf) and its train anomaly scores."""
        if ocsvm.kernel != "rbf":
            raise ValueError(f"only the rbf kernel is stored; got {ocsvm.kernel!r}")
        return cls(np.asarray(ocsvm.support_vectors_, dtype=np.float64).copy(),
                   np.asarray(ocsvm.dual_coef_, dtype=np.float64).reshape(-1).copy(),
                   float(ocsvm._gamma), float(ocsvm.offset_[0]),
                   three_sigma_bounds(train_scores), nominal_class,
                   None if nominal_index is None else int(nominal_index),
                   int(len(train_scores)), float(ocsvm.nu))

    # ------------------------------------------------------------ scoring

    def _check(self, z: np.ndarray) -> np.ndarray:
        z = np.asarray(z, dtype=np.float64)
        if z.ndim == 1:
            z = z[None, :]
        if z.ndim != 2 or z.shape[1] != self.out_dim:
            raise ValueError(f"the detector scores representations (n, {self.out_dim}); got "
                             f"shape {z.shape}")
        return z

    def score_samples(self, z: np.ndarray, normalised: bool = False) -> np.ndarray:
        """sklearn's OneClassSVM.score_samples of representations z (n, L) -> (n,); z is
        L2-normalised here unless `normalised` (as the detector was fit)."""
        z = self._check(z)
        if not normalised:
            norms = np.linalg.norm(z, axis=1, keepdims=True)
            z = z / np.where(norms == 0, 1.0, norms)  # sklearn.preprocessing.normalize
        sv = self.support_vectors
        sq = ((z * z).sum(1)[:, None] + (sv * sv).sum(1)[None, :] - 2.0 * z @ sv.T)
        return np.exp(-self.gamma * np.maximum(sq, 0.0)) @ self.dual_coef

    def decision_function(self, z: np.ndarray, normalised: bool = False) -> np.ndarray:
        """OneClassSVM.decision_function: score_samples - offset (n,)."""
        return self.score_samples(z, normalised) - self.offset

    def score(self, z: np.ndarray) -> np.ndarray:
        """Anomaly scores (n,) of representations z (n, L): -score_samples (higher: more
        anomalous), as src/evaluation/anomaly.py scores."""
        return -self.score_samples(z)

    def is_anomalous(self, scores: np.ndarray) -> np.ndarray:
        """(n,) bool: scores strictly outside the 3-sigma bounds."""
        scores = np.asarray(scores)
        return (scores < self.bounds[0]) | (scores > self.bounds[1])

    # ------------------------------------------------------------ files

    def save(self, folder: str | Path) -> tuple[Path, Path]:
        """Write anomaly_detector.npz and .json into `folder` (each written aside, then
        renamed)."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        npz, meta = folder / NPZ, folder / JSON
        tmp = folder / f".{NPZ}.partial.npz"
        np.savez(tmp, support_vectors=self.support_vectors, dual_coef=self.dual_coef)
        tmp.replace(npz)
        plain = {"format": FORMAT, "gamma": self.gamma, "offset": self.offset,
                 "bounds": [float(b) for b in self.bounds], "nominal_class": self.nominal_class,
                 "nominal_index": self.nominal_index, "out_dim": self.out_dim,
                 "n_train": self.n_train, "nu": self.nu, "kernel": "rbf",
                 "input": "L2-normalised instance representations; score = -score_samples"}
        tmp = folder / f".{JSON}.partial"
        tmp.write_text(json.dumps(plain, indent=1) + "\n")
        tmp.replace(meta)
        return npz, meta

    @classmethod
    def load(cls, folder: str | Path) -> Detector:
        """The detector stored in `folder` (a run folder); DataError naming the file when it
        is missing, not this format, or damaged."""
        folder = Path(folder)
        npz, meta = folder / NPZ, folder / JSON
        for f in (npz, meta):
            if not f.is_file():
                raise DataError(f"{f} not found: the run stores its anomaly detector when its "
                                "dataset has eval.nominal_class and it is scored (src.train "
                                "with eval.after_train=true, or python -m src.evaluate)")
        try:
            plain = json.loads(meta.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise DataError(f"{meta}: not readable JSON ({e})") from None
        if not isinstance(plain, dict) or plain.get("format") != FORMAT:
            raise DataError(f"{meta}: not a {FORMAT} file (format "
                            f"{plain.get('format') if isinstance(plain, dict) else None!r})")
        try:
            with np.load(npz, allow_pickle=False) as arrays:
                sv = np.asarray(arrays["support_vectors"], dtype=np.float64)
                coef = np.asarray(arrays["dual_coef"], dtype=np.float64).reshape(-1)
            low, high = (float(b) for b in plain["bounds"])
            gamma, offset = float(plain["gamma"]), float(plain["offset"])
        except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile) as e:
            raise DataError(f"{npz} / {meta}: damaged detector files ({type(e).__name__}: "
                            f"{e})") from None
        problem = None
        if sv.ndim != 2 or coef.shape != (sv.shape[0],) or sv.shape[0] == 0:
            problem = f"support_vectors {sv.shape} and dual_coef {coef.shape} do not match"
        elif not (np.isfinite(sv).all() and np.isfinite(coef).all()):
            problem = "non-finite support vectors or coefficients"
        elif not all(math.isfinite(v) for v in (low, high, gamma, offset)) or low > high \
                or gamma <= 0:
            problem = f"gamma {gamma}, offset {offset}, bounds [{low}, {high}] are not valid"
        elif plain.get("out_dim") is not None and int(plain["out_dim"]) != sv.shape[1]:
            problem = f"out_dim {plain['out_dim']} but support vectors of {sv.shape[1]}"
        if problem:
            raise DataError(f"{npz} / {meta}: {problem}")
        return cls(sv, coef, gamma, offset, (low, high), plain.get("nominal_class"),
                   plain.get("nominal_index"), int(plain.get("n_train") or 0),
                   float(plain.get("nu", 0.5)))


def fit_detector(z_nominal: np.ndarray, nominal_class: str | None = None,
                 nominal_index: int | None = None) -> Detector:
    """Fit the protocol's OCSVM on nominal train representations z_nominal (N, L) (rows
    L2-normalised here) and return it as a Detector."""
    from sklearn.preprocessing import normalize
    from sklearn.svm import OneClassSVM

    x = normalize(np.asarray(z_nominal, dtype=np.float64))
    ocsvm = OneClassSVM(kernel="rbf", gamma="scale", nu=0.5).fit(x)
    return Detector.from_ocsvm(ocsvm, -ocsvm.score_samples(x), nominal_class, nominal_index)
