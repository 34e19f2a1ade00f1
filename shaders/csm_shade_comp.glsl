#version 450 core
// Cascaded shadow maps, shading pass (compute, one invocation per pixel): pick the cascade by view
// depth (practical splits), move the receiver along its normal (normal offset, in texels), compare
// its light depth minus a constant and slope-scaled bias (in texels) with the shadow map, filtered
// with no filter, 3x3 or 5x5 PCF, a 16-tap Poisson disc, or percentage-closer soft shadows
// (PCSS, after Fernando 2005: a blocker search, then a PCF kernel as wide as the light's
// penumbra at the blockers' mean distance); optionally blend into the next cascade near a split.
#ifdef COMPUTE_SHADER
layout(local_size_x = 8, local_size_y = 8) in;
#include "shading.glsl"

#define MAX_CSM 8
#ifndef FILTER
#define FILTER 1
#endif

uniform int csm_count;
uniform mat4 csm_matrix[MAX_CSM];
uniform float csm_split_far[MAX_CSM];
uniform float csm_split_near[MAX_CSM];
uniform float csm_texel[MAX_CSM];        // world size of one texel
uniform float csm_depth_range[MAX_CSM];  // world depth covered by [0, 1]
// COMPUTE_MAPS: the maps of the compute depth pass (csm_depth_comp.glsl), R32UI texels holding
// float32 depth bits; otherwise the raster pass's depth textures
#ifdef COMPUTE_MAPS
#define MAP_SAMPLER usampler2D
#define MAP_DEPTH(v) uintBitsToFloat((v).r)
#else
#define MAP_SAMPLER sampler2D
#define MAP_DEPTH(v) (v).r
#endif
uniform MAP_SAMPLER csm_map0;
uniform MAP_SAMPLER csm_map1;
uniform MAP_SAMPLER csm_map2;
uniform MAP_SAMPLER csm_map3;
uniform MAP_SAMPLER csm_map4;
uniform MAP_SAMPLER csm_map5;
uniform MAP_SAMPLER csm_map6;
uniform MAP_SAMPLER csm_map7;
uniform int resolution;
uniform vec3 camera_position;            // relative to the render origin
uniform vec3 camera_forward;
uniform vec3 to_light;
uniform float depth_bias_texels;
uniform float slope_bias_texels;
uniform float normal_offset_texels;
uniform float blend_band;
uniform float light_tan_half;            // tan(half the light's angular diameter): PCSS
uniform float pcss_max_texels;           // PCSS: the widest search and kernel, in texels (radius)

#include "gbuffer_inputs.glsl"
layout(r32f, binding = 0) writeonly uniform image2D out_shadow;
layout(rgba8, binding = 1) writeonly uniform image2D out_image;
layout(r32f, binding = 2) writeonly uniform image2D out_cascade;

#include "work.glsl"
WORK_VAR(w_taps);   // map texels this pixel read

float map_depth(int i, ivec2 t) {
    t = clamp(t, ivec2(0), ivec2(resolution - 1));
    WORK_INC(w_taps, 1);
    switch (i) {
        case 0: return MAP_DEPTH(texelFetch(csm_map0, t, 0));
        case 1: return MAP_DEPTH(texelFetch(csm_map1, t, 0));
        case 2: return MAP_DEPTH(texelFetch(csm_map2, t, 0));
        case 3: return MAP_DEPTH(texelFetch(csm_map3, t, 0));
        case 4: return MAP_DEPTH(texelFetch(csm_map4, t, 0));
        case 5: return MAP_DEPTH(texelFetch(csm_map5, t, 0));
        case 6: return MAP_DEPTH(texelFetch(csm_map6, t, 0));
        default: return MAP_DEPTH(texelFetch(csm_map7, t, 0));
    }
}

const vec2 POISSON[16] = vec2[16](
    vec2(-0.94201624, -0.39906216), vec2(0.94558609, -0.76890725), vec2(-0.09418410, -0.92938870),
    vec2(0.34495938, 0.29387760), vec2(-0.91588581, 0.45771432), vec2(-0.81544232, -0.87912464),
    vec2(-0.38277543, 0.27676845), vec2(0.97484398, 0.75648379), vec2(0.44323325, -0.97511554),
    vec2(0.53742981, -0.47373420), vec2(-0.26496911, -0.41893023), vec2(0.79197514, 0.19090188),
    vec2(-0.24188840, 0.99706507), vec2(-0.81409955, 0.91437590), vec2(0.19984126, 0.78641367),
    vec2(0.14383161, -0.14100790));

#if FILTER == 4
#define PCSS_SEARCH_TAPS 16
#define PCSS_FILTER_TAPS 32
// Tap k of n of a Vogel (golden-angle) disc of unit radius, turned by `turn` radians.
vec2 vogel(int k, int n, float turn) {
    float r = sqrt((float(k) + 0.5) / float(n));
    float a = float(k) * 2.39996323 + turn;
    return r * vec2(cos(a), sin(a));
}

