"""The edit vocabulary revisions store: the correction operations a person makes on a skeleton.

A skeleton is an ordered chain of 3D nodes plus crossings. Internally a crossing is kept as
two (segment index, fraction along the segment) locations so that node edits carry it along;
`to_arclength()` turns it back into the contract's arc-length fractions `s_over`, `s_under`.
Edits are plain JSON dicts (they are stored verbatim in revisions and sent over REST):

- `{"op": "flip", "crossing": i}`                       swap which strand is over
- `{"op": "move", "node": i, "position": [x, y, z]}`    move one node
- `{"op": "insert", "segment": i, "position": [x,y,z]}` new node on segment i (midpoint if omitted)
- `{"op": "delete", "node": i}`                         remove a node (at least 3 stay)
- `{"op": "repair", "crossing": i}`                     re-pair the branches at a crossing
  (reverse the chain between its two passes, so the strands bounce instead of crossing)
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from core.annotate.colours import arclength_colours
from core.data.polyline import cumulative_arc_length

EDIT_OPS = ("flip", "move", "insert", "delete", "repair")


class EditError(ValueError):
    """An edit that cannot be applied (unknown op, index out of range, bad position)."""


@dataclass
class CrossingRef:
    """A crossing located on the chain: over/under passes as (segment, fraction) pairs."""

    over: tuple[int, float]
    under: tuple[int, float]
    confidence: float = 1.0


@dataclass
class EditableSkeleton:
    """Ordered nodes (M, 3) and crossings; the object every correction operates on."""

    nodes: np.ndarray
    crossings: list[CrossingRef] = field(default_factory=list)

    # ----------------------------------------------------------------- conversion
    @classmethod
    def from_arclength(
        cls, nodes: np.ndarray, crossings: list[dict[str, Any]] | list[Any]
    ) -> EditableSkeleton:
        """Build from nodes and crossings given as arc-length fractions (dicts or objects)."""
        nodes = np.asarray(nodes, dtype=np.float64).reshape(-1, 3)
        if len(nodes) < 2:
            raise EditError(f"a skeleton needs at least 2 nodes, got {len(nodes)}")
        if not np.all(np.isfinite(nodes)):
            raise EditError("skeleton nodes contain NaN or inf")
        skel = cls(nodes=nodes.copy(), crossings=[])
        for c in crossings:
            s_over = float(_get(c, "s_over"))
            s_under = float(_get(c, "s_under"))
            conf = float(_get(c, "confidence", 1.0))
            skel.crossings.append(
                CrossingRef(skel._locate(s_over), skel._locate(s_under), confidence=conf)
            )
        return skel

    def to_arclength(self) -> list[dict[str, Any]]:
        """Crossings as the contract's dicts: s_over, s_under, position (3,), confidence."""
        out = []
        for c in self.crossings:
            p_over = self.point(c.over)
            p_under = self.point(c.under)
            out.append(
                {
                    "s_over": self.arclength(c.over),
                    "s_under": self.arclength(c.under),
                    "position": ((p_over + p_under) / 2.0).tolist(),
                    "confidence": float(c.confidence),
                }
            )
        return out

    def copy(self) -> EditableSkeleton:
        return EditableSkeleton(self.nodes.copy(), copy.deepcopy(self.crossings))

    # ----------------------------------------------------------------- geometry
    def cumulative(self) -> np.ndarray:
        """Arc length at each node, starting at 0."""
        return cumulative_arc_length(self.nodes)

    def length(self) -> float:
        return float(self.cumulative()[-1])

    def arclength(self, loc: tuple[int, float]) -> float:
        """Arc-length fraction in [0, 1] of a (segment, fraction) location."""
        cum = self.cumulative()
        seg, t = loc
        total = cum[-1] if cum[-1] > 0 else 1.0
        return float((cum[seg] + t * (cum[seg + 1] - cum[seg])) / total)

    def point(self, loc: tuple[int, float]) -> np.ndarray:
        seg, t = loc
        return (1.0 - t) * self.nodes[seg] + t * self.nodes[seg + 1]

    def _locate(self, s: float) -> tuple[int, float]:
        if not np.isfinite(s) or s < -1e-9 or s > 1 + 1e-9:
            raise EditError(f"crossing arc-length fraction {s} is outside [0, 1]")
        cum = self.cumulative()
        target = float(np.clip(s, 0.0, 1.0)) * cum[-1]
        seg = int(np.clip(np.searchsorted(cum, target, side="right") - 1, 0, len(cum) - 2))
        span = cum[seg + 1] - cum[seg]
        t = 0.0 if span <= 0 else float(np.clip((target - cum[seg]) / span, 0.0, 1.0))
        return seg, t

    def segment_colours(self) -> np.ndarray:
        """(M-1, 3) uint8 colours of the segments by arc length (viridis-like ramp)."""
        cum = self.cumulative()
        mid = (cum[:-1] + cum[1:]) / 2.0 / max(cum[-1], 1e-12)
        return arclength_colours(mid)

    # ----------------------------------------------------------------- edits
    def apply(self, edit: dict[str, Any]) -> EditableSkeleton:
        """Return a new skeleton with one edit applied (self is unchanged)."""
        if not isinstance(edit, dict) or "op" not in edit:
            raise EditError(f"an edit must be an object with an 'op' key, got {edit!r}")
        op = edit["op"]
        out = self.copy()
        if op == "flip":
            c = out.crossings[out._crossing_index(edit)]
            c.over, c.under = c.under, c.over
        elif op == "move":
            i = out._node_index(edit, "node")
            out.nodes[i] = _position(edit)
        elif op == "insert":
            out._insert(edit)
        elif op == "delete":
            out._delete(edit)
        elif op == "repair":
            out._repair(edit)
        else:
            raise EditError(f"unknown edit op {op!r}; expected one of {', '.join(EDIT_OPS)}")
        return out

    def apply_all(self, edits: list[dict[str, Any]]) -> EditableSkeleton:
        skel = self
        for k, e in enumerate(edits):
            try:
                skel = skel.apply(e)
            except EditError as exc:
                raise EditError(f"edit {k}: {exc}") from None
        return skel

    def _node_index(self, edit: dict[str, Any], key: str) -> int:
        i = edit.get(key)
        if not isinstance(i, int) or isinstance(i, bool) or not 0 <= i < len(self.nodes):
            raise EditError(f"'{key}' must be an integer in [0, {len(self.nodes) - 1}], got {i!r}")
        return i

    def _crossing_index(self, edit: dict[str, Any]) -> int:
        i = edit.get("crossing")
        n = len(self.crossings)
        if not isinstance(i, int) or isinstance(i, bool) or not 0 <= i < n:
            raise EditError(f"'crossing' must be an integer in [0, {n - 1}], got {i!r}")
        return i

    def _insert(self, edit: dict[str, Any]) -> None:
        seg = edit.get("segment")
        if not isinstance(seg, int) or isinstance(seg, bool) or not 0 <= seg < len(self.nodes) - 1:
            raise EditError(
                f"'segment' must be an integer in [0, {len(self.nodes) - 2}], got {seg!r}"
            )
        a, b = self.nodes[seg], self.nodes[seg + 1]
        pos = _position(edit) if edit.get("position") is not None else (a + b) / 2.0
        # Fraction of the new node along the old segment (projection), for moving crossings.
        ab = b - a
        denom = float(ab @ ab)
        u = 0.5 if denom <= 0 else float(np.clip((pos - a) @ ab / denom, 1e-6, 1 - 1e-6))
        self.nodes = np.insert(self.nodes, seg + 1, pos, axis=0)

        def remap(loc: tuple[int, float]) -> tuple[int, float]:
            s, t = loc
            if s < seg:
                return loc
            if s > seg:
                return (s + 1, t)
            return (seg, t / u) if t <= u else (seg + 1, (t - u) / (1 - u))

        for c in self.crossings:
            c.over, c.under = remap(c.over), remap(c.under)

    def _delete(self, edit: dict[str, Any]) -> None:
        i = self._node_index(edit, "node")
        if len(self.nodes) <= 3:
            raise EditError("cannot delete: a skeleton keeps at least 3 nodes")
        old = self.copy()
        self.nodes = np.delete(self.nodes, i, axis=0)
        # Re-locate each crossing pass at its old 3D point on the merged segment.
        for c in self.crossings:
            c.over = self._relocate_after_delete(old, c.over, i)
            c.under = self._relocate_after_delete(old, c.under, i)

    def _relocate_after_delete(
        self, old: EditableSkeleton, loc: tuple[int, float], i: int
    ) -> tuple[int, float]:
        """Where a pass on the old chain lies after node i was removed."""
        s, t = loc
        if s < i - 1:
            return loc
        if s > i:
            return (s - 1, t)
        # The pass was on a segment touching node i: project its old point onto the segment
        # that now spans the gap (or the new end segment when an end node went).
        seg = min(max(i - 1, 0), len(self.nodes) - 2)
        p = old.point(loc)
        a, b = self.nodes[seg], self.nodes[seg + 1]
        ab = b - a
        denom = float(ab @ ab)
        u = 0.5 if denom <= 0 else float(np.clip((p - a) @ ab / denom, 0.0, 1.0))
        return (seg, u)

    def _repair(self, edit: dict[str, Any]) -> None:
        k = self._crossing_index(edit)
        c = self.crossings[k]
        (sa, _), (sb, _) = sorted([c.over, c.under])
        if sa == sb:
            raise EditError(f"crossing {k}: both passes lie on the same segment")
        # 2-opt: nodes sa+1 .. sb are reversed; the segments sa and sb now join the other
        # branches, so this crossing disappears.
        lo, hi = sa + 1, sb
        self.nodes[lo : hi + 1] = self.nodes[lo : hi + 1][::-1].copy()

        def remap(loc: tuple[int, float]) -> tuple[int, float]:
            s, t = loc
            if lo <= s < hi:  # segment between two reversed nodes
                return (lo + hi - 1 - s, 1.0 - t)
            return loc

        del self.crossings[k]
        kept = []
        for other in self.crossings:
            if other.over[0] in (sa, sb) or other.under[0] in (sa, sb):
                continue  # its segment was reconnected; perception's pairing no longer holds
            other.over, other.under = remap(other.over), remap(other.under)
            kept.append(other)
        self.crossings = kept


def _get(obj: Any, key: str, default: Any = None) -> Any:
    if isinstance(obj, dict):
        if key not in obj and default is None:
            raise EditError(f"crossing is missing '{key}'")
        return obj.get(key, default)
    if not hasattr(obj, key) and default is None:
        raise EditError(f"crossing is missing '{key}'")
    return getattr(obj, key, default)


def _position(edit: dict[str, Any]) -> np.ndarray:
    p = edit.get("position")
    try:
        arr = np.asarray(p, dtype=np.float64)
    except (TypeError, ValueError):
        raise EditError(f"'position' must be 3 numbers, got {p!r}") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise EditError(f"'position' must be 3 finite numbers, got {p!r}")
    return arr
