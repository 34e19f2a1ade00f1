// Cone-traced shadows through voxel cascades (thesis 3.3, 3.4; after Villegas et al. 2016).
//
// From a surface point, offset along its normal by START_BIAS voxels (of the coarsest cascade
// sampled so far), march toward the light, starting where the ray has risen LIGHT_BIAS voxels
// (of the same cascade) above the surface's tangent plane. Samples within NEAREST_VOXELS (of the
// cascade sampled) of the surface point along the ray, or less than NEAREST_HEIGHT voxels above its
// tangent plane, read their voxel unfiltered: trilinear filtering would spread the receiver's own
// voxels half a voxel further toward the ray. The step grows with the cone's diameter (its
// aperture), never below one
// voxel of the cascade being sampled, times STEP_FACTOR. Each sample reads the lowest cascade
// whose box contains it, with hardware trilinear filtering, and accumulates occlusion as Villegas
// does, occlusion += (1 - occlusion) * a * gain, or ([cvcts] accumulation = "opacity") with a as
// the opacity of one voxel of path, alpha = 1 - (1 - a)^min(step / voxel, 1). The march stops at
// occlusion 1, at the maximum distance, at a point light, or when the sample leaves every cascade.

#define MAX_CASCADES 8
#include "shading.glsl"
#include "work.glsl"
// This invocation's work ([render] count_work): added to the counters once, by cone_work_flush.
WORK_VAR(w_traced);     // rays traced (a blended pixel traces two)
WORK_VAR(w_unlit);      // pixels that took no ray, facing away from the light
WORK_VAR(w_samples);    // cone samples
WORK_VAR(w_filtered);   // ... of which read through the 8-voxel trilinear filter
WORK_VAR(w_fetches);    // texture fetches (a hardware trilinear fetch is one)
WORK_VAR(w_words);      // storage-buffer words read (coarse marks, brick keys, brick bits)
WORK_VAR(w_probes);     // brick-table lookups (a miss of the brick cache)
WORK_VAR(w_empty);      // samples the coarse level answered empty (no voxel read)
WORK_VAR(w_cells);      // DDA cells visited


uniform int cascade_count;
uniform vec3 cascade_min[MAX_CASCADES];     // box minimum relative to the render origin
uniform float cascade_size[MAX_CASCADES];   // side, world units
uniform float cascade_voxel[MAX_CASCADES];  // voxel size, world units
// [cvcts] voxel_format: R8 textures read with hardware trilinear filtering, or (VOXEL_R1) bits,
// 32 voxels along x a uint (include/voxel_store.glsl), or (VOXEL_BRICKS) sparse bricks of bits
// in a storage buffer (include/voxel_bricks.glsl); both filtered here with the same weights.
#if defined(VOXEL_R1) || defined(VOXEL_BRICKS)
#define CASCADE_SAMPLER usampler3D
#else
#define CASCADE_SAMPLER sampler3D
#endif
uniform CASCADE_SAMPLER cascade0;
uniform CASCADE_SAMPLER cascade1;
uniform CASCADE_SAMPLER cascade2;
uniform CASCADE_SAMPLER cascade3;
uniform CASCADE_SAMPLER cascade4;
uniform CASCADE_SAMPLER cascade5;
uniform CASCADE_SAMPLER cascade6;
uniform CASCADE_SAMPLER cascade7;
// The coarse occupancy level ([cvcts] empty_skip, include/bricks.glsl): brick_side bricks a
// cascade side (0: none), one voxel of dilation, so a sample whose voxel lies in an empty brick
// reads exactly 0 through its whole trilinear footprint and takes no fetch of the cascade.
#define BRICKS_READ
#include "bricks.glsl"
uniform int cascade_resolution;  // voxels a side

