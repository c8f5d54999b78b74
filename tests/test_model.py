"""The MJCF model: compiles, has 3 DOF, closes its loops at home, and is read correctly."""

import mujoco
import numpy as np
import pytest

from capaman_sim.errors import ModelError
from capaman_sim.model import DEFAULT_MODEL_PATH, RobotParameters, load_model
from capaman_sim.simulation.assembly import close_loops, home_qpos, loop_constraints, loop_violation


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
    assert moving == pytest.approx(
        params.platform_mass
        + params.translating_mass.sum()
        + 2 * sum(model.body_mass[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"crank_{k}")] for k in (1, 2, 3)),
        rel=1e-12,
    )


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
    model = _edited_model(
        tmp_path, '<site name="follower_C_1" pos="0 0 0.08"/>', '<site name="follower_C_1" pos="0 0 0.09"/>'
    )
    with pytest.raises(ModelError, match="parallelogram"):
        RobotParameters.from_model(model)


def test_a_crank_ref_that_is_not_alpha_is_refused(tmp_path):
    model = _edited_model(
        tmp_path,
        '<joint name="crank_2" class="crank" ref="1.5707963267948966"/>',
        '<joint name="crank_2" class="crank" ref="0"/>',
    )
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
        text = text.replace(
            f'<geom name="bar_{k}" type="cylinder" fromto="0 0.1 0 0 0.1 0.05"',
            f'<geom name="bar_{k}" type="cylinder" fromto="0 0.1 0 0 0.1 0.07"',
        )
    text = text.replace("0 0 0.13 1 0 0 0", "0 0 0.15 1 0 0 0")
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


def _no_actuation_flag(spec):
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_ACTUATION


def _position_servo(spec):  # <position kp="100">: gain kp, bias -kp q
    spec.actuator("motor_1").set_to_position(kp=100.0)


def _damped_motor(spec):  # a <general> motor with a bias of -0.05 q_dot (actuator damping)
    motor = spec.actuator("motor_3")
    motor.biastype = mujoco.mjtBias.mjBIAS_AFFINE
    motor.biasprm[:3] = [0.0, 0.0, -0.05]


def _filtered_motor(spec):
    spec.actuator("motor_2").dyntype = mujoco.mjtDyn.mjDYN_FILTER
    spec.actuator("motor_2").dynprm[0] = 0.01


def _no_room(spec):  # margins that leave nothing of the crank's range
    spec.joint("crank_2").margin = 1.3


def _belt(spec):  # a fixed tendon coupling crank_1 to nothing: a force the analytic model lacks
    spec.add_tendon(name="belt").wrap_joint("crank_1", 1.0)


def _air(spec):
    spec.option.density = 1.2


def _motor_that_only_pushes(spec):  # ctrlrange [1, 2] N m: the motor cannot hold the crank at rest
    motor = spec.actuator("motor_1")
    motor.ctrllimited, motor.ctrlrange = mujoco.mjtLimited.mjLIMITED_TRUE, [1.0, 2.0]


def _second_slider_joint(spec):  # the home keyframe goes with the qpos it no longer matches
    spec.delete(spec.key("home"))
    spec.body("slider_1").add_joint(name="extra", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[1, 0, 0])


def _ball_platform(spec):
    spec.delete(spec.key("home"))
    spec.joint("platform").type = mujoco.mjtJoint.mjJNT_BALL


def _moved_site(name, offset=(0.0, 0.0, 0.0), scale=1.0):
    def edit(spec):
        site = spec.site(name)
        site.pos = np.asarray(site.pos) * scale + np.asarray(offset)

    return edit


def _moved_joint(name, offset):
    def edit(spec):
        joint = spec.joint(name)
        joint.pos = np.asarray(joint.pos) + np.asarray(offset)

    return edit


def _sheared_leg(spec):  # C moved on both links alike: the loop closes, A B C D is no parallelogram
    for name in ("coupler_C_2", "follower_C_2"):
        _moved_site(name, offset=(0.0, 0.0, 0.01))(spec)


def _follower_range(spec):  # follower_1 limited to 0.1..0.2 rad, crank_1 to 20..160 deg: nothing left
    follower = spec.joint("follower_1")
    follower.limited, follower.range = mujoco.mjtLimited.mjLIMITED_TRUE, [0.1, 0.2]


