"""The Drift tab: how far the twin has drifted from what the demo observed, at the current frame.

The wrist camera's frame with the twin's rope projected over it (seen rope green, twin red,
both yellow, twin grippers blue), the numbers at this frame, the per-frame drift curve with a
cursor at the timeline's frame, the later snapshot's perceived rope beside the twin in the
scene (near its frame), nominal vs fitted vs re-grounded drift of the open demo, and the demos
sorted by drift (pick one to open it).
"""

from __future__ import annotations

import io
import time
from typing import Any

import numpy as np

from app.ui.actions import TabActions, TabView
from app.ui.widgets import on_choice, set_dropdown

SORT_KEYS = {
    "truth drift (mean, mm)": ("truth_mean_m", True),
    "later snapshot (mean, mm)": ("snapshot_mean_m", True),
    "wrist IoU (worst first)": ("wrist_iou", False),
}
CURVE_SIZE = (420, 210)
_PAD = (52, 8, 8, 30)  # left, right, top, bottom of the plot area in pixels (matplotlib axes)


def _mm(v: float | None) -> str:
    return "-" if v is None else f"{1000 * v:.1f}"


def curve_image(doc: dict | None, variants: dict | None, n_frames: int) -> np.ndarray:
    """Twin vs world truth (and vs later snapshots) per frame [mm], wrist IoU on the right, and
    the nominal / fitted / re-grounded truth curves when compared; RGB image, frame axis fixed
    to [0, n_frames) so a cursor can be drawn at a pixel column."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    w, h = CURVE_SIZE
    fig = plt.figure(figsize=(w / 100, h / 100), dpi=100)
    left, right, top, bottom = _PAD
    ax = fig.add_axes([left / w, bottom / h, 1 - (left + right) / w, 1 - (top + bottom) / h])
    if doc and doc.get("truth"):
        ax.plot(1e3 * np.asarray(doc["truth"]["mean_m"]), "k-", lw=1.2, label="twin vs truth")
    for name, colour in (("nominal", "C0"), ("fitted", "C1"), ("reground", "C2")):
        curve = ((variants or {}).get(name) or {}).get("truth_curve_m")
        if curve:
            ax.plot(1e3 * np.asarray(curve), colour, lw=1, label=name)
    for r in (doc or {}).get("snapshots") or []:
        ax.plot([r["frame"]], [1e3 * r["mean_m"]], "gs", ms=5)
    ax.set_xlim(0, max(n_frames - 1, 1))
    ax.set_ylabel("mm", fontsize=7)
    ax.tick_params(labelsize=6)
    if ax.lines:
        ax.legend(fontsize=6, loc="upper left")
    wrist = (doc or {}).get("wrist")
    if wrist:
        ax2 = ax.twinx()
        iou = [np.nan if v is None else v for v in wrist["iou"]]
        ax2.plot(wrist["frames"], iou, color="tab:green", alpha=0.5, lw=0.8)
        ax2.set_ylim(0, 1)
        ax2.tick_params(labelsize=6)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(buf.getvalue())).convert("RGB")).copy()


def with_cursor(img: np.ndarray, t: int, n_frames: int) -> np.ndarray:
    """The curve image with a vertical cursor at frame t."""
    w, _ = CURVE_SIZE
    left, right, top, bottom = _PAD
    x = int(round(left + (w - left - right) * t / max(n_frames - 1, 1)))
    out = img.copy()
    out[top : img.shape[0] - bottom, max(x - 1, 0) : x + 1] = (220, 30, 30)
    return out


def variants_markdown(v: dict[str, Any]) -> str:
    rows = ["| twin | truth mean | first macro | snapshot | wrist IoU |", "|---|---|---|---|---|"]
    for name in ("nominal", "fitted", "reground"):
        s = v.get(name)
        if s:
            iou = "-" if s["wrist_iou"] is None else f"{s['wrist_iou']:.3f}"
            rows.append(
                f"| {name} | {_mm(s['truth_mean_m'])} | {_mm(s['first_macro_truth_m'])} | "
                f"{_mm(s['snapshot_mean_m'])} | {iou} |"
            )
    return f"parameters v{v['version']} (mm)\n\n" + "\n".join(rows)


class DriftPanel:
    def __init__(self, gui: Any, act: TabActions, view: TabView) -> None:
        self.gui, self.act, self.view = gui, act, view
        self._curve: np.ndarray | None = None
        self._last_cursor = 0.0
        self._demo_ids: dict[str, str] = {}
        self.camera = gui.add_dropdown("Wrist camera", ["(none)"])
        on_choice(self.camera, lambda c: act.guarded(act.set_drift_camera, c))
        blank = np.full((224, 224, 3), 40, np.uint8)
        self.wrist = gui.add_image(blank, label="wrist camera: seen (green) vs twin (red)")
        self.here = gui.add_markdown("")
        self.curve = gui.add_image(np.full((CURVE_SIZE[1], CURVE_SIZE[0], 3), 255, np.uint8),
                                   label="drift per frame")  # fmt: skip
        compare = gui.add_button("Compare nominal / fitted / re-grounded")
        compare.on_click(lambda _: act.guarded(act.compare_drift))
        self.variants = gui.add_markdown("")
        self.sort = gui.add_dropdown("Sort demos by", list(SORT_KEYS))
        self.sort.on_update(lambda _: act.guarded(self.refresh_list))
        self.by_drift = gui.add_dropdown("Open demo (by drift)", ["(none)"])
        on_choice(self.by_drift, self._open)
        self.table = gui.add_markdown("")
        view.watch("demo", self.refresh)
        view.watch("playback", self.refresh)
        view.watch("rope", self.refresh)
        view.watch("drift", self._variants)
        view.watch("frame", self._frame)
        view.watch("wrist", self._wrist)

    # -------------------------------------------------------------- per demo
    def refresh(self) -> None:
        cams = self.view.wrist_cameras()
        set_dropdown(self.gui, self.camera, cams or ["(none)"], (cams or ["(none)"])[0])
        doc = self.act.guarded(self.view.drift_doc)
        self._doc = doc
        self._curve = curve_image(doc, self.view.drift_variants, self.view.n_frames)
        self.curve.image = with_cursor(self._curve, self.view.frame, self.view.n_frames)
        self.variants.content = (
            variants_markdown(self.view.drift_variants) if self.view.drift_variants else ""
        )
        if doc is None:
            self.here.content = "no drift measured yet (`ropetwin process`)"
        self.refresh_list()
        self.act.request_wrist_view(self.view.frame)

    def _variants(self) -> None:
        self.refresh()

    def _frame(self, t: int) -> None:
        now = time.monotonic()
        if now - self._last_cursor < 0.2:  # the scene keeps its frame rate while playing
            return
        self._last_cursor = now
        if self._curve is not None:
            self.curve.image = with_cursor(self._curve, t, self.view.n_frames)
        self.act.request_wrist_view(t)
        snap = self.act.guarded(self.act.show_later_snapshot, t)
        self.here.content = self._numbers(t, snap)

    def _numbers(self, t: int, snap: int | None) -> str:
        doc = getattr(self, "_doc", None)
        if not doc:
            return "no drift measured yet (`ropetwin process`)"
        parts = [f"frame {t}"]
        if doc.get("truth") and t < len(doc["truth"]["mean_m"]):
            parts.append(f"twin vs truth **{_mm(doc['truth']['mean_m'][t])} mm**")
        w = doc.get("wrist")
        if w and t in w["frames"]:
            k = w["frames"].index(t)
            iou = w["iou"][k]
            parts.append("wrist IoU " + ("-" if iou is None else f"**{iou:.2f}**"))
        for r in doc.get("snapshots") or []:
            if r["frame"] == snap:
                parts.append(
                    f"later snapshot at frame {snap} (green points): {_mm(r['mean_m'])} mm"
                )
        return " · ".join(parts)

    def _wrist(self, view: dict | None, error: str) -> None:
        if view is None:
            self.wrist.label = f"wrist camera: {error}"
            return
        self.wrist.image = view["image"]
        self.wrist.label = (
            f"wrist {view['camera']} at frame {view['frame']}: seen (green) vs twin (red)"
        )

    # -------------------------------------------------------------- demos by drift
    def refresh_list(self) -> None:
        key, descending = SORT_KEYS.get(self.sort.value, SORT_KEYS["truth drift (mean, mm)"])
        rows = [r for r in self.view.drift_rows() if r.get(key) is not None]
        rows.sort(key=lambda r: r[key], reverse=descending)
        labels = {}
        lines = ["| demo | rope | truth | snapshot | IoU |", "|---|---|---|---|---|"]
        for r in rows:
            iou = "-" if r["wrist_iou"] is None else f"{r['wrist_iou']:.2f}"
            value = f"{r[key]:.2f}" if key == "wrist_iou" else f"{1000 * r[key]:.1f} mm"
            labels[f"{r['id']} · {value}"] = r["id"]
            lines.append(
                f"| {r['id']} | {r['rope']} | {_mm(r['truth_mean_m'])} | "
                f"{_mm(r['snapshot_mean_m'])} | {iou} |"
            )
        self._demo_ids = labels
        current = next((k for k, v in labels.items() if v == self.view.demo_id), None)
        options = list(labels) or ["(none)"]
        set_dropdown(self.gui, self.by_drift, options, current or options[0])
        self.table.content = "\n".join(lines[: 2 + 12]) if rows else "no demo has drift yet"

    def _open(self, label: str) -> None:
        demo_id = self._demo_ids.get(label)
        if demo_id and demo_id != self.view.demo_id:
            self.act.guarded(self.act.open_demo, demo_id)