// One voxel's value, 0 or 1, at integer voxel coordinates clamped to the grid (as the R8
// textures' CLAMP_TO_EDGE): texelFetch of the texel that holds it.
#define FETCH_TEXEL(t) \
    (i == 0 ? texelFetch(cascade0, t, 0).r : i == 1 ? texelFetch(cascade1, t, 0).r :     \
     i == 2 ? texelFetch(cascade2, t, 0).r : i == 3 ? texelFetch(cascade3, t, 0).r :     \
     i == 4 ? texelFetch(cascade4, t, 0).r : i == 5 ? texelFetch(cascade5, t, 0).r :     \
     i == 6 ? texelFetch(cascade6, t, 0).r : texelFetch(cascade7, t, 0).r)
#ifdef VOXEL_BRICKS
#define VOXEL_BRICKS_READ
#define BRICK_KEY_READ WORK_INC(w_words, 1)
#include "voxel_bricks.glsl"
#ifdef BRICK_SURFACE
#include "brick_surface.glsl"
#endif
// Caches of what one ray has read (the table does not change during the pass), so that reads
// follow what the ray crosses, not how often it samples: the last 4 bricks looked up (a key of
// cascade and brick -> slot: a trilinear footprint that straddles a brick face alternates
// between two, one at an edge among four), the last super-brick word, and the last 2 words of
// brick bits (a footprint's 8 voxels lie in 2 words mostly, and consecutive samples, half a
// voxel apart, share them). First in, first out, as scalars shifted down (no array indexed by a
// variable, which a GPU may keep in local memory). (NO_READ_CACHES, for the tests' twin only:
// one entry each, and every brick probed.)
uint g_bk0 = 0u, g_bk1 = 0u, g_bk2 = 0u, g_bk3 = 0u;   // brick keys; 0: empty entry
int g_bs0 = -1, g_bs1 = -1, g_bs2 = -1, g_bs3 = -1;     // their slots
uint g_super_at = 0xFFFFFFFFu;
uint g_super_word = 0u;
uint g_wa0 = 0xFFFFFFFFu, g_wa1 = 0xFFFFFFFFu;          // word addresses
uint g_w0 = 0u, g_w1 = 0u;                              // their words

// Whether the super-brick holding brick b of cascade i holds no brick (one word read a change of
// super-brick word).
bool super_brick_empty(int i, ivec3 b) {
#ifdef NO_READ_CACHES
    return false;
#else
    uvec2 at = brick_super_bit(i, b);
    if (at.x != g_super_at) {
        g_super_at = at.x;
        g_super_word = vb[at.x];
        WORK_INC(w_words, 1);
    }
    return (g_super_word & at.y) == 0u;
#endif
}

// The slot of the brick holding voxel v of cascade i (-1: none), through the caches: a brick in
// an empty super-brick is known absent without a probe.
int cached_brick_slot(int i, ivec3 v) {
    ivec3 b = v >> 3;
    uint key = brick_key(b) | (uint(i) << 28);   // a brick key takes 27 bits
    if (g_bk0 == key) return g_bs0;
#ifndef NO_READ_CACHES
    if (g_bk1 == key) return g_bs1;
    if (g_bk2 == key) return g_bs2;
    if (g_bk3 == key) return g_bs3;
    g_bk3 = g_bk2; g_bs3 = g_bs2; g_bk2 = g_bk1; g_bs2 = g_bs1; g_bk1 = g_bk0; g_bs1 = g_bs0;
#endif
    int slot = -1;
    if (!super_brick_empty(i, b)) {
        slot = brick_find(i, b);
        WORK_INC(w_probes, 1);
    }
    g_bk0 = key;
    g_bs0 = slot;
    return slot;
}