@pytest.mark.parametrize(
    "edit,message",
    [
        (_set("actuator", "motor_2", gainprm=[2] + [0] * 9), "actuator 'motor_2' has gain 2"),
        (_position_servo, "actuator 'motor_1' has gain 100"),
        (_damped_motor, "actuator 'motor_3' has bias terms (biasprm 0 0 -0.05)"),
        (_filtered_motor, "actuator 'motor_2' has activation dynamics"),
        (_no_actuation_flag, "actuation (the motors) disabled"),
        (_no_room, "joint 'crank_2' has margin 1.3 that leaves nothing of its range"),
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
        (_set("joint", "slider_1", type=mujoco.mjtJoint.mjJNT_HINGE), "joint 'slider_1' has the wrong type"),
        (_set("joint", "follower_2", axis=[0, 1, 0]), "joint 'follower_2' axis must be the leg's radial X axis"),
        (_set("joint", "follower_3", ref=1.0), "follower_3's ref must equal crank_3's"),
        (_set("joint", "coupler_2", stiffness=[5.0, 0.0, 0.0]), "joint 'coupler_2' has a spring (stiffness)"),
        (_set("joint", "slider_3", frictionloss=0.1), "joint 'slider_3' has friction"),
        (_belt, "the model has tendons"),
        (_air, "the model has a fluid medium"),
        (_motor_that_only_pushes, "actuator 'motor_1' can apply only [1, 2] N m"),
        (_second_slider_joint, "body 'slider_1' has several joints"),
        (_ball_platform, "joint 'platform' must be a free joint"),
        (_moved_site("platform_H_2", scale=1.1), "the platform's ball joints must lie on one circle"),
        (_moved_site("platform_H_3", offset=(0.0, 0.0, 0.01)), "platform_H_3 must lie in the platform's XY plane"),
        (_moved_site("slider_H_1", offset=(0.0, 0.01, 0.0)), "slider_H_1 must sit above the coupler's midpoint"),
        (_set("joint", "slider_2", ref=0.05), "slider_2's ref must equal the leg-frame x of slider_H_2"),
        (_moved_joint("crank_1", (0.0, 0.0, 0.01)), "leg 1's base A-D must be centred on the radial line"),
        (_moved_joint("crank_1", (0.01, 0.0, 0.0)), "leg 1's base A-D must run along the leg's Y axis"),
        (_sheared_leg, "leg 2's A B C D is not a parallelogram"),
        (_follower_range, "the ranges of joints crank_1 and follower_1 leave crank_1 no angle to move through"),
    ],
    ids=lambda x: x if isinstance(x, str) else "",
)
def test_what_the_analytic_model_does_not_describe_is_refused_in_one_line(edit, message):
    from model_variants import edited_model

    with pytest.raises(ModelError) as info:
        RobotParameters.from_model(edited_model(edit))
    text = str(info.value)
    assert message in text and "\n" not in text and text.startswith("model is not a CaPaMan: "), text


def _limited(spec):
    # motor 1 by its forcerange, motor 2 by its ctrlrange (a gain-1 motor's control is its torque),
    # crank 3 by its actuatorfrcrange inside a wider forcerange
    spec.actuator("motor_1").forcerange = [-0.5, 0.5]
    spec.actuator("motor_1").forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    spec.actuator("motor_2").ctrlrange = [-0.3, 0.7]
    spec.actuator("motor_2").ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    spec.joint("crank_3").actfrcrange = [-0.2, 0.25]
    spec.joint("crank_3").actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE


def test_the_motors_torque_limits_are_read_and_intersected(params):
    from model_variants import edited_model

    np.testing.assert_array_equal(params.torque_limit, [[-4, 4]] * 3)  # the shipped gearmotors
    limited = RobotParameters.from_model(edited_model(_limited))
    np.testing.assert_array_equal(limited.torque_limit, [[-0.5, 0.5], [-0.3, 0.7], [-0.2, 0.25]])
    unlimited = RobotParameters.from_model(
        edited_model(
            *(_set("actuator", f"motor_{k}", forcelimited=mujoco.mjtLimited.mjLIMITED_FALSE) for k in (1, 2, 3))
        )
    )
    assert np.all(np.isinf(unlimited.torque_limit)) and np.all(unlimited.torque_limit[:, 0] < 0)


