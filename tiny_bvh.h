/*
tiny_bvh.h - single-header Bounding Volume Hierarchy construction and traversal, for ray tracing in
graphics, audio and physics. C++17, no dependencies beyond the standard library.

==== Quick start ====================================================================================

    #define TINYBVH_IMPLEMENTATION     // in exactly one .cpp file
    #include "tiny_bvh.h"

    tinybvh::BVH bvh;
    bvh.Build( triangles, triCount );  // triangles: 3 bvhvec4 per triangle (w unused), kept by you
    tinybvh::Ray ray( origin, direction );
    bvh.Intersect( ray );              // closest hit: ray.hit.t / u / v / prim; a miss leaves t as is
    bool blocked = bvh.IsOccluded( tinybvh::Ray( P, L, distance ) );

==== Table of contents (grep for the tag) ===========================================================

    [config]        version, configuration macros, every macro this header defines
    [math]          bvhvec2/3/4, bvhint2/3, bvhuint2, bvhdbl3, bvhaabb, bvhmat4, free functions, slices
    [memory]        malloc64 / free64, BVHContext (allocator + error callback)
    [ray]           Intersection, Ray (and IntersectionEx, RayEx for double precision)
    [layout.base]   BVHBase: what every layout shares (costs, bounds, context, last error)
    [layout.bvh]    BVH: the canonical binary BVH (32-byte node) every builder produces
    [layout.verbose] BVH_Verbose: binary BVH with parent pointers, for the optimizer and leaf ops
    [layout.mbvh]   MBVH<M>: M-wide tree collapsed from a BVH; every wide layout converts from it
    [layout.soa]    BVH_SoA: binary BVH with both child boxes in SIMD-friendly SoA form
    [layout.bvh4cpu] BVH4_CPU: 4-wide SSE traversal layout with SoA triangle leaves
    [layout.bvh8cpu] BVH8_CPU: 8-wide AVX2 traversal layout with SoA triangle leaves
    [layout.double] BVH_Double: double-precision BVH for RayEx
    [layout.gpu]    BVH_GPU, BVH4_GPU, BVH8_CWBVH: the layouts the OpenCL kernels trace
    ---- implementation (after the include guard, only with TINYBVH_IMPLEMENTATION) ----
    [impl.math]     Ray constructors
    [impl.memory]   aligned allocation, error reporting, copy/move of BVH
    [impl.parallel] the tiny fork/join helper the builders use (std::thread, joined before return)
    [build.input]   one build-input description behind every public Build overload; fragments
    [build.binned]  the shared top-down loop with its split choosers: binned SAH (Build), midpoint
                    (BuildQuick); deterministic whatever the thread count; depth bounded
    [build.avx]     BuildAVX: the binned builder with AVX2 binning
    [build.sweep]   full-sweep SAH over sorted centroids (the quality baseline)
    [build.sbvh]    BuildHQ: spatial splits (SBVH, Stich et al. 2009)
    [refit]         Refit: bottom-up bounds update
    [optimize]      BVH_Verbose, Optimize (reinsertion, Bittner et al. 2013), leaf operations
    [convert.wide]  MBVH collapse and the CPU wide layouts' converters
    [convert.gpu]   converters into the GPU layouts
    [trav.common]   ray/box slab test (robust for zero and NaN slab products), watertight triangle test
    [trav.bvh]      BVH::Intersect / IsOccluded: one templated loop for closest and any hit
    [trav.packet]   BVH::Intersect256Rays
    [trav.soa]      BVH_SoA::Intersect / IsOccluded
    [trav.double]   BVH_Double::Intersect / IsOccluded (RayEx)
    [trav.wide]     MBVH, BVH4_CPU and BVH8_CPU traversal
    [trav.gpu]      CPU reference traversal of the GPU layouts (mirrors the kernels)
    [stats]         SAHCost, EPOCost, NodeCount, LeafCount, PrimCount, Validate
    [io]            Save / Load: the versioned binary file format

==== Configuration (define before including; "ABI" = must be the same in every translation unit) ====

    C_INT            1      SAH cost of one primitive intersection (build-time only)
    C_TRAV           1      SAH cost of one traversal step (build-time only)
    BVHBINS          8      bins per axis of the binned SAH builder (implementation file only)
    TINYBVH_TOP_BINS 32     ... except in nodes of more than TINYBVH_TOP_BINS_ABOVE (64) primitives,
                            which bin this finely: there binning costs per primitive, not per bin, so
                            32 bins are nearly free and buy 1.5-5.5% SAH on the shared scenes. Set it
                            to BVHBINS to turn it off; TINYBVH_TOP_BINS_ABOVE moves the threshold.
    HQBVHBINS        8      bins of the spatial-split builder (default for BVH::hqbvhbins)
    INST_IDX_BITS    32     ABI. 32: Intersection has a separate 'inst' field. Less: the instance index
                            sits in the top INST_IDX_BITS bits of 'prim'.
    NO_DOUBLE_PRECISION_SUPPORT   no bvhdbl3 / RayEx / IntersectionEx (a custom math lib then needs no
                                  double vector type)
    NO_INDEXED_GEOMETRY           indexed Build overloads unavailable; traversal has no index branch
    NO_CUSTOM_GEOMETRY            custom-AABB Build and the intersect callbacks unavailable
    TINYBVH_USE_CUSTOM_VECTOR_TYPES  you declare bvhvec2/3/4, bvhint2/3, bvhuint2 (and bvhdbl3) in
                            namespace tinybvh before including. Required of those types: public fields
                            x, y, z (, w); constructors from components; bvhvec4(bvhvec3, w);
                            bvhvec3(bvhvec4); operator[] on bvhvec3; + - * / between vectors and with a
                            float. bvhvec3 must be exactly 12 bytes and bvhvec4 16 bytes (checked).
    TINYBVH_NO_SIMD          no SSE/AVX/NEON intrinsics anywhere; everything runs as scalar C++
    TINYBVH_IMPLEMENTATION   compile the implementation into this translation unit

    Defined by this header: TINY_BVH_VERSION_MAJOR/MINOR/SUB, TINYBVH_FILE_VERSION (on-disk format of
    Save/Load, independent of the library version), TINYBVH_MAX_DEPTH (64: no builder makes a deeper
    tree, so a 64-entry traversal stack never overflows), TINYBVH_IMPLEMENTATION_DONE (guards against
    a second copy of the implementation), the defaults of the macros above, and two internal ones that
    are undefined again at the end of the header: TINYBVH_ALIGNED, TINYBVH_SSE.

==== Behaviour on odd input (the contract the tests hold us to) ======================================

    - Zero primitives: an empty tree; every ray misses; NodeCount() == 1, LeafCount() == 0.
    - Triangles with a vertex that is NaN, infinite or beyond +-1e37 (where a sum of two coordinates
      could overflow), indexed triangles whose index is outside the slice, and custom AABBs that are
      NaN, infinite, beyond +-1e37 or inverted are left out of the tree: they are never hit and
      Validate() does not expect them. idxCount counts the primitives that are in the tree.
    - Degenerate (zero-area) triangles stay in the tree; a ray never hits them (the watertight test has
      a zero determinant for them).
    - Rays: the constructor normalises D and stores rD = 1 / D per component (IEEE: +-inf for +-0).
      Rays whose origin or direction holds a NaN or inf, or whose direction is zero, miss (Intersect
      returns 0 and leaves ray.hit untouched; IsOccluded returns false). Hits need 0 < t < ray.hit.t.
    - Rays that start exactly on a surface may report that surface at a tiny t: offset origins along
      the normal as usual.
    - Copying a BVH copies its nodes and indices (a deep copy, allocated through the copy's context,
      which is the source's); the vertex data stays borrowed from you by both. Moving transfers the
      buffers and leaves the source empty but usable.

==== Reference (one line per public call; details at the declaration) ==============================

    BVH::Build(verts, triCount) / (slice) / (verts, indices, triCount) / (slice, indices, triCount)
    BVH::Build(getAABB, count)       custom geometry; then set customIntersect / customIsOccluded
    BVH::BuildQuick(verts, triCount) midpoint splits: fastest build, lower quality
    BVH::Intersect(ray)              closest hit into ray.hit; returns the number of nodes visited
    BVH::IsOccluded(ray)             any hit with 0 < t < ray.hit.t
    BVH::SAHCost(node)  NodeCount()  LeafCount()  PrimCount(node)  Validate(&why)
    BVHBase::LastError()             the message of the last failure of this object ("" if none)
*/

#ifndef TINY_BVH_H_
#define TINY_BVH_H_

// ==== [config] =====================================================================================

#define TINY_BVH_VERSION_MAJOR 1
#define TINY_BVH_VERSION_MINOR 6
#define TINY_BVH_VERSION_SUB 2
#define TINYBVH_FILE_VERSION 1

#ifndef C_INT
#define C_INT 1
#endif
#ifndef C_TRAV
#define C_TRAV 1
#endif
#ifndef BVHBINS
#define BVHBINS 8
#endif
#ifndef HQBVHBINS
#define HQBVHBINS 8
#endif
#ifndef INST_IDX_BITS
#define INST_IDX_BITS 32
#endif
#define TINYBVH_MAX_DEPTH 64

#if INST_IDX_BITS < 1 || INST_IDX_BITS > 32
#error "INST_IDX_BITS must be between 1 and 32"
#endif
#ifndef TINYBVH_TOP_BINS
#define TINYBVH_TOP_BINS 32
#endif
#ifndef TINYBVH_TOP_BINS_ABOVE
#define TINYBVH_TOP_BINS_ABOVE 64
#endif
#if BVHBINS < 2 || BVHBINS > 64 || TINYBVH_TOP_BINS < 2 || TINYBVH_TOP_BINS > 64
#error "BVHBINS and TINYBVH_TOP_BINS must be between 2 and 64"
#endif

#include <cstdint>
#include <cstddef>
#include <cmath>
#include <string>

#if defined(_MSC_VER)
#define TINYBVH_ALIGNED(x) __declspec(align(x))
#else
#define TINYBVH_ALIGNED(x) __attribute__((aligned(x)))
#endif

