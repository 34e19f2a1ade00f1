#version 450 core
// Deferred rendering, compute G-buffer ([render] gbuffer = "compute"): the G-buffer of
// gbuffer.glsl without the rasterizer, for GPUs whose raster units are few (the datacenter parts
// this testbed is measured on). A visibility buffer: the nearest triangle of every pixel by two
// passes of 32-bit atomics (the depth, then the triangle index among those at that depth), then a
// resolve pass that rebuilds position, normal and albedo from the triangle and the pixel ray.
//
// Coverage is tested in 3D, not on projected vertices: with v0, v1, v2 the vertices relative to
// the camera and d the pixel-centre ray, e_i = d . (v_j x v_k) (i, j, k cyclic) are the ray's
// barycentric weights times a common factor, and the ray hits the triangle in front of the camera
// exactly when every e_i has the sign of D = v0 . (v1 x v2). So no triangle needs clipping at the
// near plane or behind the camera (the ground plane's do).
//
// D and the hit's view depth are formed from the triangle's normal n = (v1 - v0) x (v2 - v0),
// not from the e_i (whose sum is d . n but loses the digits of a small triangle far from the
// camera: 2% depth errors on the dragon): D = n . v0 and t = D / (n . d) (d's forward component
// is 1, so t is the view depth). Pixels whose t falls outside [near, far] are dropped, as the
// rasterizer clips them. The nearest surface wins, and among equal depths the smaller triangle
// index, as the rasterizer's GL_LESS keeps the first drawn.
//
// Watertight: each edge's cross product is formed from its lexicographically smaller end and
// negated for the other direction, so two triangles sharing an edge get exactly opposite e; a
// ray exactly on the edge (e = 0) belongs to the triangle that runs the edge from its smaller
// end. A ray exactly through a shared vertex V is owned by the fan triangles (V, A, B) with
// A > V > B: around an interior vertex the ring holds vertices on both sides of V, so at least
// one such triangle exists; only a vertex that is the smallest (or largest) of its whole ring,
// hit exactly by a pixel-centre ray, can leave a one-pixel hole (exact ties are rare:
// tests/test_gbuffer.py builds them on purpose).
//
// The resolve rebuilds the position as gbuffer.glsl's fragment shader does (the pixel ray against
// the triangle's plane, the same formula), and interpolates normal and colour with the hit's
// barycentric weights (from the hit relative to v0 and n: perspective-correct). A triangle faces the
// camera (gl_FrontFacing) when D < 0; the normal of a back face is flipped, as there.
//
// KERNEL 0 (triangles): one invocation per triangle; a triangle whose pixel bounds hold at most
//   SMALL_PIXELS pixels is walked inline, a larger one is cut into tiles of TILE_PIXELS pixels
//   (row-major over its bounds) queued for kernel 1 (in PHASE 0 only: PHASE 1 reuses the queue).
// KERNEL 1 (tiles): workgroups striding over the queue, one pixel per invocation and step.
// KERNEL 2 (clear): depth and triangle index of every pixel to 0xffffffff.
// KERNEL 3 (resolve): one invocation per pixel.
// PHASE 0: depth by imageAtomicMin on its float bits (non-negative floats order as their bits);
// PHASE 1: where the pixel's depth equals the triangle's, the triangle index by imageAtomicMin.
#ifdef COMPUTE_SHADER
#ifndef KERNEL
#define KERNEL 0
#endif
#ifndef PHASE
#define PHASE 0
#endif
#ifndef RECONSTRUCT
#define RECONSTRUCT 1
#endif
#ifndef WATERTIGHT
#define WATERTIGHT 1   // 0 only for tests: crosses in the edge's direction, rays on an edge dropped
#endif
#define SMALL_PIXELS 64
#define TILE_PIXELS 256
#define NONE 0xffffffffu
#if KERNEL >= 2
layout(local_size_x = 8, local_size_y = 8) in;
#else
layout(local_size_x = 64) in;
#endif

#include "scene_buffers.glsl"
#include "work.glsl"
#if KERNEL < 2
#include "tile_queue.glsl"
#endif

