"""The kind of a model, declared by `model.kind` in its config, and what each kind offers.

    learned     a LightningModule trained on views (TS-Rep and the baselines): its `encoder`
                gives representations (src.models.represent.encode_set).
    featurizer  fitted in one pass on the train set: `fit(SeriesSet) -> self`,
                `transform(SeriesSet) -> (N, L)` (raw values, MiniRocket).
    predictor   fitted in one pass: `fit`, `predict(SeriesSet) -> (N,)` labels and `clone()`
                (DTW-1NN): classification only.

Every part of the package that treats models differently (training, scoring, finished-run
detection, the API) asks `model_kind(cfg)`; nothing looks at which keys or methods exist.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from omegaconf import DictConfig

from src.data.series import DataError, SeriesSet

LEARNED, FEATURIZER, PREDICTOR = "learned", "featurizer", "predictor"
KINDS = (LEARNED, FEATURIZER, PREDICTOR)


@runtime_checkable
class Featurizer(Protocol):
    """A representation without training steps (kind featurizer)."""

    def fit(self, train: SeriesSet) -> Featurizer: ...

    def transform(self, s: SeriesSet) -> np.ndarray: ...


@runtime_checkable
class Predictor(Protocol):
    """A label predictor without representations (kind predictor)."""

    def fit(self, train: SeriesSet) -> Predictor: ...

    def predict(self, s: SeriesSet) -> np.ndarray: ...

    def clone(self) -> Predictor: ...


def model_kind(cfg: DictConfig) -> str:
    """cfg.model.kind. Run folders written before the key existed have none: a model with a
    `featurizer` entry was then a featurizer (DTW-1NN, named dtw_knn, the one predictor)."""
    kind = cfg.model.get("kind")
    if kind is None:  # configs of older run folders
        if cfg.model.get("featurizer") is None:
            return LEARNED
        return PREDICTOR if cfg.model.get("name") == "dtw_knn" else FEATURIZER
    if kind not in KINDS:
        raise DataError(f"model.kind={kind!r} (model={cfg.model.get('name')}); choose one of "
                        f"{list(KINDS)}")
    return str(kind)


def is_learned(cfg: DictConfig) -> bool:
    """Whether the model is trained by Lightning (kind learned)."""
    return model_kind(cfg) == LEARNED
