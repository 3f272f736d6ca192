"""One module per subcommand: ``add_parser(subparsers) -> parser`` and ``run(args) -> exit code``.

The CLI imports every command module to build its parser, so a command module imports at its top only
the standard library, NumPy and the core modules (problem, design, family, specs, metrics, report, qft).
The certifier (scipy.optimize), the synthesis (CasADi, cvxpy), the figures (matplotlib, python-control)
and the simulator (scipy) are imported inside the functions that use them: ``qftopt --help`` and
``qftopt check`` load only what they use (``tests/test_cli_imports.py``).
"""
