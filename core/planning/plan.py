"""The plan: §4.1-§5 strung together per reflector and target, into what the GPU passes run."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Dict, List, Optional

import numpy as np
from ..camera import apparent_distance, orthonormal_basis
from ..scene_arrays import ROLE_REFLECTOR, MeshArrays, SceneArrays, finite_bounds
from .grouping import GROUP_FINENESS, black_occluder, group_proxy, group_targets
from .memo import PlanMemo
from .parts import neighbours, split_parts
from .planes import extent_points, flat_normal, mesh_span, plane_normal, plane_spacing
from .projection import EYE_MAX_LOBE, mirrored_eye, ray_apex, slab_eye
from .rays import (SAMPLINGS, LobeSamples, RaySet, lobe_sample_count, ray_spacing, sample_rays,
                   settings_half_angle)
from .refinement import per_vertex_edge_angle, refine_for_per_vertex
from .settings import Settings
from .textures import default_psi, fit_texture_budget, occupied_slabs, slab_contents, texture_resolutions
from .visibility import (SampleCache, Visibility, bounding_volume, box_volume, boxes_met, ray_spread,
                         sample_size, visible_reflector_triangles)


# ------------------------------------------------------------------------------ the plan
@dataclass
class TargetPlan:
    name: str
    skipped: bool
    reason: str = ""
    members: List[str] = field(default_factory=list)  # meshes drawn into its slabs (a group's)
    # sibling parts of a cut mesh drawn into its slabs too, for its border texels (parts.neighbours)
    neighbours: List[str] = field(default_factory=list)
    reflector: str = ""                      # the reflector whose mirror rays placed its planes
    visible_triangles: int = 0
    center: Optional[np.ndarray] = None
    radius: float = 0.0
    lo: Optional[np.ndarray] = None          # its box B (bounding_volume): what its slabs hold
    hi: Optional[np.ndarray] = None
    direction: Optional[np.ndarray] = None   # R̄
    axis_u: Optional[np.ndarray] = None
    axis_v: Optional[np.ndarray] = None
    o_bar: Optional[np.ndarray] = None
    offsets: Optional[np.ndarray] = None     # plane offsets along R̄ from c
    resolutions: List[int] = field(default_factory=list)  # per slab; 0 = empty slab, no texture
    content_rects: Optional[np.ndarray] = None  # (slabs, 4) uv bounds (umin, vmin, umax, vmax) of what a slab holds
    # (slabs,) offset along R̄ where a slab's rays are read, for planes along a flat target's
    # face (textures.SlabContents); None: at the slabs' middles
    content_depths: Optional[np.ndarray] = None
    content_areas: Optional[np.ndarray] = None   # (slabs,) the triangles' area behind that depth's mean
    # where its slabs are drawn from in perspective, E' or its rays' apex (projection.py);
    # None: along R̄
    eye: Optional[np.ndarray] = None
    planes_capped: bool = False
    texture_clamped: bool = False
    empty_slabs: int = 0
    spacing: float = 0.0                     # δ this target asks of the rays
    ray_spread: float = 0.0                  # radians: how far its rays stray from what its slabs serve (planes)
    given_up: List[str] = field(default_factory=list)  # what the texture budget took from it

    @property
    def slab_count(self) -> int:
        return 0 if self.offsets is None else len(self.offsets) - 1

    def slabs(self):
        """(index, near, far, resolution) of every non-empty slab."""
        for i in range(self.slab_count):
            if self.resolutions[i] > 0:
                yield i, float(self.offsets[i]), float(self.offsets[i + 1]), self.resolutions[i]


@dataclass
class ReflectorPlan:
    name: str
    rays: RaySet                          # the ring pattern (RINGS sampling, per-vertex mode)
    lobe: Optional[LobeSamples] = None    # LOBE sampling, where it applies
    # per-vertex mode: the reflector split finely enough to interpolate over (None otherwise)
    refined: Optional[MeshArrays] = None
    refine_levels: int = 0
    refine_capped: bool = False

    @property
    def ray_count(self) -> int:
        return self.lobe.count if self.lobe is not None else len(self.rays.weights)


@dataclass
class Plan:
    targets: List[TargetPlan]
    reflectors: List[ReflectorPlan]
    settings: Settings
    psi: float
    notes: List[str] = field(default_factory=list)
    # a target mesh cut into compact parts (parts.split_parts): its name → the parts, which
    # the passes draw in its place
    parts: Dict[str, List[MeshArrays]] = field(default_factory=dict)
    # how far from the eye the nearest reflector point lies whose mirror ray the plan traced
    # (visibility.SampleCache.nearest; inf for none or an orthographic camera)
    mirror_distance: float = math.inf

    @property
    def active_targets(self) -> List[TargetPlan]:
        return [t for t in self.targets if not t.skipped]


def widest_lobe(reflectors, settings: Settings) -> float:
    """Half-angle of the widest lobe among the reflectors (the lowest shine)."""
    return settings_half_angle(settings, min([float(r.shine) for r in reflectors] or [0.0]))


def target_visibility(bv, reflectors, cam, settings: Settings, cache: Optional[SampleCache]) -> Visibility:
    """§4.1 step 2 for a bounding volume: the reflectors' mirror rays, or the widest lobe's
    cone where no ray meets it."""
    return visible_reflector_triangles(reflectors, cam, bv, cache, widest_lobe(reflectors, settings))


def skip_reason(vis: Visibility) -> str:
    """Why a target with this visibility is left out; "" if it is not."""
    if vis.count == 0:
        return "no mirror ray or lobe of the reflector reaches it (n = 0)"
    if vis.count < 0:
        return "its mirror rays arrive from opposite sides and average to no direction"
    return ""


def plan_target(target: MeshArrays, reflectors, cam, settings: Settings, psi: float,
                members: Optional[List[str]] = None, cache: Optional[SampleCache] = None,
                eye: Optional[np.ndarray] = None, apex: bool = False,
                texel_scale: float = 1.0) -> TargetPlan:
    """One target's plan for `reflectors`; its slabs drawn from `eye` (E'), or with `apex`
    from its mirror rays' apex where they pass it closer than they stray from R̄, where
    projection.slab_eye allows; else along R̄. Its texels `texel_scale` × ψ wide (the rays it
    asks for keep ψ's spacing)."""
    tp = TargetPlan(target.name, skipped=True, members=list(members or [target.name]))
    if target.triangle_count == 0:
        tp.reason = "empty mesh"
        return tp
    bv = bounding_volume(target)
    if bv is None:
        tp.reason = "mesh has no finite vertices"
        return tp
    tp.center, tp.radius, tp.lo, tp.hi = bv.center, bv.radius, bv.lo, bv.hi
    vis = target_visibility(bv, reflectors, cam, settings, cache)
    tp.visible_triangles = abs(vis.count)
    tp.reason = skip_reason(vis)
    if tp.reason:
        return tp
    tp.o_bar = vis.mean_point
    points, tris = extent_points(target), target.triangles()
    flat = flat_normal(points, vis.mean_direction, tris)
    tp.direction = plane_normal(vis.rays, vis.weights, points, vis.mean_direction, flat=flat)
    # planes along a flat target's face: its slabs are read at the face (SlabContents)
    along_face = flat is not None and abs(float(tp.direction @ flat)) > 1.0 - 1e-9
    tp.axis_u, tp.axis_v = orthonormal_basis(tp.direction)
    span = mesh_span(target, bv, tp.direction)
    # The rays' spread around the normal, which finer planes answer: their mirror directions'
    # and the widest lobe's. Drawn from a plane's E', which every mirror ray leaves, the
    # lobe's alone; from a curved mirror's apex, which they only pass near, both.
    spread = ray_spread(vis.rays, vis.weights, tp.direction)
    from_plane = eye is not None
    if eye is None and apex:
        eye, miss = ray_apex(vis.points, vis.rays, vis.weights, bv.center)
        eye = eye if miss < spread else None
    tp.eye = slab_eye(eye, bv.center, tp.direction, float(span[0]), bv.radius)
    tp.ray_spread = widest_lobe(reflectors, settings) + (0.0 if from_plane and tp.eye is not None else spread)
    planes = plane_spacing(cam, tp.o_bar, bv, tp.direction, settings, tp.ray_spread, span, along_face)
    tp.offsets, tp.planes_capped = planes.offsets, planes.capped
    res, tp.texture_clamped = texture_resolutions(cam, tp.o_bar, bv, tp.direction, planes.offsets,
                                                  psi * texel_scale, settings.max_texture_size)
    occ = occupied_slabs(target, bv, tp.direction, planes.offsets)
    tp.resolutions = [r if o else 0 for r, o in zip(res, occ)]
    contents = slab_contents(target, bv, tp.direction, tp.axis_u, tp.axis_v, planes.offsets,
                             at_faces=along_face, eye=tp.eye)
    tp.content_rects = contents.rects
    if along_face:
        tp.content_depths, tp.content_areas = contents.depths, contents.areas
    tp.empty_slabs = int((~occ).sum())
    if not any(tp.resolutions):
        tp.reason = "every slab is empty"
        return tp
    tp.spacing = ray_spacing(cam, tp.o_bar, bv, tp.direction, planes.offsets, psi)
    tp.skipped = False
    return tp


CANDIDATES_PER_GROUP = 4


def _plan_group(meshes: List[MeshArrays], name: str, reflectors, cam, settings, psi, cache, eye, apex):
    """One slab stack for `meshes`: one target's plan, or a shared one GROUP_FINENESS finer."""
    if len(meshes) == 1:
        return plan_target(meshes[0], reflectors, cam, settings, psi, cache=cache, eye=eye, apex=apex)
    finer = replace(settings, d_pix=settings.d_pix * GROUP_FINENESS)
    return plan_target(group_proxy(name, meshes), reflectors, cam, finer, psi,
                       [m.name for m in meshes], cache, eye, apex, texel_scale=GROUP_FINENESS)


def _remembered(memo: Optional[PlanMemo], reflectors, name: str, meshes: List[MeshArrays], make):
    """make(), or the memo's copy of it for these reflectors and meshes."""
    if memo is None:
        return make()
    return memo.target(",".join(r.name for r in reflectors), name, meshes, make)


def plan_targets(meshes: List[MeshArrays], reflectors, cam, settings: Settings, psi: float,
                 cache: SampleCache, limit: int, memo: Optional[PlanMemo] = None, eye=None,
                 apex: bool = False):
    """The targets' plans for the given reflectors, and a note when they were grouped: each
    target alone while `limit` slab stacks take them all, else grouped (group_targets)."""
    limit = max(int(limit), 1)

    def alone(t: MeshArrays) -> TargetPlan:
        return _remembered(memo, reflectors, t.name, [t],
                           partial(plan_target, t, reflectors, cam, settings, psi, cache=cache, eye=eye, apex=apex))

    if len(meshes) <= limit:
        return [alone(t) for t in meshes], None
    # Many targets: the visibility test (§4.1 step 2) runs on candidate groups, a fixed
    # number whatever the object count; the groups the reflectors see are then merged into
    # at most `limit` slab stacks.
    live, lows, highs = finite_bounds(meshes)
    live_set = set(live.tolist())
    targets = [alone(meshes[i]) for i in range(len(meshes)) if i not in live_set]
    bounds = list(zip(lows, highs))
    candidates = group_targets(bounds, CANDIDATES_PER_GROUP * limit)
    boxes = [box_volume(lows[g].min(axis=0), highs[g].max(axis=0)) for g in candidates]
    met = boxes_met(reflectors, cam, boxes, cache, widest_lobe(reflectors, settings))
    seen = [g for g, m in zip(candidates, met) if m]
    targets += [TargetPlan(f"candidates {k + 1} ({len(g)} objects)", skipped=True,
                           reason=skip_reason(Visibility(0, None, None)),
                           members=[meshes[live[i]].name for i in g])
                for k, (g, m) in enumerate(zip(candidates, met)) if not m]
    lo_hi = [(lows[g].min(axis=0), highs[g].max(axis=0)) for g in seen]
    stacks = group_targets(lo_hi, limit)
    for k, gg in enumerate(stacks):
        members = [meshes[live[i]] for c in gg for i in seen[c]]
        name = f"group {k + 1} ({len(members)} objects)"
        targets.append(_remembered(memo, reflectors, name, members, partial(
            _plan_group, members, name, reflectors, cam, settings, psi, cache, eye, apex)))
    note = (f"{len(meshes)} targets: {sum(len(g) for g in seen)} in view of "
            f"{reflectors[0].name if len(reflectors) == 1 else 'a reflector'}, grouped into "
            f"{len(stacks)} slab stacks (one reflector pass takes {limit})")
    return targets, note


def plan_scene(scene: SceneArrays, settings: Settings, memo: Optional[PlanMemo] = None) -> Plan:
    """Per reflector its own plans of the targets: its mirror rays decide which targets it
    sees and the direction R̄ of their planes (a floor's rays rise, a wall's run level;
    planes placed for their mean would serve neither), and its own ray set. A `memo` (the
    viewport's) hands back what the last plan of the same view computed from the same meshes."""
    cam = scene.camera
    psi = settings.psi if settings.psi > 0 else default_psi(cam)
    # the reflectors' MirrorSamples, per size
    cache = memo.start(scene, settings, psi) if memo is not None else SampleCache(settings.sample_triangles)
    plan = Plan([], [], settings, psi, [])
    # one reflector pass takes max_target_groups stacks, the other reflectors' occluders included
    stacks = max(int(settings.max_target_groups) - max(len(scene.reflectors) - 1, 0), 1)
    plan.parts = split_parts(scene.targets, partial(apparent_distance, cam), stacks) \
        if scene.reflectors else {}
    targets_in_parts = [p for t in scene.targets for p in plan.parts.get(t.name, [t])]
    if plan.parts:
        plan.notes.append("cut into compact parts: " + ", ".join(
            f"{name} ({len(p)})" for name, p in plan.parts.items()))
    for refl in scene.reflectors:
        if refl.triangle_count == 0:
            plan.notes.append(f"reflector {refl.name} has no faces: it reflects nothing")
            continue
        # The other reflectors are black occluders in this one's reflection: the radiance
        # model has one glossy bounce, so a reflector seen in a reflector shows nothing (as
        # Mitsuba's max_depth = 2 renders it), and it hides what lies behind it.
        others = [black_occluder(o) for o in scene.reflectors if o is not refl and o.triangle_count]
        limit = max(int(settings.max_target_groups) - len(others), 1)
        # Drawn from the mirror rays' eye (E' of a plane, else each target's apex) only where
        # the lobe is narrow and the scene unlit: a lobe ray strays from its mirror ray, and
        # the eye's images of a curved target's slabs then leave rings and a box's grazing
        # side (lit unlike its front) is lost (docs/measurements.md).
        apex = scene.lighting is None and widest_lobe([refl], settings) < EYE_MAX_LOBE
        eye = mirrored_eye([refl], cam) if apex else None
        targets, note = plan_targets(targets_in_parts, [refl], cam, settings, psi, cache, limit, memo, eye, apex)
        targets += [_remembered(memo, [refl], o.name, [o], partial(
            plan_target, o, [refl], cam, settings, psi, cache=cache, eye=eye, apex=apex)) for o in others]
        for t in targets:
            t.reflector = refl.name
        plan.targets += targets
        if note:
            plan.notes.append(note)
    if plan.parts:
        near = neighbours(plan.parts)
        for t in plan.targets:
            t.neighbours = sorted({n for m in t.members for n in near.get(m, ())} - set(t.members))
    given_up = fit_texture_budget(plan.targets, settings.texture_budget_mb, settings.use_mipmaps)
    if given_up:
        plan.notes.append(f"to fit the sample textures in {settings.texture_budget_mb:g} MB: "
                          + "; ".join(given_up))
    if settings.sampling not in SAMPLINGS:
        raise ValueError(f"unknown sampling {settings.sampling!r}; use one of {SAMPLINGS}")
    # The per-vertex mode interpolates one direction per vertex: it keeps the ring pattern.
    lobe = settings.sampling == "LOBE" and not settings.per_vertex
    # One ray set per reflector: its lobe, spaced by the finest δ its visible targets need.
    for refl in scene.reflectors:
        spacings = [t.spacing for t in plan.targets if not t.skipped and t.reflector == refl.name]
        spacing = min(spacings) if spacings else math.inf
        rp = ReflectorPlan(refl.name, sample_rays(refl.shine, settings, spacing),
                           lobe_sample_count(refl.shine, settings, spacing) if lobe else None)
        if settings.per_vertex and refl.triangle_count:
            rp.refined, rp.refine_levels, rp.refine_capped = refine_for_per_vertex(
                refl, cam, per_vertex_edge_angle(psi))
            if rp.refine_capped:
                plan.notes.append(f"{refl.name}: per-vertex refinement stopped at "
                                  f"{rp.refined.triangle_count} triangles")
        plan.reflectors.append(rp)
    if not cam.orthographic:
        # the samples the targets' own plans were made from
        sizes = {sample_size(t.radius) for t in plan.targets if t.radius > 0}
        plan.mirror_distance = cache.nearest(cam, sizes)
    if memo is not None:
        memo.finish()
    return plan


def drawn_scene(scene: SceneArrays, plan: Plan) -> SceneArrays:
    """The scene the passes draw: a target cut into parts is drawn as its parts (the same
    triangles, one batch each, so a slab stack can hold some of them), and in per-vertex mode
    each reflector is replaced by its refined copy (in memory; the scene's own arrays are
    left as they are)."""
    refined = {rp.name: rp.refined for rp in plan.reflectors if rp.refined is not None}
    if not refined and not plan.parts:
        return scene
    meshes = []
    for m in scene.meshes:
        if m.role == ROLE_REFLECTOR:
            meshes.append(refined.get(m.name, m))
        else:
            meshes += plan.parts.get(m.name, [m])
    return replace(scene, meshes=meshes)
