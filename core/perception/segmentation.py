"""Segmentation stage, pluggable: which pixels of each view are rope.

- `PlaneSegmenter` (default, no weights): pixels standing off the fitted table plane, refined
  by colour (the rope's colour is learnt from the points clearly above the table).
- `MaskSegmenter`: the snapshot's own `<cam>/mask.png` (e.g. made by SAM2 elsewhere).
- `Sam2Segmenter`: SAM2 from a local checkpoint, prompted with the plane segmenter's points.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

from core.perception.errors import PerceptionError
from core.perception.fusion import Plane, View

SEGMENTERS = ("auto", "plane", "mask", "sam2")
_K32 = np.array([1e-3, 0.25, 3.0], np.float32)  # colour-feature constants, per precision
_K64 = np.array([1e-3, 0.25, 3.0], np.float64)


@njit(cache=True, nogil=True, inline="always")
def _chroma(r, g, b, k):
    """Shading-robust colour features of a pixel (r, g, b in 0-1): chromaticity (r, g) and a
    damped brightness; k: the constants (_K32 or _K64) in the precision wanted."""
    s = r + g + b + k[0]
    return r / s, g / s, k[1] * s / k[2]


_TILE = 8  # px: the fine scan covers the tiles around where the coarse grid saw rope


@njit(cache=True, nogil=True)
def _coarse_scan(depth, rgb, row, col, off, h_max, h_table, h_rope):
    """The 4 px grid of a view: which `_TILE` tiles hold a point clearly off the table
    (between h_rope and h_max), and colour samples (`_chroma`, float32) of the table: every
    4th grid pixel within `h_table` of the plane."""
    H, W = depth.shape
    rope = np.zeros((H // _TILE + 1, W // _TILE + 1), np.bool_)
    tab = np.empty(((H // 4 + 1) * (W // 4 + 1) // 4 + 1, 3), np.float32)
    n_t = seen_t = 0
    f = np.float32(255.0)
    for y in range(0, H, 4):
        ry = row[y]
        for x in range(0, W, 4):
            if depth[y, x] <= 0:
                continue
            h = depth[y, x] * (ry + col[x]) + off
            if h > h_rope and h < h_max:
                rope[y // _TILE, x // _TILE] = True
            if abs(h) < h_table:
                if seen_t % 4 == 0:
                    r, g, b = rgb[y, x, 0], rgb[y, x, 1], rgb[y, x, 2]
                    c = _chroma(np.float32(r) / f, np.float32(g) / f, np.float32(b) / f, _K32)
                    tab[n_t, 0], tab[n_t, 1], tab[n_t, 2] = c
                    n_t += 1
                seen_t += 1
    return rope, tab[:n_t].copy()


@njit(cache=True, nogil=True)
def _scan_view(depth, rgb, row, col, off, h_low, h_max, h_table, h_rope):
    """A view's candidate rope pixels: those standing between `h_low` and `h_max` off the
    table (flat indices, heights), searched only in the tiles next to where the 4 px grid saw
    the rope (a few % of the image; what the grid misses is smaller than 4 px, a speck), and
    colour samples (`_chroma`) of the table (float32, `_coarse_scan`) and of the rope (a 2 px
    grid, between h_rope and h_max; float64)."""
    H, W = depth.shape
    seen, tab = _coarse_scan(depth, rgb, row, col, off, h_max, h_table, h_rope)
    th, tw = seen.shape
    near = np.zeros((th, tw), np.bool_)  # the tiles next to one that saw rope
    for ty in range(th):
        for tx in range(tw):
            if seen[ty, tx]:
                near[max(ty - 1, 0) : ty + 2, max(tx - 1, 0) : tx + 2] = True
    idx = np.empty(H * W, np.int64)
    hgt = np.empty(H * W, np.float32)
    rope = np.empty(((H // 2 + 1) * (W // 2 + 1), 3), np.float64)
    n = n_r = 0
    for ty in range(th):
        for tx in range(tw):
            if not near[ty, tx]:
                continue
            for y in range(ty * _TILE, min((ty + 1) * _TILE, H)):
                ry = row[y]
                for x in range(tx * _TILE, min((tx + 1) * _TILE, W)):
                    if depth[y, x] <= 0:
                        continue
                    h = depth[y, x] * (ry + col[x]) + off
                    if h > h_low and h < h_max:
                        idx[n] = y * W + x
                        hgt[n] = h
                        n += 1
                    if y % 2 or x % 2 or not (h > h_rope and h < h_max):
                        continue
                    r, g, b = rgb[y, x, 0] / 255.0, rgb[y, x, 1] / 255.0, rgb[y, x, 2] / 255.0
                    rope[n_r, 0], rope[n_r, 1], rope[n_r, 2] = _chroma(r, g, b, _K64)
                    n_r += 1
    return idx[:n].copy(), hgt[:n].copy(), tab, rope[:n_r].copy()


@njit(cache=True, nogil=True)
def _colour_test(idx, hgt, rgb, h_min, t_med, r_med, shape):
    """Rope mask from the candidates of `_scan_view`: closer in colour to the rope than to the
    table and above `h_min`, or much closer whatever the height."""
    out = np.zeros(shape[0] * shape[1], np.bool_)
    f = np.float32(255.0)
    for j in range(len(idx)):
        i = idx[j]
        r, g, b = np.float32(rgb[i, 0]) / f, np.float32(rgb[i, 1]) / f, np.float32(rgb[i, 2]) / f
        f0, f1, f2 = _chroma(r, g, b, _K32)
        d_t = (f0 - t_med[0]) ** 2 + (f1 - t_med[1]) ** 2 + (f2 - t_med[2]) ** 2
        d_r = (f0 - r_med[0]) ** 2 + (f1 - r_med[1]) ** 2 + (f2 - r_med[2]) ** 2
        out[i] = (hgt[j] > h_min and d_r < d_t) or d_r < 0.25 * d_t
    return out.reshape(shape)


@dataclass
class PlaneSegmenter:
    """Rope = pixels between `h_min` and `h_max` above the table, refined by colour."""

    h_min: float | None = None  # default: max(3 x plane noise, 1.5 mm)
    h_max: float = 0.10
    use_colour: bool = True
    name: str = "plane"
    warnings: list[str] = field(default_factory=list)

    def segment(self, snap, views: list[View], plane: Plane) -> dict[str, np.ndarray]:
        h_min = self.h_min if self.h_min is not None else max(3.0 * plane.noise, 0.0015)
        if not self.use_colour:
            return self._by_height(views, plane, h_min)
        # colour models: table from points on the plane, rope from points clearly above it
        scans = []
        for v in views:
            row, col, off = v.height_terms(plane.normal, plane.d)
            scans.append(
                _scan_view(
                    v.depth,
                    v.rgb,
                    row,
                    col,
                    off,
                    np.float32(2.0 * plane.noise),
                    np.float32(self.h_max),
                    np.float32(1.5 * plane.noise),
                    np.float32(2 * h_min),
                )
            )
        tab_c = np.concatenate([sc[2] for sc in scans])
        rope_c = np.concatenate([sc[3] for sc in scans])
        if len(tab_c) < 50 or len(rope_c) < 50:
            return self._by_height(views, plane, h_min)
        # per feature, on contiguous columns (the same medians as along axis 0, faster)
        t_med = np.array([np.median(c) for c in tab_c.T.copy()], tab_c.dtype)
        r_med = np.array([np.median(c) for c in rope_c.T.copy()], rope_c.dtype)
        t_spread = np.median(np.linalg.norm(tab_c - t_med, axis=1)) + 1e-4
        sep = float(np.linalg.norm(t_med - r_med))
        if sep < 3.0 * t_spread:
            self.warnings.append(
                f"rope colour is close to the table colour (separation {sep / t_spread:.1f} x "
                "table spread): segmented by height only"
            )
            return self._by_height(views, plane, h_min)
        out = {}
        for v, (idx, hgt, _, _) in zip(views, scans, strict=True):
            rgb = v.rgb.reshape(-1, 3)
            t64, r64 = t_med.astype(np.float64), r_med.astype(np.float64)
            out[v.name] = _colour_test(idx, hgt, rgb, np.float32(h_min), t64, r64, v.depth.shape)
        return out

    def _by_height(self, views: list[View], plane: Plane, h_min: float) -> dict[str, np.ndarray]:
        """Rope = pixels between h_min and h_max off the table, whatever their colour."""
        out = {}
        for v in views:
            h = v.heights(plane.normal, plane.d)
            out[v.name] = (h > h_min) & (h < self.h_max)
        return out


@dataclass
class MaskSegmenter:
    """Rope = the snapshot's mask.png pixels that stand off the table (drops silhouette bleed)."""

    name: str = "mask"
    warnings: list[str] = field(default_factory=list)

    def segment(self, snap, views: list[View], plane: Plane) -> dict[str, np.ndarray]:
        out = {}
        fallback = None
        h_min = max(1.5 * plane.noise, 0.001)
        for v in views:
            m = snap.mask(v.name)
            h = v.heights(plane.normal, plane.d)
            if m is None:
                if fallback is None:
                    fallback = PlaneSegmenter().segment(snap, views, plane)
                self.warnings.append(f"camera {v.name}: no mask.png; used the plane segmenter")
                out[v.name] = fallback[v.name]
                continue
            if m.shape != v.depth.shape:
                raise PerceptionError(
                    "segmentation",
                    f"mask.png is {m.shape} but depth.png is {v.depth.shape}",
                    str(Path(snap.path) / v.name / "mask.png"),
                )
            if m.mean() > 0.5:  # a rope never covers half a view: the mask is wrong
                self.warnings.append(
                    f"camera {v.name}: mask.png marks {100 * m.mean():.0f}% of the image as rope "
                    "(implausible); only its pixels standing off the table were used"
                )
            out[v.name] = m & (h > h_min)
        if not any(m.any() for m in out.values()):
            raise PerceptionError(
                "segmentation", "every mask.png is empty (no rope pixel set)", str(snap.path)
            )
        return out


