"""Wrist-camera agreement: the twin's rope projected into a calibrated camera vs the rope seen.

Projection: the rope is a tube of radius r along its particles, so its image is the union of
the segments' images widened by the projected radius f r / z; the grippers (core.sim's boxes)
hide the rope pixels where a pixel ray meets a box before the rope. Segmentation, without weights:
a colour model learnt from the demo's snapshot (the perceived rope's pixels vs the rest)
labels each wrist pixel rope when its chromaticity is nearest the rope's. Agreement per frame:
IoU and the symmetric chamfer distance [px] between the two masks.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

NEAR = 0.01  # [m] near clipping distance of the projection
BACKGROUND_CLUSTERS = 6


@dataclass(frozen=True)
class PinholeView:
    """Where a camera is for one frame: intrinsics, size and its world pose (camera -> world)."""

    K: np.ndarray
    T_world_cam: np.ndarray
    width: int
    height: int

    @classmethod
    def of(cls, camera) -> PinholeView:
        """From anything with K, T_world_cam, width, height (e.g. a snapshot CameraInfo)."""
        return cls(
            np.asarray(camera.K, float), np.asarray(camera.T_world_cam, float),
            int(camera.width), int(camera.height),
        )  # fmt: skip

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) in camera coordinates (OpenCV axes)."""
        R, t = self.T_world_cam[:3, :3], self.T_world_cam[:3, 3]
        return (np.asarray(points, dtype=np.float64) - t) @ R


def _world_boxes(gripper_poses: np.ndarray, openness: np.ndarray) -> list[tuple]:
    """Every gripper box as (T_world_box 4x4, half extents) for poses (G, 7) and openness (G,)."""
    from scipy.spatial.transform import Rotation

    from core.sim.gripper import gripper_boxes

    out = []
    for pose, opn in zip(np.asarray(gripper_poses), np.asarray(openness), strict=True):
        R = Rotation.from_quat(pose[3:7]).as_matrix()
        for centre, extents in gripper_boxes(float(opn)):
            B = np.eye(4)
            B[:3, :3], B[:3, 3] = R, R @ centre + pose[:3]
            out.append((B, 0.5 * np.asarray(extents)))
    return out


_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)


def _box_entry_depth(pix: np.ndarray, view: PinholeView, boxes: list[tuple]) -> np.ndarray:
    """Camera depth where the ray through each pixel (M, 2 integer u, v) first enters one of
    the boxes (slab test); inf where it misses them all. Pixels outside a box's image are
    skipped without a test."""
    T_cam_world = np.linalg.inv(view.T_world_cam)
    f, c = np.diag(view.K)[:2], view.K[:2, 2]
    rays = np.column_stack([(pix - c) / f, np.ones(len(pix))])  # OpenCV: centres at (u, v)
    best = np.full(len(pix), np.inf)
    for B, half in boxes:
        T = T_cam_world @ B
        R, t = T[:3, :3], T[:3, 3]
        corners = (_CORNERS * half) @ R.T + t
        if (corners[:, 2] <= NEAR).all():
            continue
        sel = np.arange(len(pix))
        if (corners[:, 2] > NEAR).all():  # in front: only pixels inside its image's bbox
            uv = corners[:, :2] / corners[:, 2:] * f + c
            lo, hi = uv.min(axis=0) - 1, uv.max(axis=0) + 1
            sel = np.flatnonzero(((pix >= lo) & (pix <= hi)).all(axis=1))
            if not len(sel):
                continue
        d = rays[sel] @ R  # ray directions in box axes
        o = -t @ R  # camera origin in box axes
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (-half - o) / d, (half - o) / d
        lo_t = np.max(np.where(np.isnan(t1), -np.inf, np.minimum(t1, t2)), axis=1)
        hi_t = np.min(np.where(np.isnan(t1), np.inf, np.maximum(t1, t2)), axis=1)
        hit = hi_t >= np.maximum(lo_t, NEAR)
        best[sel] = np.where(hit, np.minimum(best[sel], np.maximum(lo_t, NEAR)), best[sel])
    return best


