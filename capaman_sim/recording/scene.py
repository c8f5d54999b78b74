"""The MuJoCo model as Foxglove sees it: every geom as scene primitives, and the kinematic tree as
frame transforms.

* :func:`scene_update`: one ``foxglove.SceneUpdate`` with one ``SceneEntity`` per drawable geom
  (id = geom name, frame = its body's name, locked to that frame, lifetime 0 = until replaced),
  coloured by MuJoCo's own rule (:func:`geom_rgba`). Box -> cube; plane -> a 1 mm slab whose top
  face is the plane (an infinite plane gets twice the model's extent, at least 1 m); cylinder ->
  cylinder; capsule -> cylinder and two spheres; sphere and ellipsoid -> sphere; mesh and height
  field -> triangle list. Signed-distance (plugin) geoms have no data to draw and are left out.
* :func:`frame_transforms`: one ``foxglove.FrameTransforms`` with every body's pose in its MuJoCo
  parent body's frame (body 0 is ``world``), so that Foxglove's transform tree is the model's.

Foxglove's message classes are write-only and keyword-only; two defaults would draw nothing
(``CylinderPrimitive`` scales 0, ``Quaternion`` w = 0), so both are always given.
"""

from __future__ import annotations

import mujoco
import numpy as np

PLANE_THICKNESS = 0.001  # m: a plane becomes a slab this thick, its top face on the plane
TF_RATE = 500.0  # Hz: /tf display rate (every 4th step at 0.5 ms); see ReplayLog
DEFAULT_GEOM_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)  # MuJoCo's default geom rgba
GEOM_TYPE_NAMES = {
    int(t): t.name[len("mjGEOM_") :].lower()
    for t in mujoco.mjtGeom.__members__.values()
    if t.name.startswith("mjGEOM_")
}
_G = mujoco.mjtGeom


def body_name(model: mujoco.MjModel, b: int) -> str:
    """The body's name, the /tf frame id (``world`` for body 0)."""
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or ("world" if b == 0 else f"body_{b}")


def geom_name(model: mujoco.MjModel, g: int) -> str:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom_{g}"


def geom_rgba(model: mujoco.MjModel, g: int) -> np.ndarray:
    """The colour MuJoCo draws geom ``g`` in (its ``setMaterial``): the material's rgba when the
    geom has a material and its own rgba is MuJoCo's default; otherwise the geom's rgba."""
    material = int(model.geom_matid[g])
    if material >= 0 and np.array_equal(model.geom_rgba[g], DEFAULT_GEOM_RGBA):
        return model.mat_rgba[material].astype(float)
    return model.geom_rgba[g].astype(float)


def plane_half_extent(model: mujoco.MjModel) -> float:
    """Half-size (m) drawn for an infinite (size 0) plane: twice the model's extent, >= 1 m."""
    return max(1.0, 2.0 * float(model.stat.extent))


def _pose(pos, quat_wxyz):
    from foxglove.messages import Pose, Quaternion, Vector3

    p, q = [float(v) for v in pos], [float(v) for v in quat_wxyz]
    return Pose(position=Vector3(x=p[0], y=p[1], z=p[2]), orientation=Quaternion(x=q[1], y=q[2], z=q[3], w=q[0]))


def _vector(x, y, z):
    from foxglove.messages import Vector3

    return Vector3(x=float(x), y=float(y), z=float(z))


def _in_geom_frame(pos, quat, local) -> np.ndarray:
    """pos + R(quat) local: a point given in the geom's frame, in the body's frame."""
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat, dtype=float))
    return np.asarray(pos, dtype=float) + R.reshape(3, 3) @ np.asarray(local, dtype=float)


def _triangles(pose, points: np.ndarray, indices: np.ndarray, color):
    from foxglove.messages import Point3, TriangleListPrimitive

    return TriangleListPrimitive(
        pose=pose,
        points=[Point3(x=x, y=y, z=z) for x, y, z in points.tolist()],
        indices=[int(i) for i in indices],
        color=color,
    )


