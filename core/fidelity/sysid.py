"""System identification: fit a rope's twin parameters to what its demos observed.

The search is CMA-ES (the `cma` package) over the log of each fitted parameter relative to its
current value, within the physical range of core.data.rope_versions. Each generation is one
`batch_playback`: every candidate parameter set x every chosen demo is one Newton world (CPU
here, `device="cuda"` for GPU worlds). A candidate's objective is the mean over the demos of the
drift measures a rig has (`core.fidelity.drift.measure_drift`): the later snapshots' perceived
rope vs the twin (per centimetre) and the wrist cameras' rope pixels vs the twin projected
into them (chamfer per 5 px, and 1 - IoU). World truth is never used by the fit.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from core.data.rope_params import RopeParams
from core.data.rope_versions import PHYSICAL_RANGE
from core.fidelity.drift import measure_drift
from core.fidelity.observations import Observations

FIT_KEYS = ("bend_stiffness", "twist_stiffness", "damping", "friction", "mass_per_m")
DIVERGED_SCORE = 1e9  # objective of a candidate whose rope diverged (or observed nothing)
# how far from the starting value the search may go (factor), within PHYSICAL_RANGE. Wide for
# bending: neither the twin nor the synthetic world realises the bending stiffness it is given
# under load (benchmarks/bend_parity_bench.py), so the fitted value lands far from the set one.
SEARCH_FACTOR = {
    "bend_stiffness": 100.0,
    "twist_stiffness": 10.0,
    "damping": 10.0,
    "friction": 4.0,
    "mass_per_m": 4.0,
}


class FitError(ValueError):
    """A fit that cannot run: no demos, no observations, a demo of another rope..."""


@dataclass(frozen=True)
class FitConfig:
    """How the search runs and what it scores."""

    budget: int = 37  # candidate parameter sets evaluated (the nominal start included)
    popsize: int = 6  # candidates per generation (one batch_playback of popsize x demos)
    sigma0: float = 0.6  # initial step in natural-log units (x1.8)
    seed: int = 1
    keys: tuple[str, ...] = FIT_KEYS
    frame_step: int = 3  # wrist frames compared: every k-th
    w_snapshot: float = 1.0  # per cm of mean particle distance at the later snapshots
    w_chamfer: float = 1.0  # per 5 px of wrist chamfer
    w_iou: float = 1.0  # per unit of (1 - wrist IoU)
    device: str = "cpu"
    # each demo is also played from start_repeats - 1 copies of its start, every point nudged by
    # start_nudge [m] in the table plane: averages out the chaos such a difference grows to
    # (benchmarks/predictability_bench.py), so the search does not pick a lucky candidate
    start_repeats: int = 1
    start_nudge: float = 1e-4

    def __post_init__(self) -> None:
        if self.start_repeats < 1:
            raise FitError(f"start_repeats must be >= 1, got {self.start_repeats}")
        unknown = sorted(set(self.keys) - set(FIT_KEYS))
        if unknown or not self.keys:
            raise FitError(f"fitted parameters must be among {FIT_KEYS}, got {self.keys}")
        if self.budget < 2 or self.popsize < 2:
            raise FitError(f"budget ({self.budget}) and popsize ({self.popsize}) must be >= 2")


@dataclass
class FitDemo:
    """One demo as the fit uses it: its start, its trajectory and what it observed."""

    demo_id: str
    start: np.ndarray  # (N, 3)
    poses: np.ndarray  # (T, 16)
    obs: Observations

    @classmethod
    def of(cls, demo: Any) -> FitDemo:
        """The demo's current start (latest revision, else perception) and observations."""
        from core.data.errors import DemoFormatError
        from core.fidelity.drift import load_observations_for
        from core.perception.derived import initial_particles

        try:
            start = initial_particles(demo)
        except (DemoFormatError, FileNotFoundError, ValueError) as exc:
            raise FitError(f"{demo.path}: no start state ({exc}); run `ropetwin process`") from None
        return cls(
            demo.id, np.asarray(start, np.float64), demo.poses(), load_observations_for(demo)
        )

    @property
    def observed(self) -> bool:
        """Whether the demo observed anything a rig records (wrist pixels, later snapshots)."""
        return bool(self.obs.wrist or self.obs.snapshots)


