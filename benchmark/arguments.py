"""Argument types of the command line that refuse, before any work, numbers no command can use."""

from __future__ import annotations

import argparse
import math

SEED_MAX = 2**32 - 1  # what numpy's and torch's generators both take


def finite_float(text: str) -> float:
    """A float option: NaN and infinities are refused (argparse prints the one-line error)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number: give a finite one")
    return value


def seed_int(text: str) -> int:
    """A seed option: a whole number from 0 to 2**32 - 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not 0 <= value <= SEED_MAX:
        raise argparse.ArgumentTypeError(f"{text} is out of range: give a seed from 0 to {SEED_MAX}")
    return value
