"""What the viewport decides without bpy or gpu: which target plans a new view may keep, so
that the renderer's sample-texture cache hits, and when a draft frame is refined.

A target's sample textures are slab renders along its R̄, or in perspective from its
projection centre (a plane's mirrored eye E', a curved mirror's apex); they depend on the
target's geometry, appearance, planes, texture sizes and that centre. A view that turns R̄
and moves the centre only a little (as seen from the target) can therefore keep the previous
plan of that target: the shader intersects each ray with the kept planes, which is the same
method with planes whose normal is a little off the mean reflection direction. A target
whose own arrays changed is always re-planned (and so re-rendered). A draft after a pure
view change keeps even the whole plan, unplanned, on the same bound (view_keeps_plan).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np

from .planning import Plan, PlanMemo, Settings, TargetPlan, drawn_scene, plan_scene
from .scene_arrays import CameraArrays, MeshArrays, SceneArrays, box_distance, finite_bounds

# How far R̄ (or the rays from the slabs' eye, plan_turn) may turn before a target's planes
# are placed anew: at 3° the kept planes cost a sixth of what the draft already shows while
# the view moves (tests/test_viewport.py checks the bound; measurements: docs/tuning.md).
R_BAR_TOLERANCE = math.radians(3.0)

DRAFT, FINAL = "draft", "final"
# While the view moves, a draft frame renders one pixel per DRAFT_PIXEL_SIZE × DRAFT_PIXEL_SIZE
# of the view, as Blender's own engines do while navigating (Cycles' Pixel Size), with
# DRAFT_SUPERSAMPLE² samples each; the display texture scales it up (why 2 and 1:
# docs/tuning.md).
DRAFT_PIXEL_SIZE = 2
DRAFT_SUPERSAMPLE = 1
# ... and traces its reflection at one ray set per DRAFT_TRACE_STEP² of its own pixels: a
# glossy reflection is smooth, and the composite reads it bilinearly (docs/tuning.md).
DRAFT_TRACE_STEP = 2
# ... and draws a lit scene's shadow maps in tiles of this many texels a side, a quarter of the
# final frame's texels for a frame of a quarter of its pixels (docs/tuning.md).
DRAFT_SHADOW_TILE = 512
# ... and plans on a reflector split into at most this many sample triangles (§4.1; F12 and the
# final frame take Settings.sample_triangles): a quarter, for half the planning time.
DRAFT_SAMPLE_TRIANGLES = 1024


def frame_size(width: int, height: int, quality: str) -> Tuple[int, int]:
    """The size a frame of this quality is rendered at, for a view of width × height."""
    if quality != DRAFT:
        return max(int(width), 1), max(int(height), 1)
    return (max(-(-int(width) // DRAFT_PIXEL_SIZE), 1), max(-(-int(height) // DRAFT_PIXEL_SIZE), 1))
# The view counts as resting this long after its last change; then the scene's own settings
# replace the draft preset.
REST_SECONDS = 0.35


def mesh_fingerprint(mesh: MeshArrays) -> str:
    """Everything of a target that its sample textures are drawn from."""
    return mesh.digest("positions", "colors", "uvs", "texture")


def r_bar_angle(a: TargetPlan, b: TargetPlan) -> float:
    """Angle between two plans' R̄, radians."""
    c = float(np.clip(np.dot(a.direction, b.direction), -1.0, 1.0))
    return math.acos(c)


def eye_angle(a: TargetPlan, b: TargetPlan) -> float:
    """How far the rays from the two plans' eyes (the slabs' projection centres, E' or the
    rays' apex) to a point of the target differ in direction, radians, at most: the angle
    between the eyes seen from the target's middle, plus the turn a move towards or away
    from it gives a ray to the edge of its bounding sphere (radius × |1/|u| - 1/|v||, u and v
    the middle's offsets from the eyes). 0 where both draw along R̄, π where only one does.
    Slabs drawn from the old eye show what its rays meet, not the new one's, however little
    R̄ turned."""
    if a.eye is None and b.eye is None:
        return 0.0
    if a.eye is None or b.eye is None:
        return math.pi
    u, v = np.asarray(a.eye, np.float64) - a.center, np.asarray(b.eye, np.float64) - b.center
    lu, lv = max(float(np.linalg.norm(u)), 1e-300), max(float(np.linalg.norm(v)), 1e-300)
    side = math.acos(float(np.clip(np.dot(u, v) / (lu * lv), -1.0, 1.0)))
    return side + max(float(a.radius), float(b.radius)) * abs(1.0 / lu - 1.0 / lv)


def plan_turn(a: TargetPlan, b: TargetPlan) -> float:
    """How far a target's plan b is from serving a view planned as a: the larger of the turn
    of R̄ and of the rays from its slabs' eye (eye_angle), radians."""
    return max(r_bar_angle(a, b), eye_angle(a, b))


