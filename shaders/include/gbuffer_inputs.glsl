// What the screen-space passes read from the G-buffer (see gbuffer.glsl): position relative to the
// render origin with w = 1 where there is geometry, the viewer-facing unit normal, the albedo; and
// the colour of pixels without geometry.
uniform sampler2D gbuffer_position;
uniform sampler2D gbuffer_normal;
uniform sampler2D gbuffer_albedo;
uniform vec3 background;
