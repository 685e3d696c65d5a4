"""End to end in headless Chromium (Playwright driving Debian's /usr/bin/chromium).

The page renders the scene; a crossing flip clicked in the 3D view + "Apply" writes a
revision on disk; scrubbing moves the rope; an export from the panel loads back; the Compare
tab shows a particle and a vision policy side by side and rolls one out.
"""

from __future__ import annotations

import contextlib
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.browser

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
VIEW = {"width": 1280, "height": 800}


def _wait(cond, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@contextlib.contextmanager
def _serve_tab(
    launched, browser, template: Path, dataset: Path, no_runs: bool = False, **inspector_kw
):
    """Copy `template` (without its runs if `no_runs`) to `dataset`, serve it and open one
    tab; yields (running, page, session) once the tab shows its first demo."""
    ignore = shutil.ignore_patterns("runs") if no_runs else None
    shutil.copytree(template, dataset, ignore=ignore)
    with launched(dataset, **inspector_kw) as running:
        page = browser.new_page(viewport=VIEW)
        try:
            page.goto(running.viser_url)
            (session,) = running.viewer.wait_for_tabs(1, timeout=60)
            _wait(lambda: session.demo_id is not None, 60, "the first demo to open")
            page.get_by_text("Click on crossing").wait_for(timeout=30_000)
            yield running, page, session
        finally:
            page.close()


@pytest.fixture(scope="module")
def browser():
    if not Path(CHROMIUM).exists():
        pytest.skip("Debian's chromium is not installed (apt-get install -y chromium)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def app(template_dataset: Path, launched, browser, tmp_path_factory: pytest.TempPathFactory):
    """One inspector + tab for the module (tests run in order and build on each other)."""
    dataset = tmp_path_factory.mktemp("browser") / "ds"
    with _serve_tab(launched, browser, template_dataset, dataset) as (running, page, session):
        _wait(lambda: _camera_ready(session), 30, "the client's camera")
        time.sleep(2.0)  # first WebGL frames (software rasteriser)
        yield running, page, session, dataset


def _camera_ready(session) -> bool:
    """The browser reported its camera and it has settled where the session put it."""
    try:
        cam = session.client.camera
        look, pos = np.asarray(cam.look_at), np.asarray(cam.position)
    except AssertionError:  # not reported yet
        return False
    return bool(abs(look[2]) < 1e-3 and abs(pos[2] - 0.6) < 1e-3)


def _project(session, point: np.ndarray) -> tuple[float, float]:
    """World point -> CSS pixel in the page, from the camera the browser reported."""
    from viser import transforms as tf

    cam = session.client.camera
    R = tf.SO3(np.asarray(cam.wxyz)).as_matrix()
    p = R.T @ (np.asarray(point, float) - np.asarray(cam.position))
    fy = (VIEW["height"] / 2.0) / np.tan(cam.fov / 2.0)
    u = VIEW["width"] / 2.0 + fy * p[0] / p[2]
    v = VIEW["height"] / 2.0 + fy * p[1] / p[2]
    return float(u), float(v)


def _rope_pixels(png: bytes) -> int:
    """Pixels of the rope's red (rope_a) in a screenshot, left of the panel."""
    import io

    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)[:, :900]
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(np.sum((r > 140) & (g < 110) & (b < 100) & (r - g > 70)))


def _tab(page, name: str) -> None:
    page.get_by_role("tab", name=name).click()
    time.sleep(0.5)


def test_page_renders_the_scene(app, tmp_path: Path) -> None:
    running, page, session, _ = app
    png = page.screenshot(path=str(tmp_path / "scene.png"))
    import io

    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("L"))[:, :900]
    assert img.std() > 10, "the 3D view is blank"
    assert _rope_pixels(png) > 150, "no rope drawn"
    assert page.get_by_text("ropetwin inspector").is_visible()
    # Opening the demo sent the point cloud in float32.
    assert session.layers.roots["cloud"].visible