@dataclass
class PlanReuse:
    """Which targets kept their previous plan (their sample textures), and by how much R̄
    and the rays from its slabs' eye had turned (plan_turn) for each target that could have
    kept it. `whole` when the frame kept the whole plan, reflectors' rays included, without
    planning (view_keeps_plan); `remembered` how many target plans the planner took from its
    memo of the same view (PlanMemo)."""
    kept: List[str] = field(default_factory=list)
    replanned: List[str] = field(default_factory=list)
    angles: Dict[str, float] = field(default_factory=dict)    # radians, plan_turn
    whole: bool = False
    remembered: int = 0


def reflector_boxes(scene: SceneArrays) -> np.ndarray:
    """(R, 2, 3) the world bounding boxes (min, max) of the reflectors that have a finite one."""
    _, lo, hi = finite_bounds(scene.reflectors)
    return np.stack([lo, hi], axis=1)


def view_keeps_plan(planned: CameraArrays, now: CameraArrays, nearest: float,
                    tolerance: float = R_BAR_TOLERANCE) -> bool:
    """Whether a plan made for the camera `planned` still holds for `now` in a draft, the
    scene being the same: the same image and lens, the view turned by less than `tolerance`,
    and the eye moved so little that no mirror ray from a reflector point `nearest` or more
    from the old eye turns by more than `tolerance` either (from distance l, a ray turns by
    at most asin(|Δeye| / l), and l ≥ nearest - |Δeye| from the new eye); an orthographic
    view's rays keep their direction, and its frame may slide by `tolerance` of its height.
    The frame then draws the new view through the kept planes, rays and sample textures, as
    a kept target's plan is drawn (keep_target_plans)."""
    if (planned.width, planned.height, planned.orthographic) != (now.width, now.height, now.orthographic):
        return False
    lens = ("fov_y", "ortho_height", "pixel_aspect", "clip_start", "clip_end")
    if any(not math.isclose(getattr(planned, k), getattr(now, k), rel_tol=1e-9) for k in lens) \
            or not np.allclose(planned.frustum_offset, now.frustum_offset, rtol=0.0, atol=1e-12):
        return False
    turn = np.asarray(planned.rotation, np.float64).T @ np.asarray(now.rotation, np.float64)
    if math.acos(float(np.clip((np.trace(turn) - 1.0) / 2.0, -1.0, 1.0))) >= tolerance:
        return False
    moved = float(np.linalg.norm(np.asarray(now.eye, np.float64) - np.asarray(planned.eye, np.float64)))
    if now.orthographic:
        return moved < tolerance * now.ortho_height
    return moved < math.sin(tolerance) * (nearest - moved)


def mirror_distance(plan: Plan, camera: CameraArrays, boxes: np.ndarray) -> float:
    """view_keeps_plan's `nearest` for a plan made from `camera`: its nearest traced mirror
    point, or where it traced none (no reflector in view), the nearest reflector box, so that
    walking up to a reflector plans it anew."""
    if math.isfinite(plan.mirror_distance):
        return plan.mirror_distance
    if not len(boxes):
        return math.inf
    return float(box_distance(np.asarray(camera.eye, np.float64), boxes[:, 0], boxes[:, 1]).min())


def keep_target_plans(plan: Plan, previous: Optional[Plan], unchanged: Callable[[str], bool],
                      tolerance: float = R_BAR_TOLERANCE) -> PlanReuse:
    """Replace, in `plan`, each active target's plan by its `previous` one where it holds the
    same meshes (a group's members, a part, and a part's neighbours) and each is `unchanged`
    (by mesh name), the settings and footprint are the same, and R̄ and the rays from the
    slabs' eye turned by less than `tolerance` (plan_turn). The reflectors' rays stay the new plan's."""
    reuse = PlanReuse()
    before = {t.name: t for t in previous.targets} if previous is not None else {}
    same_settings = previous is not None and previous.settings == plan.settings and \
        math.isclose(previous.psi, plan.psi, rel_tol=1e-9)
    for i, t in enumerate(plan.targets):
        if t.skipped:
            continue
        old = before.get(t.name)
        if not same_settings or old is None or old.skipped or old.members != t.members \
                or old.neighbours != t.neighbours or not all(unchanged(m) for m in t.members + t.neighbours):
            reuse.replanned.append(t.name)
            continue
        angle = plan_turn(t, old)
        reuse.angles[t.name] = angle
        if angle < tolerance:
            plan.targets[i] = old
            reuse.kept.append(t.name)
        else:
            reuse.replanned.append(t.name)
    return reuse


@dataclass
class _Planned:
    """A PlanCache entry: the plan, its targets' fingerprints, the camera it was made for,
    view_keeps_plan's `nearest` for it, and the scene's meshes (the list itself: a view-only
    frame keeps it, any new read of the scene makes another)."""
    plan: Plan
    prints: Dict[str, str]
    camera: CameraArrays
    nearest: float
    meshes: List[MeshArrays]


