"""End to end in headless Chromium (Playwright driving Debian's /usr/bin/chromium), as a person
uses the inspector: clicks in the 3D view and the panels, keys, typing; and checks what the
person sees: the panels' text, the notifications shown, and the rendered pixels where colour or
geometry matters (the rope drawn where the playback puts it, the over strand's white bar moving
to the other strand on a flip, the ghost rope after a rollout).

No test builds on another: tests that only read share one server per module and each gets a
new tab (a fresh `Tab`; the dataset is checked unchanged after each), tests that save get
their own dataset copy and server. Waits are for a state with a generous deadline (software
WebGL on a loaded 2-core machine is slow); no sleep decides a result. The tab's server object
is used for one thing only: the camera the browser reported, to project world points to pixels.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import shutil
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

pytestmark = pytest.mark.browser

VIEW = {"width": 1280, "height": 800}
SCENE_W = 900  # the 3D view left of the panel
SLOW = 240.0  # seconds: the deadline of any wait for something the page or server should do
# Every text the page ever shows (a notification closes after 6 s; this remembers it).
RECORD_TEXT = """
window.__seen = [];
new MutationObserver((ms) => {
  for (const m of ms) for (const n of m.addedNodes) {
    if (n.nodeName === "SCRIPT" || n.nodeName === "STYLE") continue;
    const t = (n.innerText || n.textContent || "").trim();
    if (t) window.__seen.push(t);
  }
}).observe(document, {childList: true, subtree: true});
"""


# ----------------------------------------------------------------------------- waiting
def _wait(cond: Callable[[], Any], what: str, timeout: float = SLOW) -> Any:
    """Poll `cond` until it returns something truthy, and return that."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = cond()
        if got:
            return got
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


# ----------------------------------------------------------------------------- the page's text
def _text(page) -> str:
    return page.evaluate("document.body.innerText")


def _see(page, pattern: str, what: str | None = None) -> re.Match:
    """Wait until the page's visible text matches `pattern`; the match. On a timeout the
    error quotes the page's frame line and its last notifications (what it showed instead)."""
    try:
        return _wait(
            lambda: re.search(pattern, _text(page)), what or f"the page to show {pattern!r}"
        )
    except AssertionError as exc:
        lines = [ln for ln in _text(page).splitlines() if ln.startswith("frame ")]
        seen = _seen(page)[-400:]
        raise AssertionError(f"{exc}; the page shows {lines[:2]}, lately {seen!r}") from None


def _seen(page) -> str:
    """Everything the page has shown since it loaded (notifications included)."""
    return "\n".join(page.evaluate("window.__seen || []"))


def _pending(page) -> tuple[int, str] | None:
    """(count, ops) of the Fix panel's 'pending edits' line."""
    m = re.search(r"pending edits \((\d+)\): ([^\n]*)", _text(page))
    return None if m is None else (int(m.group(1)), m.group(2).strip())


def _frame(page) -> int | None:
    """The frame the Scrub panel says is shown."""
    m = re.search(r"frame (\d+) / \d+", _text(page))
    return None if m is None else int(m.group(1))


def _demo_id(page) -> str:
    return _see(page, r"(demo_\d+) rope ", "the demo line").group(1)


def _row_input(page, label: str):
    """The input of a viser control, found from its label (viser's <label for> does not
    match its <input id>)."""
    row = f'//label[text()="{label}"]/ancestor::div[contains(@class,"mantine-Flex-root")][1]'
    return page.locator(f"xpath={row}//input").first


def _tab(page, name: str) -> None:
    page.get_by_role("tab", name=name).click()
    page.get_by_role("tab", name=name, selected=True).wait_for()


def _untick(page, *layers: str) -> None:
    """Untick scene layers in the Layers tab (e.g. the fused cloud, whose rope points are red
    where perception saw the rope), then show the Fix tab again."""
    _tab(page, "Layers")
    for label in layers:
        box = _row_input(page, label)
        page.get_by_text(label, exact=True).click()
        _wait(lambda box=box: not box.is_checked(), f"{label!r} to be unticked")
    _tab(page, "Fix")


def _click(page, name: str) -> None:
    page.get_by_role("button", name=name, exact=True).click()


def _pick(page, label: str, option: str) -> None:
    """Choose an option of a viser dropdown (Mantine Select) by its row label."""
    for attempt in range(3):  # the software-rendered page can miss a click while busy
        _row_input(page, label).click(no_wait_after=True)
        try:
            page.get_by_role("option", name=option).click(no_wait_after=True, timeout=20_000)
            return
        except Exception:
            if attempt == 2:
                raise
            page.keyboard.press("Escape")


def _options(page, label: str) -> list[str]:
    """The options of a dropdown, as its list shows them."""
    _row_input(page, label).click(no_wait_after=True)
    page.get_by_role("option").first.wait_for()
    names = [o.inner_text() for o in page.get_by_role("option").all()]
    page.keyboard.press("Escape")
    return names


