"""Trajectory optimisation (paper eq. 13). Depends on capaman_sim; capaman_sim never imports it."""