class PlanCache:
    """The last plan per quality, with the fingerprints of the targets it was made from."""

    def __init__(self, tolerance: float = R_BAR_TOLERANCE):
        self.tolerance = tolerance
        self.entries: Dict[str, _Planned] = {}
        self.memos: Dict[str, PlanMemo] = {}

    def plan(self, scene: SceneArrays, settings: Settings, quality: str,
             keep_whole: bool = False) -> Tuple[Plan, PlanReuse]:
        """The plan for `scene`. With `keep_whole` (a draft) the last plan of this quality is
        kept whole, unplanned, where it was made from the very meshes of `scene` (only the
        camera changed: any read of the scene makes a new list), with these settings, and
        view_keeps_plan holds for the camera it was made for."""
        last = self.entries.get(quality)
        if keep_whole and last is not None and last.meshes is scene.meshes and \
                last.plan.settings == settings and \
                view_keeps_plan(last.camera, scene.camera, last.nearest, self.tolerance):
            return last.plan, PlanReuse(kept=[t.name for t in last.plan.targets if not t.skipped],
                                        whole=True)
        memo = self.memos.setdefault(quality, PlanMemo())
        plan = plan_scene(scene, settings, memo)
        # by the meshes the slabs are drawn from: a target cut into parts by its parts
        prints = {m.name: mesh_fingerprint(m) for m in drawn_scene(scene, plan).targets}
        previous, old_prints = (last.plan, last.prints) if last is not None else (None, {})
        reuse = keep_target_plans(plan, previous, lambda name: name in prints and
                                  old_prints.get(name) == prints[name], self.tolerance)
        reuse.remembered = memo.hits
        self.entries[quality] = _Planned(plan, prints, scene.camera,
                                         mirror_distance(plan, scene.camera, reflector_boxes(scene)),
                                         scene.meshes)
        return plan, reuse

    def clear(self):
        self.entries.clear()
        self.memos.clear()


# Datablock types whose updates leave every object's evaluated geometry as it was (a
# material, a light, the world, the camera, an image, the scene's own settings): an object
# whose geometry changes is itself reported with is_updated_geometry.
GEOMETRY_NEUTRAL_TYPES = frozenset({"MATERIAL", "LIGHT", "WORLD", "CAMERA", "IMAGE", "SCENE"})


@dataclass
class Update:
    """One depsgraph update, as the viewport's read cache needs it."""
    id_type: str          # ID.id_type: "OBJECT", "MESH", "MATERIAL", …
    name: str             # the original ID's name
    geometry: bool        # DepsgraphUpdate.is_updated_geometry


class GeometryCache:
    """The viewport's evaluated meshes (core.mesh_batch.ObjectMesh, object space) by object
    name, kept across depsgraph updates that leave them as they were: a moved object costs
    the read of its matrix, not of its mesh. An object reported with a geometry update is
    read again; an update of any datablock outside GEOMETRY_NEUTRAL_TYPES (a mesh, a node
    tree, a collection), or an unknown change, drops every entry.

    An object whose matrix, materials and mesh are all as at the last read keeps that read's
    ObjectMesh itself (`shown`) and the world-space MeshArrays made from it (`world`): the
    same arrays frame after frame, so their bounds and digests are computed once. An image
    update drops the world-space meshes (they hold the images' pixels). A kept mesh's arrays
    are slices of the read that made them, which stays in memory while any of them is kept
    (at most about twice one read's meshes)."""

    def __init__(self):
        self.entries: Dict[str, object] = {}
        self.shown: Dict[str, object] = {}     # name → the ObjectMesh the last read handed out
        self.world: Dict[str, tuple] = {}      # name → (that ObjectMesh, its MeshArrays)
        self.read = 0          # objects read from Blender, and kept ones reused, since counted
        self.reused = 0

    def apply(self, updates: Optional[List[Update]]) -> None:
        if updates is None:
            self.clear()
            return
        for u in updates:
            if u.id_type == "OBJECT":
                if u.geometry:
                    for kept in self._stores():
                        kept.pop(u.name, None)
            elif u.id_type == "IMAGE":
                self.world.clear()
            elif u.id_type not in GEOMETRY_NEUTRAL_TYPES:
                self.clear()
                return

    def _stores(self):
        """Everything kept per object name, dropped together."""
        return self.entries, self.shown, self.world

    def clear(self):
        for kept in self._stores():
            kept.clear()


@dataclass
class Refinement:
    """Draft while the view changes, the scene's settings once it rests. `key` is anything
    that identifies what a frame shows (view, size, scene revision)."""
    rest_seconds: float = REST_SECONDS
    clock: Callable[[], float] = time.monotonic
    key: object = None
    changed_at: float = -math.inf
    shown: Optional[str] = None      # the quality on screen for `key`, None before any

    def next(self, key) -> Optional[str]:
        """The quality to render now, or None when the image on screen is still the one to show."""
        now = self.clock()
        if key != self.key:
            self.key, self.changed_at, self.shown = key, now, None
            return DRAFT
        if self.shown is None:
            return DRAFT
        if self.shown == DRAFT and now - self.changed_at >= self.rest_seconds:
            return FINAL
        return None

    def done(self, quality: str):
        """`quality` is on screen now; a failed frame passes FINAL, so it is not retried
        until the view or the scene changes."""
        self.shown = quality

    def wait(self) -> Optional[float]:
        """Seconds until the pending refinement is due, or None when none is pending."""
        if self.shown != DRAFT:
            return None
        return max(self.rest_seconds - (self.clock() - self.changed_at), 0.0)
