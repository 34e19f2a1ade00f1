// Work counters ([render] count_work; cvcts_eval/gl/work.py): 64-bit counts in a storage
// buffer, two uints a slot (low word, carry). Without COUNT_WORK every macro is empty.
//   WORK_ADD(slot, n)   adds n (a uint) to a slot: WORK_<NAME> (+ index, for name[n])
//   WORK_VAR(v)         declares a private uint count v (0); WORK_INC(v, n) adds to it,
//                       WORK_RESET(v) sets it to 0
#ifndef WORK_GLSL
#define WORK_GLSL
#ifdef COUNT_WORK
layout(std430, binding = WORK_BINDING) coherent buffer WorkCounters { uint work_counts[]; };
void work_add(int slot, uint n) {
    if (n == 0u) return;
    uint old = atomicAdd(work_counts[2 * slot], n);
    if (old > 0xFFFFFFFFu - n) atomicAdd(work_counts[2 * slot + 1], 1u);   // the low word wrapped
}
#define WORK_ADD(slot, n) work_add(slot, uint(n))
#define WORK_VAR(v) uint v = 0u
#define WORK_INC(v, n) v += uint(n)
#define WORK_RESET(v) v = 0u
#else
#define WORK_ADD(slot, n)
#define WORK_VAR(v)
#define WORK_INC(v, n)
#define WORK_RESET(v)
#endif
#endif
