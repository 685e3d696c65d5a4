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


def _chroma(rgb: np.ndarray) -> np.ndarray:
    """Shading-robust colour features: chromaticity (r, g) and a damped brightness."""
    s = rgb.sum(axis=-1, keepdims=True) + 1e-3
    return np.concatenate([rgb[..., :2] / s, 0.25 * s / 3.0], axis=-1)


@njit(cache=True, nogil=True)
def _classify(depth, rgb, row, col, off, h_low, h_min, h_max, t_med, r_med, out) -> None:
    """Rope pixels of one view, in one pass: standing between `h_low` and `h_max` off the table
    and closer in colour to the rope than to the table (within `h_min`: much closer)."""
    H, W = depth.shape
    hs = np.empty(W, np.float32)
    for y in range(H):
        # heights of the row first (a branch-free loop the compiler vectorises), then the
        # colour test for the few pixels that stand off the table
        ry = row[y]
        for x in range(W):
            hs[x] = depth[y, x] * (ry + col[x]) + off
            out[y, x] = False
        for x in range(W):
            h = hs[x]
            if not (h > h_low and h < h_max) or depth[y, x] <= 0:
                continue
            r = np.float32(rgb[y, x, 0]) / np.float32(255.0)
            g = np.float32(rgb[y, x, 1]) / np.float32(255.0)
            b = np.float32(rgb[y, x, 2]) / np.float32(255.0)
            s = r + g + b + np.float32(1e-3)
            f0, f1, f2 = r / s, g / s, np.float32(0.25) * s / np.float32(3.0)
            d_t = (f0 - t_med[0]) ** 2 + (f1 - t_med[1]) ** 2 + (f2 - t_med[2]) ** 2
            d_r = (f0 - r_med[0]) ** 2 + (f1 - r_med[1]) ** 2 + (f2 - r_med[2]) ** 2
            out[y, x] = (h > h_min and d_r < d_t) or d_r < 0.25 * d_t


@njit(cache=True, nogil=True)
def _colour_samples(depth, rgb, row, col, off, h_table, h_rope, h_max):
    """Colour samples (uint8 RGB rows) of one view: the table (every 4th pixel of a 4 px grid
    within `h_table` of the plane) and the rope (a 2 px grid, between h_rope and h_max)."""
    H, W = depth.shape
    tab = np.empty(((H // 4 + 1) * (W // 4 + 1) // 4 + 1, 3), np.uint8)
    rope = np.empty(((H // 2 + 1) * (W // 2 + 1), 3), np.uint8)
    n_t = n_r = seen_t = 0
    for y in range(0, H, 2):
        for x in range(0, W, 2):
            z = depth[y, x]
            if z <= 0:
                continue
            h = z * (row[y] + col[x]) + off
            if h > h_rope and h < h_max:
                rope[n_r] = rgb[y, x]
                n_r += 1
            if y % 4 == 0 and x % 4 == 0 and abs(h) < h_table:
                if seen_t % 4 == 0:
                    tab[n_t] = rgb[y, x]
                    n_t += 1
                seen_t += 1
    return tab[:n_t], rope[:n_r]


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
        tab, rope = [], []
        for v in views:
            row, col, off = v.height_terms(plane.normal, plane.d)
            t_px, r_px = _colour_samples(
                v.depth,
                v.rgb,
                row,
                col,
                off,
                np.float32(1.5 * plane.noise),
                np.float32(2 * h_min),
                np.float32(self.h_max),
            )
            tab.append(t_px)
            rope.append(r_px)
        tab_c = _chroma(np.concatenate(tab).astype(np.float32) / 255.0)
        rope_c = _chroma(np.concatenate(rope) / 255.0)
        if len(tab_c) < 50 or len(rope_c) < 50:
            return self._by_height(views, plane, h_min)
        t_med, r_med = np.median(tab_c, axis=0), np.median(rope_c, axis=0)
        t_spread = np.median(np.linalg.norm(tab_c - t_med, axis=1)) + 1e-4
        sep = float(np.linalg.norm(t_med - r_med))
        if sep < 3.0 * t_spread:
            self.warnings.append(
                f"rope colour is close to the table colour (separation {sep / t_spread:.1f} x "
                "table spread): segmented by height only"
            )
            return self._by_height(views, plane, h_min)
        out = {}
        for v in views:
            row, col, off = v.height_terms(plane.normal, plane.d)
            m = np.empty(v.depth.shape, bool)
            _classify(
                v.depth,
                v.rgb,
                row,
                col,
                off,
                np.float32(2.0 * plane.noise),
                np.float32(h_min),
                np.float32(self.h_max),
                t_med.astype(np.float64),
                r_med.astype(np.float64),
                m,
            )
            out[v.name] = m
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
