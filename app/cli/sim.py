"""`ropetwin` subcommands for core.sim: the self-contained rope-twin demo."""

from __future__ import annotations

import os
from pathlib import Path

import typer


def write_recording(result, out: Path) -> None:
    """Rerun recording of the demo: rope, grippers, table; own stream, flushed, then renamed."""
    import numpy as np
    import rerun as rr

    from core.sim.gripper import gripper_mesh

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    rec = rr.RecordingStream(application_id="ropetwin_sim_demo")
    rec.save(str(tmp))
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(
        "world/table",
        rr.Boxes3D(
            centers=[[0, 0, -0.005]], half_sizes=[[0.6, 0.4, 0.005]], colors=[[180, 170, 150]]
        ),
        static=True,
    )
    colour = [int(255 * c) for c in result.params.colour]
    for t, pts in enumerate(result.particles):
        rec.set_time("frame", sequence=t)
        rec.log(
            "world/rope",
            rr.LineStrips3D([pts], colors=[colour], radii=[result.params.radius]),
        )
        for arm, name in enumerate(("left", "right")):
            cmd = result.poses[t, 8 * arm : 8 * arm + 8]
            rec.log(
                f"world/{name}_gripper",
                rr.Transform3D(translation=cmd[:3], quaternion=rr.Quaternion(xyzw=cmd[3:7])),
            )
            mesh = gripper_mesh(float(cmd[7]))
            grey = [90, 200, 90] if result.grasped[t, arm] else [70, 70, 80]
            rec.log(
                f"world/{name}_gripper/mesh",
                rr.Mesh3D(
                    vertex_positions=np.asarray(mesh.vertices, dtype=np.float32),
                    triangle_indices=np.asarray(mesh.faces, dtype=np.uint32),
                    albedo_factor=grey,
                ),
            )
    rec.flush()
    rec.disconnect()
    os.replace(tmp, out)


def register(app: typer.Typer) -> None:
    """Add this module's subcommands to the main app."""

    @app.command("sim-demo")
    def sim_demo(
        out: Path = typer.Option(
            Path("sim_demo.rrd"), "--out", "-o", help="Rerun recording to write (.rrd)."
        ),
        seconds: float = typer.Option(
            3.0, "--seconds", "-s", min=0.7, help="Simulated seconds of the drag itself."
        ),
        particles: int = typer.Option(100, "--particles", "-n", min=10, help="Rope particles."),
    ) -> None:
        """Rope laid with one crossing; one gripper drags an end across it. Prints the checks.

        Exit code 1 if any check fails.
        """
        import time
        import warnings

        from rich.console import Console
        from rich.table import Table

        from core.sim.demo import run_demo
        from core.sim.kernels import quiet_warp

        quiet_warp()
        console = Console()
        t0 = time.perf_counter()
        with console.status("building the rope (first run compiles kernels, ~30 s)..."):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                result = run_demo(seconds=seconds, n=particles)
        with console.status(f"writing {out}..."):
            write_recording(result, out)
        table = Table(title=f"ropetwin sim-demo ({result.params.name}, {particles} particles)")
        for col in ("check", "value", "limit", "result"):
            table.add_column(col)
        for c in result.checks:
            table.add_row(
                c.name,
                f"{c.value:.3f}",
                c.limit,
                "[green]pass[/green]" if c.passed else "[red]FAIL[/red]",
            )
        console.print(table)
        console.print(
            f"simulation {result.wall_s_per_sim_s:.3f} wall s per simulated s; total "
            f"{time.perf_counter() - t0:.1f} s; recording: {out} (open with `rerun {out}`)"
        )
        if not all(c.passed for c in result.checks):
            raise typer.Exit(code=1)
