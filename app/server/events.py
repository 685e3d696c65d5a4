"""What the service tells its clients: change events and the two request errors (REST maps
them to 404 and 400). Their own module so the service's parts (app.server.fidelity) share
them without importing the service."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ["BadRequestError", "Event", "NotFoundError"]


class NotFoundError(LookupError):
    """A demo, revision or run that does not exist (REST -> 404)."""


class BadRequestError(ValueError):
    """A request that is malformed (REST -> 400/422)."""


@dataclass
class Event:
    """Something changed: kind in revision | review | playback | runs | rope; the demo it
    concerns (None for a rope's parameters)."""

    kind: str
    demo_id: str | None = None
    data: dict[str, Any] = field(default_factory=dict)
