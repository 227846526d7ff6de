"""Clusterability of representations (paper Table 1, REFERENCE.md §4)."""

from __future__ import annotations

import warnings

import numpy as np
from sklearn.metrics import davies_bouldin_score, normalized_mutual_info_score, silhouette_score
from sklearn.mixture import GaussianMixture
from threadpoolctl import threadpool_limits


def clusterability(z: np.ndarray, labels: np.ndarray, n_clusters: int, seed: int
                   ) -> tuple[dict[str, float], dict[str, str]]:
    """GMM (full covariance, max_iter 300, n_init 10, tol 1e-3) with one component per class
    on z (N, L); NMI (arithmetic) between labels and GMM assignments; Silhouette and
    Davies-Bouldin of z under the assignments.

    Returns (scores, skipped): scores holds each of "nmi", "silhouette", "dbi" that is
    defined, skipped the reason for each that is not (never NaN, never an exception):
    non-finite representations or fewer samples than clusters (no mixture can be fit), or
    assignments into fewer than 2 or more than N - 1 clusters (Silhouette and DBI are
    undefined, e.g. one cluster per sample). BLAS runs on one thread: faster for these small
    fits, and the same numbers on every machine load.
    """
    keys = ("nmi", "silhouette", "dbi")
    n = len(z)
    if not np.isfinite(z).all():
        return {}, dict.fromkeys(keys, "the representations hold non-finite values")
    if n < max(n_clusters, 2):
        return {}, dict.fromkeys(keys, f"{n} samples for a mixture of {n_clusters} components")
    gmm = GaussianMixture(n_components=n_clusters, covariance_type="full", max_iter=300,
                          n_init=10, tol=1e-3, random_state=seed)
    with threadpool_limits(1):
        assign = gmm.fit_predict(z.astype(np.float64))
    scores = {"nmi": float(normalized_mutual_info_score(labels, assign,
                                                         average_method="arithmetic"))}
    k = len(np.unique(assign))
    if not 2 <= k <= n - 1:
        reason = (f"the mixture assigned the {n} samples to {k} cluster(s); Silhouette and DBI "
                  "need 2 to N - 1")
        warnings.warn(reason, stacklevel=2)
        return scores, {"silhouette": reason, "dbi": reason}
    scores.update(silhouette=float(silhouette_score(z, assign)),
                  dbi=float(davies_bouldin_score(z, assign)))
    return scores, {}
