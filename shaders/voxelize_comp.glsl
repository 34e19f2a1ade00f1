#version 450 core
// Compute voxelization ([cvcts] voxelization = "compute"): triangle-parallel, exact conservative
// (after Schwarz and Seidel 2010), the same per-column test as the "conservative" variant
// (include/voxel_column.glsl), with no rasterizer in the way.
//
// KERNEL 0 (triangles): one invocation per triangle of one draw range and one cascade. It reads
//   the triangle from the scene's vertex and index buffers, maps it into the cascade's grid
//   (positions relative to the render origin, the cascade's offset computed in float64 on the
//   CPU), drops it when it misses the cascade box, picks its dominant axis and walks the columns
//   of its bounding box itself when there are at most SMALL_COLUMNS of them. A larger triangle
//   (the ground plane's two cover 262,144 columns a cascade at 512^3) is cut into tiles of
//   TILE_COLUMNS columns, appended to a queue for kernel 1: one invocation must not hold up the
//   whole pass while it walks a quarter of a million columns.
// KERNEL 1 (tiles): one workgroup per queued tile (a fixed number of workgroups striding over
//   the queue), one column per invocation and step.
//
// store_value is 1 to voxelize and 0 to clear exactly what the same plan wrote (the "written"
// clear).
//
// With SURFACE_PASS ([cvcts] surface = "planes", after the voxelization and the finishing pass
// of shaders/brick_surface_comp.glsl): the same walk stores no voxel; each voxel it visits
// widens the surface bounds of its brick, when the brick is in the table, by the triangle's part
// inside the voxel (include/brick_surface.glsl). Its visits are counted in voxelize.surface.
#ifdef COMPUTE_SHADER
#ifndef KERNEL
#define KERNEL 0
#endif
#define SMALL_COLUMNS 16
#define TILE_COLUMNS 256
layout(local_size_x = 64) in;

#include "voxel_overlap.glsl"
#include "voxel_column.glsl"

#include "scene_buffers.glsl"
#include "tile_queue.glsl"

#include "voxel_store.glsl"
#ifdef BRICK_SURFACE
#include "brick_surface.glsl"
#endif
VOXEL_IMAGE(0, cascade0);
VOXEL_IMAGE(1, cascade1);
VOXEL_IMAGE(2, cascade2);
VOXEL_IMAGE(3, cascade3);
VOXEL_IMAGE(4, cascade4);
VOXEL_IMAGE(5, cascade5);
VOXEL_IMAGE(6, cascade6);
VOXEL_IMAGE(7, cascade7);

uniform int resolution;
#include "bricks.glsl"
uniform vec3 grid_offset[8];    // cascade box minimum relative to the render origin
uniform float grid_scale[8];    // voxels per world unit
uniform float store_value;
#if KERNEL == 0
uniform int cascade;            // the cascade of this dispatch
uniform uint first_triangle;    // the draw range, in triangles
uniform uint triangle_count;
#endif

int g_axis;
int g_cascade;
vec3 g_p0, g_p1, g_p2;   // the triangle in grid space (setup)
#include "work.glsl"
WORK_VAR(w_stores);   // voxel stores of this invocation's triangle (or tile), one cascade

#ifdef SURFACE_PASS
uint g_slot_key = 0u;    // the last brick looked up (0: none) and its slot
int g_slot = -1;
#endif

void mark(ivec3 uvw) {
    ivec3 v = from_uvw(uvw, g_axis);
    WORK_INC(w_stores, 1);
#ifdef SURFACE_PASS
    uint key = brick_key(v >> 3) | (uint(g_cascade) << 28);
    if (key != g_slot_key) {
        g_slot_key = key;
        g_slot = brick_find(g_cascade, v >> 3);
    }
    if (g_slot >= 0) surface_bound(g_cascade, g_slot, v, g_p0, g_p1, g_p2);
#else
    if (store_value > 0.0) mark_bricks(v, g_cascade, resolution);
#ifdef VOXEL_BRICKS
    STORE_VOXEL(cascade0, g_cascade, v, store_value);   // one buffer for all cascades
#else
    // images may not be indexed by a non-constant: branch (the cascade is uniform per dispatch
    // in kernel 0 and per workgroup in kernel 1)
    switch (g_cascade) {
        case 0: STORE_VOXEL(cascade0, 0, v, store_value); break;
        case 1: STORE_VOXEL(cascade1, 1, v, store_value); break;
        case 2: STORE_VOXEL(cascade2, 2, v, store_value); break;
        case 3: STORE_VOXEL(cascade3, 3, v, store_value); break;
        case 4: STORE_VOXEL(cascade4, 4, v, store_value); break;
        case 5: STORE_VOXEL(cascade5, 5, v, store_value); break;
        case 6: STORE_VOXEL(cascade6, 6, v, store_value); break;
        default: STORE_VOXEL(cascade7, 7, v, store_value); break;
    }
#endif
#endif   // SURFACE_PASS
}

