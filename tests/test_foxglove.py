"""What Foxglove sees in a replay log, read with an independent decoder (the ``mcap`` reader with
``mcap-protobuf-support``, which decodes each protobuf message from the schema stored in the
file; nothing of foxglove-sdk or of this package's reader): one scene primitive per geom in
type, size, pose and colour, the scene sent once, /tf as MuJoCo's kinematic tree at display
rate, log times in the present, and the shipped layout resolving in a real log."""

import json
import re
import time
from collections import defaultdict
from pathlib import Path

import mujoco
import numpy as np
import pytest
from mcap.decoder import DecoderFactory as _DecoderFactory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

from capaman_sim.recording.log_format import ENERGY_FIELDS, JOINT_FIELDS, SCHEMAS
from capaman_sim.recording.logs import ReplayLog, replay_log
from capaman_sim.recording.scene import PLANE_THICKNESS, plane_half_extent

ROOT = Path(__file__).resolve().parent.parent
LAYOUT = ROOT / "foxglove" / "capaman.layout.json"
EXACT = 1e-12  # m and rotation-matrix entries: composing a few float64 transforms, round-off only

# Every geom type MuJoCo has data for, on free, ball, hinge and slide joints, with body and geom
# frames that are not the identity; the mesh is given by its vertices (the compiler re-centres it,
# so the geom's pos absorbs the offset) and the height field by its elevations.
ALL_GEOMS = """
<mujoco model="all_geoms">
  <compiler angle="degree"/>
  <asset>
    <material name="red" rgba="0.9 0.1 0.1 1"/>
    <material name="blueish" rgba="0.1 0.2 0.9 0.5"/>
    <mesh name="tet" vertex="0 0 0  1 0 0  0 1 0  0 0 1" face="0 2 1  0 1 3  0 3 2  1 2 3" scale="0.1 0.2 0.3"/>
    <hfield name="hf" nrow="3" ncol="4" size="0.2 0.1 0.05 0.01" elevation="0 0.2 0.4 0.6  1 0.8 0.6 0.4  0 0 1 0"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05" rgba="0.8 0.8 0.8 1"/>
    <geom name="wall" type="plane" size="0.3 0.2 0.05" pos="1 0 0.3" euler="0 -90 20" material="red"/>
    <geom name="terrain" type="hfield" hfield="hf" pos="-1 0 0" euler="0 0 30"/>
    <body name="free" pos="0.2 0.1 0.5" euler="10 20 30">
      <freejoint/>
      <geom name="box" type="box" size="0.05 0.1 0.02" pos="0.01 0.02 0.03" euler="5 10 15" material="red"/>
      <geom name="cyl" type="cylinder" fromto="0 0 0 0.1 0.05 0.2" size="0.02"/>
      <body name="arm" pos="0.1 0 0" euler="0 30 0">
        <joint name="ball" type="ball"/>
        <geom name="caps" type="capsule" fromto="0 0 0 0 0.2 0.1" size="0.015" material="blueish" rgba="0.2 0.9 0.2 1"/>
        <body name="hand" pos="0 0.2 0.1">
          <joint name="hinge" type="hinge" axis="0.3 0.4 0.5" ref="10"/>
          <geom name="ball_geom" type="sphere" size="0.03" pos="0.02 0 0"/>
          <geom name="ell" type="ellipsoid" size="0.03 0.02 0.01" pos="0 0.05 0" euler="40 0 60" material="blueish"/>
          <body name="slider" pos="0 0 0.05">
            <joint name="slide" type="slide" axis="1 1 0"/>
            <geom name="mesh" type="mesh" mesh="tet" pos="0.01 0.02 0.03" euler="0 0 45"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""
PRIMITIVES = {
    "box": {"cubes": 1},
    "plane": {"cubes": 1},
    "cylinder": {"cylinders": 1},
    "capsule": {"cylinders": 1, "spheres": 2},
    "sphere": {"spheres": 1},
    "ellipsoid": {"spheres": 1},
    "mesh": {"triangles": 1},
    "hfield": {"triangles": 1},
}


class _JsonDecoderFactory(_DecoderFactory):
    def decoder_for(self, message_encoding, schema):
        return json.loads if message_encoding == "json" else None


def decode(path):
    """{topic: [(log_time ns, decoded message)]} in log-time order."""
    out = defaultdict(list)
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[ProtobufDecoderFactory(), _JsonDecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            out[channel.topic].append((message.log_time, decoded))
    return out


def rotation(q) -> np.ndarray:
    """Rotation matrix of a decoded quaternion (x, y, z, w fields), by its own formula."""
    x, y, z, w = np.array([q.x, q.y, q.z, q.w]) / np.linalg.norm([q.x, q.y, q.z, q.w])
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def pose(p):
    return np.array([p.position.x, p.position.y, p.position.z]), rotation(p.orientation)


def world_frames(tf_message) -> dict:
    """Every frame of a decoded FrameTransforms composed down from 'world': {frame: (x, R)}."""
    edges = {
        t.child_frame_id: (
            t.parent_frame_id,
            np.array([t.translation.x, t.translation.y, t.translation.z]),
            rotation(t.rotation),
        )
        for t in tf_message.transforms
    }
    frames = {"world": (np.zeros(3), np.eye(3))}

    def resolve(frame):
        if frame not in frames:
            parent, t, R = edges[frame]
            x_parent, R_parent = resolve(parent)
            frames[frame] = (x_parent + R_parent @ t, R_parent @ R)
        return frames[frame]

    for frame in edges:
        resolve(frame)
    return frames


def name(model, kind, i):
    return mujoco.mj_id2name(model, kind, i)


def random_states(model, n, rng):
    """n random qpos of every joint type (free, ball, hinge, slide)."""
    qpos = np.tile(model.qpos0, (n, 1))
    for j in range(model.njnt):
        a, kind = model.jnt_qposadr[j], model.jnt_type[j]
        if kind == mujoco.mjtJoint.mjJNT_FREE:
            qpos[:, a : a + 3] += rng.normal(0, 0.1, (n, 3))
            q = rng.normal(size=(n, 4))
            qpos[:, a + 3 : a + 7] = q / np.linalg.norm(q, axis=1, keepdims=True)
        elif kind == mujoco.mjtJoint.mjJNT_BALL:
            q = rng.normal(size=(n, 4))
            qpos[:, a : a + 4] = q / np.linalg.norm(q, axis=1, keepdims=True)
        else:
            qpos[:, a] += rng.normal(0, 0.5, n)
    return qpos


def capaman_log(model, params, cases, folder):
    """A real replay log written by the package (case 3 at T = 0.2 s)."""
    from capaman_sim.simulation.replay import replay_trajectory
    from capaman_sim.simulation.settings import ReplaySettings

    trajectory = cases[2].initial_trajectory().with_duration(0.2)
    path = folder / "case3.mcap"
    log = replay_log(
        path, model, (ROOT / "models" / "capaman.xml").read_text(), trajectory, ReplaySettings(), "case3", "initial"
    )
    replay_trajectory(model, params, trajectory, ReplaySettings(), open_loop=False, recorder=log.recording)
    return path


def all_geoms_log(folder, steps=41):
    """A log of the all-geoms model at random states, through the same writer (ReplayLog)."""
    model = mujoco.MjModel.from_xml_string(ALL_GEOMS)
    rng = np.random.default_rng(12)
    t = np.arange(steps) * 0.0005
    qpos = random_states(model, steps, rng)
    path = folder / "all_geoms.mcap"
    with ReplayLog(path, model, ALL_GEOMS, {"T": float(t[-1])}, {"timestep": 0.0005}) as log:
        for block in (slice(0, 18), slice(18, steps)):  # two blocks: the /tf stride runs across them
            n = len(t[block])
            log.write_steps(
                t[block],
                qpos[block],
                np.zeros((n, model.nv)),
                {k: np.zeros((n, 3)) for k in JOINT_FIELDS},
                {k: np.zeros(n) for k in ENERGY_FIELDS},
                np.zeros(n),
            )
    return model, path


def _logged(name, write):
    before = time.time_ns()
    model, path = write()
    return {
        "name": name,
        "model": model,
        "path": path,
        "messages": decode(path),
        "before": before,
        "after": time.time_ns(),
    }


@pytest.fixture(scope="module")
def capaman_logged(tmp_path_factory, model, params, cases):
    return _logged("capaman", lambda: (model, capaman_log(model, params, cases, tmp_path_factory.mktemp("capaman"))))


@pytest.fixture(scope="module", params=["capaman", "all_geoms"])
def logged(request, tmp_path_factory):
    if request.param == "capaman":
        return request.getfixturevalue("capaman_logged")
    return _logged("all_geoms", lambda: all_geoms_log(tmp_path_factory.mktemp("all_geoms")))


def state_at(logged, ns) -> np.ndarray:
    """The recorded qpos at log time ``ns`` (there is one at every /tf time)."""
    states = {t: m["qpos"] for t, m in logged["messages"]["/capaman/state"]}
    return np.array(states[ns])


def test_the_whole_scene_is_sent_at_the_first_log_time_and_every_tf_time_and_log_times_are_the_present(logged):
    """A viewer that clears its scene (Foxglove Studio 1.48 on its first playback tick after a
    layout change) has it back at the next /tf message: the same whole scene at each /tf time."""
    messages = logged["messages"]
    first = min(items[0][0] for items in messages.values())
    assert messages["/scene"][0][0] == first
    assert [ns for ns, _ in messages["/scene"]] == [ns for ns, _ in messages["/tf"]]
    scenes = [
        [(e.id, e.frame_id, str(e.cubes), str(e.cylinders), str(e.spheres), str(e.triangles)) for e in m.entities]
        for _, m in messages["/scene"]
    ]
    assert len(scenes[0]) == logged["model"].ngeom and all(scene == scenes[0] for scene in scenes)
    assert logged["before"] <= first <= logged["after"]  # the wall clock of the run, not 1970
    states = messages["/capaman/state"]
    np.testing.assert_array_equal(
        [ns - first for ns, _ in states], [round(m["t"] * 1e9) for _, m in states]
    )  # start + simulation time
    with open(logged["path"], "rb") as stream:
        metadata = {m.name: m.metadata for m in make_reader(stream).iter_metadata()}["capaman"]
    assert int(metadata["log_start_time_ns"]) == first and metadata["tf_rate_hz"] == "500"


def test_one_scene_entity_per_geom_matching_it_in_type_size_pose_and_frame(logged):
    """Each geom's primitives, placed by the composed /tf frame of their body, equal MuJoCo's
    geom_xpos / geom_xmat and sizes, at every seventh /tf message and the last."""
    model, messages = logged["model"], logged["messages"]
    entities = messages["/scene"][0][1].entities
    assert [e.id for e in entities] == [name(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(model.ngeom)]
    for g, entity in enumerate(entities):
        kind = mujoco.mjtGeom(model.geom_type[g]).name[len("mjGEOM_") :].lower()
        counts = {
            k: len(getattr(entity, k))
            for k in ("cubes", "cylinders", "spheres", "triangles", "models", "lines", "arrows", "texts")
            if len(getattr(entity, k))
        }
        assert counts == PRIMITIVES[kind], (entity.id, counts)
        assert entity.frame_id == name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[g]) or (
            model.geom_bodyid[g] == 0 and entity.frame_id == "world"
        )
        assert entity.frame_locked and entity.lifetime.seconds == 0 and entity.lifetime.nanos == 0
    data = mujoco.MjData(model)
    tf = messages["/tf"]
    worst = 0.0
    for ns, message in tf[::7] + [tf[-1]]:
        data.qpos[:] = state_at(logged, ns)
        mujoco.mj_kinematics(model, data)
        frames = world_frames(message)
        for g, entity in enumerate(entities):
            x_body, R_body = frames[entity.frame_id]
            x, R, s = data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3), model.geom_size[g].astype(float)

            def check(primitive, centre, size, x_body=x_body, R_body=R_body, R=R, entity=entity):
                nonlocal worst
                p, Rp = pose(primitive.pose)
                worst = max(worst, np.max(np.abs(x_body + R_body @ p - centre)), np.max(np.abs(R_body @ Rp - R)))
                if size is not None:
                    np.testing.assert_allclose(
                        [primitive.size.x, primitive.size.y, primitive.size.z],
                        size,
                        rtol=0,
                        atol=1e-15,
                        err_msg=entity.id,
                    )

            kind = int(model.geom_type[g])
            G = mujoco.mjtGeom
            if kind == G.mjGEOM_BOX:
                check(entity.cubes[0], x, 2 * s)
            elif kind == G.mjGEOM_PLANE:
                half = plane_half_extent(model)
                check(
                    entity.cubes[0],
                    x - R[:, 2] * PLANE_THICKNESS / 2,
                    [2 * (s[0] or half), 2 * (s[1] or half), PLANE_THICKNESS],
                )
            elif kind in (G.mjGEOM_CYLINDER, G.mjGEOM_CAPSULE):
                check(entity.cylinders[0], x, [2 * s[0], 2 * s[0], 2 * s[1]])
                assert entity.cylinders[0].bottom_scale == 1.0 and entity.cylinders[0].top_scale == 1.0
                if kind == G.mjGEOM_CAPSULE:
                    check(entity.spheres[0], x + R[:, 2] * s[1], [2 * s[0]] * 3)
                    check(entity.spheres[1], x - R[:, 2] * s[1], [2 * s[0]] * 3)
            elif kind == G.mjGEOM_SPHERE:
                check(entity.spheres[0], x, [2 * s[0]] * 3)
            elif kind == G.mjGEOM_ELLIPSOID:
                check(entity.spheres[0], x, 2 * s)
            else:  # mesh, hfield: the triangle list's frame is the geom's (vertices: tests below)
                check(entity.triangles[0], x, None)
    assert worst < EXACT, worst


def test_scene_colours_are_the_ones_mujoco_draws(logged):
    model = logged["model"]
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    scene = mujoco.MjvScene(model, maxgeom=1000)
    option = mujoco.MjvOption()
    option.geomgroup[:] = 1
    mujoco.mjv_updateScene(
        model, data, option, mujoco.MjvPerturb(), mujoco.MjvCamera(), mujoco.mjtCatBit.mjCAT_ALL, scene
    )
    drawn = {
        int(s.objid): np.array(s.rgba) for s in scene.geoms[: scene.ngeom] if s.objtype == mujoco.mjtObj.mjOBJ_GEOM
    }
    for g, entity in enumerate(logged["messages"]["/scene"][0][1].entities):
        for kind in ("cubes", "cylinders", "spheres", "triangles"):
            for primitive in getattr(entity, kind):
                c = primitive.color
                np.testing.assert_allclose([c.r, c.g, c.b, c.a], drawn[g], atol=1e-7, err_msg=entity.id)


def test_tf_is_the_kinematic_tree_at_500_hz_with_the_last_step(logged):
    """Parents are MuJoCo's parent bodies; /tf goes every 4th step counted over the whole run (0.5
    ms steps) and at the last; the transforms composed from 'world' are MuJoCo's xpos and xquat."""
    model, messages = logged["model"], logged["messages"]
    states = [ns for ns, _ in messages["/capaman/state"]]
    tf = messages["/tf"]
    expected = states[::4] + ([states[-1]] if (len(states) - 1) % 4 else [])
    assert [ns for ns, _ in tf] == expected
    names = ["world"] + [name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, model.nbody)]
    parents = {t.child_frame_id: t.parent_frame_id for t in tf[0][1].transforms}
    assert parents == {names[b]: names[model.body_parentid[b]] for b in range(1, model.nbody)}
    assert any(parent != "world" for parent in parents.values())
    data = mujoco.MjData(model)
    worst = 0.0
    for ns, message in tf:
        assert all(t.timestamp.seconds * 10**9 + t.timestamp.nanos == ns for t in message.transforms)
        data.qpos[:] = state_at(logged, ns)
        mujoco.mj_kinematics(model, data)
        frames = world_frames(message)
        for b in range(1, model.nbody):
            x, R = frames[names[b]]
            worst = max(worst, np.max(np.abs(x - data.xpos[b])), np.max(np.abs(R - data.xmat[b].reshape(3, 3))))
    assert worst < EXACT, worst


