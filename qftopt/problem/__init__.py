"""The problem layer: TOML problem files parsed and validated once into frozen dataclasses.

:mod:`.fields` is the one table of the file's fields (key, type, default, unit, constraint) that :mod:`.loader`
validates through (with :mod:`.tables` and, for ``[[specs]]``, :mod:`.specparse`; step numbers become T_U and
T_L in :mod:`.stepmodels`) and that renders the problem-file reference. Every error is a ``ProblemError``
naming the field. :mod:`.model` holds the dataclasses, :mod:`.paths` addresses fields for ``Problem.replace``.
Plant formulas become expression trees (:mod:`.expr`, parsed, never ``eval``'d) with one set of operators per
backend: NumPy complex arrays, :mod:`.cplx` pairs of CasADi symbols, :mod:`.poly` rational functions.
"""