def test_scrubbing_moves_the_rope(app) -> None:
    running, page, session, _ = app
    _tab(page, "Scrub")
    session.panels.scrub.set_frame(0)
    time.sleep(1.0)
    first = session.layers._rope.vertices.copy()
    png0 = page.screenshot()
    slider = page.get_by_role("slider").first
    slider.focus()
    page.keyboard.press("End")
    last = session.n_frames - 1
    _wait(lambda: session.frame == last, 30, "the slider to reach the last frame")
    moved = np.abs(session.layers._rope.vertices - first).max()
    assert moved > 0.05, f"rope tube moved only {moved} m"
    time.sleep(1.5)
    png1 = page.screenshot()
    import io

    from PIL import Image

    a = np.asarray(Image.open(io.BytesIO(png0)).convert("L"))[:, :900].astype(int)
    b = np.asarray(Image.open(io.BytesIO(png1)).convert("L"))[:, :900].astype(int)
    assert np.mean(np.abs(a - b) > 30) > 0.001, "the rendered scene did not change"
    page.keyboard.press("Home")
    _wait(lambda: session.frame == 0, 30, "Home to go back to frame 0")
    # Keyboard shortcuts on the 3D view (viser commands): arrows step, Space plays/pauses.
    page.mouse.click(60, 760)
    page.keyboard.press("ArrowRight")
    _wait(lambda: session.frame == 1, 30, "ArrowRight to step one frame")
    page.keyboard.press("Space")
    _wait(lambda: session.playing and session.frame > 2, 30, "Space to start playing")
    page.keyboard.press("Space")
    _wait(lambda: not session.playing, 30, "Space to pause")
    _tab(page, "Fix")


def test_crossing_flip_through_the_ui_writes_a_revision(app) -> None:
    running, page, session, dataset = app
    demo_id = session.demo_id
    before = session.preview.to_arclength()[0]
    marker = np.asarray(before["position"]) + np.array([0, 0, 0.012])
    x, y = _project(session, marker)
    assert 0 < x < 900 and 0 < y < VIEW["height"], (x, y)
    page.mouse.click(x, y)
    _wait(lambda: len(session.pending) == 1, 15, "the click on the crossing marker")
    assert session.pending == [{"op": "flip", "crossing": 0}]
    page.get_by_role("button", name="Undo").click()
    _wait(lambda: session.pending == [], 30, "Undo")
    page.get_by_role("button", name="Redo").click()
    _wait(lambda: len(session.pending) == 1, 30, "Redo")
    page.get_by_role("button", name="Apply").click()
    rev_file = dataset / "demos" / demo_id / "revisions" / "000001.json"
    _wait(rev_file.exists, 20, f"{rev_file}")
    import json

    doc = json.loads(rev_file.read_text())
    assert doc["edits"] == [{"op": "flip", "crossing": 0}]
    assert doc["crossings"][0]["s_over"] == pytest.approx(before["s_under"])
    # The panel shows the new revision; the rebuilt playback arrives in the background.
    _wait(lambda: session.view_revision == 1, 30, "the tab to show revision 1")
    _wait(lambda: session.playback_revision == 1 and session.playback is not None, 120, "playback")


def test_export_from_the_panel_loads_back(app, tmp_path: Path) -> None:
    running, page, session, dataset = app
    _tab(page, "Export")
    out = tmp_path / "exported-npz"
    # viser's <label for> does not match its <input id>: find the input beside the label.
    row = '//label[text()="Output path"]/ancestor::div[contains(@class,"mantine-Flex-root")][1]'
    box = page.locator(f"xpath={row}//input")
    box.fill(str(out))
    box.press("Enter")
    _wait(lambda: session.panels.export.out.value == str(out), 30, "the output path to sync")
    page.get_by_role("button", name="Export", exact=True).click()
    _wait(lambda: "wrote" in session.panels.export.result.content, 60, "the export to finish")
    from core.data.store import Dataset

    files = sorted((out / "episodes").glob("*.npz"))
    assert [f.stem for f in files] == sorted(d.id for d in Dataset.open(dataset).list_demos())
    with np.load(files[0]) as z:
        assert z["particles"].shape[1:] == (100, 3)
        assert z["action"].shape[1] == 16


