"""Viewport frames without a window: (depsgraph, view matrix, projection matrix, width,
height) → a linear RGBA frame, through the same pipeline as F12. The render engine's
view_update / view_draw (operators/engine.py) are thin glue over a `ViewportSession`.

What a session keeps between frames, and why:
- the scene arrays, re-read only after a depsgraph update (a view change alone swaps the
  camera), so orbiting costs no mesh export; and each object's mesh (core.viewport.
  GeometryCache) until an update changes its geometry, so moving an object re-reads its
  matrix alone;
- the last plan per quality (core.viewport.PlanCache): a target whose arrays are unchanged
  and whose R̄ and slabs' rays (core.viewport.plan_turn) turned by less than
  core.viewport.R_BAR_TOLERANCE keeps its plan, so the renderer's sample-texture cache hits
  for it; a moved or edited target is re-planned and only its own sample textures are drawn
  again (gpu_passes/slab_cache.py); a draft after
  a pure view change keeps the whole plan, unplanned, while core.viewport.view_keeps_plan
  holds for the camera it was made for;
- the displayed texture (gpu_passes/display.py), freed with the session.
"""
from __future__ import annotations

import time
import traceback
from dataclasses import dataclass, replace
from typing import List, Optional

import numpy as np

from ..core import presets
from ..core.camera import UnsupportedView, camera_from_view
from ..core.planning import Settings
from ..core.viewport import (DRAFT, DRAFT_SAMPLE_TRIANGLES, DRAFT_SHADOW_TILE, DRAFT_SUPERSAMPLE,
                             DRAFT_TRACE_STEP, FINAL, GeometryCache, PlanCache, PlanReuse, Refinement,
                             Update, frame_size)
from ..gpu_passes.display import DisplayImage
from . import pipeline, scene_reader


@dataclass
class ViewFrame:
    rgba: np.ndarray              # (h, w, 4) linear, row 0 = top; core.viewport.frame_size of the view
    stats: dict                   # as pipeline.render_arrays gives them, plus the viewport's
    quality: str                  # core.viewport.DRAFT or FINAL
    reuse: PlanReuse              # which targets kept their plans


@dataclass
class Step:
    """What one view_draw call did: the frame it rendered (None when the one on screen was
    still current), the message to show instead of an image, and the seconds until it wants
    to be drawn again (the refinement once the view rests), or None."""
    frame: Optional[ViewFrame]
    message: Optional[str]
    wait: Optional[float]


@dataclass
class FrameQuality:
    """How a frame of one quality is planned and drawn (pipeline.render_arrays' arguments)."""
    settings: Settings
    mode: str
    supersample: int
    trace_step: int = 1
    shadow_tile: Optional[int] = None     # None: F12's


def quality_settings(scene, camera, quality: str) -> FrameQuality:
    """The draft preset on top of the scene's settings, with the draft's sample triangles,
    supersampling and reflection step (the camera is already core.viewport.frame_size's), or
    the scene's own."""
    base = pipeline.settings_for(scene)
    if quality == DRAFT:
        settings, mode, _ = presets.preset("draft", base, camera.pixel_angle)
        return FrameQuality(replace(settings, sample_triangles=DRAFT_SAMPLE_TRIANGLES), mode,
                            DRAFT_SUPERSAMPLE, DRAFT_TRACE_STEP, DRAFT_SHADOW_TILE)
    return FrameQuality(base, scene.glossy_planes.mode, scene.glossy_planes.supersample)


