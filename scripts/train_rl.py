#!/usr/bin/env python
"""Train an RL baseline through rl-zoo3 (a thin wrapper over :func:`corridor_nmpc.training.main`).

    python scripts/train_rl.py --algo ppo --env CorridorTrackingRandom-v0 --seed 0 --eval-freq -1 \\
        --num-threads 1 --device cpu -f logs

takes exactly the arguments of ``python -m rl_zoo3.train`` (see ``--help``), with ``ppo_lagrangian``
added to ``--algo``, ``--gym-packages corridor_env`` implied and ``--conf-file`` defaulting to the
shipped ``models/hyperparams/ALGO.yml``. ``python scripts/train_rl.py plot RUN_DIR`` redraws a run's
curve figure.
"""

from __future__ import annotations

import logging

from corridor_nmpc.training import main

if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO)
    raise SystemExit(main())
