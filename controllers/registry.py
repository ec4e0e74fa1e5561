"""Controllers by name: a table of :class:`ControllerEntry` records with lazy entry points.

:data:`REGISTRY` maps each name to its record; :data:`CONTROLLERS` lists the names. A record names a
factory ``env, **kwargs -> controller`` as ``"module:attribute"``, imported only when the controller
is built, and the fixed keywords it is called with. The table holds ``nmpc_<variant>`` for every
NMPC variant (:func:`nmpc_variant_names`), ``kanayama`` and ``kanayama_tl``, ``rl_<model>`` for
every shipped model (:func:`controllers.rl.shipped_models`) and the imitation baselines
``il_nmpc_improved`` and ``il_nmpc_improved_safe`` (:mod:`controllers.imitation`; they load
``models/il_nmpc_improved/seed_K`` when built); a path to an RL or imitation model directory is
accepted wherever a name is. :func:`make_controller` builds one (overrides go to its factory);
:func:`controller_spec` gives a picklable factory for ``evaluate``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from controllers.base import Controller
from controllers.imitation import il_model_seeds, is_il_model_dir
from controllers.rl import is_model_dir, model_seeds, shipped_models

FAMILIES = ("nmpc", "kanayama", "rl", "imitation")


@dataclass(frozen=True)
class ControllerEntry:
    """One registered controller: its name, family (``nmpc``, ``kanayama``, ``rl``, ``imitation``), factory as
    ``"module:attribute"`` (called as ``factory(env, **kwargs, **overrides)``) and a description."""

    name: str
    family: str
    entry_point: str
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    description: str = ""

    def load(self) -> Callable[..., Controller]:
        """The factory (imports its module now)."""
        module, _, attr = self.entry_point.partition(":")
        obj: Any = importlib.import_module(module)
        for part in attr.split("."):
            obj = getattr(obj, part)
        return obj

    def build(self, env: Any, **overrides: Any) -> Controller:
        """The controller for ``env``; ``overrides`` go to the factory after the record's keywords."""
        return self.load()(env, **{**self.kwargs, **overrides})


def nmpc_variant_names() -> tuple[str, ...]:
    """The NMPC variants the table registers as ``nmpc_<variant>`` (read in this one place: the
    records of :mod:`controllers.variants`)."""
    from controllers.variants import VARIANTS

    return tuple(VARIANTS)


def load_rl_policy(env: Any, model: str | Path, **overrides: Any) -> Controller:
    """:meth:`controllers.RLPolicy.from_env` of a shipped model name or a model directory: the
    policy acts on ``env``'s observations whatever layout it was trained with (``seed=`` picks a
    training seed)."""
    from controllers.rl import RLPolicy

    return RLPolicy.from_env(env, model, **overrides)


_NMPC = "controllers.nmpc:NMPCPolicy.from_env"
#: Variants registered also as offset-free ``nmpc_<variant>_of`` (:mod:`controllers.offset_free`).
OFFSET_FREE_VARIANTS = ("improved", "standard")
_KANAYAMA = "controllers.kanayama:KanayamaPolicy.from_env"
_RL = "controllers.registry:load_rl_policy"
_IL = "controllers.imitation:ILPolicy.from_env"
_IL_SAFE = "controllers.safe_imitation:SafeILPolicy.from_env"
#: Imitation model families registered as ``il_<name>`` and ``il_<name>_safe`` (corridor_nmpc.imitation).
IMITATION_MODELS = ("il_nmpc_improved",)


def _table() -> dict[str, ControllerEntry]:
    entries = [ControllerEntry(f"nmpc_{v}", "nmpc", _NMPC, {"variant": v}, f"NMPC, variant {v!r}")
               for v in nmpc_variant_names()]
    entries += [ControllerEntry(f"nmpc_{v}_of", "nmpc", _NMPC, {"variant": v, "offset_free": True},
                                f"offset-free NMPC (disturbance estimator), variant {v!r}")
                for v in OFFSET_FREE_VARIANTS]
    entries += [
        ControllerEntry("kanayama", "kanayama", _KANAYAMA, {"gains": "kanayama1990"},
                        "Kanayama et al. (1990) tracking law, the published gains"),
        ControllerEntry("kanayama_tl", "kanayama", _KANAYAMA, {"gains": "torque_limited"},
                        "Kanayama tracking law, lateral gains from the torque limit"),
    ]
    entries += [ControllerEntry(f"rl_{m}", "rl", _RL, {"model": m}, f"shipped RL model {m!r}")
                for m in shipped_models()]
    for m in IMITATION_MODELS:
        expert = m.removeprefix("il_")
        entries += [
            ControllerEntry(m, "imitation", _IL, {"model": m},
                            f"imitation of {expert} (DAgger), first input of the predicted plan"),
            ControllerEntry(f"{m}_safe", "imitation", _IL_SAFE, {"model": m},
                            f"imitation of {expert}, whole plan checked; falls back to the shifted "
                            f"previous plan, then {expert}"),
        ]
    return {e.name: e for e in entries}


