"""Exports appear all at once: built in a temp folder named for its writer, swapped into place,
and whatever a killed export leaves beside OUT is cleaned up (or the previous one restored)."""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import socket
import time
import uuid
from pathlib import Path

MANIFEST = "ropetwin_manifest.json"  # written last: a folder with it is a complete export
HOST_TAG = hashlib.sha1(socket.gethostname().encode()).hexdigest()[:8]
TEMP_RE = re.compile(r"^\..+\.tmp-(?P<host>[0-9a-f]{8})-(?P<pid>\d+)-[0-9a-f]{8}$")
ORPHAN_AGE_S = 24 * 3600  # an unstamped temp folder (older versions) is dropped after this


def temp_name(out: Path) -> str:
    """`.OUT.tmp-<host>-<pid>-<random>`: the writer is in the name, made with the folder."""
    return f".{out.name}.tmp-{HOST_TAG}-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def _writer_gone(tmp: Path) -> bool:
    """Whether the process that made temp folder `tmp` is no longer running on this host."""
    m = TEMP_RE.match(tmp.name)
    if m is None:
        try:
            return time.time() - tmp.stat().st_mtime > ORPHAN_AGE_S
        except OSError:
            return False
    pid = int(m["pid"])
    if m["host"] != HOST_TAG or pid == os.getpid():
        return False  # another machine's export (shared disk), or this process's own
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except OSError:
        return False  # alive, another user's
    return False


def recover_interrupted_export(out: str | os.PathLike[str]) -> bool:
    """Undo what a killed export can leave: the previous export set aside as `.OUT.old-*`
    with OUT missing (where the atomic swap is not available) is renamed back; set-aside
    copies next to a present OUT are removed, as are the temp folders of exports beside OUT
    whose writer process has died. Returns whether a previous export was restored."""
    out = Path(out)
    if not out.parent.is_dir():
        return False
    for tmp in out.parent.glob(".*.tmp-*"):  # stamped ones of any export here, OUT's unstamped
        ours = TEMP_RE.match(tmp.name) or tmp.name.startswith(f".{out.name}.tmp-")
        if ours and tmp.is_dir() and _writer_gone(tmp):
            shutil.rmtree(tmp, ignore_errors=True)
    olds = sorted(out.parent.glob(f".{out.name}.old-*"), key=lambda p: p.stat().st_mtime)
    restored = False
    if olds and not out.exists() and (olds[-1] / MANIFEST).exists():
        os.rename(olds.pop(), out)
        restored = True
    for p in olds:
        shutil.rmtree(p, ignore_errors=True)
    return restored
