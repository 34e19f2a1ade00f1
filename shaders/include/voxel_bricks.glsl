// [cvcts] voxel_format = "bricks": sparse bricks of 8^3 one-bit voxels, only the occupied ones
// stored, in one hash table per cascade (open addressing, linear probing; after the sparse voxel
// octrees' and DAGs' idea of storing only the surface, with a flat table instead of a tree).
// The slot a brick's key lands in is also the address of its bits, so a writer that inserts a
// key knows where to store at once, with no second pass and no wait on another invocation.
//
// One storage buffer (binding 4) of uints; cascade c's region starts at c * brick_capacity * 17:
//   keys[brick_capacity]          0 empty, else 1 + bx + by << 9 + bz << 18 (brick coordinates)
//   bits[brick_capacity][16]      voxel (x, y, z) of a brick: bit x + 8 y + 64 z
// and after every region one overflow counter a cascade (stores whose brick found no slot within
// BRICK_PROBES probes): the CPU reads them back and refuses the frame (gl/voxelize.py); then per
// cascade the super-brick bits: one bit a super-brick of 8^3 bricks, set when a brick
// inside it is inserted, so a reader knows empty air without probing the table.
// Readers (the cone tracer, with VOXEL_BRICKS_READ) stop at the key or at an empty slot.
// With BRICK_SURFACE ([cvcts] surface = "planes") a region also holds, after the bits,
//   surfaces[brick_capacity][4]   the bounds of the surface in each brick (brick_surface.glsl)
// and a store of a 1 adds its triangle's normal (g_store_normal, set by the voxelizer) to them.
#define BRICK_PROBES 128
#ifndef BRICK_KEY_READ
#define BRICK_KEY_READ   // a reader may count each key it reads (the cone tracer's work counter)
#endif
#include "work.glsl"
#define BRICK_INSERTED(c) WORK_ADD(WORK_CVCTS_VOXELIZE_BRICKS + (c), 1u)   // a new brick's slot
#define BRICK_WORDS 16u
#ifdef BRICK_SURFACE
#define BRICK_SURFACE_UINTS 4u
#define SURFACE_NORMAL_SCALE 256.0   // a unit normal's fixed-point sum, per voxel store
#else
#define BRICK_SURFACE_UINTS 0u
#endif
#define BRICK_SLOT_UINTS (17u + BRICK_SURFACE_UINTS)
#ifdef VOXEL_BRICKS_READ
layout(std430, binding = 4) readonly buffer VoxelBricks { uint vb[]; };
#else
layout(std430, binding = 4) coherent buffer VoxelBricks { uint vb[]; };
#endif
uniform uint brick_capacity;     // slots a cascade, a power of two
uniform int brick_hash_shift;    // 32 - log2(brick_capacity)
uniform int brick_cascades;      // cascades in the buffer (where the overflow counters start)
uniform int brick_super_side;    // super-bricks a cascade side
uniform uint brick_super_first;  // where the super-brick bits start (uints)
uniform uint brick_super_words;  // uints of super-brick bits a cascade
// (a super-brick is 8^3 bricks: brick_table.py's SUPER_BRICKS)

uint brick_key(ivec3 b) {
    return 1u + uint(b.x) + (uint(b.y) << 9) + (uint(b.z) << 18);
}

uint brick_region(int c) {
    return uint(c) * brick_capacity * BRICK_SLOT_UINTS;
}

uint brick_hash(uint key) {
    return (key * 2654435769u) >> uint(brick_hash_shift);   // Fibonacci hashing: the high bits
}

// The uint holding super-brick bit of brick b of cascade c, and the bit.
uvec2 brick_super_bit(int c, ivec3 b) {
    ivec3 s = b >> 3;   // b / 8 (b >= 0)
    uint index = uint(s.x + brick_super_side * (s.y + brick_super_side * s.z));
    return uvec2(brick_super_first + uint(c) * brick_super_words + (index >> 5),
                 1u << (index & 31u));
}

// The slot of brick b of cascade c, or -1 when it holds no voxel. With insert (writers only),
// an absent key takes the first empty slot of its probe sequence (compare-and-swap: a slot
// another invocation took for another key is probed past), and -1 means no slot was free
// within BRICK_PROBES.
int brick_probe(int c, ivec3 b, bool insert) {
    uint key = brick_key(b), base = brick_region(c), mask = brick_capacity - 1u;
    uint h = brick_hash(key);
    for (int i = 0; i < BRICK_PROBES; ++i) {
        uint s = (h + uint(i)) & mask;
        uint k = vb[base + s];
        BRICK_KEY_READ;
        if (k == key) return int(s);
        if (k == 0u) {
#ifndef VOXEL_BRICKS_READ
            if (insert) {
                k = atomicCompSwap(vb[base + s], 0u, key);
                if (k == 0u) {   // a new brick: its super-brick holds a brick now
                    uvec2 sb = brick_super_bit(c, b);
                    atomicOr(vb[sb.x], sb.y);
                    BRICK_INSERTED(c);
                }
                if (k == 0u || k == key) return int(s);
                continue;
            }
#endif
            return -1;
        }
    }
    return -1;
}

int brick_find(int c, ivec3 b) {
    return brick_probe(c, b, false);
}

// Where voxel v (cascade coordinates) lies in its brick's bits: (word offset, bit).
uvec2 brick_bit(ivec3 v) {
    ivec3 l = v & 7;
    uint i = uint(l.x + 8 * (l.y + 8 * l.z));
    return uvec2(i >> 5, i & 31u);
}

uint brick_word(int c, int slot, uint word) {
    return brick_region(c) + brick_capacity + uint(slot) * BRICK_WORDS + word;
}

// Word k of the surface bounds of a slot (BRICK_SURFACE only).
uint brick_surface_word(int c, int slot, uint k) {
    return brick_region(c) + brick_capacity * (1u + BRICK_WORDS) + uint(slot) * BRICK_SURFACE_UINTS
           + k;
}

#ifndef VOXEL_BRICKS_READ
#ifdef BRICK_SURFACE
vec3 g_store_normal = vec3(0.0);   // the storing triangle's unit normal, grid space
#endif
// brick_probe with insert, counting a store that found no slot in its cascade's overflow counter.
int brick_insert(int c, ivec3 b) {
    int slot = brick_probe(c, b, true);
    if (slot < 0) atomicAdd(vb[brick_region(brick_cascades) + uint(c)], 1u);
    return slot;
}

// Voxel v of cascade c to 1 (s > 0; its brick inserted if new) or 0 (s <= 0; an absent brick
// holds no 1 to clear).
void brick_store(int c, ivec3 v, float s) {
    int slot = s > 0.0 ? brick_insert(c, v >> 3) : brick_find(c, v >> 3);
    if (slot < 0) return;
    uvec2 at = brick_bit(v);
    uint w = brick_word(c, slot, at.x);
    if (s > 0.0) atomicOr(vb[w], 1u << at.y); else atomicAnd(vb[w], ~(1u << at.y));
#ifdef BRICK_SURFACE
    if (s > 0.0) {   // the normals' fixed-point sums (brick_surface.glsl: word 0 at the end)
        ivec3 q = ivec3(round(g_store_normal * SURFACE_NORMAL_SCALE));
        uint n = brick_surface_word(c, slot, 0u);
        atomicAdd(vb[n], uint(q.x));
        atomicAdd(vb[n + 1u], uint(q.y));
        atomicAdd(vb[n + 2u], uint(q.z));
    }
#endif
}
#endif