// Word w of the bricks' storage, through the word cache.
uint brick_bits(uint w) {
    if (g_wa0 == w) return g_w0;
#ifndef NO_READ_CACHES
    if (g_wa1 == w) return g_w1;
    g_wa1 = g_wa0; g_w1 = g_w0;
#endif
    uint bits = vb[w];
    WORK_INC(w_words, 1);
    g_wa0 = w;
    g_w0 = bits;
    return bits;
}
#endif
#ifdef VOXEL_BRICKS
// Voxel v (in the grid) of cascade i, in the brick at table slot ``slot`` (>= 0).
float voxel_in_slot(int i, int slot, ivec3 v) {
    uvec2 at = brick_bit(v);
    return float((brick_bits(brick_word(i, slot, at.x)) >> at.y) & 1u);
}
#endif
float voxel_value(int i, ivec3 v) {
    v = clamp(v, ivec3(0), ivec3(cascade_resolution - 1));
#if defined(VOXEL_BRICKS)
    int slot = cached_brick_slot(i, v);
    return slot < 0 ? 0.0 : voxel_in_slot(i, slot, v);
#elif defined(VOXEL_R1)
    WORK_INC(w_fetches, 1);
    uint bits = FETCH_TEXEL(ivec3(v.x >> 5, v.yz));
    return float((bits >> uint(v.x & 31)) & 1u);
#else
    WORK_INC(w_fetches, 1);
    return FETCH_TEXEL(v);
#endif
}

uniform int light_is_point;
uniform vec3 light_vector;       // directional: unit vector toward the light; point: position
uniform float cone_tan_half;     // tan(aperture / 2)
uniform float light_radius;      // > 0: a point light's sphere sets each cone (cone_tan_half unused)
uniform float max_distance;
uniform float step_factor;
uniform float start_bias;        // normal offset, in voxels of the coarsest cascade sampled
uniform float start_slope;       // ... and this many more times 1 - N.L (start_slope_voxels)
uniform float light_bias;        // start along the ray, in voxels of height above the tangent plane
uniform float light_bias_max;    // ... but at most this many voxels along the ray
uniform float nearest_voxels;    // samples closer than this (voxels, along the ray) are unfiltered
uniform float nearest_height;    // ... and those lower than this (voxels) above the tangent plane
uniform float occlusion_gain;
uniform int accumulate_opacity;  // 1: a sample's occupancy is the opacity of a voxel of path
uniform int cone_lod;            // 1: read no cascade whose voxel the step would stride over
uniform int skip_unlit;          // 1: no cone where the surface faces away from the light
uniform float cascade_blend;     // blend band at each cascade box's boundary, fraction of its side

// The lowest cascade whose box, grown by slack voxels on every side, contains p (closed box),
// or -1.
int select_cascade_within(vec3 p, float slack) {
    float s = slack / float(cascade_resolution);
    for (int i = 0; i < cascade_count; ++i) {
        vec3 t = (p - cascade_min[i]) / cascade_size[i];
        if (all(greaterThanEqual(t, vec3(-s))) && all(lessThanEqual(t, vec3(1.0 + s)))) return i;
    }
    return -1;
}

// A sample's cascade: the closed box itself.
int select_cascade(vec3 p) { return select_cascade_within(p, 0.0); }

// A receiver's cascade: float32 rounding of the G-buffer's position must not drop a receiver
// lying on a box's face out of it (RECEIVER_SLACK_VOXELS in cascades.py says what it did).
uniform float receiver_slack;    // voxels
int select_receiver(vec3 p) { return select_cascade_within(p, receiver_slack); }

