"""The MuJoCo side: the closed-chain MJCF put in the analytic states (``assembly``), a planned
trajectory replayed in it by inverse dynamics and by forward simulation (``replay``), the crank
servos' poles, timestep check and start window (``servo``) and MuJoCo's control callback per
MjData, for controls set at every integrator stage (``control``).

Imports the analytic core of :mod:`capaman_sim`, MuJoCo and numpy; nothing that records or renders.
"""
