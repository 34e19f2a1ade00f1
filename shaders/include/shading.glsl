// Simple diffuse shading, thesis style, shared by every method so that shaded images compare:
// ambient plus shadowed Lambert, then display gamma.
vec3 shade(vec3 albedo, vec3 normal, vec3 to_light, float occlusion) {
    float lambert = max(dot(normal, to_light), 0.0);
    vec3 linear = albedo * (0.18 + 0.82 * lambert * (1.0 - occlusion));
    return pow(clamp(linear, 0.0, 1.0), vec3(1.0 / 2.2));
}
