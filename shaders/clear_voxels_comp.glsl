#version 450 core
// Clear one cascade's 3D texture with image stores, one invocation per voxel ([cvcts] clear =
// "compute", the default). The thesis used glClearTexImage ("glclear"): on an H100 the
// voxelization pass, clears included, took 26.16 ms with it at 3 x 512^3 R8, about 15 GB/s, as if
// the zeros crossed PCIe; with this clear it took 1.66 ms (issue 8's measurement).
// With CLEAR_BRICKS: zero clear_count uints of the coarse occupancy buffer (include/bricks.glsl)
// from clear_first, one invocation each (one cascade's bricks).
// With CLEAR_DIRTY ([cvcts] clear = "bricks"): one invocation per brick of one cascade; a brick
// the last voxelization marked has its BRICK^3 voxels stored 0, an unmarked one is left alone.
// The marks are dilated, so they cover every voxel that holds a 1: the result equals a full
// clear, for the cost of reading the marks and clearing the surface's bricks.
#ifdef COMPUTE_SHADER
#include "work.glsl"
#ifdef CLEAR_DIRTY
layout(local_size_x = 64) in;
#define BRICKS_READ
#include "bricks.glsl"
#include "voxel_store.glsl"
VOXEL_IMAGE(0, voxels);
uniform int cascade;
uniform int resolution;
void main() {
    int b = brick_side;
    int i = int((gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x) * 64u
                + gl_LocalInvocationID.x);
    if (i >= b * b * b) return;
    ivec3 brick = ivec3(i % b, (i / b) % b, i / (b * b));
    if (brick_data[brick_index(brick, cascade)] == 0u) return;
    ivec3 lo = brick * BRICK, hi = min(lo + BRICK, ivec3(resolution));
    // (R1: a brick's 8 voxels along x lie in one uint, shared with 3 other bricks; zeroing the
    // whole uint is safe: an unmarked brick holds no 1 to lose, the marks being dilated)
    for (int z = lo.z; z < hi.z; ++z)
        for (int y = lo.y; y < hi.y; ++y)
            for (int x = VOXEL_TEXEL_X(lo.x); x <= VOXEL_TEXEL_X(hi.x - 1); ++x)
                CLEAR_TEXEL(voxels, ivec3(x, y, z));
    WORK_ADD(WORK_CVCTS_CLEAR_WORDS, (hi.z - lo.z) * (hi.y - lo.y)
                                     * (VOXEL_TEXEL_X(hi.x - 1) - VOXEL_TEXEL_X(lo.x) + 1));
}
#elif defined(CLEAR_BRICKS)
layout(local_size_x = 256) in;
layout(std430, binding = 3) writeonly buffer Bricks { uint brick_data[]; };
uniform uint clear_first;
uniform uint clear_count;
void main() {
    uint i = (gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x) * 256u
             + gl_LocalInvocationID.x;
    if (i < clear_count) brick_data[clear_first + i] = 0u;
}
#else
layout(local_size_x = 8, local_size_y = 8, local_size_z = 4) in;
#include "voxel_store.glsl"
VOXEL_IMAGE(0, voxels);
void main() {
    ivec3 v = ivec3(gl_GlobalInvocationID);
    if (any(greaterThanEqual(v, imageSize(voxels)))) return;
    CLEAR_TEXEL(voxels, v);
}
#endif
#endif
