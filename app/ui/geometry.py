"""Mesh geometry for drawing: a rope tube around a polyline, spheres, quaternion order."""

from __future__ import annotations

import numpy as np


def xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """Our files use xyzw; viser wants wxyz."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([q[..., 3:4], q[..., :3]], axis=-1)


def tube_faces(n_points: int, sides: int = 8) -> np.ndarray:
    """Triangle indices of a tube with `sides` vertices per ring and end caps (fixed per N).

    Wound counter-clockwise seen from outside (sides and caps alike), so the normals point out
    and a front-side material shows the outer surface.
    """
    faces = []
    for i in range(n_points - 1):
        for j in range(sides):
            a = i * sides + j
            b = i * sides + (j + 1) % sides
            c = (i + 1) * sides + j
            d = (i + 1) * sides + (j + 1) % sides
            faces.append((a, b, c))
            faces.append((b, d, c))
    start = n_points * sides
    end = start + 1
    for j in range(sides):
        faces.append((start, (j + 1) % sides, j))
        last = (n_points - 1) * sides
        faces.append((end, last + j, last + (j + 1) % sides))
    return np.asarray(faces, dtype=np.uint32)


def tube_vertices(points: np.ndarray, radius: float, sides: int = 8) -> np.ndarray:
    """Vertices (N*sides + 2, 3) of a tube of `radius` along `points` (N, 3); vectorised."""
    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    tang = np.empty_like(p)
    tang[1:-1] = p[2:] - p[:-2]
    tang[0] = p[1] - p[0]
    tang[-1] = p[-1] - p[-2]
    tang /= np.maximum(np.linalg.norm(tang, axis=1, keepdims=True), 1e-12)
    # A reference direction not parallel to the tangent; ropes lie flat, so z is a good one.
    ref = np.tile(np.array([0.0, 0.0, 1.0]), (n, 1))
    par = np.abs(np.sum(ref * tang, axis=1)) > 0.9
    ref[par] = (1.0, 0.0, 0.0)
    u = np.cross(tang, ref)
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
    v = np.cross(tang, u)
    ang = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
    ring = np.cos(ang)[None, :, None] * u[:, None, :] + np.sin(ang)[None, :, None] * v[:, None, :]
    verts = (p[:, None, :] + radius * ring).reshape(-1, 3)
    caps = np.stack([p[0] - radius * tang[0] * 0.5, p[-1] + radius * tang[-1] * 0.5])
    return np.concatenate([verts, caps]).astype(np.float32)


def sphere(subdivisions: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere vertices and faces (for batched node/particle spheres)."""
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    return np.asarray(m.vertices, dtype=np.float32), np.asarray(m.faces, dtype=np.uint32)


def polyline_segments(points: np.ndarray) -> np.ndarray:
    """(N, 3) polyline -> (N-1, 2, 3) segments for viser's add_line_segments."""
    p = np.asarray(points, dtype=np.float32)
    return np.stack([p[:-1], p[1:]], axis=1)
