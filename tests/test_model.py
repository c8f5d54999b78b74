"""The MJCF model: compiles, has 3 DOF, closes its loops at home, and is read correctly."""

import mujoco
import numpy as np
import pytest

from capaman_sim.simulation.assembly import close_loops, home_qpos, loop_constraints, loop_violation
from capaman_sim.errors import ModelError
from capaman_sim.model import DEFAULT_MODEL_PATH, RobotParameters, load_model


def _constraint_rank(model, qpos):
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    _, jac = loop_constraints(model, data)
    return np.linalg.matrix_rank(jac, tol=1e-9)


def test_mechanism_has_three_degrees_of_freedom(model, params):
    # 18 tree DOF, 6 connects of 3 rows each: 3 parallelogram rows are redundant, so rank 15
    assert model.nv == 18 and model.neq == 6
    assert model.nv - _constraint_rank(model, home_qpos(model)) == 3
    away = close_loops(model, params, np.radians([60.0, 100.0, 120.0]))
    assert model.nv - _constraint_rank(model, away) == 3


def test_home_keyframe_closes_every_loop(model):
    assert loop_violation(model, home_qpos(model)) < 1e-9
    assert loop_violation(model, model.qpos0) < 1e-9


def test_crank_joint_value_is_alpha_in_radians(model):
    # <compiler angle="radian"/>: the refs are radians, so qpos0 of each crank is pi/2
    for k in (1, 2, 3):
        joint = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"crank_{k}")
        assert model.qpos0[model.jnt_qposadr[joint]] == pytest.approx(np.pi / 2, abs=1e-15)


def test_parameters_are_the_ones_the_model_file_states(params):
    # the nominal dimensions (docs/mujoco-model.md), as written in models/capaman.xml
    np.testing.assert_allclose(params.base_length, 0.2, atol=1e-12)
    np.testing.assert_allclose(params.crank_length, 0.08, atol=1e-12)
    np.testing.assert_allclose(params.bar_height, 0.05, atol=1e-12)
    np.testing.assert_allclose(params.fixed_radius, 0.1, atol=1e-12)
    assert params.platform_radius == pytest.approx(0.1, abs=1e-12)
    np.testing.assert_allclose(np.degrees(params.leg_angle), [0, 120, 240])
    np.testing.assert_allclose(params.gravity, [0, 0, -9.81])


def test_inertias_match_shapes_and_densities(model, params):
    # platform: aluminium disc r = 0.12 m, 10 mm thick; slider: steel block 40 x 30 x 20 mm
    disc = 2700 * np.pi * 0.12**2 * 0.01
    assert params.platform_mass == pytest.approx(disc, rel=1e-9)
    assert params.platform_inertia[2, 2] == pytest.approx(disc * 0.12**2 / 2, rel=1e-9)
    np.testing.assert_allclose(params.slider_mass, 7850 * 0.04 * 0.03 * 0.02, rtol=1e-9)
    np.testing.assert_allclose(params.platform_com, 0, atol=1e-15)
    moving = model.body_mass.sum()
    assert moving == pytest.approx(params.platform_mass + params.translating_mass.sum()
                                   + 2 * sum(model.body_mass[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"crank_{k}")]
                                             for k in (1, 2, 3)), rel=1e-12)


def test_missing_model_file_is_refused():
    with pytest.raises(ModelError, match="model file not found"):
        load_model("/nonexistent/capaman.xml")


def test_broken_model_file_gives_mujocos_message_on_one_line(tmp_path):
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody><body name='a'><geom type='sphere'/></worldbody></mujoco>")
    with pytest.raises(ModelError) as info:
        load_model(broken)
    assert "does not compile" in str(info.value) and "\n" not in str(info.value)


def _edited_model(tmp_path, old, new):
    text = DEFAULT_MODEL_PATH.read_text()
    assert old in text
    path = tmp_path / "edited.xml"
    path.write_text(text.replace(old, new, 1))
    return load_model(path)


def test_a_model_that_is_not_a_parallelogram_is_refused(tmp_path):
    model = _edited_model(tmp_path, '<site name="follower_C_1" pos="0 0 0.08"/>',
                          '<site name="follower_C_1" pos="0 0 0.09"/>')
    with pytest.raises(ModelError, match="parallelogram"):
        RobotParameters.from_model(model)


def test_a_crank_ref_that_is_not_alpha_is_refused(tmp_path):
    model = _edited_model(tmp_path, '<joint name="crank_2" class="crank" ref="1.5707963267948966"/>',
                          '<joint name="crank_2" class="crank" ref="0"/>')
    with pytest.raises(ModelError, match="crank_2's ref"):
        RobotParameters.from_model(model)