def test_any_seek_point_backfills_the_whole_scene_and_every_body(logged):
    """Foxglove's player on a seek reads, per subscribed topic, the last message at or before the
    seek time: at the start, a third in, the end and past the end that is a /scene message with
    every geom, and a /tf message with every body."""
    model = logged["model"]
    states = [ns for ns, _ in logged["messages"]["/capaman/state"]]
    with open(logged["path"], "rb") as stream:
        reader = make_reader(stream, decoder_factories=[ProtobufDecoderFactory()])
        for seek in (states[0], states[len(states) // 3], states[-1], states[-1] + 10**9):
            for topic, count in (("/scene", model.ngeom), ("/tf", model.nbody - 1)):
                found = next(reader.iter_decoded_messages(topics=[topic], ending_at=seek, reverse=True), None)
                assert found is not None, (topic, seek)
                decoded = found.decoded_message
                assert len(decoded.entities if topic == "/scene" else decoded.transforms) == count


def test_mesh_vertices_are_the_authored_ones(tmp_path):
    """World vertices of the mesh's triangle list = body pose x authored geom pose x (scale x MJCF
    vertex): the compiler's re-centring is undone by the geom's pos."""
    model, path = all_geoms_log(tmp_path, steps=3)
    messages = decode(path)
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "mesh")
    triangles = messages["/scene"][0][1].entities[g].triangles[0]
    ns = messages["/tf"][-1][0]
    x_body, R_body = world_frames(messages["/tf"][-1][1])["slider"]
    p, R = pose(triangles.pose)
    got = np.array([x_body + R_body @ (p + R @ [v.x, v.y, v.z]) for v in triangles.points])
    authored = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]) * [0.1, 0.2, 0.3]
    c, s = np.cos(np.radians(45)), np.sin(np.radians(45))
    geom_R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    expected = np.array([x_body + R_body @ ([0.01, 0.02, 0.03] + geom_R @ v) for v in authored])
    np.testing.assert_allclose(got, expected, atol=1e-6)  # mesh_vert is float32
    assert list(triangles.indices) == [0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3]
    assert ns == messages["/capaman/state"][-1][0]


