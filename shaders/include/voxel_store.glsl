// A cascade's voxels as an image, in [cvcts] voxel_format: "r8" (one byte a voxel, the
// thesis's; hardware trilinear filtering reads it) or, with VOXEL_R1, "r1" (one bit a voxel, 32
// voxels along x in one uint of an R32UI image of (R / 32) x R x R texels: 8x less memory; the
// cone tracer filters it itself, include/cone_trace.glsl), or, with VOXEL_BRICKS, "bricks"
// (sparse bricks of bits in a storage buffer, include/voxel_bricks.glsl: no image at all).
//   VOXEL_IMAGE(b, name)        declares the image at binding b
//   STORE_VOXEL(name, c, v, s)  sets voxel v (ivec3) of cascade c (the image name) to 1 if s > 0,
//                               else to 0 (the "written" clear)
//   CLEAR_TEXEL(name, t)        zeroes texel t (R1: 32 voxels)
#if defined(VOXEL_BRICKS)
#include "voxel_bricks.glsl"
#define VOXEL_IMAGE(b, name) const int name = b   // no image: the name is unused
#define STORE_VOXEL(name, c, v, s) brick_store(c, v, s)
#elif defined(VOXEL_R1)
#define VOXEL_IMAGE(b, name) layout(r32ui, binding = b) coherent uniform uimage3D name
#define STORE_VOXEL(name, c, v, s) {                                                          \
        ivec3 t_ = ivec3((v).x >> 5, (v).yz);                                               \
        uint bit_ = 1u << uint((v).x & 31);                                                 \
        if ((s) > 0.0) imageAtomicOr(name, t_, bit_); else imageAtomicAnd(name, t_, ~bit_); \
    }
#define CLEAR_TEXEL(name, t) imageStore(name, t, uvec4(0u))
#define VOXEL_TEXEL_X(x) ((x) >> 5)
#else
#define VOXEL_IMAGE(b, name) layout(r8, binding = b) writeonly uniform image3D name
#define STORE_VOXEL(name, c, v, s) imageStore(name, v, vec4(s))
#define CLEAR_TEXEL(name, t) imageStore(name, t, vec4(0.0))
#define VOXEL_TEXEL_X(x) (x)
#endif
