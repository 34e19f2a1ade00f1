// What the screen-space passes read from the G-buffer (see gbuffer.glsl): position relative to the
// render origin with w = 1 where there is geometry, the viewer-facing unit normal, the albedo; and
// the colour of pixels without geometry.
uniform sampler2D gbuffer_position;
uniform sampler2D gbuffer_normal;
uniform sampler2D gbuffer_albedo;
uniform vec3 background;

bool inside_gbuffer(ivec2 pixel) {
    return all(lessThan(pixel, textureSize(gbuffer_position, 0)));
}

// The surface seen at `pixel`; false where there is no geometry.
bool fetch_surface(ivec2 pixel, out vec3 position, out vec3 normal, out vec3 albedo) {
    vec4 p = texelFetch(gbuffer_position, pixel, 0);
    position = p.xyz;
    normal = texelFetch(gbuffer_normal, pixel, 0).xyz;
    albedo = texelFetch(gbuffer_albedo, pixel, 0).rgb;
    return p.w != 0.0;
}