def test_joint_damping_is_refused_by_the_analytic_model(tmp_path):
    model = _edited_model(tmp_path, '<joint damping="0"', '<joint damping="0.1"')
    with pytest.raises(ModelError, match="damping"):
        RobotParameters.from_model(model)


def test_a_changed_robot_is_read_not_assumed(tmp_path):
    # a longer connecting bar and a heavier platform: the parameters follow the file
    text = DEFAULT_MODEL_PATH.read_text()
    text = text.replace('<body name="platform" pos="0 0 0.13">', '<body name="platform" pos="0 0 0.15">')
    for k in (1, 2, 3):
        text = text.replace(f'<body name="slider_{k}" pos="0 0.1 0.05">', f'<body name="slider_{k}" pos="0 0.1 0.07">')
        text = text.replace(f'<geom name="bar_{k}" type="cylinder" fromto="0 0.1 0 0 0.1 0.05"',
                            f'<geom name="bar_{k}" type="cylinder" fromto="0 0.1 0 0 0.1 0.07"')
    text = text.replace('0 0 0.13 1 0 0 0', '0 0 0.15 1 0 0 0')
    text = text.replace('size="0.12 0.005" rgba', 'size="0.12 0.005" density="5400" rgba')
    path = tmp_path / "taller.xml"
    path.write_text(text)
    model = load_model(path)
    params = RobotParameters.from_model(model)
    np.testing.assert_allclose(params.bar_height, 0.07, atol=1e-12)
    assert params.platform_mass == pytest.approx(2 * 2700 * np.pi * 0.12**2 * 0.01, rel=1e-9)
    assert loop_violation(model, home_qpos(model)) < 1e-9


def test_a_keyframe_that_does_not_close_its_loops_is_refused(tmp_path):
    model = _edited_model(tmp_path, "0 0 0.13 1 0 0 0", "0 0 0.12 1 0 0 0")
    with pytest.raises(ModelError, match="keyframe 'home' does not close its loops"):
        RobotParameters.from_model(model)


def _delete(kind, name):
    return lambda spec: spec.delete(getattr(spec, kind)(name))


def _set(kind, name, **values):
    def edit(spec):
        element = getattr(spec, kind)(name)
        for key, value in values.items():
            setattr(element, key, value)
    return edit


def _extra_weld(spec):
    spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY, name1="platform", name2="world")


def _second_motor(spec):
    spec.add_actuator(name="extra", trntype=mujoco.mjtTrn.mjTRN_JOINT, target="crank_1")


def _motor_on_a_slider(spec):
    spec.add_actuator(name="push", trntype=mujoco.mjtTrn.mjTRN_JOINT, target="slider_1")


def _wrist(spec):
    body = spec.body("platform").add_body(name="gripper", pos=[0, 0, 0.02])
    body.add_joint(name="wrist", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1])
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.01, 0, 0])


def _touching_links(spec):  # coupler and follower meet at C: contacts there would push them apart
    for geom in ("coupler_1", "follower_1"):
        spec.geom(geom).contype, spec.geom(geom).conaffinity = 1, 1


def _no_gravity_flag(spec):
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_GRAVITY


@pytest.mark.parametrize("edit,message", [
    (_delete("equality", "ball_2"), "no connect closes the loop slider_H_2 - platform_H_2"),
    (_delete("equality", "parallelogram_1"), "no connect closes the loop coupler_C_1 - follower_C_1"),
    (_extra_weld, "is not one of the six loop connects"),
    (_set("equality", "ball_3", active=False), "loop connect 'ball_3' is inactive"),
    (_set("actuator", "motor_1", target="follower_1"), "no actuators drive crank_1"),
    (_second_motor, "2 actuators drive crank_1"),
    (_motor_on_a_slider, "4 actuators"),
    (_set("actuator", "motor_2", gear=[2, 0, 0, 0, 0, 0]), "actuator 'motor_2' has gear 2"),
    (_set("actuator", "motor_3", armature=0.01), "actuator 'motor_3' has armature or damping"),
    (_wrist, "unexpected joint 'wrist'"),
    (_touching_links, "contacts are enabled between geoms 'coupler_1' and 'follower_1'"),
    (_set("body", "platform", gravcomp=1.0), "gravity compensation"),
    (_set("joint", "platform", armature=0.1), "joint 'platform' has armature"),
    (_no_gravity_flag, "gravity disabled"),
], ids=lambda x: x if isinstance(x, str) else "")
def test_what_the_analytic_model_does_not_describe_is_refused_in_one_line(edit, message):
    from model_variants import edited_model

    with pytest.raises(ModelError) as info:
        RobotParameters.from_model(edited_model(edit))
    text = str(info.value)
    assert message in text and "\n" not in text and text.startswith("model is not a CaPaMan: "), text
