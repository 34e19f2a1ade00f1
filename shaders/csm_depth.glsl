#version 450 core
// Cascaded shadow maps, depth pass: the scene from the light, one cascade at a time.
// Light space z grows toward the light; depth is written flipped so that the surface nearest the
// light wins the depth test (GL_LESS).

#ifdef VERTEX_SHADER
uniform mat4 light_matrix;   // relative to the render origin
in vec3 in_position;
void main() {
    vec4 p = light_matrix * vec4(in_position, 1.0);
    gl_Position = vec4(p.xy, -p.z, 1.0);
}
#endif

#ifdef FRAGMENT_SHADER
#include "work.glsl"
uniform int map_index;   // the map being drawn (for its work counter)
void main() {
    WORK_ADD(WORK_CSM_DEPTH_TEXELS + map_index, 1u);   // a fragment rasterized into the map
}
#endif
