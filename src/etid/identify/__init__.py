"""Identifiability of a fit: profile likelihoods, confidence intervals, verdicts and trade-offs.

- :mod:`~etid.identify.noise`: the noise model and the correction for residuals correlated
  in time (effective sample size), the χ² thresholds.
- :mod:`~etid.identify.likelihood`: the exact simulator's χ² of a fit problem and its
  conditional minimiser.
- :mod:`~etid.identify.profile`: profile likelihoods, intervals, jaggedness, verdicts.
- :mod:`~etid.identify.local`: Fisher information, standard errors, correlations, sloppy and
  stiff directions.
- :mod:`~etid.identify.result`: the saved identification (``fits/<trial>.identify.json``).
- :mod:`~etid.identify.run`: from a saved fit to its identification, in parallel, resumable.
- :mod:`~etid.identify.across`: across trials: verdicts, intervals and agreement of repeats.
- :mod:`~etid.identify.sensitivity`: global sensitivity (SALib) of the behaviours the seed
  names and of each signal's fit error.
- :mod:`~etid.identify.cli`: ``etid identify``.
"""
