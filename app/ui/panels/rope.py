"""The Rope tab: the open demo's rope, its parameter versions (which one is current) and a
switch between them, and the "Fit rope parameters" job with its progress and objective plot."""

from __future__ import annotations

import io
from typing import Any

import numpy as np

from app.ui.actions import TabActions, TabView
from app.ui.widgets import on_choice, set_dropdown

PARAM_LABELS = {
    "bend_stiffness": "bend EI [N m²]",
    "twist_stiffness": "twist GJ [N m²]",
    "damping": "damping [s]",
    "friction": "friction",
    "mass_per_m": "mass [kg/m]",
}


def objective_image(curve: list[float], width: int = 360, height: int = 200) -> np.ndarray:
    """The best objective per generation (0 = the start) as an RGB image."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(width / 90, height / 90), dpi=90)
    if curve:
        ax.plot(range(len(curve)), np.minimum.accumulate(curve), "o-", color="C3", ms=3)
    ax.set_xlabel("generation", fontsize=8)
    ax.set_ylabel("objective", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.set_title("fit: best objective so far", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(buf.getvalue())).convert("RGB"))


def versions_markdown(info: dict[str, Any]) -> str:
    """The versions as a table, the current one marked."""
    head = "| v | source | " + " | ".join(PARAM_LABELS.values()) + " |"
    rows = [head, "|" + "---|" * (2 + len(PARAM_LABELS))]
    for v in info["versions"]:
        mark = " **(current)**" if v["number"] == info["current"] else ""
        vals = " | ".join(f"{v['params'][k]:.3g}" for k in PARAM_LABELS)
        rows.append(f"| {v['number']}{mark} | {v['source']} | {vals} |")
    return f"rope **{info['rope_id']}**: version {info['current']} is current\n\n" + "\n".join(rows)


def fit_done_markdown(result: dict[str, Any]) -> str:
    """What a finished fit says: its version and objective, the demos it left out and why."""
    text = (
        f"fitted: version **{result['version']}** current, objective "
        f"{result['objective_before']:.3f} → {result['objective_after']:.3f}  \n"
        f"report `{result['report']}`"
    )
    for demo_id, why in (result.get("skipped_demos") or {}).items():
        text += f"  \nnot fitted on **{demo_id}**: {why}"
    return text


class RopePanel:
    def __init__(self, gui: Any, act: TabActions, view: TabView) -> None:
        self.gui, self.act, self.view = gui, act, view
        self._labels: dict[str, int] = {}
        self.info = gui.add_markdown("")
        self.version_dd = gui.add_dropdown("Version", ["(none)"], hint="switch the current one")
        on_choice(self.version_dd, self._switch)
        self.budget = gui.add_number("Fit budget", 37, min=2, step=1, hint="candidates in all")
        button = gui.add_button("Fit rope parameters", color="blue")
        self.bar = gui.add_progress_bar(0.0, visible=False)
        self.status = gui.add_markdown("")
        self.plot = gui.add_image(objective_image([]), label="objective", visible=False)
        button.on_click(lambda _: act.guarded(act.fit_rope, int(self.budget.value)))
        view.watch("demo", self.refresh)
        view.watch("rope", self.refresh)
        view.watch("progress", self._progress)

    def _switch(self, label: str) -> None:
        number = self._labels.get(label)
        info = self.act.guarded(self.view.rope_info)
        if number is not None and info is not None and number != info["current"]:
            self.act.guarded(self.act.switch_rope_version, number)

    def refresh(self) -> None:
        info = self.view.rope_info()
        if info is None:
            return
        self.info.content = versions_markdown(info)
        labels = {
            f"v{v['number']} {v['source']} {v['time'][:16]}": v["number"] for v in info["versions"]
        }
        self._labels = labels
        current = next(k for k, n in labels.items() if n == info["current"])
        set_dropdown(self.gui, self.version_dd, list(labels), current)

    def _progress(self, job: Any, label: str, left: int) -> None:
        if job.kind != "fit-rope":
            return
        if job.state in ("queued", "running"):
            self.bar.visible = True
            self.bar.value = 100.0 * job.progress
            self.status.content = f"fitting: {job.message}"
            curve = (job.partial or {}).get("best_per_generation")
            if curve:
                self.plot.image = objective_image(curve)
                self.plot.visible = True
            return
        self.bar.visible = False
        if job.state == "done":
            r = job.result
            self.status.content = fit_done_markdown(r)
            self.plot.image = objective_image(r["best_per_generation"])
            self.plot.visible = True
        else:
            self.status.content = f"fit failed: {job.error}"
