"""Colours of the inspector's scene layers (one place, so the legend and the scene agree)."""

from __future__ import annotations

from core.data.conventions import DEFAULT_CHUNK_SIZE

# RGB 0-255. Human = black, particle policy = orange, vision policy = purple everywhere
# (3D chunks, plots, legend); the live rope keeps its rope colour from RopeParams (red,
# blue, yellow, green for the four presets), so none of these reuse those.
HUMAN = (20, 20, 20)
PARTICLE_POLICY = (245, 130, 20)
VISION_POLICY = (150, 70, 210)
RGBD_POLICY = (20, 170, 160)
GHOST = (220, 0, 220)
PARTICLES = (230, 230, 230)
GRIPPER_LEFT = (70, 110, 200)
GRIPPER_RIGHT = (200, 70, 90)
GRIPPER_CLOSED_TINT = (30, 30, 30)
TABLE = (200, 190, 170)
SELECTED = (0, 220, 255)
CROSSING_OVER = (255, 255, 255)
CROSSING_UNDER = (30, 30, 30)
PENDING = (255, 220, 0)

CHUNK_COLOURS = {
    "human": HUMAN,
    "particles": PARTICLE_POLICY,
    "vision": VISION_POLICY,
    "rgbd": RGBD_POLICY,
}


def hex_colour(rgb: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)


def confidence_colour(conf: float) -> tuple[int, int, int]:
    """Crossing marker colour: red (doubtful) -> yellow -> green (sure)."""
    c = min(max(float(conf), 0.0), 1.0)
    if c < 0.5:
        return (230, int(60 + 340 * c), 40)
    return (int(230 - 380 * (c - 0.5)), 220, 60)


def legend_markdown(
    rope_rgb: tuple[int, int, int] = (217, 51, 38), k: int = DEFAULT_CHUNK_SIZE
) -> str:
    """The legend panel: every layer with its colour swatch (k: the chunks' length)."""

    def sw(rgb: tuple[int, int, int]) -> str:
        return f'<span style="color:{hex_colour(rgb)}">&#9632;</span>'

    rows = [
        (sw(rope_rgb), "simulated rope (tube)"),
        (sw(PARTICLES), "100 particles"),
        ("<span>&#9632;&#9632;</span>", "skeleton segments: purple (start) → yellow (end)"),
        (sw(SELECTED), "selected node"),
        (sw(CROSSING_OVER) + sw(CROSSING_UNDER), "crossing: white bar = over strand, dark = under"),
        (sw((230, 60, 40)) + sw((90, 220, 60)), "crossing marker: low → high confidence"),
        (sw(PENDING), "pending (not applied) edit"),
        (sw(HUMAN), f"human next-{k} chunk"),
        (sw(PARTICLE_POLICY), "particle-policy chunk"),
        (sw(VISION_POLICY), "vision-policy chunk"),
        (sw(RGBD_POLICY), "RGB-D-policy chunk"),
        (sw(GHOST), "ghost rope: open-loop rollout"),
        (sw(GRIPPER_LEFT) + sw(GRIPPER_RIGHT), "left / right gripper"),
    ]
    return "\n".join(f"{a} {b}  " for a, b in rows)
