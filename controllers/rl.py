"""Trained stable-baselines3 policies (PPO, SAC, PPO-Lagrangian) behind the controllers' ``predict()`` API.

:meth:`RLPolicy.load` reads three layouts:

* a **project model directory** (what :meth:`RLPolicy.save` writes, and the shipped ``models/ppo``,
  ``models/sac``, ``models/ppo_lagrangian``): ``model.zip``, ``algo.json`` (``{"algo": ...}``),
  ``env_kwargs.json`` (the ``CorridorTracking-v0`` keywords of the observation layout: ``horizon``,
  ``obs_frame``, ...) and, when VecNormalize was used, ``vecnormalize.pkl``;
* an **rl-zoo3 run directory** ``logs/ALGO/ENV_ID_N/``: ``ENV_ID.zip`` (final model) or
  ``best_model.zip`` (``which="best"``), ``ENV_ID/args.yml`` (algo, env id, env kwargs),
  ``ENV_ID/config.yml`` (hyperparameters) and ``ENV_ID/vecnormalize.pkl`` (for the best model
  ``ENV_ID/best_vecnormalize.pkl`` when :class:`corridor_nmpc.training.ValidationCallback` wrote
  one); the evaluation env keywords are inferred from the training env id and its kwargs;
* a **shipped model name** (``"ppo"``, ``"sac"``, ``"ppo_lagrangian"``, :func:`shipped_models`):
  ``models_dir() / name / seed_K`` (one project directory per training seed; ``seed=None`` is the
  declared seed :data:`DECLARED_SEED`, fixed before any result was seen).

Loading needs stable-baselines3 only: the learning-rate and clip-range schedules a training run
pickles (rl-zoo3's among them) are replaced by constants, since inference never uses them.
:meth:`RLPolicy.from_env` adapts a policy to any env's observation layout (a model trained in the
robot frame acts on the default global-frame env: :func:`corridor_env.observation.convert_observations`).

A missing or unreadable file, or a zip whose algorithm differs from the one the directory names,
gives a ValueError naming the file. :meth:`RLPolicy.make_env` builds an evaluation env with the
matching observation layout; observation normalisation happens inside ``predict``.
"""

from __future__ import annotations

import json
import pickle
import time
import zipfile
from importlib import resources
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from controllers.base import PolicyInfo, as_batch, policy_info
from controllers.base import unbatch as finish
from corridor_env.dynamics import ACTION_DIM
from corridor_env.observation import convert_observations, obs_size
from corridor_env.paths import all_path_parameter_names

ALGOS = ("ppo", "sac", "ppo_lagrangian")
MODEL_FILE = "model.zip"
VECNORM_FILE = "vecnormalize.pkl"
BEST_VECNORM_FILE = "best_vecnormalize.pkl"
ENV_KWARGS_FILE = "env_kwargs.json"
ALGO_FILE = "algo.json"
ZOO_ARGS_FILE = "args.yml"
ZOO_CONFIG_FILE = "config.yml"
#: ``CorridorTracking-v0`` keywords that describe one scenario or the training episodes, not the
#: observation layout or the robot: dropped when a zoo run trained on CorridorTracking-v0 is loaded.
_SCENARIO_KEYS = ("scenario", "path", "n_samples", "initial_lateral_error", "initial_heading_error",
                  "initial_error_range", *all_path_parameter_names(),
                  "reward_scale", "terminate_on_collision", "render_mode")
#: zoo hyperparameters that change what the policy sees; not supported by :class:`RLPolicy`.
_UNSUPPORTED_ZOO_KEYS = ("frame_stack", "vec_env_wrapper")
#: env wrappers named in a zoo ``config.yml`` that only change the reward or the info (safe to drop
#: at evaluation).
_REWARD_ONLY_WRAPPERS = ("corridor_env.wrappers.LogCostReward", "corridor_env.wrappers.ContactCost")