layout(r32ui, binding = 0) uniform uimage2D depth_image;
layout(r32ui, binding = 1) uniform uimage2D triangle_image;
#if KERNEL == 3
layout(rgba32f, binding = 2) writeonly uniform image2D out_position;  // xyz, w = 1 where geometry
layout(rgba32f, binding = 3) writeonly uniform image2D out_normal;    // unit, facing the viewer
layout(rgba8, binding = 4) writeonly uniform image2D out_albedo;
#endif

uniform vec3 camera_position;   // relative to the render origin
uniform mat3 camera_basis;      // camera to world: right, up, forward
uniform vec2 tan_half_fov;      // (tan(fov_y / 2) * aspect, tan(fov_y / 2))
uniform vec2 viewport;
uniform vec2 near_far;          // the camera's clip distances
#if KERNEL == 0
uniform uint first_triangle;    // the draw range, in triangles
uniform uint triangle_count;
#endif

// The pixel-centre ray of pixel q (x right, y up), as gbuffer.glsl's fragment shader forms it.
// precise: the depth and index passes, compiled apart, must form the same bits.
vec3 pixel_ray(ivec2 q) {
    precise vec2 ndc = (vec2(q) + 0.5) / viewport * 2.0 - 1.0;
    precise vec3 d = camera_basis * vec3(ndc * tan_half_fov, 1.0);
    return d;
}

bool before(vec3 a, vec3 b) {
    return a.x < b.x || (a.x == b.x && (a.y < b.y || (a.y == b.y && a.z < b.z)));
}

// v_j x v_k of the edge j -> k, formed from its smaller end (the same bits, up to the sign, for
// both triangles of a shared edge); owns: the edge runs from its smaller end (ties go to it).
vec3 edge_cross(vec3 vj, vec3 vk, out bool owns) {
#if WATERTIGHT == 0
    owns = false;
    return cross(vj, vk);
#endif
    owns = before(vj, vk);
    vec3 s = owns ? vj : vk, t = owns ? vk : vj;
    precise vec3 c = vec3(s.y * t.z - s.z * t.y, s.z * t.x - s.x * t.z, s.x * t.y - s.y * t.x);
    return owns ? c : -c;
}

struct Triangle {
    vec3 c0, c1, c2;      // edge cross products, opposite v0, v1, v2
    bvec3 owns;
    vec3 n;               // (v1 - v0) x (v2 - v0)
    float D;              // n . v0 (= v0 . (v1 x v2)): < 0 when the triangle faces the camera
};

Triangle triangle_of(uint triangle, out vec3 v0, out vec3 v1, out vec3 v2) {
    Triangle T;
    v0 = vertex_attribute(triangle_vertex(triangle, 0u), ATTRIBUTE_POSITION) - camera_position;
    v1 = vertex_attribute(triangle_vertex(triangle, 1u), ATTRIBUTE_POSITION) - camera_position;
    v2 = vertex_attribute(triangle_vertex(triangle, 2u), ATTRIBUTE_POSITION) - camera_position;
    bool o0, o1, o2;
    T.c0 = edge_cross(v1, v2, o0);
    T.c1 = edge_cross(v2, v0, o1);
    T.c2 = edge_cross(v0, v1, o2);
    T.owns = bvec3(o0, o1, o2);
    precise vec3 n = cross(v1 - v0, v2 - v0);
    precise float D = dot(n, v0);
    T.n = n;
    T.D = D;
    return T;
}

bool inside_edge(float e, float s, bool owns) {
    return e * s > 0.0 || (e == 0.0 && owns);
}

// Whether pixel q's ray hits the triangle between near and far, and the view depth of the hit.
bool hit(Triangle T, ivec2 q, out float t) {
    vec3 d = pixel_ray(q);
    precise vec3 w = vec3(dot(d, T.c0), dot(d, T.c1), dot(d, T.c2));
    float s = sign(T.D);
    t = 0.0;
    if (!inside_edge(w.x, s, T.owns.x) || !inside_edge(w.y, s, T.owns.y)
        || !inside_edge(w.z, s, T.owns.z)) return false;
    precise float depth = T.D / dot(T.n, d);
    t = depth;
    return t >= near_far.x && t <= near_far.y;
}