#: Every registered controller, by name.
REGISTRY: Mapping[str, ControllerEntry] = _table()
#: Every registered name (model directories given by path are accepted too).
CONTROLLERS: tuple[str, ...] = tuple(REGISTRY)
#: Registered names of one family (``NMPC_NAMES``, ...).
NMPC_NAMES: tuple[str, ...] = tuple(n for n, e in REGISTRY.items() if e.family == "nmpc")
#: ``kanayama*`` name -> gain rule of :class:`controllers.KanayamaPolicy`.
KANAYAMA_NAMES: dict[str, str] = {n: e.kwargs["gains"] for n, e in REGISTRY.items() if e.family == "kanayama"}
RL_NAMES: tuple[str, ...] = tuple(n for n, e in REGISTRY.items() if e.family == "rl")
IMITATION_NAMES: tuple[str, ...] = tuple(n for n, e in REGISTRY.items() if e.family == "imitation")


def names(family: str | None = None) -> tuple[str, ...]:
    """Registered names, of one family or all."""
    if family is not None and family not in FAMILIES:
        raise ValueError(f"family must be one of {FAMILIES} or None, got {family!r}")
    return tuple(n for n, e in REGISTRY.items() if family is None or e.family == family)


def entry(name: str) -> ControllerEntry:
    """The record of a registered name, or an ``rl`` (``imitation``) record for a path to an RL
    (imitation) model directory; ValueError naming ``name`` otherwise."""
    if not isinstance(name, str):
        raise TypeError(f"controller name must be a str, got {type(name).__name__}")
    if name in REGISTRY:
        return REGISTRY[name]
    path = Path(name).expanduser()
    if path.is_dir() and (is_model_dir(path) or model_seeds(path)):
        return ControllerEntry(name, "rl", _RL, {"model": str(path.resolve())}, f"RL model {path}")
    if path.is_dir() and (is_il_model_dir(path) or il_model_seeds(path)):
        return ControllerEntry(name, "imitation", _IL, {"model": str(path.resolve())},
                               f"imitation model {path}")
    raise ValueError(f"controller must be one of {list(CONTROLLERS)} or a model directory, got {name!r}")


def check_name(name: str) -> None:
    """Raise ValueError naming ``name`` unless it is a registered name or a model directory."""
    entry(name)


def controller_env_kwargs(name: str) -> dict[str, Any]:
    """Env keywords the controller needs (an RL model's observation layout); ``{}`` otherwise."""
    e = entry(name)
    if e.family != "rl":
        return {}
    from controllers.rl import RLPolicy

    return dict(RLPolicy.load(e.kwargs["model"]).env_kwargs)


def make_controller(name: str, env: Any, **overrides: Any) -> Controller:
    """The controller ``name`` for ``env``; unknown names and overrides raise ValueError naming them."""
    return entry(name).build(env, **overrides)


@dataclass(frozen=True)
class ControllerSpec:
    """A picklable policy factory (``env -> policy``) and the env keywords it needs."""

    name: str
    overrides: Mapping[str, Any] = field(default_factory=dict)
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)

    def __call__(self, env: Any) -> Controller:
        return make_controller(self.name, env, **dict(self.overrides))


def controller_spec(name: str, **overrides: Any) -> ControllerSpec:
    """:class:`ControllerSpec` of a registered name (overrides as for :func:`make_controller`)."""
    return ControllerSpec(name, dict(overrides), controller_env_kwargs(name))


__all__ = ["CONTROLLERS", "FAMILIES", "IMITATION_MODELS", "IMITATION_NAMES", "KANAYAMA_NAMES", "NMPC_NAMES",
           "REGISTRY", "RL_NAMES",
           "ControllerEntry", "ControllerSpec", "check_name", "controller_env_kwargs", "controller_spec",
           "entry", "load_rl_policy", "make_controller", "names", "nmpc_variant_names"]


def _register_with_evaluation() -> None:
    # controller names in corridor_env.evaluation.evaluate (deprecated) resolve through this table
    from corridor_env import evaluation

    evaluation.register_name_resolver(controller_spec)


_register_with_evaluation()
