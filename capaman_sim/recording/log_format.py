"""What a capaman MCAP log holds: its topics, JSON schemas, attachments and metadata records.

The writer (:mod:`.logs`) and the reader (:mod:`.log_reader`) share these names.

Topics:

* ``/scene`` -- ``foxglove.SceneUpdate``: every geom of the model as primitives locked to its
  body's frame, kept until replaced; the whole scene at the first log time and again at every
  /tf time, so that a viewer that clears its scene (Foxglove Studio 1.48's 3D panel does, on the
  first playback tick after a layout change) has it back within one /tf period, and Foxglove's
  seek backfill finds it as the last message before any seek point;
* ``/tf`` -- ``foxglove.FrameTransforms`` at :data:`~capaman_sim.recording.scene.TF_RATE` (every
  4th step at 0.5 ms, and the last step): each body's pose in its MuJoCo parent body's frame;
* ``/capaman/joints`` -- JSON (schema ``capaman.Joints``), every step: ``t`` (s), ``alpha_plan``,
  ``alpha_dot_plan``, ``alpha_ddot_plan``, ``alpha_sim``, ``alpha_dot_sim`` (rad, rad/s, rad/s^2),
  ``tau_analytic``, ``tau_inverse``, ``tau_sim`` (N m), each a list of three, and
  ``loop_violation_nm`` (nm: its values, 1e-9 to 1e-7 m, read on a viewer's three-decimal axis);
* ``/capaman/energy`` -- JSON (``capaman.Energy``), every step: ``t`` (s), ``mechanical_plan``,
  ``mechanical_sim`` (J, MuJoCo's kinetic + potential energy of the planned and of the simulated
  state), ``power_analytic``, ``power_sim`` (W, sum tau alpha_dot), ``work_analytic``,
  ``work_sim`` (J, running integrals of those powers);
* ``/capaman/state`` -- JSON (``capaman.State``), every step: ``t`` (s), full ``qpos`` and
  ``qvel``, the source that ``capaman play`` renders and re-simulates from.

Attachments: ``capaman.xml`` (the model used, self-contained: fully resolved, full precision),
``assets/<name>`` (each mesh or texture it names, if any) and ``trajectory.json`` (control points,
T, case). Metadata record ``capaman``: versions, case, method, timestep, integrator, loop
constraint settings, servo gains, the log's start time and /tf rate, and the model's calibration
(``calibration``, ``calibration_gravity`` in m/s^2, ``calibration_unit_factor``; the attached
model is the calibrated one, so the record only says which it is); the last record,
``capaman_status``: ``complete``, ``stopped_by``, ``steps``.
"""

from __future__ import annotations

MODEL_ATTACHMENT = "capaman.xml"
TRAJECTORY_ATTACHMENT = "trajectory.json"
METADATA_NAME = "capaman"
STATUS_NAME = "capaman_status"  # the last metadata record: complete, stopped_by, steps
JOINT_FIELDS = (
    "alpha_plan",
    "alpha_dot_plan",
    "alpha_ddot_plan",
    "alpha_sim",
    "alpha_dot_sim",
    "tau_analytic",
    "tau_inverse",
    "tau_sim",
)
ENERGY_FIELDS = ("mechanical_plan", "mechanical_sim", "power_analytic", "power_sim", "work_analytic", "work_sim")
TOPICS = ("/tf", "/scene", "/capaman/joints", "/capaman/energy", "/capaman/state")
STEP_TOPICS = ("/capaman/joints", "/capaman/energy", "/capaman/state")  # one message per recorded step
LOOP_FIELD = "loop_violation_nm"  # /capaman/joints: the largest loop-constraint error, in nm
NM_PER_M = 1e9


def _vector_schema(description: str) -> dict:
    return {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3, "description": description}


_TIME = {"type": "number", "description": "simulation time from the start of the motion (s)"}
SCHEMAS = {
    "capaman.Joints": {
        "title": "capaman.Joints",
        "type": "object",
        "properties": {
            "t": _TIME,
            "alpha_plan": _vector_schema("planned crank angles (rad)"),
            "alpha_dot_plan": _vector_schema("planned crank rates (rad/s)"),
            "alpha_ddot_plan": _vector_schema("planned crank accelerations (rad/s^2)"),
            "alpha_sim": _vector_schema("simulated crank angles (rad)"),
            "alpha_dot_sim": _vector_schema("simulated crank rates (rad/s)"),
            "tau_analytic": _vector_schema("Newton-Euler crank torques of the plan (N m)"),
            "tau_inverse": _vector_schema("crank torques from MuJoCo's inverse dynamics of the plan (N m)"),
            "tau_sim": _vector_schema("crank torques the simulated servo applied (N m)"),
            LOOP_FIELD: {"type": "number", "description": "largest loop-constraint error (nm)"},
        },
    },
    "capaman.Energy": {
        "title": "capaman.Energy",
        "type": "object",
        "properties": {
            name: {"type": "number", "description": text}
            for name, text in (
                ("t", _TIME["description"]),
                ("mechanical_plan", "kinetic + potential energy of the planned state, MuJoCo (J)"),
                ("mechanical_sim", "kinetic + potential energy of the simulated state, MuJoCo (J)"),
                ("power_analytic", "sum of tau_analytic alpha_dot_plan (W)"),
                ("power_sim", "sum of tau_sim alpha_dot_sim (W)"),
                ("work_analytic", "running integral of power_analytic (J)"),
                ("work_sim", "running integral of power_sim (J)"),
            )
        },
    },
    "capaman.State": {
        "title": "capaman.State",
        "type": "object",
        "properties": {
            "t": _TIME,
            "qpos": {"type": "array", "items": {"type": "number"}, "description": "MuJoCo qpos"},
            "qvel": {"type": "array", "items": {"type": "number"}, "description": "MuJoCo qvel"},
        },
    },
}