# ----------------------------------------------------------------------------- the pixels
def _png(page) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(int)


def _red(img: np.ndarray) -> np.ndarray:
    """Mask of the rope's red (rope_a, shaded) in a screenshot."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (r > 140) & (g < 110) & (b < 100) & (r - g > 70)


def _rope_pixels(img: np.ndarray) -> int:
    return int(np.sum(_red(img[:, :SCENE_W])))


def _colour_pixels(img: np.ndarray, rgb, tol: int = 45) -> int:
    return int(np.sum(np.abs(img[:, :SCENE_W] - np.asarray(rgb)).max(axis=-1) < tol))


class Camera:
    """The camera the browser reported (position, orientation, vertical fov), frozen."""

    def __init__(self, tab: Any) -> None:
        from viser import transforms as tf

        cam = tab.client.camera
        self.position = np.asarray(cam.position, float)
        self.R = tf.SO3(np.asarray(cam.wxyz)).as_matrix()
        self.f = (VIEW["height"] / 2.0) / np.tan(cam.fov / 2.0)

    def project(self, point) -> tuple[float, float]:
        """World point -> CSS pixel (u right, v down) in the page."""
        p = self.R.T @ (np.asarray(point, float) - self.position)
        return (
            float(VIEW["width"] / 2.0 + self.f * p[0] / p[2]),
            float(VIEW["height"] / 2.0 + self.f * p[1] / p[2]),
        )


def _hit_fraction(mask: np.ndarray, cam: Camera, points: np.ndarray, r: int = 2) -> float:
    """Fraction of the points (those on the 3D view) whose pixel, within r, is in `mask`."""
    hits, n = 0, 0
    for p in points:
        u, v = (int(round(c)) for c in cam.project(p))
        if not (r <= u < SCENE_W - r and r <= v < VIEW["height"] - r):
            continue
        n += 1
        hits += bool(mask[v - r : v + r + 1, u - r : u + r + 1].any())
    assert n > 0, "none of the points is on the 3D view"
    return hits / n


def _camera_settled(tab: Any) -> Camera | None:
    """The reported camera once it stopped moving (four reports over 1.5 s agree)."""
    try:
        seen = [Camera(tab)]
        for _ in range(3):
            time.sleep(0.5)
            seen.append(Camera(tab))
    except AssertionError:  # not reported yet
        return None
    a = seen[0]
    for b in seen[1:]:
        if not np.allclose(a.position, b.position, atol=1e-5) or not np.allclose(
            a.R, b.R, atol=1e-5
        ):
            return None
    return a


def _rope_drawn_at(page, tab: Any, particles: np.ndarray, elsewhere: np.ndarray | None = None):
    """A check: the rope's red lies on `particles` (>= 85 % of them) and, when given, not on
    the points of `elsewhere` that are drawn 15 px or more from every one of them (<= 25 %)."""

    def ok() -> bool:
        cam, mask = Camera(tab), _red(_png(page))
        if _hit_fraction(mask, cam, particles) < 0.85:
            return False
        if elsewhere is None:
            return True
        on = np.array([cam.project(p) for p in particles])
        off = np.array([cam.project(p) for p in elsewhere])
        apart = np.linalg.norm(off[:, None] - on[None], axis=-1).min(axis=1) >= 15
        assert apart.sum() >= 8, f"only {apart.sum()} points lie apart on screen"
        return _hit_fraction(mask, cam, elsewhere[apart]) <= 0.25

    return ok


# ----------------------------------------------------------------------------- the data
def _playback(dataset: Path, demo_id: str):
    from core.data.store import Dataset
    from core.sim.derived import read_playback

    return read_playback(Dataset.open(dataset).demo(demo_id))


def _skeleton(running, demo_id: str) -> dict:
    return httpx.get(f"{running.api_url}/api/demos/{demo_id}/skeleton", timeout=30).json()


def _revision_files(dataset: Path) -> list[str]:
    return sorted(str(p.relative_to(dataset)) for p in dataset.glob("demos/*/revisions/0*.json"))


def _along(nodes: np.ndarray, s: float, offset: float = 0.0) -> np.ndarray:
    """The point at arc length s * length + offset (m) of a polyline."""
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(nodes, axis=0), axis=1))])
    at = float(np.clip(s * cum[-1] + offset, 0.0, cum[-1]))
    return np.array([np.interp(at, cum, nodes[:, k]) for k in range(3)])


# ----------------------------------------------------------------------------- serving
@contextlib.contextmanager
def _open_tab(running, browser) -> Iterator[tuple[Any, Any]]:
    """A new browser tab on the inspector; yields (page, its server-side tab) once the page
    shows its first demo with the rope drawn and the camera where the tab put it."""
    before = set(running.viewer.tabs)
    page = browser.new_page(viewport=VIEW)
    page.set_default_timeout(SLOW * 1000)
    try:
        page.add_init_script(RECORD_TEXT)
        page.goto(running.viser_url)
        page.get_by_text("Click on crossing").wait_for()
        tab = _wait(
            lambda: next((t for k, t in running.viewer.tabs.items() if k not in before), None),
            "the tab to connect",
        )
        _wait(lambda: _camera_ready(tab), "the browser's camera")
        _wait(lambda: _rope_pixels(_png(page)) > 150, "the rope to be drawn")
        yield page, tab
    finally:
        page.close()


def _camera_ready(tab: Any) -> bool:
    """The browser reported its camera and it has settled where the tab put it."""
    try:
        cam = tab.client.camera
        look, pos = np.asarray(cam.look_at), np.asarray(cam.position)
    except AssertionError:  # not reported yet
        return False
    return bool(abs(look[2]) < 1e-3 and abs(pos[2] - 0.6) < 1e-3)


@contextlib.contextmanager
def _serve(launched, template: Path, dataset: Path, no_runs: bool = False, **kw) -> Iterator:
    ignore = shutil.ignore_patterns("runs") if no_runs else None
    shutil.copytree(template, dataset, ignore=ignore)
    with launched(dataset, **kw) as running:
        yield running


@pytest.fixture(scope="module")
def shared(template_dataset: Path, launched, tmp_path_factory: pytest.TempPathFactory):
    """One inspector for the module's tests that change nothing on disk."""
    dataset = tmp_path_factory.mktemp("browser-shared") / "ds"
    with _serve(launched, template_dataset, dataset) as running:
        yield running, dataset