def rope_depth(view: PinholeView, particles: np.ndarray, radius: float) -> np.ndarray:
    """(H, W) depth [m] of the rope tube seen by `view` (inf where it is not): pixel centres
    within the projected radius f r / z of a segment's image; the nearest segment wins.

    All segments at once: each contributes the pixels of its image's bounding box.
    """
    h, w = view.height, view.width
    f = np.diag(view.K)[:2]
    c = view.K[:2, 2]
    pc = view.to_camera(particles)
    p, q = pc[:-1].copy(), pc[1:].copy()
    p, q = p[(p[:, 2] > NEAR) | (q[:, 2] > NEAR)], q[(p[:, 2] > NEAR) | (q[:, 2] > NEAR)]
    for a, b in ((p, q), (q, p)):  # cut segments where they pass behind the near plane
        cut = a[:, 2] <= NEAR
        u = (NEAR - a[cut, 2]) / (b[cut, 2] - a[cut, 2])
        a[cut] += u[:, None] * (b[cut] - a[cut])
    depth = np.full(h * w, np.inf)
    if not len(p):
        return depth.reshape(h, w)
    a2 = p[:, :2] / p[:, 2:] * f + c
    b2 = q[:, :2] / q[:, 2:] * f + c
    ra, rb = f[0] * radius / p[:, 2], f[0] * radius / q[:, 2]
    lo = np.floor(np.minimum(a2 - ra[:, None], b2 - rb[:, None]))
    hi = np.ceil(np.maximum(a2 + ra[:, None], b2 + rb[:, None]))
    lo = np.clip(lo, 0, [w - 1, h - 1]).astype(np.int64)
    hi = np.clip(hi, 0, [w - 1, h - 1]).astype(np.int64)
    size = hi - lo + 1
    count = size[:, 0] * size[:, 1]
    seg = np.repeat(np.arange(len(p)), count)
    local = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    x = lo[seg, 0] + local % size[seg, 0]
    y = lo[seg, 1] + local // size[seg, 0]
    ab = (b2 - a2)[seg]
    ax, ay = x - a2[seg, 0], y - a2[seg, 1]  # pixel (x, y) is centred on (x, y), as in OpenCV
    u = np.clip((ax * ab[:, 0] + ay * ab[:, 1]) / np.maximum((ab * ab).sum(1), 1e-12), 0, 1)
    dist = np.hypot(ax - u * ab[:, 0], ay - u * ab[:, 1])
    inside = dist <= ra[seg] + u * (rb[seg] - ra[seg])
    z = p[seg, 2] + u * (q[seg, 2] - p[seg, 2])
    np.minimum.at(depth, (y * w + x)[inside], z[inside])
    return depth.reshape(h, w)


def project_rope(
    view: PinholeView,
    particles: np.ndarray,
    radius: float,
    gripper_poses: np.ndarray | None = None,
    openness: np.ndarray | None = None,
    gripper_mask: bool = False,
) -> tuple[np.ndarray, np.ndarray | None]:
    """(H, W) bool rope mask of a rope (N, 3) seen by `view`, hidden where grippers (G, 7 poses,
    G openness) are in front of it; with `gripper_mask`, also the grippers' own mask."""
    h, w = view.height, view.width
    depth = rope_depth(view, particles, radius)
    rope = np.isfinite(depth)
    if gripper_poses is None:
        return rope, None
    boxes = _world_boxes(gripper_poses, openness)
    if gripper_mask:
        vv, uu = np.mgrid[0:h, 0:w]
        pix = np.stack([uu.ravel(), vv.ravel()], axis=1)
    else:
        pix = np.argwhere(rope)[:, ::-1]
    zbox = np.full((h, w), np.inf)
    zbox[pix[:, 1], pix[:, 0]] = _box_entry_depth(pix, view, boxes)
    rope &= ~(zbox < depth)
    return rope, ((np.isfinite(zbox) & ~rope) if gripper_mask else None)


# ------------------------------------------------------------------------- segmentation


def chroma(rgb: np.ndarray) -> np.ndarray:
    """Shading-robust colour features of RGB (..., 3) in [0, 1]: (r, g) chromaticity and a
    damped brightness."""
    s = rgb.sum(axis=-1, keepdims=True) + 1e-3
    return np.concatenate([rgb[..., :2] / s, 0.25 * s / 3.0], axis=-1)


LUT_BITS = 6  # colour table resolution per channel (64 levels: 4/255 steps)


