"""Flags that several commands share: the proof's budget, and the exit code of a status."""

from __future__ import annotations

import argparse
import math

from ..errors import ProblemError
from ..verify.verdict import PROVE_TIME

EXIT = {"proved": 0, "verified": 4, "violated": 1, "not converged": 1}  # qftopt's exit code of each status


def add_prove_flags(p: argparse.ArgumentParser, what: str) -> None:
    """--prove-time S and --no-prove (and the old --rigorous / --time-limit, accepted as aliases)."""
    p.add_argument("--prove-time", type=float, default=None, metavar="S",
                   help=f"seconds for the interval proof of {what} (default {PROVE_TIME:g})")
    p.add_argument("--no-prove", action="store_true",
                   help="skip the interval proof: the sampled check only (dense grid and box search), at best verified")
    p.add_argument("--rigorous", action="store_true", help=argparse.SUPPRESS)  # proving is the default now
    p.add_argument("--time-limit", type=float, default=None, help=argparse.SUPPRESS)  # the old --prove-time


def prove_time(args) -> float | None:
    """The proof's budget in seconds from the flags; None with --no-prove. ProblemError names a bad flag."""
    given = [(f, v) for f, v in (("--prove-time", args.prove_time), ("--time-limit", args.time_limit)) if v is not None]
    if len(given) > 1:
        raise ProblemError("--time-limit", "is the old name of --prove-time; give one of them")
    if args.no_prove:
        if given or args.rigorous:
            raise ProblemError(given[0][0] if given else "--rigorous", "not with --no-prove")
        return None
    if not given:
        return PROVE_TIME
    flag, value = given[0]
    if not (math.isfinite(value) and value > 0):
        raise ProblemError(flag, f"must be a positive number of seconds, got {value:g} (--no-prove skips the proof)")
    return value
