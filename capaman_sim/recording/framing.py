"""The video camera: a free camera framed on the robot over a whole motion.

The robot is every geom but the floor (:func:`robot_geoms`), seen as points on its surfaces
(:func:`geom_surface_points`: box corners exact, curved surfaces sampled); the camera looks from a
fixed azimuth and elevation and stands at the distance where the larger projected extent of those
points spans a given fraction of the frame (:func:`framed_camera`).
"""

from __future__ import annotations

import mujoco
import numpy as np

VIEW = (180.0, -30.0)  # camera azimuth and elevation (deg): from leg 1's side, all three legs seen
FILL = 0.9  # the larger projected extent of the robot spans this fraction of the frame


def robot_geoms(model: mujoco.MjModel) -> list[int]:
    """Every geom but planes and height fields (the floor): what the camera frames."""
    return [
        g
        for g in range(model.ngeom)
        if int(model.geom_type[g]) not in (mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_HFIELD)
    ]


def _sphere_points(n: int = 32) -> np.ndarray:
    """n nearly uniform unit vectors (Fibonacci sphere)."""
    k = np.arange(n) + 0.5
    polar, turn = np.arccos(1 - 2 * k / n), np.pi * (1 + 5**0.5) * k
    return np.column_stack([np.cos(turn) * np.sin(polar), np.sin(turn) * np.sin(polar), np.cos(polar)])


def geom_surface_points(model: mujoco.MjModel, g: int) -> np.ndarray:
    """Points on geom ``g``'s surface in its own frame (box corners exact, curves sampled)."""
    G, size = mujoco.mjtGeom, model.geom_size[g].astype(float)
    kind = int(model.geom_type[g])
    corners = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], dtype=float)
    if kind == G.mjGEOM_BOX:
        return corners * size
    if kind == G.mjGEOM_CYLINDER:
        angle = np.linspace(0, 2 * np.pi, 32, endpoint=False)
        ring = size[0] * np.column_stack([np.cos(angle), np.sin(angle)])
        return np.vstack([np.column_stack([ring, np.full(len(ring), z)]) for z in (-size[1], size[1])])
    if kind == G.mjGEOM_CAPSULE:
        ball = _sphere_points() * size[0]
        return np.vstack([ball + [0, 0, size[1]], ball - [0, 0, size[1]]])
    if kind == G.mjGEOM_SPHERE:
        return _sphere_points() * size[0]
    if kind == G.mjGEOM_ELLIPSOID:
        return _sphere_points() * size
    if kind == G.mjGEOM_MESH:
        mesh = int(model.geom_dataid[g])
        start = int(model.mesh_vertadr[mesh])
        return model.mesh_vert[start : start + int(model.mesh_vertnum[mesh])].astype(float)
    return model.geom_aabb[g, :3] + corners * model.geom_aabb[g, 3:]


def robot_points(model: mujoco.MjModel, states) -> np.ndarray:
    """World surface points (m, 3) of every robot geom at every state of ``states`` (n, nq)."""
    geoms = robot_geoms(model)
    local = {g: geom_surface_points(model, g) for g in geoms}
    data = mujoco.MjData(model)
    points = []
    for qpos in np.atleast_2d(states):
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        points += [data.geom_xpos[g] + local[g] @ data.geom_xmat[g].reshape(3, 3).T for g in geoms]
    return np.concatenate(points) if points else np.zeros((1, 3))


def hull_vertices(points: np.ndarray) -> np.ndarray:
    """The vertices of the convex hull of ``points`` (m, 3), in their order in ``points``; all of
    them when they span no volume. A perspective projection is linear-fractional, so its extreme
    image coordinates over points in front of the camera are those of the hull's vertices: the
    framing is the same with a few hundred points instead of tens of thousands."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        return points[np.sort(ConvexHull(points).vertices)]
    except (QhullError, ValueError):  # flat or too few points
        return points


def _camera_axes(azimuth: float, elevation: float):
    """Forward, right and up unit vectors of MuJoCo's free camera (deg)."""
    a, e = np.radians(azimuth), np.radians(elevation)
    forward = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return forward, right, np.cross(right, forward)


def projected_extent(points, lookat, distance, azimuth, elevation, fovy_deg, aspect):
    """Lower and upper corners, in normalised image coordinates ([-1, 1], x right, y up), of
    ``points`` seen by a free camera looking at ``lookat`` from ``distance`` (m)."""
    forward, right, up = _camera_axes(azimuth, elevation)
    d = points - (lookat - distance * forward)
    depth = d @ forward
    half = np.tan(np.radians(fovy_deg) / 2)
    image = np.column_stack([(d @ right) / (depth * half * aspect), (d @ up) / (depth * half)])
    return image.min(axis=0), image.max(axis=0)


def framed_camera(model: mujoco.MjModel, states, size, view=VIEW, fill: float = FILL) -> mujoco.MjvCamera:
    """A free camera at ``view`` (azimuth, elevation in deg) that centres the robot over all of
    ``states`` (n, nq; at most about 30 are used, the last always) and places it at the distance
    where the larger projected extent spans ``fill`` of the frame (bisection on the distance,
    then the look-at point moved to centre the projection, repeated until it stays)."""
    width, height = size
    aspect = width / height
    states = np.atleast_2d(states)
    step = max(1, len(states) // 30)
    points = hull_vertices(robot_points(model, np.vstack([states[::step], states[-1:]])))
    fovy = float(model.vis.global_.fovy)
    azimuth, elevation = view
    _, right, up = _camera_axes(azimuth, elevation)
    lookat = 0.5 * (points.min(axis=0) + points.max(axis=0))
    distance = 2.0 * float(np.linalg.norm(np.ptp(points, axis=0))) + 1e-3
    for _ in range(8):
        near, far = 1e-3, 20.0 * distance
        for _ in range(30):  # to 2e-9 of the starting bracket
            distance = 0.5 * (near + far)
            lo, hi = projected_extent(points, lookat, distance, azimuth, elevation, fovy, aspect)
            if max(hi - lo) / 2 > fill:
                near = distance
            else:
                far = distance
        lo, hi = projected_extent(points, lookat, distance, azimuth, elevation, fovy, aspect)
        centre = 0.5 * (lo + hi)
        half = np.tan(np.radians(fovy) / 2) * distance
        shift = right * centre[0] * half * aspect + up * centre[1] * half
        lookat = lookat + shift
        if np.linalg.norm(shift) < 1e-6:
            break
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = lookat
    camera.distance = distance
    camera.azimuth, camera.elevation = azimuth, elevation
    return camera
