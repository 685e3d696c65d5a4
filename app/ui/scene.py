"""The inspector's 3D scene layers on one client's viser scene.

Each layer lives under its own root frame (`/cloud`, `/skeleton`, `/rope`, ...) so one
checkbox toggles it. Per-frame updates (`update_frame`) only move existing nodes (rope tube
vertices, particle positions, gripper poses, chunk polylines); the point cloud is sent once
per demo. Callers group an update in `client.atomic()`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from app.ui import style
from app.ui.geometry import polyline_segments, sphere, tube_faces, tube_vertices, xyzw_to_wxyz

LAYERS = {
    "cloud": "fused point cloud",
    "table": "table plane",
    "skeleton": "skeleton + crossings",
    "particles": "100 particles",
    "rope": "simulated rope",
    "grippers": "grippers",
    "chunk_human": "human chunk",
    "chunk_particles": "particle-policy chunk",
    "chunk_vision": "vision-policy chunk",
    "chunk_rgbd": "RGB-D-policy chunk",
    "ghost": "ghost rope (rollout)",
}
DEFAULT_OFF = ("particles",)
OPENNESS_LEVELS = 15  # gripper meshes are cached at this many openings
TUBE_SIDES = 8


class SceneLayers:
    """Owns every scene node of one client; methods replace or move them."""

    def __init__(self, scene: Any) -> None:
        self.scene = scene
        self.roots = {name: scene.add_frame(f"/{name}", show_axes=False) for name in LAYERS}
        for name in DEFAULT_OFF:
            self.roots[name].visible = False
        self._sphere_v, self._sphere_f = sphere(1)
        self._rope: Any = None
        self._rope_faces: np.ndarray | None = None
        self._rope_n = 0
        self._ghost: Any = None
        self._particles: Any = None
        self._grippers: dict[str, Any] = {}
        self._gripper_level: dict[str, int] = {}
        self._gripper_meshes: list[np.ndarray] | None = None
        self._gripper_faces: np.ndarray | None = None
        self._chunks: dict[str, dict[str, Any]] = {}
        self._nodes: Any = None
        self._crossing_nodes: Any = None
        self._skeleton_extra: list[Any] = []
        self.gizmo: Any = None  # the selected node's drag handle
        self.radius = 0.005

    def set_visible(self, layer: str, visible: bool) -> None:
        self.roots[layer].visible = bool(visible)

    # ------------------------------------------------------------------ static per demo
    def set_cloud(self, points: np.ndarray, colours: np.ndarray) -> None:
        """Fused cloud in its RGB colours, float32 positions (mm accuracy)."""
        pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
        cols = np.asarray(colours, dtype=np.float64).reshape(-1, 3)
        if cols.size and cols.max() <= 1.0:
            cols = cols * 255.0
        if len(pts) == 0:
            pts = np.zeros((1, 3), np.float32)
            cols = np.zeros((1, 3))
        self.scene.add_point_cloud(
            "/cloud/points",
            pts,
            cols.astype(np.uint8),
            point_size=0.0025,
            point_shape="circle",
            precision="float32",
        )

    def set_table(self, centre: np.ndarray, size: float) -> None:
        self.scene.add_grid(
            "/table/grid",
            width=size,
            height=size,
            plane="xy",
            cell_size=0.05,
            section_size=0.25,
            plane_color=style.TABLE,
            plane_opacity=0.35,
            position=(float(centre[0]), float(centre[1]), 0.0),
        )

    # ------------------------------------------------------------------ skeleton
    def set_skeleton(
        self,
        nodes: np.ndarray,
        segment_colours: np.ndarray,
        crossings: list[dict[str, Any]],
        selected: int | None,
        pending: bool,
        on_node_click: Callable[[Any], None] | None,
        on_crossing_click: Callable[[Any], None] | None,
    ) -> None:
        """Clickable node spheres (one batched mesh), arc-length-coloured segments, crossings."""
        for h in self._skeleton_extra:
            h.remove()
        self._skeleton_extra = []
        nodes = np.asarray(nodes, dtype=np.float32)
        m = len(nodes)
        cols = np.repeat(np.asarray(segment_colours, np.uint8)[:, None, :], 2, axis=1)
        seg = self.scene.add_line_segments(
            "/skeleton/segments", polyline_segments(nodes), cols, thickness=0.003
        )
        self._skeleton_extra.append(seg)
        node_cols = np.empty((m, 3), np.uint8)
        node_cols[:-1] = segment_colours
        node_cols[-1] = segment_colours[-1]
        if pending:
            node_cols[:] = (0.5 * node_cols + 0.5 * np.array(style.PENDING)).astype(np.uint8)
        # Spheres about the node spacing (dense perception skeletons would hide the rope).
        spacing = float(np.median(np.linalg.norm(np.diff(nodes, axis=0), axis=1))) if m > 1 else 0
        scales = np.full(m, np.clip(0.45 * spacing, 0.0015, 0.004), np.float32)
        if selected is not None and 0 <= selected < m:
            node_cols[selected] = style.SELECTED
            scales[selected] = 0.007
        if self._nodes is not None:
            self._nodes.remove()
        self._nodes = self.scene.add_batched_meshes_simple(
            "/skeleton/nodes",
            self._sphere_v,
            self._sphere_f,
            batched_wxyzs=np.tile(np.array([1.0, 0, 0, 0], np.float32), (m, 1)),
            batched_positions=nodes,
            batched_scales=scales,
            batched_colors=node_cols,
            lod="off",
        )
        if on_node_click is not None:
            self._nodes.on_click(on_node_click)
        # Crossings: marker sphere (clickable, colour = confidence), a white bar along the
        # over strand lifted above it and a dark bar along the under strand, and a label.
        if self._crossing_nodes is not None:
            self._crossing_nodes.remove()
            self._crossing_nodes = None
        if not crossings:
            return
        pos = np.array([c["position"] for c in crossings], np.float32)
        conf_cols = np.array(
            [style.confidence_colour(c["confidence"]) for c in crossings], np.uint8
        )
        pos_up = pos + np.array([0, 0, 0.012], np.float32)
        self._crossing_nodes = self.scene.add_batched_meshes_simple(
            "/skeleton/crossings",
            self._sphere_v,
            self._sphere_f,
            batched_wxyzs=np.tile(np.array([1.0, 0, 0, 0], np.float32), (len(pos), 1)),
            batched_positions=pos_up,
            batched_scales=np.full(len(pos), 0.008, np.float32),
            batched_colors=conf_cols,
            lod="off",
        )
        if on_crossing_click is not None:
            self._crossing_nodes.on_click(on_crossing_click)
        bars, bar_cols = [], []
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(nodes, axis=0), axis=1))])
        total = max(float(cum[-1]), 1e-9)
        for c in crossings:
            for key, colour, dz in (
                ("s_over", style.CROSSING_OVER, 0.006),
                ("s_under", style.CROSSING_UNDER, 0.001),
            ):
                s0 = np.clip(c[key] * total - 0.015, 0, total)
                s1 = np.clip(c[key] * total + 0.015, 0, total)
                a = np.array([np.interp(s0, cum, nodes[:, k]) for k in range(3)])
                b = np.array([np.interp(s1, cum, nodes[:, k]) for k in range(3)])
                bars.append([a + (0, 0, dz), b + (0, 0, dz)])
                bar_cols.append([colour, colour])
        h = self.scene.add_line_segments(
            "/skeleton/crossing_bars",
            np.asarray(bars, np.float32),
            np.asarray(bar_cols, np.uint8),
            thickness=0.005,
        )
        self._skeleton_extra.append(h)
        for i, c in enumerate(crossings):
            label = self.scene.add_label(
                f"/skeleton/crossing_labels/{i}",
                f"C{i} over@{c['s_over']:.2f} conf {c['confidence']:.2f}",
                position=tuple(pos_up[i] + np.array([0, 0, 0.01], np.float32)),
                font_screen_scale=0.7,
            )
            self._skeleton_extra.append(label)

    def set_gizmo(
        self, position: np.ndarray | None, on_moved: Callable[[np.ndarray], None] | None
    ) -> None:
        """A drag handle at `position` (None removes it); `on_moved(new position)` once a
        drag ends."""
        if self.gizmo is not None:
            self.gizmo.remove()
            self.gizmo = None
        if position is None:
            return
        gizmo = self.scene.add_transform_controls(
            "/skeleton_gizmo",
            scale=0.06,
            disable_rotations=True,
            depth_test=False,
            position=tuple(float(v) for v in position),
        )
        self.gizmo = gizmo

        @gizmo.on_update
        def _(event: Any) -> None:
            if getattr(event, "phase", "end") != "end" or on_moved is None or self.gizmo is None:
                return
            on_moved(np.asarray(gizmo.position, dtype=float))

    # ------------------------------------------------------------------ per frame
    def set_rope_geometry(self, n_particles: int, radius: float, colour_rgb01: Any) -> None:
        """(Re)create the rope tube, the particle spheres and the ghost for N particles."""
        self.radius = float(radius)
        self._rope_n = int(n_particles)
        self._rope_faces = tube_faces(self._rope_n, TUBE_SIDES)
        zeros = np.zeros((self._rope_n, 3))
        zeros[:, 0] = np.linspace(0, 0.1, self._rope_n)
        colour = tuple(int(255 * c) for c in colour_rgb01)
        self.rope_colour = colour
        self._rope = self.scene.add_mesh_simple(
            "/rope/tube",
            tube_vertices(zeros, self.radius, TUBE_SIDES),
            self._rope_faces,
            color=colour,
        )
        self._ghost = self.scene.add_mesh_simple(
            "/ghost/tube",
            tube_vertices(zeros, self.radius, TUBE_SIDES),
            self._rope_faces,
            color=style.GHOST,
            opacity=0.45,
            visible=False,
        )
        self._particles = self.scene.add_batched_meshes_simple(
            "/particles/spheres",
            self._sphere_v,
            self._sphere_f,
            batched_wxyzs=np.tile(np.array([1.0, 0, 0, 0], np.float32), (self._rope_n, 1)),
            batched_positions=zeros.astype(np.float32),
            batched_scales=np.full(self._rope_n, self.radius * 0.9, np.float32),
            batched_colors=style.PARTICLES,
            lod="off",
        )

    def set_gripper_meshes(self, mesh_fn: Callable[[float], Any]) -> None:
        """Cache gripper meshes at OPENNESS_LEVELS openings (same topology, moved fingers)."""
        meshes = [mesh_fn(o) for o in np.linspace(0.0, 1.0, OPENNESS_LEVELS)]
        self._gripper_meshes = [np.asarray(m.vertices, np.float32) for m in meshes]
        self._gripper_faces = np.asarray(meshes[0].faces, np.uint32)
        for arm, colour in (("left", style.GRIPPER_LEFT), ("right", style.GRIPPER_RIGHT)):
            self._grippers[arm] = self.scene.add_mesh_simple(
                f"/grippers/{arm}",
                self._gripper_meshes[-1],
                self._gripper_faces,
                color=colour,
                opacity=0.55,  # see the rope through the gripper
            )
            self._gripper_level[arm] = OPENNESS_LEVELS - 1

    def update_frame(
        self,
        particles: np.ndarray,
        gripper_poses: np.ndarray | None,
        openness: np.ndarray | None,
        chunks: dict[str, np.ndarray | None],
    ) -> None:
        """Move the rope, particles, grippers and chunk polylines to one frame's state."""
        p = np.asarray(particles, dtype=np.float64)
        if self._rope is None or len(p) != self._rope_n:
            self.set_rope_geometry(len(p), self.radius, (0.85, 0.2, 0.15))
        self._rope.vertices = tube_vertices(p, self.radius, TUBE_SIDES)
        if self.roots["particles"].visible:
            self._particles.batched_positions = p.astype(np.float32)
        if gripper_poses is not None and self._grippers:
            for i, arm in enumerate(("left", "right")):
                h = self._grippers[arm]
                h.position = tuple(float(v) for v in gripper_poses[i, :3])
                h.wxyz = tuple(float(v) for v in xyzw_to_wxyz(gripper_poses[i, 3:7]))
                if openness is not None:
                    level = int(round(float(np.clip(openness[i], 0, 1)) * (OPENNESS_LEVELS - 1)))
                    if level != self._gripper_level[arm]:
                        h.vertices = self._gripper_meshes[level]
                        self._gripper_level[arm] = level
        for name, chunk in chunks.items():
            self.set_chunk(name, chunk)

    def set_chunk(self, name: str, chunk: np.ndarray | None) -> None:
        """A (k, 16) chunk as one polyline per arm (positions) with a sphere at each end."""
        root = f"chunk_{name}"
        if chunk is None:
            if name in self._chunks:
                for h in self._chunks[name].values():
                    h.visible = False
            return
        chunk = np.asarray(chunk, dtype=np.float32)
        pts = [chunk[:, 0:3], chunk[:, 8:11]]
        segs = np.concatenate([polyline_segments(a) for a in pts], axis=0)
        ends = np.stack([pts[0][-1], pts[1][-1]])
        colour = style.CHUNK_COLOURS[name]
        handles = self._chunks.get(name)
        if handles is None or handles["lines"].points.shape != segs.shape:
            if handles is not None:
                for h in handles.values():
                    h.remove()
            cols = np.tile(np.array(colour, np.uint8), (len(segs), 2, 1))
            handles = {
                "lines": self.scene.add_line_segments(
                    f"/{root}/lines", segs, cols, thickness=0.003
                ),
                "ends": self.scene.add_batched_meshes_simple(
                    f"/{root}/ends",
                    self._sphere_v,
                    self._sphere_f,
                    batched_wxyzs=np.tile(np.array([1.0, 0, 0, 0], np.float32), (2, 1)),
                    batched_positions=ends,
                    batched_scales=np.full(2, 0.008, np.float32),
                    batched_colors=colour,
                    lod="off",
                ),
            }
            self._chunks[name] = handles
        else:
            handles["lines"].points = segs
            handles["ends"].batched_positions = ends
            for h in handles.values():
                if not h.visible:
                    h.visible = True

    def set_ghost(self, particles: np.ndarray | None) -> None:
        if self._ghost is None:
            return
        if particles is None:
            self._ghost.visible = False
            return
        self._ghost.vertices = tube_vertices(np.asarray(particles), self.radius, TUBE_SIDES)
        self._ghost.visible = True
