"""Generate the bad-input corpus: tests/data/bad/<case>/ with the broken input and expected.json.

Every case starts from a valid input written by the real writers (snapshot, teleop CSV/NPZ,
dataset, policy run) and breaks exactly one thing. expected.json says which loader reads it
(`kind`), which file the error must name (`file`, relative to the case folder), the error
class and a substring of the reason, so tests and people can check each one by hand:

    .venv/bin/python tests/reliability/make_bad_corpus.py [--out tests/data/bad]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE.parent / "data" / "bad"
H, W = 120, 160
CASES: dict[str, Callable[[Path], dict]] = {}


def case(fn: Callable[[Path], dict]) -> Callable[[Path], dict]:
    CASES[fn.__name__] = fn
    return fn


# ----------------------------------------------------------------------------- valid inputs
def cameras(n: int = 2):
    from core.data.snapshot import CameraInfo

    K = np.array([[150.0, 0.0, W / 2], [0.0, 150.0, H / 2], [0.0, 0.0, 1.0]])
    out = []
    for i in range(n):
        T = np.eye(4)
        T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down at the table
        T[:3, 3] = [0.02 * i, 0.0, 0.6]
        out.append(CameraInfo(f"cam{i}", W, H, K, T, 1000.0))
    return out


def rope_mask() -> np.ndarray:
    import cv2

    m = np.zeros((H, W), np.uint8)
    t = np.linspace(0, 1, 50)
    pts = np.stack([20 + 120 * t, 60 + 35 * np.sin(6 * t)], 1).astype(np.int32)
    cv2.polylines(m, [pts], False, 255, 5)
    return m > 0


def good_snapshot(path: Path, mask: str = "rope") -> Path:
    """A 2-view snapshot of a rope on a table (perception succeeds on it)."""
    from core.data.snapshot import write_snapshot

    cams = cameras()
    rgb, depth, masks = {}, {}, {}
    for c in cams:
        m = rope_mask()
        img = np.full((H, W, 3), 200, np.uint8)
        img[m] = (200, 40, 30)
        d = np.full((H, W), 0.6)
        d[m] = 0.594
        rgb[c.name], depth[c.name] = img, d
        masks[c.name] = {"rope": m, "empty": np.zeros_like(m), "all": np.ones_like(m)}[mask]
    write_snapshot(path, cams, rgb, depth, masks)
    return path


def good_poses(n: int = 40) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) / 100.0  # 100 Hz, as recorded
    poses = np.zeros((n, 16))
    for arm in (0, 1):
        b = arm * 8
        poses[:, b : b + 3] = [(-0.3, 0.3)[arm], 0.35, 0.3]
        poses[:, b + 2] += np.linspace(0, 0.02, n)
        poses[:, b + 3 : b + 7] = [1.0, 0.0, 0.0, 0.0]
        poses[:, b + 7] = 1.0
    return t, poses


COLS = [
    f"{arm}_{f}"
    for arm in ("left", "right")
    for f in ("x", "y", "z", "qx", "qy", "qz", "qw", "openness")
]


def write_csv(path: Path, t: np.ndarray, poses: np.ndarray, drop: tuple[str, ...] = ()) -> None:
    keep = [i for i, c in enumerate(COLS) if c not in drop]
    lines = [",".join(["t"] + [COLS[i] for i in keep])]
    for ti, row in zip(t, poses, strict=True):
        lines.append(",".join([repr(float(ti))] + [repr(float(row[i])) for i in keep]))
    path.write_text("\n".join(lines) + "\n")


def snap_expect(name: str, file: str, error: str, reason: str, decode: bool = False) -> dict:
    return {
        "kind": "snapshot",
        "input": "snapshot",
        "file": f"snapshot/{file}",
        "error": error,
        "reason": reason,
        "when": "decode" if decode else "read",
        "description": name,
    }


def edit_cameras(snap: Path, fn: Callable[[dict], None], raw: bool = False) -> None:
    file = snap / "cameras.json"
    doc = json.loads(file.read_text())
    fn(doc)
    file.write_text(json.dumps(doc, allow_nan=True))  # NaN/Infinity as JSON5-ish literals


# ----------------------------------------------------------------------------- snapshot cases
@case
def truncated_rgb_png(d: Path) -> dict:
    snap = good_snapshot(d / "snapshot")
    f = snap / "cam0/rgb.png"
    f.write_bytes(f.read_bytes()[: len(f.read_bytes()) // 3])
    return snap_expect(
        "rgb.png cut to a third (header intact, pixels missing)",
        "cam0/rgb.png",
        "SnapshotError",
        "cannot be decoded",
        decode=True,
    )


@case
def truncated_depth_header(d: Path) -> dict:
    snap = good_snapshot(d / "snapshot")
    f = snap / "cam1/depth.png"
    f.write_bytes(f.read_bytes()[:20])
    return snap_expect("depth.png cut inside its header", "cam1/depth.png", "SnapshotError", "PNG")


@case
def depth_8bit(d: Path) -> dict:
    import cv2

    snap = good_snapshot(d / "snapshot")
    cv2.imwrite(str(snap / "cam0/depth.png"), np.full((H, W), 60, np.uint8))
    return snap_expect(
        "depth saved as 8-bit", "cam0/depth.png", "SnapshotError", "16-bit single-channel"
    )


@case
def depth_float(d: Path) -> dict:
    import cv2

    snap = good_snapshot(d / "snapshot")
    ok, buf = cv2.imencode(".tiff", np.full((H, W), 0.6, np.float32))
    assert ok
    (snap / "cam0/depth.png").write_bytes(buf.tobytes())  # float32 TIFF named depth.png
    return snap_expect(
        "float32 depth (a TIFF saved as depth.png)", "cam0/depth.png", "SnapshotError", "not a PNG"
    )


@case
def depth_rgb16(d: Path) -> dict:
    import cv2

    snap = good_snapshot(d / "snapshot")
    cv2.imwrite(str(snap / "cam1/depth.png"), np.full((H, W, 3), 600, np.uint16))
    return snap_expect(
        "depth saved as 16-bit RGB", "cam1/depth.png", "SnapshotError", "single-channel"
    )


@case
def wrong_image_size(d: Path) -> dict:
    import cv2

    snap = good_snapshot(d / "snapshot")
    cv2.imwrite(str(snap / "cam1/rgb.png"), np.zeros((H // 2, W // 2, 3), np.uint8))
    return snap_expect(
        "rgb.png half the size cameras.json says",
        "cam1/rgb.png",
        "SnapshotError",
        "but cameras.json says",
    )


@case
def nan_intrinsics(d: Path) -> dict:
    snap = good_snapshot(d / "snapshot")
    edit_cameras(snap, lambda doc: doc["cameras"][0]["K"][0].__setitem__(0, float("nan")))
    return snap_expect("NaN focal length in K", "cameras.json", "SnapshotError", "NaN or infinity")


@case
def inf_pose(d: Path) -> dict:
    snap = good_snapshot(d / "snapshot")
    edit_cameras(snap, lambda doc: doc["cameras"][1]["T_world_cam"][0].__setitem__(3, float("inf")))
    return snap_expect(
        "infinite translation in T_world_cam", "cameras.json", "SnapshotError", "NaN or infinity"
    )


@case
def nonrigid_pose(d: Path) -> dict:
    snap = good_snapshot(d / "snapshot")

    def scale(doc: dict) -> None:
        T = np.asarray(doc["cameras"][0]["T_world_cam"])
        T[:3, :3] *= 1.5  # scaled rotation: not a rigid transform
        doc["cameras"][0]["T_world_cam"] = T.tolist()

    edit_cameras(snap, scale)
    return snap_expect(
        "T_world_cam rotation scaled by 1.5", "cameras.json", "SnapshotError", "not orthonormal"
    )


@case
def reflected_pose(d: Path) -> dict:
    snap = good_snapshot(d / "snapshot")

    def mirror(doc: dict) -> None:
        T = np.asarray(doc["cameras"][0]["T_world_cam"])
        T[:3, 0] *= -1  # det(R) = -1: a reflection
        doc["cameras"][0]["T_world_cam"] = T.tolist()

    edit_cameras(snap, mirror)
    return snap_expect("T_world_cam is a reflection", "cameras.json", "SnapshotError", "rigid")


@case
def missing_camera_key(d: Path) -> dict:
    snap = good_snapshot(d / "snapshot")
    edit_cameras(snap, lambda doc: doc["cameras"][1].pop("K"))
    return snap_expect("camera without K", "cameras.json", "SnapshotError", "missing key 'K'")


@case
def cameras_not_json(d: Path) -> dict:
    snap = good_snapshot(d / "snapshot")
    (snap / "cameras.json").write_text('{"cameras": [')
    return snap_expect("cameras.json cut off", "cameras.json", "SnapshotError", "invalid JSON")


@case
def empty_mask(d: Path) -> dict:
    good_snapshot(d / "snapshot", mask="empty")
    return {
        "kind": "perception",
        "input": "snapshot",
        "file": "snapshot",
        "error": "PerceptionError",
        "reason": "empty",
        "description": "every mask.png is all zeros",
    }


@case
def all_rope_mask(d: Path) -> dict:
    good_snapshot(d / "snapshot", mask="all")
    return {
        "kind": "perception",
        "input": "snapshot",
        "file": None,
        "error": None,  # not an error: perception keeps only pixels above the table ...
        "warning": "implausible",  # ... and says the mask is wrong
        "description": "every mask.png is all 255 (everything is rope)",
    }


# ----------------------------------------------------------------------------- teleop cases
def teleop_expect(name: str, file: str, reason: str) -> dict:
    return {
        "kind": "teleop",
        "input": file,
        "file": file,
        "error": "DemoFormatError",
        "reason": reason,
        "description": name,
    }


@case
def teleop_missing_columns(d: Path) -> dict:
    t, p = good_poses()
    write_csv(d / "teleop.csv", t, p, drop=("right_qw", "left_openness"))
    return teleop_expect("CSV without right_qw, left_openness", "teleop.csv", "missing columns")


@case
def teleop_no_time_column(d: Path) -> dict:
    t, p = good_poses()
    np.savez(d / "teleop.npz", poses=p)
    return teleop_expect("NPZ without a time array", "teleop.npz", "missing timestamp column")


@case
def teleop_backwards_time(d: Path) -> dict:
    t, p = good_poses()
    t[20:25] = t[20:25][::-1]
    write_csv(d / "teleop.csv", t, p)
    return teleop_expect("timestamps reversed in rows 20-24", "teleop.csv", "backwards")


@case
def teleop_duplicate_time(d: Path) -> dict:
    t, p = good_poses()
    t[11] = t[10]
    write_csv(d / "teleop.csv", t, p)
    return teleop_expect("two rows with the same timestamp", "teleop.csv", "duplicated")


@case
def teleop_nan_pose(d: Path) -> dict:
    t, p = good_poses()
    p[7, 2] = np.nan
    write_csv(d / "teleop.csv", t, p)
    return teleop_expect("NaN z in row 7", "teleop.csv", "NaN")


@case
def teleop_zero_quaternion(d: Path) -> dict:
    t, p = good_poses()
    p[3, 11:15] = 0.0
    np.savez(d / "teleop.npz", t=t, poses=p)
    return teleop_expect("right quaternion all zeros", "teleop.npz", "zero norm")


@case
def teleop_wrong_width(d: Path) -> dict:
    t, p = good_poses()
    np.savez(d / "teleop.npz", t=t, poses=p[:, :14])
    return teleop_expect("poses (T, 14) instead of (T, 16)", "teleop.npz", "(T, 16)")


@case
def teleop_not_a_number(d: Path) -> dict:
    t, p = good_poses()
    write_csv(d / "teleop.csv", t, p)
    lines = (d / "teleop.csv").read_text().splitlines()
    cells = lines[5].split(",")
    cells[3] = "abc"
    lines[5] = ",".join(cells)
    (d / "teleop.csv").write_text("\n".join(lines) + "\n")
    return teleop_expect("a cell reads 'abc'", "teleop.csv", "not a number")


@case
def teleop_garbage_npz(d: Path) -> dict:
    (d / "teleop.npz").write_bytes(b"PK\x03\x04 this is not a zip archive" * 10)
    return teleop_expect("random bytes named .npz", "teleop.npz", "not a readable NPZ")


@case
def teleop_empty_csv(d: Path) -> dict:
    (d / "teleop.csv").write_text("")
    return teleop_expect("zero-byte CSV", "teleop.csv", "empty file")


# ----------------------------------------------------------------------------- dataset cases
def small_dataset(path: Path) -> Path:
    sys.path.insert(0, str(HERE))
    from reliability_helpers import build_dataset

    return build_dataset(path, n_demos=2, n_frames=6)


def dataset_expect(name: str, file: str | None, reason: str | None, **kw) -> dict:
    return {
        "kind": "dataset",
        "input": "dataset",
        "file": None if file is None else f"dataset/{file}",
        "error": None if reason is None else "DemoFormatError",
        "reason": reason,
        "description": name,
        **kw,
    }


@case
def demo_extra_junk(d: Path) -> dict:
    ds = small_dataset(d / "dataset")
    demo = ds / "demos/demo_000"
    (demo / "notes.txt").write_text("the operator sneezed")
    (demo / ".DS_Store").write_bytes(b"\x00\x01junk")
    (demo / "junk").mkdir()
    (demo / "junk/random.bin").write_bytes(np.random.default_rng(0).bytes(256))
    (demo / "revisions").mkdir()
    (demo / "revisions/000001.json.bak").write_text("{not json")
    (demo / "revisions/.000002.json.abc.tmp").write_text('{"half": ')
    (demo / "revisions/README").write_text("hand-written notes")
    # (every folder holds a file: git keeps no empty folders, and the committed corpus must
    # equal a regenerated one)
    (ds / "demos/not a demo").mkdir()
    (ds / "demos/not a demo/notes.txt").write_text("a folder whose name is no demo id")
    (ds / "demos/stray_file.txt").write_text("x")
    (ds / "demos/.tmp-demo_009-x").mkdir()  # an interrupted add_demo
    (ds / "demos/.tmp-demo_009-x/meta.json").write_text('{"id": "demo_009", "rope_')
    (ds / "demos/no_meta").mkdir()
    (ds / "demos/no_meta/teleop.csv").write_text("t,left_x\n0.0,0.1\n")
    return dataset_expect(
        "junk files/folders inside a demo, its revisions/ and demos/",
        None,
        None,
        demos=["demo_000", "demo_001"],
        revisions={"demo_000": []},
    )


@case
def demo_bad_meta(d: Path) -> dict:
    ds = small_dataset(d / "dataset")
    (ds / "demos/demo_001/meta.json").write_text('{"id": "demo_001", "rope_id": ')
    return dataset_expect("meta.json cut off", "demos/demo_001/meta.json", "invalid JSON")


@case
def demo_meta_missing_key(d: Path) -> dict:
    ds = small_dataset(d / "dataset")
    (ds / "demos/demo_001/meta.json").write_text('{"id": "demo_001", "split": "val"}')
    return dataset_expect("meta.json without rope_id", "demos/demo_001/meta.json", "rope_id")


@case
def revision_corrupt(d: Path) -> dict:
    ds = small_dataset(d / "dataset")
    rev = ds / "demos/demo_000/revisions"
    rev.mkdir()
    (rev / "000001.json").write_text('{"number": 1, "base": null, "particles": [[0, 0')
    return dataset_expect(
        "a revision file cut off", "demos/demo_000/revisions/000001.json", "invalid JSON"
    )


@case
def revision_wrong_shape(d: Path) -> dict:
    ds = small_dataset(d / "dataset")
    rev = ds / "demos/demo_000/revisions"
    rev.mkdir()
    doc = {
        "number": 1,
        "base": None,
        "time": "",
        "author": "x",
        "edits": [],
        "skeleton": [[0, 0, 0], [1, 0, 0]],
        "crossings": [],
        "particles": [[0.0, 1.0]] * 100,
        "code_version": "x",
    }
    (rev / "000001.json").write_text(json.dumps(doc))
    return dataset_expect(
        "revision particles (100, 2)", "demos/demo_000/revisions/000001.json", "(N, 3)"
    )


@case
def perception_corrupt(d: Path) -> dict:
    ds = small_dataset(d / "dataset")
    (ds / "demos/demo_001/derived/perception.json").write_text("[1, 2, 3]")
    return dataset_expect(
        "derived/perception.json is a list",
        "demos/demo_001/derived/perception.json",
        "top level must be an object",
    )


@case
def dataset_json_wrong_format(d: Path) -> dict:
    ds = small_dataset(d / "dataset")
    doc = json.loads((ds / "dataset.json").read_text())
    doc["format"] = "something-else"
    (ds / "dataset.json").write_text(json.dumps(doc))
    return dataset_expect("dataset.json of another tool", "dataset.json", "not a ropetwin dataset")


# ----------------------------------------------------------------------------- checkpoints
def tiny_config(**changes):
    from core.policy.configuration_act import ACTConfig

    base = dict(
        variant="particles",
        dim_model=32,
        n_heads=2,
        dim_feedforward=64,
        n_encoder_layers=1,
        n_decoder_layers=1,
        n_vae_encoder_layers=1,
        latent_dim=8,
        particle_hidden_dim=32,
        n_particles=100,
    )
    base.update(changes)
    return ACTConfig(**base)


def write_run(run: Path, weights_cfg, config_cfg) -> None:
    from core.policy.checkpoint import save_weights
    from core.policy.modeling_act import ACTPolicy

    run.mkdir(parents=True)
    save_weights(run / "model.safetensors", ACTPolicy(weights_cfg), weights_cfg)
    (run / "config.json").write_text(config_cfg.to_json())


def ckpt_expect(name: str, reason: str) -> dict:
    return {
        "kind": "checkpoint",
        "input": "run",
        "file": "run/model.safetensors",
        "error": "CheckpointMismatchError",
        "reason": reason,
        "description": name,
    }


@case
def checkpoint_other_config(d: Path) -> dict:
    write_run(d / "run", tiny_config(dim_model=32), tiny_config(dim_model=64))
    return ckpt_expect("weights of a dim_model=32 policy, config says 64", "another config")


@case
def checkpoint_other_variant_no_meta(d: Path) -> dict:
    from safetensors.torch import save_file

    from core.policy.modeling_act import ACTPolicy

    run = d / "run"
    run.mkdir(parents=True)
    model = ACTPolicy(tiny_config(dim_model=32))
    save_file({k: v.contiguous() for k, v in model.state_dict().items()}, run / "model.safetensors")
    (run / "config.json").write_text(tiny_config(dim_model=48).to_json())
    return ckpt_expect("plain safetensors (no config inside) of another size", "does not fit")


@case
def checkpoint_not_safetensors(d: Path) -> dict:
    run = d / "run"
    run.mkdir(parents=True)
    (run / "model.safetensors").write_bytes(b"\x80\x04\x95 a pickle, not safetensors" * 4)
    (run / "config.json").write_text(tiny_config().to_json())
    return ckpt_expect("a pickle named model.safetensors", "not a readable safetensors")


# ----------------------------------------------------------------------------- main
def generate(out: Path = DEFAULT_OUT, only: list[str] | None = None) -> list[str]:
    """(Re)write every case folder under `out`; returns the case names."""
    out.mkdir(parents=True, exist_ok=True)
    names = []
    for name, fn in CASES.items():
        if only and name not in only:
            continue
        d = out / name
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir(parents=True)
        expected = {"case": name, **fn(d)}
        (d / "expected.json").write_text(json.dumps(expected, indent=2) + "\n")
        names.append(name)
    (out / "README.md").write_text(
        "# Bad-input corpus\n\nGenerated by `tests/reliability/make_bad_corpus.py` "
        "(do not edit by hand). Each folder breaks one thing; `expected.json` names the "
        "loader (`kind`), the file the error must name and a substring of the reason.\n\n"
        + "\n".join(
            f"- `{n}`: {json.loads((out / n / 'expected.json').read_text())['description']}"
            for n in sorted(CASES)
            if (out / n / "expected.json").exists()
        )
        + "\n"
    )
    return names


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="corpus folder")
    ap.add_argument("--case", action="append", help="only this case (repeatable)")
    args = ap.parse_args()
    names = generate(args.out, args.case)
    print(f"wrote {len(names)} cases to {args.out}")


if __name__ == "__main__":
    main()
