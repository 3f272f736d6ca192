"""Verification of a design over the whole plant box: the sampled certificate, a dense grid plus a
local search of the box (:mod:`.sampled`, :mod:`.boxsearch`), with the step envelopes of step specs
(:mod:`.timedomain`) and, for a sampled loop, the continuous loop's margins beside (:mod:`.sampledloop`); the
interval proof by branch and bound (:mod:`.rigorous`: scheduling and report; :mod:`.bnb`: the branch and bound;
:mod:`.enclosures`: what it bounds; :mod:`.forms`: mean-value and monotonicity; :mod:`.interval`, :mod:`.laurent`,
:mod:`.disc`, :mod:`.jet`: the arithmetic), and closed-loop stability of delay loops (:mod:`.delay`).
"""
