#!/usr/bin/env python
"""Robustness sweep: ``corridor-nmpc robustness`` (see ``--help``)."""

import sys

from corridor_nmpc.cli import main

if __name__ == "__main__":
    sys.exit(main(["robustness", *sys.argv[1:]]))
