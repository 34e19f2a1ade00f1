#version 450 core
// Cascaded shadow maps, compute depth pass ([csm] depth_pass = "compute"): the depth pass of
// csm_depth.glsl without the rasterizer, for GPUs whose raster units are few (the datacenter
// parts this testbed is measured on). The light's projection is orthographic, so a triangle
// maps to the map's texels affinely: no clipping but against the depth range, no perspective.
//
// Coverage is the rasterizer's: a texel is covered when its centre lies inside the triangle,
// edges shared by two triangles owned by one of them (the top-left rule). Depth is the
// window depth csm_depth.glsl writes (-z * 0.5 + 0.5 of the light-space position, texels whose
// depth falls outside [0, 1] dropped as the near and far planes clip them), stored as the bits
// of a float32 (non-negative floats order as their bits do) by imageAtomicMin into an R32UI map
// cleared to 1.0: the nearest surface to the light wins, as under GL_LESS. The raster pass
// stores 24-bit depth; this one stores 32-bit floats, so the two differ by depth rounding only.
//
// KERNEL 0 (triangles): one invocation per triangle of one draw range and one map; a triangle
//   whose texel bounds hold at most SMALL_TEXELS texels is walked inline, a larger one is cut
//   into tiles of TILE_TEXELS texels (row-major over its bounds) queued for kernel 1.
// KERNEL 1 (tiles): workgroups striding over the queue, one texel per invocation and step.
// KERNEL 2 (clear): every texel of one map to the bits of 1.0.
#ifdef COMPUTE_SHADER
#ifndef KERNEL
#define KERNEL 0
#endif
#define SMALL_TEXELS 64
#define TILE_TEXELS 256
#if KERNEL == 2
layout(local_size_x = 8, local_size_y = 8) in;
#else
layout(local_size_x = 64) in;
#endif

#include "scene_buffers.glsl"
#include "tile_queue.glsl"
#include "work.glsl"
WORK_VAR(w_texels);   // texels this invocation's triangle (or tile) covered, one map

layout(r32ui, binding = 0) uniform uimage2D map0;
layout(r32ui, binding = 1) uniform uimage2D map1;
layout(r32ui, binding = 2) uniform uimage2D map2;
layout(r32ui, binding = 3) uniform uimage2D map3;
layout(r32ui, binding = 4) uniform uimage2D map4;
layout(r32ui, binding = 5) uniform uimage2D map5;
layout(r32ui, binding = 6) uniform uimage2D map6;
layout(r32ui, binding = 7) uniform uimage2D map7;

uniform int resolution;
uniform mat4 light_matrix[8];    // relative to the render origin, as csm_depth.glsl's
#if KERNEL != 1
uniform int map;                 // the map of this dispatch
#endif
#if KERNEL == 0
uniform uint first_triangle;     // the draw range, in triangles
uniform uint triangle_count;
#endif

int g_map;

// OP(map) on the map numbered m: images may not be indexed by a non-constant
#define ON_MAP(m, OP) switch (m) { \
    case 0: OP(map0); break; case 1: OP(map1); break; case 2: OP(map2); break; \
    case 3: OP(map3); break; case 4: OP(map4); break; case 5: OP(map5); break; \
    case 6: OP(map6); break; default: OP(map7); break; }

void store(ivec2 t, float depth) {
    uint bits = floatBitsToUint(depth);
    WORK_INC(w_texels, 1);
#define NEAREST(image) imageAtomicMin(image, t, bits)
    ON_MAP(g_map, NEAREST)
#undef NEAREST
}

#if KERNEL == 2
void main() {
    ivec2 t = ivec2(gl_GlobalInvocationID.xy);
    if (any(greaterThanEqual(t, ivec2(resolution)))) return;
    uvec4 one = uvec4(floatBitsToUint(1.0));
#define CLEAR(image) imageStore(image, t, one)
    ON_MAP(map, CLEAR)
#undef CLEAR
}
#else

// The triangle in window coordinates (x, y in texels, z the window depth), counter-clockwise.
vec3 window_vertex(uint index, int m) {
    vec3 p = vertex_attribute(index, ATTRIBUTE_POSITION);
    // precise: both kernels must place a vertex on the same bits (no FMA contracted in one only)
    precise vec4 q = light_matrix[m] * vec4(p, 1.0);
    float R = float(resolution);
    precise vec3 w = vec3((q.xy * 0.5 + 0.5) * R, -q.z * 0.5 + 0.5);
    return w;
}

