"""Reference rows without representation learning: raw values, MiniRocket features, 1-NN DTW.

Each is fit on a train SeriesSet without gradient steps. They take the sets as given: in a run,
the datamodule's splits, standardised per channel with train statistics like every method's.
RawFeatures and MiniRocketFeatures: transform(SeriesSet) -> (N, D) float32, scored by the same
tasks as learned representations. DTWKNN: predict(SeriesSet) -> (N,) labels, classification only.
"""

from __future__ import annotations

import warnings

import numpy as np

from src.data.series import DataError, SeriesSet
from src.data.transforms import resample
from src.io.console import stage

# series per step of MiniRocket's transform bar (transforms are per series: chunking does
# not change a value)
TRANSFORM_CHUNK = 256


class RawFeatures:
    """Raw values, flattened time-major: (N, T * C).

    Series all of one length T (in train, and the same T in every transformed set) are used as
    they are; otherwise every series is resampled by linear interpolation to the longest train
    length.
    """

    def fit(self, train: SeriesSet) -> RawFeatures:
        self.length_ = int(train.lengths.max())
        return self

    def transform(self, s: SeriesSet) -> np.ndarray:
        series = [resample(x, self.length_) for x in s.series]
        return np.stack(series).reshape(len(series), -1)


class MiniRocketFeatures:
    """aeon's MiniRocket transform: (N, D), D = 84 * (n_kernels // 84).

    aeon 1.6 has no variable-length MiniRocket (sktime's MiniRocketMultivariateVariable was
    dropped), so every series is brought to one length, max(longest train series, 9) (9 is
    MiniRocket's kernel length); a series already of that length is used as it is. Others, by
    `unequal_length`:
      "pad":      zeros (= the train mean after standardisation) appended; a longer series (only
                  possible outside train) is truncated, with a warning;
      "resample": linear interpolation to that length.
    """

    def __init__(self, n_kernels: int, max_dilations_per_kernel: int, unequal_length: str,
                 seed: int, n_jobs: int = 1):
        if unequal_length not in ("pad", "resample"):
            raise ValueError(f"unequal_length={unequal_length!r}; choose 'pad' or 'resample'")
        self.n_kernels = n_kernels
        self.max_dilations_per_kernel = max_dilations_per_kernel
        self.unequal_length = unequal_length
        self.seed = seed
        self.n_jobs = n_jobs

    def _array(self, s: SeriesSet) -> np.ndarray:
        """Series as (N, C, length_) float64, aeon's layout."""
        out = np.zeros((len(s), s.n_channels, self.length_), dtype=np.float64)
        truncated = 0
        for i, x in enumerate(s.series):
            if len(x) != self.length_:
                if self.unequal_length == "resample":
                    x = resample(x, self.length_)
                elif len(x) > self.length_:
                    x, truncated = x[: self.length_], truncated + 1
            out[i, :, : len(x)] = x.T
        if truncated:
            warnings.warn(f"MiniRocketFeatures: {truncated} series of {s.source} are longer than "
                          f"the longest train series ({self.length_} steps) and were truncated",
                          stacklevel=3)
        return out

    def fit(self, train: SeriesSet) -> MiniRocketFeatures:
        from aeon.transformations.collection.convolution_based import MiniRocket

        self.length_ = max(int(train.lengths.max()), 9)
        self.rocket_ = MiniRocket(n_kernels=self.n_kernels,
                                  max_dilations_per_kernel=self.max_dilations_per_kernel,
                                  n_jobs=self.n_jobs, random_state=self.seed)
        with stage(f"MiniRocket: fit {self.n_kernels} kernels on {len(train)} series of "
                   f"{train.source} (length {self.length_})"):
            self.rocket_.fit(self._array(train))
        return self

    def transform(self, s: SeriesSet) -> np.ndarray:
        """(N, D) float32 features, TRANSFORM_CHUNK series per step of a bar (a terminal
        only) between a start and an end line (src.io.console.stage)."""
        from tqdm.auto import tqdm

        x = self._array(s)
        steps = range(0, len(x), TRANSFORM_CHUNK)
        parts = []
        with stage(f"MiniRocket: transform {len(x)} series of {s.source}"):
            for i in tqdm(steps, desc="MiniRocket", unit="chunk", disable=None if len(steps) > 1
                          else True, mininterval=1.0):
                parts.append(self.rocket_.transform(x[i:i + TRANSFORM_CHUNK]))
        if not parts:
            return np.asarray(self.rocket_.transform(x), dtype=np.float32)
        return np.asarray(np.concatenate(parts), dtype=np.float32)