#: Seed loaded when none is given (``RLPolicy.load("ppo")``, registry name ``rl_ppo``): the first
#: seed of the campaign, declared before training.
DECLARED_SEED = 0
SEED_PREFIX = "seed_"
#: SB3 attributes that only training uses; replaced by constants on load (their pickles may name
#: classes of the training toolchain, e.g. rl-zoo3's schedules).
_INFERENCE_CUSTOM_OBJECTS: dict[str, Any] = {
    "learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": lambda _: 0.0,
    "clip_range_vf": None,
}


def models_dir() -> Path:
    """Directory of the shipped models: the installed package data ``controllers/models`` or,
    in a checkout, the repository's ``models/``."""
    try:
        root = Path(str(resources.files("controllers.models")))
        if root.is_dir():
            return root
    except (ModuleNotFoundError, TypeError):
        pass
    return Path(__file__).resolve().parent.parent / "models"


def model_seeds(directory: str | Path) -> list[int]:
    """Seeds of a model family directory (``seed_K`` subdirectories that hold a model)."""
    d = Path(directory)
    out = []
    for p in d.glob(f"{SEED_PREFIX}*") if d.is_dir() else ():
        tail = p.name.removeprefix(SEED_PREFIX)
        if tail.isdigit() and is_model_dir(p):
            out.append(int(tail))
    return sorted(out)


def shipped_models() -> list[str]:
    """Names of the shipped models (``RLPolicy.load(name)``; registry ``rl_<name>``)."""
    root = models_dir()
    if not root.is_dir():
        return []
    return [d.name for d in sorted(root.iterdir()) if d.is_dir() and (is_model_dir(d) or model_seeds(d))]


def is_model_dir(path: str | Path) -> bool:
    """True for a directory :meth:`RLPolicy.load` can read: a project model directory
    (``model.zip``) or an rl-zoo3 run directory (``ENV_ID/args.yml``)."""
    p = Path(path)
    return (p / MODEL_FILE).is_file() or (p.is_dir() and any(p.glob(f"*/{ZOO_ARGS_FILE}")))


def _algo_class(algo: str) -> type:
    from stable_baselines3 import PPO, SAC

    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    if algo == "ppo_lagrangian":
        from controllers.ppo_lagrangian import PPOLagrangian

        return PPOLagrangian
    return {"ppo": PPO, "sac": SAC}[algo]


def zip_algo(path: str | Path) -> str:
    """The algorithm that saved an SB3 zip (``ppo``, ``sac`` or ``ppo_lagrangian``), read from its
    ``data`` entry; ValueError naming the file if it is not a readable SB3 zip of one of them."""
    p = Path(path)
    try:
        with zipfile.ZipFile(p) as z:
            data = json.loads(z.read("data"))
    except (OSError, zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{str(p)!r} is not a readable stable-baselines3 model zip: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{str(p)!r}: its 'data' entry is not a JSON object")
    if "lagrange" in data and "clip_range" in data:
        return "ppo_lagrangian"
    if "clip_range" in data:
        return "ppo"
    if "target_entropy" in data and "tau" in data:
        return "sac"
    module = (data.get("policy_class") or {}).get("__module__") if isinstance(data.get("policy_class"),
                                                                              dict) else None
    raise ValueError(f"{str(p)!r} was saved by an algorithm other than {ALGOS} (policy {module!r})")


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"cannot read {str(path)!r}: {exc}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{str(path)!r} is not valid JSON: {exc}") from None


class _ZooLoader:
    """A safe YAML loader that also reads the ``OrderedDict`` tag rl-zoo3 writes into ``args.yml``."""

    @staticmethod
    def load(path: Path) -> Any:
        import yaml

        class Loader(yaml.SafeLoader):
            pass

        def ordered_dict(loader: Any, node: Any) -> dict[str, Any]:
            pairs = loader.construct_sequence(node.value[0], deep=True) if node.value else []
            return {k: v for k, v in pairs}

        def tuple_(loader: Any, node: Any) -> tuple[Any, ...]:
            return tuple(loader.construct_sequence(node, deep=True))

        Loader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", ordered_dict)
        Loader.add_constructor("tag:yaml.org,2002:python/tuple", tuple_)
        try:
            return yaml.load(path.read_text(), Loader=Loader)  # noqa: S506 (restricted SafeLoader)
        except OSError as exc:
            raise ValueError(f"cannot read {str(path)!r}: {exc}") from None
        except yaml.YAMLError as exc:
            raise ValueError(f"{str(path)!r} is not valid YAML: {exc}") from None