@pytest.fixture
def seen_only(shared, browser):
    """A new tab on the shared inspector; afterwards the dataset must have no revision and
    every demo must still be unreviewed (the next test starts from the same state)."""
    running, dataset = shared
    with _open_tab(running, browser) as (page, tab):
        yield running, page, tab, dataset
    assert _revision_files(dataset) == []
    assert {d["review"] for d in running.service.list_demos()} == {"unreviewed"}


@pytest.fixture
def own(template_dataset: Path, launched, browser, tmp_path: Path):
    """A dataset copy, inspector and tab of this test's own (it saves)."""
    with _serve(launched, template_dataset, tmp_path / "ds") as running:
        with _open_tab(running, browser) as (page, tab):
            yield running, page, tab, tmp_path / "ds"


# ----------------------------------------------------------------------------- the tests
def test_page_renders_the_demo_where_its_playback_is(seen_only) -> None:
    """The first demo (warnings first) opens at frame 0: the header names it and its warning,
    and the rope is drawn in its colour on the playback's frame-0 particles."""
    running, page, tab, dataset = seen_only
    img = _png(page)
    assert img[:, :SCENE_W].mean(axis=-1).std() > 10, "the 3D view is blank"
    assert page.get_by_text("ropetwin inspector").is_visible()
    assert _demo_id(page) == "demo_001"
    _see(page, r"perception warnings: 1\s+\S?\s*ambiguous ")  # written whole (issue 14)
    _see(page, r"editing on raw perception · 60 nodes · selected node none")
    pb = _playback(dataset, "demo_001")
    _untick(page, "fused point cloud")
    _wait(_rope_drawn_at(page, tab, pb.particles[0]), "the rope on the frame-0 particles")


def test_scrubbing_moves_the_drawn_rope(seen_only) -> None:
    """The Frame slider (keys on it) and the 3D view's hotkeys move the drawn rope to the
    playback's frame; Space plays and pauses."""
    running, page, tab, dataset = seen_only
    pb = _playback(dataset, _demo_id(page))
    first, last = pb.particles[0], pb.particles[-1]
    n = len(pb.particles)
    # frame-0 points the pulled rope has left (more than 3 cm from every last-frame particle)
    gap = np.linalg.norm(first[:, None] - last[None], axis=-1)
    far, far_last = gap.min(axis=1) > 0.03, gap.min(axis=0) > 0.03
    assert far.sum() >= 10 and far_last.sum() >= 10, (far.sum(), far_last.sum())
    _untick(page, "fused point cloud")
    _tab(page, "Scrub")
    _see(page, rf"frame 0 / {n - 1} ")
    _wait(_rope_drawn_at(page, tab, first), "the rope at frame 0")
    page.get_by_role("slider").first.focus()
    page.keyboard.press("End")
    _see(page, rf"frame {n - 1} / {n - 1} ", "the slider to reach the last frame")
    _wait(_rope_drawn_at(page, tab, last, first[far]), "the rope drawn at the last frame")
    page.keyboard.press("Home")
    _see(page, rf"frame 0 / {n - 1} ", "Home to go back to frame 0")
    _wait(_rope_drawn_at(page, tab, first, last[far_last]), "the rope back at frame 0")
    # Keyboard shortcuts on the 3D view (viser commands): arrows step, Space plays/pauses.
    page.mouse.click(60, 760)
    page.keyboard.press("ArrowRight")
    _see(page, rf"frame 1 / {n - 1} ", "ArrowRight to step one frame")
    page.keyboard.press("Space")
    _wait(lambda: (_frame(page) or 0) > 2, "Space to start playing")
    page.keyboard.press("Space")

    def paused() -> bool:  # the shown frame stays put for 2 s (playing moves it 30 times a second)
        a = _frame(page)
        time.sleep(2.0)
        return a is not None and a == _frame(page)

    _wait(paused, "Space to pause")


