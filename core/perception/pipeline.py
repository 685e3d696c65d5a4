"""`perceive`: snapshot -> fused cloud -> table plane -> skeleton -> crossings -> N particles.

Stages live in their own modules (segmentation, fusion, centerline, crossings, ordering,
overunder, lift, skeleton); this module runs them in order, times each one and collects the
warnings a person should check.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from core.data.polyline import cumulative_arc_length, length_problem, resample_polyline
from core.perception.errors import PerceptionError
from core.perception.result import Diagnostics, PerceptionResult, PointCloud
from core.perception.skeleton import Crossing, Skeleton


def load_snapshot(path: str | os.PathLike[str]):
    """Read and validate a snapshot folder (this is core.data.snapshot.read_snapshot)."""
    from core.data.snapshot import read_snapshot

    return read_snapshot(path)


# the clock of the per-stage timings: wall time (what a person waits); a benchmark may set
# time.process_time to see the CPU each stage costs whatever else runs on the machine
STAGE_CLOCK = time.perf_counter


class _Timer:
    def __init__(self) -> None:
        self.ms: dict[str, float] = {}
        self._t = STAGE_CLOCK()
        self._t0 = self._t

    def lap(self, name: str) -> None:
        now = STAGE_CLOCK()
        self.ms[name] = round(1000.0 * (now - self._t), 2)
        self._t = now

    def total(self) -> None:
        self.ms["total"] = round(1000.0 * (STAGE_CLOCK() - self._t0), 2)


def _end_visible(views, end: np.ndarray, margin: float = 8.0) -> bool:
    for v in views:
        uv, z = v.project(end[None])
        H, W = v.depth.shape
        x, y = uv[0]
        if z[0] > 0 and margin <= x < W - margin and margin <= y < H - margin:
            return True
    return False


def _extend_end(
    xy: np.ndarray, mask: np.ndarray, at_end: bool, span: float, max_len: float
) -> np.ndarray:
    """Extend a path end along its tangent to the edge of the rope footprint.

    The medial axis stops about a radius short of a rope tip (more where pruning took a
    forked tip), while the rope itself ends where its footprint ends.
    """
    from core.perception.ordering import end_tangent

    if len(xy) < 3:
        return xy
    t = end_tangent(xy, at_end, span)
    p0 = xy[-1] if at_end else xy[0]
    direction = t if at_end else -t
    H, W = mask.shape
    # half-pixel steps along the tangent while they stay on the footprint
    q = p0[None, :2] + (0.5 * np.arange(1, int(2 * max_len) + 1))[:, None] * direction[None]
    c = np.rint(q).astype(np.int64)
    inside = (c[:, 0] >= 0) & (c[:, 0] < W) & (c[:, 1] >= 0) & (c[:, 1] < H)
    on = inside.copy()
    on[inside] = mask[c[inside, 1], c[inside, 0]]
    stop = int(np.argmin(on)) if not on.all() else len(on)
    steps = q[:stop]
    steps = steps[1::2] if len(steps) > 2 else steps
    if not len(steps):
        return xy
    ext = steps
    return np.concatenate([xy, ext]) if at_end else np.concatenate([ext[::-1], xy])


def _wide_stretches(dt: np.ndarray, g, width: float) -> list[np.ndarray]:
    """Centres of skeleton stretches (longer than a rope width) where the footprint is much
    wider than one rope: strands lying side by side in contact, merged into one blob.
    `dt`: the footprint's distance to the background (`distance_px`)."""
    from scipy import ndimage

    out = []
    for e in g.edges.values():
        xy = np.rint(e.pts).astype(int)
        wide = 2.0 * dt[xy[:, 1], xy[:, 0]] > 1.6 * width + 1.0
        if not wide.any():
            continue
        lab, n = ndimage.label(wide)
        for k in range(1, n + 1):
            idx = np.nonzero(lab == k)[0]
            if len(idx) > width:
                out.append(e.pts[idx[len(idx) // 2]])
    return out


@dataclass
class _Run:
    """What the stages of one `perceive` call add to: timings, warnings, the numbers behind
    decisions; `src` names the snapshot in errors."""

    src: str
    timer: _Timer = field(default_factory=_Timer)
    warnings: list[str] = field(default_factory=list)
    info: dict = field(default_factory=dict)


@dataclass
class _Footprint:
    """The rope's footprint on the table plane: raster, cleaned mask, its skeleton graph."""

    frame: Any  # PlaneFrame
    raster: Any  # Raster
    clean: np.ndarray  # (H, W) bool
    width: float  # rope width in cells
    graph: Any  # Graph of the mask's medial axis
    contact: list[np.ndarray]  # centres of stretches where strands lie side by side
    dt: np.ndarray  # (H, W) distance to the background, in cells (`distance_px`)


def perceive(
    snap,
    n_particles: int = 100,
    segmenter: str = "auto",
    sam2_checkpoint: str | os.PathLike[str] | None = None,
    cell: float = 0.001,
    max_gap: float = 0.08,
    rope_length: float | None = None,
) -> PerceptionResult:
    """Rope state from a snapshot (a `Snapshot` or a folder path): see PerceptionResult.

    `segmenter`: "auto" (mask.png when every view has one, else "plane"), "plane", "mask",
    "sam2" (needs `sam2_checkpoint`). `cell` is the table-plane raster size in metres;
    `max_gap` (m) is the longest gap between rope pieces that is bridged. With the rope's
    `rope_length` [m] known, a rope perceived much shorter or longer is a warning.
    Raises PerceptionError when no trustworthy answer exists; otherwise problems the
    diagnostics know about are listed in `result.diagnostics.warnings`.
    """
    from core.perception.lift import smooth_path

    if isinstance(snap, (str, os.PathLike)):
        snap = load_snapshot(snap)
    if n_particles < 2:
        raise PerceptionError("resample", f"n_particles must be >= 2, got {n_particles}")
    run = _Run(str(getattr(snap, "path", "")))
    views = _load(snap, run)
    plane = _table_plane(snap, views, run)
    sel = _segment(snap, views, plane, segmenter, sam2_checkpoint, run)
    P, C, F = _fuse(views, sel, plane, cell, run)
    fp = _footprint(P, F, plane, cell, run)
    junctions, blobs = _junctions(fp, cell, run)
    path = _order(fp, junctions, blobs, cell, max_gap, run)
    xy = smooth_path(path.pts, sigma=2.0)
    diameter = _diameter(xy, path, fp, cell, run)
    decisions, hidden, resting = _over_under(xy, path, junctions, fp, diameter, run)
    nodes, shift = _lift(xy, path, hidden, resting, fp, diameter, run)
    if rope_length is not None:
        why = length_problem(nodes, rope_length, "perceived rope")
        if why is not None:
            unseen = "part of it was not seen (strands in contact, a piece dropped)"
            run.warnings.append(f"{why}: {unseen}")
    return _result(nodes, shift, decisions, path, junctions, views, (P, C), n_particles, run)


def _load(snap, run: _Run) -> list:
    """The snapshot's views (warnings about unusable ones)."""
    from core.perception.fusion import load_views

    views, w = load_views(snap)
    run.warnings += w
    if len(views) == 1:
        run.warnings.append(
            "single view: the rope's far side and strands under others are not seen; "
            "over/under and hidden parts are less reliable"
        )
    run.timer.lap("load")
    return views


def _table_plane(snap, views: list, run: _Run):
    """The table plane fitted to every view's points."""
    from core.perception.fusion import fit_table_plane

    try:
        plane = fit_table_plane(views, up=getattr(snap, "up", None))
    except PerceptionError as exc:
        raise PerceptionError(exc.stage, exc.reason, run.src) from None
    run.info["plane"] = {
        "normal": plane.normal.tolist(),
        "d": plane.d,
        "inlier_fraction": plane.inlier_fraction,
        "noise_m": plane.noise,
    }
    run.timer.lap("plane")
    return plane


def _segment(snap, views: list, plane, segmenter: str, sam2_checkpoint, run: _Run) -> dict:
    """Rope pixels per view (flat indices); PerceptionError when no view shows any rope."""
    from core.perception.segmentation import make_segmenter

    seg = make_segmenter(segmenter, snap, sam2_checkpoint)
    masks = seg.segment(snap, views, plane)
    run.warnings += seg.warnings
    run.info["segmenter"] = seg.name
    # flat indices of each view's rope pixels (every segmenter marks only pixels with depth)
    sel = {v.name: np.flatnonzero(masks[v.name]) for v in views}
    n_px = {name: len(idx) for name, idx in sel.items()}
    run.info["rope_pixels"] = n_px
    if sum(n_px.values()) == 0:
        raise PerceptionError(
            "segmentation",
            f"no rope found: no pixel of any view was segmented as rope ({seg.name})",
            run.src,
        )
    for name, k in n_px.items():
        if k == 0:
            run.warnings.append(f"camera {name}: no rope pixel segmented")
    run.timer.lap("segmentation")
    return sel


def _fuse(views: list, sel: dict, plane, cell: float, run: _Run):
    """The rope points of every view fused into one cloud: (points, colours, footprints)."""
    from core.perception.fusion import fuse_points

    pts, cols, fps = zip(*(v.samples(sel[v.name], plane.normal) for v in views), strict=True)
    P, C, F = fuse_points(list(pts), list(cols), list(fps), voxel=cell * 1.5)
    if len(P) < 50:
        raise PerceptionError(
            "fusion", f"only {len(P)} rope points after fusion: too few for a rope", run.src
        )
    run.timer.lap("fusion")
    return P, C, F


def _footprint(P: np.ndarray, F: np.ndarray, plane, cell: float, run: _Run) -> _Footprint:
    """The cloud rasterised on the table plane, cleaned, and its medial-axis graph."""
    from core.perception.centerline import PlaneFrame, clean_mask, mask_graph, rasterise

    frame = PlaneFrame.from_plane(plane.normal, plane.d)
    uvh = frame.to_plane(P)
    raster = rasterise(uvh, cell, footprint=F)
    clean, width = clean_mask(raster.occupancy)
    if not clean.any():
        raise PerceptionError(
            "centerline",
            "no rope found: only specks stand off the table (nothing rope-sized)",
            run.src,
        )
    from core.perception.centerline import distance_px

    dt = distance_px(clean)
    g = mask_graph(clean, width, dt)
    longest = max((e.length for e in g.edges.values()), default=0.0) * cell
    if longest < 0.03:
        raise PerceptionError(
            "centerline",
            f"no rope found: the longest piece standing off the table is {1000 * longest:.0f} mm",
            run.src,
        )
    contact = _wide_stretches(dt, g, width)
    for xy_c in contact:
        uv = raster.to_uv(xy_c[None])[0]
        run.warnings.append(
            f"strands lying in contact near (u, v) = ({uv[0]:.3f}, {uv[1]:.3f}) m: the footprint "
            "is wider than one rope there, so the centerline and crossings nearby are unreliable"
        )
    run.info["contact_regions"] = len(contact)
    run.timer.lap("centerline")
    return _Footprint(frame, raster, clean, width, g, contact, dt)


def _junctions(fp: _Footprint, cell: float, run: _Run) -> tuple[dict, list]:
    """Junctions of the graph (crossings, touches, ends) and the upper blobs (strands lying on
    strands). Strands keep their height through a crossing (the upper one stays up): branches
    are paired by height as well as by straightness."""
    from core.perception.centerline import local_width
    from core.perception.crossings import find_junctions
    from core.perception.layers import on_stacked, stacked_fraction, upper_blobs

    g, raster, width = fp.graph, fp.raster, fp.width
    edge_pts = np.concatenate([e.pts for e in g.edges.values()])
    h_all = raster.height_at(edge_pts)
    d0 = float(np.nanmedian(h_all)) if np.isfinite(h_all).any() else width * cell

    def branch_height(pts: np.ndarray) -> float:
        seg = pts[int(0.8 * width) : int(3 * width) + 1]
        h = np.sort(raster.height_at(seg))
        h = h[: np.searchsorted(h, np.inf, side="right")]  # NaN sorts last
        k = len(h)
        return float(h[k // 2] if k % 2 else (h[k // 2 - 1] + h[k // 2]) / 2) if k else np.nan

    def arm_top(pts: np.ndarray) -> float:
        """Highest top just off a junction (0.3-1.2 widths): a strand climbing onto another."""
        h = raster.height_at(pts[int(0.3 * width) : int(1.2 * width) + 1])
        return float(np.nanmax(h)) if np.isfinite(h).any() else float("nan")

    blobs, blob_labels = upper_blobs(fp.clean, raster.height_max(1), d0, width)
    junctions = find_junctions(
        g,
        width,
        expected_ends=2,
        branch_value=branch_height,
        value_scale=0.25 * d0,
        stacked_cover=lambda pts: stacked_fraction(blob_labels, pts),
        arm_value=arm_top,
        local_width=lambda pts: local_width(fp.dt, pts),
        stacked_at=lambda pts: on_stacked(blob_labels, pts),
    )
    run.timer.lap("crossings")
    return junctions, blobs


def _order(fp: _Footprint, junctions: dict, blobs: list, cell: float, max_gap: float, run: _Run):
    """One path from end to end through the junctions (re-paired jointly where strands are
    pressed together); warnings where the order is unreliable."""
    from core.perception.ordering import chain_paths, order_one_rope

    g, width, raster, warnings = fp.graph, fp.width, fp.raster, run.warnings
    paths, repaired = order_one_rope(g, junctions, width)
    if repaired:
        warnings.append(
            f"re-paired the strands at {repaired} crossing(s) so the rope is one piece from end "
            "to end (the straightest pairing there gave a ring or loose pieces)"
        )
    path, w = chain_paths(paths, width, max_gap / cell)
    warnings += w
    for j in junctions.values():
        if j.kind == "crossing" and j.margin < 0.3:
            uv = raster.to_uv(j.pos[None])[0]
            warnings.append(
                f"ambiguous strand pairing at a crossing near (u, v) = ({uv[0]:.3f}, {uv[1]:.3f}) m"
            )
    run.info["touches"] = sum(1 for j in junctions.values() if j.kind == "touch")
    inner_touch = run.info["touches"] - sum(k == "touch" for k in (path.start_kind, path.end_kind))
    if inner_touch > 0:
        warnings.append(
            f"{inner_touch} place(s) where a strand seems to end against another strand inside "
            "the rope (strands in contact?): the order and crossings there are unreliable"
        )
    # strands pressed together (a tight knot): when the standard route shows trouble and the
    # height shows strands lying on strands, choose the pairings at those junctions jointly
    n_cross = sum(1 for j in junctions.values() if j.kind == "crossing")
    ambiguous = any(j.kind == "crossing" and j.margin < 0.3 for j in junctions.values())
    trouble = bool(fp.contact) or inner_touch > 0 or bool(repaired) or ambiguous
    trouble = trouble or any("gap" in x for x in w)
    if trouble or n_cross > 0:
        n_blobs = len(blobs)
        run.info["upper_blobs"] = n_blobs
        # each crossing junction should sit on an upper blob (a strand lying on a strand)
        off_blob = (
            any(
                min(float(np.linalg.norm(j.pos - b.centre)) for b in blobs) > 1.5 * width
                for j in junctions.values()
                if j.kind == "crossing"
            )
            if blobs
            else False
        )
        if n_blobs and (trouble or off_blob or n_cross != n_blobs):
            from core.perception.layers import pair_by_bending

            found = pair_by_bending(g, junctions, blobs, width)
            if found is not None:
                path, w = chain_paths(found, width, max_gap / cell)
                run.info["bending_paired"] = True
                warnings.append(
                    f"strands in contact at {n_blobs} crossing(s) (height blobs): strands paired "
                    "there jointly for one smooth open rope (straightest pairing is unreliable)"
                )
    run.timer.lap("ordering")
    return path


def _diameter(xy: np.ndarray, path, fp: _Footprint, cell: float, run: _Run) -> float:
    """Rope diameter from the top heights away from crossings (resting on the table)."""
    width = fp.width
    s_px = cumulative_arc_length(np.asarray(xy, dtype=np.float64))
    near_cross = np.zeros(len(xy), bool)
    for p in path.passes:
        near_cross |= np.abs(s_px - s_px[min(p.index, len(xy) - 1)]) < 3 * width
    top = fp.raster.height_at(xy, radius=1)
    ok = np.isfinite(top) & ~near_cross
    diameter = float(np.median(top[ok])) if ok.sum() > 10 else width * cell
    diameter = max(diameter, 2 * cell)
    run.info["rope_diameter_m"] = diameter
    run.info["rope_width_m"] = width * cell
    return diameter


def _over_under(xy: np.ndarray, path, junctions: dict, fp: _Footprint, diameter: float, run):
    """Which strand is over at each crossing the path passes twice: (decisions, hidden,
    resting), the latter marking path points under another strand (and lying on the table)."""
    from core.perception.ordering import refine_crossing
    from core.perception.overunder import OverUnder, decide, hidden_indices

    width = fp.width
    by_junction: dict[int, list] = {}
    for p in path.passes:
        if junctions.get(p.junction) is not None and junctions[p.junction].kind == "crossing":
            by_junction.setdefault(p.junction, []).append(p)
    decisions = []
    hidden = np.zeros(len(xy), bool)
    resting = np.zeros(len(xy), bool)
    win = int(4 * width)
    for jn, plist in by_junction.items():
        for a in range(len(plist)):
            for b in range(a + 1, len(plist)):
                pa, pb = plist[a], plist[b]
                if pa.pair == pb.pair:
                    continue
                ia, ib = min(pa.index, len(xy) - 1), min(pb.index, len(xy) - 1)
                ia, ib = refine_crossing(xy, ia, ib, int(3 * width))
                jj = junctions[jn]
                if jj.upper is not None:  # one strand lies on the other: known from the layers
                    conf = float(np.tanh(jj.upper_margin / max(0.25 * diameter, 1e-4)))
                    ou = OverUnder(pa.pair == jj.upper, conf, float("nan"), float("nan"))
                else:
                    ou = decide(fp.raster, xy, ia, ib, width, diameter)
                i_over, i_under = (ia, ib) if ou.a_over else (ib, ia)
                over_pts = xy[max(i_over - win, 0) : i_over + win + 1]
                under = hidden_indices(xy, i_under, over_pts, width)
                hidden[under] = True
                if jj.upper is not None:  # the lower of two stacked strands lies on the table
                    resting[under] = True
                decisions.append((jn, i_over, i_under, ou))
    if sum(len(v) for v in by_junction.values()) and not decisions:
        run.warnings.append("crossing junctions found but the rope passes them only once")
    run.timer.lap("over_under")
    return decisions, hidden, resting


def _lift(xy, path, hidden, resting, fp: _Footprint, diameter: float, run: _Run):
    """The path's free ends extended to the footprint's tips, then lifted into 3D (hidden
    stretches under their upper strand): (nodes (M, 3), points added at the start)."""
    from core.perception.lift import lift_path

    width, clean = fp.width, fp.clean
    # ends: the medial axis stops short of each tip; the footprint does not
    n0 = len(xy)
    if path.start_kind == "free":
        xy = _extend_end(xy, clean, False, 2 * width, 2 * width)
    shift = len(xy) - n0
    hidden = np.concatenate([np.zeros(shift, bool), hidden])
    resting = np.concatenate([np.zeros(shift, bool), resting])
    n1 = len(xy)
    if path.end_kind == "free":
        xy = _extend_end(xy, clean, True, 2 * width, 2 * width)
    hidden = np.concatenate([hidden, np.zeros(len(xy) - n1, bool)])
    resting = np.concatenate([resting, np.zeros(len(xy) - n1, bool)])
    nodes, _ = lift_path(fp.raster, fp.frame, xy, hidden, 0.5 * diameter, resting=resting)
    run.timer.lap("lift")
    return nodes, shift


def crossings_in_direction(
    nodes: np.ndarray, decisions: list, stacked: list[bool], shift: int = 0
) -> tuple[np.ndarray, list[Crossing], list[str], bool]:
    """Crossings as arc-length fractions along the rope in its canonical direction (from the
    end with the smaller world x, then y), and the warnings about doubtful ones.

    The warnings are written after the direction is fixed, so the fractions they name are the
    ones the crossings (and the inspector's labels) carry. `decisions` are (junction, i_over,
    i_under, OverUnder) with point indices before `shift` points were added at the start;
    `stacked[i]` says decision i comes from strands lying on each other. Returns (nodes,
    crossings, warnings, flipped).
    """
    s = cumulative_arc_length(np.asarray(nodes, dtype=np.float64))
    frac = s / s[-1] if s[-1] > 0 else s
    flipped = bool((nodes[-1][0], nodes[-1][1]) < (nodes[0][0], nodes[0][1]))
    if flipped:
        frac = 1.0 - frac  # indexed as the points were found; fractions from the other end
    found = []
    for (_, i_over, i_under, ou), on_top in zip(decisions, stacked, strict=True):
        io, iu = i_over + shift, i_under + shift
        pos = 0.5 * (nodes[io] + nodes[iu])
        found.append((Crossing(float(frac[io]), float(frac[iu]), pos, ou.confidence), ou, on_top))
    if flipped:
        nodes = nodes[::-1].copy()
    found.sort(key=lambda x: min(x[0].s_over, x[0].s_under))
    warnings = []
    for i, (c, ou, on_top) in enumerate(found):
        if ou.confidence >= 0.5:
            continue
        where = f"ambiguous over/under at C{i} (s = {c.s_over:.2f} over / {c.s_under:.2f} under)"
        if on_top:
            warnings.append(
                f"{where}: strands lie on each other there and their tops just off the stacked "
                "stretch are alike"
            )
        else:
            warnings.append(
                f"{where}: heights {1000 * ou.height_a:.1f} vs {1000 * ou.height_b:.1f} mm"
            )
    return nodes, [c for c, _, _ in found], warnings, flipped


def _result(nodes, shift, decisions, path, junctions, views, cloud, n_particles, run: _Run):
    """Crossings as arc-length fractions, the canonical direction, end warnings, particles."""
    warnings = run.warnings
    s = cumulative_arc_length(np.asarray(nodes, dtype=np.float64))
    stacked = [junctions[jn].upper is not None for jn, *_ in decisions]
    nodes, crossings, w, flipped = crossings_in_direction(nodes, decisions, stacked, shift)
    warnings += w
    if flipped:
        path = path.reversed()
    for k, (end, kind) in enumerate(((nodes[0], path.start_kind), (nodes[-1], path.end_kind))):
        if not _end_visible(views, end):
            warnings.append(
                f"rope end {k} (s = {k}) lies at the edge of every view: the rope may continue "
                "outside the images"
            )
        if kind == "touch":
            warnings.append(f"rope end {k} (s = {k}) touches the rope: check that end")
    particles = resample_polyline(np.asarray(nodes, dtype=np.float64), n_particles)
    run.timer.lap("resample")
    run.timer.total()
    run.info["rope_length_m"] = float(s[-1])
    run.info["n_views"] = len(views)
    run.info["needs_review"] = bool(warnings)
    points, colours = cloud
    return PerceptionResult(
        particles=particles,
        crossings=crossings,
        skeleton=Skeleton(nodes=nodes, crossings=list(crossings)),
        cloud=PointCloud(points=points, colours=colours),
        diagnostics=Diagnostics(timings_ms=run.timer.ms, warnings=warnings, info=run.info),
    )


def _rope_length(demo) -> float | None:
    """The length of the demo's rope from its dataset's catalogue (None when unknown)."""
    try:
        return float(demo.dataset.rope_params(demo.meta.rope_id).length)
    except (AttributeError, KeyError, ValueError):
        return None


def perceive_demo(
    demo,
    n_particles: int = 100,
    segmenter: str = "auto",
    sam2_checkpoint: str | None = None,
) -> dict:
    """Perceive one dataset demo's snapshot and write derived/perception.json (atomically),
    with provenance.

    Returns a short summary (crossings, warnings, total ms) for the scale-out driver.
    """
    res = perceive(
        demo.snapshot_dir,
        n_particles=n_particles,
        segmenter=segmenter,
        sam2_checkpoint=sam2_checkpoint,
        rope_length=_rope_length(demo),
    )
    from core.perception.derived import write_perception

    write_perception(demo, res)  # and its summary: the demo list reads that, not the 0.5 MB file
    params = {"n_particles": n_particles, "segmenter": segmenter}
    if hasattr(demo, "record_provenance"):
        demo.record_provenance("perception", params=params)
    return {
        "crossings": len(res.crossings),
        "warnings": list(res.diagnostics.warnings),
        "total_ms": res.diagnostics.timings_ms.get("total", 0.0),
    }
