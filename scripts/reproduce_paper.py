#!/usr/bin/env python
"""The paper's simulation study: ``corridor-nmpc reproduce`` (see ``corridor-nmpc reproduce --help``)."""

import sys

from corridor_nmpc.cli import main

if __name__ == "__main__":
    sys.exit(main(["reproduce", *sys.argv[1:]]))