def test_select_and_drag_a_node_with_the_gizmo(app) -> None:
    running, page, session, _ = app
    _tab(page, "Fix")
    assert session.pending == []
    node = 45
    p0 = session.preview.nodes[node].copy()
    page.mouse.click(*_project(session, p0))
    _wait(lambda: session.selected_node == node, 30, "the click on node 45")
    _wait(lambda: session.gizmo is not None, 30, "the gizmo")
    time.sleep(1.0)
    # Drag the gizmo's x arrow (transform controls of scale 0.06 m) 3 cm along +x.
    a = p0 + np.array([0.03, 0.0, 0.0])
    (ax, ay), (bx, by) = _project(session, a), _project(session, a + np.array([0.03, 0, 0]))
    page.mouse.move(ax, ay)
    page.mouse.down()
    for k in range(1, 11):
        page.mouse.move(ax + (bx - ax) * k / 10, ay + (by - ay) * k / 10)
        time.sleep(0.05)
    page.mouse.up()
    _wait(lambda: len(session.pending) == 1, 30, "the drag to become a move edit")
    (edit,) = session.pending
    assert edit["op"] == "move" and edit["node"] == node
    moved = np.asarray(edit["position"]) - p0
    assert moved[0] > 0.01 and abs(moved[1]) < 0.005 and abs(moved[2]) < 1e-6, moved
    assert session.preview.nodes[node] == pytest.approx(edit["position"])
    page.get_by_role("button", name="Undo").click()
    _wait(lambda: session.pending == [], 30, "Undo of the move")
    session.select_node(None)


def test_live_mode_steps_the_sim_in_the_server(app) -> None:
    running, page, session, _ = app
    _tab(page, "Scrub")
    session.panels.scrub.set_frame(0)
    row = '//p[.//label[text()="Live sim"]]/ancestor::div[contains(@class,"mantine-Flex-root")][1]'
    page.locator(f"xpath={row}//input").first.check()
    _wait(lambda: session.live, 30, "the Live checkbox")
    _wait(
        lambda: session.live_sim is not None and session.live_sim.sim is not None,
        120,
        "the live sim to be built",
    )
    page.mouse.click(60, 760)
    for _ in range(3):
        page.keyboard.press("ArrowRight")
    _wait(lambda: session.frame == 3 and session.live_sim.frame == 3, 60, "three live steps")
    live = session.layers._rope.vertices.copy()
    assert np.all(np.isfinite(live))
    page.locator(f"xpath={row}//input").first.uncheck()
    _wait(lambda: not session.live, 30, "Live off")
    _tab(page, "Fix")


def test_revision_history_view_restore_undo(app) -> None:
    running, page, session, dataset = app
    _tab(page, "Fix")
    demo_id = session.demo_id
    n0 = session.service.latest_revision_number(demo_id)
    nodes_before = len(session.preview.nodes)
    session.add_edit({"op": "insert", "segment": 3})
    page.get_by_role("button", name="Apply").click()
    _wait(lambda: session.view_revision == n0 + 1, 40, "the insert revision")
    assert len(session.preview.nodes) == nodes_before + 1
    # View the previous revision from the Revision dropdown, then restore it.
    label = next(k for k, v in session.panels.fix.revision_ids.items() if v == n0)
    _pick(page, "Revision", label)
    _wait(lambda: session.view_revision == n0 and not session.follow_latest, 40, "old revision")
    assert len(session.preview.nodes) == nodes_before
    page.get_by_role("button", name="Restore viewed revision").click()
    _wait(lambda: session.view_revision == n0 + 2, 40, "the restore revision")
    assert len(session.preview.nodes) == nodes_before
    # Undo of an applied change appends the revision before it (history is never rewritten).
    page.get_by_role("button", name="Undo").click()
    _wait(lambda: session.view_revision == n0 + 3, 40, "undo as a new revision")
    assert len(session.preview.nodes) == nodes_before + 1
    files = sorted(p.name for p in (dataset / "demos" / demo_id / "revisions").glob("0*.json"))
    assert len(files) == n0 + 3
    page.get_by_role("button", name="Reviewed", exact=True).click()
    _wait(lambda: session.service.review(demo_id)["state"] == "reviewed", 30, "review")