def test_height_field_vertices_lie_on_the_surface_mujoco_collides_with(tmp_path):
    model, path = all_geoms_log(tmp_path, steps=1)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "terrain")
    triangles = decode(path)["/scene"][0][1].entities[g].triangles[0]
    p, R = pose(triangles.pose)
    hit = np.zeros(1, dtype=np.int32)
    errors = []
    for v in triangles.points:
        world = p + R @ [v.x, v.y, v.z]  # a world geom: its body frame is the world
        start = world + [0, 0, 1.0]
        distance = mujoco.mj_ray(model, data, start, np.array([0, 0, -1.0]), None, 1, -1, hit)
        if hit[0] == g:  # a ray at the very border may miss
            errors.append(abs(start[2] - distance - world[2]))
    assert len(errors) >= len(triangles.points) // 2 and max(errors) < 1e-6, errors
    assert len(triangles.indices) == 3 * 2 * (3 - 1) * (4 - 1)


# ------------------------------------------------------------------------------------ the layout
PATH = re.compile(r"^(/[A-Za-z0-9_/]+)\.([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")


def mosaic_leaves(node):
    if isinstance(node, str):
        return [node]
    assert node["direction"] in ("row", "column") and set(node) <= {"first", "second", "direction", "splitPercentage"}
    return mosaic_leaves(node["first"]) + mosaic_leaves(node["second"])


