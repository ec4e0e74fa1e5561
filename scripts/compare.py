#!/usr/bin/env python
"""Every controller on the same scenarios: ``corridor-nmpc compare`` (see ``--help``)."""

import sys

from corridor_nmpc.cli import main

if __name__ == "__main__":
    sys.exit(main(["compare", *sys.argv[1:]]))
