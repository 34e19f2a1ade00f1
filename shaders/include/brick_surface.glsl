// [cvcts] surface = "planes" (issue 26, part 3a): where the surface lies inside each brick of the
// sparse table (include/voxel_bricks.glsl, with BRICK_SURFACE), four uints a slot after every
// slot's bits (a cascade's region: keys | bits | surfaces):
//   0  the brick's normal n, octahedral, snorm16 x 2: the mean of the normals of the triangles
//      stored into it (while the voxelizer runs, words 0-2 hold their fixed-point sums; the
//      finishing pass, shaders/brick_surface_comp.glsl, turns them into n)
//   1  a slab along n: its low and high bound of n . (p - the brick's centre), int16 x 2, in
//      SLAB_UNIT voxels
//   2  the box of the surface in the brick: its minima x, y, z, 10 bits each, in BOX_UNIT voxels
//      from the brick's low corner
//   3  ... its maxima
// Every bound is a minimum or maximum, over every triangle and every voxel it touches in the
// brick, of the triangle's part inside that voxel, rounded outward (the bounding pass,
// voxelize_comp.glsl with SURFACE_PASS). So the brick's surface lies inside the slab and the box,
// and an occupied voxel cut to them still holds all of it: the voxel's growth past the surface
// (up to a voxel at a silhouette) is cut to the slab's thickness (a flat surface: none). Order
// does not matter (sums and extrema): the bounds are the same whatever order the GPU runs in.
// The DDA (tracer = "dda") reads them: a ray through an occupied voxel is blocked when its segment
// inside the voxel meets both.
#define SLAB_UNIT (8.0 / 32767.0)           // voxels (|n . (p - centre)| <= 4 sqrt(3) < 8)
#define BOX_UNIT (8.0 / 1023.0)             // voxels (a brick is 8 a side)
#define SURFACE_PAD 0.001                   // voxels added to a bound before it is rounded
#define SURFACE_EPS 0.01                    // voxels of slack where the tracer tests a bound
#define SLAB_EMPTY 0x80017FFFu              // low 32767, high -32767: nothing bounded yet
#define BOX_MIN_EMPTY 0x3FFFFFFFu           // minima 1023
#define BOX_MAX_EMPTY 0u                    // maxima 0

uint surface_pack_normal(vec3 n) {
    n /= abs(n.x) + abs(n.y) + abs(n.z);
    vec2 e = n.xy;
    if (n.z < 0.0) e = (1.0 - abs(n.yx)) * vec2(n.x >= 0.0 ? 1.0 : -1.0, n.y >= 0.0 ? 1.0 : -1.0);
    return packSnorm2x16(e);
}

// The unit normal a slot's word 0 holds (the bounding pass and the tracer decode alike).
vec3 surface_normal(uint word) {
    vec2 e = unpackSnorm2x16(word);
    vec3 n = vec3(e, 1.0 - abs(e.x) - abs(e.y));
    float t = max(-n.z, 0.0);
    n.x += n.x >= 0.0 ? -t : t;
    n.y += n.y >= 0.0 ? -t : t;
    return normalize(n);
}

ivec2 surface_slab(uint word) {   // (low, high), SLAB_UNIT voxels
    return ivec2(bitfieldExtract(int(word), 0, 16), bitfieldExtract(int(word), 16, 16));
}
uint surface_slab_word(ivec2 s) {
    return (uint(s.x) & 0xFFFFu) | (uint(s.y) << 16);
}
uvec3 surface_box(uint word) {    // BOX_UNIT voxels from the brick's low corner
    return uvec3(word & 1023u, (word >> 10) & 1023u, (word >> 20) & 1023u);
}
uint surface_box_word(uvec3 b) {
    return b.x | (b.y << 10) | (b.z << 20);
}

#ifndef VOXEL_BRICKS_READ
// Widen word ``at`` to hold ``mine`` (kind 0: a slab; 1: box minima; 2: box maxima), by
// compare-and-swap: each failed swap means another invocation widened it first, so this ends.
uint surface_merged(uint old, uint mine, int kind) {
    if (kind == 0) {
        ivec2 o = surface_slab(old), m = surface_slab(mine);
        return surface_slab_word(ivec2(min(o.x, m.x), max(o.y, m.y)));
    }
    uvec3 o = surface_box(old), m = surface_box(mine);
    return surface_box_word(kind == 1 ? min(o, m) : max(o, m));
}

void surface_merge(uint at, uint mine, int kind) {
    uint old = vb[at];
    for (;;) {
        uint want = surface_merged(old, mine, kind);
        if (want == old) return;
        uint seen = atomicCompSwap(vb[at], old, want);
        if (seen == old) return;
        old = seen;
    }
}

// Widen the bounds of slot ``slot`` of cascade c by the part of the triangle p0 p1 p2 (grid
// space) inside voxel v: its box is the triangle's box cut to the voxel; along the brick's
// normal n, the tightest of three bounds that each hold it (the voxel's, the triangle's
// vertices', and, on the triangle's plane, the voxel's again along n's part across the plane).
void surface_bound(int c, int slot, ivec3 v, vec3 p0, vec3 p1, vec3 p2) {
    uint at = brick_surface_word(c, slot, 0u);
    vec3 corner = vec3((v >> 3) << 3);
    vec3 a = p0 - corner, b = p1 - corner, d = p2 - corner;   // brick-local voxels
    vec3 vlo = vec3(v) - corner, vhi = vlo + 1.0;
    vec3 lo = max(min(a, min(b, d)), vlo) - SURFACE_PAD;
    vec3 hi = min(max(a, max(b, d)), vhi) + SURFACE_PAD;
    uvec3 qlo = uvec3(clamp(floor(lo / BOX_UNIT), 0.0, 1023.0));
    uvec3 qhi = uvec3(clamp(ceil(hi / BOX_UNIT), 0.0, 1023.0));
    surface_merge(at + 2u, surface_box_word(qlo), 1);
    surface_merge(at + 3u, surface_box_word(qhi), 2);

    vec3 n = surface_normal(vb[at]);
    vec3 centre = vlo + 0.5 - 4.0;                            // the voxel's, from the brick's
    float reach = 0.5 * (abs(n.x) + abs(n.y) + abs(n.z));
    float s_lo = dot(n, centre) - reach, s_hi = dot(n, centre) + reach;
    vec3 sv = vec3(dot(n, a - 4.0), dot(n, b - 4.0), dot(n, d - 4.0));
    s_lo = max(s_lo, min(sv.x, min(sv.y, sv.z)));
    s_hi = min(s_hi, max(sv.x, max(sv.y, sv.z)));
    vec3 m = cross(b - a, d - a);
    float len = length(m);
    if (len > 0.0) {
        m /= len;
        float along = dot(n, m);
        vec3 t = n - along * m;                               // n = along m + t
        float plane = along * dot(m, a - 4.0);                // along m . p on the plane
        float t_reach = 0.5 * (abs(t.x) + abs(t.y) + abs(t.z));
        s_lo = max(s_lo, plane + dot(t, centre) - t_reach);
        s_hi = min(s_hi, plane + dot(t, centre) + t_reach);
    }
    if (s_lo > s_hi) s_lo = s_hi = 0.5 * (s_lo + s_hi);       // float rounding of a touch
    ivec2 q = ivec2(clamp(floor((s_lo - SURFACE_PAD) / SLAB_UNIT), -32767.0, 32767.0),
                    clamp(ceil((s_hi + SURFACE_PAD) / SLAB_UNIT), -32767.0, 32767.0));
    surface_merge(at + 1u, surface_slab_word(q), 0);
}
#endif