namespace tinybvh {

// ==== [math] =======================================================================================
// These structs exist only so the header has no dependency; replace them with your own via
// TINYBVH_USE_CUSTOM_VECTOR_TYPES (see the manual above for what the replacements must offer).

#ifndef TINYBVH_USE_CUSTOM_VECTOR_TYPES

struct bvhvec3;
struct TINYBVH_ALIGNED(16) bvhvec4
{
	bvhvec4() = default;
	bvhvec4( const float a, const float b, const float c, const float d ) : x( a ), y( b ), z( c ), w( d ) {}
	explicit bvhvec4( const float a ) : x( a ), y( a ), z( a ), w( a ) {}
	bvhvec4( const bvhvec3& a, const float b );
	float& operator[]( const int i ) { return ( &x )[i]; }
	const float& operator[]( const int i ) const { return ( &x )[i]; }
	float x, y, z, w;
};

struct bvhvec2
{
	bvhvec2() = default;
	bvhvec2( const float a, const float b ) : x( a ), y( b ) {}
	explicit bvhvec2( const float a ) : x( a ), y( a ) {}
	explicit bvhvec2( const bvhvec4& a ) : x( a.x ), y( a.y ) {}
	float& operator[]( const int i ) { return ( &x )[i]; }
	const float& operator[]( const int i ) const { return ( &x )[i]; }
	float x, y;
};

struct bvhvec3
{
	bvhvec3() = default;
	bvhvec3( const float a, const float b, const float c ) : x( a ), y( b ), z( c ) {}
	explicit bvhvec3( const float a ) : x( a ), y( a ), z( a ) {}
	bvhvec3( const bvhvec4& a ) : x( a.x ), y( a.y ), z( a.z ) {}
	float& operator[]( const int i ) { return ( &x )[i]; }
	const float& operator[]( const int i ) const { return ( &x )[i]; }
	float x, y, z;
};
inline bvhvec4::bvhvec4( const bvhvec3& a, const float b ) : x( a.x ), y( a.y ), z( a.z ), w( b ) {}

struct bvhint2
{
	bvhint2() = default;
	bvhint2( const int32_t a, const int32_t b ) : x( a ), y( b ) {}
	explicit bvhint2( const int32_t a ) : x( a ), y( a ) {}
	int32_t& operator[]( const int i ) { return ( &x )[i]; }
	const int32_t& operator[]( const int i ) const { return ( &x )[i]; }
	int32_t x, y;
};

struct bvhint3
{
	bvhint3() = default;
	bvhint3( const int32_t a, const int32_t b, const int32_t c ) : x( a ), y( b ), z( c ) {}
	explicit bvhint3( const int32_t a ) : x( a ), y( a ), z( a ) {}
	explicit bvhint3( const bvhvec3& a ) : x( (int32_t)a.x ), y( (int32_t)a.y ), z( (int32_t)a.z ) {}
	int32_t& operator[]( const int i ) { return ( &x )[i]; }
	const int32_t& operator[]( const int i ) const { return ( &x )[i]; }
	int32_t x, y, z;
};

struct bvhuint2
{
	bvhuint2() = default;
	bvhuint2( const uint32_t a, const uint32_t b ) : x( a ), y( b ) {}
	explicit bvhuint2( const uint32_t a ) : x( a ), y( a ) {}
	uint32_t& operator[]( const int i ) { return ( &x )[i]; }
	const uint32_t& operator[]( const int i ) const { return ( &x )[i]; }
	uint32_t x, y;
};

#ifndef NO_DOUBLE_PRECISION_SUPPORT
struct bvhdbl3
{
	bvhdbl3() = default;
	bvhdbl3( const double a, const double b, const double c ) : x( a ), y( b ), z( c ) {}
	explicit bvhdbl3( const double a ) : x( a ), y( a ), z( a ) {}
	explicit bvhdbl3( const bvhvec3 a ) : x( (double)a.x ), y( (double)a.y ), z( (double)a.z ) {}
	double& operator[]( const int i ) { return ( &x )[i]; }
	const double& operator[]( const int i ) const { return ( &x )[i]; }
	double x, y, z;
};
#endif

// Arithmetic: component-wise, with vectors and with scalars (both orders for * and /).
#define TINYBVH_VEC_OPS( V, S, ... ) \
	inline V operator+( const V& a, const V& b ) { return V( __VA_ARGS__( a, b, + ) ); } \
	inline V operator-( const V& a, const V& b ) { return V( __VA_ARGS__( a, b, - ) ); } \
	inline V operator*( const V& a, const V& b ) { return V( __VA_ARGS__( a, b, * ) ); } \
	inline V operator/( const V& a, const V& b ) { return V( __VA_ARGS__( a, b, / ) ); } \
	inline V operator*( const V& a, const S b ) { return a * V( b ); } \
	inline V operator*( const S b, const V& a ) { return a * V( b ); } \
	inline V operator/( const V& a, const S b ) { return a / V( b ); } \
	inline V operator+( const V& a, const S b ) { return a + V( b ); } \
	inline V operator-( const V& a, const S b ) { return a - V( b ); } \
	inline V operator-( const V& a ) { return V( S( 0 ) ) - a; } \
	inline V& operator+=( V& a, const V& b ) { return a = a + b; } \
	inline V& operator-=( V& a, const V& b ) { return a = a - b; } \
	inline V& operator*=( V& a, const V& b ) { return a = a * b; } \
	inline V& operator*=( V& a, const S b ) { return a = a * b; } \
	inline V& operator/=( V& a, const S b ) { return a = a / b; }
#define TINYBVH_CW2( a, b, op ) a.x op b.x, a.y op b.y
#define TINYBVH_CW3( a, b, op ) a.x op b.x, a.y op b.y, a.z op b.z
#define TINYBVH_CW4( a, b, op ) a.x op b.x, a.y op b.y, a.z op b.z, a.w op b.w
TINYBVH_VEC_OPS( bvhvec2, float, TINYBVH_CW2 )
TINYBVH_VEC_OPS( bvhvec3, float, TINYBVH_CW3 )
TINYBVH_VEC_OPS( bvhvec4, float, TINYBVH_CW4 )
TINYBVH_VEC_OPS( bvhint2, int32_t, TINYBVH_CW2 )
TINYBVH_VEC_OPS( bvhint3, int32_t, TINYBVH_CW3 )
#ifndef NO_DOUBLE_PRECISION_SUPPORT
TINYBVH_VEC_OPS( bvhdbl3, double, TINYBVH_CW3 )
#endif
#undef TINYBVH_VEC_OPS
#undef TINYBVH_CW2
#undef TINYBVH_CW3
#undef TINYBVH_CW4

#endif // TINYBVH_USE_CUSTOM_VECTOR_TYPES

static_assert( sizeof( bvhvec3 ) == 12, "bvhvec3 must be exactly 12 bytes" );
static_assert( sizeof( bvhvec4 ) == 16, "bvhvec4 must be exactly 16 bytes" );

// Free functions; written against the fields only, so they also serve custom vector types.
inline float tinybvh_min( const float a, const float b ) { return a < b ? a : b; }
inline float tinybvh_max( const float a, const float b ) { return a > b ? a : b; }
inline bvhvec3 tinybvh_min( const bvhvec3& a, const bvhvec3& b ) { return bvhvec3( tinybvh_min( a.x, b.x ), tinybvh_min( a.y, b.y ), tinybvh_min( a.z, b.z ) ); }
inline bvhvec3 tinybvh_max( const bvhvec3& a, const bvhvec3& b ) { return bvhvec3( tinybvh_max( a.x, b.x ), tinybvh_max( a.y, b.y ), tinybvh_max( a.z, b.z ) ); }
inline float tinybvh_dot( const bvhvec3& a, const bvhvec3& b ) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline float tinybvh_dot( const bvhvec4& a, const bvhvec4& b ) { return a.x * b.x + a.y * b.y + a.z * b.z + a.w * b.w; }
inline bvhvec3 tinybvh_cross( const bvhvec3& a, const bvhvec3& b )
{
	return bvhvec3( a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x );
}
inline float tinybvh_length( const bvhvec3& a ) { return std::sqrt( tinybvh_dot( a, a ) ); }
/// Unit-length copy of a; a zero vector gives NaN components (rays built from it always miss).
inline bvhvec3 tinybvh_normalize( const bvhvec3& a )
{
	const float r = 1.0f / tinybvh_length( a );
	return bvhvec3( a.x * r, a.y * r, a.z * r );
}
inline float tinybvh_half_area( const bvhvec3& extent ) { return extent.x * extent.y + extent.y * extent.z + extent.z * extent.x; }
#ifndef NO_DOUBLE_PRECISION_SUPPORT
inline double tinybvh_dot( const bvhdbl3& a, const bvhdbl3& b ) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline bvhdbl3 tinybvh_cross( const bvhdbl3& a, const bvhdbl3& b )
{
	return bvhdbl3( a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x );
}
inline double tinybvh_length( const bvhdbl3& a ) { return std::sqrt( tinybvh_dot( a, a ) ); }
inline bvhdbl3 tinybvh_normalize( const bvhdbl3& a )
{
	const double r = 1.0 / tinybvh_length( a );
	return bvhdbl3( a.x * r, a.y * r, a.z * r );
}
#endif

/// Axis-aligned box; the padding words keep it 32 bytes, like a BVH node.
struct bvhaabb
{
	bvhvec3 minBounds; uint32_t dummy1;
	bvhvec3 maxBounds; uint32_t dummy2;
};

/// 4x4 matrix, 16 floats, row-major: cell [r*4+c]; translation in cells 3, 7, 11. Identity by default.
struct bvhmat4
{
	float cell[16] = { 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1 };
	float& operator[]( const int i ) { return cell[i]; }
	const float& operator[]( const int i ) const { return cell[i]; }
};
/// M * (v, 1): rotation/scale plus translation.
inline bvhvec3 tinybvh_transform_point( const bvhvec3& v, const bvhmat4& m )
{
	const float* c = m.cell;
	const float w = c[12] * v.x + c[13] * v.y + c[14] * v.z + c[15];
	const bvhvec3 p( c[0] * v.x + c[1] * v.y + c[2] * v.z + c[3], c[4] * v.x + c[5] * v.y + c[6] * v.z + c[7],
		c[8] * v.x + c[9] * v.y + c[10] * v.z + c[11] );
	return w == 1.0f ? p : bvhvec3( p.x / w, p.y / w, p.z / w );
}
/// M * (v, 0): rotation/scale only.
inline bvhvec3 tinybvh_transform_vector( const bvhvec3& v, const bvhmat4& m )
{
	const float* c = m.cell;
	return bvhvec3( c[0] * v.x + c[1] * v.y + c[2] * v.z, c[4] * v.x + c[5] * v.y + c[6] * v.z,
		c[8] * v.x + c[9] * v.y + c[10] * v.z );
}

/// A strided view of vertex positions: count vertices, stride bytes apart (x, y, z at the start of
/// each). Only the first 12 bytes of every vertex are read.
struct bvhvec4slice
{
	bvhvec4slice() = default;
	bvhvec4slice( const bvhvec4* first, uint32_t vertexCount, uint32_t strideBytes = sizeof( bvhvec4 ) )
		: data( (const int8_t*)first ), count( vertexCount ), stride( strideBytes ) {}
	operator bool() const { return data != nullptr; }
	const bvhvec4& operator[]( size_t i ) const { return *(const bvhvec4*)( data + stride * i ); }
	const int8_t* data = nullptr;
	uint32_t count = 0, stride = 0;
};

// ==== [memory] =====================================================================================

/// Allocates size bytes aligned to 64 (a cache line); nullptr on failure. userdata is unused.
void* malloc64( size_t size, void* userdata = nullptr );
/// Frees what malloc64 returned; nullptr is ignored.
void free64( void* ptr, void* userdata = nullptr );

/// How a layout allocates and reports. The library allocates only through malloc/free (the
/// pointers returned must be 64-byte aligned); onError, when set, is called with every failure message
/// (the same text LastError() returns afterwards). userdata is passed to all three.
struct BVHContext
{
	void* ( *malloc )( size_t size, void* userdata ) = malloc64;
	void ( *free )( void* ptr, void* userdata ) = free64;
	void* userdata = nullptr;
	void ( *onError )( const char* message, void* userdata ) = nullptr;
};

// ==== [ray] ========================================================================================

/// Result of a ray query. With INST_IDX_BITS == 32 the instance has its own field; otherwise it is
/// packed in the top INST_IDX_BITS bits of prim.
struct Intersection
{
#if INST_IDX_BITS == 32
	uint32_t inst = 0;
#endif
	float t = 1e30f, u = 0, v = 0;  // distance along D; barycentrics: P = v0 + u (v1 - v0) + v (v2 - v0)
	uint32_t prim = 0;              // index of the primitive as given to Build
};

/// A ray: origin O, unit direction D, rD = 1 / D (IEEE, +-inf for +-0 components), a mask that
/// instances test (mask & instance.mask), and the hit record. 64 bytes, 64-byte aligned.
struct TINYBVH_ALIGNED( 64 ) Ray
{
	Ray() = default;
	/// Normalises direction; the hit starts at t (the maximum distance of the query).
	Ray( bvhvec3 origin, bvhvec3 direction, float t = 1e30f, uint32_t rayMask = 0xFFFF );
	bvhvec3 O = bvhvec3( 0, 0, 0 ); uint32_t mask = 0xFFFF;
	bvhvec3 D = bvhvec3( 0, 0, 1 ); uint32_t instIdx = 0;  // instIdx: set by the TLAS while in a BLAS
	bvhvec3 rD = bvhvec3( 1e30f, 1e30f, 1 );
	Intersection hit;                                      // 16 or 20 bytes: the ray stays 64
};
static_assert( sizeof( Ray ) == 64, "Ray must stay 64 bytes" );

#ifndef NO_DOUBLE_PRECISION_SUPPORT
/// Double-precision hit record, for BVH_Double.
struct IntersectionEx
{
	double t = 1e300, u = 0, v = 0;
	uint64_t inst = 0, prim = 0;
};
/// Double-precision ray, for BVH_Double.
struct RayEx
{
	RayEx() = default;
	RayEx( bvhdbl3 origin, bvhdbl3 direction, double tmax = 1e300, uint32_t rayMask = 0xFFFF );
	bvhdbl3 O = bvhdbl3( 0, 0, 0 ), D = bvhdbl3( 0, 0, 1 ), rD = bvhdbl3( 1e300, 1e300, 1 );
	uint64_t instIdx = 0;
	uint32_t mask = 0xFFFF;
	IntersectionEx hit;
};
#endif

// ==== [layout.base] ================================================================================

/// What every layout shares: SAH costs, root bounds, counts, the allocator context and the last error.
class BVHBase
{
public:
	/// Fixed numbers: they are written into Save files.
	enum BVHLayout
	{
		LAYOUT_UNDEFINED = 0, LAYOUT_BVH = 1, LAYOUT_BVH_VERBOSE = 2, LAYOUT_BVH_DOUBLE = 3, LAYOUT_BVH_SOA = 4,
		LAYOUT_MBVH = 5, LAYOUT_BVH4_CPU = 6, LAYOUT_BVH8_CPU = 7, LAYOUT_BVH_GPU = 8, LAYOUT_BVH4_GPU = 9,
		LAYOUT_CWBVH = 10
	};
	BVHBase( BVHContext ctx = {} ) : context( ctx ) { lastError[0] = 0; }
	/// The message of the most recent failure of this object, "" if there was none.
	const char* LastError() const { return lastError; }
	float c_trav = C_TRAV, c_int = C_INT;    // SAH costs the builders use (defaults from the macros)
	bvhvec3 aabbMin = bvhvec3( 1e30f, 1e30f, 1e30f ), aabbMax = bvhvec3( -1e30f, -1e30f, -1e30f );  // root bounds
	uint32_t triCount = 0;                   // primitives given to Build
	uint32_t idxCount = 0;                   // primitive references in the tree (see odd input)
	uint32_t buildThreads = 0;               // threads a build may use; 0: all hardware threads
	BVHLayout layout = LAYOUT_UNDEFINED;
	BVHContext context;
protected:
	void* Allocate( size_t bytes );          // through context; reports on failure
	void Free( void* ptr ) const;
	void Fail( const char* message ) const;  // sets lastError and calls context.onError
	mutable char lastError[160];
};

// ==== [layout.bvh] =================================================================================

namespace detail { struct Builder; }  // the build machinery ([build.binned]); reads BVH's internals

/// The canonical binary BVH: every builder produces it, every other layout converts from it.
/// Nodes: root at index 0; the two children of an interior node sit side by side at leftFirst and
/// leftFirst + 1, and node 1 is left unused so every sibling pair shares one 64-byte cache line.
class BVH : public BVHBase
{
public:
	/// 32 bytes: interior when triCount == 0 (children at leftFirst, leftFirst + 1), else a leaf over
	/// primIdx[leftFirst .. leftFirst + triCount).
	struct BVHNode
	{
		bvhvec3 aabbMin; uint32_t leftFirst;
		bvhvec3 aabbMax; uint32_t triCount;
		bool isLeaf() const { return triCount > 0; }
	};
	/// A primitive's box during construction (32 bytes; kept for refits and rebuilds).
	struct Fragment
	{
		bvhvec3 bmin; uint32_t primIdx;
		bvhvec3 bmax; uint32_t clipped = 0;
	};
	BVH( BVHContext ctx = {} ) : BVHBase( ctx ) { layout = LAYOUT_BVH; }
	BVH( const BVH& other );                 // deep copy of nodes and indices; vertices stay borrowed
	BVH( BVH&& other ) noexcept;             // takes the buffers; other is left empty and usable
	BVH& operator=( const BVH& other );
	BVH& operator=( BVH&& other ) noexcept;
	~BVH();

