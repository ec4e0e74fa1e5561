"""Imitation policies of an NMPC (approximate MPC) behind the controllers' ``predict()`` API.

:class:`ILPolicy` is a multilayer perceptron from the robot-frame observation (the layout the RL
models take, :data:`corridor_env.observation.ROBOT_HEADER`) to the expert's whole input sequence
``tau_{k+i|k}``, i = 0..N_p-1, as torques divided by the training torque limit; it applies the
first input. The safety-augmented variant that checks the whole sequence is
:class:`controllers.safe_imitation.SafeILPolicy`; training (DAgger on ``nmpc_improved``) is
``corridor_nmpc.imitation``.

A **model directory** (what :meth:`ILPolicy.save` and ``python -m corridor_nmpc.imitation export``
write; shipped ones are ``models/il_<expert>/seed_K``) holds:

* ``policy.json``: the format, the expert, the observation layout (``obs_frame``, ``horizon``), the
  predicted steps ``plan_steps``, the training ``torque_limit`` (N·m), the hidden widths and the
  activation;
* ``weights.npz``: the layers ``W0, b0, W1, b1, ...`` (float32, ``y = x W + b``);
* ``normalization.npz``: ``obs_mean`` and ``obs_std`` of the training observations;
* provenance: ``config.json`` (the training configuration), ``training.json`` (the selected round,
  samples, validation numbers), ``curve.csv`` and ``curve.png``.

Every file is numpy or JSON, read without pickle: loading needs neither torch nor trust in the
files beyond their numbers. A missing or unreadable file is a ValueError naming it.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from controllers.base import PolicyInfo, StatelessController, as_batch, policy_info
from controllers.rl import DECLARED_SEED, SEED_PREFIX, models_dir
from corridor_env.observation import ROW_SIZE, convert_observations, header_size, obs_size

__all__ = ["ACTIVATIONS", "ILPolicy", "MLP", "il_model_seeds", "is_il_model_dir", "shipped_il_models"]

FORMAT = "corridor-nmpc-imitation"
FORMAT_VERSION = 1
POLICY_FILE = "policy.json"
WEIGHTS_FILE = "weights.npz"
NORMALIZATION_FILE = "normalization.npz"
#: Files :meth:`ILPolicy.save` writes (inference); the exporter adds the provenance files.
MODEL_FILES = (POLICY_FILE, WEIGHTS_FILE, NORMALIZATION_FILE)
ACTIVATIONS = ("relu", "tanh")
#: A standard deviation below this is replaced by 1 when observations are normalised (a constant
#: feature, e.g. preview row 0 of a path the robot starts on).
MIN_STD = 1e-6
#: Output entries farther than this (in units of the training torque limit) outside [-1, 1] are
#: reported as ``clipped`` in ``last_info["status"]``; smaller excursions are fitting noise around a
#: saturated label and are clipped without comment.
CLIP_REPORT = 1e-3


def is_il_model_dir(path: str | Path) -> bool:
    """True for a directory :meth:`ILPolicy.load` reads (``policy.json`` of this format)."""
    p = Path(path) / POLICY_FILE
    if not p.is_file():
        return False
    try:
        return json.loads(p.read_text()).get("format") == FORMAT
    except (OSError, ValueError, AttributeError):
        return False


def il_model_seeds(directory: str | Path) -> list[int]:
    """Seeds of an imitation model family directory (``seed_K`` subdirectories with a model)."""
    d = Path(directory)
    out = []
    for p in d.glob(f"{SEED_PREFIX}*") if d.is_dir() else ():
        tail = p.name.removeprefix(SEED_PREFIX)
        if tail.isdigit() and is_il_model_dir(p):
            out.append(int(tail))
    return sorted(out)


def shipped_il_models() -> list[str]:
    """Names of the shipped imitation model families (``models/il_*`` with at least one seed)."""
    root = models_dir()
    if not root.is_dir():
        return []
    return [d.name for d in sorted(root.iterdir()) if d.is_dir() and il_model_seeds(d)]


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"cannot read {str(path)!r}: {exc}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{str(path)!r} is not valid JSON: {exc}") from None


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: np.asarray(z[k]) for k in z.files}
    except (OSError, ValueError, EOFError, KeyError) as exc:
        raise ValueError(f"cannot read {str(path)!r} as a numpy archive: {type(exc).__name__}: "
                         f"{exc}") from None


class MLP:
    """A multilayer perceptron in numpy (float32): ``y = (... act(x W0 + b0) ...) W_L + b_L``,
    the hidden layers with ``activation``, the last one linear; inputs are normalised with
    ``(x - obs_mean) / obs_std`` first."""

    def __init__(self, weights: list[np.ndarray], biases: list[np.ndarray], obs_mean: np.ndarray,
                 obs_std: np.ndarray, activation: str = "relu") -> None:
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {ACTIVATIONS}, got {activation!r}")
        if not weights or len(weights) != len(biases):
            raise ValueError(f"weights and biases must be non-empty lists of equal length, got "
                             f"{len(weights)} and {len(biases)}")
        self.weights = [np.ascontiguousarray(w, dtype=np.float32) for w in weights]
        self.biases = [np.ascontiguousarray(b, dtype=np.float32).reshape(-1) for b in biases]
        width = self.weights[0].shape[0]
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if w.ndim != 2 or w.shape[0] != width or b.shape != (w.shape[1],):
                raise ValueError(f"weights: layer {i} has W {w.shape} and b {b.shape} after an input of "
                                 f"width {width}")
            width = w.shape[1]
        self.n_in, self.n_out = self.weights[0].shape[0], width
        mean = np.asarray(obs_mean, dtype=np.float32).reshape(-1)
        std = np.asarray(obs_std, dtype=np.float32).reshape(-1)
        if mean.shape != (self.n_in,) or std.shape != (self.n_in,):
            raise ValueError(f"obs_mean and obs_std must have {self.n_in} entries, got {mean.shape}, "
                             f"{std.shape}")
        if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(std)) and np.all(std > 0)):
            raise ValueError("obs_std must be positive and obs_mean, obs_std finite")
        self.obs_mean, self.obs_std = mean, std
        self.activation = activation

    @property
    def hidden(self) -> tuple[int, ...]:
        """Widths of the hidden layers."""
        return tuple(int(w.shape[1]) for w in self.weights[:-1])

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Outputs ``(n, n_out)`` of inputs ``(n, n_in)`` (float32)."""
        h = (np.asarray(x, dtype=np.float32) - self.obs_mean) / self.obs_std
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ w + b
            if i < last:
                h = np.maximum(h, 0.0) if self.activation == "relu" else np.tanh(h)
        return h

    def arrays(self) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """``(weights.npz, normalization.npz)`` contents."""
        layers = {}
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            layers[f"W{i}"], layers[f"b{i}"] = w, b
        return layers, {"obs_mean": self.obs_mean, "obs_std": self.obs_std}


