"""LPD-Net's ten local features of every point, from one k-nearest-neighbour query per cloud.

As in the original preprocessing (LPD-Net, prepare_data.py): each point's neighbourhood is its k
nearest points, itself included, with k chosen per point from K_RANGE = 20, 30, ..., 100 as the one
of minimum dimensionality entropy -(L ln L + P ln P + S ln S) of its covariance eigenvalues
l1 >= l2 >= l3 (linearity L = (l1 - l2) / l1, planarity P = (l2 - l3) / l1, scattering S = l3 / l1;
0 ln 0 = 0; the first k on ties). The covariance is the sample covariance (divisor k - 1). The ten
features of the chosen neighbourhood, in FEATURES order:

    change of curvature   l3 / (l1 + l2 + l3)
    omnivariance          (l1 l2 l3)^(1/3) / (l1 + l2 + l3)
    linearity             (l1 - l2) / l1
    eigenentropy          -sum of e_i ln e_i, e_i = l_i / (l1 + l2 + l3)
    local density         3 k / (4 pi l1 l2 l3)
    2-D scattering        m1 + m2, the eigenvalues of the x-y block of the covariance
    2-D linearity         m2 / m1 (m1 >= m2)
    max height difference max z - min z over the neighbourhood
    height variance       population variance of z over the neighbourhood
    verticality           |z component| of the normal (the eigenvector of l3)

All of it is vectorised: one KD-tree query of the 100 nearest neighbours, sorted by distance, gives
every candidate neighbourhood as a prefix; the sums of the neighbour offsets and of their products
over each prefix give all nine covariances of every point at once, and numpy's batched symmetric
eigen solver their eigenvalues. Deviations from the original, which yields NaN or infinity on
degenerate neighbourhoods and reads an arbitrary entry of the eigenvector matrix for verticality:
eigenvalues are floored at EIGEN_FLOOR, so every feature is finite, and verticality is the normal's
unsigned z component, the quantity the LPD-Net paper describes.

`normalise` rescales the first nine features of a cloud to [0, 1] by their minimum and maximum (a
constant one becomes 0), as the original loader does; verticality is in [0, 1] already.
"""

from __future__ import annotations

import numpy as np

from vinebench.errors import DataError

K_RANGE: tuple[int, ...] = tuple(range(20, 101, 10))
FEATURES: tuple[str, ...] = ("change_of_curvature", "omnivariance", "linearity", "eigenentropy",
                             "local_density", "scattering_2d", "linearity_2d",
                             "max_height_difference", "height_variance", "verticality")
EIGEN_FLOOR = 1e-12  # in squared cloud units: the clouds here lie in [-1, 1]
_PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))  # upper triangle of a 3 x 3 covariance


def neighbours(xyz: np.ndarray, k: int, workers: int = -1) -> np.ndarray:
    """(N, k) indices of each point's k nearest points, nearest first (the point itself included)."""
    from scipy.spatial import cKDTree

    _, index = cKDTree(xyz).query(xyz, k=k, workers=workers)
    return index.reshape(len(xyz), k)


def covariances(xyz: np.ndarray, index: np.ndarray, ks: tuple[int, ...]) -> np.ndarray:
    """(N, len(ks), 3, 3) sample covariance of each point's first k neighbours, for every k in ks.

    Offsets from the point itself keep the sums small, so the one-pass formula stays accurate.
    """
    terms = np.empty((9, *index.shape))  # the offsets (3, N, K), then their six products
    np.subtract(xyz[index].transpose(2, 0, 1), xyz.T[:, :, None], out=terms[:3])
    for p, (i, j) in enumerate(_PAIRS):
        np.multiply(terms[i], terms[j], out=terms[3 + p])
    starts = np.array((0, *ks[:-1]), dtype=np.intp)
    sums = np.cumsum(np.add.reduceat(terms, starts, axis=2), axis=2)  # (9, N, len(ks))
    k = np.asarray(ks, dtype=np.float64)
    mean = sums[:3] / k
    cov = np.empty((len(xyz), len(ks), 3, 3))
    for p, (i, j) in enumerate(_PAIRS):
        cov[:, :, i, j] = cov[:, :, j, i] = (sums[3 + p] - k * mean[i] * mean[j]) / (k - 1)
    return cov


def prefix_extremes(values: np.ndarray, ks: tuple[int, ...], ufunc: np.ufunc) -> np.ndarray:
    """(N, len(ks)) ufunc (np.maximum or np.minimum) over the first k of each row of (N, K)
    `values`, for every k in ks."""
    starts = np.array((0, *ks[:-1]), dtype=np.intp)
    return ufunc.accumulate(ufunc.reduceat(values, starts, axis=1), axis=1)