def test_layers_recording_and_node_buttons(app, tmp_path: Path) -> None:
    """Layers: unticking "simulated rope" removes the rope from the rendered page. Fix:
    "Record to Rerun" downloads a .rrd of the demo; Re-pair, Select, Insert and Delete add
    their edits from the buttons."""
    running, page, session, dataset = app
    _tab(page, "Layers")
    shown = _rope_pixels(page.screenshot())
    page.get_by_text("simulated rope", exact=True).click()
    _wait(lambda: not session.layers.roots["rope"].visible, 20, "the rope layer to hide")
    time.sleep(1.5)  # software rendering
    hidden = _rope_pixels(page.screenshot())
    assert shown > 200 and hidden < shown * 0.3, (shown, hidden)
    page.get_by_text("simulated rope", exact=True).click()
    _wait(lambda: session.layers.roots["rope"].visible, 20, "the rope layer to come back")

    _tab(page, "Fix")
    with page.expect_download(timeout=120_000) as dl:
        page.get_by_role("button", name="Record to Rerun (.rrd)").click()
    out = tmp_path / "from_the_tab.rrd"
    dl.value.save_as(out)
    data = out.read_bytes()
    assert data[:4] == b"RRF2" and b"world/rope" in data and b"world/chunks/human" in data

    n = len(session.pending)
    page.get_by_role("button", name="Re-pair branches").click()
    _wait(lambda: len(session.pending) == n + 1, 20, "the re-pair edit")
    assert session.pending[-1]["op"] == "repair"
    page.get_by_role("button", name="Select node (gizmo)").click()
    _wait(lambda: session.selected_node == 0, 20, "node 0 selected")
    nodes = len(session.preview.nodes)
    page.get_by_role("button", name="Insert node after selected").click()
    _wait(lambda: len(session.preview.nodes) == nodes + 1, 20, "the inserted node")
    page.get_by_role("button", name="Delete selected node").click()
    _wait(lambda: len(session.preview.nodes) == nodes, 20, "the deleted node")
    assert [e["op"] for e in session.pending[-3:]][0] == "repair"
    for left in (n + 2, n + 1, n):  # Undo takes pending edits back, newest first
        page.get_by_role("button", name="Undo").click()
        _wait(lambda left=left: len(session.pending) == left, 20, "a pending edit undone")
    assert len(session.preview.to_arclength()) >= 1  # the crossing is back for later tests


def test_a_save_warns_tabs_with_pending_edits_but_not_the_saver(app, monkeypatch) -> None:
    """The revision event of a tab's own Apply can arrive after it has started its next edit:
    that is no conflict. Someone else's revision is, and the tab says so."""
    from app.server.service import Event

    running, page, session, dataset = app
    said: list[str] = []
    monkeypatch.setattr(session, "notify", lambda title, *a, **k: said.append(title))
    session.add_edit({"op": "flip", "crossing": 0})
    own = session.view_revision
    session.on_event(Event("revision", session.demo_id, {"revision": own, "author": "me"}))
    assert "Demo changed" not in said
    other = (own or 0) + 1
    session.on_event(Event("revision", session.demo_id, {"revision": other, "author": "ana"}))
    assert "Demo changed" in said
    session.undo()
    assert not session.pending


def _pick(page, label: str, option: str) -> None:
    """Choose an option of a viser dropdown (Mantine Select) by its row label."""
    row = f'//label[text()="{label}"]/ancestor::div[contains(@class,"mantine-Flex-root")][1]'
    for attempt in range(3):  # the software-rendered page can miss a click while busy
        page.locator(f"xpath={row}//input").first.click(no_wait_after=True)
        try:
            page.get_by_role("option", name=option).click(no_wait_after=True, timeout=10_000)
            return
        except Exception:
            if attempt == 2:
                raise
            page.keyboard.press("Escape")


