"""QFT on a plant family: the family as arrays (:mod:`.family`), each spec kind as a closed-loop function
(:mod:`.specs`), the one dense evaluator (:mod:`.dense`), templates and QFT bounds (:mod:`.bounds`,
:mod:`.spread`), linear step envelopes (:mod:`.envelopes`), and the sampled-data loop (:mod:`.sampling`: the
controller as it runs, and the discrete closed loop's poles and steps).
"""