def test_every_message_path_of_the_shipped_layout_resolves_in_a_real_log(capaman_logged):
    """Foxglove's 'Import from file...' layout: its panels are its mosaic's leaves; the 3D panel
    shows /scene (a scene topic is hidden by default) and follows a /tf frame; every plotted
    path names a topic of the log whose JSON schema has the field, a number or an array of
    numbers indexed within its length, and every message gives a finite number there."""
    logged = capaman_logged
    layout = json.loads(LAYOUT.read_text())
    assert {"configById", "layout", "globalVariables", "playbackConfig", "userNodes"} <= set(layout)
    assert sorted(mosaic_leaves(layout["layout"])) == sorted(layout["configById"])
    messages = logged["messages"]
    with open(logged["path"], "rb") as stream:
        summary = make_reader(stream).get_summary()
    channels = {c.topic: (c.message_encoding, summary.schemas[c.schema_id]) for c in summary.channels.values()}
    frames = {t.child_frame_id for t in messages["/tf"][0][1].transforms} | {"world"}
    series = 0
    for panel, config in layout["configById"].items():
        kind = panel.split("!")[0]
        assert kind in ("3D", "Plot"), panel
        if kind == "3D":
            assert config["topics"]["/scene"]["visible"] is True
            assert set(config["topics"]) <= set(channels)
            assert config["followTf"] in frames and config["followMode"] in ("follow-pose", "follow-position")
            continue
        for path in config["paths"]:
            match = PATH.match(path["value"])
            assert match, path["value"]
            topic, field, index = match.group(1), match.group(2), match.group(3)
            encoding, schema = channels[topic]
            assert encoding == "json" and schema.encoding == "jsonschema"
            assert json.loads(schema.data) == SCHEMAS[schema.name]
            prop = json.loads(schema.data)["properties"].get(field)
            assert prop is not None, f"{path['value']}: {schema.name} has no field {field}"
            if index is None:
                assert prop["type"] == "number", path["value"]
                values = [m[field] for _, m in messages[topic]]
            else:
                assert prop["type"] == "array" and prop["items"]["type"] == "number", path["value"]
                assert int(index) < prop["minItems"], path["value"]
                values = [m[field][int(index)] for _, m in messages[topic]]
            assert values and np.all(np.isfinite(values)), path["value"]
            series += 1
    assert series >= 3 + 3 + 1 + 1  # analytic and simulated torque per leg, loop violation, energy


