"""The paper's table on one GPU machine (issue 17): 3 variants x N seeds trained as parallel
processes for a fixed wall budget, then evaluated, closed-looped and timed in one process.

    python benchmarks/paper_table.py train DATA.npz --runs RUNS --budget 540
    python benchmarks/paper_table.py eval DATA.npz --runs RUNS --out OUT [--act-root .act_orig]

`train` starts one `python -m core.policy.train` per (variant, seed), all at once (round-robin
over the visible GPUs; one GPU is shared by time-slicing), each stopping at a common deadline
(budget minus `--reserve` for the last validation and checkpoint) or when its validation loss
has not improved for `--patience` validations. `eval` reads every run folder and writes ONLY
small files to OUT (what the device tool can bring back, <= 8 files):

- metrics.json: data, card, per run: training summary, test L1 at the chunk end per demo,
  per-step L1 per demo, the same from every timestep, closed-loop knot-undone and distance
  to the human's rope per demo; timings (eager / CUDA graph, fp32 / bf16) and peak memory of
  every variant, and of the original ACT code when `--act-root` is given, in this process;
- l1_curves.csv: variant, seed, demo, step, L1 (1e-3) along the chunk from t = 0;
- train_curves.csv: every run's curves.csv rows with its variant and seed.

`benchmarks/paper_table_report.py` turns them into docs/results.md's table and plots. Runs
wherever core.policy imports (torch, numpy, safetensors, pydantic; closed loop also needs
warp + newton, image-variant closed loop open3d: without them that part is skipped, said so).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import torch  # noqa: E402

VARIANTS = ("particles", "vision", "rgbd")


def run_name(variant: str, seed: int) -> str:
    return f"run_{variant}_s{seed}"


# --------------------------------------------------------------------------------- train
def train_all(a: argparse.Namespace) -> dict:
    """Start every (variant, seed) run at once; wait for all; summary JSON in RUNS."""
    t0 = time.time()
    runs = Path(a.runs)
    runs.mkdir(parents=True, exist_ok=True)
    deadline = t0 + a.budget - a.reserve
    jobs = [(v, s) for v in a.variants.split(",") for s in _ints(a.seeds)]
    n_gpus = torch.cuda.device_count() if a.device == "cuda" else 0
    threads = max(1, (os.cpu_count() or 1) // len(jobs))
    procs = []
    for i, (variant, seed) in enumerate(jobs):
        out = runs / run_name(variant, seed)
        device = f"cuda:{i % n_gpus}" if n_gpus else a.device
        cmd = [
            sys.executable, "-m", "core.policy.train", a.data, "--out", str(out),
            "--variant", variant, "--seed", str(seed), "--steps", str(a.steps),
            "--batch-size", str(a.batch_size), "--device", device,
            "--eval-every", str(a.eval_every), "--deadline", f"{deadline:.3f}",
            "--amp", a.amp, "--no-progress",
        ]  # fmt: skip
        if a.patience:
            cmd += ["--patience", str(a.patience)]
        if a.tiny:
            cmd.append("--tiny")
        if variant != "particles":
            cmd += ["--image-size", a.image_size]
        env = dict(
            os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
        )
        env.update(OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
        log = open(runs / f"{out.name}.log", "w")  # noqa: SIM115 (closed after the wait)
        procs.append(
            (
                variant,
                seed,
                out,
                log,
                subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT),
            )
        )
        print(f"started {out.name} on {device}", flush=True)
    hard_stop = t0 + a.budget + a.grace
    summary: dict = {"budget_s": a.budget, "deadline_unix": deadline, "runs": {}}
    for variant, seed, out, log, p in procs:
        try:
            rc = p.wait(timeout=max(1.0, hard_stop - time.time()))
        except subprocess.TimeoutExpired:
            p.kill()
            rc = p.wait()
        log.close()
        info = (
            json.loads((out / "train.json").read_text()) if (out / "train.json").is_file() else {}
        )
        summary["runs"][out.name] = {"variant": variant, "seed": seed, "returncode": rc, **info}
        tail = (runs / f"{out.name}.log").read_text(errors="replace")[-400:]
        line = f"{out.name}: rc {rc}, {info.get('steps')} steps, best val "
        line += f"{info.get('best_val_loss')} @ {info.get('best_step')}"
        print(line if rc == 0 else f"{line}\n{tail}", flush=True)
    summary["wall_s"] = time.time() - t0
    (runs / "train_summary.json").write_text(json.dumps(summary, indent=2))
    return summary


# --------------------------------------------------------------------------------- eval
def _closed_loop(run, demos, human_ref: dict | None, sim_device: str) -> dict:
    """Closed loop of one run over the test demos, or why it was skipped."""
    from core.closed_loop import closed_loop, policy_actor, summarise, wrist_renderer

    cfg = run.config
    try:
        renderer = None
        if cfg.uses_images:
            from core.data.rope_params import RopeParams

            renderer = wrist_renderer(cfg, [RopeParams.from_dict(d.rope_params) for d in demos])
        t0 = time.perf_counter()
        res = closed_loop(policy_actor(run), demos, cfg.chunk_size, sim_device, renderer)
        out = summarise(res)
        out["wall_s"] = time.perf_counter() - t0
        return out
    except ImportError as exc:
        return {"skipped": f"{type(exc).__name__}: {exc}"}


def _human_closed_loop(demos, k: int, sim_device: str) -> dict:
    from core.closed_loop import closed_loop, human_actor, summarise

    try:
        t0 = time.perf_counter()
        out = summarise(closed_loop(human_actor(demos, k), demos, k, sim_device))
        out["wall_s"] = time.perf_counter() - t0
        return out
    except ImportError as exc:
        return {"skipped": f"{type(exc).__name__}: {exc}"}


def for_config(demos, cfg) -> list:
    """The demos as this config's policy reads them: wrist frames and depth at its input size
    (depth may have been carried smaller: `policy-arrays --depth-size`)."""
    from dataclasses import replace

    from core.policy.dataset import resize_depth, resize_frames

    if not cfg.uses_images:
        return list(demos)
    h, w = cfg.image_height, cfg.image_width
    return [
        replace(
            d,
            frames={c: resize_frames(f, h, w) for c, f in d.frames.items()},
            depth={c: resize_depth(f, h, w) for c, f in d.depth.items()},
        )
        for d in demos
    ]


def _example(cfg, demo) -> dict[str, torch.Tensor]:
    ex = {"proprio": torch.as_tensor(demo.poses[:1])}
    if cfg.variant == "particles":
        ex["particles"] = torch.as_tensor(demo.particles[:1])
    else:
        ex["images"] = torch.as_tensor(np.stack([demo.frames[c][0] for c in cfg.cameras])[None])
    if cfg.uses_depth:
        d = np.stack([demo.depth[c][0] for c in cfg.cameras])[None].astype(np.float32)
        ex["depth"] = torch.as_tensor(d)
    return ex


def _timings(run_dir: Path, demo, device: torch.device, modes, iters: int) -> list[dict]:
    from core.policy.evaluate import time_inference
    from core.policy.run import load_policy

    dtypes = {"fp32": torch.float32, "bf16": torch.bfloat16}
    _, cfg = load_policy(run_dir, "cpu")
    example = _example(cfg, for_config([demo], cfg)[0])
    rows = []
    for mode, dt in modes:
        if device.type != "cuda" and mode != "eager":
            continue
        try:
            r = time_inference(
                lambda: load_policy(run_dir, "cpu")[0], example, device, mode, dtypes[dt],
                n_iters=iters,
            ).to_dict()  # fmt: skip
        except Exception as exc:  # one failing mode must not lose the others
            r = {"mode": mode, "dtype": dt, "error": repr(exc)}
        rows.append(r)
        print(f"  timing {cfg.variant} {r}", flush=True)
    return rows


def _original_act(act_root: Path | None, iters: int) -> dict:
    if act_root is None or not torch.cuda.is_available():
        return {"skipped": "no --act-root" if act_root is None else "needs CUDA"}
    if not (act_root / "policy.py").is_file():
        return {"skipped": f"{act_root}: no ACT policy.py there"}
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from act_original_bench import build_original, time_batch1

    argv = list(sys.argv)
    try:
        policy = build_original(act_root, 20, ["left", "right"]).cuda().eval()
        return {
            "what": "original ACT (tonyzhaozh/act), vision, 2 cameras, eager fp32, batch 1",
            "parameters": sum(p.numel() for p in policy.parameters()),
            "timings": [time_batch1(policy, 224, 224, 2, 20, iters)],
        }
    except Exception as exc:
        return {"error": repr(exc)}
    finally:
        sys.argv = argv


def eval_all(a: argparse.Namespace) -> dict:
    """Accuracy, closed loop and timing of every run in RUNS; small files into OUT."""
    from core.policy.dataset import load_npz, read_npz_meta
    from core.policy.evaluate import accuracy_metrics
    from core.policy.run import load_run

    out, runs = Path(a.out), Path(a.runs)
    out.mkdir(parents=True, exist_ok=True)
    device = torch.device(a.device)
    if device.type == "cuda":
        torch.backends.cuda.matmul.allow_tf32 = True
        torch.backends.cudnn.allow_tf32 = True
    t0 = time.perf_counter()
    test = load_npz(a.data, [a.split])
    summary = {}
    if (runs / "train_summary.json").is_file():
        summary = json.loads((runs / "train_summary.json").read_text())
    result: dict = {
        "card": torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu",
        "torch": torch.__version__,
        "python": platform.python_version(),
        "data": {
            "file": a.data,
            "meta": read_npz_meta(a.data),
            "split": a.split,
            "n_demos": len(test),
            "n_frames": int(sum(d.n_frames for d in test)),
            "load_s": time.perf_counter() - t0,
        },  # fmt: skip
        "train": {k: v for k, v in summary.items() if k != "runs"},
        "runs": {},
    }
    sim_device = a.sim_device or ("cuda" if device.type == "cuda" else "cpu")
    first_run: dict[str, Path] = {}
    l1_rows, curve_rows = [], []
    human_done = False
    for run_dir in sorted(p for p in runs.iterdir() if (p / "model.safetensors").is_file()):
        run = load_run(run_dir, device=str(device))
        cfg = run.config
        seed = int(run_dir.name.rsplit("_s", 1)[1])  # run_<variant>_s<seed> (train.json may
        # be missing when a run was stopped at the hard limit; its best checkpoint is there)
        first_run.setdefault(cfg.variant, run_dir)
        demos = for_config(test, cfg)
        m = accuracy_metrics(run.policy, demos, device)
        entry = {
            "variant": cfg.variant,
            "seed": seed,
            "train": summary.get("runs", {}).get(run_dir.name),
            "test": m,
        }
        if not a.no_closed_loop and cfg.variant in a.closed_loop_variants.split(","):
            if not human_done:
                result["closed_loop_human"] = _human_closed_loop(test, cfg.chunk_size, sim_device)
                human_done = True
            entry["closed_loop"] = _closed_loop(run, demos, None, sim_device)
        elif not a.no_closed_loop:
            entry["closed_loop"] = {"skipped": "not in --closed-loop-variants"}
        result["runs"][run_dir.name] = entry
        for demo_id, per_step in zip(m["demo_ids"], m["l1_per_step_per_demo_1e-3"], strict=True):
            for step, v in enumerate(per_step, start=1):
                l1_rows.append([cfg.variant, seed, demo_id, step, f"{v:.6f}"])
        if (run_dir / "curves.csv").is_file():
            with (run_dir / "curves.csv").open() as fh:
                for row in csv.DictReader(fh):
                    curve_rows.append({"variant": cfg.variant, "seed": seed, **row})
        l1 = m["l1_end_of_chunk_1e-3"]
        print(f"{run_dir.name}: test L1 {l1['mean']:.2f} ± {l1['std']:.2f}; closed loop "
              f"{_cl_line(entry.get('closed_loop'))}", flush=True)  # fmt: skip
        del run
    modes = [tuple(m.split(":")) for m in a.modes.split(",") if m]
    result["timing"] = {
        v: _timings(p, test[0], device, modes, a.iters) for v, p in sorted(first_run.items())
    }
    result["original_act"] = _original_act(Path(a.act_root) if a.act_root else None, a.iters)
    result["eval_wall_s"] = time.perf_counter() - t0
    (out / "metrics.json").write_text(json.dumps(result, indent=2, default=str))
    with (out / "l1_curves.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["variant", "seed", "demo", "step", "l1_1e-3"])
        w.writerows(l1_rows)
    if curve_rows:
        with (out / "train_curves.csv").open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(curve_rows[0]))
            w.writeheader()
            w.writerows(curve_rows)
    print(f"wrote {out / 'metrics.json'}, l1_curves.csv, train_curves.csv", flush=True)
    return result


def _cl_line(cl: dict | None) -> str:
    if not cl:
        return "not run"
    if "skipped" in cl or "error" in cl:
        return cl.get("skipped") or cl.get("error")
    d = cl["final_distance_to_human_mm"]
    return f"knot undone {cl['knot_undone_rate']:.0%}, final {d['mean']:.1f} mm from the human's"


def _ints(text: str) -> list[int]:
    return [int(s) for s in text.split(",") if s]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = ap.add_subparsers(dest="phase", required=True)
    for name in ("train", "eval"):
        p = sub.add_parser(name, help=f"{name} every run")
        p.add_argument(
            "data", help="NPZ from `ropetwin policy-arrays ... --cameras left,right --depth`"
        )
        p.add_argument(
            "--runs", required=True, help="folder of the run folders (stays on the machine)"
        )
        p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    t = sub.choices["train"]
    t.add_argument("--budget", type=float, default=540.0, help="wall seconds for the whole batch")
    t.add_argument(
        "--reserve", type=float, default=30.0, help="seconds kept for the last validation"
    )
    t.add_argument(
        "--grace", type=float, default=60.0, help="seconds past the budget before a kill"
    )
    t.add_argument("--variants", default=",".join(VARIANTS))
    t.add_argument("--seeds", default="0,1,2")
    t.add_argument("--steps", type=int, default=10_000_000, help="step cap per run")
    t.add_argument("--batch-size", type=int, default=32)
    t.add_argument("--eval-every", type=int, default=250, help="validate every N steps")
    t.add_argument(
        "--patience",
        type=int,
        default=0,
        help="stop a run after N validations without improvement (0: never)",
    )
    t.add_argument("--amp", default="bf16", choices=["none", "bf16"])
    t.add_argument("--image-size", default="224x224", help="vision/rgbd input HxW")
    t.add_argument("--tiny", action="store_true", help="tiny models (CPU dry run)")
    e = sub.choices["eval"]
    e.add_argument("--out", required=True, help="folder for the small result files")
    e.add_argument("--split", default="test")
    e.add_argument("--sim-device", default=None, help="twin device for the closed loop")
    e.add_argument("--no-closed-loop", action="store_true")
    e.add_argument(
        "--closed-loop-variants",
        default=",".join(VARIANTS),
        help="variants rolled out closed-loop (image ones need open3d to render the views)",
    )
    e.add_argument("--modes", default="eager:fp32,graph:fp32,graph:bf16", help="timing modes")
    e.add_argument("--iters", type=int, default=300, help="timed steps per mode")
    e.add_argument(
        "--act-root", default=None, help="folder with the original ACT's detr/ and policy.py"
    )
    a = ap.parse_args(argv)
    train_all(a) if a.phase == "train" else eval_all(a)


if __name__ == "__main__":
    main()
