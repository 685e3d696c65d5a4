"""`ropetwin` subcommands for core.data: import teleop/snapshots, list demos, export."""

from __future__ import annotations

from pathlib import Path

import typer

from core.data.conventions import FPS


def _open_or_create(dataset: Path, rope: str | None):
    """Open DATASET, or create it when missing with the named rope preset."""
    from core.data.store import Dataset

    if (dataset / "dataset.json").exists():
        ds = Dataset.open(dataset)
        if rope is not None and rope not in ds.ropes:
            ds.set_rope(rope, _preset(rope))
        return ds
    if rope is None:
        raise typer.BadParameter(f"{dataset} is not a dataset yet: pass --rope to create it")
    return Dataset.create(dataset, name=dataset.name, ropes={rope: _preset(rope)})


def _preset(rope: str):
    try:
        from core.data.rope_params import ROPE_PRESETS
    except ImportError as exc:
        raise typer.BadParameter(f"rope presets unavailable ({exc})") from None
    if rope not in ROPE_PRESETS:
        raise typer.BadParameter(f"unknown rope {rope!r}; presets: {', '.join(ROPE_PRESETS)}")
    return ROPE_PRESETS[rope]


def _fail(exc: Exception) -> None:
    typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
    raise typer.Exit(code=1)


def register(app: typer.Typer) -> None:
    """Add this module's subcommands to the main app."""

    @app.command("import-teleop")
    def import_teleop_cmd(
        file: Path = typer.Argument(
            ..., help="Teleop recording (.csv with a header row, or .npz)."
        ),
        dataset: Path = typer.Option(
            ..., "--dataset", "-d", help="Dataset folder (created with --rope if missing)."
        ),
        demo: str = typer.Option(
            ..., "--demo", help="Demo id ([A-Za-z0-9_.-]); created if missing."
        ),
        rope: str | None = typer.Option(
            None,
            "--rope",
            help="Rope id of a new demo (a rope_params preset when new to the dataset).",
        ),
        split: str = typer.Option("train", "--split", help="Split of a new demo (train/val/test)."),
        fps: float = typer.Option(
            float(FPS), "--fps", help=f"Rate to resample to (the demo rate is {FPS} Hz)."
        ),
        replace: bool = typer.Option(
            False, "--replace", help="Replace the demo's existing trajectory."
        ),
    ) -> None:
        """Import a teleop trajectory at any rate, resampled to 30 Hz (slerp for rotations).

        Accepted columns: a time column (t, time, timestamp [s]; t_ms; t_ns) and per arm
        left_/right_ + x, y, z, qx, qy, qz, qw, openness (quaternions xyzw, openness 0..1).
        """
        from core.data.conventions import validate_demo_id
        from core.data.errors import DemoFormatError
        from core.data.teleop import import_teleop

        try:
            validate_demo_id(demo)
            t, poses = import_teleop(file, fps=fps)  # validated before anything is written
            ds = _open_or_create(dataset, rope)
            if demo in ds:
                d = ds.demo(demo)
                if (d.path / "teleop.npz").exists() and not replace:
                    _fail(FileExistsError(f"{d.path / 'teleop.npz'} exists (use --replace)"))
                d.set_teleop(t, poses, raw=file)
            else:
                rope_id = rope or next(iter(ds.ropes), None)
                if rope_id is None:
                    raise typer.BadParameter("the dataset has no ropes: pass --rope")
                d = ds.add_demo(demo, rope_id, split, "teleop-import", poses, t=t, teleop_raw=file)
        except (DemoFormatError, ValueError, FileExistsError) as exc:
            _fail(exc)
        typer.echo(f"{d.path}: {len(poses)} frames at {fps:g} Hz ({t[-1]:.2f} s)")

    @app.command("import-snapshot")
    def import_snapshot_cmd(
        directory: Path = typer.Argument(
            ..., help="Snapshot folder (cameras.json + <cam>/rgb.png, depth.png)."
        ),
        dataset: Path = typer.Option(
            ..., "--dataset", "-d", help="Dataset folder (created with --rope if missing)."
        ),
        demo: str = typer.Option(..., "--demo", help="Demo id; created if missing."),
        rope: str | None = typer.Option(None, "--rope", help="Rope id of a new demo."),
        split: str = typer.Option("train", "--split", help="Split of a new demo."),
        replace: bool = typer.Option(
            False, "--replace", help="Replace the demo's existing snapshot (at that frame)."
        ),
        frame: int | None = typer.Option(
            None,
            "--frame",
            min=0,
            help="A later snapshot taken at this demo frame (snapshots/<frame>/, e.g. after a "
            "release), compared with the twin by `ropetwin drift`; the demo must exist.",
        ),
    ) -> None:
        """Validate an RGB-D snapshot and copy it into a demo (nothing is written on error)."""
        from core.data.conventions import validate_demo_id
        from core.data.errors import DemoFormatError
        from core.data.later_snapshots import add_later_snapshot
        from core.data.snapshot import read_snapshot
        from core.data.store import DemoNotFoundError

        try:
            validate_demo_id(demo)
            snap = read_snapshot(directory)
            for cam in snap.cameras:  # decode once: headers can lie about the pixels
                snap.rgb(cam.name), snap.depth(cam.name), snap.mask(cam.name)
            if frame is not None:
                from core.data.store import Dataset

                where = add_later_snapshot(Dataset.open(dataset).demo(demo), snap, frame, replace)
                typer.echo(f"{where}: {len(snap.cameras)} cameras at frame {frame}")
                return
            ds = _open_or_create(dataset, rope)
            if demo in ds:
                ds.demo(demo).set_snapshot(snap, replace=replace)
            else:
                rope_id = rope or next(iter(ds.ropes), None)
                if rope_id is None:
                    raise typer.BadParameter("the dataset has no ropes: pass --rope")
                ds.add_demo(demo, rope_id, split, "snapshot-import", None, snapshot=snap)
        except (DemoFormatError, DemoNotFoundError, ValueError, FileExistsError) as exc:
            _fail(exc)
        typer.echo(f"{Path(dataset) / 'demos' / demo / 'snapshot'}: {len(snap.cameras)} cameras")

    @app.command("import-wrist")
    def import_wrist_cmd(
        directory: Path = typer.Argument(
            ...,
            help="Folder with cameras.json (wrist calibration), one <camera>.mp4 each and "
            "optionally <camera>_depth/000000.png ... (16-bit PNG depth in mm, 0 = none).",
        ),
        dataset: Path = typer.Option(..., "--dataset", "-d", help="Dataset folder."),
        demo: str = typer.Option(..., "--demo", help="Demo id (must exist, with its teleop)."),
        replace: bool = typer.Option(
            False, "--replace", help="Replace the demo's existing wrist streams."
        ),
    ) -> None:
        """Import calibrated wrist-camera streams: cameras.json gives each camera's arm, size,
        intrinsics K and pose in the gripper frame (T_gripper_cam); every stream must have the
        demo's frame count. Depth frames, when given, are validated (16-bit, one channel, the
        camera's size, one per frame). Nothing is written on error."""
        from core.data.errors import DemoFormatError
        from core.data.store import Dataset, DemoNotFoundError
        from core.data.wrist_cameras import import_wrist

        try:
            where = import_wrist(Dataset.open(dataset).demo(demo), directory, replace=replace)
        except (DemoFormatError, DemoNotFoundError, ValueError, FileExistsError) as exc:
            _fail(exc)
        typer.echo(f"{where}: wrist streams and calibration imported")

    @app.command("demos")
    def demos_cmd(
        dataset: Path = typer.Argument(..., help="Dataset folder."),
        split: str | None = typer.Option(None, "--split", help="Only this split."),
    ) -> None:
        """List a dataset's demos (reads meta.json only)."""
        from core.data.store import Dataset

        try:
            ds = Dataset.open(dataset)
            infos = ds.list_demos(split)
        except Exception as exc:
            _fail(exc)
        for info in infos:
            typer.echo(f"{info.id}\t{info.split}\t{info.rope_id}\t{info.n_frames}\t{info.source}")
        typer.echo(f"{len(infos)} demos")

    @app.command("export")
    def export_cmd(
        dataset: Path = typer.Argument(..., help="Dataset folder."),
        out: Path = typer.Argument(..., help="Output folder (must not exist unless --overwrite)."),
        format: str = typer.Option(..., "--format", "-f", help="lerobot | act-hdf5 | npz"),
        split: list[str] = typer.Option(None, "--split", help="Only these splits (repeatable)."),
        reviewed_only: bool = typer.Option(
            False, "--reviewed-only", help="Only demos marked reviewed."
        ),
        missing_playback: str = typer.Option(
            "skip",
            "--missing-playback",
            help="Demos without derived playback: 'skip' them or use the 'static' initial state.",
        ),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it exists."),
        episode_length: str = typer.Option(
            None,
            "--episode-length",
            help="act-hdf5 only: pad (holding the last frame) or cut every episode to N frames, "
            "or 'max' for the longest demo, so stock ACT can stack them; the true length is "
            "the `true_length` attribute.",
        ),
    ) -> None:
        """Export the latest revision of each demo (LeRobot v3.0, ACT HDF5 or NPZ)."""
        from core.export.exporter import ExportError, export_dataset

        try:
            res = export_dataset(
                dataset,
                out,
                format,
                splits=split or None,
                reviewed_only=reviewed_only,
                progress=True,
                overwrite=overwrite,
                missing_playback=missing_playback,
                episode_length=episode_length,
            )
        except (ExportError, ValueError, OSError) as exc:
            _fail(exc)
        for s in res.skipped:
            typer.echo(f"skipped {s['id']}: {s['reason']}")
        for e in res.episodes:
            for w in e.get("warnings", []):
                typer.echo(f"warning {e['id']}: {w}")
        typer.echo(f"{res.path}: {res.n_episodes} episodes ({format}) in {res.seconds:.1f} s")
