"""The one error type perception raises: which stage failed and why, in words a user can act on."""

from __future__ import annotations


class PerceptionError(RuntimeError):
    """Perception found no trustworthy rope state (`stage` says where, `reason` why)."""

    def __init__(self, stage: str, reason: str, source: str | None = None) -> None:
        self.stage = stage
        self.reason = reason
        self.source = source
        where = f" ({source})" if source else ""
        super().__init__(f"perception failed at {stage}{where}: {reason}")
