"""argparse argument types shared by the command line and the benchmark scripts."""

from __future__ import annotations

import argparse


def integer(text: str) -> int:
    """An integer, or argparse's usage error."""
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None


def positive_int(text: str) -> int:
    """An integer >= 1, or argparse's usage error."""
    value = integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def non_negative_int(text: str) -> int:
    """An integer >= 0, or argparse's usage error."""
    value = integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {value}")
    return value


def worker_count(text: str) -> int:
    """A worker count: an integer >= 1, or -1 for all cores."""
    value = integer(text)
    if value == 0 or value < -1:
        raise argparse.ArgumentTypeError(f"must be a positive integer or -1 (all cores), got {value}")
    return value
