"""The Compare tab in headless Chromium with chunk series stored with the runs: a stored
series shows without computing; a missing one is computed from the frame on screen outwards."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import pytest
from browser_kit import serve_tab as _serve_tab
from browser_kit import wait_for as _wait
from test_browser import _pick, _tab

pytestmark = pytest.mark.browser


def _mtimes(run_dir: Path) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in (run_dir / "series").glob("*")}


def test_compare_shows_the_runs_stored_series(
    compare_template: Path,
    launched,
    browser,
    tmp_path,
) -> None:
    dataset = tmp_path / "ds"
    with _serve_tab(launched, browser, compare_template, dataset) as (running, page, session):
        runs = {v: dataset / "runs" / f"tiny-{v}" for v in ("particles", "vision")}
        before = {v: _mtimes(d) for v, d in runs.items()}
        assert all(f"{session.demo_id}.npz" in b for b in before.values())
        _tab(page, "Compare")
        _pick(page, "Particle run", "tiny-particles")
        _pick(page, "Vision run", "tiny-vision")
        _wait(lambda: all(session.series.get(v) is not None for v in runs), 60, "both series")
        for v in runs:
            s = session.series[v]
            assert s.origin == "stored" and s.complete, v
            assert s.chunk_at(session.frame) is not None
        stored = page.get_by_text("(stored with the run)")
        _wait(lambda: stored.count() == 2, 60, "both rows marked as stored with the run")
        assert page.get_by_text("(computing:").count() == 0
        assert {v: _mtimes(d) for v, d in runs.items()} == before  # nothing recomputed


def test_a_missing_series_is_computed_from_the_viewed_frame(
    compare_template: Path,
    launched,
    browser,
    tmp_path,
    monkeypatch,
) -> None:
    """No stored series and a slow policy (each forward pass of 4 frames held back 1 s, as a
    big vision model on CPU): with the tab at frame 20, the first chunks shown are around frame
    20, the table says '(computing: i/n frames)', and the finished series is then stored."""
    import core.policy.series as series

    real = series.predict_frames

    def slow(*args, **kwargs):
        time.sleep(1.0)
        return real(*args, **kwargs)

    monkeypatch.setattr(series, "predict_frames", slow)
    monkeypatch.setattr(series, "default_batch_size", lambda config, device: 4)  # 8 passes
    dataset = tmp_path / "ds"
    template = tmp_path / "template"
    shutil.copytree(compare_template, template)
    shutil.rmtree(template / "runs" / "tiny-vision" / "series")
    with _serve_tab(launched, browser, template, dataset) as (running, page, session):
        session.show_frame(20)
        _tab(page, "Compare")
        _pick(page, "Vision run", "tiny-vision")
        page.get_by_text("(computing:").first.wait_for(timeout=30_000)
        part = session.series["vision"]
        assert part is not None and not part.complete and part.origin == "computed"
        assert part.chunk_at(20) is not None and part.chunk_at(0) is None
        have = [t for t in range(len(part.chunks)) if part.has(t)]
        assert max(abs(t - 20) for t in have) <= len(have) // 2 + 1  # around frame 20
        _wait(lambda: session.series["vision"].complete, 120, "the whole series")
        _wait(lambda: page.get_by_text("(computing:").count() == 0, 20, "the final table")
        stored = dataset / "runs" / "tiny-vision" / "series" / f"{session.demo_id}.npz"
        _wait(stored.is_file, 20, "the series stored with the run")