	/// Binned SAH build (BVHBINS bins per axis), multithreaded above ~20k primitives; the same tree
	/// for every thread count. Vertices: 3 per triangle (or indexed: 3 indices per triangle), borrowed
	/// until the next Build; call again after moving vertices to rebuild (buffers are reused).
	void Build( const bvhvec4* vertices, uint32_t primCount );
	void Build( const bvhvec4slice& vertices );
#ifndef NO_INDEXED_GEOMETRY
	void Build( const bvhvec4* vertices, const uint32_t* indices, uint32_t primCount );
	void Build( const bvhvec4slice& vertices, const uint32_t* indices, uint32_t primCount );
#endif
#ifndef NO_CUSTOM_GEOMETRY
	/// Custom geometry: getAABB(i, bmin, bmax) gives the box of primitive i; set customIntersect and
	/// customIsOccluded before tracing. customIntersect(ray, i) must, for a hit at 0 < t < ray.hit.t,
	/// write ray.hit (t, u, v, prim) itself and return true; customIsOccluded(ray, i) returns whether
	/// primitive i blocks the ray before ray.hit.t. Without the callbacks every ray misses.
	void Build( void ( *getAABB )( const unsigned i, bvhvec3& bmin, bvhvec3& bmax ), uint32_t primCount );
#endif
	/// Midpoint splits on the longest centroid axis: the fastest build, for short-lived trees.
	void BuildQuick( const bvhvec4* vertices, uint32_t primCount );
	void BuildQuick( const bvhvec4slice& vertices );

	/// Closest hit: updates ray.hit when a primitive is hit at 0 < t < ray.hit.t. Returns the number
	/// of nodes visited (a traversal cost figure). Thread-safe: many threads may trace one BVH.
	int32_t Intersect( Ray& ray ) const;
	/// True if any primitive is hit at 0 < t < ray.hit.t.
	bool IsOccluded( const Ray& ray ) const;
	/// 256 rays sharing one origin, ordered as 4x4 pixels of 4x4 samples: ray (py*4+px)*16 + sy*4+sx.
	/// Same hits as 256 Intersect calls ([trav.packet]).
	void Intersect256Rays( Ray* first ) const;

	/// SAH cost of the subtree at nodeIdx: c_trav per interior node and c_int per primitive, each
	/// weighted by its node's surface area divided by the area of nodeIdx (the root for nodeIdx 0).
	float SAHCost( uint32_t nodeIdx = 0 ) const;
	int32_t NodeCount() const;               // nodes reachable from the root (leaves included)
	int32_t LeafCount() const;               // non-empty leaves
	int32_t PrimCount( uint32_t nodeIdx = 0 ) const;  // primitive references below node
	/// Checks the tree: every primitive in the tree referenced exactly once, child boxes inside their
	/// parent, leaf boxes around their triangles, depth <= TINYBVH_MAX_DEPTH. False with a reason.
	bool Validate( std::string* reason = nullptr ) const;

	// Data that users read. Owned by the BVH except verts / vertIdx (yours, borrowed).
	bvhvec4slice verts;                      // triangle vertices (empty for custom geometry)
	const uint32_t* vertIdx = nullptr;       // 3 per triangle when indexed, else nullptr
	BVHNode* bvhNode = nullptr;              // the nodes; root at 0
	uint32_t* primIdx = nullptr;             // primitive indices, referenced by leaves
	Fragment* fragment = nullptr;            // per-primitive boxes from the last build
	uint32_t usedNodes = 0;                  // node slots in use (node 1 counts; see above)
	uint32_t allocatedNodes = 0;
	uint32_t hqbvhbins = HQBVHBINS;          // bins for BuildHQ
	bool (*customIntersect)( Ray&, const unsigned ) = nullptr;
	bool (*customIsOccluded)( const Ray&, const unsigned ) = nullptr;
	void ( *customGetAABB )( const unsigned, bvhvec3&, bvhvec3& ) = nullptr;

private:
	friend struct detail::Builder;
	uint32_t allocatedPrims = 0;             // capacity of primIdx / fragment
	BVHNode* scratchNode = nullptr;          // build-time node slots (2 per primitive); freed after the build
	void Release();
	void CopyFrom( const BVH& other );
	void CopySettings( const BVH& other );
	bool Reserve( uint32_t prims );
};

// ==== [layout.verbose] =============================================================================

// ==== [layout.mbvh] ================================================================================

// ==== [layout.soa] =================================================================================

// ==== [layout.bvh4cpu] =============================================================================

// ==== [layout.bvh8cpu] =============================================================================

// ==== [layout.double] ==============================================================================

// ==== [layout.gpu] =================================================================================

} // namespace tinybvh

#endif // TINY_BVH_H_

// ==== implementation ===============================================================================
// Everything below is compiled only in the one translation unit that defines TINYBVH_IMPLEMENTATION.

#if defined( TINYBVH_IMPLEMENTATION ) && !defined( TINYBVH_IMPLEMENTATION_DONE )
#define TINYBVH_IMPLEMENTATION_DONE

#include <cstdlib>
#include <cstring>
#include <cstdio>
#include <atomic>
#include <thread>
#include <mutex>
#include <condition_variable>
#include <algorithm>
#include <limits>

#if !defined( TINYBVH_NO_SIMD ) && ( defined( __SSE2__ ) || defined( _M_X64 ) || ( defined( _M_IX86_FP ) && _M_IX86_FP >= 2 ) )
#define TINYBVH_SSE 1
#include <immintrin.h>
#else
#define TINYBVH_SSE 0
#endif
#if defined( _MSC_VER )
#include <malloc.h>
#endif