def test_two_tabs_are_independent_and_rest_edits_reach_open_tabs(app, browser) -> None:
    import httpx

    running, page, s1, dataset = app
    page2 = browser.new_page(viewport=VIEW)
    try:
        page2.goto(running.viser_url)
        sessions = running.viewer.wait_for_tabs(2, timeout=60)
        (s2,) = [s for s in sessions if s is not s1]
        _wait(lambda: s2.demo_id is not None, 60, "tab 2 to open its first demo")
        assert s1.demo_id == s2.demo_id == "demo_001"  # warnings first
        page2.get_by_text("Click on crossing").wait_for(timeout=30_000)
        _pick(page2, "Demo", "demo_000 conf 0.95 · unreviewed")
        _wait(lambda: s2.demo_id == "demo_000", 30, "tab 2 to switch demo")
        assert s1.demo_id == "demo_001"
        f1 = s1.frame
        s2.panels.scrub.set_frame(20 if f1 != 20 else 21)
        assert s2.frame in (20, 21) and s2.frame != f1 and s1.frame == f1
        # A correction through REST shows up in the tab that has that demo open.
        before = s1.preview.to_arclength()[0]
        base = running.service.latest_revision_number("demo_001")  # 1 after the flip test
        body = {"base": base, "author": "rest", "edits": [{"op": "flip", "crossing": 0}]}
        r = httpx.post(f"{running.api_url}/api/demos/demo_001/corrections", json=body)
        assert r.status_code == 200, r.text
        new = r.json()["revision"]
        _wait(lambda: s1.view_revision == new, 40, "tab 1 to show the REST revision")
        assert s1.preview.to_arclength()[0]["s_over"] == pytest.approx(before["s_under"])
        assert s2.view_revision is None  # the other demo is untouched
        # And the reverse: an edit applied in tab 2 is what REST returns.
        s2.add_edit({"op": "delete", "node": 10})
        page2.get_by_role("button", name="Apply").click()
        _wait(lambda: s2.view_revision == 1, 40, "tab 2's revision")
        revs = httpx.get(f"{running.api_url}/api/demos/demo_000/revisions").json()
        assert [(r["number"], r["edits"]) for r in revs] == [(1, [{"op": "delete", "node": 10}])]
        sk = httpx.get(f"{running.api_url}/api/demos/demo_000/skeleton").json()
        assert len(sk["nodes"]) == 59
    finally:
        page2.close()


def test_token_protected_server_locks_saving_in_the_tab(
    template_dataset, launched, browser, tmp_path
):
    dataset = tmp_path / "ds"
    tab = _serve_tab(launched, browser, template_dataset, dataset, token="tok-0123456789abcdef")
    with tab as (running, page, s):
        revs = dataset / "demos" / s.demo_id / "revisions"
        page.get_by_role("button", name="Flip over/under").click()
        _wait(lambda: len(s.pending) == 1, 30, "the flip")
        page.get_by_role("button", name="Apply").click()
        time.sleep(1.5)
        assert not list(revs.glob("0*.json")), "a tab without the token saved a revision"
        assert len(s.pending) == 1  # kept for later
        row = '//label[text()="Write token"]/ancestor::div[contains(@class,"mantine-Flex-root")][1]'
        box = page.locator(f"xpath={row}//input")
        box.fill("wrong")
        box.press("Enter")
        _wait(lambda: s.panels.header.token_text.value == "wrong", 30, "the token field")
        assert not s.write_ok
        box.fill("tok-0123456789abcdef")
        box.press("Enter")
        _wait(lambda: s.write_ok, 30, "the right token to unlock")
        page.get_by_role("button", name="Apply").click()
        _wait(lambda: (revs / "000001.json").exists(), 40, "the revision after unlocking")


