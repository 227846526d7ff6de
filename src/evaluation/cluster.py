"""Clusterability of representations (paper Table 1, REFERENCE.md §4)."""

from __future__ import annotations

import warnings

import numpy as np
from sklearn.metrics import davies_bouldin_score, normalized_mutual_info_score, silhouette_score
from sklearn.mixture import GaussianMixture
from threadpoolctl import threadpool_limits


def clusterability(z: np.ndarray, labels: np.ndarray, n_clusters: int, seed: int
                   ) -> dict[str, float | None]:
    """GMM (full covariance, max_iter 300, n_init 10, tol 1e-3) with one component per class
    on z (N, L); NMI (arithmetic) between labels and GMM assignments; Silhouette and
    Davies-Bouldin of z under the assignments.

    Returns {"nmi", "silhouette", "dbi"}; Silhouette and DBI are None (with a warning) when
    the mixture puts every sample in one cluster, where both are undefined. BLAS runs on one
    thread: faster for these small fits, and the same numbers on every machine load.
    """
    if not np.isfinite(z).all():
        raise ValueError("representations contain non-finite values; cannot score clusters")
    gmm = GaussianMixture(n_components=n_clusters, covariance_type="full", max_iter=300,
                          n_init=10, tol=1e-3, random_state=seed)
    with threadpool_limits(1):
        assign = gmm.fit_predict(z.astype(np.float64))
    out: dict[str, float | None] = {
        "nmi": float(normalized_mutual_info_score(labels, assign, average_method="arithmetic"))
    }
    if len(np.unique(assign)) < 2:
        warnings.warn("GMM assigned every sample to one cluster: silhouette and DBI undefined",
                      stacklevel=2)
        out.update(silhouette=None, dbi=None)
    else:
        out.update(silhouette=float(silhouette_score(z, assign)),
                   dbi=float(davies_bouldin_score(z, assign)))
    return out
