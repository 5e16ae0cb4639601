// The one translation unit of the voxel renderer that compiles tiny_bvh.h's implementation. The
// renderer uses only the header's vector types, but every program that includes tiny_bvh.h must
// compile the implementation once: it defines the INST_IDX_BITS link check (see [layout.tlas]).
#define TINYBVH_IMPLEMENTATION
#include "tiny_bvh.h"
