"""Saved files and folders get the mode an ordinary write gives (the umask), so a dataset or an
export can be shared in a lab: atomic writes and temp folders must not keep mkstemp's 0600 or
mkdtemp's 0700."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np
import pytest
from data_helpers import build_dataset, make_poses

from core.data.atomic import atomic_write_json, current_umask
from core.export.exporter import export_dataset


@pytest.fixture
def umask():
    """Run the test under a chosen umask, restoring the previous one after."""
    old = os.umask(0o022)
    os.umask(old)
    masks = []

    def set_mask(mask: int) -> None:
        masks.append(os.umask(mask))

    yield set_mask
    os.umask(old)


def _modes(root: Path) -> dict[str, int]:
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in [*dirnames, *filenames]:
            p = Path(dirpath) / name
            out[str(p.relative_to(root))] = stat.S_IMODE(p.lstat().st_mode)
    return out


def _check_tree(root: Path, mask: int) -> None:
    modes = _modes(root)
    assert modes
    wrong = {
        name: oct(mode)
        for name, mode in modes.items()
        if mode != ((0o777 if (root / name).is_dir() else 0o666) & ~mask)
    }
    assert not wrong, f"under umask {oct(mask)}: {wrong}"


@pytest.mark.parametrize("mask", [0o022, 0o027, 0o002])
def test_dataset_and_exports_follow_the_umask(tmp_path: Path, umask, mask: int) -> None:
    umask(mask)
    assert current_umask() == mask
    ds = build_dataset(tmp_path / "ds")
    demo = ds.demo("d0")
    demo.set_review("reviewed", by="ana")
    demo.record_provenance("perception", params={})
    demo.revisions().append(
        base=None,
        author="ana",
        edits=[],
        skeleton=np.zeros((3, 3)),
        crossings=[],
        particles=np.zeros((10, 3)),
        code_version="test",
    )
    ds.add_demo("d9", "rope_a", "train", "synthetic", make_poses(4), overwrite=False)
    _check_tree(ds.path, mask)
    for fmt in ("lerobot", "act-hdf5", "npz"):
        out = tmp_path / f"export-{fmt}"
        export_dataset(ds, out, fmt, progress=False)
        _check_tree(out, mask)


def test_replacing_a_file_gives_it_the_umask_mode(tmp_path: Path, umask) -> None:
    umask(0o022)
    f = tmp_path / "x.json"
    f.write_text("{}")
    os.chmod(f, 0o600)  # as files written before this fix are
    atomic_write_json(f, {"a": 1})
    assert stat.S_IMODE(f.stat().st_mode) == 0o644
    umask(0o077)
    atomic_write_json(f, {"a": 2})
    assert stat.S_IMODE(f.stat().st_mode) == 0o600