// Non-uniform sampler indexing is not allowed in GLSL 4.5: branch on the index instead.
// brick: the last brick read (-1: none) and its mark, carried along one cone (consecutive
// samples mostly share a brick: a step is half a voxel or more, a brick 8 voxels).
float sample_cascade(int i, vec3 p, bool nearest, inout int brick, inout uint marked) {
    vec3 uvw = (p - cascade_min[i]) / cascade_size[i];
    if (brick_side > 0) {
        int R = cascade_resolution;
        ivec3 v = clamp(ivec3(floor(uvw * float(R))), ivec3(0), ivec3(R - 1));
        int b = brick_index(v / BRICK, i);
        if (b != brick) {
            brick = b;
            marked = brick_data[b];
            WORK_INC(w_words, 1);
        }
        if (marked == 0u) {
            WORK_INC(w_empty, 1);
            return 0.0;
        }
    }
    // the voxel itself (GL_NEAREST's choice): no filter footprint
    if (nearest) return voxel_value(i, ivec3(floor(uvw * float(cascade_resolution))));
    WORK_INC(w_filtered, 1);
#if defined(VOXEL_R1) || defined(VOXEL_BRICKS)
    // trilinear, as the hardware filters the R8 textures: the 8 voxels around p, weighted
    vec3 f = uvw * float(cascade_resolution) - 0.5;
    ivec3 b = ivec3(floor(f));
    vec3 w = f - vec3(b);
    float s = 0.0;
    int slot = -2;   // -2: each voxel looked up on its own
#ifdef VOXEL_BRICKS
    // the common case, a footprint inside one brick: one lookup for its 8 voxels (an absent
    // brick gives exactly the 0 the 8 lookups would)
    ivec3 top = ivec3(cascade_resolution - 1);
    ivec3 lo = clamp(b, ivec3(0), top), hi = clamp(b + 1, ivec3(0), top);
    if (all(equal(lo >> 3, hi >> 3))) {
        slot = cached_brick_slot(i, lo);
        if (slot < 0) return 0.0;
    }
#define CORNER(d) (slot >= 0 ? voxel_in_slot(i, slot, clamp(b + (d), ivec3(0), top)) \
                             : voxel_value(i, b + (d)))
#else
#define CORNER(d) voxel_value(i, b + (d))
#endif
    for (int dz = 0; dz < 2; ++dz)
        for (int dy = 0; dy < 2; ++dy) {
            float a0 = CORNER(ivec3(0, dy, dz));
            float a1 = CORNER(ivec3(1, dy, dz));
            s += mix(a0, a1, w.x) * (dy == 1 ? w.y : 1.0 - w.y) * (dz == 1 ? w.z : 1.0 - w.z);
        }
#undef CORNER
    return s;
#else
    WORK_INC(w_fetches, 1);
    switch (i) {
        case 0: return textureLod(cascade0, uvw, 0.0).r;
        case 1: return textureLod(cascade1, uvw, 0.0).r;
        case 2: return textureLod(cascade2, uvw, 0.0).r;
        case 3: return textureLod(cascade3, uvw, 0.0).r;
        case 4: return textureLod(cascade4, uvw, 0.0).r;
        case 5: return textureLod(cascade5, uvw, 0.0).r;
        case 6: return textureLod(cascade6, uvw, 0.0).r;
        default: return textureLod(cascade7, uvw, 0.0).r;
    }
#endif
}

struct ConeResult {
    float occlusion;      // 0 lit .. 1 shadowed
    vec4 samples;         // samples taken in cascades 1, 2, 3, and in all cascades
    float distance;       // ray distance travelled before stopping
    int first_cascade;    // the cascade of the first sample, -1 if none
};

// [cvcts] start_slope_voxels: the normal offset grows by start_slope x (1 - N.L) voxels, from
// nothing where the light is overhead to start_slope where it grazes the surface (a
// slope-scaled bias, as shadow maps scale theirs): a ray that rises slowly (a low sun, a curved
// receiver near its terminator) starts clear of its own surface's voxels, which it would
// otherwise cross for 1 / tan(elevation) voxels.
float slope_offset(vec3 normal, vec3 dir) {
    return start_slope * (1.0 - clamp(dot(normal, dir), 0.0, 1.0));
}

