#!/usr/bin/env python
"""env.step against Pendulum-v1: ``corridor-nmpc bench env`` (see ``--help``)."""

import sys

from corridor_nmpc.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "env", *sys.argv[1:]]))
