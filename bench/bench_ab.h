// What tinybvh_bench_ab's two header versions (bench_ab_variant.cpp) and its driver (bench_ab.cpp)
// share: plain C types only.
#pragma once
#include <cstddef>
#include <cstdint>

enum AbLayout { AB_LAYOUT_BVH = 0, AB_LAYOUT_BVH4_CPU, AB_LAYOUT_BVH8_CPU, AB_LAYOUT_TLAS_BVH8, AB_LAYOUT_BVH_SOA };  // TLAS_BVH8: a TLAS over one identity instance of a BVH8_CPU
enum AbBuilder { AB_BUILD = 0, AB_BUILD_HQ };

/// Ray's memory layout (64 bytes: O, mask, D, instIdx, rD, hit), as both versions define it.
struct alignas( 64 ) AbRay { float bytes[16]; };

#define AB_DECLARE( ns ) \
	extern "C" void* ns##_build( const float* tris, unsigned n, int layout, int builder ); \
	extern "C" double ns##_trace( void* tree, AbRay* rays, size_t n, int anyHit, int fresh ); \
	extern "C" void ns##_free( void* tree );
AB_DECLARE( tinybvh_ab_base )
AB_DECLARE( tinybvh_ab_this )
#undef AB_DECLARE