// level: the cascade whose voxels the offsets start from (the receiver's own, or a coarser one
// when blending toward it).
ConeResult trace_shadow_cone(vec3 position, vec3 normal, int level) {
    ConeResult r = ConeResult(0.0, vec4(0.0), 0.0, -1);
    if (level < 0) return r;   // outside every cascade: no voxels to occlude it
    WORK_INC(w_traced, 1);
    vec3 to_light = light_is_point != 0 ? light_vector - position : light_vector;
    float limit = light_is_point != 0 ? min(max_distance, length(to_light)) : max_distance;
    vec3 dir = normalize(to_light);
    // [cvcts] cone_aperture_deg = "light" with a spherical point light: the cone of the sphere
    // seen from here (half angle asin(radius / distance)); from inside it, lit (as the reference)
    float tan_half = cone_tan_half;
    if (light_radius > 0.0) {
        float d2 = dot(to_light, to_light), r2 = light_radius * light_radius;
        if (d2 <= r2) return r;
        tan_half = light_radius / sqrt(d2 - r2);
        limit = min(limit, sqrt(d2 - r2));   // as far as the sphere's rim (the reference's rays
    }                                        // end on its surface, nearer on the axis)
    // Height gained above the tangent plane per unit of ray length, kept from 0 so that a ray
    // grazing the surface starts at most LIGHT_BIAS_MAX voxels out (a long skip would step over
    // real occluders next to a surface the light grazes).
    // (Never 0: with no light offset, 0 / rise must stay 0 where the light is behind.)
    float rise = max(max(dot(normal, dir), light_bias / light_bias_max), 1e-6);
    float lift = start_bias + slope_offset(normal, dir);
    float dist = 0.0;
    int brick = -1;
    uint marked = 0u;
    while (r.occlusion < 1.0 && dist <= limit) {
        // Both offsets are in voxels of the coarsest cascade sampled so far: a ray that leaves a
        // fine cascade near the surface would otherwise read the surface's own (coarser) voxels
        // in the next one. The normal offset lifts the ray (and moves the shadow by its height
        // over the light's slope); the light offset moves the start along the ray, which stays
        // the true shadow ray, so the shadow does not move.
        dist = max(dist, light_bias * cascade_voxel[level] / rise);
        vec3 p = position + normal * (lift * cascade_voxel[level]) + dir * dist;
        int c = select_cascade(p);
        while (c > level) {
            level = c;
            dist = max(dist, light_bias * cascade_voxel[level] / rise);
            p = position + normal * (lift * cascade_voxel[level]) + dir * dist;
            c = select_cascade(p);
        }
        if (c < 0 || dist > limit) break;
        // [cvcts] cone_lod = "footprint": once the step (step_factor x the cone's diameter)
        // would stride over a voxel of cascade c, read the next coarser one, which holds p too
        // (the cascades are nested), as a mip level of the finer: a surface thinner than the
        // step is not stepped over. The offsets stay those of the level the ray is on.
        float width = 2.0 * tan_half * dist;
        // [cvcts] nearest_height_voxels: the sample's height above the receiver's tangent plane;
        // below that many voxels of the cascade read it is read unfiltered (a grazing ray would
        // otherwise gather the surface's own voxels through the filter for many voxels), and no
        // coarser cascade is read whose voxels would hold it that low
        float height = dot(p - position, normal);
        if (cone_lod != 0)
            while (c < cascade_count - 1 && step_factor * width > cascade_voxel[c]
                   && height >= nearest_height * cascade_voxel[c + 1]) ++c;
        if (r.first_cascade < 0) r.first_cascade = c;
        bool nearest = dist < nearest_voxels * cascade_voxel[c]
                       || height < nearest_height * cascade_voxel[c];
        float a = sample_cascade(c, p, nearest, brick, marked);
        float diameter = max(cascade_voxel[c], width);
        // [cvcts] accumulation: Villegas's gain, or a as the opacity of one voxel (of cascade c)
        // of path over the step to the next sample (overlapping samples occlude once)
        float alpha = accumulate_opacity != 0
            ? 1.0 - pow(max(1.0 - a, 0.0), min(diameter * step_factor / cascade_voxel[c], 1.0))
            : a * occlusion_gain;
        r.occlusion += (1.0 - r.occlusion) * alpha;
        if (c < 3) r.samples[c] += 1.0;
        r.samples.w += 1.0;
        WORK_INC(w_samples, 1);
        dist += diameter * step_factor;
    }
    r.occlusion = clamp(r.occlusion, 0.0, 1.0);
    r.distance = min(dist, limit);
    return r;
}