def descending(eigenvalues: np.ndarray) -> np.ndarray:
    """Ascending eigenvalues (..., 3) as l1 >= l2 >= l3, floored at EIGEN_FLOOR."""
    return np.maximum(eigenvalues[..., ::-1], EIGEN_FLOOR)


def dimensionality(lam: np.ndarray) -> np.ndarray:
    """(..., 3) linearity, planarity and scattering of eigenvalues l1 >= l2 >= l3 (they sum to 1)."""
    l1, l2, l3 = lam[..., 0], lam[..., 1], lam[..., 2]
    return np.stack([(l1 - l2) / l1, (l2 - l3) / l1, l3 / l1], axis=-1)


def entropy(shares: np.ndarray) -> np.ndarray:
    """-sum of x ln x over the last axis, with 0 ln 0 = 0."""
    safe = np.where(shares > 0, shares, 1.0)
    return -(shares * np.log(safe)).sum(axis=-1)


def local_features(xyz: np.ndarray, ks: tuple[int, ...] = K_RANGE,
                   workers: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """(N, 10) float64 features in FEATURES order, and (N,) the neighbourhood size k of each point.

    Candidate sizes larger than the cloud are left out; in a cloud smaller than the smallest, every
    point's neighbourhood is the whole cloud. Fewer than 3 points raise DataError.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    if len(xyz) < 3:
        raise DataError(f"local features need at least 3 distinct points, not {len(xyz)}")
    ks = tuple(k for k in ks if k <= len(xyz)) or (len(xyz),)
    index = neighbours(xyz, ks[-1], workers)
    cov = covariances(xyz, index, ks)
    lam_all = descending(np.linalg.eigvalsh(cov))
    choice = np.argmin(entropy(dimensionality(lam_all)), axis=1)
    rows = np.arange(len(xyz))
    k = np.asarray(ks)[choice]
    chosen = cov[rows, choice]
    values, vectors = np.linalg.eigh(chosen)
    lam = descending(values)
    l1, l2, l3 = lam[:, 0], lam[:, 1], lam[:, 2]
    total = lam.sum(axis=1)
    product = l1 * l2 * l3
    # x-y block [[a, b], [b, c]]: eigenvalues (a + c) / 2 +- sqrt(((a - c) / 2)^2 + b^2)
    a, b, c = chosen[:, 0, 0], chosen[:, 0, 1], chosen[:, 1, 1]
    half_gap = np.sqrt(((a - c) / 2) ** 2 + b**2)
    m1 = np.maximum((a + c) / 2 + half_gap, EIGEN_FLOOR)
    m2 = np.maximum((a + c) / 2 - half_gap, EIGEN_FLOOR)
    z_max, z_min = (prefix_extremes(xyz[index, 2], ks, ufunc)[rows, choice]
                    for ufunc in (np.maximum, np.minimum))
    features = np.stack([
        l3 / total,
        np.cbrt(product) / total,
        (l1 - l2) / l1,
        entropy(lam / total[:, None]),
        3 * k / (4 * np.pi * product),
        m1 + m2,
        m2 / m1,
        z_max - z_min,
        chosen[:, 2, 2] * (k - 1) / k,
        np.abs(vectors[:, 2, 0]),
    ], axis=1)
    return features, k


def normalise(features: np.ndarray) -> np.ndarray:
    """The first nine columns min-max scaled to [0, 1] over the cloud (constant ones to 0)."""
    out = np.array(features, dtype=np.float64)
    lo = out[:, :9].min(axis=0)
    span = out[:, :9].max(axis=0) - lo
    out[:, :9] = np.where(span > 0, (out[:, :9] - lo) / np.where(span > 0, span, 1.0), 0.0)
    return out


def lpd_input(xyz: np.ndarray, workers: int = -1) -> np.ndarray:
    """(N, 13) float32: the points, then their ten normalised local features.

    Neighbourhoods are found among the distinct points: the repeats that pad a small cloud get the
    features of the point they repeat, instead of neighbourhoods made of their own copies.
    """
    distinct, inverse = np.unique(xyz, axis=0, return_inverse=True)
    features, _ = local_features(distinct, workers=workers)
    local = normalise(features)[inverse.reshape(-1)]
    return np.concatenate([xyz, local], axis=1).astype(np.float32)