def _bar_samples(nodes: np.ndarray, s: float) -> np.ndarray:
    """Points along the dark under bar as it would be drawn on the strand at arc fraction s
    (app.ui.scene: +-15 mm along the strand, 1 mm up), 7-14 mm either side of the crossing,
    where the two strands lie apart on screen."""
    offs = [d * 1e-3 for d in range(7, 15)]
    return np.array([_along(nodes, s, o) + (0, 0, 0.001) for o in [-x for x in offs] + offs])


def _dark_bar(img: np.ndarray) -> np.ndarray:
    """Mask of the under bar's dark grey (CROSSING_UNDER, shaded: neutral and dark)."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (img.max(axis=-1) < 140) & (np.abs(r - g) < 8) & (np.abs(g - b) < 8)


def test_crossing_flip_swaps_the_drawn_over_strand_and_saves(own) -> None:
    """Click the crossing's marker: the flip is pending, the Crossing list names the other
    strand as over, and the bars drawn on the skeleton swap: the dark (under) bar moves to the
    strand that was over. Undo/Redo, then Apply writes revision 1, which keeps the swap."""
    running, page, tab, dataset = own
    demo_id = _demo_id(page)
    sk = _skeleton(running, demo_id)
    (c,) = sk["crossings"]
    nodes, marker = np.asarray(sk["nodes"]), np.asarray(c["position"]) + (0, 0, 0.012)
    crossing_box = _row_input(page, "Crossing")
    before = f"C0 over@{c['s_over']:.2f} under@{c['s_under']:.2f}"
    after = f"C0 over@{c['s_under']:.2f} under@{c['s_over']:.2f}"
    assert crossing_box.input_value().startswith(before), crossing_box.input_value()
    # The bars sit inside the rope tube: hide it and the cloud (Layers), zoom in (wheel).
    _untick(page, "simulated rope", "fused point cloud")
    _wait(lambda: _rope_pixels(_png(page)) < 20, "the rope to be hidden")
    page.mouse.move(SCENE_W / 2, VIEW["height"] / 2)
    for _ in range(14):
        page.mouse.wheel(0, -200)
    page.mouse.move(SCENE_W + 50, 20)  # off the scene: no hover glow on the marker
    cam = _wait(lambda: _camera_settled(tab), "the zoomed camera to settle")
    assert cam.project(marker)[0] < SCENE_W - 100, "the crossing left the view"
    strand_a = _bar_samples(nodes, c["s_over"])  # over before the flip
    strand_b = _bar_samples(nodes, c["s_under"])  # under before the flip

    def bars(a_under: bool) -> Callable[[], bool]:
        """A check: the dark under bar is drawn on strand A (a_under) or B, not the other."""

        def check() -> bool:
            cam, img = Camera(tab), _png(page)
            mu, mv = cam.project(marker)
            ru = abs(cam.project(marker + (0.008, 0, 0))[0] - mu) + 4
            dark = _dark_bar(img)

            def visible(points: np.ndarray) -> np.ndarray:  # not behind the marker or label
                uv = np.array([cam.project(p) for p in points])
                behind = np.hypot(uv[:, 0] - mu, uv[:, 1] - mv) < ru
                behind |= (uv[:, 0] > mu - 4) & (uv[:, 0] < mu + 140) & (abs(uv[:, 1] - mv) < 16)
                assert (~behind).sum() >= 4, "the marker covers the bars"
                return points[~behind]

            under, over = (strand_a, strand_b) if a_under else (strand_b, strand_a)
            return (
                _hit_fraction(dark, cam, visible(under), r=4) > 0.3
                and _hit_fraction(dark, cam, visible(over), r=4) < 0.1
            )

        return check

    _wait(bars(a_under=False), "the dark under bar on strand B before the flip")
    page.mouse.click(*cam.project(marker))
    _wait(lambda: _pending(page) == (1, "flip"), "the click on the crossing marker")
    _wait(lambda: crossing_box.input_value().startswith(after), "the flipped crossing's label")
    page.mouse.move(SCENE_W + 50, 20)
    _wait(bars(a_under=True), "the dark under bar to move to strand A")
    _click(page, "Undo")
    _wait(lambda: _pending(page) == (0, "none"), "Undo")
    _wait(bars(a_under=False), "Undo to draw strand A over again")
    _click(page, "Redo")
    _wait(lambda: _pending(page) == (1, "flip"), "Redo")
    _click(page, "Apply")
    _see(page, r"editing on revision 1 · 60 nodes", "the tab to show revision 1")
    _see(page, r"latest revision: 1\b")
    _wait(bars(a_under=True), "the saved revision drawn with strand B over")
    assert crossing_box.input_value().startswith(after)
    doc = json.loads((dataset / "demos" / demo_id / "revisions" / "000001.json").read_text())
    assert doc["edits"] == [{"op": "flip", "crossing": 0}]
    assert doc["crossings"][0]["s_over"] == pytest.approx(c["s_under"])


def test_export_from_the_panel_loads_back(seen_only) -> None:
    """Type an output folder, click Export: the panel says where it wrote, and the files hold
    every demo's playback and poses."""
    from core.data.store import Dataset

    running, page, tab, dataset = seen_only
    _tab(page, "Export")
    out = dataset.parent / "exports" / "exported-npz"  # inside the export root (app.launch)
    box = _row_input(page, "Output path")
    box.fill(str(out))
    box.press("Enter")
    _click(page, "Export")
    ds = Dataset.open(dataset)
    n = len(ds.list_demos())
    _see(page, rf"wrote npz \({n} episodes\) to {re.escape(str(out))}", "the export to finish")
    files = sorted((out / "episodes").glob("*.npz"))
    assert [f.stem for f in files] == sorted(d.id for d in ds.list_demos())
    for f in files:
        with np.load(f) as z:
            np.testing.assert_allclose(
                z["particles"], _playback(dataset, f.stem).particles, atol=1e-6
            )
            np.testing.assert_allclose(z["state"], ds.demo(f.stem).poses(), atol=1e-6)


