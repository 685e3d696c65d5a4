"""A rebuild after Apply streams its playback: the job's partials are the frames simulated so
far (equal to the finished playback's first frames), the last one is the finished playback,
one Apply simulates once, and the server warms a sim for the dataset's rope when it starts."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from app.server.service import InspectorService
from app.server.streaming import PartialPlayback
from core.sim import playback as sim_playback
from core.sim.kernels import WARP_LOCK

FLIP = [{"op": "flip", "crossing": 0}]


def _collect(service: InspectorService) -> list[tuple[int, PartialPlayback, np.ndarray]]:
    """(job id, partial, a copy of its particles) for every partial a listener hears."""
    seen: list[tuple[int, PartialPlayback, np.ndarray]] = []

    def hear(job) -> None:
        part = job.partial
        if isinstance(part, PartialPlayback) and (not seen or seen[-1][1] is not part):
            seen.append((job.id, part, np.array(part.playback.particles)))

    service.add_job_listener(hear)
    return seen


def test_a_rebuild_hands_on_the_frames_so_far_then_the_whole_playback(dataset: Path) -> None:
    service = InspectorService(dataset)
    seen = _collect(service)
    with WARP_LOCK:  # the rebuild waits at its sim until both requests are in
        out = service.submit_corrections("demo_000", None, "t", FLIP)
        job = service.job(out["job"])
        again = service.rebuild_playback("demo_000")  # a tab hearing of the revision asks too
        assert again is job and not job.rerun, "asking for the same revision runs it again"
    assert job.wait(300) and job.state == "done", job.error
    final = service.playback("demo_000")
    assert final is not None and len(final) == 30
    parts = [(p, copy) for jid, p, copy in seen if jid == job.id]
    assert all(p.demo_id == "demo_000" and p.revision == out["revision"] for p, _ in parts)
    assert all(p.total == 30 for p, _ in parts)
    assert parts[0][0].done == 1, "frame 0 is not handed on at once"
    assert parts[-1][0].playback is final and parts[-1][0].complete
    done = [p.done for p, _ in parts]
    assert done == sorted(done) and len(set(done)) == len(done)
    assert all(not p.complete for p, _ in parts[:-1])
    for part, copy in parts:
        np.testing.assert_array_equal(copy, final.particles[: part.done])
        np.testing.assert_array_equal(part.playback.grasped, final.grasped[: part.done])
    starts = [p for p, _ in parts if p.done == 1]
    assert len(starts) == 1, f"one Apply simulated {len(starts)} times"


def test_a_newer_revision_reruns_the_rebuild_and_streams_it_too(dataset: Path) -> None:
    service = InspectorService(dataset)
    seen = _collect(service)
    with WARP_LOCK:
        first = service.submit_corrections("demo_000", None, "t", FLIP)
        second = service.submit_corrections("demo_000", first["revision"], "t", FLIP)
        assert second["job"] == first["job"]
        assert service.job(first["job"]).rerun
    job = service.job(first["job"])
    assert job.wait(300) and job.state == "done", job.error
    assert job.result == second["revision"]
    revs = [p.revision for _, p, _ in seen]
    assert revs[-1] == second["revision"] and seen[-1][1].complete
    # the tab's check: the second revision's frames never mix with the first's
    tail = [p for _, p, _ in seen if p.revision == second["revision"]]
    assert tail[0].done == 1


def test_the_server_warms_a_sim_for_the_datasets_rope_at_start(dataset: Path, launched) -> None:
    import time

    sim_playback._warm.clear()
    with launched(dataset) as running:
        end = time.monotonic() + 300
        while not sim_playback._warm and time.monotonic() < end:  # nothing asked for it
            time.sleep(0.1)
        (key,) = sim_playback._warm
        assert "rope_a" in key and ", 100, " in key
        (sim,) = sim_playback._warm[key]
        out = running.service.submit_corrections("demo_000", None, "t", FLIP)
        rebuild = running.service.job(out["job"])
        assert rebuild.wait(300) and rebuild.state == "done", rebuild.error
        assert sim_playback._warm[key] == [sim], "the first Apply built its own sim"


def test_the_tab_shows_the_new_playback_as_it_arrives_then_whole(dataset: Path, launched) -> None:
    """A headless viser client (what a browser tab receives) clicks Apply at frame 20: it is
    sent the new revision's first frames while the rest is simulated ("new playback 1/30
    frames"), then the whole playback at the frame it was at."""
    import sys
    import threading

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "reliability"))
    from reliability_ws import ViserWsClient

    with launched(dataset) as running:
        tab = ViserWsClient(running.viewer.server.get_port()).connect()
        try:
            tab.wait_for_gui("Apply", timeout=240)
            first = tab.wait_until(
                lambda: next(
                    (o for o in tab.prop("Crossing", "options") or () if str(o).startswith("C")),
                    None,
                ),
                "the Fix panel's crossings",
                240,
            )
            tab.set_slider("Frame", 20)
            tab.wait_until(lambda: tab.text_seen(r"frame \*\*20\*\* / 29 · .* cached"), "frame 20")
            tab.set_slider("Crossing", first)
            tab.wait_until(lambda: tab.prop("Crossing", "value") == first, "the crossing picked")
            seen_at: list[int] = []
            held = threading.Event()

            def hold(job) -> None:  # keep the rebuild at its first partial until the tab has it
                part = job.partial
                if isinstance(part, PartialPlayback) and not part.complete and not held.is_set():
                    held.set()
                    seen_at.append(
                        tab.wait_until(
                            lambda: tab.text_seen(rf"new playback {part.done}/30 frames"),
                            "the partial playback in the tab",
                            240,
                        )
                    )

            running.service.add_job_listener(hold)
            start = len(tab.texts)
            tab.click("Flip over/under")
            tab.wait_until(lambda: tab.markdown_with("pending edits (1)"), "the pending flip", 240)
            tab.click("Apply")
            whole = tab.wait_until(
                lambda: tab.text_seen(r"frame \*\*20\*\* / 29 · .* cached playback", start),
                "the whole new playback at frame 20",
                240,
            )
            assert seen_at and start <= seen_at[0] < whole, "no partial before the whole playback"
            partial = tab.texts[seen_at[0]][1]
            assert re.search(r"frame \*\*0\*\* / 0 · ", partial), partial  # its only frame
            demo = running.service.list_demos()[0]["id"]  # the demo a new tab opens
            assert len(running.service.revisions(demo)) == 1
            assert len(running.service.playback(demo)) == 30
        finally:
            tab.close()
