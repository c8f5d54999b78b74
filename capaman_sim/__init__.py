"""capaman-sim: CaPaMan kinematics, dynamics, trajectories and their MuJoCo cross-validation.

Offscreen rendering runs headless on the CPU through EGL unless ``MUJOCO_GL`` says otherwise;
MuJoCo reads the variable when it is first imported, hence here, before any submodule imports it.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