def nudged(points: np.ndarray, nudge: float, seed: int) -> np.ndarray:
    """`points` (N, 3) each moved by `nudge` [m] in a seeded random direction in the table plane."""
    rng = np.random.default_rng(seed)
    angle = rng.uniform(0.0, 2.0 * np.pi, len(points))
    out = np.array(points, dtype=np.float64)
    out[:, 0] += nudge * np.cos(angle)
    out[:, 1] += nudge * np.sin(angle)
    return out


def with_nudged_starts(demos: Sequence[FitDemo], cfg: FitConfig) -> list[FitDemo]:
    """The demos, then `cfg.start_repeats - 1` copies of each from a nudged start."""
    copies = [
        replace(d, start=nudged(d.start, cfg.start_nudge, seed=r))
        for r in range(1, cfg.start_repeats)
        for d in demos
    ]
    return [*demos, *copies]


# ----------------------------------------------------------------------------- objective


def score(drift: dict[str, Any], cfg: FitConfig) -> float:
    """One demo's objective from its measure_drift output (lower is better)."""
    s = drift["summary"]
    terms = []
    if s["snapshot_mean_m"] is not None:
        terms.append(cfg.w_snapshot * s["snapshot_mean_m"] / 0.01)
    if s["wrist_chamfer_px"] is not None:
        terms.append(cfg.w_chamfer * s["wrist_chamfer_px"] / 5.0)
    if s["wrist_iou"] is not None:
        terms.append(cfg.w_iou * (1.0 - s["wrist_iou"]))
    return float(sum(terms)) if terms else math.nan


def play(
    demos: Sequence[FitDemo],
    params: Sequence[RopeParams],
    device: str = "cpu",
    reground: Sequence[dict | None] | None = None,
    **sim_options: Any,
) -> list[list[Any]]:
    """PlaybackResults [candidate][demo] of every parameter set on every demo, one batch
    (`sim_options`: RopeSim's, e.g. `segments` or `substeps`, for studies of the twin)."""
    from core.sim.playback import batch_playback

    starts = [d.start for _ in params for d in demos]
    poses = [d.poses for _ in params for d in demos]
    plist = [p for p in params for _ in demos]
    seeds = None if reground is None else [r for _ in params for r in reground]
    flat = batch_playback(starts, poses, plist, device=device, reground=seeds, **sim_options)
    n = len(demos)
    return [flat[k * n : (k + 1) * n] for k in range(len(params))]


def play_candidates(
    demos: Sequence[FitDemo], params: Sequence[RopeParams], device: str = "cpu"
) -> list[list[Any] | None]:
    """As `play`, but a parameter set whose rope diverges on any demo gets None for its row
    (the batch is then played again one candidate at a time, so the others still count): a
    search must be able to try parameters the twin cannot simulate."""
    from core.sim.playback import SimulationDiverged

    try:
        return list(play(demos, params, device))
    except SimulationDiverged:
        if len(params) == 1:
            return [None]
    rows: list[list[Any] | None] = []
    for p in params:
        try:
            rows.append(play(demos, [p], device)[0])
        except SimulationDiverged:
            rows.append(None)
    return rows


def playable(
    demos: Sequence[FitDemo], params: RopeParams, device: str = "cpu"
) -> tuple[list[FitDemo], list[str]]:
    """The demos on which `params` plays without the rope diverging, and the ids of the others
    (e.g. a start the twin launches off the table): a fit goes on without them."""
    from core.sim.playback import SimulationDiverged

    kept = list(demos)
    while kept:
        try:
            play(kept, [params], device)
            break
        except SimulationDiverged as exc:  # one candidate: rope k of the batch is demo k
            kept = [d for k, d in enumerate(kept) if k not in set(exc.ropes)]
    ids = {d.demo_id for d in kept}
    return kept, list(dict.fromkeys(d.demo_id for d in demos if d.demo_id not in ids))


def evaluate(
    demos: Sequence[FitDemo], params: Sequence[RopeParams], cfg: FitConfig
) -> tuple[np.ndarray, list[list[dict]]]:
    """Objective per candidate (mean over demos) and every drift measure [candidate][demo];
    a candidate whose rope diverged scores DIVERGED_SCORE and has no drift measures (None)."""
    results = play_candidates(demos, params, cfg.device)
    drifts = [
        None
        if row is None
        else [
            measure_drift(d.obs, r.particles, r.gripper_poses, r.openness, cfg.frame_step)
            for d, r in zip(demos, row, strict=True)
        ]
        for row in results
    ]
    scores = np.array(
        [math.nan if row is None else np.nanmean([score(x, cfg) for x in row]) for row in drifts]
    )
    return np.where(np.isfinite(scores), scores, DIVERGED_SCORE), drifts