namespace tinybvh {

// ==== [impl.math] ==================================================================================

Ray::Ray( bvhvec3 origin, bvhvec3 direction, float t, uint32_t rayMask )
{
	O = origin, mask = rayMask;
	D = tinybvh_normalize( direction );
	// True IEEE reciprocals: a zero component gives +-inf, which the slab test handles ([trav.common]).
	rD = bvhvec3( 1.0f / D.x, 1.0f / D.y, 1.0f / D.z );
	hit.t = t;
}

#ifndef NO_DOUBLE_PRECISION_SUPPORT
RayEx::RayEx( bvhdbl3 origin, bvhdbl3 direction, double tmax, uint32_t rayMask )
{
	O = origin, mask = rayMask;
	D = tinybvh_normalize( direction );
	rD = bvhdbl3( 1.0 / D.x, 1.0 / D.y, 1.0 / D.z );
	hit.t = tmax;
}
#endif

// ==== [impl.memory] ================================================================================

void* malloc64( size_t size, void* )
{
	if (size == 0) size = 64;
	size = ( size + 63 ) & ~(size_t)63;  // aligned_alloc wants a multiple of the alignment
#if defined( _MSC_VER )
	return _aligned_malloc( size, 64 );
#else
	return aligned_alloc( 64, size );
#endif
}

void free64( void* ptr, void* )
{
#if defined( _MSC_VER )
	_aligned_free( ptr );
#else
	free( ptr );
#endif
}

void* BVHBase::Allocate( size_t bytes )
{
	void* p = context.malloc ? context.malloc( bytes, context.userdata ) : nullptr;
	if (!p)
	{
		char msg[96];
		snprintf( msg, sizeof( msg ), "out of memory: allocating %zu bytes failed", bytes );
		Fail( msg );
	}
	return p;
}

void BVHBase::Free( void* ptr ) const
{
	if (ptr && context.free) context.free( ptr, context.userdata );
}

void BVHBase::Fail( const char* message ) const
{
	snprintf( lastError, sizeof( lastError ), "%s", message );
	if (context.onError) context.onError( lastError, context.userdata );
}

void BVH::Release()
{
	Free( bvhNode ), Free( primIdx ), Free( fragment ), Free( scratchNode );
	bvhNode = nullptr, primIdx = nullptr, fragment = nullptr, scratchNode = nullptr;
	allocatedNodes = allocatedPrims = usedNodes = idxCount = triCount = 0;
}

BVH::~BVH() { Release(); }

// Buffers for 'prims' primitives: primIdx and fragments (n), nodes (2n: the builder's slot scheme,
// [build.binned], needs 2 per primitive). Reuses what is there when it is large enough.
bool BVH::Reserve( uint32_t prims )
{
	if (prims < 1) prims = 1;
	if (prims <= allocatedPrims && bvhNode && primIdx && fragment) return true;
	Release();
	const size_t nodes = 2 * (size_t)prims, bytes = nodes * sizeof( BVHNode ) + prims * ( sizeof( uint32_t ) + sizeof( Fragment ) );
	auto get = [this]( size_t n ) { return context.malloc ? context.malloc( n, context.userdata ) : nullptr; };
	bvhNode = (BVHNode*)get( nodes * sizeof( BVHNode ) );
	primIdx = (uint32_t*)get( prims * sizeof( uint32_t ) );
	fragment = (Fragment*)get( prims * sizeof( Fragment ) );
	if (!bvhNode || !primIdx || !fragment)
	{
		Release();
		char msg[96];
		snprintf( msg, sizeof( msg ), "out of memory: allocating %zu bytes for %u primitives failed", bytes, prims );
		Fail( msg );
		return false;
	}
	allocatedPrims = prims, allocatedNodes = (uint32_t)nodes;
	return true;
}

// What copy and move share: the base's scalars and context, the borrowed input, the callbacks.
void BVH::CopySettings( const BVH& other )
{
	BVHBase::operator=( other );
	verts = other.verts, vertIdx = other.vertIdx, hqbvhbins = other.hqbvhbins;
	customIntersect = other.customIntersect, customIsOccluded = other.customIsOccluded;
	customGetAABB = other.customGetAABB;
}

void BVH::CopyFrom( const BVH& other )
{
	CopySettings( other );  // first: it brings the context, so the copy allocates where the source did
	if (!other.bvhNode) return;
	const uint32_t prims = other.allocatedPrims, keepTris = other.triCount, keepIdx = other.idxCount;
	if (!Reserve( prims )) return;
	triCount = keepTris, idxCount = keepIdx, usedNodes = other.usedNodes;
	memcpy( bvhNode, other.bvhNode, (size_t)( usedNodes > 0 ? usedNodes : 1 ) * sizeof( BVHNode ) );
	memcpy( primIdx, other.primIdx, (size_t)idxCount * sizeof( uint32_t ) );
	memcpy( fragment, other.fragment, (size_t)triCount * sizeof( Fragment ) );
}

BVH::BVH( const BVH& other ) : BVHBase( other.context ) { CopyFrom( other ); }

BVH& BVH::operator=( const BVH& other )
{
	if (this != &other) Release(), CopyFrom( other );
	return *this;
}

BVH::BVH( BVH&& other ) noexcept : BVHBase( other.context ) { *this = static_cast<BVH&&>( other ); }

BVH& BVH::operator=( BVH&& other ) noexcept
{
	if (this == &other) return *this;
	Release();
	CopySettings( other );
	bvhNode = other.bvhNode, primIdx = other.primIdx, fragment = other.fragment;
	scratchNode = other.scratchNode, usedNodes = other.usedNodes;
	allocatedNodes = other.allocatedNodes, allocatedPrims = other.allocatedPrims;
	other.bvhNode = nullptr, other.primIdx = nullptr, other.fragment = nullptr, other.scratchNode = nullptr;
	other.allocatedNodes = other.allocatedPrims = other.usedNodes = other.idxCount = other.triCount = 0;
	return *this;
}

namespace detail {

// ==== [impl.parallel] ==============================================================================
// Fork/join on plain std::threads: every thread started here is joined before the call returns, so
// no build leaves a thread behind. If a thread cannot be started, its share runs on the caller.

inline uint32_t BuildThreads( uint32_t requested, uint32_t work )
{
	if (work < 20000) return 1;  // below this, starting threads costs more than it saves
	uint32_t n = requested ? requested : std::thread::hardware_concurrency();
	return n < 1 ? 1 : ( n > 64 ? 64 : n );
}

template <class F> void Fork( uint32_t threads, F&& job )  // job( threadIndex ), indices 0..threads-1
{
	if (threads <= 1) { job( 0u ); return; }
	std::thread pool[64];
	bool started[64] = {};
	for (uint32_t i = 1; i < threads; i++)
	{
#if defined( __cpp_exceptions ) || defined( _CPPUNWIND )
		try { pool[i] = std::thread( [&job, i]() { job( i ); } ); started[i] = true; }
		catch (...) { started[i] = false; }
#else
		pool[i] = std::thread( [&job, i]() { job( i ); } ), started[i] = true;
#endif
	}
	job( 0u );
	for (uint32_t i = 1; i < threads; i++) if (started[i]) pool[i].join(); else job( i );
}

// ==== [build.input] ================================================================================
// Every public Build overload describes its input here and calls one helper; the builders only ever
// see fragments (a box per primitive).

// 4-wide float helpers: SSE where available, plain C++ otherwise, same results bit for bit.
#if TINYBVH_SSE
typedef __m128 f4;
inline f4 f4_load( const float* p ) { return _mm_loadu_ps( p ); }
// x, y, z of p; w zeroed. Fragments and nodes keep integers in w: as floats those are often denormal,
// and arithmetic on denormals is very slow on x86.
inline f4 f4_load3( const float* p ) { return _mm_and_ps( _mm_loadu_ps( p ), _mm_castsi128_ps( _mm_setr_epi32( -1, -1, -1, 0 ) ) ); }
inline f4 f4_set( float a ) { return _mm_set1_ps( a ); }
inline f4 f4_load4( float a, float b, float c, float d ) { return _mm_setr_ps( a, b, c, d ); }
inline f4 f4_min( f4 a, f4 b ) { return _mm_min_ps( a, b ); }
inline f4 f4_max( f4 a, f4 b ) { return _mm_max_ps( a, b ); }
inline f4 f4_add( f4 a, f4 b ) { return _mm_add_ps( a, b ); }
inline f4 f4_sub( f4 a, f4 b ) { return _mm_sub_ps( a, b ); }
inline f4 f4_mul( f4 a, f4 b ) { return _mm_mul_ps( a, b ); }
inline void f4_store( float* p, f4 a ) { _mm_storeu_ps( p, a ); }
#else
struct f4 { float v[4]; };
inline f4 f4_load( const float* p ) { return f4{ { p[0], p[1], p[2], p[3] } }; }
inline f4 f4_load3( const float* p ) { return f4{ { p[0], p[1], p[2], 0 } }; }
inline f4 f4_set( float a ) { return f4{ { a, a, a, a } }; }
inline f4 f4_load4( float a, float b, float c, float d ) { return f4{ { a, b, c, d } }; }
#define TINYBVH_F4_OP( name, expr ) \
	inline f4 name( f4 a, f4 b ) { f4 r; for (int i = 0; i < 4; i++) { const float x = a.v[i], y = b.v[i]; r.v[i] = expr; } return r; }
TINYBVH_F4_OP( f4_min, y < x ? y : x )  // same NaN/tie behaviour as _mm_min_ps( a, b )
TINYBVH_F4_OP( f4_max, y > x ? y : x )
TINYBVH_F4_OP( f4_add, x + y )
TINYBVH_F4_OP( f4_sub, x - y )
TINYBVH_F4_OP( f4_mul, x * y )
#undef TINYBVH_F4_OP
inline void f4_store( float* p, f4 a ) { for (int i = 0; i < 4; i++) p[i] = a.v[i]; }
#endif

// A box in f4 form, plus the bounds of the 'centroid sums' (bmin + bmax) of what it holds. Builders
// bin on bmin + bmax rather than on the centroid: an add, a subtract and a multiply in that order can
// never be fused into an FMA by the compiler, so binning and partitioning agree bit for bit.
struct Box4
{
	f4 bmin = f4_set( 1e30f ), bmax = f4_set( -1e30f );
	void Grow( f4 lo, f4 hi ) { bmin = f4_min( bmin, lo ), bmax = f4_max( bmax, hi ); }
	void Grow( const Box4& b ) { Grow( b.bmin, b.bmax ); }
	bvhvec3 Min() const { float t[4]; f4_store( t, bmin ); return bvhvec3( t[0], t[1], t[2] ); }
	float RelativeHalfArea( f4 inv ) const  // half area of the box scaled by inv (see SplitBinned)
	{
		float e[4];
		f4_store( e, f4_mul( f4_sub( bmax, bmin ), inv ) );
		return e[0] * e[1] + e[1] * e[2] + e[2] * e[0];
	}
	bvhvec3 Max() const { float t[4]; f4_store( t, bmax ); return bvhvec3( t[0], t[1], t[2] ); }
};

inline float RelativeHalfArea( const bvhvec3& bmin, const bvhvec3& bmax, f4 inv )
{
	Box4 b;
	b.bmin = f4_load4( bmin.x, bmin.y, bmin.z, 0 ), b.bmax = f4_load4( bmax.x, bmax.y, bmax.z, 0 );
	return b.RelativeHalfArea( inv );
}

// Half surface area in double: coordinates up to 1e37 give areas far beyond float's range.
inline double HalfArea( const bvhvec3& bmin, const bvhvec3& bmax )
{
	const double ex = (double)bmax.x - bmin.x, ey = (double)bmax.y - bmin.y, ez = (double)bmax.z - bmin.z;
	if (!( ex >= 0 && ey >= 0 && ez >= 0 )) return 0;  // empty box
	return ex * ey + ey * ez + ez * ex;
}

// Vertices we accept: finite, and small enough that sums of two coordinates stay finite.
inline bool UsableCoord( const float v ) { return v == v && v <= 1e37f && v >= -1e37f; }
inline bool UsableVertex( const bvhvec4& v ) { return UsableCoord( v.x ) && UsableCoord( v.y ) && UsableCoord( v.z ); }

struct BuildInput
{
	bvhvec4slice verts;
	const uint32_t* indices = nullptr;
	void ( *getAABB )( const unsigned, bvhvec3&, bvhvec3& ) = nullptr;
	uint32_t primCount = 0;
};

// Box of primitive i, or false when it must stay out of the tree (see "odd input" at the top).
inline bool PrimitiveBox( const BuildInput& in, uint32_t i, bvhvec3& bmin, bvhvec3& bmax )
{
	if (in.getAABB)
	{
		in.getAABB( i, bmin, bmax );
		return UsableCoord( bmin.x ) && UsableCoord( bmin.y ) && UsableCoord( bmin.z ) && UsableCoord( bmax.x ) &&
			UsableCoord( bmax.y ) && UsableCoord( bmax.z ) && bmin.x <= bmax.x && bmin.y <= bmax.y && bmin.z <= bmax.z;
	}
	uint32_t i0 = i * 3, i1 = i0 + 1, i2 = i0 + 2;
	if (in.indices)
	{
		i0 = in.indices[i0], i1 = in.indices[i1], i2 = in.indices[i2];
		if (i0 >= in.verts.count || i1 >= in.verts.count || i2 >= in.verts.count) return false;
	}
	const bvhvec4 &v0 = in.verts[i0], &v1 = in.verts[i1], &v2 = in.verts[i2];
	if (!UsableVertex( v0 ) || !UsableVertex( v1 ) || !UsableVertex( v2 )) return false;
	bmin = tinybvh_min( tinybvh_min( bvhvec3( v0 ), bvhvec3( v1 ) ), bvhvec3( v2 ) );
	bmax = tinybvh_max( tinybvh_max( bvhvec3( v0 ), bvhvec3( v1 ) ), bvhvec3( v2 ) );
	return true;
}

// ==== [build.binned] ===============================================================================
// One top-down loop for every builder; a builder differs only in how it picks a split (SplitBinned:
// binned SAH, Wald 2007; SplitMidpoint: BuildQuick).
//
// Determinism: a split depends only on the primitives of its node, and node slots are fixed by
// the primitive range rather than by the order of work: the children of a node whose range
// [first, first + count) splits at s = first + leftCount go to slots 2s and 2s + 1 (distinct for
// every interior node, all in [2, 2n)). Threads therefore build disjoint subtrees into one scratch
// array without coordination, and a final depth-first pass packs the nodes into bvhNode without
// holes. The result is the same tree for every thread count.
//
// Depth: beyond depth 32 a node that the SAH wants split is split at its object median instead,
// which halves the count per level; no tree gets deeper than TINYBVH_MAX_DEPTH = 64.

struct Task
{
	uint32_t node, first, count, depth;
	Box4 cent;  // bounds of the centroid sums of the node's primitives
};

struct Split
{
	int axis = -1;        // -1: make a leaf
	uint32_t bin = 0;     // primitives whose bin on 'axis' is below this go left
	uint32_t bins = 2;    // bins on that axis
	float smin = 0, scale = 0;
	bool median = false;  // split at the object median instead (depth limit)
};

inline int LongestAxis( const Box4& b )
{
	const bvhvec3 ext = b.Max() - b.Min();
	return ext.x >= ext.y && ext.x >= ext.z ? 0 : ( ext.y >= ext.z ? 1 : 2 );
}

inline uint32_t BinOf( float s, float smin, float scale, uint32_t bins )
{
	const uint32_t b = (uint32_t)( ( s - smin ) * scale );
	return b < bins - 1 ? b : bins - 1;
}

struct Builder
{
	BVH& bvh;
	BVH::Fragment* frag;
	uint32_t* idx;
	BVH::BVHNode* slot;   // scratch: 2 slots per primitive
	uint32_t threads;
	bool quick;           // BuildQuick: midpoint splits
	float ctrav, cint;

