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

from core.perception.errors import PerceptionError
from core.perception.fusion import Plane, View

SEGMENTERS = ("auto", "plane", "mask", "sam2")


def _chroma(rgb: np.ndarray) -> np.ndarray:
    """Shading-robust colour features: chromaticity (r, g) and a damped brightness."""
    s = rgb.sum(axis=-1, keepdims=True) + 1e-3
    return np.concatenate([rgb[..., :2] / s, 0.25 * s / 3.0], axis=-1)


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
        heights = {v.name: v.heights(plane.normal, plane.d) for v in views}
        cand = {n: (h > h_min) & (h < self.h_max) for n, h in heights.items()}
        if not self.use_colour:
            return cand
        # colour models: table from points on the plane, rope from points clearly above it
        tab, rope = [], []
        for v in views:
            h = heights[v.name][::4, ::4]
            rgb = v.rgb[::4, ::4].astype(np.float32) / 255.0
            tab.append(rgb[np.abs(h) < 1.5 * plane.noise][::4])
            h2 = heights[v.name][::2, ::2]
            rope.append(v.rgb[::2, ::2][(h2 > 2 * h_min) & (h2 < self.h_max)] / 255.0)
        tab_c = _chroma(np.concatenate(tab)) if tab else np.zeros((0, 3))
        rope_c = _chroma(np.concatenate(rope)) if rope else np.zeros((0, 3))
        if len(tab_c) < 50 or len(rope_c) < 50:
            return cand
        t_med, r_med = np.median(tab_c, axis=0), np.median(rope_c, axis=0)
        t_spread = np.median(np.linalg.norm(tab_c - t_med, axis=1)) + 1e-4
        sep = float(np.linalg.norm(t_med - r_med))
        if sep < 3.0 * t_spread:
            self.warnings.append(
                f"rope colour is close to the table colour (separation {sep / t_spread:.1f} x "
                "table spread): segmented by height only"
            )
            return cand
        out = {}
        for v in views:
            h = heights[v.name]
            low = (h > 2.0 * plane.noise) & (h < self.h_max)
            idx = np.flatnonzero(low)
            feat = _chroma(v.rgb.reshape(-1, 3)[idx].astype(np.float32) / 255.0)
            d_t = np.linalg.norm(feat - t_med, axis=-1)
            d_r = np.linalg.norm(feat - r_med, axis=-1)
            keep = (cand[v.name].reshape(-1)[idx] & (d_r < d_t)) | (d_r < 0.5 * d_t)
            m = np.zeros(h.size, bool)
            m[idx[keep]] = True
            out[v.name] = m.reshape(h.shape)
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
