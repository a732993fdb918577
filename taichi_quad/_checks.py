"""Argument checks shared by the simulators: env ids and per-env rows of numbers."""
import numpy as np


def env_ids(ids, n_envs: int) -> np.ndarray:
    """``ids`` (None = all, an index array or a boolean mask of length n_envs) as int32 indices;
    ``ValueError`` for out-of-range or duplicate ids."""
    if ids is None:
        return np.arange(n_envs, dtype=np.int32)
    a = np.asarray(ids)
    if a.dtype == bool:
        if a.shape != (n_envs,):
            raise ValueError(f"env_ids: boolean mask must have shape ({n_envs},), got {a.shape}")
        a = np.nonzero(a)[0]
    a = a.astype(np.int64).reshape(-1)
    if a.size and (a.min() < 0 or a.max() >= n_envs):
        raise ValueError(f"env_ids: out of range [0, {n_envs})")
    if len(np.unique(a)) != len(a):
        raise ValueError("env_ids: duplicate ids")
    return a.astype(np.int32)


def rows(name: str, arr, n_rows: int, width: int, dtype) -> np.ndarray:
    """``arr`` as a contiguous (n_rows, width) array of ``dtype``; a (width,) row is broadcast.
    ``ValueError`` naming ``name`` for a wrong shape, NaN or inf."""
    a = np.asarray(arr, dtype=np.float64)
    if a.ndim == 0:
        raise ValueError(f"{name}: expected an array of shape ({n_rows}, {width}), got a scalar")
    if a.ndim == 1 and n_rows == 1 and a.shape[0] == width:
        a = a[None]
    if a.ndim == 1 and a.shape[0] == width:
        a = np.broadcast_to(a, (n_rows, width))
    if a.shape != (n_rows, width):
        raise ValueError(f"{name}: expected shape ({n_rows}, {width}), got {np.shape(arr)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: contains NaN or inf")
    return np.ascontiguousarray(a, dtype=dtype)