#if KERNEL < 2
// The pixels whose centres the triangle's part in front of the near plane may cover (its
// projected bounds, clipped at the near plane, one pixel of slack for rounding). precise: the
// triangle kernel that counts a triangle's tiles and the tile kernel that walks them are
// compiled apart and must find the same bounds.
bool bounds(vec3 v0, vec3 v1, vec3 v2, out ivec2 lo, out ivec2 hi) {
    vec3 v[3] = vec3[3](v0, v1, v2);
    precise vec3 cam[3];
    for (int i = 0; i < 3; ++i) cam[i] = v[i] * camera_basis;   // (right, up, forward) components
    float near = near_far.x;
    if (cam[0].z < near && cam[1].z < near && cam[2].z < near) return false;
    if (cam[0].z > near_far.y && cam[1].z > near_far.y && cam[2].z > near_far.y) return false;
    precise vec2 bmin = vec2(1e30), bmax = vec2(-1e30);
    for (int i = 0; i < 3; ++i) {
        vec3 a = cam[i], b = cam[(i + 1) % 3];
        if (a.z >= near) {
            precise vec2 p = a.xy / a.z;
            bmin = min(bmin, p); bmax = max(bmax, p);
        }
        if ((a.z < near) != (b.z < near)) {      // the edge crosses the near plane
            precise vec2 p = mix(a.xy, b.xy, (near - a.z) / (b.z - a.z)) / near;
            bmin = min(bmin, p); bmax = max(bmax, p);
        }
    }
    // to pixels: ndc = p / tan_half_fov, window = (ndc * 0.5 + 0.5) * viewport
    precise vec2 wmin = (bmin / tan_half_fov * 0.5 + 0.5) * viewport;
    precise vec2 wmax = (bmax / tan_half_fov * 0.5 + 0.5) * viewport;
    wmin = clamp(wmin, vec2(-2.0), viewport + 2.0);
    wmax = clamp(wmax, vec2(-2.0), viewport + 2.0);
    lo = max(ivec2(ceil(wmin - 0.5)) - 1, ivec2(0));
    hi = min(ivec2(floor(wmax - 0.5)) + 1, ivec2(viewport) - 1);
    return all(lessThanEqual(lo, hi));
}

void pixel(Triangle T, uint triangle, ivec2 q) {
    float t;
    if (!hit(T, q, t)) return;
    uint bits = floatBitsToUint(t);
#if PHASE == 0
    WORK_ADD(WORK_GBUFFER_FRAGMENTS, 1u);   // a covered pixel's depth test
    imageAtomicMin(depth_image, q, bits);
#else
    if (imageLoad(depth_image, q).x == bits) imageAtomicMin(triangle_image, q, triangle);
#endif
}

void main() {
#if KERNEL == 0
    uint i = triangle_invocation();
    if (i >= triangle_count) return;
    uint triangle = first_triangle + i;
    vec3 v0, v1, v2;
    Triangle T = triangle_of(triangle, v0, v1, v2);
    if (T.D == 0.0) return;   // edge-on (or degenerate): the rasterizer draws nothing
    ivec2 lo, hi;
    if (!bounds(v0, v1, v2, lo, hi)) return;
    ivec2 extent = hi - lo + 1;
    uint pixels = uint(extent.x) * uint(extent.y);
    if (pixels <= uint(SMALL_PIXELS)) {
        for (int y = lo.y; y <= hi.y; ++y)
            for (int x = lo.x; x <= hi.x; ++x)
                pixel(T, triangle, ivec2(x, y));
        return;
    }
#if PHASE == 0
    enqueue_tiles(triangle, 0u, (pixels + uint(TILE_PIXELS) - 1u) / uint(TILE_PIXELS));
#endif
#else
    uint count = queued_tiles();
    for (uint tile = gl_WorkGroupID.x; tile < count; tile += gl_NumWorkGroups.x) {
        uint triangle = queued_triangle(tile);
        vec3 v0, v1, v2;
        Triangle T = triangle_of(triangle, v0, v1, v2);
        ivec2 lo, hi;
        if (!bounds(v0, v1, v2, lo, hi)) continue;
        int width = hi.x - lo.x + 1;
        uint pixels = uint(width) * uint(hi.y - lo.y + 1);
        uint first = queued_index(tile) * uint(TILE_PIXELS);
        for (uint j = gl_LocalInvocationID.x; j < uint(TILE_PIXELS); j += gl_WorkGroupSize.x) {
            uint k = first + j;
            if (k >= pixels) break;
            pixel(T, triangle, lo + ivec2(int(k % uint(width)), int(k / uint(width))));
        }
    }
#endif
}

