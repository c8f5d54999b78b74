"""Validation scripts: analytic torques against the MuJoCo simulation. May use capaman_sim and optimize."""