#ifdef TRACER_DDA
// [cvcts] tracer = "dda": hard shadows by exact traversal of the voxels (after Amanatides and
// Woo's DDA, and the voxel-shadow literature's exact queries): the same ray and start rule as the
// cone, each cell read unfiltered from the finest cascade containing it (the cone's "position"
// rule), occlusion 1 at the first occupied voxel, else 0. An empty 8^3 brick (no slot in the
// brick table, or 0 in the coarse level of a dense format) is crossed as one cell. This is what
// the voxel truth traces with Embree (cvcts_eval/voxel_truth.py), so the tracing error is the
// float32 rounding at cell faces only. samples counts the cells visited. With BRICK_SURFACE
// ([cvcts] surface = "planes") an occupied voxel blocks only where the ray's segment in it meets
// the bounds of its brick's surface (surface_blocks).
#define DDA_MAX_CELLS 65536
#define DDA_NUDGE 0.01           // a cell is identified this many voxels past its entry

// Whether voxel v of cascade i lies in a brick that holds no voxel (false: unknown).
bool dda_brick_empty(int i, ivec3 v) {
#if defined(VOXEL_BRICKS)
    return cached_brick_slot(i, v) < 0;
#else
    return brick_side > 0 && brick_data[brick_index(v / BRICK, i)] == 0u;
#endif
}

// Where the ray origin + dir * t first enters box i after t (its slab entry), or a huge value.
float dda_box_entry(int i, vec3 origin, vec3 dir, float t) {
    vec3 lo = cascade_min[i], hi = cascade_min[i] + vec3(cascade_size[i]);
    float near = -1e30, far = 1e30;
    for (int a = 0; a < 3; ++a) {
        if (dir[a] == 0.0) {
            if (origin[a] < lo[a] || origin[a] > hi[a]) return 1e30;
            continue;
        }
        float t0 = (lo[a] - origin[a]) / dir[a], t1 = (hi[a] - origin[a]) / dir[a];
        near = max(near, min(t0, t1));
        far = min(far, max(t0, t1));
    }
    return (near <= far && near > t) ? near : 1e30;
}

#ifdef BRICK_SURFACE
// [cvcts] surface = "planes" (include/brick_surface.glsl): whether the ray origin + dir t, t in
// [t0, t1] (its segment in voxel v of cascade c, an occupied voxel), meets the box and the slab
// that bound its brick's surface (each grown by SURFACE_EPS voxels for float32 rounding): the
// segment is clipped to each pair of bounds in turn (Liang and Barsky), and blocks if any is left.
// A brick no bound reached (none should be) blocks as its whole voxel.
void surface_clip(float x0, float dx, float lo, float hi, inout float u0, inout float u1) {
    if (dx == 0.0) {
        if (x0 < lo || x0 > hi) u1 = -1.0;
        return;
    }
    float a = (lo - x0) / dx, b = (hi - x0) / dx;
    u0 = max(u0, min(a, b));
    u1 = min(u1, max(a, b));
}

bool surface_blocks(int c, ivec3 v, vec3 origin, vec3 dir, float t0, float t1) {
    int slot = cached_brick_slot(c, v);
    uint at = brick_surface_word(c, slot, 0u);
    uint w_slab = vb[at + 1u], w_lo = vb[at + 2u], w_hi = vb[at + 3u];
    WORK_INC(w_words, 4);
    ivec2 slab = surface_slab(w_slab);
    uvec3 qlo = surface_box(w_lo), qhi = surface_box(w_hi);
    if (slab.x > slab.y || any(greaterThan(qlo, qhi))) return true;
    vec3 corner = vec3((v >> 3) << 3);
    float voxel = cascade_voxel[c];
    vec3 g0 = (origin + dir * t0 - cascade_min[c]) / voxel - corner;   // brick-local voxels
    vec3 g1 = (origin + dir * t1 - cascade_min[c]) / voxel - corner;
    vec3 d = g1 - g0;
    vec3 vlo = vec3(v) - corner;
    vec3 lo = max(vec3(qlo) * BOX_UNIT, vlo) - SURFACE_EPS;
    vec3 hi = min(vec3(qhi) * BOX_UNIT, vlo + 1.0) + SURFACE_EPS;
    float u0 = 0.0, u1 = 1.0;
    for (int a = 0; a < 3; ++a) surface_clip(g0[a], d[a], lo[a], hi[a], u0, u1);
    vec3 n = surface_normal(vb[at]);
    WORK_INC(w_words, 1);
    surface_clip(dot(n, g0 - 4.0), dot(n, d), float(slab.x) * SLAB_UNIT - SURFACE_EPS,
                 float(slab.y) * SLAB_UNIT + SURFACE_EPS, u0, u1);
    return u0 <= u1;
}
#define DDA_BLOCKS(c, v, origin, dir, t0, t1) surface_blocks(c, v, origin, dir, t0, t1)

