"""Your own controller on the paper's suite.

Any object with stable-baselines3's ``predict`` runs beside the registered controllers. This one,
a feed-forward torque plus a PD yaw torque, is compared with the improved NMPC on two cases of the
paper's suite (a single start and the multi-IC study on the circle), episodes shortened to 200
samples; the tables and figures go to a temporary directory (or to the directory given).
"""

import sys
import tempfile
from pathlib import Path

import numpy as np

from corridor_env.report import tables_markdown, write_evaluation
from corridor_nmpc.experiments import evaluate


class PDController:
    """Feed-forward torque plus a PD yaw torque on the lateral and heading errors (global observation)."""

    def __init__(self, env):
        self.limit = env.unwrapped.params.torque_limit

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        omega, e_lat, e_psi = obs[2], obs[3], obs[5]        # layout: corridor_env.observation
        omega_ref, tau_ff = obs[6 + 4], obs[6 + 5:6 + 7]    # preview row 0
        turn = 200.0 * e_lat + 150.0 * e_psi + 50.0 * (omega - omega_ref)
        tau = tau_ff + turn * np.array([-1.0, 1.0])         # N·m, right wheel first
        return np.clip(tau / self.limit, -1, 1).astype(np.float32), state


def main(out: Path) -> None:
    result = evaluate({"pd": PDController, "improved": "nmpc_improved"}, ["recovery_line", "multi_ic_circle"],
                      n_samples=200, n_jobs=1, progress=False)
    print(tables_markdown(result))
    write_evaluation(result, out, figures=False)
    print("wrote", ", ".join(sorted(p.name for p in out.iterdir())))


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="own_controller_")))