class ViewportSession:
    """One viewport's state between frames (see the module's docstring)."""

    def __init__(self, refinement: Optional[Refinement] = None):
        self.arrays = None
        self.scene_dirty = True
        self.geometry = GeometryCache()
        self.plans = PlanCache()
        self.display = DisplayImage()
        self.refinement = refinement or Refinement()
        self.revision = 0            # depsgraph updates seen, part of what a frame shows
        self.message: Optional[str] = None
        self.logged: Optional[str] = None

    def scene_changed(self, updates: Optional[List[Update]] = None):
        """The depsgraph reported updates: read the scene again on the next frame, keeping
        the meshes the updates leave as they were (all are read again without `updates`)."""
        self.geometry.apply(updates)
        self.scene_dirty = True
        self.revision += 1

    def step(self, depsgraph, view, projection, width: int, height: int) -> Step:
        """One redraw: render the draft or the final frame when the refinement asks for one
        and put it on the display texture. Every failure becomes the message, and the view
        is not tried again until it or the scene changes: a broken scene costs one attempt,
        not one per redraw."""
        key = (tuple(map(tuple, view)), tuple(map(tuple, projection)), int(width), int(height),
               self.revision)
        quality = self.refinement.next(key)
        frame = None
        if quality is not None:
            try:
                frame = self.render(depsgraph, view, projection, width, height, quality)
                self.display.upload(frame.rgba)
                self.message = None
                self.refinement.done(quality)
            except Exception as exc:  # noqa: BLE001 - shown in the viewport, never re-raised per redraw
                self.display.free()
                self.refinement.done(FINAL)
                self.message = f"Glossy Planes: {exc}"
                if not isinstance(exc, pipeline.RenderFailed) and self.logged != self.message:
                    self.logged = self.message     # an unexpected error: its traceback, once
                    traceback.print_exc()
        return Step(frame, self.message, self.refinement.wait())

    def render(self, depsgraph, view, projection, width: int, height: int,
               quality: str = FINAL) -> ViewFrame:
        """One frame; RenderFailed with a message for the user on anything it cannot draw."""
        t0 = time.perf_counter()
        try:
            camera = camera_from_view(np.array(view, np.float64), np.array(projection, np.float64),
                                      *frame_size(width, height, quality))
        except UnsupportedView as exc:
            raise pipeline.RenderFailed(str(exc)) from exc
        scene = depsgraph.scene
        view_only = not self.scene_dirty and self.arrays is not None
        if not view_only:
            try:
                self.geometry.read = self.geometry.reused = 0
                self.arrays = scene_reader.read_scene(scene, depsgraph, camera, self.geometry)
            except scene_reader.SceneError as exc:
                raise pipeline.RenderFailed(str(exc)) from exc
            self.scene_dirty = False
        else:
            self.arrays = replace(self.arrays, camera=camera)
        t_read = time.perf_counter() - t0
        pipeline.ensure_gpu_context(scene)
        q = quality_settings(scene, camera, quality)
        t1 = time.perf_counter()
        # only a draft keeps its whole plan on a view change: the final frame is F12's
        plan, reuse = self.plans.plan(self.arrays, q.settings, quality, keep_whole=quality == DRAFT)
        t_plan = time.perf_counter() - t1
        rgba, stats = pipeline.render_arrays(self.arrays, q.settings, q.mode, supersample=q.supersample,
                                             plan=plan, trace_step=q.trace_step, shadow_tile=q.shadow_tile)
        stats["passes"] = {"read_scene": round(t_read, 6), **stats["passes"], "plan": round(t_plan, 6)}
        stats["total_seconds"] = round(time.perf_counter() - t0, 6)
        stats["viewport"] = {"quality": quality, "plans_kept": reuse.kept, "plan_kept_whole": reuse.whole,
                             "target_plans_remembered": reuse.remembered,
                             "plans_redone": reuse.replanned,
                             "objects_read": self.geometry.read, "objects_kept": self.geometry.reused}
        return ViewFrame(rgba, stats, quality, reuse)

    def free(self):
        self.display.free()
        self.plans.clear()
        self.geometry.clear()
        self.arrays = None


def render_view(depsgraph, view, projection, width: int, height: int, quality: str = FINAL,
                session: Optional[ViewportSession] = None) -> ViewFrame:
    """A viewport frame offscreen, as view_draw renders it; a one-off session unless given."""
    own = session is None
    session = session or ViewportSession()
    try:
        return session.render(depsgraph, view, projection, width, height, quality)
    finally:
        if own:
            session.free()
