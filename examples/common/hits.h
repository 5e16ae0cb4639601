// hits.h - the instance and the primitive of a TLAS hit, for either INST_IDX_BITS layout (32: the
// Intersection has an inst field; fewer: the instance sits in the top bits of prim). Header-only,
// part of tbx_common.
#pragma once

#include <cstdint>

#include "tiny_bvh.h"

namespace tbx
{

inline uint32_t HitInstance( const tinybvh::Intersection& hit )
{
#if INST_IDX_BITS == 32
	return hit.inst;
#else
	return hit.prim >> ( 32 - INST_IDX_BITS );
#endif
}

inline uint32_t HitPrimitive( const tinybvh::Intersection& hit )
{
#if INST_IDX_BITS == 32
	return hit.prim;
#else
	return hit.prim & ( ( 1u << ( 32 - INST_IDX_BITS ) ) - 1 );
#endif
}

} // namespace tbx
