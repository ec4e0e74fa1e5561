"""NMPC variants as records: the names agree with the env layer's list, no code compares variant
names, and a variant defined here (not in VARIANTS) builds and runs like any other."""

from __future__ import annotations

import ast
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import corridor_env  # noqa: F401
from controllers import NMPCPolicy, settings_from_env
from controllers.nlp import NLPProblem
from controllers.variants import (
    EXTRA_VARIANTS,
    PAPER_VARIANTS,
    SOFT_VARIANTS,
    VARIANTS,
    BodyRows,
    CentreRows,
    Fallback,
    Variant,
    get_variant,
)
from corridor_env import costs
from corridor_env.runner import run_episode

ROOT = Path(__file__).resolve().parents[1]
#: The files that read the records instead of comparing names.
READERS = ("controllers/nlp.py", "controllers/nmpc.py", "controllers/nmpc_settings.py",
           "corridor_env/costs.py")

#: A variant that exists only in this file: the soft centre corridor with a linear + quadratic
#: penalty of its own constants.
TOY = Variant("toy_linear", CentreRows.SOFT, penalty=costs.SlackPenalty(rho_base=1e4, lambda_lin=1e3),
              doc="test only")


def test_names_agree_with_the_env_layer_list():
    assert tuple(VARIANTS) == costs.VARIANT_NAMES
    assert PAPER_VARIANTS == costs.PAPER_VARIANTS
    assert EXTRA_VARIANTS == costs.EXTRA_VARIANTS
    assert SOFT_VARIANTS == costs.SOFT_VARIANTS
    assert all(VARIANTS[n].paper for n in PAPER_VARIANTS)
    assert not any(VARIANTS[n].paper for n in EXTRA_VARIANTS)
    assert "toy_linear" not in VARIANTS


def _compared_names(path: Path) -> list[str]:
    """Variant names that appear as an operand of a comparison (==, !=, in, not in)."""
    names = set(VARIANTS) | set(costs.PARAMETER_SETS["simulation"].penalties)
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.Compare):
            continue
        for operand in [node.left, *node.comparators]:
            items = operand.elts if isinstance(operand, (ast.Tuple, ast.List, ast.Set)) else [operand]
            found += [i.value for i in items if isinstance(i, ast.Constant) and i.value in names]
    return found


@pytest.mark.parametrize("path", READERS)
def test_no_variant_name_comparisons(path):
    assert _compared_names(ROOT / path) == []


def test_the_scan_finds_a_name_comparison(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("def f(s):\n    return s.variant == 'hard' or s in ('footprint', 'x')\n")
    assert _compared_names(bad) == ["hard", "footprint"]


def test_bad_records_are_rejected_with_the_parameter_named():
    with pytest.raises(ValueError, match="penalty"):
        Variant("x", CentreRows.SOFT)  # slacks without a penalty
    with pytest.raises(ValueError, match="penalty"):
        Variant("x", CentreRows.HARD, penalty="improved")  # a penalty without slacks
    with pytest.raises(ValueError, match="body"):
        Variant("x", CentreRows.HARD, body=BodyRows())
    with pytest.raises(ValueError, match="fallback_variant"):
        Variant("x", CentreRows.NONE, fallbacks=(Fallback.FALLBACK_VARIANT,))
    with pytest.raises(ValueError, match="lambda_lin"):
        BodyRows(own_slack=True)
    with pytest.raises(ValueError, match="shooting"):
        Variant("x", CentreRows.NONE, shooting="direct")
    with pytest.raises(ValueError, match="variant"):
        get_variant("fancy")
    assert get_variant("hard") is VARIANTS["hard"]
    assert get_variant(TOY) is TOY


def test_records_drive_the_nlp_layout():
    env = gym.make("CorridorTracking-v0", scenario="recovery_line")
    N = env.unwrapped.horizon
    sizes = {name: NLPProblem(settings_from_env(env, name, compiled=False)) for name in VARIANTS}
    assert sizes["standard"].n_g == 0 and sizes["standard"].n_w == 2 * N
    assert sizes["hard"].n_g == N - 2 and sizes["hard"].n_w == 2 * N
    for name in ("soft_fixed", "soft_no_adaptive", "improved"):
        assert (sizes[name].n_w, sizes[name].n_g) == (3 * N, 2 * N), name
    # the body-row variants default to multiple shooting: 5 N states and 5 N model rows more
    assert VARIANTS["footprint"].shooting == VARIANTS["improved_footprint"].shooting == "multiple"
    assert (sizes["footprint"].n_w, sizes["footprint"].n_g) == (3 * N + 5 * N, 2 * N + 5 * N)
    assert (sizes["improved_footprint"].n_w, sizes["improved_footprint"].n_g) == (9 * N, 9 * N)
    single = NLPProblem(settings_from_env(env, "improved_footprint", compiled=False, shooting="single"))
    assert (single.n_w, single.n_g) == (4 * N, 4 * N)
    assert all(VARIANTS[name].shooting == "single" for name in PAPER_VARIANTS)


def test_a_variant_defined_in_a_test_builds_and_runs_uncompiled():
    env = gym.make("CorridorTracking-v0", scenario="recovery_line", n_samples=40)
    pol = NMPCPolicy.from_env(env, variant=TOY, compiled=False)
    assert pol.variant == "toy_linear" and pol.settings.penalty == TOY.penalty
    assert not pol.problem.compiled
    # its objective differs from soft_fixed's by exactly the difference of the two penalties
    ref = NLPProblem(settings_from_env(env, "soft_fixed", compiled=False))
    prob = pol.problem
    assert (prob.n_w, prob.n_g) == (ref.n_w, ref.n_g)
    N = prob.N
    rng = np.random.default_rng(1)
    P = rng.normal(size=prob.n_p) * 0.1
    w = rng.normal(size=prob.n_w)
    S = w[2 * N:3 * N] = np.abs(w[2 * N:3 * N]) * 0.05
    dJ = float(prob.cost(w, P) - ref.cost(w, P))
    expected = float(np.sum(TOY.penalty(S)) - np.sum(ref.settings.penalty(S)))
    assert dJ == pytest.approx(expected, rel=1e-9, abs=1e-6)
    res = run_episode(env, pol, seed=0)
    infos = res.log.policy_info
    assert len(infos) > 10 and all(i["success"] for i in infos)
    assert np.max(np.abs(res.log.e_lat[len(infos) // 2:])) < 0.05  # it tracks the line