# -------------------------------------------------------------------------------- search


@dataclass
class FitTrace:
    """What the search did: every candidate and its objective, per generation."""

    keys: tuple[str, ...]
    start: dict[str, float]
    generations: list[dict[str, Any]] = field(default_factory=list)  # {x, f, seconds}
    best: dict[str, float] | None = None
    best_f: float = math.inf
    start_f: float = math.nan
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    evaluations: int = 0
    diverged: list[dict[str, float]] = field(default_factory=list)  # candidates the twin lost
    dropped: list[str] = field(default_factory=list)  # demos the start parameters lose

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _bounds(start: RopeParams, keys: Sequence[str]) -> tuple[list[float], list[float]]:
    lo, hi = [], []
    for k in keys:
        v = float(getattr(start, k))
        plo, phi = PHYSICAL_RANGE[k]
        lo.append(math.log(max(plo, v / SEARCH_FACTOR[k]) / v))
        hi.append(math.log(min(phi, v * SEARCH_FACTOR[k]) / v))
    return lo, hi


def candidate(start: RopeParams, keys: Sequence[str], x: Sequence[float]) -> RopeParams:
    """The parameters at search point x (log factors of `start`'s values)."""
    changes = {k: float(getattr(start, k)) * math.exp(v) for k, v in zip(keys, x, strict=True)}
    return start.with_(**changes)


def search(
    demos: Sequence[FitDemo],
    start: RopeParams,
    cfg: FitConfig = FitConfig(),
    progress: Callable[[int, int, FitTrace], None] | None = None,
) -> FitTrace:
    """CMA-ES from `start` over `cfg.keys`; the start itself is scored first (generation 0)."""
    import cma

    if not demos:
        raise FitError("no demos to fit")
    demos = with_nudged_starts(demos, cfg)
    keys = tuple(cfg.keys)
    trace = FitTrace(keys, {k: float(getattr(start, k)) for k in keys})
    t0, c0 = time.perf_counter(), time.process_time()
    lo, hi = _bounds(start, keys)
    opts = {
        "bounds": [lo, hi],
        "popsize": cfg.popsize,
        "seed": cfg.seed,
        "verbose": -9,
        "maxfevals": max(cfg.budget - 1, cfg.popsize),
    }
    es = cma.CMAEvolutionStrategy([0.0] * len(keys), cfg.sigma0, opts)

    def record(xs: list[list[float]], fs: np.ndarray, t: float, lost: list[bool]) -> None:
        trace.generations.append({"x": xs, "f": fs.tolist(), "seconds": time.perf_counter() - t})
        trace.evaluations += len(xs)
        trace.diverged += [
            {n: float(getattr(candidate(start, keys, x), n)) for n in keys}
            for x, gone in zip(xs, lost, strict=True)
            if gone
        ]
        k = int(np.argmin(fs))
        if fs[k] < trace.best_f:
            trace.best_f = float(fs[k])
            trace.best = {n: float(getattr(candidate(start, keys, xs[k]), n)) for n in keys}
        if progress is not None:
            progress(trace.evaluations, cfg.budget, trace)

    t = time.perf_counter()
    f0, d0 = evaluate(demos, [start], cfg)
    if d0[0] is None:
        demos, trace.dropped = playable(demos, start, cfg.device)
        if not demos:
            raise FitError("the twin diverges with the starting parameters on every chosen demo")
        f0, _ = evaluate(demos, [start], cfg)
    trace.start_f = float(f0[0])
    record([[0.0] * len(keys)], f0, t, [False])
    while not es.stop() and trace.evaluations + cfg.popsize <= cfg.budget:
        t = time.perf_counter()
        sols = es.ask()
        xs = [list(map(float, x)) for x in sols]
        fs, drifts = evaluate(demos, [candidate(start, keys, x) for x in xs], cfg)
        es.tell(sols, fs.tolist())
        record(xs, fs, t, [d is None for d in drifts])
    trace.seconds = time.perf_counter() - t0
    trace.cpu_seconds = time.process_time() - c0
    return trace
