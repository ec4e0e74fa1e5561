"""Supervised fit of the imitation network (torch, one thread, deterministic given a seed).

The network is a multilayer perceptron from the normalised robot-frame observation to the
expert's input sequence over the torque limit (``2 N_p`` outputs, linear), fitted from scratch on
the aggregated data set by minibatch Adam on the mean squared error, the learning rate annealed
on a cosine from ``learning_rate`` to 1 % of it over the fit. The result is a numpy
:class:`controllers.imitation.MLP` (inference needs no torch).
"""

from __future__ import annotations

import contextlib
import logging
import math
from collections.abc import Iterator
from typing import Any

import numpy as np

from controllers.imitation import MIN_STD, MLP

logger = logging.getLogger(__name__)

__all__ = ["fit_network", "normalisation"]


def normalisation(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(mean, std)`` of the observations per feature (float32); a standard deviation below
    :data:`controllers.imitation.MIN_STD` (a constant feature) becomes 1."""
    x = np.asarray(obs, dtype=np.float64)
    mean, std = x.mean(axis=0), x.std(axis=0)
    std = np.where(std < MIN_STD, 1.0, std)
    return mean.astype(np.float32), std.astype(np.float32)


@contextlib.contextmanager
def _one_deterministic_thread() -> Iterator[Any]:
    import torch

    threads, deterministic = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    try:
        yield torch
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(deterministic)


def fit_network(obs: np.ndarray, labels: np.ndarray, *, hidden: tuple[int, ...], activation: str,
                epochs: int, batch_size: int, learning_rate: float, seed: int,
                progress: bool = False, desc: str = "fit") -> tuple[MLP, list[float]]:
    """The fitted network (module doc) and the mean training loss of each epoch. ``seed`` seeds
    the initial weights and the minibatch order (torch's generator), so a fit is a function of
    its data, settings and seed."""
    if len(obs) != len(labels) or len(obs) == 0:
        raise ValueError(f"obs and labels must be non-empty with equal lengths, got {len(obs)}, "
                         f"{len(labels)}")
    mean, std = normalisation(obs)
    with _one_deterministic_thread() as torch:
        from tqdm.auto import tqdm

        torch.manual_seed(seed)
        gen = torch.Generator().manual_seed(seed)
        act = {"relu": torch.nn.ReLU, "tanh": torch.nn.Tanh}[activation]
        widths = [obs.shape[1], *hidden, labels.shape[1]]
        layers: list[Any] = []
        for i in range(len(widths) - 1):
            layers.append(torch.nn.Linear(widths[i], widths[i + 1]))
            if i < len(widths) - 2:
                layers.append(act())
        net = torch.nn.Sequential(*layers)
        x = torch.from_numpy(((np.asarray(obs, np.float32) - mean) / std).astype(np.float32))
        y = torch.from_numpy(np.asarray(labels, np.float32))
        n = len(x)
        per_epoch = math.ceil(n / batch_size)
        opt = torch.optim.Adam(net.parameters(), lr=learning_rate)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(epochs * per_epoch, 1),
                                                           eta_min=0.01 * learning_rate)
        losses: list[float] = []
        for _ in tqdm(range(epochs), desc=desc, disable=not progress, leave=False):
            perm = torch.randperm(n, generator=gen)
            total = 0.0
            for b in range(per_epoch):
                idx = perm[b * batch_size:(b + 1) * batch_size]
                loss = torch.mean((net(x[idx]) - y[idx]) ** 2)
                opt.zero_grad()
                loss.backward()
                opt.step()
                sched.step()
                total += float(loss.detach()) * len(idx)
            losses.append(total / n)
        linear = [m for m in net if isinstance(m, torch.nn.Linear)]
        weights = [m.weight.detach().numpy().T.copy() for m in linear]
        biases = [m.bias.detach().numpy().copy() for m in linear]
    logger.debug("fit %s: %d samples, %d epochs, final loss %.3g", desc, n, epochs,
                 losses[-1] if losses else math.nan)
    return MLP(weights, biases, mean, std, activation), losses
