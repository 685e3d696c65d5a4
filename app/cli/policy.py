"""`ropetwin` subcommands for core.policy: train, eval, series, rollout, policy-arrays."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from core.policy.configuration_act import VARIANTS, ACTConfig
from core.policy.configuration_train import AMP_MODES, TrainOptions

# the defaults' one source: the config dataclasses (python -m core.policy.train reads them too)
_TRAIN = TrainOptions()
_ACT = ACTConfig()


def _fail(exc: Exception) -> None:
    typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
    raise typer.Exit(code=1)


def _run_dir(dataset: Path, out: str) -> Path:
    """A bare name goes under DATASET/runs/; anything with a '/' is taken as a path."""
    if "/" in out or out.startswith("."):
        return Path(out)
    return dataset / "runs" / out


def _dataset_of(demo: Path, run: Path, dataset: Path | None) -> tuple[Path, str]:
    """(dataset folder, demo id) for `rollout`: a demo folder, or an id plus its dataset."""
    if demo.is_dir() and (demo / "meta.json").is_file():
        return demo.parent.parent, demo.name
    if dataset is not None:
        return dataset, str(demo)
    guess = run.resolve().parent.parent
    if (guess / "dataset.json").is_file():
        return guess, str(demo)
    raise typer.BadParameter(
        f"cannot tell the dataset of demo {demo}: pass --dataset or a demo folder path"
    )


def _closed_loop(run: Path, dataset: Path, split: str, device: str, sim_device: str | None):
    from core.closed_loop import evaluate_closed_loop

    try:
        m = evaluate_closed_loop(run, dataset, split, device, sim_device, progress=True)
    except (ValueError, FileNotFoundError, RuntimeError) as exc:
        _fail(exc)
    d, h = m["final_distance_to_human_mm"], m["human_replay"]
    typer.echo(
        f"{m['variant']} closed loop on {split} ({m['n_demos']} demos): knot undone "
        f"{m['knot_undone_rate']:.0%} (human {m['human_knot_undone_rate']:.0%}); final rope "
        f"{d['mean']:.1f} ± {d['std']:.1f} mm from the human's (human replay "
        f"{h['final_distance_to_human_mm']['mean']:.2f} mm)"
    )
    typer.echo(f"  written {run / 'closed_loop.json'}")


def register(app: typer.Typer) -> None:
    """Add this module's subcommands to the main app."""

    @app.command("train")
    def train_cmd(
        dataset: Path = typer.Argument(
            ..., help="Dataset folder (processed: derived playback) or an NPZ from policy-arrays."
        ),
        out: str = typer.Option(
            ..., "--out", help="Run folder; a bare name is placed under DATASET/runs/."
        ),
        variant: str = typer.Option(_ACT.variant, "--variant", help=" | ".join(VARIANTS)),
        steps: int = typer.Option(
            _TRAIN.steps, "--steps", help="Optimiser steps (total, also on resume)."
        ),
        batch_size: int = typer.Option(
            _TRAIN.batch_size, "--batch-size", help="Samples per step (per process)."
        ),
        device: str = typer.Option(_TRAIN.device, "--device", help="cpu | cuda | cuda:N"),
        backbone_weights: Path | None = typer.Option(
            None,
            "--backbone-weights",
            help="Local torchvision ResNet-18 ImageNet weights (.pth/.safetensors); vision only. "
            "Without it the backbone starts from random weights (nothing is downloaded).",
        ),
        resume: bool = typer.Option(_TRAIN.resume, "--resume", help="Continue the run in --out."),
        seed: int = typer.Option(_TRAIN.seed, "--seed", help="Random seed (weights and sampling)."),
        tiny: bool = typer.Option(
            False, "--tiny", help="A very small model (d=32, one layer) for CPU smoke runs."
        ),
        eval_every: int = typer.Option(
            _TRAIN.eval_every, "--eval-every", help="Validate/save every N steps."
        ),
        time_limit: float | None = typer.Option(
            _TRAIN.time_limit_s, "--time-limit", help="Stop after this many seconds of training."
        ),
        amp: str = typer.Option(
            _TRAIN.amp, "--amp", help=" | ".join(AMP_MODES) + " (bf16: CUDA autocast)."
        ),
        image_size: str | None = typer.Option(
            None,
            "--image-size",
            help="Vision input HxW, e.g. 240x320 "
            f"(default {_ACT.image_height}x{_ACT.image_width}).",
        ),
        lr: float | None = typer.Option(
            None, "--lr", help=f"Override the learning rate (default {_ACT.lr:g}, backbone too)."
        ),
        series: bool = typer.Option(
            _TRAIN.series,
            "--series/--no-series",
            help="Afterwards compute the chunk series of every demo of DATASET on --device and "
            "store them in the run folder (the inspector's Compare tab reads them at once).",
        ),
    ) -> None:
        """Train an ACT policy (particles or wrist-camera pixels) on the train split."""
        from core.policy.train import build_config, train_from_source

        if variant not in VARIANTS:
            raise typer.BadParameter(f"--variant must be one of {', '.join(VARIANTS)}")
        try:
            config = build_config(
                variant, tiny, image_size, str(backbone_weights) if backbone_weights else None, lr
            )
            opts = TrainOptions(
                steps=steps,
                batch_size=batch_size,
                device=device,
                seed=seed,
                eval_every=eval_every,
                time_limit_s=time_limit,
                amp=amp,
                backbone_weights=str(backbone_weights) if backbone_weights else None,
                resume=resume,
                series=series,
            )
            run = _run_dir(dataset if dataset.is_dir() else dataset.parent, out)
            res = train_from_source(dataset, config, run, opts)
        except (ValueError, FileNotFoundError) as exc:
            _fail(exc)
        typer.echo(
            f"{run}: {res.steps} steps in {res.elapsed_s:.0f} s; "
            f"best val loss {res.best_val_loss:.5f} at step {res.best_step}"
        )

    @app.command("eval")
    def eval_cmd(
        run: Path = typer.Argument(..., help="Run folder written by `ropetwin train`."),
        dataset: Path = typer.Argument(..., help="Dataset folder or NPZ from policy-arrays."),
        split: str = typer.Option("test", "--split", help="Split to evaluate."),
        device: str = typer.Option("cpu", "--device", help="cpu | cuda"),
        timing: bool = typer.Option(True, "--timing/--no-timing", help="Measure inference time."),
        iters: int = typer.Option(200, "--iters", help="Timed inference steps (after warm-up)."),
        closed_loop: bool = typer.Option(
            False,
            "--closed-loop",
            help="Instead: roll the policy closed-loop in the twin from each demo's start for "
            "the demo's length; knot-undone rate and final distance to the human's rope "
            "(the human's own actions through the same loop beside it). Writes "
            "RUN/closed_loop.json.",
        ),
        sim_device: str | None = typer.Option(
            None, "--sim-device", help="Twin device for --closed-loop (default: --device)."
        ),
        series: bool = typer.Option(
            True,
            "--series/--no-series",
            help="Also store the chunk series of every demo of DATASET the run folder lacks.",
        ),
    ) -> None:
        """The paper's metric: L1 at the end of the k-step chunk from each demo's initial state
        (or, with --closed-loop, the closed-loop knot-undone rate in the twin)."""
        from core.policy.evaluate import evaluate_run

        if closed_loop:
            _closed_loop(run, dataset, split, device, sim_device)
            return
        try:
            m = evaluate_run(
                run,
                dataset,
                split,
                device,
                timing_modes=None if timing else [],
                n_iters=iters,
                series=series,
            )
        except (ValueError, FileNotFoundError) as exc:
            _fail(exc)
        l1 = m["l1_end_of_chunk_1e-3"]
        typer.echo(
            f"{m['variant']} on {split} ({m['n_demos']} demos): L1 at end of chunk "
            f"{l1['mean']:.2f} ± {l1['std']:.2f} (1e-3)"
        )
        if "all_timesteps" in m:
            a = m["all_timesteps"]["l1_end_of_chunk_1e-3"]
            typer.echo(f"  every timestep: {a['mean']:.2f} ± {a['std']:.2f} (1e-3, n={a['n']})")
        for t in m.get("timing", []):
            peak = f", peak {t['peak_mb']:.1f} MB" if t["peak_mb"] is not None else ""
            typer.echo(
                f"  {t['mode']} {t['dtype']} on {t['device']}: "
                f"{t['mean_ms']:.3f} ± {t['std_ms']:.3f} ms/step{peak}"
            )
        typer.echo(f"  written {run / 'metrics.json'}")

    @app.command("series")
    def series_cmd(
        run: Path = typer.Argument(..., help="Run folder written by `ropetwin train`."),
        dataset: Path = typer.Argument(
            ..., help="Dataset folder, or an NPZ from policy-arrays (every split is used)."
        ),
        device: str = typer.Option("cpu", "--device", help="cpu | cuda | cuda:N"),
        demos: str = typer.Option(
            "", "--demos", help="Comma-separated demo ids (default: every demo)."
        ),
        force: bool = typer.Option(
            False, "--force", help="Recompute every series, also those still valid."
        ),
    ) -> None:
        """(Re)compute the run's chunk series that are missing or stale and store them in
        RUN/series/ (one .npz per demo + index.json), keyed on the weights and each demo's
        inputs; the inspector's Compare tab then shows them without computing."""
        from core.policy.series_store import store_run_series

        ids = [d for d in demos.split(",") if d] or None
        try:
            rep = store_run_series(run, dataset, device=device, demo_ids=ids, force=force)
        except (ValueError, FileNotFoundError) as exc:
            _fail(exc)
        typer.echo(
            f"{run}/series: {len(rep.computed)} computed, {len(rep.kept)} already stored, "
            f"{len(rep.skipped)} skipped in {rep.seconds:.1f} s"
        )
        for demo_id, why in rep.skipped.items():
            typer.echo(f"  skipped {demo_id}: {why}")

    @app.command("rollout")
    def rollout_cmd(
        run: Path = typer.Argument(..., help="Run folder of a particle policy."),
        demo: Path = typer.Argument(..., help="Demo id (with --dataset) or a demo folder."),
        dataset: Path | None = typer.Option(
            None, "--dataset", help="Dataset of DEMO (default: the run's DATASET/runs/..)."
        ),
        closed_loop: bool = typer.Option(
            False,
            "--closed-loop",
            help="Query the policy every frame on the simulated rope (temporal ensembling) "
            "instead of executing one chunk open-loop.",
        ),
        steps: int | None = typer.Option(None, "--steps", help="Frames to execute."),
        device: str = typer.Option("cpu", "--device", help="Simulation and policy device."),
        out: Path | None = typer.Option(None, "--out", help="Write the summary JSON here."),
    ) -> None:
        """Execute the policy in core.sim from DEMO's initial rope; crossings before/after."""
        from core.data.store import Dataset
        from core.policy.rollout import rollout
        from core.policy.run import load_run

        try:
            ds_path, demo_id = _dataset_of(demo, run, dataset)
            d = Dataset.open(ds_path).demo(demo_id)
            r = load_run(run, device=device if device.startswith("cuda") else "cpu")
            res = rollout(r, d, closed_loop=closed_loop, steps=steps, device=device)
        except (ValueError, FileNotFoundError, LookupError) as exc:
            _fail(exc)
        s = res.summary()
        typer.echo(
            f"{s['demo']} {s['mode']}, {s['n_steps']} frames: crossings "
            f"{s['crossings_before']} -> {s['crossings_after']} "
            f"(human teleop over the same frames: {s['human_crossings_after_same_steps']})"
        )
        if out is not None:
            from core.data.atomic import atomic_write_text

            atomic_write_text(out, json.dumps(s, indent=2) + "\n")

    @app.command("policy-arrays")
    def arrays_cmd(
        dataset: Path = typer.Argument(..., help="Processed dataset folder."),
        out: Path = typer.Argument(..., help="NPZ to write (poses, playback particles, frames)."),
        splits: str = typer.Option("train,val,test", "--splits", help="Comma-separated splits."),
        cameras: str = typer.Option(
            "", "--cameras", help="Wrist cameras to include, e.g. left,right (none by default)."
        ),
        image_size: str | None = typer.Option(
            None, "--image-size", help="Resize wrist frames to HxW, e.g. 240x320 (decodes them)."
        ),
        decode: bool = typer.Option(
            False,
            "--decode/--mp4",
            help="Store decoded frames, or the wrist MP4s as they are (much smaller; decoded "
            "when the NPZ is read).",
        ),
        particles: str = typer.Option(
            "playback",
            "--particles",
            help="playback (derived sim replay of the latest revision) or ground_truth "
            "(a synthetic demo's true rope, resampled).",
        ),
        depth: bool = typer.Option(
            False, "--depth", help="Include the wrist depth of --cameras (for the rgbd variant)."
        ),
        depth_size: str | None = typer.Option(
            None,
            "--depth-size",
            help="Resize the depth to HxW (nearest: stored millimetres kept, fewer pixels) to "
            "make the NPZ smaller to carry; loaders scale it back to the policy's input size.",
        ),
        skip_unprocessed: bool = typer.Option(
            False,
            "--skip-unprocessed",
            help="Leave out demos that have no derived playback (listed) instead of failing.",
        ),
    ) -> None:
        """Export the arrays policy training needs into one NPZ (no core.data needed to read it),
        with each demo's start rope and rope parameters for closed-loop evaluation."""
        from core.policy.dataset import load_demo_arrays, save_npz

        size = None
        if image_size:
            h, w = (int(x) for x in image_size.lower().split("x"))
            size = (h, w)
        cams = [c for c in cameras.split(",") if c]
        skipped: list[str] = []
        try:
            demos = load_demo_arrays(
                dataset,
                [s for s in splits.split(",") if s],
                particles=True,
                cameras=cams,
                image_size=size,
                progress=True,
                video_bytes=not decode and size is None,
                particle_source=particles,
                skip_missing=skip_unprocessed,
                skipped=skipped,
                depth=depth,
                start_states=True,
            )
            if depth_size:
                from core.policy.dataset import resize_depth

                dh, dw = (int(x) for x in depth_size.lower().split("x"))
                for d in demos:
                    d.depth = {c: resize_depth(v, dh, dw) for c, v in d.depth.items()}
            meta = {
                "dataset": str(dataset),
                "depth": depth,
                "depth_size": depth_size,
                "particles": particles,
                "cameras": cams,
                "skipped_unprocessed": skipped,
            }
            save_npz(out, demos, meta)
        except (ValueError, FileNotFoundError) as exc:
            _fail(exc)
        typer.echo(f"{out}: {len(demos)} demos, {sum(d.n_frames for d in demos)} frames")
        if skipped:
            typer.echo(f"left out (no derived playback): {', '.join(skipped)}")
