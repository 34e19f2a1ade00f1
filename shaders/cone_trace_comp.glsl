#version 450 core
// Cone-tracing pass as a compute shader: the same tracing (include/cone_trace.glsl), one
// invocation per pixel, results written with image stores.
#ifdef COMPUTE_SHADER
layout(local_size_x = 8, local_size_y = 8) in;
#include "cone_trace.glsl"
#include "gbuffer_inputs.glsl"
layout(r32f, binding = 0) writeonly uniform image2D out_shadow;
layout(rgba8, binding = 1) writeonly uniform image2D out_image;
layout(rgba32f, binding = 2) writeonly uniform image2D out_samples;
layout(rg32f, binding = 3) writeonly uniform image2D out_ray;
void main() {
    ivec2 pixel = ivec2(gl_GlobalInvocationID.xy);
    if (!inside_gbuffer(pixel)) return;
    vec3 position, normal, albedo;
    if (!fetch_surface(pixel, position, normal, albedo)) {
        imageStore(out_shadow, pixel, vec4(-1.0));
        imageStore(out_image, pixel, vec4(background, 1.0));
        imageStore(out_samples, pixel, vec4(0.0));
        imageStore(out_ray, pixel, vec4(0.0, -1.0, 0.0, 0.0));
        return;
    }
    ConeResult r = shadow_at(position, normal);
    imageStore(out_shadow, pixel, vec4(r.occlusion));
    imageStore(out_image, pixel, vec4(shade_point(albedo, position, normal, r.occlusion), 1.0));
    imageStore(out_samples, pixel, r.samples);
    imageStore(out_ray, pixel, vec4(r.distance, float(r.first_cascade), 0.0, 0.0));
    cone_work_flush();
}
#endif
