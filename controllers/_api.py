"""Shared ``predict`` plumbing of the controllers: observation batching and the return shape."""

from __future__ import annotations

from typing import Any

import numpy as np


def as_batch(observation: Any, obs_dim: int, dtype: Any = np.float64,
             detail: str = "") -> tuple[np.ndarray, bool]:
    """``(batch (n, obs_dim), single)`` for one observation ``(obs_dim,)`` or a batch.

    Raises ValueError naming ``observation`` on any other shape (``detail`` is appended to the
    message). Values are not checked: non-finite observations are each controller's fallback.
    """
    obs = np.asarray(observation, dtype=dtype)
    single = obs.ndim == 1
    batch = obs.reshape(1, -1) if single else obs
    if batch.ndim != 2 or batch.shape[1] != obs_dim:
        raise ValueError(f"observation must have shape ({obs_dim},) or (n, {obs_dim}){detail}, "
                         f"got {np.shape(observation)}")
    return batch, single


def finish(actions: np.ndarray, infos: list[dict[str, Any]], single: bool
           ) -> tuple[np.ndarray, dict[str, Any] | list[dict[str, Any]]]:
    """``(action, last_info)`` in the shape of the input: ``(actions[0], infos[0])`` for one
    observation, ``(actions, infos)`` for a batch."""
    if single:
        return actions[0], infos[0]
    return actions, infos
