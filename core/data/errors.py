"""The one error type for malformed dataset input: it always names the offending file."""

from __future__ import annotations

import os
import zipfile
import zlib


class DemoFormatError(ValueError):
    """A demo, snapshot or teleop file is missing or malformed; `file` and `reason` say which."""

    def __init__(self, file: str | os.PathLike[str], reason: str) -> None:
        self.file = str(file)
        self.reason = reason
        super().__init__(f"{self.file}: {reason}")

    def __reduce__(self):  # keep the two-argument form picklable (Ray, multiprocessing)
        return (type(self), (self.file, self.reason))


# What numpy raises on a truncated, corrupt or non-NPZ file (np.load and reading its arrays).
NPZ_READ_ERRORS: tuple[type[BaseException], ...] = (
    ValueError,
    OSError,
    EOFError,
    NotImplementedError,
    zipfile.BadZipFile,
    zlib.error,
)