		// Per-axis scale that maps centroid sums to [0, bins); 0 for an axis without extent.
	static void AxisScales( const Box4& cent, uint32_t bins, float smin[3], float scale[3] )
	{
		const bvhvec3 lo = cent.Min(), hi = cent.Max();
		for (int a = 0; a < 3; a++)
		{
			const float extent = hi[a] - lo[a], s = (float)bins / extent;
			smin[a] = lo[a], scale[a] = ( extent > 0 && std::isfinite( s ) ) ? s * 0.99999f : 0;
		}
	}

	template <uint32_t BINS> struct Bins
	{
		Box4 box[3][BINS];
		uint32_t count[3][BINS] = {};
	};

	template <uint32_t BINS> void BinRange( uint32_t first, uint32_t count, const float smin[3], const float scale[3], Bins<BINS>& out ) const
	{
		// All three axes at once; an axis without extent (scale 0) bins everything to 0 and is skipped
		// by the sweep. Same arithmetic as BinOf, so Partition agrees.
		const f4 vmin = f4_load4( smin[0], smin[1], smin[2], 0 ), vscale = f4_load4( scale[0], scale[1], scale[2], 0 );
		for (uint32_t i = first; i < first + count; i++)
		{
			const float* f = &frag[idx[i]].bmin.x;
			const f4 lo = f4_load3( f ), hi = f4_load3( f + 4 );
			float pos[4];
			f4_store( pos, f4_mul( f4_sub( f4_add( lo, hi ), vmin ), vscale ) );
			for (int a = 0; a < 3; a++)
			{
				const uint32_t b = std::min( (uint32_t)pos[a], BINS - 1 );
				out.box[a][b].Grow( lo, hi ), out.count[a][b]++;
			}
		}
	}

	// Binned SAH with BINS bins per axis (a template argument, so the sweeps unroll). Costs are
	// compared without dividing by the node's area, so zero-area nodes are fine.
	template <uint32_t BINS> Split SplitBinned( const Task& t, const BVH::BVHNode& node, bool mayFork ) const
	{
		Split best;
		best.bins = BINS;
		float smin[3], scale[3];
		AxisScales( t.cent, BINS, smin, scale );
		Bins<BINS> bins;
		const uint32_t forkThreads = ( mayFork && t.count >= 65536 && threads > 1 ) ? threads : 1;
		if (forkThreads == 1) BinRange( t.first, t.count, smin, scale, bins );
		else
		{
			Bins<BINS> part[64];
			Fork( forkThreads, [&]( uint32_t ti ) {
				const uint64_t a = (uint64_t)t.count * ti / forkThreads, b = (uint64_t)t.count * ( ti + 1 ) / forkThreads;
				BinRange( t.first + (uint32_t)a, (uint32_t)( b - a ), smin, scale, part[ti] );
			} );
			for (uint32_t ti = 0; ti < forkThreads; ti++) for (int a = 0; a < 3; a++) for (uint32_t b = 0; b < BINS; b++)
				bins.box[a][b].Grow( part[ti].box[a][b] ), bins.count[a][b] += part[ti].count[a][b];
		}
		// Areas in float, of extents divided by the node's largest extent: no overflow at 1e37, and
		// the cost ranking is unchanged by the common scale.
		const bvhvec3 ext = node.aabbMax - node.aabbMin;
		const float maxExt = std::max( std::max( ext.x, ext.y ), ext.z );
		if (!( maxExt > 0 )) return best;  // all primitives at one point: a leaf
		const f4 inv = f4_set( 1.0f / maxExt );
		const float area = RelativeHalfArea( node.aabbMin, node.aabbMax, inv );
		float bestCost = cint * (float)t.count * area;  // cost of a leaf
		for (int a = 0; a < 3; a++) if (scale[a] > 0)
		{
			float leftArea[BINS];
			uint32_t leftCount[BINS];
			Box4 acc;
			uint32_t n = 0;
			for (uint32_t b = 0; b < BINS - 1; b++)
			{
				acc.Grow( bins.box[a][b] ), n += bins.count[a][b];
				leftArea[b] = n ? acc.RelativeHalfArea( inv ) : 0, leftCount[b] = n;
			}
			acc = Box4(), n = 0;
			for (uint32_t b = BINS - 1; b > 0; b--)
			{
				acc.Grow( bins.box[a][b] ), n += bins.count[a][b];
				if (n == 0 || leftCount[b - 1] == 0) continue;
				const float cost = ctrav * area + cint * ( leftArea[b - 1] * (float)leftCount[b - 1] + acc.RelativeHalfArea( inv ) * (float)n );
				if (cost < bestCost) bestCost = cost, best.axis = a, best.bin = b, best.smin = smin[a], best.scale = scale[a];
			}
		}
		return best;
	}

	// BuildQuick: split the longest centroid axis in the middle; leaves of at most two primitives.
	Split SplitMidpoint( const Task& t ) const
	{
		Split s;
		if (t.count <= 2) return s;
		float smin[3], scale[3];
		AxisScales( t.cent, 2, smin, scale );
		const int a = LongestAxis( t.cent );
		if (scale[a] == 0) return s;
		s.axis = a, s.bin = 1, s.smin = smin[a], s.scale = scale[a];
		return s;
	}

	// Partition idx[first, first + count) by the split; returns the left count and fills the children's
	// boxes and centroid-sum bounds.
	uint32_t Partition( const Task& t, const Split& s, Box4& lbox, Box4& rbox, Box4& lcent, Box4& rcent ) const
	{
		uint32_t leftCount;
		if (s.median)
		{
			leftCount = t.count / 2;
			const int a = s.axis;
			uint32_t* begin = idx + t.first;
			std::nth_element( begin, begin + leftCount, begin + t.count, [this, a]( uint32_t x, uint32_t y ) {
				const float sx = frag[x].bmin[a] + frag[x].bmax[a], sy = frag[y].bmin[a] + frag[y].bmax[a];
				return sx < sy || ( sx == sy && x < y );
			} );
			for (uint32_t i = 0; i < t.count; i++)
			{
				const uint32_t p = idx[t.first + i];
				const float* f = &frag[p].bmin.x;
				const f4 lo = f4_load3( f ), hi = f4_load3( f + 4 ), c = f4_add( lo, hi );
				if (i < leftCount) lbox.Grow( lo, hi ), lcent.Grow( c, c ); else rbox.Grow( lo, hi ), rcent.Grow( c, c );
			}
			return leftCount;
		}
		uint32_t i = t.first, j = t.first + t.count;
		while (i < j)
		{
			const uint32_t p = idx[i];
			const float* f = &frag[p].bmin.x;
			const f4 lo = f4_load3( f ), hi = f4_load3( f + 4 ), c = f4_add( lo, hi );
			float sum[4];
			f4_store( sum, c );
			if (BinOf( sum[s.axis], s.smin, s.scale, s.bins ) < s.bin) lbox.Grow( lo, hi ), lcent.Grow( c, c ), i++;
			else rbox.Grow( lo, hi ), rcent.Grow( c, c ), idx[i] = idx[--j], idx[j] = p;
		}
		leftCount = i - t.first;
		return leftCount;
	}