def test_select_and_drag_a_node_with_the_gizmo(own) -> None:
    """Click node 45 (the panel says it is selected); drag the gizmo's x arrow 3 cm: a
    pending move, which Apply saves with the node moved along +x."""

    running, page, tab, _ = own
    demo_id = _demo_id(page)
    node = 45
    p0 = np.asarray(_skeleton(running, demo_id)["nodes"][node])
    cam = Camera(tab)
    img0 = _png(page)
    page.mouse.click(*cam.project(p0))
    _see(page, rf"selected node {node}\b", "the click on node 45")

    # Drag the gizmo's x arrow (transform controls of scale 0.06 m) 3 cm along +x, once it
    # is drawn (its red x arrow, depth test off, lies over the rope there).
    a = p0 + np.array([0.03, 0.0, 0.0])
    (ax, ay), (bx, by) = cam.project(a), cam.project(a + np.array([0.03, 0, 0]))

    def arrow_drawn() -> bool:  # the pixels where the arrow lies change
        now = _png(page)
        sl = np.s_[int(ay) - 6 : int(ay) + 7, int(ax) - 6 : int(ax) + 7]
        return bool(np.abs(now[sl] - img0[sl]).mean() > 10)

    _wait(arrow_drawn, "the gizmo's x arrow")
    page.mouse.move(ax, ay)
    page.mouse.down()
    for k in range(1, 11):
        page.mouse.move(ax + (bx - ax) * k / 10, ay + (by - ay) * k / 10)
    page.mouse.up()
    _wait(lambda: _pending(page) == (1, "move"), "the drag to become a move edit")
    _click(page, "Apply")
    _see(page, r"editing on revision 1 · 60 nodes")
    revs = httpx.get(f"{running.api_url}/api/demos/{demo_id}/revisions", timeout=30).json()
    (edit,) = revs[-1]["edits"]
    assert edit["op"] == "move" and edit["node"] == node
    moved = np.asarray(edit["position"]) - p0
    assert moved[0] > 0.01 and abs(moved[1]) < 0.005 and abs(moved[2]) < 1e-6, moved
    after = np.asarray(_skeleton(running, demo_id)["nodes"][node])
    np.testing.assert_allclose(after, edit["position"], atol=1e-6)


def test_live_mode_steps_the_sim_in_the_server(seen_only) -> None:
    """Tick Live sim and step with the arrow keys: the panel says the frame comes from the
    live sim and the rope is drawn where the twin is; unticked, the cached playback again."""
    running, page, tab, dataset = seen_only
    pb = _playback(dataset, _demo_id(page))
    _untick(page, "fused point cloud")
    _tab(page, "Scrub")
    _see(page, r"frame 0 / \d+ · [^·]+ · cached playback")
    _row_input(page, "Live sim").check()
    _see(page, r"frame 0 / \d+ · [^·]+ · live sim", "the server in live mode")
    page.mouse.click(60, 760)
    for _ in range(3):
        page.keyboard.press("ArrowRight")
    _see(page, r"frame 3 / \d+ · [^·]+ · live sim", "three live steps")
    # the live twin follows the same poses as the cached playback: the rope is drawn there
    _wait(_rope_drawn_at(page, tab, pb.particles[3]), "the live rope at frame 3")
    _row_input(page, "Live sim").uncheck()
    page.mouse.click(60, 760)
    page.keyboard.press("ArrowRight")
    _see(page, r"frame 4 / \d+ · [^·]+ · cached playback", "Live off")


