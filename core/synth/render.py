"""Ray-cast RGB-D renderer for synthetic snapshots and wrist-camera streams.

Scenes are lists of triangle meshes (table, rope tube, grippers) cast with open3d's
`RaycastingScene`; depth gets a depth-sensor noise model (sigma ~ z^2, dropout at depth edges
and grazing angles, mm quantisation) so perception sees what a real RGB-D capture looks like.
Cameras follow DESIGN.md: OpenCV axes, `T_world_cam` maps camera to world coordinates.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

TABLE_COLOUR = (0.62, 0.50, 0.38)
GRIPPER_COLOUR = (0.35, 0.36, 0.40)
DEFAULT_DEPTH_SCALE = 1000.0


@dataclass
class Camera:
    """A pinhole camera: intrinsics `K` (3x3) and pose `T_world_cam` (4x4, OpenCV axes)."""

    name: str
    width: int
    height: int
    K: np.ndarray
    T_world_cam: np.ndarray
    depth_scale: float = DEFAULT_DEPTH_SCALE

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, dtype=np.float64).reshape(3, 3)
        self.T_world_cam = np.asarray(self.T_world_cam, dtype=np.float64).reshape(4, 4)
        self.width = int(self.width)
        self.height = int(self.height)

    def to_dict(self) -> dict[str, Any]:
        """The camera as one entry of cameras.json (row-major lists)."""
        return {
            "name": self.name,
            "width": self.width,
            "height": self.height,
            "K": self.K.tolist(),
            "T_world_cam": self.T_world_cam.tolist(),
            "depth_scale": float(self.depth_scale),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Camera:
        """Inverse of `to_dict`."""
        return cls(
            name=str(d["name"]),
            width=int(d["width"]),
            height=int(d["height"]),
            K=np.asarray(d["K"], dtype=np.float64),
            T_world_cam=np.asarray(d["T_world_cam"], dtype=np.float64),
            depth_scale=float(d.get("depth_scale", DEFAULT_DEPTH_SCALE)),
        )

    def project(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (u, v) of world points, and their depth along the optical axis."""
        p = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        T_cam_world = np.linalg.inv(self.T_world_cam)
        pc = p @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
        z = pc[:, 2]
        uv = (pc @ self.K.T)[:, :2] / z[:, None]
        return uv, z


def intrinsics(width: int, height: int, hfov_deg: float) -> np.ndarray:
    """Pinhole K for a horizontal field of view, square pixels, principal point at the centre."""
    fx = 0.5 * width / math.tan(math.radians(hfov_deg) / 2.0)
    return np.array([[fx, 0.0, width / 2.0], [0.0, fx, height / 2.0], [0.0, 0.0, 1.0]])