def _coupler_range(spec):  # coupler_1 reads -alpha: -120..-60 deg limits alpha_1 to 60..120 deg
    spec.joint("coupler_1").range = np.radians([-120.0, -60.0])
    spec.joint("coupler_1").limited = mujoco.mjtLimited.mjLIMITED_TRUE


def _follower_range_with_margin(spec):
    spec.joint("follower_2").range = np.radians([30.0, 150.0])
    spec.joint("follower_2").limited = mujoco.mjtLimited.mjLIMITED_TRUE
    spec.joint("follower_2").margin = np.radians(5.0)


def test_the_crank_range_is_every_joint_range_of_the_leg_mapped_to_alpha_less_its_margin(params):
    from model_variants import edited_model

    np.testing.assert_allclose(np.degrees(params.crank_range), [[20, 160]] * 3)
    assert params.crank_range_joint == tuple((f"crank_{k}",) * 2 for k in (1, 2, 3))
    assert params.slider_range_joint == tuple((f"slider_{k}",) * 2 for k in (1, 2, 3))
    limited = RobotParameters.from_model(edited_model(_coupler_range, _follower_range_with_margin))
    np.testing.assert_allclose(np.degrees(limited.crank_range), [[60, 120], [35, 145], [20, 160]], atol=1e-12)
    assert limited.crank_range_joint[:2] == (("coupler_1", "coupler_1"), ("follower_2", "follower_2"))
    crank_margin = RobotParameters.from_model(edited_model(_set("joint", "crank_3", margin=np.radians(10.0))))
    np.testing.assert_allclose(np.degrees(crank_margin.crank_range[2]), [30, 150], atol=1e-12)
    # no range at all: unlimited, and sin alpha is no longer taken from cos alpha
    free = RobotParameters.from_model(
        edited_model(*(_set("joint", f"crank_{k}", limited=mujoco.mjtLimited.mjLIMITED_FALSE) for k in (1, 2, 3)))
    )
    assert np.all(np.isinf(free.crank_range)) and free.crank_range_joint[0] == (None, None)
    assert params.structure.sin_from_cos and not free.structure.sin_from_cos


def test_a_tilted_base_and_an_unnamed_joint_are_named_as_they_are():
    from model_variants import edited_model

    def tilted(spec):  # leg 1's base turned 11.5 deg about X: its Z axis is no longer up
        spec.body("base_1").quat = [np.cos(0.1), np.sin(0.1), 0, 0]

    def turned(spec):
        spec.body("base_1").quat = [np.cos(0.05), 0, 0, np.sin(0.05)]

    def unnamed(spec):
        body = spec.body("platform").add_body(pos=[0, 0, 0.02])
        body.add_joint(type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1])
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.01, 0, 0])

    for edit, message in (
        (tilted, "base_1 is tilted by 11.5 deg"),
        (turned, "base_1 is rotated by 5.730 deg about Z"),
        (unnamed, "unexpected joint '#13 (unnamed) on body #17, a child of platform'"),
    ):
        with pytest.raises(ModelError) as info:
            RobotParameters.from_model(edited_model(edit))
        assert message in str(info.value) and "None" not in str(info.value), str(info.value)


def test_an_inertial_mujoco_ignores_is_warned_about_once(tmp_path, capsys):
    from capaman_sim.model import ignored_inertials

    path = _write_inertial_variant(tmp_path)
    assert ignored_inertials(DEFAULT_MODEL_PATH) == [] and ignored_inertials(path) == ["platform"]
    ours, shipped = load_model(path), load_model()
    np.testing.assert_array_equal(ours.body_inertia, shipped.body_inertia)  # MuJoCo ignores it
    load_model(path)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the <inertial> of body 'platform' is ignored" in err, err


def _write_inertial_variant(tmp_path):
    text = DEFAULT_MODEL_PATH.read_text()
    anchor = '<geom name="platform" type="cylinder"'
    assert anchor in text
    path = tmp_path / "inertial.xml"
    path.write_text(text.replace(anchor, '<inertial pos="0 0 0.01" mass="2" diaginertia="0.01 0.01 0.02"/>' + anchor))
    return path


def test_the_shipped_model_is_well_formed_xml():
    # MuJoCo's parser lets '--' inside a comment pass; xml.etree, which reads a log's attached model, does not
    import xml.etree.ElementTree as ElementTree

    assert ElementTree.parse(DEFAULT_MODEL_PATH).getroot().tag == "mujoco"