def test_revision_history_view_restore_undo(own) -> None:
    """Apply twice, view revision 1 from the Revision list, restore it, undo the restore:
    each step is shown in the Fix panel (revision, node count) and is a file on disk."""
    running, page, tab, dataset = own
    demo_id = _demo_id(page)
    revs = dataset / "demos" / demo_id / "revisions"
    _click(page, "Flip over/under")
    _wait(lambda: _pending(page) == (1, "flip"), "the flip")
    _click(page, "Apply")
    _see(page, r"editing on revision 1 · 60 nodes")
    _click(page, "Select node (gizmo)")  # the Node field says 0
    _see(page, r"selected node 0\b")
    _click(page, "Insert node after selected")
    _see(page, r"61 nodes · selected node 1\b")
    _click(page, "Apply")
    _see(page, r"editing on revision 2 · 61 nodes", "the insert revision")
    _pick(page, "Revision", next(o for o in _options(page, "Revision") if o.startswith("r1 ")))
    _see(page, r"editing on revision 1 \(not latest\) · 60 nodes", "the old revision")
    _click(page, "Restore viewed revision")
    _see(page, r"editing on revision 3 · 60 nodes", "the restore revision")
    # Undo of an applied change appends the revision before it (history is never rewritten).
    _click(page, "Undo")
    _see(page, r"editing on revision 4 · 61 nodes", "undo as a new revision")
    assert sorted(p.name for p in revs.glob("0*.json")) == [f"{i:06d}.json" for i in range(1, 5)]
    _click(page, "Reviewed")
    _see(page, r"review: reviewed\b", "the review state")
    detail = httpx.get(f"{running.api_url}/api/demos/{demo_id}", timeout=30).json()
    assert detail["review"]["state"] == "reviewed"


def test_layers_recording_and_node_buttons(seen_only, tmp_path: Path) -> None:
    """Layers: unticking "simulated rope" takes the rope off the page, ticking brings it back.
    Fix: "Record to Rerun" downloads the demo's recording; Re-pair, Select, Insert and Delete
    add their edits from the buttons, Undo takes them back."""
    from core.data.store import Dataset
    from tests.rrd_reader import assert_demo_recording

    running, page, tab, dataset = seen_only
    demo_id = _demo_id(page)
    _untick(page, "fused point cloud")
    _tab(page, "Layers")
    shown = _rope_pixels(_png(page))
    page.get_by_text("simulated rope", exact=True).click()
    _wait(lambda: _rope_pixels(_png(page)) < shown * 0.1, "the rope to disappear")
    page.get_by_text("simulated rope", exact=True).click()
    _wait(lambda: _rope_pixels(_png(page)) > shown * 0.8, "the rope to come back")

    _tab(page, "Fix")
    with page.expect_download(timeout=SLOW * 1000) as dl:
        _click(page, "Record to Rerun (.rrd)")
    out = tmp_path / "from_the_tab.rrd"
    dl.value.save_as(out)
    assert_demo_recording(out, Dataset.open(dataset).demo(demo_id))

    _click(page, "Re-pair branches")
    _wait(lambda: _pending(page) == (1, "repair"), "the re-pair edit")
    _click(page, "Select node (gizmo)")
    _see(page, r"selected node 0\b")
    _click(page, "Insert node after selected")
    _wait(lambda: _pending(page) == (2, "repair, insert"), "the inserted node")
    _see(page, r"61 nodes · selected node 1\b")
    _click(page, "Delete selected node")
    _wait(lambda: _pending(page) == (3, "repair, insert, delete"), "the deleted node")
    _see(page, r"60 nodes · selected node none")
    for left in ("repair, insert", "repair", "none"):  # Undo takes them back, newest first
        _click(page, "Undo")
        _wait(lambda left=left: _pending(page)[1] == left, "a pending edit undone")


def test_a_save_warns_tabs_with_pending_edits_but_not_the_saver(own) -> None:
    """A tab's own Apply is no conflict, even when its event reaches the tab after the next
    edit was started; someone else's save is, and the tab says so.

    The order is made, not hoped for: the viewer hands service events to the tabs on one
    thread under its tab lock, which the test holds from the Apply until the next edit is
    pending. Events reach a tab in order, so once the other's warning shows, a warning about
    the own save would have shown before it."""
    running, page, tab, _ = own
    demo_id = _demo_id(page)
    _click(page, "Flip over/under")
    _wait(lambda: _pending(page) == (1, "flip"), "the flip")
    with running.viewer._lock:  # the own revision event waits until the next edit is made
        _click(page, "Apply")
        _see(page, r"editing on revision 1 ")
        _click(page, "Flip over/under")
        _wait(lambda: _pending(page) == (1, "flip"), "the next pending edit")
    body = {"base": 1, "author": "ana", "edits": [{"op": "flip", "crossing": 0}]}
    r = httpx.post(f"{running.api_url}/api/demos/{demo_id}/corrections", json=body, timeout=30)
    assert r.status_code == 200, r.text
    _wait(lambda: "ana saved revision 2" in _seen(page), "the other's save to be announced")
    own = [t for t in _seen(page).splitlines() if "saved revision 1" in t]
    assert not own, f"the tab warned about its own save: {own}"
    assert _pending(page) == (1, "flip")  # the pending edit is kept, not dropped


