"""Evaluation is deterministic: the same seeded episode with plant mismatch gives bitwise the same
trajectory in a process of its own and in one beside CPU-bound load (no time budget decides
anything without a deployment deadline)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

EPISODE = textwrap.dedent("""
    import sys
    import gymnasium as gym
    import numpy as np
    import corridor_env  # noqa: F401
    from controllers import NMPCPolicy
    from corridor_env.runner import run_episode

    mismatch = {"payload_mass": (0.0, 100.0), "rolling_resistance": (0.0, 0.02),
                "viscous_friction": (0.0, 5.0), "actuator_lag": (0.0, 0.1),
                "torque_noise_std": (0.0, 1.0), "integrator": "rk4", "substeps": 4}
    env = gym.make("CorridorTracking-v0", scenario="recovery_circle", n_samples=240,
                   plant_effects=mismatch)
    res = run_episode(env, NMPCPolicy.from_env(env, variant="improved"), seed=0,
                      options={"initial_lateral_error": 0.12, "initial_heading_error": 0.3})
    log = res.log
    np.savez(sys.argv[1], e_lat=log.e_lat, e_lon=log.e_lon, e_psi=log.e_psi,
             action=log.action, torque=log.torque, state=log.state,
             status=np.array([i["detail"] for i in log.policy_info]),
             retries=np.array([i["fallback_source"] == "ipopt" for i in log.policy_info]))
""")


def _run(out: Path) -> dict[str, np.ndarray]:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "CORRIDOR_NMPC_COMPILE": "0"}
    subprocess.run([sys.executable, "-c", EPISODE, str(out)], check=True, env=env, cwd=ROOT,
                   timeout=900)
    with np.load(out) as data:
        return {k: data[k] for k in data.files}


def test_same_seed_same_trajectory_on_a_quiet_and_a_loaded_machine(tmp_path):
    quiet = _run(tmp_path / "quiet.npz")
    load = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(3)]
    try:
        loaded = _run(tmp_path / "loaded.npz")
    finally:
        for proc in load:
            proc.kill()
            proc.wait()
    assert quiet["e_lat"].size > 100
    assert quiet["retries"].sum() > 5  # the IPOPT retries (once skipped by a CPU-time budget) run
    for key, value in quiet.items():
        assert value.shape == loaded[key].shape, key
        if value.dtype.kind == "f":
            assert value.tobytes() == loaded[key].tobytes(), key  # bitwise
        else:
            assert np.array_equal(value, loaded[key]), key
