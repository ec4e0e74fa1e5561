"""PPO training throughput against Pendulum-v1: ``corridor-nmpc bench rl`` (see ``--help``)."""

import sys

from corridor_nmpc.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "rl", *sys.argv[1:]]))