_SAM2_CONFIGS = {
    "tiny": "configs/sam2.1/sam2.1_hiera_t.yaml",
    "small": "configs/sam2.1/sam2.1_hiera_s.yaml",
    "base_plus": "configs/sam2.1/sam2.1_hiera_b+.yaml",
    "large": "configs/sam2.1/sam2.1_hiera_l.yaml",
}


def sam2_config_for(checkpoint: Path) -> str:
    """The SAM2 config for a checkpoint file name (sam2.1_hiera_tiny.pt -> ..._t.yaml)."""
    stem = checkpoint.stem.lower()
    for key in ("base_plus", "tiny", "small", "large"):
        if key in stem:
            cfg = _SAM2_CONFIGS[key]
            return cfg if "2.1" in stem else cfg.replace("sam2.1/", "sam2/").replace("2.1_", "_")
    raise PerceptionError(
        "segmentation",
        f"cannot tell the SAM2 model size from {checkpoint.name!r}; pass sam2_config=",
        str(checkpoint),
    )


def load_sam2_predictor(checkpoint: str | Path, config: str | None = None, device: str = "cpu"):
    """Build a `SAM2ImagePredictor` from a local checkpoint (nothing is downloaded)."""
    try:
        from sam2.build_sam import build_sam2
        from sam2.sam2_image_predictor import SAM2ImagePredictor
    except ImportError as exc:
        raise PerceptionError(
            "segmentation",
            "the SAM2 segmenter needs the `sam2` package (pip install 'sam2'); "
            "use --segmenter plane or mask instead",
        ) from exc
    ckpt = Path(checkpoint)
    if not ckpt.is_file():
        raise PerceptionError("segmentation", "SAM2 checkpoint file not found", str(ckpt))
    cfg = config or sam2_config_for(ckpt)
    model = build_sam2(cfg, str(ckpt), device=device)
    return SAM2ImagePredictor(model)


