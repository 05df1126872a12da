"""Dynamic transforms (``/tf``) and frame chains through static and dynamic edges.

A :class:`DynamicTransform` holds the samples of one moving edge (a pan joint, an arm's
link): the pose of ``child`` in ``parent`` at increasing stamps. :meth:`DynamicTransform.at`
interpolates it between the samples around a stamp — translation linearly, rotation along
the geodesic (slerp: ``R_k exp(u log(R_kᵀ R_k+1))``) — and gives ``None`` outside the
sampled span (no extrapolation, as tf2). :func:`find_chain` finds the path between two
frames through the static tree and the dynamic edges (a static transform of a child wins
over a dynamic one); :func:`chain_at` composes a path at one stamp.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from lislam_cli.core import so3
from lislam_cli.core.frames import FrameTree, StaticTransform, Transform
from lislam_cli.errors import LogError

__all__ = ["DynamicEdges", "DynamicTransform", "Hop", "chain_at", "find_chain"]

Array = NDArray[np.float64]
Ints = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class DynamicTransform:
    """Samples of the pose of ``child`` in ``parent``: ``stamps`` (n,) increasing,
    ``translations`` (n, 3), ``rotations`` (n, 3, 3)."""

    parent: str
    child: str
    stamps: Ints
    translations: Array
    rotations: Array

    @property
    def span(self) -> tuple[int, int]:
        return int(self.stamps[0]), int(self.stamps[-1])

    def at(self, stamp_ns: int) -> Transform | None:
        """The pose at ``stamp_ns``, interpolated; ``None`` outside the samples' span."""
        s = self.stamps
        if stamp_ns < s[0] or stamp_ns > s[-1]:
            return None
        k = int(np.searchsorted(s, stamp_ns, side="right")) - 1
        if s[k] == stamp_ns:
            return Transform(self.rotations[k].copy(), self.translations[k].copy())
        u = (stamp_ns - int(s[k])) / (int(s[k + 1]) - int(s[k]))
        r0, r1 = self.rotations[k], self.rotations[k + 1]
        t0, t1 = self.translations[k], self.translations[k + 1]
        rotation = r0 @ so3.exp(u * so3.log(r0.T @ r1))
        return Transform(rotation, t0 + u * (t1 - t0))


class DynamicEdges:
    """Collects ``/tf`` samples; :meth:`build` sorts them into :class:`DynamicTransform`s.

    A child seen under two parents is recorded in ``conflicts`` (a path through it is an
    error); samples of equal stamps keep the first.
    """

    def __init__(self) -> None:
        self._parent: dict[str, str] = {}
        self._samples: dict[str, list[tuple[int, Array, Array]]] = {}
        self.conflicts: dict[str, set[str]] = {}

    def add(self, parent: str, child: str, stamp_ns: int, transform: Transform) -> None:
        known = self._parent.setdefault(child, parent)
        if known != parent:
            self.conflicts.setdefault(child, {known}).add(parent)
            return
        self._samples.setdefault(child, []).append(
            (stamp_ns, transform.translation, transform.rotation)
        )

    def build(self) -> dict[str, DynamicTransform]:
        out = {}
        for child, samples in self._samples.items():
            stamps = np.array([s[0] for s in samples], dtype=np.int64)
            order = np.argsort(stamps, kind="stable")
            stamps = stamps[order]
            keep = np.concatenate([[True], np.diff(stamps) > 0])
            chosen = order[keep]
            out[child] = DynamicTransform(
                self._parent[child],
                child,
                stamps[keep],
                np.array([samples[i][1] for i in chosen], dtype=np.float64).reshape(-1, 3),
                np.array([samples[i][2] for i in chosen], dtype=np.float64).reshape(-1, 3, 3),
            )
        return out


@dataclass(frozen=True)
class Hop:
    """One step of a chain: an edge, used from child to parent or (``inverse``) back."""

    edge: StaticTransform | DynamicTransform
    inverse: bool

    @property
    def dynamic(self) -> bool:
        return isinstance(self.edge, DynamicTransform)


def find_chain(
    tree: FrameTree,
    dynamic: Mapping[str, DynamicTransform],
    target: str,
    source: str,
    conflicts: Mapping[str, set[str]] | None = None,
) -> list[Hop] | None:
    """The hops from ``source`` to ``target`` (``p_target = T p_source``), or ``None``.

    LogError when the path passes a frame with two parents on ``/tf``.
    """
    edges: dict[str, StaticTransform | DynamicTransform] = dict(dynamic)
    edges.update({e.child: e for e in tree})  # a static transform of a child wins
    neighbours: dict[str, list[tuple[str, Hop]]] = {}
    for e in edges.values():
        neighbours.setdefault(e.child, []).append((e.parent, Hop(e, False)))
        neighbours.setdefault(e.parent, []).append((e.child, Hop(e, True)))
    reached: dict[str, list[Hop]] = {source: []}
    queue = deque([source])
    while queue:
        frame = queue.popleft()
        if frame == target:
            break
        for nxt, hop in sorted(neighbours.get(frame, []), key=lambda n: n[0]):
            if nxt not in reached:
                reached[nxt] = [*reached[frame], hop]
                queue.append(nxt)
    path = reached.get(target)
    if path is None:
        return None
    for hop in path:
        if conflicts and hop.dynamic and hop.edge.child in conflicts:
            parents = sorted(conflicts[hop.edge.child])
            raise LogError(
                f"frame '{hop.edge.child}' has several parents on /tf ({', '.join(parents)}): "
                "its chain is ambiguous"
            )
    return path


def chain_at(hops: list[Hop], stamp_ns: int) -> Transform | DynamicTransform:
    """``T_target_source`` of a chain at ``stamp_ns``; the first dynamic edge whose span
    does not hold the stamp instead of a transform."""
    out = Transform.identity()
    for hop in hops:  # from the source upwards: T = T_hop ∘ T
        edge = hop.edge
        if isinstance(edge, DynamicTransform):
            found = edge.at(stamp_ns)
            if found is None:
                return edge
            t = found
        else:
            t = edge.transform
        out = (t.inverse() if hop.inverse else t).compose(out)
    return out