def _load_vecnormalize(path: Path, obs_dim: int) -> Any:
    from stable_baselines3.common.vec_env import VecNormalize

    try:
        with open(path, "rb") as f:
            vecnorm = pickle.load(f)  # a VecNormalize without its venv: only its statistics
    except Exception as exc:  # noqa: BLE001  (unpickling can raise almost anything)
        raise ValueError(f"cannot unpickle {str(path)!r}: {type(exc).__name__}: {exc}") from None
    if not isinstance(vecnorm, VecNormalize):
        raise ValueError(f"{str(path)!r} holds a {type(vecnorm).__name__}, not a VecNormalize")
    if vecnorm.norm_obs and np.shape(vecnorm.obs_rms.mean) != (obs_dim,):
        raise ValueError(f"{str(path)!r} normalises {np.shape(vecnorm.obs_rms.mean)} observations, "
                         f"the model expects ({obs_dim},)")
    vecnorm.training = False
    vecnorm.norm_reward = False
    # attributes VecNormalize.__getstate__ expects, so the statistics can be saved again
    vecnorm.venv, vecnorm.class_attributes, vecnorm.returns = None, {}, np.zeros(1)
    return vecnorm


def _eval_env_kwargs(env_id: str, env_kwargs: dict[str, Any], source: Path) -> dict[str, Any]:
    """``CorridorTracking-v0`` keywords with the observation layout of a zoo run's training env."""
    from corridor_env import ENV_ID, RANDOM_ENV_ID
    from corridor_env.training_distribution import RandomTrackingEnv

    if env_id == RANDOM_ENV_ID:
        try:
            return RandomTrackingEnv(**env_kwargs).eval_env_kwargs()
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{str(source)!r}: env_kwargs {env_kwargs!r} do not build {env_id}: "
                             f"{exc}") from None
    if env_id == ENV_ID:
        return {k: v for k, v in env_kwargs.items() if k not in _SCENARIO_KEYS}
    raise ValueError(f"{str(source)!r}: the model was trained on {env_id!r}, not on {RANDOM_ENV_ID!r} "
                     f"or {ENV_ID!r}")