class DTWKNN:
    """1-nearest-neighbour classifier under DTW, unequal lengths as they are.

    window: Sakoe-Chiba band as a fraction of the length (None: full DTW). engine: "numba"
    (full DTW only: src.models.dtw's exact pruned search, 15x faster than aeon on BorealTC,
    the same neighbour; ties go to the lowest train index) or "aeon" (aeon's
    KNeighborsTimeSeriesClassifier, any window). Deterministic: no seed."""

    ENGINES = ("numba", "aeon")

    def __init__(self, window: float | None = None, n_jobs: int = 1, engine: str = "numba"):
        if engine not in self.ENGINES:
            raise ValueError(f"model.featurizer.engine={engine!r}: expected one of "
                             f"{', '.join(self.ENGINES)}")
        if engine == "numba" and window is not None:
            raise ValueError(f"model.featurizer.window={window}: the numba engine computes "
                             "full DTW only; use model.featurizer.engine=aeon for a band")
        self.window = window
        self.n_jobs = n_jobs
        self.engine = engine

    def clone(self) -> DTWKNN:
        """An unfitted copy with the same parameters."""
        return DTWKNN(window=self.window, n_jobs=self.n_jobs, engine=self.engine)

    @staticmethod
    def _aeon(series: list[np.ndarray]) -> list[np.ndarray]:
        return [np.ascontiguousarray(x.T, dtype=np.float64) for x in series]  # (C, T_i) each

    def fit(self, train: SeriesSet) -> DTWKNN:
        if train.labels is None:
            raise DataError(f"{train.source}: DTWKNN needs labelled train series")
        if self.engine == "numba":
            from src.models.dtw import pack

            self.train_ = pack(train.series)
            self.labels_ = np.asarray(train.labels, dtype=np.int64)
            self.n_channels_ = train.series[0].shape[1]
            return self
        from aeon.classification.distance_based import KNeighborsTimeSeriesClassifier

        params = {} if self.window is None else {"window": float(self.window)}
        self.knn_ = KNeighborsTimeSeriesClassifier(distance="dtw", distance_params=params,
                                                   n_neighbors=1, n_jobs=self.n_jobs)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*unsafe cast.*")
            self.knn_.fit(self._aeon(train.series), train.labels)
        return self

    def nearest(self, s: SeriesSet, chunk: int = 64) -> tuple[np.ndarray, np.ndarray]:
        """numba engine: (index of each series' nearest train series (N,), its DTW distance
        (N,)), `chunk` series per step of a progress bar."""
        from tqdm.auto import tqdm

        from src.models.dtw import nearest, pack

        idx, dist = [], []
        steps = range(0, len(s.series), chunk)
        for i in tqdm(steps, desc="DTW-1NN", unit="chunk", disable=len(steps) < 4,
                      mininterval=10):
            part = s.series[i:i + chunk]
            if part and part[0].shape[1] != self.n_channels_:
                raise DataError(f"{s.source}: series of {part[0].shape[1]} channels, the "
                                f"train series have {self.n_channels_}")
            a, d = nearest(*pack(part), *self.train_, self.n_channels_)
            idx.append(a)
            dist.append(d)
        idx_all = np.concatenate(idx) if idx else np.empty(0, dtype=np.int64)
        bad = np.flatnonzero(idx_all < 0)
        if bad.size:
            raise DataError(f"{s.source}: series {bad[:5].tolist()} have no finite DTW "
                            "distance to any train series (NaN or inf values)")
        return idx_all, (np.concatenate(dist) if dist else np.empty(0))

    def predict(self, s: SeriesSet) -> np.ndarray:
        """(N,) int64 labels of the nearest train series."""
        if self.engine == "numba":
            return self.labels_[self.nearest(s)[0]]
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*unsafe cast.*")
            return np.asarray(self.knn_.predict(self._aeon(s.series)), dtype=np.int64)

