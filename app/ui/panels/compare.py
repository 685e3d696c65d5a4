"""The Compare tab: a particle, a vision and an RGB-D run side by side (their chunk series, the
L1 at the end of each chunk against the human's, inference time), open-loop rollouts, and
training the sample policies when the dataset has none."""

from __future__ import annotations

from typing import Any

import numpy as np

from app.ui import style
from app.ui.actions import TabActions, TabView
from app.ui.widgets import on_choice, set_dropdown
from core.policy.configuration_act import VARIANTS

RUN_LABELS = {"particles": "Particle run", "vision": "Vision run", "rgbd": "RGB-D run"}


class ComparePanel:
    def __init__(self, gui: Any, act: TabActions, view: TabView) -> None:
        self.gui, self.view = gui, view
        self.run_dd = {v: gui.add_dropdown(RUN_LABELS.get(v, v), ["(none)"]) for v in VARIANTS}
        self.train_btn = gui.add_button("Train sample policies", visible=False)
        rollout_dd = gui.add_dropdown("Rollout policy", list(VARIANTS))
        rollout_btn = gui.add_button("Rollout")
        self.numbers = gui.add_markdown("")
        self.l1_plot: Any = None
        self._plotted: frozenset[str] = frozenset()  # the variants whose curve is shown
        self._last_plot_t = -1
        self._plot_container = gui.add_folder("L1 at end of chunk")

        for variant, dd in self.run_dd.items():

            def changed(value: str, variant: str = variant) -> None:
                act.guarded(act.select_run, variant, None if value == "(none)" else value)

            on_choice(dd, changed)

        self.train_btn.on_click(lambda _: act.guarded(act.train_sample_policies))
        rollout_btn.on_click(lambda _: act.guarded(act.rollout, rollout_dd.value))
        self.refresh_runs()
        view.watch("demo", self._on_demo)
        view.watch("runs", self.refresh_runs)
        view.watch("series", self._on_series)
        view.watch("frame", self._update_cursor)
        view.watch("rollout", self._on_rollout)

    def refresh_runs(self) -> None:
        runs = self.view.run_rows()
        for variant, dd in self.run_dd.items():
            names = ["(none)"] + [r["name"] for r in runs if r["variant"] == variant]
            cur = self.view.runs.get(variant) or "(none)"
            set_dropdown(self.gui, dd, names, cur if cur in names else "(none)")
        self.train_btn.visible = not any(r["variant"] in VARIANTS for r in runs)

    def _on_demo(self) -> None:
        self.refresh_runs()
        self._make_l1_plot()
        self.numbers.content = ""

    def _make_l1_plot(self) -> None:

        if self.l1_plot is not None:
            self.l1_plot.remove()
        self._plotted = self._with_series()
        x, data = self._plot_data(self.view.frame)
        with self._plot_container:
            self.l1_plot = self.gui.add_uplot(
                (x, *data),
                self._series_spec(),
                title="L1 at end of chunk (x1e-3) vs frame",
                aspect=1.6,
                scales=self._scales(),
            )

    def _series_spec(self) -> tuple[Any, ...]:
        """uPlot series: the frame axis, one L1 curve per variant (hidden while it has no
        series: no flat zero line for a variant not picked), the cursor."""
        from viser import uplot

        return (
            uplot.Series(label="frame"),
            *(
                uplot.Series(
                    label=f"{v} L1",
                    stroke=style.hex_colour(style.CHUNK_COLOURS[v]),
                    width=2,
                    show=v in self._plotted,
                )
                for v in VARIANTS
            ),
            uplot.Series(label="cursor", stroke="#444444", width=1, fill="rgba(0,0,0,0.3)"),
        )

    def _with_series(self) -> frozenset[str]:
        return frozenset(v for v in VARIANTS if self.view.series.get(v) is not None)

    def _y_top(self) -> float:
        """The L1 axis' top (x1e-3): a round number above the shown series, 1 with none (an
        empty plot gets a plain 0-1 axis, not uPlot's guess from zeros)."""
        tops = [
            float(np.max(s.l1_end[: max(s.done, 1)])) * 1e3
            for v in VARIANTS
            if (s := self.view.series.get(v)) is not None
        ]
        return nice_ceiling(max(tops, default=0.0) * 1.05)

    def _scales(self) -> dict[str, Any]:
        return {"x": {"time": False}, "y": {"auto": False, "range": (0.0, self._y_top())}}

    def _plot_data(self, t: int) -> tuple[np.ndarray, list[np.ndarray]]:
        n = max(self.view.n_frames, 1)
        x = np.arange(n, dtype=np.float64)
        ys = []
        for variant in VARIANTS:
            ser = self.view.series.get(variant)
            ys.append(
                np.zeros(n) if ser is None else np.resize(ser.l1_end * 1e3, n).astype(np.float64)
            )
        cursor = np.where(np.abs(x - t) < 0.5, self._y_top(), 0.0)
        return x, [*ys, cursor]

    def _update_cursor(self, t: int) -> None:
        if self.l1_plot is None or t == self._last_plot_t:
            return
        self._last_plot_t = t
        x, data = self._plot_data(t)
        self.l1_plot.data = (x, *data)

    def _on_series(self) -> None:
        self._last_plot_t = -1
        if self.l1_plot is not None:
            if self._with_series() != self._plotted:
                self._plotted = self._with_series()
                self.l1_plot.series = self._series_spec()
            self.l1_plot.scales = self._scales()
        self._update_cursor(self.view.frame)
        shown = {v: s for v in VARIANTS if (s := self.view.series.get(v)) is not None}
        ks = "/".join(sorted({str(s.chunk_size) for s in shown.values()})) or "k"
        lines = [
            f"| policy | run | L1 k={ks} @ t=0 (1e-3) | mean L1 (1e-3) | infer ms |",
            "|---|---|---|---|---|",
        ]
        for variant, ser in shown.items():
            n = ser.numbers()
            run = ser.run
            if not ser.complete:
                run += f" (computing: {ser.done}/{len(ser.chunks)} frames)"
            elif getattr(ser, "origin", "") == "stored":
                run += " (stored with the run)"
            lines.append(
                f"| {variant} | {run} | {n['l1_k_initial_e3']:.2f} | {n['l1_k_mean_e3']:.2f} "
                f"| {n['infer_ms_mean']:.1f} ± {n['infer_ms_std']:.1f} |"
            )
        self.numbers.content = "\n".join(lines) if len(lines) > 2 else ""

    def _on_rollout(self, message: str) -> None:
        self.numbers.content = (self.numbers.content or "") + f"\n\n{message}"


def nice_ceiling(value: float) -> float:
    """The smallest of 1, 2, 5 x 10^k at or above `value` (1.0 for nothing to show)."""
    if not np.isfinite(value) or value <= 0:
        return 1.0
    k = np.floor(np.log10(value))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10**k >= value * (1 - 1e-12):
            return float(m * 10**k)
    return float(10 ** (k + 1))
