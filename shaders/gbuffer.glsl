#version 450 core
// Deferred rendering, G-buffer pass (thesis 3.2): world position, world normal and albedo of the
// visible surface. Positions are relative to the scene's render origin (subtracted in float64 on
// the CPU), stored in RGBA32F so they can be compared with a ray tracer pixel by pixel.
//
// The position is not the interpolated vertex attribute: across the large triangles of a ground
// plane, NVIDIA's perspective-correct interpolation was off by 1.6e-4 of the distance (more than
// the ray tracer's self-hit offset). It is reconstructed as the intersection of the pixel-centre
// camera ray with the triangle's plane (a flat output of the geometry shader), as a ray tracer
// would compute it.

#ifdef VERTEX_SHADER
uniform mat4 view_projection;   // camera, relative to the render origin
in vec3 in_position;            // relative to the render origin
in vec3 in_normal;
in vec3 in_color;
out vec3 v_position;
out vec3 v_normal;
out vec3 v_color;
void main() {
    v_position = in_position;
    v_normal = in_normal;
    v_color = in_color;
    gl_Position = view_projection * vec4(in_position, 1.0);
}
#endif

#ifdef GEOMETRY_SHADER
layout(triangles) in;
layout(triangle_strip, max_vertices = 3) out;
in vec3 v_position[];
in vec3 v_normal[];
in vec3 v_color[];
out vec3 g_position;
out vec3 g_normal;
out vec3 g_color;
flat out vec4 g_plane;   // unit normal, distance from the render origin
void main() {
    vec3 n = cross(v_position[1] - v_position[0], v_position[2] - v_position[0]);
    float len = length(n);
    vec3 u = len > 0.0 ? n / len : vec3(0.0);
    vec4 plane = vec4(u, dot(u, v_position[0]));
    for (int i = 0; i < 3; ++i) {
        g_position = v_position[i];
        g_normal = v_normal[i];
        g_color = v_color[i];
        g_plane = plane;
        gl_Position = gl_in[i].gl_Position;
        EmitVertex();
    }
    EndPrimitive();
}
#endif

#ifdef FRAGMENT_SHADER
#ifndef RECONSTRUCT
#define RECONSTRUCT 1
#endif
uniform vec3 camera_position;   // relative to the render origin
uniform mat3 camera_basis;      // camera to world: right, up, forward
uniform vec2 tan_half_fov;      // (tan(fov_y / 2) * aspect, tan(fov_y / 2))
uniform vec2 viewport;
in vec3 g_position;
in vec3 g_normal;
in vec3 g_color;
flat in vec4 g_plane;
#include "work.glsl"
layout(location = 0) out vec4 out_position;  // xyz, w = 1 where geometry
layout(location = 1) out vec4 out_normal;    // unit normal facing the viewer
layout(location = 2) out vec4 out_albedo;
void main() {
    vec3 n = normalize(g_normal);
    // Two-sided: a back face seen from the camera shades and biases with the flipped normal.
    if (!gl_FrontFacing) n = -n;
    vec2 ndc = gl_FragCoord.xy / viewport * 2.0 - 1.0;   // the pixel centre
    vec3 dir = camera_basis * vec3(ndc * tan_half_fov, 1.0);
    float facing = dot(g_plane.xyz, dir);
    vec3 position = g_position;                            // grazing or degenerate: interpolated
    if (RECONSTRUCT != 0 && abs(facing) > 1e-6 * length(dir)) {
        float t = (g_plane.w - dot(g_plane.xyz, camera_position)) / facing;
        if (t > 0.0) position = camera_position + t * dir;
    }
    out_position = vec4(position, 1.0);
    out_normal = vec4(n, 0.0);
    out_albedo = vec4(g_color, 1.0);
    WORK_ADD(WORK_GBUFFER_FRAGMENTS, 1u);   // every fragment shaded (overdraw included)
}
#endif
