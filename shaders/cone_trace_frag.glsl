#version 450 core
// Cone-tracing pass as a full-screen fragment shader (the thesis's way). See cone_trace_comp.glsl
// for the compute version; both share include/cone_trace.glsl.

#ifdef VERTEX_SHADER
void main() {
    // one triangle covering the screen
    vec2 p = vec2((gl_VertexID << 1) & 2, gl_VertexID & 2);
    gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}
#endif

#ifdef FRAGMENT_SHADER
#include "cone_trace.glsl"
#include "gbuffer_inputs.glsl"
layout(location = 0) out float out_shadow;
layout(location = 1) out vec4 out_image;
layout(location = 2) out vec4 out_samples;
layout(location = 3) out vec2 out_ray;      // distance, first cascade
void main() {
    ivec2 pixel = ivec2(gl_FragCoord.xy);
    vec3 position, normal, albedo;
    if (!fetch_surface(pixel, position, normal, albedo)) {
        out_shadow = -1.0; out_image = vec4(background, 1.0); out_samples = vec4(0.0);
        out_ray = vec2(0.0, -1.0);
        return;
    }
    ConeResult r = shadow_at(position, normal);
    out_shadow = r.occlusion;
    out_image = vec4(shade_point(albedo, position, normal, r.occlusion), 1.0);
    out_samples = r.samples;
    out_ray = vec2(r.distance, float(r.first_cascade));
    cone_work_flush();
}
#endif