def test_compare_two_policies_side_by_side(
    compare_template: Path, launched, browser, tmp_path
) -> None:
    """The Compare tab: pick a particle run and a vision run, both chunk series are computed
    and shown (table, L1 plot, chunk lines), and a rollout puts the ghost rope beside the
    human's."""
    dataset = tmp_path / "ds"
    with _serve_tab(launched, browser, compare_template, dataset) as (running, page, session):
        _tab(page, "Compare")
        _pick(page, "Particle run", "tiny-particles")
        _pick(page, "Vision run", "tiny-vision")

        def computed(variant: str) -> bool:
            s = session.series.get(variant)
            return s is not None and s.complete

        _wait(lambda: computed("particles") and computed("vision"), 120, "both chunk series")
        for run in ("tiny-particles", "tiny-vision"):  # the numbers table, as rendered
            page.locator("td", has_text=run).first.wait_for(timeout=20_000)
        assert {"particles", "vision", "human"} <= set(session.layers._chunks)
        assert page.locator("canvas").count() >= 2  # the 3D view and the L1 plot
        t = session.frame
        shown = session.series["vision"].chunk_at(t)
        assert shown is not None and shown.shape == (20, 16)
        _pick(page, "Rollout policy", "vision")
        page.get_by_role("button", name="Rollout").click()
        page.get_by_text("Rollout done").first.wait_for(timeout=120_000)
        ghost = session.ghost
        assert ghost is not None and ghost.shape == (100, 3) and np.isfinite(ghost).all()
        page.get_by_text("vision chunk from frame").first.wait_for(timeout=20_000)


def test_compare_shows_a_series_while_it_is_computed(
    compare_template: Path, launched, browser, tmp_path, monkeypatch
) -> None:
    """A slow policy (each forward pass held back 1 s, as a big vision model on CPU) shows
    its first frames' chunks and '(computing: i/n frames)' long before the series ends (the
    run's stored series removed, so the tab computes it)."""
    import core.policy.series as series

    real = series.predict_frames

    def slow(*args, **kwargs):
        time.sleep(1.0)
        return real(*args, **kwargs)

    monkeypatch.setattr(series, "predict_frames", slow)
    dataset = tmp_path / "ds"
    template = tmp_path / "template"
    shutil.copytree(compare_template, template)
    shutil.rmtree(template / "runs" / "tiny-vision" / "series")
    with _serve_tab(launched, browser, template, dataset) as (running, page, session):
        _tab(page, "Compare")
        _pick(page, "Vision run", "tiny-vision")
        page.get_by_text("(computing:").first.wait_for(timeout=30_000)
        part = session.series["vision"]
        assert part is not None and not part.complete and part.done >= 1
        assert part.chunk_at(0) is not None and part.chunk_at(part.done) is None
        _wait(lambda: session.series["vision"].complete, 120, "the whole series")
        page.locator("td", has_text="tiny-vision").first.wait_for(timeout=20_000)
        _wait(lambda: page.get_by_text("(computing:").count() == 0, 20, "the final table")


def test_train_sample_policies_from_the_compare_tab(
    compare_template: Path, launched, browser, tmp_path, monkeypatch
) -> None:
    """A dataset without runs (the README's sample) offers "Train sample policies"; the button
    trains both (steps cut to a few here), lists them, and the new run can be compared."""
    from app.server import compare

    monkeypatch.setattr(compare, "SAMPLE_STEPS", {"particles": 4, "vision": 2})
    dataset = tmp_path / "ds"
    with _serve_tab(launched, browser, compare_template, dataset, no_runs=True) as (
        running,
        page,
        session,
    ):
        _tab(page, "Compare")
        page.get_by_role("button", name="Train sample policies").click()
        page.get_by_text("Sample policies trained").first.wait_for(timeout=180_000)
        assert (dataset / "runs" / "sample-vision" / "model.safetensors").is_file()
        _wait(lambda: not session.panels.compare.train_btn.visible, 20, "the button to go")
        _pick(page, "Vision run", "sample-vision")
        _wait(lambda: session.series["vision"] is not None, 60, "the sample run's series")
        _wait(lambda: session.series["vision"].complete, 120, "the whole series")
