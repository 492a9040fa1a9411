"""The paper's planning steps as plain functions over numpy arrays, one module per step. No
bpy, no gpu. `plan_scene` strings them together into the `Plan` the GPU passes execute.

- settings:   the quality parameters (`Settings`)
- visibility: §4.1 bounding volume and which reflector points' mirror rays reach a target
- parts:      one mesh whose pieces lie far apart, cut into compact parts
- planes:     §4.1 eq. 1-3, the sample planes along R̄
- projection: §4.3 where each slab's texture is drawn from (E', or along R̄)
- textures:   §4.2 texture resolutions, slab contents, the memory budget
- rays:       §5 the lobe's sample rays and weights
- refinement: the per-vertex mode's finer reflector
- grouping:   many targets into a few slab stacks
- memo:       what the viewport's next plan of the same view keeps from the last
- plan:       the plan of a scene
"""
from .settings import EPS, Settings  # noqa: F401
from .visibility import (MAX_SAMPLE_TRIANGLES, BoundingVolume, MirrorSamples, Visibility,  # noqa: F401
                         bounding_volume, longest_edges, mirror, mirror_samples,
                         reflector_corner_rays, sample_size, subdivide_large,
                         visible_reflector_triangles)
from .planes import (FLAT_RATIO, FLAT_SPACING, NORMAL_SEARCH_ANGLE, PARALLAX_REFERENCE_ANGLE, PLANE_REFERENCE_HEIGHT,  # noqa: F401
                     PlaneSet, distance_to_plane, extent_points, flat_normal, image_size_factor, mesh_span, plane_extent,
                     plane_normal, plane_spacing, spread_factor)
from .projection import (APEX_MAX_CONDITION, EYE_MARGIN, EYE_MAX_LOBE, PLANAR_TOLERANCE,  # noqa: F401
                         mirrored_eye, projected_uv, ray_apex, reflector_plane, slab_eye, slab_matrix)
from .textures import (LEVEL0_TEXEL_BYTES, MIP_TEXEL_BYTES, SlabPacking, Tile, default_psi, read_reach,  # noqa: F401
                       fit_texture_budget, next_pow2, occupied_slabs, pack_slabs, sample_texture_megabytes,
                       slab_contents, slab_packing, slab_resolutions, SlabContents,
                       texel_footprint, texture_resolutions)
from .rays import (SAMPLINGS, LobeSamples, RaySet, band_log_weights, lobe_half_angle,  # noqa: F401
                   lobe_sample_count, ray_spacing, ring_pattern, sample_rays, settings_half_angle)
from .refinement import (PER_VERTEX_MAX_LEVELS, PER_VERTEX_MAX_TRIANGLES,  # noqa: F401
                         per_vertex_edge_angle, refine_for_per_vertex)
from .grouping import GROUP_FINENESS, GROUPING_UNITS, black_occluder, group_proxy, group_targets  # noqa: F401
from .parts import MAX_PARTS_PER_MESH, PART_RADIUS_FRACTION, split_parts  # noqa: F401
from .memo import PlanMemo  # noqa: F401
from .plan import (CANDIDATES_PER_GROUP, Plan, ReflectorPlan, TargetPlan, drawn_scene,  # noqa: F401
                   plan_scene, plan_target, plan_targets)