	// Processes one node: makes it a leaf or splits it, writing the two children to their slots.
	// Returns false for a leaf; else fills the two child tasks.
	bool SplitNode( const Task& t, Task& left, Task& right, bool mayFork = false ) const
	{
		BVH::BVHNode& node = slot[t.node];
		node.leftFirst = t.first, node.triCount = t.count;  // a leaf unless split below
		if (t.count < 2) return false;
		Split s = quick ? SplitMidpoint( t ) : t.count > TINYBVH_TOP_BINS_ABOVE ? SplitBinned<TINYBVH_TOP_BINS>( t, node, mayFork )
			: SplitBinned<BVHBINS>( t, node, mayFork );
		if (s.axis < 0) return false;
		if (t.depth >= 32)  // depth limit: object median on the longest centroid axis
			s.axis = LongestAxis( t.cent ), s.median = true;
		Box4 lbox, rbox;
		left.cent = Box4(), right.cent = Box4();
		const uint32_t leftCount = Partition( t, s, lbox, rbox, left.cent, right.cent );
		if (leftCount == 0 || leftCount == t.count) return false;  // cannot happen; stay safe
		const uint32_t pair = 2 * ( t.first + leftCount );
		BVH::BVHNode &l = slot[pair], &r = slot[pair + 1];
		l.aabbMin = lbox.Min(), l.aabbMax = lbox.Max(), r.aabbMin = rbox.Min(), r.aabbMax = rbox.Max();
		node.leftFirst = pair, node.triCount = 0;
		left.node = pair, left.first = t.first, left.count = leftCount, left.depth = t.depth + 1;
		right.node = pair + 1, right.first = t.first + leftCount, right.count = t.count - leftCount, right.depth = t.depth + 1;
		return true;
	}

	void BuildSubtree( const Task& root ) const
	{
		Task stack[TINYBVH_MAX_DEPTH + 2];
		uint32_t sp = 0;
		stack[sp++] = root;
		while (sp > 0)
		{
			Task t = stack[--sp], l, r;
			if (SplitNode( t, l, r )) stack[sp++] = r, stack[sp++] = l;
		}
	}

	void Run( const Box4& rootCent, uint32_t n )
	{
		BVH::BVHNode& root = slot[0];
		root.aabbMin = bvh.aabbMin, root.aabbMax = bvh.aabbMax;
		Task rootTask;
		rootTask.node = 0, rootTask.first = 0, rootTask.count = n, rootTask.depth = 0, rootTask.cent = rootCent;
		if (threads <= 1) BuildSubtree( rootTask );
		else
		{
			// Split the biggest pending node on this thread, binning on all threads, until there is
			// a node per thread. Then every thread takes the biggest pending node from a shared list:
			// a big one it splits and puts both children back, a small one it builds whole.
			enum { MAX_TASKS = 1024 };
			Task tasks[MAX_TASKS];
			uint32_t taskCount = 0, busy = 0;
			const uint32_t bigNode = std::max( n / ( threads * 32 ), 2048u );
			auto takeBiggest = [&]() {
				uint32_t best = 0;
				for (uint32_t i = 1; i < taskCount; i++) if (tasks[i].count > tasks[best].count) best = i;
				const Task t = tasks[best];
				tasks[best] = tasks[--taskCount];
				return t;
			};
			tasks[taskCount++] = rootTask;
			while (taskCount > 0 && taskCount < threads)
			{
				Task t = takeBiggest(), l, r;
				if (t.count <= bigNode) { tasks[taskCount++] = t; break; }
				if (SplitNode( t, l, r, true )) tasks[taskCount++] = l, tasks[taskCount++] = r;
			}
			std::mutex lock;
			std::condition_variable wake;
			Fork( threads, [&]( uint32_t ) {
				std::unique_lock<std::mutex> guard( lock );
				while (true)
				{
					while (taskCount == 0 && busy > 0) wake.wait( guard );
					if (taskCount == 0) break;  // nothing pending and nobody can add more
					Task t = takeBiggest(), l, r;
					busy++;
					guard.unlock();
					bool split = false;
					if (t.count > bigNode) split = SplitNode( t, l, r );  // false: it became a leaf
					else BuildSubtree( t );
					guard.lock();
					if (split && taskCount + 2 <= MAX_TASKS) tasks[taskCount++] = l, tasks[taskCount++] = r;
					else if (split) guard.unlock(), BuildSubtree( l ), BuildSubtree( r ), guard.lock();
					busy--;
					wake.notify_all();
				}
			} );
		}
		// Pack: depth-first, sibling pairs together, node 1 left unused (pairs on cache lines).
		BVH::BVHNode* out = bvh.bvhNode;
		out[0] = slot[0];
		uint32_t used = 2, stack[TINYBVH_MAX_DEPTH + 2], sp = 0;
		if (!out[0].isLeaf()) stack[sp++] = 0;
		while (sp > 0)
		{
			BVH::BVHNode& parent = out[stack[--sp]];
			const uint32_t src = parent.leftFirst, dst = used;
			used += 2;
			out[dst] = slot[src], out[dst + 1] = slot[src + 1], parent.leftFirst = dst;
			if (!out[dst + 1].isLeaf()) stack[sp++] = dst + 1;
			if (!out[dst].isLeaf()) stack[sp++] = dst;
		}
		bvh.usedNodes = out[0].isLeaf() ? 1 : used;
	}

	// Fragments for every primitive, the list of those that go in the tree, and the root bounds.
	static void Prepare( BVH& bvh, const BuildInput& in, uint32_t threads, Box4& rootCent )
	{
		const uint32_t n = in.primCount;
		struct Part { Box4 box, cent; } parts[64];
		Fork( threads, [&]( uint32_t ti ) {
			const uint32_t a = (uint32_t)( (uint64_t)n * ti / threads ), b = (uint32_t)( (uint64_t)n * ( ti + 1 ) / threads );
			Part& part = parts[ti];
			for (uint32_t i = a; i < b; i++)
			{
				BVH::Fragment& f = bvh.fragment[i];
				f.primIdx = i, f.clipped = 0;
				if (!PrimitiveBox( in, i, f.bmin, f.bmax )) { f.bmin = bvhvec3( 1e30f, 1e30f, 1e30f ), f.bmax = bvhvec3( -1e30f, -1e30f, -1e30f ); continue; }
				const float* p = &f.bmin.x;
				const f4 lo = f4_load3( p ), hi = f4_load3( p + 4 ), c = f4_add( lo, hi );
				part.box.Grow( lo, hi ), part.cent.Grow( c, c );
			}
		} );
		Box4 box;
		for (uint32_t ti = 0; ti < threads; ti++) box.Grow( parts[ti].box ), rootCent.Grow( parts[ti].cent );
		uint32_t valid = 0;
		for (uint32_t i = 0; i < n; i++) if (bvh.fragment[i].bmin.x <= bvh.fragment[i].bmax.x) bvh.primIdx[valid++] = i;
		bvh.idxCount = valid;
		bvh.aabbMin = box.Min(), bvh.aabbMax = box.Max();
	}

