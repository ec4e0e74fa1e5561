"""The controller registry is a table: every entry loads lazily, builds a Controller, and is what the
CLI and corridor-nmpc list show; bad observations and weights name the parameter."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import controllers
import corridor_env
from controllers import registry
from controllers.base import Controller, StatelessController, unbatch
from corridor_nmpc.cli import main

ENV = corridor_env.ENV_ID


def test_the_table_is_data_with_lazy_entry_points():
    assert tuple(registry.REGISTRY) == registry.CONTROLLERS
    assert all(e.name == n for n, e in registry.REGISTRY.items())
    assert registry.NMPC_NAMES == (tuple(f"nmpc_{v}" for v in registry.nmpc_variant_names())
                                   + tuple(f"nmpc_{v}_of" for v in registry.OFFSET_FREE_VARIANTS))
    for e in registry.REGISTRY.values():
        module = e.entry_point.partition(":")[0]
        assert module.split(".")[0] in ("controllers", "corridor_env"), e  # never a higher layer
        assert callable(e.load())
        assert e.family in registry.FAMILIES and e.description


def test_the_registry_imports_no_controller_module(tmp_path):
    # a fresh interpreter: importing the registry loads neither the NMPC (casadi) nor torch
    import subprocess

    code = ("import sys, controllers.registry as r; print(r.CONTROLLERS[0]);"
            "print('controllers.nmpc' in sys.modules, 'casadi' in sys.modules, 'torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=tmp_path, env={"PYTHONPATH": ":".join(sys.path)}).stdout.split()
    assert out[0].startswith("nmpc_") and out[1] == "False" and out[3] == "False"


@pytest.mark.parametrize("family", ["nmpc", "kanayama", "rl"])
def test_every_entry_of_a_family_builds_a_controller_on_the_default_env(family):
    env = gym.make(ENV)
    obs, _ = env.reset(seed=0)
    for name in registry.names(family):
        c = registry.make_controller(name, env)
        assert isinstance(c, Controller), name
        action, _ = c.predict(obs)
        assert action.shape == (2,) and np.all(np.abs(action) <= 1.0), name
        assert c.last_info["status"], name
        c.reset()
        if isinstance(c, StatelessController):
            assert c.last_info == {}, name


def test_rl_entries_act_on_the_default_env_as_on_their_own():
    # the model's own layout and the default env's: the same actions to float32 round-off, and
    # the same closed-loop metrics
    from corridor_env.runner import run_episode

    for name in registry.names("rl"):
        layout = registry.controller_env_kwargs(name)
        own_env = gym.make(ENV, scenario="recovery_circle", n_samples=120, **layout)
        default_env = gym.make(ENV, scenario="recovery_circle", n_samples=120)
        own = run_episode(own_env, registry.make_controller(name, own_env), seed=0)
        default = run_episode(default_env, registry.make_controller(name, default_env), seed=0)
        assert np.max(np.abs(own.log.action - default.log.action)) < 1e-5, name
        for key in ("latP95", "viol_pct", "collision_pct"):
            assert own.metrics[key] == pytest.approx(default.metrics[key], abs=1e-6), (name, key)


def test_rl_entries_build_on_their_env():
    for name in registry.names("rl"):
        env = gym.make(ENV, **registry.controller_env_kwargs(name))
        c = registry.make_controller(name, env)
        assert isinstance(c, Controller), name
        obs, _ = env.reset(seed=0)
        assert c.predict(obs)[0].shape == (2,)


def test_an_added_entry_reaches_make_controller_and_the_list(monkeypatch, capsys):
    table = dict(registry.REGISTRY)
    table["kanayama_slow"] = registry.ControllerEntry(
        "kanayama_slow", "kanayama", "controllers.kanayama:KanayamaPolicy.from_env",
        {"gains": "torque_limited", "inner_time_constant": 0.5}, "Kanayama with a slow inner loop")
    monkeypatch.setattr(registry, "REGISTRY", table)
    monkeypatch.setattr(registry, "CONTROLLERS", tuple(table))
    c = registry.make_controller("kanayama_slow", gym.make(ENV))
    assert c.inner_time_constant == 0.5 and c.gains == "torque_limited"
    assert main(["list"]) == 0
    assert "kanayama_slow" in capsys.readouterr().out


def test_unknown_names_and_overrides_name_them():
    with pytest.raises(ValueError, match="nmpc_nope"):
        registry.make_controller("nmpc_nope", gym.make(ENV))
    with pytest.raises(ValueError, match="bogus"):
        registry.make_controller("kanayama", gym.make(ENV), bogus=1)


@pytest.mark.parametrize("name", ["nmpc_improved", "kanayama", "rl"])
@pytest.mark.parametrize("bad", ["abc", ["x"] * 3, {"a": 1}])
def test_a_bad_observation_names_the_parameter(name, bad):
    if name == "rl":
        if not registry.names("rl"):
            pytest.skip("no shipped RL model")
        name = registry.names("rl")[0]
    env = gym.make(ENV, **registry.controller_env_kwargs(name))
    c = registry.make_controller(name, env)
    with pytest.raises(ValueError, match="observation"):
        c.predict(bad)


@pytest.mark.parametrize("kw, name", [({"Q": "big"}, "Q"), ({"R": ["x", 1.0]}, "R"), ({"Q_T": "1"}, "Q_T")])
def test_a_bad_weight_names_the_parameter(kw, name):
    with pytest.raises(ValueError, match=rf"^{name} must be"):
        registry.make_controller("nmpc_improved", gym.make(ENV), **kw)


def test_stateless_controllers_share_the_plumbing():
    from controllers.kanayama import KanayamaPolicy

    assert issubclass(KanayamaPolicy, StatelessController)
    assert "reset" not in vars(KanayamaPolicy)  # inherited, not copied


def test_old_plumbing_module_warns_and_forwards():
    sys.modules.pop("controllers._api", None)
    api = importlib.import_module("controllers._api")
    with pytest.warns(DeprecationWarning, match="controllers.base.unbatch"):
        assert api.finish is unbatch
    # the package's own modules import controllers.base (the whole suite fails on any warning
    # of a deprecated name the project uses itself, pyproject.toml's filterwarnings)
    root = Path(controllers.__file__).parent
    users = [p.name for p in root.glob("*.py") if "controllers._api" in p.read_text() and p.name != "_api.py"]
    assert not users
