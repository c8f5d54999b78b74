"""The MuJoCo side: the closed-chain MJCF put in the analytic states (``assembly``), a planned
trajectory sampled once for its replays (``plan``) and replayed in it by inverse dynamics
(``inverse``) and by forward simulation (``dynamic``) under one set of settings (``settings``),
all of them at once (``replay``), the crank servos' poles, timestep check and start window
(``servo``) and MuJoCo's control callback per MjData, for controls set at every integrator stage
(``control``).

Imports the analytic core of :mod:`capaman_sim`, MuJoCo and numpy; nothing that records or renders.
"""