class RLPolicy:
    """A trained SB3 policy with the NMPC policies' ``predict`` API and ``last_info`` timing.

    ``last_info["solve_time_s"]`` is the inference time (normalisation + network forward pass).
    Actions are deterministic by default and clipped to the action box ``[-1, 1]``; a non-finite
    observation gives zero torque with status ``invalid_observation`` (as NMPC and Kanayama).
    """

    def __init__(self, model: Any, env_kwargs: dict[str, Any], algo: str,
                 vecnormalize: Any | None = None) -> None:
        if algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
        self.model = model
        self.algo = algo
        self.env_kwargs = dict(env_kwargs)
        self.vecnormalize = vecnormalize
        self.obs_dim = int(np.prod(model.observation_space.shape))
        self.source: Path | None = None
        self.seed: int | None = None
        #: (obs_frame, horizon, torque_limit) of the observations ``predict`` receives, when they
        #: differ from the model's own layout (:meth:`adapt_to`).
        self.input_layout: tuple[str, int, float] | None = None
        self.last_info: PolicyInfo | list[PolicyInfo] | dict[str, Any] = {}

    # ------------------------------------------------------------------ persistence
    @classmethod
    def load(cls, name_or_dir: str | Path, device: str = "cpu", which: str = "final",
             seed: int | None = None) -> RLPolicy:
        """Load a project model directory, an rl-zoo3 run directory or a shipped model by name.

        ``which`` (zoo run directories only): ``"final"`` (``ENV_ID.zip``, default) or ``"best"``
        (``best_model.zip``). ``seed``: which training seed of a model family (a shipped name or a
        directory of ``seed_K`` subdirectories); default :data:`DECLARED_SEED`."""
        if which not in ("final", "best"):
            raise ValueError(f"which must be 'final' or 'best', got {which!r}")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))
                                 or seed < 0):
            raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
        d = Path(name_or_dir)
        if not d.is_dir() and isinstance(name_or_dir, str) and "/" not in name_or_dir \
                and "\\" not in name_or_dir:
            shipped = models_dir() / name_or_dir
            if not shipped.is_dir():
                raise ValueError(f"name_or_dir {name_or_dir!r} is neither a directory nor a shipped "
                                 f"model (shipped: {shipped_models()})")
            d = shipped
        seeds = model_seeds(d)
        if seeds:
            k = DECLARED_SEED if seed is None else int(seed)
            if k not in seeds:
                raise ValueError(f"seed {seed!r} is not among the seeds {seeds} of {str(d)!r}")
            family, d = d, d / f"{SEED_PREFIX}{k}"
        elif seed is not None:
            raise ValueError(f"seed {seed!r} given, but {str(d)!r} holds one model, not seed_K directories")
        else:
            family = None
        if not d.is_dir():
            raise ValueError(f"name_or_dir must be a model directory, got {str(d)!r}")
        if (d / MODEL_FILE).exists():
            policy = cls._load_project(d, device)
        else:
            zoo = sorted(p.parent for p in d.glob(f"*/{ZOO_ARGS_FILE}"))
            if not zoo:
                raise ValueError(f"{str(d)!r} holds neither {MODEL_FILE} (project layout) nor "
                                 f"ENV_ID/{ZOO_ARGS_FILE} (rl-zoo3 run directory)")
            if len(zoo) > 1:
                raise ValueError(f"{str(d)!r} holds several rl-zoo3 parameter dirs: {[p.name for p in zoo]}")
            policy = cls._load_zoo(d, zoo[0], device, which)
        policy.source = d
        policy.seed = int(d.name.removeprefix(SEED_PREFIX)) if family is not None else None
        return policy

    @classmethod
    def from_env(cls, env: gym.Env, name_or_dir: str | Path, *, seed: int | None = None,
                 device: str = "cpu", which: str = "final") -> RLPolicy:
        """:meth:`load`, then :meth:`adapt_to` ``env``: the policy acts on ``env``'s observations
        whatever layout it was trained with."""
        return cls.load(name_or_dir, device=device, which=which, seed=seed).adapt_to(env)

    def adapt_to(self, env: gym.Env) -> RLPolicy:
        """Accept the observations of ``env`` (its frame and horizon), converting them to the
        model's layout inside :meth:`predict` (float32 round-off aside, the same observation the
        model's own env gives); the model's own layout (:meth:`make_env`) is still accepted as it
        is. ValueError when ``env`` previews fewer rows than the model needs or is in the robot
        frame while the model wants the global one."""
        base = env.unwrapped
        frame, horizon = getattr(base, "obs_frame", None), getattr(base, "horizon", None)
        if frame is None or horizon is None:
            raise ValueError("env must be a corridor env with obs_frame and horizon, "
                             f"got {type(base).__name__}")
        mine = self._model_layout()
        if (frame, int(horizon)) == mine[:2]:
            self.input_layout = None
            return self
        if int(horizon) < mine[1]:
            raise ValueError(f"env: the model needs a preview of {mine[1]} steps, the env gives {horizon} "
                             f"(build it with horizon={mine[1]})")
        if frame == "robot" and mine[0] == "global":
            raise ValueError("env: a robot-frame observation cannot be converted to the global frame "
                             "this model was trained on (the unwrapped heading is lost)")
        self.input_layout = (str(frame), int(horizon), float(base.params.torque_limit))
        return self

    def _layout_text(self) -> str:
        frame, horizon = self._model_layout()
        return f"obs_frame={frame!r}, horizon={horizon}"

    def _model_layout(self) -> tuple[str, int]:
        frame = str(self.env_kwargs.get("obs_frame", "global"))
        horizon = int(self.env_kwargs.get("horizon", 20))
        return frame, horizon

    @classmethod
    def _load_project(cls, d: Path, device: str) -> RLPolicy:
        for name in (ALGO_FILE, ENV_KWARGS_FILE):
            if not (d / name).is_file():
                raise ValueError(f"model directory {str(d)!r} lacks {name}")
        record = _read_json(d / ALGO_FILE)
        algo = record.get("algo") if isinstance(record, dict) else None
        if algo not in ALGOS:
            raise ValueError(f"{str(d / ALGO_FILE)!r} must hold {{\"algo\": one of {ALGOS}}}, got {record!r}")
        env_kwargs = _read_json(d / ENV_KWARGS_FILE)
        if not isinstance(env_kwargs, dict):
            raise ValueError(f"{str(d / ENV_KWARGS_FILE)!r} must hold a JSON object, got {env_kwargs!r}")
        vec = d / VECNORM_FILE
        return cls._build(d / MODEL_FILE, algo, env_kwargs, vec if vec.exists() else None, device)

    @classmethod
    def _load_zoo(cls, d: Path, params: Path, device: str, which: str) -> RLPolicy:
        args = _ZooLoader.load(params / ZOO_ARGS_FILE)
        if not isinstance(args, dict) or not isinstance(args.get("algo"), str) \
                or not isinstance(args.get("env"), str):
            raise ValueError(f"{str(params / ZOO_ARGS_FILE)!r} must be rl-zoo3 arguments with 'algo' "
                             "and 'env'")
        algo, env_id = args["algo"], args["env"]
        if algo not in ALGOS:
            raise ValueError(f"{str(params / ZOO_ARGS_FILE)!r}: algo {algo!r} is not one of {ALGOS}")
        config_path = params / ZOO_CONFIG_FILE
        config = _ZooLoader.load(config_path) if config_path.exists() else {}
        if not isinstance(config, dict):
            raise ValueError(f"{str(config_path)!r} must hold a mapping of hyperparameters")
        config = {k: v for k, v in (config.items() if not isinstance(config, list) else config)}
        for key in _UNSUPPORTED_ZOO_KEYS:
            if config.get(key):
                raise ValueError(f"{str(config_path)!r}: {key} is not supported by RLPolicy")
        wrapper = config.get("env_wrapper")
        wrappers = wrapper if isinstance(wrapper, list) else [wrapper] if wrapper else []
        for w in wrappers:
            name = w if isinstance(w, str) else next(iter(w)) if isinstance(w, dict) else repr(w)
            if name not in _REWARD_ONLY_WRAPPERS:
                raise ValueError(f"{str(config_path)!r}: env_wrapper {name!r} may change the observation; "
                                 f"only {_REWARD_ONLY_WRAPPERS} are supported")
        env_kwargs = _eval_env_kwargs(env_id, dict(args.get("env_kwargs") or {}), params / ZOO_ARGS_FILE)
        model_path = d / (f"{env_id}.zip" if which == "final" else "best_model.zip")
        vec = params / VECNORM_FILE
        if which == "best" and (params / BEST_VECNORM_FILE).exists():
            vec = params / BEST_VECNORM_FILE
        normalize = config.get("normalize", False)
        if normalize and not vec.exists():
            raise ValueError(f"{str(config_path)!r} says normalize but {str(vec)!r} is missing")
        return cls._build(model_path, algo, env_kwargs, vec if vec.exists() else None, device)

    @classmethod
    def _build(cls, model_path: Path, algo: str, env_kwargs: dict[str, Any], vec: Path | None,
               device: str) -> RLPolicy:
        if not model_path.is_file():
            raise ValueError(f"model file {str(model_path)!r} is missing")
        found = zip_algo(model_path)
        if found != algo:
            raise ValueError(f"{str(model_path)!r} was saved by {found}, but its directory says "
                             f"{algo}")
        try:
            model = _algo_class(algo).load(model_path, device=device,
                                           custom_objects=_INFERENCE_CUSTOM_OBJECTS)
        except Exception as exc:  # noqa: BLE001  (SB3 load errors are of many types)
            raise ValueError(f"cannot load {str(model_path)!r} as {algo}: {type(exc).__name__}: "
                             f"{exc}") from None
        obs_dim = int(np.prod(model.observation_space.shape))
        vecnorm = _load_vecnormalize(vec, obs_dim) if vec is not None else None
        policy = cls(model, env_kwargs, algo, vecnorm)
        try:
            expected = policy.make_env().observation_space.shape
        except (TypeError, ValueError) as exc:
            raise ValueError(f"env kwargs {env_kwargs!r} of {str(model_path)!r} do not build an env: "
                             f"{exc}") from None
        if expected != model.observation_space.shape:
            raise ValueError(f"{str(model_path)!r} expects observations {model.observation_space.shape}, "
                             f"its env kwargs {env_kwargs!r} give {expected}")
        return policy

    def save(self, directory: str | Path) -> Path:
        """Write the project layout: ``model.zip``, ``env_kwargs.json``, ``algo.json``,
        ``vecnormalize.pkl``."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        self.model.save(d / MODEL_FILE)
        (d / ENV_KWARGS_FILE).write_text(json.dumps(self.env_kwargs, indent=2) + "\n")
        (d / ALGO_FILE).write_text(json.dumps({"algo": self.algo}) + "\n")
        if self.vecnormalize is not None:
            self.vecnormalize.save(str(d / VECNORM_FILE))
        return d

    # ------------------------------------------------------------------ envs
    def make_env(self, scenario: str = "recovery_line", **overrides: Any) -> gym.Env:
        """``CorridorTracking-v0`` for ``scenario`` with the training observation layout; :meth:`predict`
        acts on it whether or not the policy was adapted to another env (:meth:`adapt_to`)."""
        import corridor_env  # noqa: F401  (registers the env id)
        from corridor_env.env_ids import ENV_ID

        return gym.make(ENV_ID, scenario=scenario, **{**self.env_kwargs, **overrides})

    # ------------------------------------------------------------------ control
    def reset(self, index: int | None = None) -> None:
        """Stateless policy: nothing to forget (the controllers' common ``reset``); clears
        ``last_info`` when ``index`` is None."""
        if index is None:
            self.last_info = {}

    def _normalize(self, obs: np.ndarray) -> np.ndarray:
        if self.vecnormalize is None:
            return obs
        return np.asarray(self.vecnormalize.normalize_obs(obs), dtype=np.float32)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Action(s) in the env's normalised units for one observation (dim,) or a batch (n, dim).

        Like the other controllers, a non-finite observation gives zero torque with status
        ``invalid_observation`` (``success`` False, ``fallback_source="zero"``) instead of an exception;
        the finite rows of a batch go through the network as usual. Observations come in the
        model's own layout (:meth:`make_env`) or, after :meth:`adapt_to` / :meth:`from_env`, in that
        env's; the two never have the same length unless they are the same layout. Any other shape
        raises ValueError naming the call that builds a policy for the env in hand."""
        t0 = time.perf_counter()
        own = np.shape(observation)[-1:] == (self.obs_dim,)
        if self.input_layout is not None and not own:
            frame, horizon, limit = self.input_layout
            batch, single = as_batch(observation, obs_size(frame, horizon), np.float32,
                                     f" (the env it was adapted to: obs_frame={frame!r}, horizon={horizon}; "
                                     f"or ({self.obs_dim},), its own layout: make_env())",
                                     "policy.adapt_to(env)")
            mine = self._model_layout()
            batch = convert_observations(batch, frame, horizon, mine[0], mine[1], limit)
        else:
            batch, single = as_batch(observation, self.obs_dim, np.float32,
                                     f" (the model's own layout, make_env(): {self._layout_text()})",
                                     "RLPolicy.from_env(env, name_or_dir), or policy.adapt_to(env)")
        n = len(batch)
        finite = np.isfinite(batch).all(axis=1)
        action = np.zeros((n, ACTION_DIM), dtype=np.float32)
        if finite.any():
            good = batch if finite.all() else batch[finite]
            out, _ = self.model.predict(self._normalize(good), deterministic=deterministic)
            action[finite] = np.clip(np.asarray(out, dtype=np.float32).reshape(len(good), -1),
                                     -1.0, 1.0)
        elapsed = time.perf_counter() - t0
        per = elapsed / n
        infos = [policy_info("ok", True, per) if ok else
                 policy_info("invalid_observation", False, per, 0, "zero") for ok in finite]
        action, self.last_info = finish(action, infos, single)
        return action, state
