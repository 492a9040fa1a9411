"""GPU allocations kept from one render to the next, as a renderer keeps its frame buffers.

Every pass of a frame allocates the same targets as the last frame did (the k× composite, the
reflection and its guide, the sample-texture array of the same plan), and a new allocation
costs about as much as drawing into it: llvmpipe zero-fills it (0.03 s for the 1536² float
composite of a 512² frame at 3×3 grid antialiasing, 0.03 s for a sample-texture array). A render's
`_Scope` takes its targets from here and gives them back when it closes; the slab cache and
the shadow cache give back the arrays and atlases they drop. Only contents are ever cached elsewhere; what comes from here is
cleared or fully overwritten by the pass that takes it.

Bounded: an object given back and not taken again within `KEEP_RENDERS` renders is dropped,
so the pool never holds more than the last renders' working set. `clear()` drops everything
(the add-on's unregister and `renderer.free_caches`).
"""
from __future__ import annotations

from typing import Callable, Dict, Hashable, List, Tuple

KEEP_RENDERS = 2


class Pool:
    def __init__(self):
        self._free: Dict[Hashable, List[Tuple[object, int]]] = {}
        self._render = 0

    def take(self, key: Hashable, make: Callable[[], object]) -> object:
        """An object of `key` given back earlier, or a new one from `make()`."""
        items = self._free.get(key)
        if items:
            return items.pop()[0]
        return make()

    def give(self, key: Hashable, obj) -> None:
        self._free.setdefault(key, []).append((obj, self._render))

    def end_render(self, drop: Callable[[object], None] = lambda obj: None) -> None:
        """Called when a render closes: drops what has not been taken for KEEP_RENDERS
        renders (`drop` frees what needs an explicit free, such as an offscreen)."""
        self._render += 1
        for key in list(self._free):
            kept = []
            for obj, when in self._free[key]:
                if self._render - when <= KEEP_RENDERS:
                    kept.append((obj, when))
                else:
                    drop(obj)
            if kept:
                self._free[key] = kept
            else:
                del self._free[key]

    def clear(self, drop: Callable[[object], None] = lambda obj: None) -> None:
        for items in self._free.values():
            for obj, _ in items:
                drop(obj)
        self._free.clear()

    def __len__(self) -> int:
        return sum(len(v) for v in self._free.values())
