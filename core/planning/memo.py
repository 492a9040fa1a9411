"""What a plan may take from the last plan of the same view: the viewport plans every frame,
and a frame in which one target moved should plan that target alone.

A target's plan (plan.plan_target) is a function of its own positions, the reflector's
mirror samples and the view; the samples are a function of the reflector and the view. A
`PlanMemo` keeps both, keyed by fingerprints of exactly those inputs, and hands out copies
(the texture budget edits a plan after it is made), so a plan made with a memo equals the
one made without it. F12 plans without one.
"""
from __future__ import annotations

import copy
import dataclasses
from typing import Callable, Dict, List, Optional

import numpy as np

from ..scene_arrays import MeshArrays, SceneArrays
from .settings import Settings
from .visibility import SampleCache


def value_key(obj) -> tuple:
    """A hashable key of a dataclass of scalars and arrays (a camera, the settings)."""
    out = []
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        out.append(tuple(np.asarray(v, np.float64).ravel().tolist())
                   if isinstance(v, (np.ndarray, tuple, list)) else v)
    return tuple(out)


class PlanMemo:
    """The mirror samples and target plans of the last plan of one view (see the module)."""

    def __init__(self):
        self.view: Optional[tuple] = None
        self.samples: Optional[SampleCache] = None
        self.targets: Dict[tuple, object] = {}
        self.used: Dict[tuple, object] = {}
        self.hits = self.misses = 0      # target plans taken from the memo, and made, this plan

    def start(self, scene: SceneArrays, settings: Settings, psi: float) -> SampleCache:
        """Begin a plan: the samples of this view, kept when the camera, the settings, whether
        the scene is lit (projection.py) and every reflector (positions, normals, shine) are
        as they were, else new."""
        view = (value_key(scene.camera), value_key(settings), float(psi), scene.lighting is None,
                tuple((r.name, r.digest("positions", "normals"), float(r.shine))
                      for r in scene.reflectors))
        if view != self.view:
            self.view, self.samples, self.targets = view, SampleCache(settings.sample_triangles), {}
        self.used, self.hits, self.misses = {}, 0, 0
        return self.samples

    def target(self, reflector: str, name: str, meshes: List[MeshArrays], make: Callable[[], object]):
        """The plan of target `name` (drawn from `meshes`) for `reflector`: a copy of the
        memo's where their positions are unchanged, else make()'s."""
        key = (reflector, name, tuple((m.name, m.digest("positions")) for m in meshes))
        if key in self.targets:
            self.hits += 1
        else:
            self.misses += 1
            self.targets[key] = make()
        self.used[key] = self.targets[key]
        return copy.deepcopy(self.targets[key])

    def finish(self):
        """End a plan: forget the target plans it did not use (a moved target's old places)."""
        self.targets, self.used = self.used, {}