def hfield_grid(model: mujoco.MjModel, h: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (nrow ncol, 3) in the geom frame and triangle indices (2 per cell, flat) of height
    field ``h``: row i at y = -ry + 2 ry i / (nrow - 1), column j at x likewise, z = size_z * data."""
    nrow, ncol = int(model.hfield_nrow[h]), int(model.hfield_ncol[h])
    rx, ry, top = (float(v) for v in model.hfield_size[h][:3])
    start = int(model.hfield_adr[h])
    heights = model.hfield_data[start : start + nrow * ncol].reshape(nrow, ncol).astype(float)
    x, y = np.meshgrid(np.linspace(-rx, rx, ncol), np.linspace(-ry, ry, nrow))
    points = np.column_stack([x.ravel(), y.ravel(), top * heights.ravel()])
    i, j = np.meshgrid(np.arange(nrow - 1), np.arange(ncol - 1), indexing="ij")
    a = (i * ncol + j).ravel()
    b, d, e = a + 1, a + ncol, a + ncol + 1
    return points, np.column_stack([a, b, e, a, e, d]).ravel()


def geom_primitives(model: mujoco.MjModel, g: int) -> dict:
    """Foxglove primitives of geom ``g`` in its body's frame, as ``SceneEntity`` keyword lists
    (``cubes``, ``cylinders``, ``spheres``, ``triangles``); empty for a geom with nothing to draw."""
    from foxglove.messages import Color, CubePrimitive, CylinderPrimitive, SpherePrimitive

    kind = int(model.geom_type[g])  # a numpy int32 is never `in` a tuple of mjtGeom members
    pos, quat, size = model.geom_pos[g], model.geom_quat[g], model.geom_size[g].astype(float)
    r, g_, b, a = (float(v) for v in geom_rgba(model, g))
    color = Color(r=r, g=g_, b=b, a=a)
    pose = _pose(pos, quat)
    if kind == _G.mjGEOM_BOX:
        return {"cubes": [CubePrimitive(pose=pose, size=_vector(*(2 * size)), color=color)]}
    if kind == _G.mjGEOM_PLANE:
        half = plane_half_extent(model)
        centre = _in_geom_frame(pos, quat, [0.0, 0.0, -PLANE_THICKNESS / 2])
        return {
            "cubes": [
                CubePrimitive(
                    pose=_pose(centre, quat),
                    color=color,
                    size=_vector(2 * (size[0] or half), 2 * (size[1] or half), PLANE_THICKNESS),
                )
            ]
        }
    if kind in (_G.mjGEOM_CYLINDER, _G.mjGEOM_CAPSULE):
        radius, half_length = size[0], size[1]
        out: dict[str, list] = {
            "cylinders": [
                CylinderPrimitive(
                    pose=pose,
                    size=_vector(2 * radius, 2 * radius, 2 * half_length),
                    bottom_scale=1.0,
                    top_scale=1.0,
                    color=color,
                )
            ]
        }
        if kind == _G.mjGEOM_CAPSULE:
            out["spheres"] = [
                SpherePrimitive(
                    pose=_pose(_in_geom_frame(pos, quat, [0, 0, end * half_length]), quat),
                    size=_vector(*[2 * radius] * 3),
                    color=color,
                )
                for end in (1, -1)
            ]
        return out
    if kind == _G.mjGEOM_SPHERE:
        return {"spheres": [SpherePrimitive(pose=pose, size=_vector(*[2 * size[0]] * 3), color=color)]}
    if kind == _G.mjGEOM_ELLIPSOID:
        return {"spheres": [SpherePrimitive(pose=pose, size=_vector(*(2 * size)), color=color)]}
    if kind == _G.mjGEOM_MESH:
        mesh = int(model.geom_dataid[g])
        v0, f0 = int(model.mesh_vertadr[mesh]), int(model.mesh_faceadr[mesh])
        # vertices as compiled: scaled, centred and aligned; the geom's pos/quat carry the offset
        vertices = model.mesh_vert[v0 : v0 + int(model.mesh_vertnum[mesh])].astype(float)
        faces = model.mesh_face[f0 : f0 + int(model.mesh_facenum[mesh])].ravel()
        return {"triangles": [_triangles(pose, vertices, faces, color)]}
    if kind == _G.mjGEOM_HFIELD:
        points, indices = hfield_grid(model, int(model.geom_dataid[g]))
        return {"triangles": [_triangles(pose, points, indices, color)]}
    return {}


def scene_update(model: mujoco.MjModel, log_time_ns: int):
    """The whole model as one ``SceneUpdate``, stamped ``log_time_ns``."""
    from foxglove.messages import KeyValuePair, SceneEntity, SceneUpdate

    stamp = timestamp(log_time_ns)
    entities = []
    for g in range(model.ngeom):
        primitives = geom_primitives(model, g)
        if not primitives:
            continue
        body = int(model.geom_bodyid[g])
        metadata = [
            KeyValuePair(key="geom", value=geom_name(model, g)),
            KeyValuePair(key="type", value=GEOM_TYPE_NAMES[int(model.geom_type[g])]),
            KeyValuePair(key="body", value=body_name(model, body)),
        ]
        entities.append(
            SceneEntity(
                timestamp=stamp,
                frame_id=body_name(model, body),
                id=geom_name(model, g),
                frame_locked=True,
                metadata=metadata,
                **primitives,
            )
        )
    return SceneUpdate(entities=entities)


def timestamp(ns: int):
    """A ``foxglove.Timestamp`` from integer nanoseconds (never through float seconds: at 1.8e9 s
    a float64 resolves only 0.24 us)."""
    from foxglove.messages import Timestamp

    ns = int(ns)
    return Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def relative_poses(model: mujoco.MjModel, data: mujoco.MjData):
    """Per body b >= 1 after ``mj_kinematics``: (b, parent, translation (3,), quaternion w x y z)
    of b in its parent body's frame: t = R_p^T (x_b - x_p), q = conj(q_p) q_b."""
    out = []
    for b in range(1, model.nbody):
        p = int(model.body_parentid[b])
        translation = data.xmat[p].reshape(3, 3).T @ (data.xpos[b] - data.xpos[p])
        inverse, q = np.zeros(4), np.zeros(4)
        mujoco.mju_negQuat(inverse, data.xquat[p])
        mujoco.mju_mulQuat(q, inverse, data.xquat[b])
        mujoco.mju_normalize4(q)
        out.append((b, p, translation, q))
    return out


def frame_transforms(model: mujoco.MjModel, data: mujoco.MjData, log_time_ns: int, names=None):
    """Every body's pose in its parent body's frame, one ``FrameTransforms`` stamped
    ``log_time_ns`` (``data`` after ``mj_kinematics``; ``names`` the body names if known)."""
    from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Vector3

    names = names or [body_name(model, b) for b in range(model.nbody)]
    stamp = timestamp(log_time_ns)
    return FrameTransforms(
        transforms=[
            FrameTransform(
                timestamp=stamp,
                parent_frame_id=names[p],
                child_frame_id=names[b],
                translation=Vector3(x=float(t[0]), y=float(t[1]), z=float(t[2])),
                rotation=Quaternion(x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0])),
            )
            for b, p, t, q in relative_poses(model, data)
        ]
    )


def tf_stride(timestep: float, rate: float = TF_RATE) -> int:
    """Every how many simulation steps of ``timestep`` (s) /tf is written for ``rate`` (Hz)."""
    return max(1, int(round(1.0 / (rate * timestep))))
