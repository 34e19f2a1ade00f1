#version 450 core
// [cvcts] surface = "planes": between the voxelization and its bounding pass, one invocation per
// slot of one cascade's brick table. An occupied slot's words 0-2 hold the fixed-point sums of
// the normals stored into the brick; they become its normal (word 0, octahedral), and the slab
// and the box (words 1-3) start empty for the bounding pass (voxelize_comp.glsl, SURFACE_PASS)
// to widen. A brick whose normals cancel (both faces of a sheet thinner than a brick) takes +z:
// its bounds then hold its surface as loosely as they must, never less.
#ifdef COMPUTE_SHADER
layout(local_size_x = 256) in;
#include "voxel_bricks.glsl"
#include "brick_surface.glsl"
uniform int cascade;
void main() {
    uint s = (gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x) * 256u
             + gl_LocalInvocationID.x;
    if (s >= brick_capacity || vb[brick_region(cascade) + s] == 0u) return;
    uint at = brick_surface_word(cascade, int(s), 0u);
    vec3 sum = vec3(ivec3(vb[at], vb[at + 1u], vb[at + 2u]));
    vb[at] = surface_pack_normal(dot(sum, sum) > 0.0 ? sum : vec3(0.0, 0.0, 1.0));
    vb[at + 1u] = SLAB_EMPTY;
    vb[at + 2u] = BOX_MIN_EMPTY;
    vb[at + 3u] = BOX_MAX_EMPTY;
}
#endif