#elif KERNEL == 2
void main() {
    ivec2 q = ivec2(gl_GlobalInvocationID.xy);
    if (any(greaterThanEqual(q, ivec2(viewport)))) return;
    imageStore(depth_image, q, uvec4(NONE));
    imageStore(triangle_image, q, uvec4(NONE));
}

#else
// One attribute of the triangle with vertices k at barycentric weights l.
vec3 interpolate(uvec3 k, vec3 l, uint attribute_offset) {
    return l.x * vertex_attribute(k.x, attribute_offset)
           + l.y * vertex_attribute(k.y, attribute_offset)
           + l.z * vertex_attribute(k.z, attribute_offset);
}

void main() {
    ivec2 q = ivec2(gl_GlobalInvocationID.xy);
    if (any(greaterThanEqual(q, ivec2(viewport)))) return;
    uint triangle = imageLoad(triangle_image, q).x;
    if (triangle == NONE) {   // as the raster pass's clear
        imageStore(out_position, q, vec4(0.0));
        imageStore(out_normal, q, vec4(0.0));
        imageStore(out_albedo, q, vec4(0.0));
        return;
    }
    vec3 v0, v1, v2;
    Triangle T = triangle_of(triangle, v0, v1, v2);
    float t;
    hit(T, q, t);
    // barycentric weights of the hit h = t d: h - v0 = l1 (v1 - v0) + l2 (v2 - v0)
    vec3 w = t * pixel_ray(q) - v0;
    float nn = dot(T.n, T.n);
    float l1 = dot(cross(w, v2 - v0), T.n) / nn, l2 = dot(cross(v1 - v0, w), T.n) / nn;
    vec3 l = vec3(1.0 - l1 - l2, l1, l2);
    uvec3 k = uvec3(triangle_vertex(triangle, 0u), triangle_vertex(triangle, 1u),
                    triangle_vertex(triangle, 2u));
    vec3 n = normalize(interpolate(k, l, ATTRIBUTE_NORMAL));
    if (T.D > 0.0) n = -n;   // a back face: two-sided, as gl_FrontFacing
    vec3 color = interpolate(k, l, ATTRIBUTE_COLOR);
    // the position: as gbuffer.glsl (its geometry shader's plane, its fragment shader's ray)
    vec3 p0 = vertex_attribute(k.x, ATTRIBUTE_POSITION);
    vec3 p1 = vertex_attribute(k.y, ATTRIBUTE_POSITION);
    vec3 p2 = vertex_attribute(k.z, ATTRIBUTE_POSITION);
    vec3 c = cross(p1 - p0, p2 - p0);
    float len = length(c);
    vec3 u = len > 0.0 ? c / len : vec3(0.0);
    vec4 plane = vec4(u, dot(u, p0));
    vec3 dir = pixel_ray(q);
    float facing = dot(plane.xyz, dir);
    vec3 position = l.x * p0 + l.y * p1 + l.z * p2;        // grazing or degenerate: interpolated
    if (RECONSTRUCT != 0 && abs(facing) > 1e-6 * length(dir)) {
        float s = (plane.w - dot(plane.xyz, camera_position)) / facing;
        if (s > 0.0) position = camera_position + s * dir;
    }
    imageStore(out_position, q, vec4(position, 1.0));
    imageStore(out_normal, q, vec4(n, 0.0));
    imageStore(out_albedo, q, vec4(color, 1.0));
}
#endif
#endif