// PCSS in cascade i: `st` the receiver's texel-centre coordinates, `receiver` its biased depth,
// `slope` its depth change per texel along the map's axes (the receiver's plane, so that a wide
// kernel on a sloped receiver does not shadow itself).
float pcss_shadow(int i, vec2 st, float receiver, vec2 slope) {
    float texel = csm_texel[i], range = csm_depth_range[i];
    // a turn per pixel (interleaved gradient noise, Jimenez 2014): noise instead of banding
    vec2 px = vec2(gl_GlobalInvocationID.xy);
    float turn = 6.28318531 * fract(52.9829189 * fract(dot(px, vec2(0.06711056, 0.00583715))));
    // 1. blockers: the map texels nearer the light than the receiver, within the light's cone
    // from the receiver up to the map's near plane (at most pcss_max_texels)
    float search = clamp(light_tan_half * receiver * range / texel, 1.0, pcss_max_texels);
    float blockers = 0.0, depth_sum = 0.0;
    for (int k = 0; k < PCSS_SEARCH_TAPS; ++k) {
        vec2 o = vogel(k, PCSS_SEARCH_TAPS, turn) * search;
        float d = map_depth(i, ivec2(floor(st + o + 0.5)));
        if (d < receiver + dot(slope, o)) { blockers += 1.0; depth_sum += d; }
    }
    if (blockers == 0.0) return 0.0;
    // 2. the penumbra's radius at the blockers' mean depth, and a PCF kernel that wide
    float gap = max(receiver - depth_sum / blockers, 0.0) * range;
    float radius = clamp(light_tan_half * gap / texel, 0.5, pcss_max_texels);
    float shadow = 0.0;
    for (int k = 0; k < PCSS_FILTER_TAPS; ++k) {
        vec2 o = vogel(k, PCSS_FILTER_TAPS, turn) * radius;
        shadow += receiver + dot(slope, o) > map_depth(i, ivec2(floor(st + o + 0.5))) ? 1.0 : 0.0;
    }
    return shadow / float(PCSS_FILTER_TAPS);
}
#endif

// Fraction of filter taps in shadow for a receiver at `p` in cascade i.
float cascade_shadow(int i, vec3 p, vec3 n, float n_dot_l) {
    float texel = csm_texel[i];
    vec3 q = p + n * (normal_offset_texels * texel * (1.0 - n_dot_l));
    vec4 c = csm_matrix[i] * vec4(q, 1.0);
    vec2 uv = c.xy * 0.5 + 0.5;
    float depth = (-c.z) * 0.5 + 0.5;                   // the same flip as the depth pass
    float tan_theta = clamp(sqrt(max(1.0 - n_dot_l * n_dot_l, 0.0)) / max(n_dot_l, 1e-4), 0.0, 10.0);
    float bias = (depth_bias_texels + slope_bias_texels * tan_theta) * texel / csm_depth_range[i];
    float receiver = depth - bias;
    vec2 st = uv * float(resolution) - 0.5;             // texel-centre coordinates
    float shadow = 0.0;
#if FILTER == 0
    shadow = receiver > map_depth(i, ivec2(floor(st + 0.5))) ? 1.0 : 0.0;
#elif FILTER == 1 || FILTER == 2
    const int r = FILTER;                                // 3x3 or 5x5 box
    for (int y = -r; y <= r; ++y)
        for (int x = -r; x <= r; ++x)
            shadow += receiver > map_depth(i, ivec2(floor(st + 0.5)) + ivec2(x, y)) ? 1.0 : 0.0;
    shadow /= float((2 * r + 1) * (2 * r + 1));
#elif FILTER == 4
    // the receiver's plane in the map: depth units per texel along the map's x and y (its axes
    // are the light matrix's first rows), steep receivers clamped at N.L = 0.1
    mat4 m = csm_matrix[i];
    vec3 ax = normalize(vec3(m[0][0], m[1][0], m[2][0]));
    vec3 ay = normalize(vec3(m[0][1], m[1][1], m[2][1]));
    vec2 slope = vec2(dot(n, ax), dot(n, ay)) / max(n_dot_l, 0.1) * (texel / csm_depth_range[i]);
    shadow = pcss_shadow(i, st, receiver, slope);
#else
    for (int k = 0; k < 16; ++k)
        shadow += receiver > map_depth(i, ivec2(floor(st + 0.5 + POISSON[k] * 1.5))) ? 1.0 : 0.0;
    shadow /= 16.0;
#endif
    return shadow;
}

void main() {
    ivec2 pixel = ivec2(gl_GlobalInvocationID.xy);
    if (!inside_gbuffer(pixel)) return;
    vec3 p, n, albedo;
    if (!fetch_surface(pixel, p, n, albedo)) {
        imageStore(out_shadow, pixel, vec4(-1.0));
        imageStore(out_image, pixel, vec4(background, 1.0));
        imageStore(out_cascade, pixel, vec4(-1.0));
        return;
    }
    float n_dot_l = dot(n, to_light);
    float view_depth = dot(p - camera_position, camera_forward);
    int cascade = -1;
    for (int i = 0; i < csm_count; ++i) {
        if (view_depth <= csm_split_far[i]) { cascade = i; break; }
    }
    float shadow = 0.0;                                  // beyond the shadow distance: lit
    if (cascade >= 0) {
        shadow = cascade_shadow(cascade, p, n, max(n_dot_l, 0.0));
        float span = csm_split_far[cascade] - csm_split_near[cascade];
        float t = (view_depth - (csm_split_far[cascade] - blend_band * span)) / max(blend_band * span, 1e-6);
        if (blend_band > 0.0 && cascade + 1 < csm_count && t > 0.0)
            shadow = mix(shadow, cascade_shadow(cascade + 1, p, n, max(n_dot_l, 0.0)), clamp(t, 0.0, 1.0));
    }
    imageStore(out_shadow, pixel, vec4(shadow));
    imageStore(out_image, pixel, vec4(shade(albedo, n, to_light, shadow), 1.0));
    imageStore(out_cascade, pixel, vec4(float(cascade)));
    WORK_ADD(WORK_CSM_SHADE_PIXELS, cascade >= 0 ? 1u : 0u);
    WORK_ADD(WORK_CSM_SHADE_TAPS, w_taps);
}
#endif