#include "grid_snap.glsl"
vec3 grid_vertex(uint index, int c) {
    vec3 p = vertex_attribute(index, ATTRIBUTE_POSITION);
    return snap_grid((p - grid_offset[c]) * grid_scale[c]);   // the vertex shader's expression
}

// The triangle in cascade c's uvw grid space and its column bounds; false when it misses the
// box or has no area.
bool setup(uint triangle, int c, out vec3 a, out vec3 b, out vec3 d, out ivec2 lo, out ivec2 hi) {
    vec3 p0 = grid_vertex(triangle_vertex(triangle, 0u), c);
    vec3 p1 = grid_vertex(triangle_vertex(triangle, 1u), c);
    vec3 p2 = grid_vertex(triangle_vertex(triangle, 2u), c);
    float R = float(resolution);
    vec3 bmin = min(p0, min(p1, p2)), bmax = max(p0, max(p1, p2));
    if (any(greaterThan(bmin, vec3(R))) || any(lessThan(bmax, vec3(0.0)))) return false;
    vec3 n = abs(cross(p1 - p0, p2 - p0));
    if (n.x + n.y + n.z == 0.0) return false;
    g_p0 = p0; g_p1 = p1; g_p2 = p2;
#if defined(BRICK_SURFACE) && !defined(SURFACE_PASS)
    g_store_normal = normalize(cross(p1 - p0, p2 - p0));   // as wound: outward on a closed mesh
#endif
    g_axis = dominant_axis(p0, p1, p2);
    a = to_uvw(p0, g_axis); b = to_uvw(p1, g_axis); d = to_uvw(p2, g_axis);
    vec2 uv_min = min(a.xy, min(b.xy, d.xy)), uv_max = max(a.xy, max(b.xy, d.xy));
    // every column whose closed square touches the triangle's bounds (touching counts)
    lo = max(ivec2(ceil(uv_min)) - 1, ivec2(0));
    hi = min(ivec2(floor(uv_max)), ivec2(resolution - 1));
    return all(lessThanEqual(lo, hi));
}

// The stores of this invocation to its cascade's counter: voxelize.stores, or clear.words for
// the "written" clear's stores of 0.
void voxel_work_flush() {
#ifdef SURFACE_PASS
    WORK_ADD(WORK_CVCTS_VOXELIZE_SURFACE + g_cascade, w_stores);
#else
    if (store_value > 0.0) WORK_ADD(WORK_CVCTS_VOXELIZE_STORES + g_cascade, w_stores);
    else WORK_ADD(WORK_CVCTS_CLEAR_WORDS, w_stores);
#endif
    WORK_RESET(w_stores);
}

void main() {
#if KERNEL == 0
    // a 2D dispatch past 65,535 workgroups a row (llvmpipe's limit)
    uint t = triangle_invocation();
    if (t >= triangle_count) return;
    uint triangle = first_triangle + t;
    g_cascade = cascade;
    vec3 a, b, d;
    ivec2 lo, hi;
    if (!setup(triangle, cascade, a, b, d, lo, hi)) return;
    ivec2 extent = hi - lo + 1;
    uint columns = uint(extent.x) * uint(extent.y);
    if (columns <= uint(SMALL_COLUMNS)) {
        for (int v = lo.y; v <= hi.y; ++v)
            for (int u = lo.x; u <= hi.x; ++u)
                voxelize_column(a, b, d, ivec2(u, v), resolution);
        voxel_work_flush();
        return;
    }
    uint tiles = (columns + uint(TILE_COLUMNS) - 1u) / uint(TILE_COLUMNS);
    enqueue_tiles(triangle, uint(cascade), tiles);
#else
    uint count = queued_tiles();
    for (uint tile = gl_WorkGroupID.x; tile < count; tile += gl_NumWorkGroups.x) {
        uint triangle = queued_triangle(tile);
        g_cascade = int(queued_tag(tile));
        vec3 a, b, d;
        ivec2 lo, hi;
        if (!setup(triangle, g_cascade, a, b, d, lo, hi)) continue;
        int width = hi.x - lo.x + 1;
        uint columns = uint(width) * uint(hi.y - lo.y + 1);
        uint first = queued_index(tile) * uint(TILE_COLUMNS);
        for (uint j = gl_LocalInvocationID.x; j < uint(TILE_COLUMNS); j += gl_WorkGroupSize.x) {
            uint column = first + j;
            if (column >= columns) break;
            ivec2 uv = lo + ivec2(int(column % uint(width)), int(column / uint(width)));
            voxelize_column(a, b, d, uv, resolution);
        }
        voxel_work_flush();
    }
#endif
}
#endif
