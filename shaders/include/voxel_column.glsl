// One column of an exact conservative voxelization, shared by the geometry-shader path
// (voxelize.glsl, one fragment per column) and the compute path (voxelize_comp.glsl, columns
// walked per triangle). Coordinates: "uvw" grid space, the triangle's dominant axis as w, so the
// triangle's plane rises at most one voxel per voxel across a column: a column holds few
// candidate voxels.
//
// Needs voxel_overlap.glsl before it, and a definition of mark() (declared here) after it.

// Swizzles between grid space and uvw (the dominant axis last), and the dominant axis itself.
vec3 to_uvw(vec3 p, int axis) {
    return axis == 0 ? p.yzx : (axis == 1 ? p.zxy : p);
}
ivec3 from_uvw(ivec3 v, int axis) {
    return axis == 0 ? v.zxy : (axis == 1 ? v.yzx : v);
}
int dominant_axis(vec3 a, vec3 b, vec3 c) {
    vec3 n = abs(cross(b - a, c - a));
    return (n.x >= n.y && n.x >= n.z) ? 0 : (n.y >= n.z ? 1 : 2);
}

// Marks one voxel (uvw): defined by the including shader.
void mark(ivec3 uvw);

// Mark the voxels of column (pixel.x, pixel.y) that the triangle a, b, c (uvw) overlaps.
void voxelize_column(vec3 a, vec3 b, vec3 c, ivec2 pixel, int R) {
    vec2 lo = vec2(pixel), hi = lo + 1.0;
    // columns outside the triangle's own 2D bounding box hold none of it
    if (any(greaterThan(lo, max(a.xy, max(b.xy, c.xy)))) || any(lessThan(hi, min(a.xy, min(b.xy, c.xy)))))
        return;
    // depth range of the triangle's plane over the pixel square, within the triangle's own range
    vec3 n = cross(b - a, c - a);                       // n.z != 0: w is the dominant axis
    vec2 slope = -n.xy / n.z;                           // dw/du, dw/dv
    float w_center = a.z + dot(slope, (lo + 0.5) - a.xy);
    float half_span = 0.5 * (abs(slope.x) + abs(slope.y));
    float w_lo = max(w_center - half_span, min(a.z, min(b.z, c.z)));
    float w_hi = min(w_center + half_span, max(a.z, max(b.z, c.z)));
    int k0 = max(int(floor(w_lo)) - 1, 0), k1 = min(int(floor(w_hi)) + 1, R - 1);
    for (int k = k0; k <= k1; ++k) {
        vec3 box_center = vec3(lo + 0.5, float(k) + 0.5);
        if (triangle_box_overlap(a, b, c, box_center, vec3(0.5)))
            mark(ivec3(pixel, k));
    }
}

