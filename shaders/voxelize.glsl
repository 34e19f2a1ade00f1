#version 450 core
// Voxelization of one cascade (thesis 3.1, 3.4; after Crassin and Green 2012).
// The cascade box is projected orthographically along the dominant axis of each triangle's normal
// (chosen in the geometry shader, so the scene is drawn once per cascade, not three times); the
// fragment stage marks voxels in the cascade's R8 3D texture with image stores.
//
// Coordinates: "grid" space spans [0, R]^3 over the cascade box; voxel (i, j, k) is the box
// [i, i+1] x [j, j+1] x [k, k+1]. Geometry arrives relative to the render origin; the cascade's
// offset (its box minimum relative to the same origin, computed in float64 on the CPU) and scale
// map it into grid space.
//
// VARIANT (a define):
//   0  raster           plain rasterization: one voxel per pixel centre covered
//   1  msaa             multisampled coverage (the thesis's choice): a pixel counts when any of
//                       its samples is covered; the voxel is read at the centroid
//   2  conservative     geometry-shader dilation (Hasselgren et al. 2005) makes a fragment for
//                       every pixel the triangle touches; the fragment then marks exactly the
//                       voxels of that column the triangle overlaps (exact box/triangle test)
//   3  conservative_nv  the same exact fragment stage behind NVIDIA's hardware conservative
//                       rasterization (GL_NV_conservative_raster) instead of dilation

#ifndef VARIANT
#define VARIANT 0
#endif
#define CONSERVATIVE (VARIANT >= 2)

#ifdef VERTEX_SHADER
uniform vec3 grid_offset;   // cascade box minimum relative to the render origin, world units
uniform float grid_scale;   // voxels per world unit (1 / voxel size)
in vec3 in_position;        // relative to the render origin
out vec3 v_grid;
#include "grid_snap.glsl"
void main() {
    v_grid = snap_grid((in_position - grid_offset) * grid_scale);
}
#endif

#ifdef GEOMETRY_SHADER
layout(triangles) in;
layout(triangle_strip, max_vertices = 3) out;
uniform int resolution;
in vec3 v_grid[];
#if VARIANT == 1
centroid out vec3 g_uvw;
#else
out vec3 g_uvw;
#endif
flat out int g_axis;
flat out vec3 g_tri0;
flat out vec3 g_tri1;
flat out vec3 g_tri2;
flat out vec3 g_normal;     // grid space, as wound ([cvcts] surface = "planes" sums them)

// Swizzle so the dominant axis becomes the third (depth) coordinate.
vec3 to_uvw(vec3 p, int axis) {
    return axis == 0 ? p.yzx : (axis == 1 ? p.zxy : p);
}

