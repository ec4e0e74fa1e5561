"""The wheel: what it ships (packages, py.typed, LICENSE, the shipped models, no tests or scripts),
its metadata, and that an installed copy finds its models from any working directory."""

from __future__ import annotations

import email.parser
import json
import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

import corridor_nmpc

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("corridor_env", "controllers", "corridor_nmpc")
MODEL_FILES = ("model.zip", "algo.json", "env_kwargs.json", "vecnormalize.pkl")


def _setuptools_version() -> tuple[int, ...]:
    try:
        import setuptools
    except ImportError:
        return (0,)
    return tuple(int(p) for p in setuptools.__version__.split(".")[:2] if p.isdigit())


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Build the wheel from a clean copy of the checkout (no stale build/ directory can leak in).

    ``--no-build-isolation`` keeps the test offline and fast; it needs setuptools >= 77 here, as
    the build-system table asks."""
    if _setuptools_version() < (77,):
        pytest.skip("the build needs setuptools >= 77 in the test environment")
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "*.egg-info", "__pycache__", ".pytest_cache", ".ruff_cache",
        ".hypothesis", "results", "runs"))
    out = tmp / "dist"
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                           "--no-index", "-q", str(src), "-w", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "would be ignored" not in proc.stderr and "is absent from the `packages`" not in proc.stderr
    wheels = sorted(out.glob("corridor_nmpc-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0]


def _names(wheel: Path) -> set[str]:
    with zipfile.ZipFile(wheel) as z:
        return set(z.namelist())


def _metadata(wheel: Path) -> email.message.Message:
    with zipfile.ZipFile(wheel) as z:
        meta = next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))
        return email.parser.Parser().parsestr(z.read(meta).decode())


def test_wheel_ships_the_packages_with_py_typed_and_the_license(wheel):
    names = _names(wheel)
    for pkg in PACKAGES:
        assert f"{pkg}/__init__.py" in names
        assert f"{pkg}/py.typed" in names
    assert "corridor_env/env.py" in names and "controllers/nmpc.py" in names
    # the DAQP sources the generated solvers are compiled with, and their licence
    assert {"controllers/daqp/LICENSE", "controllers/daqp/README.md", "controllers/daqp/src/utils.c",
            "controllers/daqp/include/daqp/api.h"} <= names
    # the C templates the compiled paths and export-c render
    templates = {f"controllers/templates/{p.name}" for p in (ROOT / "controllers" / "templates").iterdir()}
    templates |= {f"corridor_nmpc/templates/export/{p.name}"
                  for p in (ROOT / "corridor_nmpc" / "templates" / "export").iterdir()}
    assert templates and templates <= names, sorted(templates - names)
    licence = [n for n in names if n.endswith(".dist-info/licenses/LICENSE")]
    assert len(licence) == 1
    with zipfile.ZipFile(wheel) as z:
        text = z.read(licence[0]).decode()
    assert text.startswith("MIT License") and "corridor-nmpc contributors" in text


def test_wheel_ships_the_models_and_nothing_of_the_checkout_besides(wheel):
    names = _names(wheel)
    models = sorted(f"{d.parent.name}/{d.name}" for d in (ROOT / "models").glob("*/seed_*")
                    if (d / "model.zip").is_file())
    assert models, "no shipped model in models/"
    for model in models:
        for f in MODEL_FILES:
            assert f"controllers/models/{model}/{f}" in names, (model, f)
    assert "controllers/models/hyperparams/ppo.yml" in names
    tops = {n.split("/")[0] for n in names}
    dist_info = {t for t in tops if t.endswith(".dist-info")}
    assert len(dist_info) == 1 and tops - dist_info == set(PACKAGES), tops  # no tests/, scripts/, docs/
    assert not any(n.startswith("controllers/models/comparison/") or n.startswith(
        "controllers/models/bench/") for n in names), "evaluation outputs are not package data"
    assert not any("__pycache__" in n or n.endswith(".pyc") for n in names)


def test_wheel_metadata(wheel):
    meta = _metadata(wheel)
    assert meta["Name"] == "corridor-nmpc"
    assert meta["Version"] == corridor_nmpc.__version__
    assert meta["License-Expression"] == "MIT"
    assert "Typing :: Typed" in meta.get_all("Classifier")
    requires = {r.split(";")[0].split("<")[0].split(">")[0].split("=")[0].strip(): r
                for r in meta.get_all("Requires-Dist")}
    for dep in ("gymnasium", "numpy", "stable-baselines3", "torch"):
        assert "<" in requires[dep], f"{dep} has no upper bound: {requires[dep]}"
    assert "==" in requires["casadi"], requires["casadi"]  # pinned: the generated-C patches
    assert "video" in meta.get_all("Provides-Extra")
    assert 'extra == "video"' in requires["moviepy"]


def test_wheel_declares_the_console_command(wheel):
    with zipfile.ZipFile(wheel) as z:
        name = next(n for n in z.namelist() if n.endswith(".dist-info/entry_points.txt"))
        text = z.read(name).decode()
    assert "[console_scripts]" in text and "corridor-nmpc = corridor_nmpc.cli:main" in text
    assert "corridor_nmpc/cli.py" in _names(wheel)


def test_versions_have_one_source():
    import controllers
    import corridor_env

    assert corridor_env.__version__ == controllers.__version__ == corridor_nmpc.__version__


def test_installed_wheel_finds_its_models_from_another_directory(wheel, tmp_path):
    """Unpacked wheel (what ``pip install`` puts in site-packages) first on the path, run from an
    unrelated directory: the packages and ``models_dir()`` resolve inside the install, the shipped
    model files are readable through ``importlib.resources``, and ``RLPolicy.load`` loads the
    shipped PPO model from there and acts on an env observation."""
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as z:
        z.extractall(site)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    script = textwrap.dedent("""
        import json, sys, zipfile
        from importlib import resources

        class NoZoo:
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] == "rl_zoo3":
                    raise ModuleNotFoundError("rl_zoo3 is not installed here")
        sys.meta_path.insert(0, NoZoo())
        import gymnasium as gym
        import numpy as np
        import corridor_nmpc, corridor_env, controllers
        from controllers.rl import RLPolicy, model_seeds, models_dir, shipped_models
        d = models_dir()
        ppo = resources.files("controllers.models") / "ppo" / "seed_0"
        with zipfile.ZipFile(ppo / "model.zip") as z:
            members = z.namelist()
        actions = {}
        for name in shipped_models():
            for seed in model_seeds(d / name):
                policy = RLPolicy.from_env(gym.make("CorridorTracking-v0"), name, seed=seed)
                obs, _ = gym.make("CorridorTracking-v0").reset(seed=0)
                actions[f"{name}/{seed}"] = np.asarray(policy.predict(obs)[0], dtype=float).tolist()
        print(json.dumps({
            "actions": actions,
            "files": [m.__file__ for m in (corridor_nmpc, corridor_env, controllers)],
            "models_dir": str(d),
            "algo": json.loads((ppo / "algo.json").read_text())["algo"],
            "env_kwargs": json.loads((ppo / "env_kwargs.json").read_text()),
            "zip": members,
            "zoo": "rl_zoo3" in sys.modules,
        }))
    """)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(site)
    env["OMP_NUM_THREADS"] = "1"
    proc = subprocess.run([sys.executable, "-c", script], cwd=elsewhere, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    for f in out["files"]:
        assert Path(f).is_relative_to(site), f
    assert Path(out["models_dir"]) == site / "controllers" / "models"
    assert out["algo"] == "ppo" and not out["zoo"]
    seed0 = ROOT / "models" / "ppo" / "seed_0"
    assert out["env_kwargs"] == json.loads((seed0 / "env_kwargs.json").read_text())
    assert "policy.pth" in out["zip"] and "data" in out["zip"]
    shipped = sorted(f"{d.parent.name}/{d.name.removeprefix('seed_')}"
                     for d in (ROOT / "models").glob("*/seed_*") if (d / "model.zip").is_file())
    assert sorted(out["actions"]) == shipped
    assert all(len(a) == 2 and all(-1.0 <= x <= 1.0 for x in a) for a in out["actions"].values())


def test_wheel_controllers_is_this_distributions(wheel):
    # the generic top-level name is kept for this release (README, CHANGELOG): the wheel's
    # controllers/ holds only the project's modules and carries the distribution marker
    names = _names(wheel)
    ours = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "controllers").glob("*.py"))
    shipped = sorted(n for n in names if n.startswith("controllers/") and n.endswith(".py")
                     and not n.startswith("controllers/models/"))  # the models' package data
    assert shipped == ours
    with zipfile.ZipFile(wheel) as z:
        top = next(n for n in z.namelist() if n.endswith(".dist-info/top_level.txt")) if any(
            n.endswith("top_level.txt") for n in z.namelist()) else None
        init = z.read("controllers/__init__.py").decode()
        if top is not None:
            assert set(z.read(top).decode().split()) == set(PACKAGES)
    assert 'DISTRIBUTION = "corridor-nmpc"' in init


def test_a_foreign_controllers_package_is_a_clear_error(tmp_path):
    foreign = tmp_path / "foreign" / "controllers"
    foreign.mkdir(parents=True)
    (foreign / "__init__.py").write_text("")  # what another distribution of that name installs
    env = {**os.environ, "PYTHONPATH": f"{foreign.parent}{os.pathsep}{ROOT}"}
    proc = subprocess.run([sys.executable, "-m", "corridor_nmpc.cli", "list"], capture_output=True, text=True,
                          env=env, cwd=tmp_path, timeout=120)
    assert proc.returncode == 1
    assert "is not corridor-nmpc's" in proc.stderr and str(foreign) in proc.stderr
    assert "Traceback" not in proc.stderr
