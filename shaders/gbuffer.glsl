#version 450 core
// Deferred rendering, G-buffer pass (thesis 3.2): world position, world normal and albedo of the
// visible surface. Positions are relative to the scene's render origin (subtracted in float64 on
// the CPU), stored in RGBA32F so they can be compared with a ray tracer pixel by pixel.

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

#ifdef FRAGMENT_SHADER
in vec3 v_position;
in vec3 v_normal;
in vec3 v_color;
layout(location = 0) out vec4 out_position;  // xyz, w = 1 where geometry
layout(location = 1) out vec4 out_normal;    // unit normal facing the viewer
layout(location = 2) out vec4 out_albedo;
void main() {
    vec3 n = normalize(v_normal);
    // Two-sided: a back face seen from the camera shades and biases with the flipped normal.
    if (!gl_FrontFacing) n = -n;
    out_position = vec4(v_position, 1.0);
    out_normal = vec4(n, 0.0);
    out_albedo = vec4(v_color, 1.0);
}
#endif