def test_two_tabs_are_independent_and_rest_edits_reach_open_tabs(own, browser) -> None:
    """Two tabs show two demos and two frames; a REST correction redraws the tab showing that
    demo; a node deleted and applied in the other tab is what REST then returns."""
    running, page, tab1, _ = own
    with _open_tab(running, browser) as (page2, tab2):
        assert _demo_id(page) == _demo_id(page2) == "demo_001"  # warnings first
        _pick(page2, "Demo", "demo_000 conf 0.95 · unreviewed")
        _see(page2, r"demo_000 rope ", "tab 2 to switch demo")
        assert _demo_id(page) == "demo_001"
        _tab(page2, "Scrub")
        _tab(page, "Scrub")
        page2.get_by_role("slider").first.focus()
        page2.keyboard.press("End")
        _see(page2, r"frame 29 / 29 ")
        assert _frame(page) == 0  # tab 1 did not move
        # A correction through REST shows up in the tab that has that demo open.
        _tab(page, "Fix")
        before = _skeleton(running, "demo_001")["crossings"][0]
        body = {"base": None, "author": "rest", "edits": [{"op": "flip", "crossing": 0}]}
        r = httpx.post(f"{running.api_url}/api/demos/demo_001/corrections", json=body, timeout=30)
        assert r.status_code == 200, r.text
        _see(page, r"editing on revision 1 ", "tab 1 to show the REST revision")
        want = f"C0 over@{before['s_under']:.2f}"
        _wait(lambda: _row_input(page, "Crossing").input_value().startswith(want), "the flip")
        _tab(page2, "Fix")
        _see(page2, r"editing on raw perception ")  # the other demo is untouched
        # And the reverse: an edit applied in tab 2 is what REST returns.
        box = _row_input(page2, "Node")
        box.fill("10")
        box.press("Enter")
        _click(page2, "Select node (gizmo)")
        _see(page2, r"selected node 10\b")
        _click(page2, "Delete selected node")
        _wait(lambda: _pending(page2) == (1, "delete"), "the delete")
        _click(page2, "Apply")
        _see(page2, r"editing on revision 1 · 59 nodes", "tab 2's revision")
        revs = httpx.get(f"{running.api_url}/api/demos/demo_000/revisions", timeout=30).json()
        assert [(r["number"], r["edits"]) for r in revs] == [(1, [{"op": "delete", "node": 10}])]
        assert len(_skeleton(running, "demo_000")["nodes"]) == 59


def test_token_protected_server_locks_saving_in_the_tab(
    template_dataset, launched, browser, tmp_path
):
    """Without the token, Apply is refused in the page and nothing is saved; a wrong token
    is refused; the right one unlocks and the kept edit is saved."""
    token = "tok-0123456789abcdef"
    with _serve(launched, template_dataset, tmp_path / "ds", token=token) as running:
        with _open_tab(running, browser) as (page, tab):
            revs = tmp_path / "ds" / "demos" / _demo_id(page) / "revisions"
            _click(page, "Flip over/under")
            _wait(lambda: _pending(page) == (1, "flip"), "the flip")
            _click(page, "Apply")
            # The refusal is this Apply's answer: once shown, the Apply is over.
            _wait(lambda: "needs its write token" in _seen(page), "the refusal")
            assert not list(revs.glob("0*.json")), "a tab without the token saved a revision"
            assert _pending(page) == (1, "flip")  # kept for later
            box = _row_input(page, "Write token")
            box.fill("wrong")
            box.press("Enter")
            _wait(lambda: "Wrong token" in _seen(page), "the wrong token to be refused")
            box.fill(token)
            box.press("Enter")
            _wait(lambda: "Unlocked" in _seen(page), "the right token to unlock")
            _click(page, "Apply")
            _see(page, r"editing on revision 1 ", "the revision after unlocking")
            assert (revs / "000001.json").exists()


def _magenta_pixels(img: np.ndarray) -> int:
    """Pixels tinted by the ghost rope's magenta (style.GHOST at opacity 0.45, over the red
    rope or the table)."""
    r, g, b = (img[:, :SCENE_W, k] for k in range(3))
    return int(np.sum((b - g > 60) & (r - g > 60)))


def _table_row(page, run: str) -> str | None:
    m = re.search(rf"[^\n]*\b{re.escape(run)}\b[^\n]*", _text(page))
    return None if m is None else m.group(0)


def _series_done(page, run: str) -> Callable[[], bool]:
    return lambda: bool((row := _table_row(page, run)) and "computing" not in row)


