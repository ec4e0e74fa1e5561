"""One name per concept (1.0): every renamed keyword, attribute, module name and flag keeps its
old name for one release with a warning naming the new one; the old and the new name give the
same object; the registry of aliases is complete and the CHANGELOG lists each with its removal."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import gymnasium as gym
import pytest

import corridor_env  # noqa: F401 (registers the env)
from controllers import NMPCPolicy
from controllers.nmpc_settings import settings_from_env
from corridor_env.deprecation import ALIASES, REMOVAL, CorridorDeprecationWarning
from corridor_nmpc.argtypes import reset_deprecation_warnings
from corridor_nmpc.cli import main

ROOT = Path(__file__).resolve().parents[1]


def make(**kw):
    return gym.make("CorridorTracking-v0", scenario="recovery_line", **kw)


@pytest.mark.parametrize("old, new", [
    ({"horizon": 8}, {"prediction_horizon": 8}),
    ({"qpsol": "qrqp"}, {"qp_solver": "qrqp"}),
    ({"jit": False}, {"compiled": False}),
    ({"realtime": True}, {"deadline_s": "variant"}),
])
def test_deprecated_override_gives_the_settings_of_its_new_name(old, new):
    env = make()
    with pytest.warns(CorridorDeprecationWarning, match=f"'{next(iter(new))}.*{REMOVAL}"):
        before = settings_from_env(env, "improved", **old)
    assert before == settings_from_env(env, "improved", **new)


def test_realtime_false_is_no_deadline_and_bad_values_name_the_old_keyword():
    env = make()
    with pytest.warns(CorridorDeprecationWarning):
        assert settings_from_env(env, "improved", realtime=False).solver.deadline_s is None
    for old, bad in (("realtime", "yes"), ("jit", 1)):
        with pytest.warns(CorridorDeprecationWarning), pytest.raises(ValueError, match=old):
            settings_from_env(env, "improved", **{old: bad})


@pytest.mark.parametrize("old, new", [("horizon", "prediction_horizon"), ("qpsol", "qp_solver"),
                                      ("jit", "compiled")])
def test_old_and_new_name_together_is_a_value_error(old, new):
    value = {"horizon": 8, "qpsol": "qrqp", "jit": False}[old]
    with pytest.warns(CorridorDeprecationWarning), pytest.raises(ValueError, match=f"{new}.*{old}"):
        settings_from_env(make(), "improved", **{old: value, new: value})


def test_compensated_delay_and_its_old_name():
    env = make(horizon=23)
    new = NMPCPolicy.from_env(env, variant="improved", compensated_delay=3, compiled=False)
    assert new.compensated_delay == 3 and new.settings.prediction_horizon == 20
    with pytest.warns(CorridorDeprecationWarning, match="compensated_delay"):
        old = NMPCPolicy.from_env(env, variant="improved", input_delay=3, compiled=False)
    assert old.compensated_delay == 3 and old.settings == new.settings
    with pytest.warns(CorridorDeprecationWarning, match="compensated_delay"):
        assert old.input_delay == 3
    with pytest.warns(CorridorDeprecationWarning), pytest.raises(ValueError, match="not both"):
        NMPCPolicy.from_env(env, variant="improved", compensated_delay=3, input_delay=3)
    with pytest.warns(CorridorDeprecationWarning, match="compensated_delay"):
        direct = NMPCPolicy(new.settings, obs_horizon=23, input_delay=3)
    assert direct.compensated_delay == 3


def test_deprecated_attributes_read_the_new_ones():
    s = settings_from_env(make(), "improved", compiled=False)
    pairs = [(s, "horizon", s.prediction_horizon), (s.solver, "budget_s", s.solver.deadline),
             (s.solver, "qpsol", s.solver.qp_solver)]
    for obj, old, value in pairs:
        with pytest.warns(CorridorDeprecationWarning, match=old):
            assert getattr(obj, old) == value
    with pytest.warns(CorridorDeprecationWarning, match="c_compiler"):
        assert s.solver.c_compiler == s.solver.resolved_compiler


@pytest.mark.parametrize("module, old, new", [
    ("corridor_env", "VARIANTS", "PAPER_VARIANTS"),
    ("corridor_env.costs", "VARIANTS", "PAPER_VARIANTS"),
    ("corridor_env.costs", "NMPC_VARIANTS", "VARIANT_NAMES"),
    ("controllers.nmpc_settings", "ALL_VARIANTS", None),
    ("controllers.solvers", "QPSOLS", "QP_SOLVERS"),
])
def test_deprecated_module_names_forward(module, old, new):
    mod = importlib.import_module(module)
    with pytest.warns(CorridorDeprecationWarning, match=old):
        value = getattr(mod, old)
    if new is None:
        from controllers.variants import VARIANT_NAMES
        assert value == VARIANT_NAMES
    else:
        assert value == getattr(mod, new)
    with pytest.raises(AttributeError, match="no attribute"):
        getattr(mod, old + "_NOPE")


def test_one_meaning_of_variants():
    from controllers.variants import VARIANT_NAMES, VARIANTS, Variant
    from corridor_env.costs import PAPER_VARIANTS
    from corridor_env.costs import VARIANT_NAMES as ENV_NAMES

    assert all(isinstance(v, Variant) for v in VARIANTS.values())  # the records
    assert tuple(VARIANTS) == VARIANT_NAMES == ENV_NAMES           # their names
    assert VARIANT_NAMES[:len(PAPER_VARIANTS)] == PAPER_VARIANTS   # the paper's five first


def test_deprecated_flag_warns_and_parses_as_the_new_one(tmp_path, capsys):
    reset_deprecation_warnings()
    out = tmp_path / "c"
    assert main(["export-c", "--variant", "standard", "--horizon", "4", "--steps", "2",
                 "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "--horizon is deprecated, use --prediction-horizon" in err and REMOVAL in err
    assert "#define NMPC_HORIZON 4" in (out / "nmpc_layout.h").read_text()


def _registered() -> list[tuple[str, str, str]]:
    # the aliases registered where they are defined: import every module that defines some and
    # build the command line's parsers (the flags register when their parser is built)
    for name in ("corridor_env", "corridor_env.evaluation", "corridor_env.report", "corridor_env.wrappers",
                 "controllers", "controllers._api", "controllers.nmpc", "controllers.solvers",
                 "controllers.nmpc_settings", "corridor_nmpc"):
        importlib.import_module(name)
    from corridor_nmpc.cli import build_parser

    build_parser()
    return list(ALIASES)


def test_every_alias_is_in_the_changelog_with_its_removal():
    aliases = _registered()
    assert len(aliases) >= 30
    text = (ROOT / "CHANGELOG.md").read_text()
    section = text[text.index("## [1.0.0]"):]
    section = section[:section.index("\n## [", 1)]
    assert f"removed in {REMOVAL}" in section
    missing = [(where, old) for where, old, _ in aliases
               if not re.search(rf"`{re.escape(old)}`", section)]
    assert not missing, f"aliases missing from the 1.0.0 section of CHANGELOG.md: {missing}"


def test_the_reference_table_lists_every_alias(tmp_path):
    import sys

    sys.path.insert(0, str(ROOT / "docs"))
    try:
        generate = importlib.import_module("generate")
    finally:
        sys.path.remove(str(ROOT / "docs"))
    page = generate.names_text()
    for where, old, new in _registered():
        assert f"`{old}`" in page and f"`{new}`" in page, (where, old)


def _env_keywords() -> set[str]:
    import inspect

    from corridor_env.env import _SCENARIO_OVERRIDES, CorridorTrackingEnv
    from corridor_env.params import ROBOT_PARAM_NAMES
    from corridor_env.plant import PLANT_EFFECT_NAMES

    sig = set(inspect.signature(CorridorTrackingEnv.__init__).parameters) - {"self", "overrides"}
    return sig | set(ROBOT_PARAM_NAMES) | set(_SCENARIO_OVERRIDES) | set(PLANT_EFFECT_NAMES)


def _cli_flags() -> dict[str, set[str]]:
    import argparse

    from corridor_nmpc.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return {name: {o for a in p._actions if a.help != argparse.SUPPRESS for o in a.option_strings}
            for name, p in sub.choices.items()}


def test_every_concept_name_is_taken_where_the_table_says():
    import inspect
    from functools import reduce

    from controllers.nmpc_settings import OVERRIDES
    from corridor_nmpc.vocabulary import CONCEPTS

    env_kw = _env_keywords()
    signature = set(inspect.signature(NMPCPolicy.from_env).parameters) - {"env", "overrides"}
    controller_kw = set(OVERRIDES) | signature
    settings = settings_from_env(make(), "improved", compiled=False)
    flags = _cli_flags()
    for c in CONCEPTS:
        assert c.env is None or c.env in env_kw, c
        assert c.controller is None or c.controller in controller_kw, c
        if c.settings is not None:
            reduce(getattr, c.settings.split("."), settings)  # AttributeError if absent
        for entry in c.cli:
            command, flag = entry.split()
            assert flag in flags[command], c


def test_no_name_stands_for_two_concepts():
    from corridor_nmpc.vocabulary import CONCEPTS

    owner: dict[str, str] = {}
    for c in CONCEPTS:
        names = {c.env, c.controller, c.settings and c.settings.split(".")[-1]}
        names |= {entry.split()[1].lstrip("-").replace("-", "_") for entry in c.cli}
        for name in names - {None}:
            assert owner.setdefault(name, c.concept) == c.concept, (name, owner[name], c.concept)



def test_the_shipped_models_load_and_act_under_the_new_names():
    # the suite turns a deprecated name into an error: every shipped model's saved configuration
    # (env keywords, the imitation config) builds its env and acts without one
    from controllers.imitation import ILPolicy, il_model_seeds, shipped_il_models
    from controllers.rl import RLPolicy, model_seeds, models_dir, shipped_models

    loaded = 0
    for name in shipped_models():
        for seed in model_seeds(models_dir() / name) or [None]:
            policy = RLPolicy.load(name, seed=seed)
            env = policy.make_env()
            obs, _ = env.reset(seed=0)
            action, _ = policy.predict(obs, deterministic=True)
            assert env.action_space.contains(action.astype(env.action_space.dtype))
            loaded += 1
    for name in shipped_il_models():
        for seed in il_model_seeds(models_dir() / name):
            assert ILPolicy.load(name, seed=seed).plan_steps >= 2
            loaded += 1
    assert loaded >= len(shipped_models())