void main() {
    vec3 a = v_grid[0], b = v_grid[1], c = v_grid[2];
    float R = float(resolution);
    // Cull triangles wholly outside the cascade box (every triangle goes through every cascade).
    vec3 lo = min(a, min(b, c)), hi = max(a, max(b, c));
    if (any(greaterThan(lo, vec3(R))) || any(lessThan(hi, vec3(0.0)))) return;
    vec3 n = abs(cross(b - a, c - a));
    if (n.x + n.y + n.z == 0.0) return;  // degenerate: no area to rasterize
    int axis = (n.x >= n.y && n.x >= n.z) ? 0 : (n.y >= n.z ? 1 : 2);
    vec3 p[3] = vec3[3](to_uvw(a, axis), to_uvw(b, axis), to_uvw(c, axis));
    vec2 q[3] = vec2[3](p[0].xy, p[1].xy, p[2].xy);
#if VARIANT == 2
    // Dilate in 2D: push each edge out by the pixel's semi-diagonal, plus 1/64 pixel so that
    // pixels touched only at a corner are not lost to the rasterizer's vertex snapping (1/256
    // pixel) or tie rules; over-coverage costs nothing, as the fragment stage tests exactly. The
    // new corners are the intersections of neighbouring shifted edges.
    float orient = (q[1].x - q[0].x) * (q[2].y - q[0].y) - (q[1].y - q[0].y) * (q[2].x - q[0].x);
    if (orient < 0.0) { vec2 t = q[1]; q[1] = q[2]; q[2] = t; vec3 s = p[1]; p[1] = p[2]; p[2] = s; }
    vec3 lines[3];
    for (int i = 0; i < 3; ++i) {
        vec2 e = q[(i + 1) % 3] - q[i];
        vec2 outward = normalize(vec2(e.y, -e.x));
        float offset = 0.5 * (abs(outward.x) + abs(outward.y)) + 1.0 / 64.0;
        lines[i] = vec3(outward, dot(outward, q[i]) + offset);   // dot(outward, x) = w
    }
    vec2 dilated[3];
    for (int i = 0; i < 3; ++i) {
        vec3 l0 = lines[(i + 2) % 3], l1 = lines[i];
        float det = l0.x * l1.y - l0.y * l1.x;
        dilated[i] = abs(det) > 1e-12 ? vec2(l0.z * l1.y - l1.z * l0.y, l0.x * l1.z - l1.x * l0.z) / det
                                      : q[i];
    }
    for (int i = 0; i < 3; ++i) q[i] = dilated[i];
#endif
    for (int i = 0; i < 3; ++i) {
        g_uvw = p[i];
        g_axis = axis;
        g_tri0 = p[0]; g_tri1 = p[1]; g_tri2 = p[2];
        g_normal = cross(b - a, c - a);   // before the dilation's reordering
        // z = 0: never clip in depth; the fragment stage bounds the depth range itself.
        gl_Position = vec4(q[i] / R * 2.0 - 1.0, 0.0, 1.0);
        EmitVertex();
    }
    EndPrimitive();
}
#endif

#ifdef FRAGMENT_SHADER
#include "voxel_store.glsl"
VOXEL_IMAGE(0, voxels);
uniform int resolution;
uniform float store_value;   // 1 to voxelize; 0 to clear exactly what the same draw wrote
#if VARIANT == 1
centroid in vec3 g_uvw;
#else
in vec3 g_uvw;
#endif
flat in int g_axis;
flat in vec3 g_tri0;
flat in vec3 g_tri1;
flat in vec3 g_tri2;
flat in vec3 g_normal;

#include "voxel_overlap.glsl"
#include "voxel_column.glsl"

#include "bricks.glsl"
uniform int cascade;         // the cascade of this draw (its slab of the bricks)

#include "work.glsl"
WORK_VAR(w_stores);   // this fragment's voxel stores

void mark(ivec3 uvw) {
    ivec3 v = from_uvw(uvw, g_axis);
    STORE_VOXEL(voxels, cascade, v, store_value);
    WORK_INC(w_stores, 1);
    if (store_value > 0.0) mark_bricks(v, cascade, resolution);
}

void main() {
    int R = resolution;
    ivec2 pixel = ivec2(floor(gl_FragCoord.xy));
#ifdef BRICK_SURFACE
    g_store_normal = normalize(g_normal);
#endif
#if CONSERVATIVE
    // the dilated triangle over-covers: the column test drops pixels outside its bounding box
    voxelize_column(g_tri0, g_tri1, g_tri2, pixel, R);
#else
    ivec3 v = ivec3(floor(g_uvw));
    if (any(lessThan(v, ivec3(0))) || any(greaterThanEqual(v, ivec3(R)))) discard;
    mark(v);
#endif
#ifdef COUNT_WORK   // stores to the cascade's counter (of 0, the "written" clear's: clear.words)
    if (store_value > 0.0) WORK_ADD(WORK_CVCTS_VOXELIZE_STORES + cascade, w_stores);
    else WORK_ADD(WORK_CVCTS_CLEAR_WORDS, w_stores);
#endif
}
#endif
