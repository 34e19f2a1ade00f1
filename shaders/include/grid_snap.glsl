// Grid coordinates snapped to 1/GRID_SNAP voxel (where float32 holds that step), so a face
// lying on a voxel plane lands on the same side whatever the float32 rounding of the
// subtraction and scale (a scene scaled by 1e-3 voxelizes as at scale 1). Both voxelizers use it
// (voxelize.glsl's vertex shader, voxelize_comp.glsl's grid_vertex); GRID_SNAP 0 snaps nothing
// (gl/voxelize.py GRID_SNAP); the CPU tests snap their reference alike
// (voxel_reference.snap_grid).
#ifndef GRID_SNAP
#define GRID_SNAP 256
#endif
vec3 snap_grid(vec3 g) {
#if GRID_SNAP > 0
    const float steps = float(GRID_SNAP);
    return mix(g, floor(g * steps + 0.5) / steps, lessThan(abs(g), vec3(8388608.0 / steps)));
#else
    return g;
#endif
}
