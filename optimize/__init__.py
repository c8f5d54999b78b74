"""Trajectory optimisation (paper eq. 13). Depends on capaman_sim's analytic core only; capaman_sim
never imports it, and it never imports validate or the command."""

METHODS = ("timescale", "ga", "slsqp", "cmaes")  # what ``capaman optimize --method`` accepts, besides "all"
SEEDED_METHODS = ("ga", "cmaes")  # the methods a seed changes; timescale and slsqp are deterministic
