#version 450 core
// Clear one cascade's 3D texture with image stores, one invocation per voxel. The thesis used
// glClearTexImage; on NVIDIA's driver that call moved the zeros at PCIe speed (about 15 GB/s:
// 26 ms for three 512^3 R8 cascades on an H100), so this compute clear is the default.
#ifdef COMPUTE_SHADER
layout(local_size_x = 8, local_size_y = 8, local_size_z = 4) in;
layout(r8, binding = 0) writeonly uniform image3D voxels;
void main() {
    ivec3 v = ivec3(gl_GlobalInvocationID);
    if (any(greaterThanEqual(v, imageSize(voxels)))) return;
    imageStore(voxels, v, vec4(0.0));
}
#endif