bool setup(uint triangle, int m, out vec3 a, out vec3 b, out vec3 c, out ivec2 lo, out ivec2 hi) {
    a = window_vertex(triangle_vertex(triangle, 0u), m);
    b = window_vertex(triangle_vertex(triangle, 1u), m);
    c = window_vertex(triangle_vertex(triangle, 2u), m);
    float area = (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
    if (area == 0.0) return false;
    if (area < 0.0) { vec3 s = b; b = c; c = s; }   // no face culling: either winding draws
    vec2 bmin = min(a.xy, min(b.xy, c.xy)), bmax = max(a.xy, max(b.xy, c.xy));
    // the texels whose centres (i + 0.5) may lie inside
    lo = max(ivec2(ceil(bmin - 0.5)), ivec2(0));
    hi = min(ivec2(floor(bmax - 0.5)), ivec2(resolution - 1));
    return all(lessThanEqual(lo, hi));
}

// Edge function of p against the directed edge u -> v (positive inside a counter-clockwise
// triangle), and the top-left rule for points exactly on it. Watertight: it is evaluated from
// the edge's lexicographically smaller end and negated for the other direction, so the two
// triangles sharing an edge get exactly opposite values and a texel centre near it is never
// rejected by both.
bool inside_edge(vec2 u, vec2 v, vec2 p, out float e) {
    bool forward = u.x < v.x || (u.x == v.x && u.y < v.y);
    vec2 s = forward ? u : v, t = forward ? v : u;
    precise float f = (t.x - s.x) * (p.y - s.y) - (t.y - s.y) * (p.x - s.x);
    e = forward ? f : -f;
    if (e != 0.0) return e > 0.0;
    vec2 d = v - u;
    // counter-clockwise with y up: a "left" edge goes down, a "top" edge is horizontal going left
    return d.y < 0.0 || (d.y == 0.0 && d.x < 0.0);
}

void texel(vec3 a, vec3 b, vec3 c, ivec2 t) {
    vec2 p = vec2(t) + 0.5;
    float w0, w1, w2;
    if (!inside_edge(b.xy, c.xy, p, w0) || !inside_edge(c.xy, a.xy, p, w1)
        || !inside_edge(a.xy, b.xy, p, w2)) return;
    float z = (w0 * a.z + w1 * b.z + w2 * c.z) / (w0 + w1 + w2);
    if (z < 0.0 || z > 1.0) return;
    store(t, z);
}

void main() {
#if KERNEL == 0
    uint i = triangle_invocation();
    if (i >= triangle_count) return;
    uint triangle = first_triangle + i;
    g_map = map;
    vec3 a, b, c;
    ivec2 lo, hi;
    if (!setup(triangle, map, a, b, c, lo, hi)) return;
    ivec2 extent = hi - lo + 1;
    uint texels = uint(extent.x) * uint(extent.y);
    if (texels <= uint(SMALL_TEXELS)) {
        for (int y = lo.y; y <= hi.y; ++y)
            for (int x = lo.x; x <= hi.x; ++x)
                texel(a, b, c, ivec2(x, y));
        WORK_ADD(WORK_CSM_DEPTH_TEXELS + g_map, w_texels);
        return;
    }
    uint tiles = (texels + uint(TILE_TEXELS) - 1u) / uint(TILE_TEXELS);
    enqueue_tiles(triangle, uint(map), tiles);
#else
    uint count = queued_tiles();
    for (uint tile = gl_WorkGroupID.x; tile < count; tile += gl_NumWorkGroups.x) {
        uint triangle = queued_triangle(tile);
        g_map = int(queued_tag(tile));
        vec3 a, b, c;
        ivec2 lo, hi;
        if (!setup(triangle, g_map, a, b, c, lo, hi)) continue;
        int width = hi.x - lo.x + 1;
        uint texels = uint(width) * uint(hi.y - lo.y + 1);
        uint first = queued_index(tile) * uint(TILE_TEXELS);
        for (uint j = gl_LocalInvocationID.x; j < uint(TILE_TEXELS); j += gl_WorkGroupSize.x) {
            uint k = first + j;
            if (k >= texels) break;
            texel(a, b, c, lo + ivec2(int(k % uint(width)), int(k / uint(width))));
        }
        WORK_ADD(WORK_CSM_DEPTH_TEXELS + g_map, w_texels);
        WORK_RESET(w_texels);   // this invocation's next tile counts anew
    }
#endif
}
#endif
#endif