@dataclass(frozen=True)
class ColourModel:
    """Rope colour (its median feature) and background colour clusters, in `chroma` space."""

    rope: np.ndarray  # (3,)
    background: np.ndarray  # (K, 3)

    def to_dict(self) -> dict[str, list]:
        return {"rope": self.rope.tolist(), "background": self.background.tolist()}

    def is_rope(self, rgb01: np.ndarray) -> np.ndarray:
        """Whether colours (..., 3 in [0, 1]) are nearer the rope's than every background's."""
        f = chroma(np.asarray(rgb01, dtype=np.float32))
        d_rope = np.linalg.norm(f - self.rope, axis=-1)
        d_back = np.min(np.linalg.norm(f[..., None, :] - self.background, axis=-1), axis=-1)
        return d_rope < d_back

    @functools.cached_property
    def table(self) -> np.ndarray:
        """`is_rope` of every colour at LUT_BITS per channel, flat (2 ** (3 LUT_BITS),) bool:
        segmenting a frame is then one lookup per pixel."""
        n = 1 << LUT_BITS
        levels = (np.arange(n, dtype=np.float32) + 0.5) / n
        grid = np.stack(np.meshgrid(levels, levels, levels, indexing="ij"), axis=-1)
        return self.is_rope(grid.reshape(-1, 3))


def learn_colour_model(
    images: Sequence[np.ndarray],
    rope_masks: Sequence[np.ndarray],
    rope_colours: np.ndarray | None = None,
) -> ColourModel:
    """A ColourModel from RGB images (uint8) and their rope masks (well outside them is
    background): the rope's median feature and k-means clusters of the background (table,
    grippers, ...). `rope_colours` (P, 3 in [0, 1]), e.g. a segmented cloud's, replace the
    pixels inside the masks as the rope's samples."""
    import cv2

    rope, back = [], []
    for img, m in zip(images, rope_masks, strict=True):
        f = chroma(np.asarray(img, dtype=np.float32) / 255.0)
        inner = cv2.erode(m.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        outer = ~cv2.dilate(m.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
        rope.append(f[inner if inner.sum() >= 20 else m])
        back.append(f[outer][::7])
    if rope_colours is not None:
        rope = [chroma(np.asarray(rope_colours, dtype=np.float32))]
    rope_f, back_f = np.concatenate(rope), np.concatenate(back).astype(np.float32)
    if len(rope_f) < 20 or len(back_f) < BACKGROUND_CLUSTERS:
        raise ValueError("too few rope or background pixels to learn the rope's colour")
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-4)
    cv2.setRNGSeed(0)
    _, _, centres = cv2.kmeans(back_f, BACKGROUND_CLUSTERS, None, crit, 3, cv2.KMEANS_PP_CENTERS)
    return ColourModel(np.median(rope_f, axis=0), centres.astype(np.float64))


def point_mask(view: PinholeView, points: np.ndarray) -> np.ndarray:
    """(H, W) bool: the pixels that world points (P, 3) in front of the camera fall on."""
    pc = view.to_camera(points)
    pc = pc[pc[:, 2] > NEAR]
    uv = np.rint(pc[:, :2] / pc[:, 2:] * np.diag(view.K)[:2] + view.K[:2, 2]).astype(int)
    ok = (uv[:, 0] >= 0) & (uv[:, 0] < view.width) & (uv[:, 1] >= 0) & (uv[:, 1] < view.height)
    mask = np.zeros((view.height, view.width), dtype=bool)
    mask[uv[ok, 1], uv[ok, 0]] = True
    return mask


def segment_rope(rgb: np.ndarray, model: ColourModel) -> np.ndarray:
    """(H, W) bool: pixels whose colour is nearer the rope's than every background cluster
    (through the model's colour table), cleaned of isolated pixels by a 3x3 median."""
    import cv2

    q = np.asarray(rgb, dtype=np.uint8) >> (8 - LUT_BITS)
    index = (q[..., 0].astype(np.int32) << (2 * LUT_BITS)) | (
        q[..., 1].astype(np.int32) << LUT_BITS
    )
    mask = model.table[index | q[..., 2]].astype(np.uint8)
    return cv2.medianBlur(mask, 3).astype(bool)


# ------------------------------------------------------------------------------ measures


def mask_iou(a: np.ndarray, b: np.ndarray) -> float | None:
    """Intersection over union of two masks; None when both are empty (nothing to compare)."""
    union = np.logical_or(a, b).sum()
    return None if union == 0 else float(np.logical_and(a, b).sum() / union)


def chamfer_px(a: np.ndarray, b: np.ndarray) -> float | None:
    """Symmetric chamfer distance [px]: the mean distance from each pixel of one mask to the
    nearest pixel of the other, averaged both ways; None when either mask is empty."""
    import cv2

    if not a.any() or not b.any():
        return None
    to_b = cv2.distanceTransform((~b).astype(np.uint8), cv2.DIST_L2, 5)
    to_a = cv2.distanceTransform((~a).astype(np.uint8), cv2.DIST_L2, 5)
    return float(0.5 * (to_b[a].mean() + to_a[b].mean()))
