"""The ``qftopt`` command line: parse the arguments, call the library, print. One module per subcommand.

Each subcommand module has ``add_parser(subparsers) -> parser`` and ``run(args) -> exit code``. Bad input
(a :class:`ProblemError`, a bad flag) prints one line and exits 2.

The CLI imports every command module to build its parser, so a command module imports at its top only
the standard library, NumPy and the core modules (problem, design, family, specs, metrics, report, qft).
The certifier (scipy.optimize), the synthesis (CasADi, cvxpy), the figures (matplotlib, python-control)
and the simulator (scipy) are imported inside the functions that use them: ``qftopt --help`` and
``qftopt check`` load only what they use (``tests/test_cli_imports.py``).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from ..errors import ProblemError

COMMANDS = ("check", "solve", "compare", "plot", "simulate", "export", "sweep", "pareto", "examples")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, no usage dump
        print(f"qftopt: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="qftopt", description="Robust QFT controller design as a proved nonlinear program.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMANDS:
        try:
            module = importlib.import_module(f".{name}", __name__)
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":
                raise
            continue  # a subcommand not shipped in this build
        p = module.add_parser(sub)
        p.set_defaults(run=module.run, flags={a.dest: a.option_strings[-1] for a in p._actions if a.option_strings})
    return parser


M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters
MMAP_THRESHOLD = 64 << 20  # blocks of plant responses (8 MB each) come from the heap, not from fresh mmaps
TRIM_THRESHOLD = 256 << 20  # and the heap keeps up to this much free memory instead of returning it


def tune_allocator() -> bool:
    """Let glibc reuse the memory of large temporaries (numpy frees and allocates a block of responses per
    chunk of plants): each fresh mmap costs a page fault per 4 kB, and on this project's 2-core VM the
    pump solve spent 2.0 s of system time in them (1.0 s after this; the check 0.3 s -> 0.08 s). The CLI
    only: a library import changes no process-wide setting. False where it does not apply (not glibc)."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        return bool(libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD) and libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    except (OSError, AttributeError):
        return False


def _flagged(exc: ProblemError, flags: dict[str, str]) -> str:
    """The error with a library argument's name (``starts``, ``vary specs[1].bound``) shown as the command's flag."""
    head, sep, rest = exc.field.partition(" ")
    if head in flags:
        return f"{flags[head]}{sep}{rest}: {str(exc)[len(exc.field) + 2:]}"
    return str(exc)


def main(argv: list[str] | None = None) -> int:
    tune_allocator()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except ProblemError as exc:
        print(f"qftopt: error: {_flagged(exc, args.flags)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("qftopt: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # an internal bug: one line unless QFTOPT_DEBUG asks for the traceback
        if os.environ.get("QFTOPT_DEBUG"):
            raise
        print(f"qftopt: internal error: {type(exc).__name__}: {exc} (set QFTOPT_DEBUG=1 for a traceback)",
              file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