	static void Build( BVH& bvh, const BuildInput& in, bool quick )
	{
		bvh.lastError[0] = 0;
		bvh.idxCount = 0, bvh.usedNodes = 0;
		bvh.verts = in.verts, bvh.vertIdx = in.indices, bvh.customGetAABB = in.getAABB;
		if (in.primCount > 0x7fffffffu) { bvh.Fail( "BVH::Build: more than 2^31 - 1 primitives" ); bvh.triCount = 0; return; }
		if (!bvh.Reserve( in.primCount )) return;  // reported; the BVH stays empty (rays miss)
		bvh.triCount = in.primCount;
		const uint32_t threads = BuildThreads( bvh.buildThreads, in.primCount );
		Box4 rootCent;
		Prepare( bvh, in, threads, rootCent );
		BVH::BVHNode& root = bvh.bvhNode[0];
		root.aabbMin = bvh.aabbMin, root.aabbMax = bvh.aabbMax, root.leftFirst = 0, root.triCount = 0;
		bvh.usedNodes = 1;
		if (bvh.idxCount == 0) return;  // empty tree: the root is an empty leaf-less node; rays miss
		bvh.scratchNode = (BVH::BVHNode*)bvh.Allocate( 2 * (size_t)bvh.idxCount * sizeof( BVH::BVHNode ) );
		if (!bvh.scratchNode) { bvh.idxCount = 0; return; }
		Builder b{ bvh, bvh.fragment, bvh.primIdx, bvh.scratchNode, threads, quick, bvh.c_trav, bvh.c_int };
		b.Run( rootCent, bvh.idxCount );
		bvh.Free( bvh.scratchNode );
		bvh.scratchNode = nullptr;
	}
};

} // namespace detail

void BVH::Build( const bvhvec4* vertices, uint32_t primCount ) { Build( bvhvec4slice( vertices, primCount * 3 ) ); }

void BVH::Build( const bvhvec4slice& vertices )
{
	detail::BuildInput in;
	in.verts = vertices, in.primCount = vertices.count / 3;
	detail::Builder::Build( *this, in, false );
}

#ifndef NO_INDEXED_GEOMETRY
void BVH::Build( const bvhvec4* vertices, const uint32_t* indices, uint32_t primCount )
{
	// No vertex count is given: every index is taken as valid, so the slice spans the largest one.
	uint32_t maxIndex = 0;
	for (size_t i = 0; i < (size_t)primCount * 3; i++) maxIndex = std::max( maxIndex, indices[i] );
	Build( bvhvec4slice( vertices, primCount ? maxIndex + 1 : 0 ), indices, primCount );
}

void BVH::Build( const bvhvec4slice& vertices, const uint32_t* indices, uint32_t primCount )
{
	detail::BuildInput in;
	in.verts = vertices, in.indices = indices, in.primCount = primCount;
	detail::Builder::Build( *this, in, false );
}
#endif

#ifndef NO_CUSTOM_GEOMETRY
void BVH::Build( void ( *getAABB )( const unsigned, bvhvec3&, bvhvec3& ), uint32_t primCount )
{
	detail::BuildInput in;
	in.getAABB = getAABB, in.primCount = primCount;
	detail::Builder::Build( *this, in, false );
}
#endif

void BVH::BuildQuick( const bvhvec4* vertices, uint32_t primCount ) { BuildQuick( bvhvec4slice( vertices, primCount * 3 ) ); }

void BVH::BuildQuick( const bvhvec4slice& vertices )
{
	detail::BuildInput in;
	in.verts = vertices, in.primCount = vertices.count / 3;
	detail::Builder::Build( *this, in, true );
}

// ==== [build.avx] ==================================================================================

// ==== [build.sweep] ================================================================================

// ==== [build.sbvh] =================================================================================

// ==== [refit] ======================================================================================

// ==== [optimize] ===================================================================================

// ==== [convert.wide] ===============================================================================

// ==== [convert.gpu] ================================================================================

namespace detail {

// ==== [trav.common] ================================================================================

// Per-ray constants of the box and triangle tests.
struct RayQuery
{
	float ox, oy, oz, rx, ry, rz;
	uint32_t nx, ny, nz;   // float offsets in a node of the slab nearest the origin (0..2 min, 4..6 max)
	uint32_t kx, ky, kz;   // watertight test: kz is the dominant axis of D
	float sx, sy, sz;      // shear constants
	float okx, oky, okz;   // origin permuted to (kx, ky, kz)
#if TINYBVH_SSE
	__m128 o4[3], r4[3], sign4[3];  // BoxPair: origin and reciprocal per axis; sign masks of rD
#endif
};

inline bool Finite3( const bvhvec3& v ) { return std::isfinite( v.x ) && std::isfinite( v.y ) && std::isfinite( v.z ); }

// False for rays that must miss: NaN/inf origin or direction, zero direction.
inline bool SetupQuery( const Ray& ray, RayQuery& q )
{
	if (!Finite3( ray.O ) || !Finite3( ray.D ) || ( ray.D.x == 0 && ray.D.y == 0 && ray.D.z == 0 )) return false;
	q.ox = ray.O.x, q.oy = ray.O.y, q.oz = ray.O.z, q.rx = ray.rD.x, q.ry = ray.rD.y, q.rz = ray.rD.z;
	// Near slab by the sign bit, so -0.0 behaves as a negative direction.
	q.nx = std::signbit( ray.rD.x ) ? 4 : 0, q.ny = std::signbit( ray.rD.y ) ? 5 : 1, q.nz = std::signbit( ray.rD.z ) ? 6 : 2;
	// Watertight ray/triangle test setup (Woop, Benthin, Wald 2013, "Watertight Ray/Triangle Intersection").
	const float ax = std::fabs( ray.D.x ), ay = std::fabs( ray.D.y ), az = std::fabs( ray.D.z );
	q.kz = ax > ay ? ( ax > az ? 0 : 2 ) : ( ay > az ? 1 : 2 );
	q.kx = q.kz == 2 ? 0 : q.kz + 1, q.ky = q.kx == 2 ? 0 : q.kx + 1;
	if (ray.D[(int)q.kz] < 0) std::swap( q.kx, q.ky );  // keep the winding, as the paper does
	q.sz = 1.0f / ray.D[(int)q.kz], q.sx = ray.D[(int)q.kx] * q.sz, q.sy = ray.D[(int)q.ky] * q.sz;
	q.okx = ray.O[(int)q.kx], q.oky = ray.O[(int)q.ky], q.okz = ray.O[(int)q.kz];
#if TINYBVH_SSE
	for (int a = 0; a < 3; a++)
	{
		// Lanes hold [near 1, far 1, near 2, far 2] of a child pair; far lanes are negated and widened
		// (see BoxPair), so one running max yields both the entries and the exits.
		const float r = ray.rD[a], rf = -r * 1.0000006f;
		q.o4[a] = _mm_set1_ps( ray.O[a] ), q.r4[a] = _mm_setr_ps( r, rf, r, rf );
		q.sign4[a] = _mm_castsi128_ps( _mm_set1_epi32( std::signbit( r ) ? -1 : 0 ) );
	}
#endif
	return true;
}

static const float kMiss = std::numeric_limits<float>::infinity();

// Slab test (Kay and Kajiya; near/far slab picked by the sign of D as in Williams et al. 2005). A
// zero direction component gives (b - o) * inf: +-inf outside or inside the slab, NaN exactly on its
// plane; the compare-selects below drop NaNs, which is right there (the ray runs inside the closed
// slab). The exit distance is widened by 2 gamma(3) (Ize 2013, "Robust BVH Ray Traversal") so rounding
// never loses a box that the triangle test would hit. Returns the entry distance or kMiss.
inline float BoxEntry( const BVH::BVHNode& node, const RayQuery& q, const float tmax )
{
	const float* b = &node.aabbMin.x;
	const float txn = ( b[q.nx] - q.ox ) * q.rx, txf = ( b[q.nx ^ 4] - q.ox ) * q.rx;
	const float tyn = ( b[q.ny] - q.oy ) * q.ry, tyf = ( b[q.ny ^ 4] - q.oy ) * q.ry;
	const float tzn = ( b[q.nz] - q.oz ) * q.rz, tzf = ( b[q.nz ^ 4] - q.oz ) * q.rz;
	float tnear = 0, tfar = kMiss;
	tnear = txn > tnear ? txn : tnear, tnear = tyn > tnear ? tyn : tnear, tnear = tzn > tnear ? tzn : tnear;
	tfar = txf < tfar ? txf : tfar, tfar = tyf < tfar ? tyf : tfar, tfar = tzf < tfar ? tzf : tfar;
	tfar *= 1.0000004f;
	return ( tnear <= tfar && tnear < tmax ) ? tnear : kMiss;
}

#if TINYBVH_SSE
// BoxEntry for both children of a pair at once (they are adjacent: 64 bytes). The four boxes are
// transposed to per-axis vectors [min1, max1, min2, max2]; where D is negative the min/max lanes are
// swapped, so lanes 0, 2 are near planes and lanes 1, 3 far planes. Far distances are negated, so a
// single max over the axes (NaNs dropped: _mm_max_ps returns its second operand on NaN) gives
// [entry1, -exit1, entry2, -exit2]. Bit 0 / bit 2 of the result: child 1 / child 2 is hit.
inline __m128 SelectSSE( __m128 a, __m128 b, __m128 mask )
{
#if defined( __SSE4_1__ ) || defined( __AVX__ )
	return _mm_blendv_ps( a, b, mask );
#else
	return _mm_or_ps( _mm_andnot_ps( mask, a ), _mm_and_ps( mask, b ) );
#endif
}

inline int BoxPair( const BVH::BVHNode* pair, const RayQuery& q, const float tmax, float& d1, float& d2 )
{
	const float* p = &pair->aabbMin.x;
	const __m128 A = _mm_loadu_ps( p ), B = _mm_loadu_ps( p + 4 ), C = _mm_loadu_ps( p + 8 ), D = _mm_loadu_ps( p + 12 );
	const __m128 ab0 = _mm_unpacklo_ps( A, B ), cd0 = _mm_unpacklo_ps( C, D );
	const __m128 ab1 = _mm_unpackhi_ps( A, B ), cd1 = _mm_unpackhi_ps( C, D );
	__m128 axis[3] = { _mm_movelh_ps( ab0, cd0 ), _mm_movehl_ps( cd0, ab0 ), _mm_movelh_ps( ab1, cd1 ) };
	__m128 m = _mm_setr_ps( 0, -tmax, 0, -tmax );
	for (int a = 0; a < 3; a++)
	{
		const __m128 planes = SelectSSE( axis[a], _mm_shuffle_ps( axis[a], axis[a], _MM_SHUFFLE( 2, 3, 0, 1 ) ), q.sign4[a] );
		m = _mm_max_ps( _mm_mul_ps( _mm_sub_ps( planes, q.o4[a] ), q.r4[a] ), m );
	}
	const __m128 flipped = _mm_xor_ps( _mm_shuffle_ps( m, m, _MM_SHUFFLE( 2, 3, 0, 1 ) ), _mm_set1_ps( -0.0f ) );
	d1 = _mm_cvtss_f32( m ), d2 = _mm_cvtss_f32( _mm_movehl_ps( m, m ) );
	return _mm_movemask_ps( _mm_cmple_ps( m, flipped ) ) & 5;
}
#endif

// Woop, Benthin, Wald 2013, "Watertight Ray/Triangle Intersection": shear the triangle into ray
// space (in float: a vertex gets the same sheared value in every triangle that shares it), then
// evaluate the three 2D edge functions in double. A product of two floats is exact in double, so the
// edge functions are correctly rounded whatever the compiler does (it may fuse a multiply and a
// subtract into an FMA): a shared edge gives exactly opposite values in its two triangles, so no ray
// slips between them, and a degenerate triangle gets exactly zero. This replaces the paper's
// "redo in double when an edge function is zero" with "always double", at a few percent of traversal
// time, and also removes float overflow at large coordinates.
inline bool IntersectTriangle( const bvhvec4& v0, const bvhvec4& v1, const bvhvec4& v2, const RayQuery& q,
	float& t, float& u, float& v )
{
	const float *p0 = &v0.x, *p1 = &v1.x, *p2 = &v2.x;
	const float az = p0[q.kz] - q.okz, bz = p1[q.kz] - q.okz, cz = p2[q.kz] - q.okz;
	const float ax = p0[q.kx] - q.okx - q.sx * az, ay = p0[q.ky] - q.oky - q.sy * az;
	const float bx = p1[q.kx] - q.okx - q.sx * bz, by = p1[q.ky] - q.oky - q.sy * bz;
	const float cx = p2[q.kx] - q.okx - q.sx * cz, cy = p2[q.ky] - q.oky - q.sy * cz;
	const double U = (double)cx * by - (double)cy * bx, V = (double)ax * cy - (double)ay * cx, W = (double)bx * ay - (double)by * ax;
	if (( U < 0 || V < 0 || W < 0 ) && ( U > 0 || V > 0 || W > 0 )) return false;  // outside an edge
	const double det = U + V + W;
	if (det == 0) return false;  // degenerate, or the ray lies in the triangle's plane
	const double tt = ( U * az + V * bz + W * cz ) * q.sz / det;
	if (!( tt > 0 && tt < t )) return false;
	t = (float)tt, u = (float)( V / det ), v = (float)( W / det );
	return true;
}

// ==== [trav.bvh] ===================================================================================
// One loop for closest and any hit (ANY_HIT) over any primitive test. test( prim, tmax ) returns
// true on a hit closer than tmax, which it lowers. Ordered: the nearer child first, the other pushed.

template <class Entry> inline bool Pop( const Entry* stack, uint32_t& sp, uint32_t& node, const float tmax )
{
	while (sp > 0) if (stack[--sp].dist < tmax) { node = stack[sp].node; return true; }
	return false;
}

template <bool ANY_HIT, class PrimTest>
inline int32_t TraverseBVH( const BVH& bvh, const RayQuery& q, float& tmax, PrimTest&& test, bool& found )
{
	const BVH::BVHNode* nodes = bvh.bvhNode;
	found = false;
	if (BoxEntry( nodes[0], q, tmax ) == kMiss) return 1;
	// The stack keeps each pushed node's entry distance: closest-hit queries skip popped nodes that
	// start beyond the best hit found since they were pushed.
	struct Entry { uint32_t node; float dist; } stack[TINYBVH_MAX_DEPTH + 1];
	uint32_t sp = 0, node = 0;
	int32_t steps = 0;
	while (true)
	{
		steps++;
		const BVH::BVHNode& n = nodes[node];
		if (n.isLeaf())  // leaf
		{
			for (uint32_t i = 0; i < n.triCount; i++) if (test( bvh.primIdx[n.leftFirst + i], tmax ))
			{
				found = true;
				if (ANY_HIT) return steps;
			}
			if (!Pop( stack, sp, node, tmax )) break;
			continue;
		}
		uint32_t c1 = n.leftFirst, c2 = c1 + 1;  // descend
#if TINYBVH_SSE
		float d1, d2;
		const int mask = BoxPair( nodes + c1, q, tmax, d1, d2 );  // bit 0: child 1, bit 2: child 2
		d1 = ( mask & 1 ) ? d1 : kMiss, d2 = ( mask & 4 ) ? d2 : kMiss;
#else
		float d1 = BoxEntry( nodes[c1], q, tmax ), d2 = BoxEntry( nodes[c2], q, tmax );
#endif
		if (d2 < d1) std::swap( d1, d2 ), std::swap( c1, c2 );
		if (d1 == kMiss)  // pop
		{
			if (!Pop( stack, sp, node, tmax )) break;
			continue;
		}
		node = c1;
		if (d2 != kMiss) stack[sp++] = { c2, d2 };
	}
	return steps;
}

// Vertex fetch for plain and indexed triangles.
struct TriangleFetch
{
	const bvhvec4slice& verts;
	const uint32_t* indices;
	void Get( uint32_t prim, const bvhvec4*& a, const bvhvec4*& b, const bvhvec4*& c ) const
	{
#ifndef NO_INDEXED_GEOMETRY
		if (indices)
		{
			a = &verts[indices[prim * 3]], b = &verts[indices[prim * 3 + 1]], c = &verts[indices[prim * 3 + 2]];
			return;
		}
#endif
		a = &verts[prim * 3], b = &verts[prim * 3 + 1], c = &verts[prim * 3 + 2];
	}
};

inline void StoreHit( Ray& ray, uint32_t prim, float t, float u, float v )
{
	ray.hit.t = t, ray.hit.u = u, ray.hit.v = v;
#if INST_IDX_BITS == 32
	ray.hit.prim = prim, ray.hit.inst = ray.instIdx;
#else
	ray.hit.prim = prim | ray.instIdx;  // instIdx holds the instance already shifted into the top bits
#endif
}

} // namespace detail

int32_t BVH::Intersect( Ray& ray ) const
{
	detail::RayQuery q;
	if (!bvhNode || idxCount == 0 || !detail::SetupQuery( ray, q )) return 0;
	float tmax = ray.hit.t;
	bool found;
#ifndef NO_CUSTOM_GEOMETRY
	if (customGetAABB)
	{
		if (!customIntersect) return 0;
		return detail::TraverseBVH<false>( *this, q, tmax, [&]( uint32_t prim, float& t ) {
			if (!customIntersect( ray, prim ) || !( ray.hit.t < t )) return false;
			t = ray.hit.t;
			return true;
		}, found );
	}
#endif
	const detail::TriangleFetch fetch{ verts, vertIdx };
	uint32_t bestPrim = 0;
	float bu = 0, bv = 0;
	const int32_t steps = detail::TraverseBVH<false>( *this, q, tmax, [&]( uint32_t prim, float& t ) {
		const bvhvec4 *a, *b, *c;
		fetch.Get( prim, a, b, c );
		float u, v;
		if (!detail::IntersectTriangle( *a, *b, *c, q, t, u, v )) return false;
		bestPrim = prim, bu = u, bv = v;
		return true;
	}, found );
	if (found) detail::StoreHit( ray, bestPrim, tmax, bu, bv );
	return steps;
}

bool BVH::IsOccluded( const Ray& ray ) const
{
	detail::RayQuery q;
	if (!bvhNode || idxCount == 0 || !detail::SetupQuery( ray, q )) return false;
	float tmax = ray.hit.t;
	bool found;
#ifndef NO_CUSTOM_GEOMETRY
	if (customGetAABB)
	{
		if (!customIsOccluded) return false;
		detail::TraverseBVH<true>( *this, q, tmax, [&]( uint32_t prim, float& ) { return customIsOccluded( ray, prim ); }, found );
		return found;
	}
#endif
	const detail::TriangleFetch fetch{ verts, vertIdx };
	detail::TraverseBVH<true>( *this, q, tmax, [&]( uint32_t prim, float& t ) {
		const bvhvec4 *a, *b, *c;
		fetch.Get( prim, a, b, c );
		float tt = t, u, v;
		return detail::IntersectTriangle( *a, *b, *c, q, tt, u, v );
	}, found );
	return found;
}

// ==== [trav.packet] ================================================================================

// ==== [trav.soa] ===================================================================================

// ==== [trav.double] ================================================================================

// ==== [trav.wide] ==================================================================================

// ==== [trav.gpu] ===================================================================================

// ==== [stats] ======================================================================================

float BVH::SAHCost( uint32_t nodeIdx ) const
{
	if (!bvhNode || idxCount == 0 || nodeIdx >= usedNodes) return 0;
	const double rootArea = detail::HalfArea( bvhNode[nodeIdx].aabbMin, bvhNode[nodeIdx].aabbMax );
	double cost = 0;
	uint32_t stack[TINYBVH_MAX_DEPTH + 2], sp = 0;
	stack[sp++] = nodeIdx;
	while (sp > 0)
	{
		const BVHNode& n = bvhNode[stack[--sp]];
		// A zero-area root (e.g. one degenerate primitive): count every node with probability 1.
		const double p = rootArea > 0 ? detail::HalfArea( n.aabbMin, n.aabbMax ) / rootArea : 1.0;
		if (n.isLeaf()) cost += c_int * p * n.triCount;
		else
		{
			cost += c_trav * p;
			if (sp + 2 > TINYBVH_MAX_DEPTH + 2) return -1;  // deeper than any builder makes: Validate says why
			stack[sp++] = n.leftFirst, stack[sp++] = n.leftFirst + 1;
		}
	}
	return (float)cost;
}

// Visits every reachable node (depth first) and calls f( node ); stops on a tree deeper than the limit.
template <class F> static void WalkNodes( const BVH& bvh, uint32_t nodeIdx, F&& f )
{
	if (!bvh.bvhNode || nodeIdx >= bvh.usedNodes) return;
	uint32_t stack[TINYBVH_MAX_DEPTH + 2], sp = 0;
	stack[sp++] = nodeIdx;
	while (sp > 0)
	{
		const BVH::BVHNode& n = bvh.bvhNode[stack[--sp]];
		f( n );
		if (!n.isLeaf() && bvh.idxCount > 0 && sp + 2 <= TINYBVH_MAX_DEPTH + 2) stack[sp++] = n.leftFirst, stack[sp++] = n.leftFirst + 1;
	}
}

int32_t BVH::NodeCount() const
{
	int32_t count = 0;
	WalkNodes( *this, 0, [&]( const BVHNode& ) { count++; } );
	return count;
}

int32_t BVH::LeafCount() const
{
	int32_t count = 0;
	WalkNodes( *this, 0, [&]( const BVHNode& n ) { count += n.isLeaf() ? 1 : 0; } );
	return count;
}

int32_t BVH::PrimCount( uint32_t nodeIdx ) const
{
	int32_t count = 0;
	WalkNodes( *this, nodeIdx, [&]( const BVHNode& n ) { count += n.triCount; } );
	return count;
}

bool BVH::Validate( std::string* reason ) const
{
	char msg[200];
	auto fail = [&]( const char* text ) { if (reason) *reason = text; return false; };
	if (idxCount == 0) return true;
	if (!bvhNode || !primIdx) return fail( "no nodes or indices" );
	if (idxCount > triCount) return fail( "more primitive references than primitives" );
	uint32_t* seen = (uint32_t*)context.malloc( ( (size_t)triCount + usedNodes ) * sizeof( uint32_t ), context.userdata );
	if (!seen) return fail( "out of memory while validating" );
	memset( seen, 0, ( (size_t)triCount + usedNodes ) * sizeof( uint32_t ) );
	uint32_t* nodeSeen = seen + triCount;
	// Leaf boxes are checked against the primitives as they are now (vertices or callback), not
	// against the cached fragments, so a moved vertex without a rebuild or refit is caught.
	detail::BuildInput in;
	in.verts = verts, in.indices = vertIdx, in.getAABB = customGetAABB, in.primCount = triCount;
	struct Item { uint32_t node, depth; } stack[TINYBVH_MAX_DEPTH + 2];
	uint32_t sp = 0;
	stack[sp++] = { 0, 0 };
	bool ok = true;
	msg[0] = 0;
	while (sp > 0 && ok)
	{
		const Item it = stack[--sp];
		const BVHNode& n = bvhNode[it.node];
		if (nodeSeen[it.node]++) { snprintf( msg, sizeof( msg ), "node %u is reached twice", it.node ), ok = false; break; }
		if (n.isLeaf())
		{
			if ((uint64_t)n.leftFirst + n.triCount > idxCount)
			{
				snprintf( msg, sizeof( msg ), "leaf %u indexes past idxCount", it.node ), ok = false;
				break;
			}
			for (uint32_t i = 0; i < n.triCount && ok; i++)
			{
				const uint32_t prim = primIdx[n.leftFirst + i];
				if (prim >= triCount) { snprintf( msg, sizeof( msg ), "leaf %u holds primitive %u >= triCount", it.node, prim ), ok = false; break; }
				if (seen[prim]++) { snprintf( msg, sizeof( msg ), "primitive %u referenced twice", prim ), ok = false; break; }
				bvhvec3 lo, hi;
				if (!detail::PrimitiveBox( in, prim, lo, hi )) { snprintf( msg, sizeof( msg ), "primitive %u is unusable but in the tree", prim ), ok = false; break; }
				if (lo.x < n.aabbMin.x || lo.y < n.aabbMin.y || lo.z < n.aabbMin.z || hi.x > n.aabbMax.x || hi.y > n.aabbMax.y || hi.z > n.aabbMax.z)
					snprintf( msg, sizeof( msg ), "leaf %u does not contain primitive %u", it.node, prim ), ok = false;
			}
			continue;
		}
		if (it.depth >= TINYBVH_MAX_DEPTH) { snprintf( msg, sizeof( msg ), "deeper than TINYBVH_MAX_DEPTH (%d)", TINYBVH_MAX_DEPTH ), ok = false; break; }
		if (n.leftFirst < 2 || n.leftFirst + 1 >= usedNodes) { snprintf( msg, sizeof( msg ), "node %u has children out of range", it.node ), ok = false; break; }
		for (uint32_t c = n.leftFirst; c <= n.leftFirst + 1; c++)
		{
			const BVHNode& ch = bvhNode[c];
			if (ch.aabbMin.x < n.aabbMin.x || ch.aabbMin.y < n.aabbMin.y || ch.aabbMin.z < n.aabbMin.z ||
				ch.aabbMax.x > n.aabbMax.x || ch.aabbMax.y > n.aabbMax.y || ch.aabbMax.z > n.aabbMax.z)
			{
				snprintf( msg, sizeof( msg ), "child %u sticks out of node %u", c, it.node ), ok = false;
				break;
			}
			stack[sp++] = { c, it.depth + 1 };
		}
	}
	if (ok)  // every usable primitive exactly once (unusable ones were checked above)
	{
		uint32_t refs = 0;
		for (uint32_t i = 0; i < triCount; i++)
		{
			bvhvec3 lo, hi;
			const bool usable = detail::PrimitiveBox( in, i, lo, hi );
			if (usable && seen[i] != 1) { snprintf( msg, sizeof( msg ), "primitive %u is not in the tree", i ), ok = false; break; }
			refs += seen[i];
		}
		if (ok && refs != idxCount) snprintf( msg, sizeof( msg ), "%u references in leaves, idxCount is %u", refs, idxCount ), ok = false;
	}
	context.free( seen, context.userdata );
	return ok ? true : fail( msg );
}

// ==== [io] =========================================================================================

} // namespace tinybvh