class ILPolicy(StatelessController):
    """An imitation policy: the network's first predicted input, with the controllers' ``predict``.

    The network sees the robot-frame observation with ``horizon`` preview rows and torques divided
    by its training ``torque_limit``; :meth:`adapt_to` makes it accept any corridor env's
    observation (the default global frame is converted as :meth:`controllers.RLPolicy.from_env`
    does). Its outputs are torques in units of the training limit; the action is that torque
    divided by the env's limit, clipped to [-1, 1] (status ``clipped`` when the network asked for
    more than :data:`CLIP_REPORT` beyond it, else ``ok``). A non-finite observation, or a
    non-finite network output, gives zero torque (status ``invalid_observation`` /
    ``invalid_output``, ``fallback_source="zero"``). ``solve_time_s`` is the time of the
    conversion and the forward pass.
    """

    def __init__(self, network: MLP, meta: dict[str, Any]) -> None:
        super().__init__()
        self.network = network
        self.meta = self._check_meta(meta, network)
        self.horizon = int(self.meta["horizon"])
        self.plan_steps = int(self.meta["plan_steps"])
        self.torque_limit = float(self.meta["torque_limit"])
        self.source: Path | None = None
        self.seed: int | None = None
        #: (obs_frame, horizon, env torque limit) of the observations ``predict`` receives.
        self.input_layout: tuple[str, int, float] = ("robot", self.horizon, self.torque_limit)

    @staticmethod
    def _check_meta(meta: dict[str, Any], network: MLP) -> dict[str, Any]:
        if not isinstance(meta, dict):
            raise ValueError(f"meta must be a dict, got {type(meta).__name__}")
        for key in ("horizon", "plan_steps", "torque_limit"):
            if key not in meta:
                raise ValueError(f"meta lacks {key!r}")
        horizon, steps, limit = meta["horizon"], meta["plan_steps"], meta["torque_limit"]
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be a positive integer, got {horizon!r}")
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ValueError(f"plan_steps must be a positive integer, got {steps!r}")
        if isinstance(limit, bool) or not isinstance(limit, (int, float)) or not (
                math.isfinite(limit) and limit > 0):
            raise ValueError(f"torque_limit must be a positive number, got {limit!r}")
        if meta.get("obs_frame", "robot") != "robot":
            raise ValueError(f"obs_frame must be 'robot', got {meta.get('obs_frame')!r}")
        if network.n_in != obs_size("robot", horizon):
            raise ValueError(f"the network takes {network.n_in} inputs, a robot-frame observation with "
                             f"horizon {horizon} has {obs_size('robot', horizon)}")
        if network.n_out != 2 * steps:
            raise ValueError(f"the network gives {network.n_out} outputs, plan_steps {steps} needs "
                             f"{2 * steps}")
        out = dict(meta)
        out.update({"format": FORMAT, "version": FORMAT_VERSION, "obs_frame": "robot",
                    "hidden": list(network.hidden), "activation": network.activation})
        return out

    # ------------------------------------------------------------------ persistence
    @classmethod
    def load(cls, name_or_dir: str | Path = "il_nmpc_improved", seed: int | None = None) -> ILPolicy:
        """A model directory, a family directory of ``seed_K`` subdirectories, or a shipped name
        (``models/<name>/seed_K``; ``seed`` None is :data:`controllers.rl.DECLARED_SEED`)."""
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))
                                 or seed < 0):
            raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
        d = Path(name_or_dir)
        if not d.is_dir() and isinstance(name_or_dir, str) and "/" not in name_or_dir \
                and "\\" not in name_or_dir:
            d = models_dir() / name_or_dir
            if not d.is_dir() or not il_model_seeds(d):
                raise ValueError(
                    f"name_or_dir {name_or_dir!r}: no imitation model in {str(d)!r} (shipped: "
                    f"{shipped_il_models()}); train one with `python -m corridor_nmpc.imitation train "
                    f"RUN_DIR --seed 0` and write it there with `python -m corridor_nmpc.imitation "
                    f"export RUN_DIR {d / (SEED_PREFIX + '0')}`")
        seeds = il_model_seeds(d)
        if seeds:
            k = DECLARED_SEED if seed is None else int(seed)
            if k not in seeds:
                raise ValueError(f"seed {seed!r} is not among the seeds {seeds} of {str(d)!r}")
            d = d / f"{SEED_PREFIX}{k}"
        elif seed is not None:
            raise ValueError(f"seed {seed!r} given, but {str(d)!r} holds no seed_K directories")
        if not d.is_dir():
            raise ValueError(f"name_or_dir must be a model directory, got {str(d)!r}")
        policy = cls._load_dir(d)
        policy.source = d
        tail = d.name.removeprefix(SEED_PREFIX)
        policy.seed = int(tail) if d.name.startswith(SEED_PREFIX) and tail.isdigit() else None
        return policy

    @classmethod
    def _load_dir(cls, d: Path) -> ILPolicy:
        for name in MODEL_FILES:
            if not (d / name).is_file():
                raise ValueError(f"model directory {str(d)!r} lacks {name}")
        meta = _read_json(d / POLICY_FILE)
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise ValueError(f"{str(d / POLICY_FILE)!r} is not a {FORMAT} file")
        if meta.get("version") != FORMAT_VERSION:
            raise ValueError(f"{str(d / POLICY_FILE)!r}: format version {meta.get('version')!r}, this "
                             f"release reads {FORMAT_VERSION}")
        layers = _read_npz(d / WEIGHTS_FILE)
        norm = _read_npz(d / NORMALIZATION_FILE)
        n = len(layers) // 2
        try:
            weights = [layers[f"W{i}"] for i in range(n)]
            biases = [layers[f"b{i}"] for i in range(n)]
            network = MLP(weights, biases, norm["obs_mean"], norm["obs_std"],
                          str(meta.get("activation", "relu")))
            return cls(network, meta)
        except KeyError as exc:
            raise ValueError(f"{str(d)!r}: {WEIGHTS_FILE} or {NORMALIZATION_FILE} lacks {exc}") from None
        except ValueError as exc:
            raise ValueError(f"{str(d)!r}: {exc}") from None

    def save(self, directory: str | Path) -> Path:
        """Write ``policy.json``, ``weights.npz`` and ``normalization.npz`` into ``directory``."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        layers, norm = self.network.arrays()
        np.savez(d / WEIGHTS_FILE, **layers)
        np.savez(d / NORMALIZATION_FILE, **norm)
        (d / POLICY_FILE).write_text(json.dumps(self.meta, indent=2) + "\n")
        return d

    @classmethod
    def from_env(cls, env: Any, model: str | Path = "il_nmpc_improved", *, seed: int | None = None
                 ) -> ILPolicy:
        """:meth:`load`, then :meth:`adapt_to` ``env``."""
        return cls.load(model, seed=seed).adapt_to(env)

    def adapt_to(self, env: Any) -> ILPolicy:
        """Accept the observations of ``env`` (its frame, horizon and torque limit). ValueError
        when it previews fewer rows than the network needs."""
        base = env.unwrapped
        frame, horizon = getattr(base, "obs_frame", None), getattr(base, "horizon", None)
        params = getattr(base, "params", None)
        if frame is None or horizon is None or params is None:
            raise ValueError(f"env must be a corridor env with obs_frame, horizon and params, got "
                             f"{type(base).__name__}")
        if int(horizon) < self.horizon:
            raise ValueError(f"env: the network needs a preview of {self.horizon} steps, the env gives "
                             f"{horizon} (build it with horizon={self.horizon})")
        self.input_layout = (str(frame), int(horizon), float(params.torque_limit))
        return self

    @property
    def obs_dim(self) -> int:
        """Length of the observations :meth:`predict` accepts."""
        frame, horizon, _ = self.input_layout
        return obs_size(frame, horizon)

    # ------------------------------------------------------------------ control
    def network_input(self, batch: np.ndarray) -> np.ndarray:
        """The network's robot-frame observations (torques over the training limit) of a batch in
        the input layout."""
        frame, horizon, env_limit = self.input_layout
        x = convert_observations(batch, frame, horizon, "robot", self.horizon, self.torque_limit)
        if frame == "robot" and env_limit != self.torque_limit:  # robot frame: torques / env limit
            start = header_size("robot") + np.arange(self.horizon + 1) * ROW_SIZE
            cols = np.concatenate([start + 5, start + 6])
            x[:, cols] *= np.float32(env_limit / self.torque_limit)
        return x

    def predict_plan(self, batch: np.ndarray) -> np.ndarray:
        """The predicted input sequences ``(n, plan_steps, 2)`` in N·m (unclipped; NaN rows stay
        NaN) of a batch of observations in the input layout."""
        out = self.network(self.network_input(batch)).astype(np.float64)
        return out.reshape(len(batch), self.plan_steps, 2) * self.torque_limit

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Normalised torques (float32 in [-1, 1]) for one observation ``(dim,)`` or a batch."""
        t0 = time.perf_counter()
        frame, horizon, env_limit = self.input_layout
        batch, single = as_batch(observation, obs_size(frame, horizon), np.float32,
                                 f" (env with obs_frame={frame!r}, horizon={horizon})",
                                 "policy.adapt_to(env) or ILPolicy.from_env(env, model)")
        n = len(batch)
        finite = np.isfinite(batch).all(axis=1)
        actions = np.zeros((n, 2), dtype=np.float32)
        statuses = ["invalid_observation"] * n
        if finite.any():
            rows = np.flatnonzero(finite)
            first = self.predict_plan(batch[rows])[:, 0, :] / env_limit
            for j, a in zip(rows, first, strict=True):
                if not np.all(np.isfinite(a)):
                    statuses[j] = "invalid_output"
                    continue
                statuses[j] = "clipped" if np.max(np.abs(a)) > 1.0 + CLIP_REPORT else "ok"
                actions[j] = np.clip(a, -1.0, 1.0)
        per = (time.perf_counter() - t0) / n
        infos: list[PolicyInfo] = [
            policy_info(s, True, per) if s in ("ok", "clipped") else policy_info(s, False, per, 0, "zero")
            for s in statuses]
        return self._publish(actions, infos, single), state