@dataclass
class Sam2Segmenter:
    """SAM2 image masks, prompted per view with points of the plane segmenter (rope + table)."""

    checkpoint: str | Path | None = None
    config: str | None = None
    device: str = "cpu"
    n_prompts: int = 8
    name: str = "sam2"
    warnings: list[str] = field(default_factory=list)
    _predictor: object = None

    def predictor(self):
        if self._predictor is None:
            if self.checkpoint is None:
                raise PerceptionError(
                    "segmentation", "the SAM2 segmenter needs a checkpoint (--sam2-checkpoint PATH)"
                )
            self._predictor = load_sam2_predictor(self.checkpoint, self.config, self.device)
        return self._predictor

    def segment(self, snap, views: list[View], plane: Plane) -> dict[str, np.ndarray]:
        pred = self.predictor()
        seeds = PlaneSegmenter().segment(snap, views, plane)
        rng = np.random.default_rng(0)
        out = {}
        for v in views:
            pos = np.argwhere(seeds[v.name])
            if len(pos) == 0:
                out[v.name] = seeds[v.name]
                continue
            h = v.heights(plane.normal, plane.d)
            neg = np.argwhere(np.abs(np.nan_to_num(h, nan=1.0)) < plane.noise)
            pick_p = pos[rng.choice(len(pos), min(self.n_prompts, len(pos)), replace=False)]
            pick_n = neg[rng.choice(len(neg), min(self.n_prompts, len(neg)), replace=False)]
            coords = np.concatenate([pick_p, pick_n])[:, ::-1].astype(np.float32)  # (x, y)
            labels = np.r_[np.ones(len(pick_p)), np.zeros(len(pick_n))].astype(np.int32)
            pred.set_image(v.rgb)
            masks, scores, _ = pred.predict(
                point_coords=coords, point_labels=labels, multimask_output=False
            )
            # like mask.png: only mask pixels that stand off the table are rope points
            out[v.name] = (np.asarray(masks[0]) > 0) & (np.nan_to_num(h, nan=0.0) > plane.noise)
        return out


def make_segmenter(name: str, snap, sam2_checkpoint: str | Path | None = None):
    """The segmenter called `name`; "auto" takes mask.png when every view has one, else plane."""
    if name not in SEGMENTERS:
        raise PerceptionError("segmentation", f"unknown segmenter {name!r}; expected {SEGMENTERS}")
    if name == "auto":
        name = "mask" if snap.has_masks() else "plane"
    if name == "plane":
        return PlaneSegmenter()
    if name == "mask":
        return MaskSegmenter()
    return Sam2Segmenter(checkpoint=sam2_checkpoint)
