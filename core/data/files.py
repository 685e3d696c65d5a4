"""Reading and writing a dataset's small files: JSON that names the file when it is bad, NPZ/NPY
bytes written atomically."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from core.data.atomic import atomic_write_bytes
from core.data.errors import DemoFormatError


def read_json(path: Path) -> Any:
    """The JSON in `path`; DemoFormatError naming it when missing or not JSON."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DemoFormatError(path, "missing file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DemoFormatError(path, f"invalid JSON: {exc}") from None


def npy_bytes(arr: np.ndarray) -> bytes:
    """`arr` as the bytes of an .npy file (no pickles)."""
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=False)
    return buf.getvalue()


def write_npz(path: Path, **arrays: np.ndarray) -> None:
    """An uncompressed .npz of `arrays`, written atomically."""
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())