def test_compare_two_policies_side_by_side(
    compare_template: Path, launched, browser, tmp_path
) -> None:
    """The Compare tab: pick a particle run and a vision run; both rows of the numbers table
    and both L1 curves (in the policies' colours) are shown, and a rollout draws the ghost rope
    and reports its distance to the human's rope, as recomputed here from the run."""
    from app.server import compare
    from app.ui import style
    from core.data.store import Dataset
    from core.policy.run import load_run, predict_chunks

    dataset = tmp_path / "ds"
    with _serve(launched, compare_template, dataset) as running:
        with _open_tab(running, browser) as (page, tab):
            demo_id = _demo_id(page)
            _tab(page, "Compare")
            _pick(page, "Particle run", "tiny-particles")
            _pick(page, "Vision run", "tiny-vision")
            for run in ("tiny-particles", "tiny-vision"):  # the numbers table, as rendered
                _wait(_series_done(page, run), f"{run}'s finished row")
            page.locator(".uplot").last.scroll_into_view_if_needed()  # below the table
            for rgb in (style.PARTICLE_POLICY, style.VISION_POLICY):  # both curves in the plot

                def plotted(rgb=rgb) -> bool:
                    img = _png(page)[:, SCENE_W:]
                    return int(np.sum(np.abs(img - np.asarray(rgb)).max(axis=-1) < 40)) > 30

                _wait(plotted, f"the L1 curve in {style.hex_colour(rgb)}")
            shown = {s["label"]: s.get("show", True) for s in tab.panels.compare.l1_plot.series}
            assert shown == {  # no flat line for the variant without a run
                "frame": True,
                "particles L1": True,
                "vision L1": True,
                "rgbd L1": False,
                "cursor": True,
            }
            ghostless = _magenta_pixels(_png(page))
            _pick(page, "Rollout policy", "vision")
            _click(page, "Rollout")
            m = _see(
                page,
                r"vision chunk from frame (\d+) executed open-loop; mean distance to the "
                r"human's rope at frame \d+: ([\d.]+) mm",
                "the rollout's result",
            )
            t, shown_mm = int(m.group(1)), float(m.group(2))
            _wait(lambda: _magenta_pixels(_png(page)) > ghostless + 50, "the ghost rope")
            demo = Dataset.open(dataset).demo(demo_id)
            run = load_run(dataset / "runs" / "tiny-vision")
            chunk = predict_chunks(run, demo, [t], batch_size=1)[0]
            pb = _playback(dataset, demo_id)
            ghost = compare.rollout(pb.particles[t], demo.poses()[t], chunk, demo.rope_params())
            human = pb.particles[min(t + len(chunk), len(pb.particles) - 1)]
            want_mm = 1000 * float(np.mean(np.linalg.norm(human - ghost, axis=1)))
            assert shown_mm == pytest.approx(want_mm, abs=0.15), (shown_mm, want_mm)


def test_compare_shows_a_series_while_it_is_computed(
    compare_template: Path, launched, browser, tmp_path, monkeypatch
) -> None:
    """A series is shown while it is computed: the run's stored series is removed (so the tab
    computes it) and the forward passes after the warm-up and the first batch are held back (a
    gate, as a slow model on CPU would hold them; the policy itself is not the code under test)
    until the tab has shown the partial row '(computing: i/30 frames)'."""
    import core.policy.series as series

    real = series.predict_frames
    gate = threading.Event()
    calls: list[int] = []

    def held(*args, **kwargs):
        calls.append(1)
        if len(calls) > 2:  # the warm-up pass and the first batch go through
            assert gate.wait(SLOW), "the test never opened the gate"
        return real(*args, **kwargs)

    monkeypatch.setattr(series, "predict_frames", held)
    template = tmp_path / "template"
    shutil.copytree(compare_template, template)
    shutil.rmtree(template / "runs" / "tiny-vision" / "series")
    with _serve(launched, template, tmp_path / "ds") as running:
        with _open_tab(running, browser) as (page, tab):
            _tab(page, "Compare")
            _pick(page, "Vision run", "tiny-vision")
            _see(page, r"tiny-vision \(computing: \d+/30 frames\)", "the partial row")
            gate.set()
            _wait(_series_done(page, "tiny-vision"), "the finished row")


def test_train_sample_policies_from_the_compare_tab(
    compare_template: Path, launched, browser, tmp_path, monkeypatch
) -> None:
    """A dataset without runs offers "Train sample policies"; the button trains both (steps
    cut to a few here), the button goes, and the new run can be compared."""
    from app.server import compare

    monkeypatch.setattr(compare, "SAMPLE_STEPS", {"particles": 4, "vision": 2})
    dataset = tmp_path / "ds"
    with _serve(launched, compare_template, dataset, no_runs=True) as running:
        with _open_tab(running, browser) as (page, tab):
            _tab(page, "Compare")
            _click(page, "Train sample policies")
            _wait(lambda: "Sample policies trained" in _seen(page), "the training to finish")
            assert (dataset / "runs" / "sample-vision" / "model.safetensors").is_file()
            train = page.get_by_role("button", name="Train sample policies")
            _wait(lambda: not train.is_visible(), "the button to go")
            _pick(page, "Vision run", "sample-vision")
            _wait(_series_done(page, "sample-vision"), "the sample run's finished row")
