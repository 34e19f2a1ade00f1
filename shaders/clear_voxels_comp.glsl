#version 450 core
// Clear one cascade's 3D texture with image stores, one invocation per voxel ([cvcts] clear =
// "compute"). The thesis used glClearTexImage (the default here): on an H100 the voxelization
// pass, clears included, took 26.2 ms at 3 x 512^3 R8 and scaled with the texture bytes (3.8 ms
// at 256^3), about 15 GB/s, as if the zeros crossed PCIe. This path writes them on the GPU; it
// has not been timed on a GPU yet.
#ifdef COMPUTE_SHADER
layout(local_size_x = 8, local_size_y = 8, local_size_z = 4) in;
layout(r8, binding = 0) writeonly uniform image3D voxels;
void main() {
    ivec3 v = ivec3(gl_GlobalInvocationID);
    if (any(greaterThanEqual(v, imageSize(voxels)))) return;
    imageStore(voxels, v, vec4(0.0));
}
#endif