def look_at(eye: Sequence[float], target: Sequence[float], up: Sequence[float] = (0, 0, 1)):
    """T_world_cam (4x4) for a camera at `eye` with its optical axis (+z) towards `target`.

    The image's y axis points as close to world `-up` as possible (OpenCV: y down).
    """
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    z /= np.linalg.norm(z)
    up = np.asarray(up, dtype=np.float64)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking straight along `up`: pick any horizontal x
        x = np.cross(z, np.array([0.0, 1.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def default_wrist_cameras(
    n: int = 4,
    width: int = 640,
    height: int = 480,
    center: Sequence[float] = (0.0, 0.0, 0.0),
    distance: float = 0.55,
    elevation_deg: float = 55.0,
    hfov_deg: float = 70.0,
    rng: np.random.Generator | None = None,
    jitter: float = 0.0,
) -> list[Camera]:
    """`n` cameras above the table on a ring around `center`, looking down at the workspace.

    They stand where a wrist camera is when a person holds the grippers up before the grasp:
    ~0.45 m above the table, tilted ~55 deg down, spread in azimuth. With `rng` and
    `jitter` > 0 (metres) each pose is perturbed like a hand-held camera: distance and target
    by `jitter` std, azimuth by 100 x `jitter` degrees, elevation by 50 x `jitter` degrees.
    """
    if n < 1 or n > 8:
        raise ValueError(f"default_wrist_cameras: n must be 1..8, got {n}")
    center = np.asarray(center, dtype=np.float64)
    K = intrinsics(width, height, hfov_deg)
    cams = []
    for i in range(n):
        az = math.radians(45.0 + 360.0 * i / n)
        el = math.radians(elevation_deg)
        d = distance
        target = center.copy()
        if rng is not None and jitter > 0:
            az += rng.normal(0.0, math.radians(100.0 * jitter))
            el += rng.normal(0.0, math.radians(50.0 * jitter))
            d += rng.normal(0.0, jitter)
            target = target + np.r_[rng.normal(0.0, jitter, 2), 0.0]
        eye = center + d * np.array(
            [math.cos(az) * math.cos(el), math.sin(az) * math.cos(el), math.sin(el)]
        )
        cams.append(Camera(f"cam{i}", width, height, K.copy(), look_at(eye, target)))
    return cams


@dataclass
class SceneMesh:
    """One object to render: a triangle mesh, its base colour (RGB 0..1) and its role.

    `label` "rope" marks the pixels of the mask; `texture` "wood" gives a grainy table colour,
    "strands" a twisted-rope pattern (needs `ring_size`, the vertices per tube ring).
    """

    vertices: np.ndarray
    faces: np.ndarray
    colour: tuple[float, float, float]
    label: str = "object"
    texture: str = "none"
    ring_size: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_trimesh(cls, mesh: Any, colour, label: str = "object", texture: str = "none"):
        """Wrap a `trimesh.Trimesh` (or anything with `.vertices` and `.faces`)."""
        return cls(np.asarray(mesh.vertices), np.asarray(mesh.faces), tuple(colour), label, texture)


def table_mesh(
    size: Sequence[float] = (1.2, 0.9), thickness: float = 0.03, center=(0.0, 0.0)
) -> SceneMesh:
    """The table: a box whose top face is the plane z = 0."""
    sx, sy = size
    cx, cy = center
    x0, x1, y0, y1, z0, z1 = cx - sx / 2, cx + sx / 2, cy - sy / 2, cy + sy / 2, -thickness, 0.0
    v = np.array(
        [[x, y, z] for z in (z0, z1) for y in (y0, y1) for x in (x0, x1)], dtype=np.float64
    )
    # vertex index = 4*zi + 2*yi + xi; outward-facing triangles
    f = np.array(
        [
            [4, 5, 7], [4, 7, 6],  # top
            [0, 3, 1], [0, 2, 3],  # bottom
            [0, 1, 5], [0, 5, 4],  # y0
            [2, 7, 3], [2, 6, 7],  # y1
            [0, 6, 2], [0, 4, 6],  # x0
            [1, 3, 7], [1, 7, 5],  # x1
        ],
        dtype=np.int64,
    )  # fmt: skip
    return SceneMesh(v, f, TABLE_COLOUR, label="table", texture="wood")


def _frames_along(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tangents and parallel-transported normals/binormals along a polyline (no twist flips).

    The transport is sequential, so it runs on Python floats (a numpy call per point would
    cost more than the arithmetic).
    """
    tang = np.gradient(points, axis=0)
    tang /= np.linalg.norm(tang, axis=1, keepdims=True) + 1e-12
    ref = np.array([0.0, 0.0, 1.0]) if abs(tang[0, 2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    n0 = np.cross(tang[0], ref)
    nx, ny, nz = (n0 / np.linalg.norm(n0)).tolist()
    normals = []
    for tx, ty, tz in tang.tolist():
        d = nx * tx + ny * ty + nz * tz
        ax, ay, az = nx - d * tx, ny - d * ty, nz - d * tz
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        if norm < 1e-9:  # tangent parallel to the carried normal: restart from the reference
            ax, ay, az = np.cross([tx, ty, tz], ref).tolist()
            norm = math.sqrt(ax * ax + ay * ay + az * az) or 1.0
        nx, ny, nz = ax / norm, ay / norm, az / norm
        normals.append((nx, ny, nz))
    normals_arr = np.asarray(normals)
    return tang, normals_arr, np.cross(tang, normals_arr)


def rope_tube_mesh(
    centerline: np.ndarray, radius: float, sides: int = 12, max_seg: float | None = None
):
    """A closed tube (trimesh.Trimesh) of `radius` around a (M,3) centerline, with end caps.

    The centerline is densified so no segment is longer than `max_seg` (default: the radius),
    keeping bends round. Vertex ring i*sides..(i+1)*sides belongs to centerline sample i.
    """
    import trimesh

    pts = np.asarray(centerline, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2:
        raise ValueError(f"rope_tube_mesh: centerline must be (M>=2, 3), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("rope_tube_mesh: centerline contains NaN or inf")
    pts = densify_polyline(pts, max_seg if max_seg is not None else max(radius, 1e-4))
    _, nrm, bin_ = _frames_along(pts)
    ang = np.linspace(0.0, 2.0 * np.pi, sides, endpoint=False)
    ring = np.cos(ang)[None, :, None] * nrm[:, None, :] + np.sin(ang)[None, :, None] * bin_[:, None]
    verts = (pts[:, None, :] + radius * ring).reshape(-1, 3)
    m = len(pts)
    i = np.arange(m - 1)[:, None] * sides
    j = np.arange(sides)[None, :]
    a, b = i + j, i + (j + 1) % sides
    c, d = a + sides, b + sides
    faces = np.concatenate(
        [np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)]
    )
    c0, c1 = len(verts), len(verts) + 1
    verts = np.vstack([verts, pts[0], pts[-1]])
    cap0 = np.stack([np.full(sides, c0), (j[0] + 1) % sides, j[0]], -1)
    last = (m - 1) * sides
    cap1 = np.stack([np.full(sides, c1), last + j[0], last + (j[0] + 1) % sides], -1)
    faces = np.vstack([faces, cap0, cap1])
    return trimesh.Trimesh(verts, faces, process=False)


def densify_polyline(points: np.ndarray, max_seg: float) -> np.ndarray:
    """Insert points so no segment of the polyline is longer than `max_seg`."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    reps = np.maximum(1, np.ceil(seg / max_seg).astype(int))
    k = np.repeat(np.arange(len(seg)), reps)  # segment of each new point
    first = np.cumsum(reps) - reps
    t = (np.arange(len(k)) - first[k] + 1) / reps[k]
    new = points[k] + t[:, None] * (points[k + 1] - points[k])
    return np.vstack([points[:1], new])


def rope_scene_mesh(centerline: np.ndarray, radius: float, colour, sides: int = 12) -> SceneMesh:
    """The rope as a SceneMesh (label "rope", twisted-strand texture)."""
    tube = rope_tube_mesh(centerline, radius, sides=sides)
    return SceneMesh(
        np.asarray(tube.vertices),
        np.asarray(tube.faces),
        tuple(colour),
        label="rope",
        texture="strands",
        ring_size=sides,
    )


@functools.lru_cache(maxsize=16)
def _pixel_dirs(width: int, height: int, k_bytes: bytes) -> np.ndarray:
    """Camera-frame ray directions (H*W, 3) through pixel centres, z component exactly 1.

    OpenCV convention, as fusion reads it: pixel (row i, column j) is centred on image
    coordinates (j, i), not (j + 0.5, i + 0.5).
    """
    K = np.frombuffer(k_bytes, dtype=np.float64).reshape(3, 3)
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    pix = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3)
    d = pix @ np.linalg.inv(K).T
    d[:, 2] = 1.0
    return d


def _camera_rays(cam: Camera) -> tuple[np.ndarray, np.ndarray]:
    """World-space ray origins/directions through pixel centres; directions have camera z = 1."""
    d_cam = _pixel_dirs(cam.width, cam.height, np.ascontiguousarray(cam.K).tobytes())
    R, t = cam.T_world_cam[:3, :3], cam.T_world_cam[:3, 3]
    d_world = d_cam @ R.T
    return np.broadcast_to(t, d_world.shape), d_world


def _value_noise(xy: np.ndarray, scale: float, seed: int) -> np.ndarray:
    """Smooth pseudo-random field in [0,1] on world xy (same value from every camera)."""
    g = xy / scale
    i0 = np.floor(g).astype(np.int64)
    f = g - i0
    f = f * f * (3 - 2 * f)

    def h(ix, iy):
        k = (ix * 374761393 + iy * 668265263 + seed * 2654435761) & 0xFFFFFFFF
        k = ((k ^ (k >> 13)) * 1274126177) & 0xFFFFFFFF
        return (k & 0xFFFF) / 65535.0

    x0, y0 = i0[:, 0], i0[:, 1]
    a, b = h(x0, y0), h(x0 + 1, y0)
    c, d = h(x0, y0 + 1), h(x0 + 1, y0 + 1)
    return (a * (1 - f[:, 0]) + b * f[:, 0]) * (1 - f[:, 1]) + (
        c * (1 - f[:, 0]) + d * f[:, 0]
    ) * f[:, 1]


WOOD_RES = 0.002  # [m] texel size of the table texture
WOOD_EXTENT = 0.65  # [m] the texture covers [-extent, extent]^2 and repeats beyond


@functools.cache
def _wood_texture() -> np.ndarray:
    """Shading factor of the table top (a grainy wood-like pattern), one value per texel."""
    n = int(round(2 * WOOD_EXTENT / WOOD_RES))
    g = (np.arange(n) + 0.5) * WOOD_RES - WOOD_EXTENT
    xy = np.stack(np.meshgrid(g, g, indexing="xy"), -1).reshape(-1, 2)
    grain = 0.5 + 0.5 * np.sin(xy[:, 0] * 90.0 + 6.0 * _value_noise(xy, 0.05, 1))
    blotch = _value_noise(xy, 0.12, 2)
    fine = _value_noise(xy, 0.006, 3)
    return (0.80 + 0.12 * grain + 0.12 * blotch + 0.08 * fine).reshape(n, n).astype(np.float32)


def _wood_lookup(xy: np.ndarray) -> np.ndarray:
    """Table texture at world points (K,2): the same value whichever camera looks."""
    tex = _wood_texture()
    n = tex.shape[0]
    ij = np.floor((xy + WOOD_EXTENT) / WOOD_RES).astype(np.int64) % n
    return tex[ij[:, 1], ij[:, 0]].astype(np.float64)


def _texture(mesh: SceneMesh, hit: np.ndarray, prim: np.ndarray, uvs: np.ndarray) -> np.ndarray:
    """Per-hit brightness factor (K,) of a mesh's procedural texture (1 where it has none)."""
    if mesh.texture == "wood":
        return _wood_lookup(hit[:, :2])
    if mesh.texture == "strands" and mesh.ring_size > 0:
        # tube quads are two triangles; recover ring index (along) and side index (around)
        sides = mesh.ring_size
        n_body = 2 * sides * (len(mesh.vertices) - 2) // sides - 2 * sides
        body = prim < n_body
        q = np.where(prim < n_body // 2, prim, prim - n_body // 2)
        along = (q // sides).astype(np.float64) + uvs[:, 0]
        around = (q % sides).astype(np.float64) + uvs[:, 1]
        phase = 2 * np.pi * (around / sides * 3.0 + along * 0.35)
        return np.where(body, 0.86 + 0.14 * np.cos(phase), 1.0)
    return np.ones(len(hit))


def _as_scene_mesh(obj: Any) -> SceneMesh:
    """A SceneMesh as is; a trimesh.Trimesh (or anything with vertices/faces) wrapped, taking
    `metadata["label"]` and the face colour when it has them (grey otherwise)."""
    if isinstance(obj, SceneMesh):
        return obj
    if not (hasattr(obj, "vertices") and hasattr(obj, "faces")):
        raise TypeError(f"render_views: cannot render a {type(obj).__name__} (need a mesh)")
    label = str(getattr(obj, "metadata", {}).get("label", "object"))
    colour = (0.5, 0.5, 0.5)
    fc = getattr(getattr(obj, "visual", None), "face_colors", None)
    if fc is not None and len(fc):
        colour = tuple(float(c) / 255.0 for c in np.asarray(fc)[0, :3])
    return SceneMesh.from_trimesh(obj, colour, label=label)


def render_views(
    scene_meshes: Iterable[SceneMesh],
    cameras: Sequence[Camera],
    rng: np.random.Generator | None = None,
    noise: bool = True,
    light_dir: Sequence[float] = (0.3, -0.4, 1.0),
    max_range: float = 3.0,
    rgb_only: bool = False,
    depth_rng: np.random.Generator | None = None,
) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Ray-cast each camera: {cam name: (rgb (H,W,3) uint8, depth (H,W) float32 m, mask bool)}.

    Depth is along the optical axis, 0 where there is no measurement. With `noise`, depth gets
    axial noise sigma = 0.4 mm + 1.5 mm * z^2, dropout at depth discontinuities, grazing angles
    and at random, and mm quantisation; RGB gets sensor noise and a slight blur. The mask is the
    exact rope silhouette (what a good segmenter would give). `rgb_only` skips the depth model.
    `depth_rng` draws the depth noise apart from the RGB noise (default: `rng` for both).
    """
    import open3d as o3d

    meshes = [_as_scene_mesh(m) for m in scene_meshes]
    if rng is None:
        rng = np.random.default_rng(0)
    scene = o3d.t.geometry.RaycastingScene()
    ids = []
    for m in meshes:
        v = o3d.core.Tensor(np.ascontiguousarray(m.vertices, dtype=np.float32))
        f = o3d.core.Tensor(np.ascontiguousarray(m.faces, dtype=np.uint32))
        ids.append(scene.add_triangles(v, f))
    palette = np.zeros((max(ids, default=0) + 1, 3))
    is_rope = np.zeros(len(palette), dtype=bool)
    for m, g in zip(meshes, ids, strict=True):
        palette[g] = m.colour
        is_rope[g] = m.label == "rope"
    light = np.asarray(light_dir, dtype=np.float64)
    light /= np.linalg.norm(light)
    out: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    # one ray-cast call for all cameras (better use of open3d's threads)
    all_rays = [_camera_rays(cam) for cam in cameras]
    rays = np.concatenate([np.concatenate([o, d], axis=1) for o, d in all_rays]).astype(np.float32)
    cast = {k: v.numpy() for k, v in scene.cast_rays(o3d.core.Tensor(rays)).items()}
    offset = 0
    for cam, (origins, dirs) in zip(cameras, all_rays, strict=True):
        n_px = len(dirs)
        res = {k: v[offset : offset + n_px] for k, v in cast.items()}
        offset += n_px
        t = res["t_hit"]
        gid = res["geometry_ids"]
        valid = np.isfinite(t) & (gid != scene.INVALID_ID)
        idx = np.flatnonzero(valid)
        # shade only the pixels that hit something
        tv = t[idx].astype(np.float64)
        dv = dirs[idx]
        hit = origins[idx] + dv * tv[:, None]
        view = dv / np.linalg.norm(dv, axis=1, keepdims=True)
        nrm = res["primitive_normals"][idx].astype(np.float64)
        facing = np.einsum("ij,ij->i", nrm, view)
        nrm[facing > 0] *= -1.0  # face the normal towards the camera (either winding)
        cos_v = np.abs(facing)
        lambert = np.clip(nrm @ light, 0.0, 1.0)
        spec = np.clip(cos_v, 0, 1) ** 20 * 0.06
        gv = gid[idx]
        prim = res["primitive_ids"][idx]
        uvs = res["primitive_uvs"][idx]
        # base colour per hit from its mesh, times the textured meshes' pattern
        alb = palette[gv]
        for m, g in zip(meshes, ids, strict=True):
            if m.texture == "none":
                continue
            sel = np.flatnonzero(gv == g)
            if len(sel):
                alb[sel] *= _texture(m, hit[sel], prim[sel], uvs[sel].astype(np.float64))[:, None]
        colour = np.empty((len(t), 3))
        colour[:] = (0.18, 0.19, 0.21)  # background (floor far below)
        colour[idx] = alb * (0.35 + 0.65 * lambert)[:, None] + spec[:, None]
        rope_hit = is_rope[gv]
        rope_mask = np.zeros(len(t), dtype=bool)
        rope_mask[idx[rope_hit]] = True
        cos_view = np.zeros(len(t))
        cos_view[idx] = cos_v
        H, W = cam.height, cam.width
        rgb = colour.reshape(H, W, 3)
        import cv2

        if noise:
            rgb = cv2.GaussianBlur(rgb.astype(np.float32), (3, 3), 0.6)
            rgb += np.float32(0.012) * rng.standard_normal(rgb.shape, dtype=np.float32)
        # x255, round and saturate to uint8 in one pass (values are >= 0: |x| is x)
        rgb8 = cv2.convertScaleAbs(np.asarray(rgb, dtype=np.float32), alpha=255.0)
        depth = np.where(valid, t, 0.0).astype(np.float64)  # dir z = 1: t is the depth
        depth[depth > max_range] = 0.0
        depth = depth.reshape(H, W)
        if noise and not rgb_only:
            noise_rng = rng if depth_rng is None else depth_rng
            depth = _depth_noise(depth, cos_view.reshape(H, W), noise_rng, cam.depth_scale)
        out[cam.name] = (rgb8, depth.astype(np.float32), rope_mask.reshape(H, W))
    return out


def _depth_noise(
    depth: np.ndarray, cos_view: np.ndarray, rng: np.random.Generator, depth_scale: float
) -> np.ndarray:
    """Depth-sensor model: axial noise ~ z^2, edge/grazing/random dropout, quantisation."""
    import cv2

    valid = depth > 0
    z = depth.copy()
    sigma = 0.0004 + 0.0015 * z**2
    z = z + rng.normal(0.0, 1.0, z.shape) * sigma
    # discontinuities: depth jump to a 4-neighbour bigger than 8 mm or 1% of depth
    pad = np.pad(depth, 1, mode="edge")
    jump = np.zeros_like(depth)
    for dy, dx in ((0, 1), (2, 1), (1, 0), (1, 2)):
        jump = np.maximum(
            jump, np.abs(pad[dy : dy + depth.shape[0], dx : dx + depth.shape[1]] - depth)
        )
    edge = (jump > np.maximum(0.008, 0.01 * depth)) | (
        valid != cv2.erode(valid.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    )
    edge = cv2.dilate(edge.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    drop = edge & (rng.random(z.shape) < 0.6)
    drop |= (cos_view < 0.12) & (rng.random(z.shape) < 0.8)
    drop |= rng.random(z.shape) < 0.003
    z[drop | ~valid] = 0.0
    z = np.round(z * depth_scale) / depth_scale
    z[z < 0] = 0.0
    return z


def pose_to_matrix(pose7: np.ndarray) -> np.ndarray:
    """4x4 transform from `[x, y, z, qx, qy, qz, qw]` (xyzw quaternion)."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(np.asarray(pose7[3:7], dtype=np.float64)).as_matrix()
    T[:3, 3] = pose7[:3]
    return T


def camera_infos(cameras: Sequence[Camera]):
    """The cameras as core.data.snapshot.CameraInfo (what the snapshot files hold)."""
    from core.data.snapshot import CameraInfo

    return [
        CameraInfo(c.name, c.width, c.height, c.K.copy(), c.T_world_cam.copy(), c.depth_scale)
        for c in cameras
    ]


def snapshot_views(
    centerline: np.ndarray,
    radius: float,
    colour: Sequence[float],
    cameras: Sequence[Camera],
    rng: np.random.Generator | None = None,
    extra_meshes: Iterable[SceneMesh] = (),
    table: SceneMesh | None = None,
    with_mask: bool = True,
) -> dict[str, Any]:
    """Render table + rope (+ `extra_meshes`, e.g. grippers) from every camera, with noise.

    Returns {"cameras": [CameraInfo], "rgb": {cam: img}, "depth_m": {...}, "mask": {...}|None},
    the form `core.data.snapshot.write_snapshot` and `Dataset.add_demo(snapshot=...)` take.
    """
    scene = [
        table if table is not None else table_mesh(),
        rope_scene_mesh(centerline, radius, colour),
        *extra_meshes,
    ]
    views = render_views(scene, cameras, rng=rng, noise=True)
    return {
        "cameras": camera_infos(cameras),
        "rgb": {name: v[0] for name, v in views.items()},
        "depth_m": {name: v[1] for name, v in views.items()},
        "mask": {name: v[2] for name, v in views.items()} if with_mask else None,
    }


def render_snapshot(
    directory: str | Path,
    centerline: np.ndarray,
    radius: float,
    colour: Sequence[float],
    cameras: Sequence[Camera],
    rng: np.random.Generator | None = None,
    extra_meshes: Iterable[SceneMesh] = (),
    table: SceneMesh | None = None,
    write_mask: bool = True,
) -> Path:
    """Render a rope scene (see `snapshot_views`) and write it as a DESIGN.md snapshot folder.

    Depth is written as 16-bit PNG in units of 1/depth_scale metres; returns the folder.
    """
    from core.data.snapshot import write_snapshot

    v = snapshot_views(centerline, radius, colour, cameras, rng, extra_meshes, table, write_mask)
    write_snapshot(Path(directory), v["cameras"], v["rgb"], v["depth_m"], v["mask"])
    return Path(directory)