def test_the_shipped_layout_reads_in_foxglove_and_lichtblick(capaman_logged):
    """What a first look needs, in both apps and in older releases: every panel titled for
    Foxglove (``foxglovePanelTitle``) and Lichtblick (``lichtblickPanelTitle``); the 3D panel's
    frame axes off for every body of the log; every plot's legend beside its chart (a floating one
    covers curves); every curve with its own colour, analytic and plan in one hue family,
    simulated in another (Foxglove 1.48 ignores ``lineSize``); the loop violation in nm alone on
    its axis, and values that read on a three-decimal axis (above 1e-3 somewhere)."""
    import colorsys

    layout = json.loads(LAYOUT.read_text())
    messages = capaman_logged["messages"]
    frames = {t.child_frame_id for t in messages["/tf"][0][1].transforms} | {"world"}
    for panel, config in layout["configById"].items():
        assert (
            config.get("foxglovePanelTitle") and config.get("lichtblickPanelTitle") == config["foxglovePanelTitle"]
        ), panel
        if panel.startswith("3D"):
            assert {f"frame:{f}" for f in frames} <= set(config["transforms"])
            assert all(config["transforms"][f"frame:{f}"]["visible"] is False for f in frames)
            continue
        assert config["legendDisplay"] in ("left", "top"), panel
        colours = [path["color"] for path in config["paths"]]
        assert len(set(colours)) == len(colours), panel
        for path in config["paths"]:
            r, g, b = (int(path["color"][i : i + 2], 16) / 255 for i in (1, 3, 5))
            hue = colorsys.rgb_to_hls(r, g, b)[0] * 360
            simulated = "_sim" in path["value"] or "loop_violation" in path["value"]
            assert (15 <= hue <= 60) if simulated else (200 <= hue <= 280), (path["value"], path["color"])
            topic, field = path["value"].split(".", 1)
            name = field.split("[")[0]
            index = int(field.split("[")[1][:-1]) if "[" in field else None
            values = np.abs([m[name] if index is None else m[name][index] for _, m in messages[topic]])
            assert values.max() > 1e-3, path["value"]  # not a flat 0 on a three-decimal axis
    loop = layout["configById"]["Plot!loop"]
    assert [p["value"] for p in loop["paths"]] == ["/capaman/joints.loop_violation_nm"] and "(nm)" in loop[
        "foxglovePanelTitle"
    ]