#endif
#ifdef SURFACE_START
// [cvcts] surface_start: the normal offset of a receiver's ray (voxels) is start_bias, or, where
// the slab of the receiver's own brick (in its own cascade c) is thicker (a curved surface), that
// thickness, at most SURFACE_START_MAX: the ray starts clear of its own surface's bounds. A ray
// that reaches a coarser cascade keeps the number, in that cascade's voxels. (A define, not a
// uniform: compiled in and off, it cost the H100's DDA a millisecond in 3.2.)
#define SURFACE_START_MAX 1.0
float start_offset(vec3 position, int c) {
    int R = cascade_resolution;
    ivec3 v = clamp(ivec3(floor((position - cascade_min[c]) / cascade_voxel[c])), ivec3(0),
                    ivec3(R - 1));
    int slot = cached_brick_slot(c, v);
    if (slot < 0) return start_bias;
    ivec2 slab = surface_slab(vb[brick_surface_word(c, slot, 1u)]);
    WORK_INC(w_words, 1);
    float thick = slab.x > slab.y ? 0.0 : float(slab.y - slab.x) * SLAB_UNIT;
    return max(start_bias, min(thick, SURFACE_START_MAX));
}
#else
#define start_offset(position, c) start_bias
#endif
#ifndef BRICK_SURFACE
#define DDA_BLOCKS(c, v, origin, dir, t0, t1) true
#endif

ConeResult trace_shadow_voxels(vec3 position, vec3 normal, int level) {
    ConeResult r = ConeResult(0.0, vec4(0.0), 0.0, -1);
    if (level < 0) return r;
    WORK_INC(w_traced, 1);
    vec3 to_light = light_is_point != 0 ? light_vector - position : light_vector;
    float limit = light_is_point != 0 ? min(max_distance, length(to_light)) : max_distance;
    vec3 dir = normalize(to_light);
    float rise = max(max(dot(normal, dir), light_bias / light_bias_max), 1e-6);
    int R = cascade_resolution;
    float t = 0.0;
    // the normal offset in voxels (of the coarsest cascade reached, as the cone's), set by the
    // receiver's own cascade
    float offset = start_offset(position, level) + slope_offset(normal, dir);
    for (int n = 0; n < DDA_MAX_CELLS; ++n) {
        // the line of the coarsest cascade reached, as the cone's
        t = max(t, light_bias * cascade_voxel[level] / rise);
        vec3 origin = position + normal * (offset * cascade_voxel[level]);
        vec3 p = origin + dir * (t + DDA_NUDGE * cascade_voxel[level]);
        int c = select_cascade(p);
        if (c > level) {
            level = c;
            continue;
        }
        if (c < 0 || t > limit) break;
        if (r.first_cascade < 0) r.first_cascade = c;
        float voxel = cascade_voxel[c];
        ivec3 v = clamp(ivec3(floor((p - cascade_min[c]) / voxel)), ivec3(0), ivec3(R - 1));
        if (c < 3) r.samples[c] += 1.0;
        r.samples.w += 1.0;
        WORK_INC(w_cells, 1);
        int cell = 1;
        bool empty = dda_brick_empty(c, v);
        if (empty) {
            cell = BRICK;
            v = (v / BRICK) * BRICK;
        }
        // leave the cell by its nearest far face, or enter a finer cascade's box first
        vec3 lo = cascade_min[c] + vec3(v) * voxel;
        float exit_t = 1e30;
        for (int a = 0; a < 3; ++a) {
            if (dir[a] > 0.0) exit_t = min(exit_t, (lo[a] + float(cell) * voxel - origin[a]) / dir[a]);
            else if (dir[a] < 0.0) exit_t = min(exit_t, (lo[a] - origin[a]) / dir[a]);
        }
        for (int k = 0; k < c; ++k) exit_t = min(exit_t, dda_box_entry(k, origin, dir, t));
        if (!empty && voxel_value(c, v) > 0.5 && DDA_BLOCKS(c, v, origin, dir, t, exit_t)) {
            r.occlusion = 1.0;
            break;
        }
        t = max(exit_t, t + DDA_NUDGE * voxel);
    }
    r.distance = min(t, limit);
    return r;
}
#endif