#undef TINYBVH_SSE
#endif // TINYBVH_IMPLEMENTATION

#undef TINYBVH_ALIGNED

/*
MIT License. Copyright (c) the tinybvh authors.
Permission is hereby granted, free of charge, to any person obtaining a copy of this software and
associated documentation files (the "Software"), to deal in the Software without restriction,
including without limitation the rights to use, copy, modify, merge, publish, distribute, sublicense,
and/or sell copies of the Software, and to permit persons to whom the Software is furnished to do so,
subject to the following conditions: The above copyright notice and this permission notice shall be
included in all copies or substantial portions of the Software. THE SOFTWARE IS PROVIDED "AS IS",
WITHOUT WARRANTY OF ANY KIND, EXPRESS OR IMPLIED, INCLUDING BUT NOT LIMITED TO THE WARRANTIES OF
MERCHANTABILITY, FITNESS FOR A PARTICULAR PURPOSE AND NONINFRINGEMENT. IN NO EVENT SHALL THE AUTHORS
OR COPYRIGHT HOLDERS BE LIABLE FOR ANY CLAIM, DAMAGES OR OTHER LIABILITY, WHETHER IN AN ACTION OF
CONTRACT, TORT OR OTHERWISE, ARISING FROM, OUT OF OR IN CONNECTION WITH THE SOFTWARE OR THE USE OR
OTHER DEALINGS IN THE SOFTWARE.
*/
