"""The public Python API, re-exported by ``import qftopt``: the same functions the CLI runs.

Example
-------
>>> import qftopt
>>> problem = qftopt.load_problem("problems/qft_toolbox_ex2.toml")
>>> tighter = problem.replace("specs[1].bound", 1.8)          # validated like the file
>>> design = qftopt.load_design("docs/designs/qft_toolbox_ex2.json")
>>> report = qftopt.certify(problem, design, prove_time=60)   # sampled check, then the interval proof
>>> report.status                                             # "proved", "verified" or "violated"
>>> G, F = design.to_control()                                # python-control TransferFunctions
>>> sampled = design.to_discrete(0.001, prewarp=100.0)        # Tustin coefficients
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from .lti import design as dz
from .lti.design import Design
from .problem import loader as pb
from .problem.model import Problem
from .verify.verdict import BOUND_TIME, POLISH_TIME, PROVE_TIME

if TYPE_CHECKING:
    from .synth import Solution
    from .verify.sampled import Report

__all__ = ["Design", "Problem", "certify", "compare", "load_design", "load_problem", "reference_design", "save_design",
           "solve"]


def load_problem(path: str | Path) -> Problem:
    """Read and validate a problem file (TOML).

    Parameters
    ----------
    path : the problem file.

    Returns
    -------
    Problem
        Frozen; derive variants with :meth:`Problem.replace`. Bad input raises ``ProblemError`` naming the field.
    """
    return pb.load(path)


def load_design(path: str | Path) -> Design:
    """Read a DESIGN.json written by ``qftopt solve`` (or any ``{"controller": {"num", "den"}, ...}``)."""
    return dz.load(path)


def save_design(what: Solution | Design, path: str | Path, problem: Problem | None = None) -> Path:
    """Write DESIGN.json, as ``qftopt solve -o`` does, for a :class:`Solution` (with its ``problem``: the
    certificate, the metrics and the solver's account) or for a :class:`Design` (with ``problem``, its metrics).

    Returns
    -------
    Path
        The file written; :func:`load_design` reads it back.
    """
    from .studies.designfile import save

    return save(what, path, problem)


def reference_design(problem: Problem) -> Design:
    """The problem's ``[reference]`` controller and prefilter as a :class:`Design`."""
    return dz.reference(problem)


def _design(problem: Problem, design: Design | str | Path) -> Design:
    return design if isinstance(design, Design) else dz.resolve(problem, str(design))


def solve(problem: Problem, starts: int = 4, seed: int = 0, jobs: int = 2, initial: Design | None = None,
          progress=None, prove_time: float | None = PROVE_TIME, bound_time: float | None = BOUND_TIME,
          reduced: bool = True, polish_time: float | None = POLISH_TIME) -> Solution:
    """Synthesise, verify and prove a controller and prefilter (``qftopt solve``).

    Parameters
    ----------
    problem : the problem.
    starts : NLP starts: ``initial`` and the ``[reference]`` (when their structure matches), then the
        global stage's best.
    seed : seed of the global stage; the result is deterministic for a given seed.
    jobs : worker processes for the starts.
    initial : a design to start from (e.g. a neighbouring point's), used when its structure matches.
    progress : ``callable(str)`` for progress lines, or None.
    prove_time : seconds for the interval proof of the design (shared by every proof of the solve; a violation
        it finds joins the exchange loop); None or 0: no proof.
    bound_time : seconds for the lower bound on the objective (``hf_gain``: k_hf; ``gain_at``: |G(jw)|) over
        every certified design of the returned design's structure, and so the gap; an unfinished bound is the
        best node bound. None or 0: no bound.
    reduced : without ``initial``, first solve the structures with one real zero and one real pole fewer on
        the controller or the prefilter (no proof, no bound) and start from their best design too, so that a
        richer structure never ends worse than those (:mod:`qftopt.synth.reduced`); False skips them.
    polish_time : seconds for the feasible polish of each design that passes the sampled check
        (:mod:`qftopt.synth.polish`: trust-region steps from it, each accepted only if the dense screen passes);
        None or 0: no polish.

    Returns
    -------
    Solution
        ``status`` ("proved", "verified" or "not converged"; :meth:`Solution.describe` adds the reason, e.g.
        "locally infeasible from 4 starts"), ``design`` (None unless proved or verified), ``report`` (its
        certificate and proof), ``binding`` (the specs that bind a failure), ``timings``, ``lower_bound``
        (:class:`qftopt.synth.lowerbound.LowerBound`, or None) and :meth:`Solution.gap_line`.
    """
    from .errors import ProblemError
    from .synth import solve as _solve

    if int(starts) < 1:
        raise ProblemError("starts", "must be at least 1")
    if int(jobs) < 1:
        raise ProblemError("jobs", "must be at least 1")
    if prove_time is not None and not prove_time >= 0:
        raise ProblemError("prove_time", "must be a non-negative number of seconds")
    if bound_time is not None and not bound_time >= 0:
        raise ProblemError("bound_time", "must be a non-negative number of seconds")
    if polish_time is not None and not polish_time >= 0:
        raise ProblemError("polish_time", "must be a non-negative number of seconds")
    return _solve(problem, starts=int(starts), seed=int(seed), jobs=int(jobs), progress=progress, initial=initial,
                  prove_time=prove_time, bound_time=bound_time, reduced=bool(reduced), polish_time=polish_time)


def certify(problem: Problem, design: Design | str | Path = "reference", prove_time: float | None = None,
            progress=None, jobs: int = 2) -> Report:
    """The independent check (``qftopt check``): the sampled certificate, then the interval proof if asked for.

    Parameters
    ----------
    design : a :class:`Design`, ``"reference"`` or a DESIGN.json path.
    prove_time : seconds for the interval proof (:mod:`qftopt.verify.rigorous`) when the sampled check passes
        (``qftopt check`` gives ``qftopt.verify.verdict.PROVE_TIME``); None or 0: the sampled check only, which
        takes seconds where the proof can take minutes; the status is then at best "verified".
    progress : ``callable(str)`` for progress lines (the proof also shows its own on stderr), or None.
    jobs : worker processes of the proof (its specs and models share them).

    Returns
    -------
    Report
        ``status`` ("proved", "verified" or "violated"), ``ok`` (nothing violated), ``stable``, and per spec
        (``specs``) the worst value, bound, margin in dB, where, and the proof's outcome and unresolved fraction
        (``proof``, ``left``); ``proof`` holds the whole proof. For a tracking spec in spread mode, a note with
        the controller's dense spread.
    """
    from .errors import ProblemError
    from .verify import verdict
    from .verify.sampled import certify as _certify

    if int(jobs) < 1:
        raise ProblemError("jobs", "must be at least 1")
    design = _design(problem, design)
    report = _certify(problem, design)
    if any(s.mode == "spread" for s in problem.specs):
        from .qft.dense import Responses
        from .qft.family import build
        from .synth.solve import spread_note

        family = build(problem, problem.grid.check_parameter_points)
        spread_note(problem, design, Responses.of(family, problem.grid.check), report)
    if report.ok and prove_time:
        if progress:
            progress(f"the sampled check passed; proving over the whole box and band (budget {prove_time:g} s)")
        from .parallel import pmap

        verdict.prove(problem, design, report, prove_time, progress=progress is not None, jobs=jobs, pmap=pmap)
    return report


def compare(problem: Problem, design: Design | str | Path, against: Design | str | Path = "reference") -> dict:
    """Side by side on the same check family (``qftopt compare``): certificate and metrics of both designs.

    Returns
    -------
    dict
        ``{"problem", "designs": [a, b]}``; each design has ``status`` (the sampled check's: "verified" or "violated"), ``specs`` (worst, bound, margin_db),
        ``k_hf_db``, ``relative_degree``, ``gain_db`` (|G(jw)| at four frequencies), ``crossover_range``,
        ``noise_peak_db`` and, when every plant model has a disturbance path, ``disturbance_below_crossover``
        (the worst |P_d/(1+L)| up to the lower of the two lowest crossovers, and where). :func:`qftopt.studies.compare.format_comparison` prints it as the CLI does.
    """
    from .studies.compare import compare as _compare

    return _compare(problem, [_design(problem, design), _design(problem, against)])