// Unit vector from a surface point toward this pass's light.
vec3 light_direction_at(vec3 position) {
    return light_is_point != 0 ? normalize(light_vector - position) : light_vector;
}

// The shadow of a surface point. With skip_unlit, a point facing away from the light (the
// Lambert term of shade() is 0, so no occlusion can change its colour) takes no cone: occlusion
// 1, no samples, distance 0, no cascade. Its shaded colour is bit-identical to a traced one's,
// and the metrics never count such pixels (metrics.py: evaluated pixels face the light).
#ifdef TRACER_DDA
#define TRACE trace_shadow_voxels
#else
#define TRACE trace_shadow_cone
#endif
// With cascade_blend, a receiver within the band at its cascade box's boundary also traces from
// the next coarser cascade and takes the mix, all coarser at the boundary itself (where the
// receiver next door, in the coarser cascade, traces that alone): the shadow is continuous
// across the seam. The debug outputs (samples, distance, cascade) are the own cascade's.
ConeResult shadow_at(vec3 position, vec3 normal) {
    if (skip_unlit != 0 && dot(normal, light_direction_at(position)) <= 0.0) {
        WORK_INC(w_unlit, 1);
        return ConeResult(1.0, vec4(0.0), 0.0, -1);
    }
    int level = select_receiver(position);
    ConeResult r = TRACE(position, normal, level);
    if (cascade_blend > 0.0 && level >= 0 && level < cascade_count - 1) {
        vec3 t = (position - cascade_min[level]) / cascade_size[level];
        float depth = min(min(t.x, min(t.y, t.z)), min(1.0 - t.x, min(1.0 - t.y, 1.0 - t.z)));
        if (depth < cascade_blend) {
            float w = clamp(depth / cascade_blend, 0.0, 1.0);
            ConeResult coarse = TRACE(position, normal, level + 1);
            r.occlusion = mix(coarse.occlusion, r.occlusion, w);
        }
    }
    return r;
}

// The shaded colour of a surface point with this pass's light.
vec3 shade_point(vec3 albedo, vec3 position, vec3 normal, float occlusion) {
    return shade(albedo, normal, light_direction_at(position), occlusion);
}

// Add this invocation's work to the counters (once, at the end of a pixel with geometry).
void cone_work_flush() {
    WORK_ADD(WORK_CVCTS_CONE_PIXELS, 1u);
    WORK_ADD(WORK_CVCTS_CONE_TRACED, w_traced);
    WORK_ADD(WORK_CVCTS_CONE_UNLIT, w_unlit);
    WORK_ADD(WORK_CVCTS_CONE_SAMPLES, w_samples);
    WORK_ADD(WORK_CVCTS_CONE_FILTERED, w_filtered);
    WORK_ADD(WORK_CVCTS_CONE_FETCHES, w_fetches);
    WORK_ADD(WORK_CVCTS_CONE_WORDS, w_words);
    WORK_ADD(WORK_CVCTS_CONE_PROBES, w_probes);
    WORK_ADD(WORK_CVCTS_CONE_EMPTY, w_empty);
    WORK_ADD(WORK_CVCTS_CONE_CELLS, w_cells);
}
