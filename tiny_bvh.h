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
    [layout.tlas]   BLASInstance, BLASInstanceEx (InstanceEx): instances for a TLAS; the INST_IDX_BITS link check
    [layout.verbose] BVH_Verbose: binary BVH with parent pointers, for the optimizer and leaf ops
    [layout.mbvh]   MBVH<M>: M-wide tree collapsed from a BVH; every wide layout converts from it
    [layout.soa]    BVH_SoA: binary BVH with both child boxes in SIMD-friendly SoA form
    [layout.bvh4cpu] BVH4_CPU: 4-wide SSE traversal layout with SoA triangle leaves
    [layout.bvh8cpu] BVH8_CPU: 8-wide AVX2 traversal layout with SoA triangle leaves
    [layout.double] BVH_Double: double-precision BVH for RayEx
    [layout.gpu]    BVH_GPU, BVH4_GPU, BVH8_CWBVH, TLAS_GPU: the layouts the OpenCL kernels trace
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
    [optimize]      BVH_Verbose, Optimize (reinsertion, Bittner et al. 2013; treelets, Karras, Aila 2013), leaf operations
    [convert.wide]  MBVH collapse and the CPU wide layouts' converters
    [convert.gpu]   converters into the GPU layouts (conservative quantisation); BVH8_CWBVH Save / Load
    [trav.common]   ray/box slab test (robust for zero and NaN slab products), watertight triangle test
    [trav.bvh]      BVH::Intersect / IsOccluded: one templated loop for closest and any hit (also
                    BVH_Verbose, BVH_SoA, BVH_Double and MBVH); with SSE, BVH steps two levels at a time
    [trav.packet]   BVH::Intersect256Rays
    [trav.double]   BVH_Double::Intersect / IsOccluded (RayEx)
    [trav.wide]     MBVH, BVH4_CPU and BVH8_CPU traversal; the 4-triangle leaf blocks' SIMD test
    [trav.soa]      BVH_SoA::Intersect / IsOccluded (its leaves are blocks of [trav.wide])
    [trav.gpu]      traversal of the GPU layouts, shared with the OpenCL kernels (kernels/), and
                    their CPU Intersect / IsOccluded that run the same code
    [tlas]          TLAS build and traversal (float and double; the TLAS's pair nodes), the BLAS layout
                    dispatch, IntersectSphere
    [tlas.gpu]      TLAS_GPU: BLASes packed into one block buffer, the TLAS over GPUInstances, CPU reference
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
    HQBVHBINS        8      spatial-split bins of BuildHQ (default for BVH::hqbvhbins); its object
                            splits are exact (full sweep), not binned
    INST_IDX_BITS    32     ABI. 32: Intersection has a separate 'inst' field. Less: the instance index
                            sits in the top INST_IDX_BITS bits of 'prim'. Checked: a unit built
                            with another value than the implementation fails to link ([layout.tlas]).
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
    tree, so the traversal stacks sized from it never overflow), TINYBVH_IMPLEMENTATION_DONE (guards against
    a second copy of the implementation), the defaults of the macros above, and internal ones that
    are undefined again at the end of the header: TINYBVH_ALIGNED, TINYBVH_SSE, TINYBVH_AVX2,
    TINYBVH_INLINE (forced inlining of the hot triangle test, from [trav.common] on) (and
    TINYBVH_GPU_GLOBAL, only around the shared GPU traversal block of [trav.gpu]).

==== Behaviour on odd input (the contract the tests hold us to) ======================================

    - Zero primitives: an empty tree; every ray misses; NodeCount() == 1, LeafCount() == 0.
    - Triangles with a vertex that is NaN, infinite or beyond +-1e37 (where a sum of two coordinates
      could overflow), indexed triangles whose index is outside the slice, and custom AABBs that are
      NaN, infinite, beyond +-1e37 or inverted are left out of the tree: they are never hit and
      Validate() does not expect them. idxCount counts the primitives that are in the tree.
    - Vertex slices need 4-byte alignment of data and stride (any stride from 12 up works, e.g. a
      packed x, y, z, u, v buffer); otherwise a build fails with a reason and leaves an empty tree.
      BuildAVX needs 16-byte aligned vertices with a stride that is a multiple of 16.
    - Degenerate (zero-area) triangles stay in the tree; a ray never hits them (an exact test in double
      finds coinciding or collinear vertices for a candidate hit; see Degenerate in [trav.common]).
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
    BVH::BuildAVX(...)               the four Build overloads: Build's algorithm, AVX2 binning (16-byte aligned vertices)
    BVH::BuildHQ(...)                the four Build overloads: SBVH spatial splits; set hqbvhbins, hqHalfBins, hqSlack
    BVH::useFullSweep = true         Build then uses the exact full-sweep SAH (the quality baseline; slower)
    BVH::refittable                  false after BuildHQ (leaves hold clipped triangle parts)
    BVH::Intersect(ray)              closest hit into ray.hit; returns the traversal steps (see Intersect)
    BVH::IsOccluded(ray)             any hit with 0 < t < ray.hit.t
    BVH::Intersect256Rays(rays)      256 rays, one origin, (py*4+px)*16 + sy*4+sx order: packet traversal
    BVH_SoA::Build / BuildHQ / BuildAVX / ConvertFrom(bvh) / Intersect / IsOccluded / Refit / Optimize / Save / Load /
        UsedBytes: binary SSE traversal, leaves of SIMD-tested 4-triangle blocks
    BVH_Double::Build(dbl3 verts, n) / Build(getAABB dbl, n) / Intersect(RayEx) / IsOccluded(RayEx) / Validate
    MBVH<4|8>::Build / BuildHQ / BuildAVX / ConvertFrom(bvh, leafPrims) / Intersect / IsOccluded / Refit /
        Save / Load / SAHCost / NodeCount / LeafCount / Validate: the collapsed wide tree, exact tests
    BVH4_CPU / BVH8_CPU::Build / BuildHQ / BuildAVX / ConvertFrom(bvh or MBVH) / Intersect / IsOccluded /
        Refit / Optimize / Save / Load / UsedBytes; members mbvh, bvh: SSE / AVX wide traversal
    BVH_GPU / BVH4_GPU / BVH8_CWBVH::Build / BuildHQ / BuildAVX / ConvertFrom(bvh or MBVH) / Intersect /
        IsOccluded (CPU reference of the OpenCL kernels in kernels/; same code); BVH8_CWBVH::Save / Load
    TLAS_GPU::SetBLASes(gpuBlases, m) / ConvertFrom(cpuTlas) / Build(instances, n, gpuBlases, m) /
        Intersect / IsOccluded   GPU TLAS over BVH_GPU / BVH4_GPU / BVH8_CWBVH BLASes (kernel trace_tlas)
    BVH::SAHCost(node)  NodeCount()  LeafCount()  PrimCount(node)  Validate(&why)
    BVH::Build(instances, n, blasList, m)  TLAS over BLASInstances of BVH / BVH_SoA / BVH4_CPU / BVH8_CPU /
                                     custom-geometry BVH / TLAS BLASes; traced by Intersect / IsOccluded
    BLASInstance::Update(blas)       inverse + world box (the TLAS build calls it); false if singular
    BVH_Double::Build(instancesEx, n, blasList, m)   double TLAS over BVH_Double BLASes (RayEx)
    BVH::IntersectSphere(pos, r)     true if a triangle lies within r of pos (also soa.bvh / wide .bvh)
    BVHBase::LastError()             the message of the last failure of this object ("" if none)
    BVH::EPOCost()                   end-point overlap metric (Aila, Karras, Laine 2013)
    BVH::Refit()                     new boxes after the vertices moved (see "Animated geometry")
    BVH::Optimize(rounds, extreme)   reinsertion + treelet restructuring optimiser, then CombineLeafs
    BVH::CombineLeafs(maxPrims)  SplitLeafs(maxPrims)  Compact()   leaf operations; repack depth first
    BVH_Verbose::Build / BuildHQ / BuildAVX / ConvertFrom(bvh) / Intersect / IsOccluded / Optimize /
        SAHCost / Validate; member bvh; back with BVH::ConvertFrom(verbose)
    BVH::Save(file)  Load(file, verts, n)  Load(file, verts, indices, n)   checked files ([io])

==== Animated geometry: refit or rebuild ============================================================

    Refit() keeps the tree and recomputes every box from the current vertices (same triangles, same
    order) in one pass over the nodes: 0.86 ms for the 125k triangles of samurai_monastry on one
    core (streaming the ~14 MB of vertices, nodes and indices it touches takes 0.6 ms). The tree still groups the
    triangles that were close at build time, so quality decays as they drift apart: refit for motion
    that keeps neighbourhoods (skinning, waves, cloth), rebuild (Build reuses the buffers; from the
    second build on, a BVH also keeps its 64 bytes per primitive of build scratch) after large
    or topological changes, or when SAHCost() has grown well beyond that of a fresh build. BuildHQ
    trees (clipped leaves) and TLASes are rebuilt, never refitted (Refit refuses them).

==== Instancing: TLAS over BLASes ([layout.tlas], [tlas]) ============================================

    BVH track, car;  track.BuildHQ( ... );  car.Build( ... );     // BLASes: built once (or refitted)
    BVHBase* blas[2] = { &track, &car };  BLASInstance inst[11] = { BLASInstance( 0 ) };
    for (int i = 1; i < 11; i++) inst[i].blasIdx = 1, inst[i].transform = carPose[i];  // per frame
    tlas.Build( inst, 11, blas, 2 );  tlas.Intersect( ray );   // rebuild per frame: ~0.3 ms / 1000 inst.
    Hit: ray.hit.inst (or the top INST_IDX_BITS bits of prim), prim is the BLAS's triangle, t in world
    units. A BLAS may be a BVH (triangles or custom geometry), BVH_SoA, BVH4_CPU, BVH8_CPU or another
    TLAS; instance i is traced when ( ray.mask & inst[i].mask ) != 0. Double precision: BLASInstanceEx
    over BVH_Double BLASes, BVH_Double::Build( instances, n, blasList, m ), traced with RayEx.
    On the GPU: TLAS_GPU ([layout.gpu], [tlas.gpu]) over BVH_GPU / BVH4_GPU / BVH8_CWBVH BLASes, traced
    by the kernels trace_tlas / occluded_tlas (kernels/README.md: the four buffers and their packing).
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
/// each). Only the first 12 bytes of every vertex are read. The builders need 4-byte alignment (data
/// and stride; BuildAVX: 16). operator[] gives a bvhvec4 reference, so it is for 16-byte aligned data
/// with a stride that is a multiple of 16 only; the library itself reads the three floats.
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
namespace detail {
// x, y, z of vertex i of a slice, without forming a bvhvec4 reference (which needs 16-byte alignment).
inline const float* VertexAt( const bvhvec4slice& v, size_t i ) { return (const float*)( v.data + (size_t)v.stride * i ); }
inline bvhvec3 Vec3At( const bvhvec4slice& v, size_t i ) { const float* p = VertexAt( v, i ); return bvhvec3( p[0], p[1], p[2] ); }
}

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
		LAYOUT_CWBVH = 10, LAYOUT_TLAS_GPU = 11
	};
	BVHBase( BVHContext ctx = {} ) : context( ctx ) { lastError[0] = 0; }
	/// The message of the most recent failure of this object, "" if there was none.
	const char* LastError() const { return lastError; }
	float c_trav = C_TRAV, c_int = C_INT;    // SAH costs the builders use (defaults from the macros)
	bvhvec3 aabbMin = bvhvec3( 1e30f, 1e30f, 1e30f ), aabbMax = bvhvec3( -1e30f, -1e30f, -1e30f );  // root bounds
	uint32_t triCount = 0;                   // primitives given to Build
	uint32_t idxCount = 0;                   // primitive references in the tree (see odd input)
	uint32_t buildThreads = 0;               // threads a build may use; 0: all hardware threads (one below 20000 triangles / 1000 TLAS instances)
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
namespace detail { struct Maintenance; }  // refit, leaf operations, conversions, Save/Load ([refit] .. [io])
namespace detail { struct TLASPairs; }    // a TLAS's nodes in BVH_SoA's pair form, which it traverses ([tlas])
class BVH_Verbose;
struct BLASInstance;  // [layout.tlas]
/// Optimize progress: called after every round with the SAH so far; return false to stop early.
typedef bool ( *OptimizeProgress )( uint32_t round, uint32_t rounds, float sah, void* userdata );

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
	/// TLAS over instances of the BLASes in blasList ([tlas]): calls instances[i].Update, then the
	/// binned record builder of BuildAVX (full sweep with useFullSweep) over the world boxes, pricing
	/// an instance as a BLAS traversal: one instance per leaf, unless instances share a box. Both
	/// arrays stay borrowed until the next Build. The TLAS also keeps its nodes in BVH_SoA's pair form
	/// (64 bytes per interior node), which its traversal reads; they are remade whenever the nodes
	/// change through the API (Compact, CombineLeafs, Optimize, copies). After editing bvhNode by hand,
	/// Build again.
	void Build( BLASInstance* instances, uint32_t instCount, BVHBase** blasList, uint32_t blasCount );
	/// True if any triangle comes within r of pos (closest-point distance <= r); triangles only.
	bool IntersectSphere( const bvhvec3& pos, const float r ) const;
	/// Midpoint splits on the longest centroid axis: the fastest build, for short-lived trees.
	void BuildQuick( const bvhvec4* vertices, uint32_t primCount );
	void BuildQuick( const bvhvec4slice& vertices );
	/// Build's algorithm with AVX2 binning over 32-byte fragment records ([build.avx]): the same bins
	/// and tree quality (costs equal up to rounding), faster. Vertices must be 16-byte aligned with a
	/// stride that is a multiple of 16; otherwise it fails (LastError) and leaves an empty tree.
	/// Compiled without AVX2 (no __AVX2__, or TINYBVH_NO_SIMD) it gives Build's tree exactly, after the
	/// same alignment check. Multithreaded like Build, the same tree for every thread count.
	void BuildAVX( const bvhvec4* vertices, uint32_t primCount );
	void BuildAVX( const bvhvec4slice& vertices );
#ifndef NO_INDEXED_GEOMETRY
	void BuildAVX( const bvhvec4* vertices, const uint32_t* indices, uint32_t primCount );
	void BuildAVX( const bvhvec4slice& vertices, const uint32_t* indices, uint32_t primCount );
#endif
	/// SBVH (Stich, Friedrich, Dietrich 2009, "Spatial Splits in Bounding Volume Hierarchies"),
	/// [build.sbvh]: exact object splits, spatial splits with hqbvhbins bins, reference unsplitting, at most
	/// (1 + hqSlack) x primitives references. A triangle may sit in several leaves (idxCount can exceed
	/// triCount; leaf boxes bound the clipped parts), so the tree is not refittable (refittable = false).
	void BuildHQ( const bvhvec4* vertices, uint32_t primCount );
	void BuildHQ( const bvhvec4slice& vertices );
#ifndef NO_INDEXED_GEOMETRY
	void BuildHQ( const bvhvec4* vertices, const uint32_t* indices, uint32_t primCount );
	void BuildHQ( const bvhvec4slice& vertices, const uint32_t* indices, uint32_t primCount );
#endif

	/// Closest hit: updates ray.hit when a primitive is hit at 0 < t < ray.hit.t. Returns the number
	/// of traversal steps, a cost figure: nodes visited; with SSE a step from an interior node tests
	/// the two levels below it, so about half the nodes a one-level walk visits (BVH_SoA counts the
	/// same steps on the same tree; a TLAS adds its BLASes' steps). Thread-safe: many threads may
	/// trace one BVH.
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
	/// End-point overlap (Aila, Karras, Laine 2013): per node, the triangle area outside its subtree
	/// that lies inside its box, weighted like SAH and divided by the total triangle area. Triangles
	/// only (0 for custom geometry); O(n log n)-ish, for measurements, not per frame.
	float EPOCost() const;

	/// Bottom-up bounds update after the vertices moved (same triangles, same order; plain, indexed
	/// or custom geometry), in one reverse pass over the depth-first node array ([refit]). Refuses
	/// (false, LastError) when refittable is false (BuildHQ, TLAS) and when the node array has holes or
	/// is not parent-before-child (only hand-edited trees: call Compact first). Unusable primitives
	/// (NaN vertices) keep their place but add nothing to the boxes; it then returns false: rebuild.
	bool Refit();
	/// Reinsertion (Bittner, Hapala, Havran 2013) alternating with treelet restructuring (Karras,
	/// Aila 2013) through a BVH_Verbose and back, then CombineLeafs(); the result replaces the tree
	/// only if its SAHCost() is lower. See BVH_Verbose::Optimize for the arguments. Single-threaded.
	/// samurai_monastry (tinybvh_bench_optimize): Build's SAH 31.59 -> 25.58 (-19.0%) in 0.2-0.3 s, an
	/// 8-bin binned tree's 33.45 -> 25.66 (-23.3%) in ~0.3 s, BuildHQ's 25.92 -> 24.17 in 0.3-0.4 s.
	bool Optimize( uint32_t iterations = 25, bool extreme = false, OptimizeProgress progress = nullptr, void* userdata = nullptr );
	/// Collapses every subtree that costs no less (SAH) than one leaf of at most maxPrims primitives.
	bool CombineLeafs( uint32_t maxPrims = 16 );
	/// Splits leaves of more than maxPrims primitives (object median on the longest axis).
	bool SplitLeafs( uint32_t maxPrims = 1 );
	/// Repacks nodes and indices depth first, children after parents, no holes (what builders make).
	bool Compact();
	/// The canonical layout (pairs at leftFirst, node 1 unused, depth first) from a verbose tree.
	bool ConvertFrom( const BVH_Verbose& original );
	/// Writes the tree to a file (format: [io]). False with LastError on failure or custom geometry.
	bool Save( const char* fileName ) const;
	/// Reads a file written by Save for exactly these vertices (and indices): checks magic, format
	/// version, layout, counts, checksums, a fingerprint of the vertices and the tree itself. On any
	/// mismatch: false, LastError says why, and the BVH is left empty and usable.
	bool Load( const char* fileName, const bvhvec4* vertices, uint32_t primCount );
#ifndef NO_INDEXED_GEOMETRY
	bool Load( const char* fileName, const bvhvec4* vertices, const uint32_t* indices, uint32_t primCount );
#endif

	// Data that users read. Owned by the BVH except verts / vertIdx (yours, borrowed).
	bvhvec4slice verts;                      // triangle vertices (empty for custom geometry)
	const uint32_t* vertIdx = nullptr;       // 3 per triangle when indexed, else nullptr
	BVHNode* bvhNode = nullptr;              // the nodes; root at 0
	uint32_t* primIdx = nullptr;             // primitive indices, referenced by leaves
	Fragment* fragment = nullptr;            // per-primitive boxes from the last build
	uint32_t usedNodes = 0;                  // node slots in use (node 1 counts; see above)
	uint32_t allocatedNodes = 0;
	uint32_t hqbvhbins = HQBVHBINS;          // spatial-split bins for BuildHQ (2..128; object splits are exact)
	bool hqHalfBins = false;                 // BuildHQ: odd levels use hqbvhbins + 1 bins ("half bin counts")
	float hqSlack = 0.5f;                    // BuildHQ: spatial splits add at most hqSlack x primitives references (0..4)
	bool useFullSweep = false;               // Build: exact full-sweep SAH over sorted centroids ([build.sweep])
	bool refittable = true;                  // false after BuildHQ: leaves hold clipped parts; Refit refuses
	bool (*customIntersect)( Ray&, const unsigned ) = nullptr;
	bool (*customIsOccluded)( const Ray&, const unsigned ) = nullptr;
	void ( *customGetAABB )( const unsigned, bvhvec3&, bvhvec3& ) = nullptr;
	BLASInstance* instList = nullptr;        // TLAS: the instances (borrowed), else nullptr
	BVHBase** blasList = nullptr;            // TLAS: the BLASes (borrowed)
	uint32_t blasCount = 0;
	bool isTLAS() const { return instList && !verts && !customGetAABB; }  // a later Build of triangles ends it

private:
	friend struct detail::Builder;
	friend struct detail::Maintenance;
	uint32_t allocatedPrims = 0;             // capacity of primIdx / fragment
	BVHNode* scratchNode = nullptr;          // build-time node slots (2 per primitive); kept from the 2nd build on
	size_t scratchSlots = 0;                 // capacity of scratchNode
	uint32_t rebuilds = 0;                   // builds of this object (see Builder::Finish)
	detail::TLASPairs* tlasPairs = nullptr;  // TLAS only: the nodes again, as pairs ([tlas])
	void RefreshTLASPairs();                 // remakes tlasPairs after the nodes changed ([tlas])
	void Release();
	void CopyFrom( const BVH& other );
	void CopySettings( const BVH& other );
	bool Reserve( uint32_t prims );
};

// ==== [layout.tlas] ================================================================================

/// One placement of a BLAS in a TLAS. Convention: transform maps BLAS (object) space to world
/// space, row-major, column vectors: world = transform * (object, 1), translation in cells 3, 7, 11
/// (the bvhmat4 convention). Update (called by the TLAS build) computes invTransform and the world
/// box (the 8 transformed corners of the BLAS box). A singular or non-finite transform (or one
/// whose inverse is not finite) is rejected: Update returns false, the box is left empty and the
/// instance is never hit; BVH::Build( instances, ... ) then reports it through LastError.
/// Hits: ray.hit.inst (INST_IDX_BITS == 32) or the top INST_IDX_BITS bits of ray.hit.prim hold the
/// instance index; t is in world units (the BLAS-space ray is not renormalised).
struct BLASInstance
{
	BLASInstance( uint32_t blasIndex = 0 ) : blasIdx( blasIndex ) {}
	bvhmat4 transform;                       // object to world
	bvhmat4 invTransform;                    // world to object (written by Update)
	bvhvec3 aabbMin = bvhvec3( 1e30f, 1e30f, 1e30f );  // world bounds (written by Update)
	uint32_t blasIdx = 0;                    // index into the TLAS build's blasList
	bvhvec3 aabbMax = bvhvec3( -1e30f, -1e30f, -1e30f );
	uint32_t mask = 0xFFFFFFFFu;             // the instance is traced when ( ray.mask & mask ) != 0
	/// Inverse and world box for this blas (BVH, BVH_SoA, BVH4_CPU, BVH8_CPU or a TLAS). False:
	/// singular / non-finite transform or an unsupported layout (box left empty).
	bool Update( BVHBase* blas );
};

#ifndef NO_DOUBLE_PRECISION_SUPPORT
class BVH_Double;
/// Double-precision instance (also called InstanceEx): the same convention as BLASInstance, with
/// 4x4 doubles, for a TLAS over BVH_Double BLASes: BVH_Double::Build( instances, n, blasList, m ).
struct BLASInstanceEx
{
	BLASInstanceEx( uint64_t blasIndex = 0 ) : blasIdx( blasIndex ) {}
	double transform[16] = { 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1 };
	double invTransform[16] = { 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1 };
	bvhdbl3 aabbMin = bvhdbl3( 1e300, 1e300, 1e300 ), aabbMax = bvhdbl3( -1e300, -1e300, -1e300 );
	uint64_t blasIdx = 0;
	uint32_t mask = 0xFFFFFFFFu;
	bool Update( const BVH_Double* blas );   // as BLASInstance::Update, in double
};
typedef BLASInstanceEx InstanceEx;
#endif

namespace detail {
int32_t TLASIntersect( const BVH& tlas, const TLASPairs* pairs, Ray& ray );  // [tlas]: what BVH::Intersect runs for a TLAS
bool TLASIsOccluded( const BVH& tlas, const TLASPairs* pairs, const Ray& ray );
#ifndef NO_DOUBLE_PRECISION_SUPPORT
int32_t TLASIntersect( const BVH_Double& tlas, RayEx& ray );
bool TLASIsOccluded( const BVH_Double& tlas, const RayEx& ray );
void InstanceBoxEx( const unsigned i, bvhdbl3& bmin, bvhdbl3& bmax );  // the double TLAS's box input
#endif
// INST_IDX_BITS is ABI (the layout of Intersection): every translation unit references the check
// symbol of its own value, which only the implementation defines, so units built with a different
// value fail to link instead of misreading hits.
template <int BITS> struct InstIdxBitsCheck { static const int value; };
template <> const int InstIdxBitsCheck<INST_IDX_BITS>::value;
#if defined( __GNUC__ )
__attribute__( ( used ) ) static const int* const instIdxBitsRef = &InstIdxBitsCheck<INST_IDX_BITS>::value;
#else
[[maybe_unused]] static const int* const instIdxBitsRef = &InstIdxBitsCheck<INST_IDX_BITS>::value;
#endif
} // namespace detail

// ==== [layout.verbose] =============================================================================

/// Binary BVH with parent pointers and free node slots: the working form of the optimizer and of
/// leaf operations, where subtrees move. Not for tracing; convert back with BVH::ConvertFrom.
/// Root at index 0; a node's children can sit anywhere (no pair rule).
namespace detail {

// ConvertedBuilds<Layout>: the public Build / BuildHQ / BuildAVX overloads of every layout that is
// made by converting a binary BVH (BVH_Verbose, MBVH, BVH4_CPU, BVH8_CPU, and any other such layout:
// BVH_SoA, the GPU layouts). Each overload builds the layout's member 'bvh' with the same-named BVH call, then
// calls layout.ConvertFrom( layout.bvh ). Use: class X : public BVHBase, public
// detail::ConvertedBuilds<X> { ... BVH bvh; void ConvertFrom( const BVH& ); ... };
// Source is a template parameter only so that a BVH call is looked up when it is used: a layout
// compiles even while BVH lacks one of them.
template <class Layout, class Source = BVH> class ConvertedBuilds
{
public:
	void Build( const bvhvec4* vertices, uint32_t primCount ) { Run( [&]( Source& b ) { b.Build( vertices, primCount ); } ); }
	void Build( const bvhvec4slice& vertices ) { Run( [&]( Source& b ) { b.Build( vertices ); } ); }
	void BuildHQ( const bvhvec4* vertices, uint32_t primCount ) { Run( [&]( Source& b ) { b.BuildHQ( vertices, primCount ); } ); }
	void BuildHQ( const bvhvec4slice& vertices ) { Run( [&]( Source& b ) { b.BuildHQ( vertices ); } ); }
	void BuildAVX( const bvhvec4* vertices, uint32_t primCount ) { Run( [&]( Source& b ) { b.BuildAVX( vertices, primCount ); } ); }
	void BuildAVX( const bvhvec4slice& vertices ) { Run( [&]( Source& b ) { b.BuildAVX( vertices ); } ); }
#ifndef NO_INDEXED_GEOMETRY
	void Build( const bvhvec4* vertices, const uint32_t* indices, uint32_t primCount ) { Run( [&]( Source& b ) { b.Build( vertices, indices, primCount ); } ); }
	void Build( const bvhvec4slice& vertices, const uint32_t* indices, uint32_t primCount ) { Run( [&]( Source& b ) { b.Build( vertices, indices, primCount ); } ); }
	void BuildHQ( const bvhvec4* vertices, const uint32_t* indices, uint32_t primCount ) { Run( [&]( Source& b ) { b.BuildHQ( vertices, indices, primCount ); } ); }
	void BuildHQ( const bvhvec4slice& vertices, const uint32_t* indices, uint32_t primCount ) { Run( [&]( Source& b ) { b.BuildHQ( vertices, indices, primCount ); } ); }
	void BuildAVX( const bvhvec4* vertices, const uint32_t* indices, uint32_t primCount ) { Run( [&]( Source& b ) { b.BuildAVX( vertices, indices, primCount ); } ); }
	void BuildAVX( const bvhvec4slice& vertices, const uint32_t* indices, uint32_t primCount ) { Run( [&]( Source& b ) { b.BuildAVX( vertices, indices, primCount ); } ); }
#endif
private:
	template <class F> void Run( F&& build )
	{
		Layout& self = static_cast<Layout&>( *this );
		Source& source = self.bvh;
		build( source );
		self.ConvertFrom( source );
	}
};

} // namespace detail

class BVH_Verbose : public BVHBase, public detail::ConvertedBuilds<BVH_Verbose>
{
public:
	/// 48 bytes. Bounds sit at the same offsets as in BVH::BVHNode (0 and 16). Interior when
	/// triCount == 0 (children left, right), else a leaf over primIdx[firstTri .. firstTri + triCount).
	/// height: edges to the deepest leaf below (the optimizer keeps trees within TINYBVH_MAX_DEPTH).
	struct BVHNode
	{
		bvhvec3 aabbMin; uint32_t left;
		bvhvec3 aabbMax; uint32_t right;
		uint32_t triCount, firstTri, parent, height;
		bool isLeaf() const { return triCount > 0; }
	};
	BVH_Verbose( BVHContext ctx = {} ) : BVHBase( ctx ), bvh( ctx ) { layout = LAYOUT_BVH_VERBOSE; }
	BVH_Verbose( const BVH_Verbose& ) = delete;
	BVH_Verbose& operator=( const BVH_Verbose& ) = delete;
	~BVH_Verbose();

	/// Copies the tree (nodes and indices) of a BVH, and the BVH itself into bvh unless it is that
	/// member; vertices stay borrowed. False on out of memory. Build / BuildHQ / BuildAVX (the four
	/// overloads each, detail::ConvertedBuilds) build bvh and convert it.
	bool ConvertFrom( const BVH& original );
	/// Closest hit / any hit, as BVH::Intersect / IsOccluded on the same tree (the same box and
	/// triangle tests, nodes read through left / right): to check an edited tree, not for speed.
	int32_t Intersect( Ray& ray ) const;
	bool IsOccluded( const Ray& ray ) const;
	/// Insertion-based optimisation (Bittner, Hapala, Havran 2013, "Fast Insertion-Based
	/// Optimization of Bounding Volume Hierarchies"): each round first restructures every treelet of
	/// 7 leaves whose area sum a better topology lowers (Karras, Aila 2013, bottom-up), then removes
	/// the 15% of interior nodes with the worst area inefficiency and reinserts their two subtrees
	/// where a branch-and-bound search finds the lowest SAH. A change that would raise the SAH is not
	/// made (or undone), so SAHCost() never rises; depth stays within TINYBVH_MAX_DEPTH; the result is
	/// deterministic. Runs at most 'iterations' rounds and stops once a round gains less than 0.01%.
	/// extreme: 25% per round, and every such node (and its children) is also moved as a whole: a
	/// little lower SAH, 2-3x the time. progress, when set, is called after every round.
	bool Optimize( uint32_t iterations = 25, bool extreme = false, OptimizeProgress progress = nullptr, void* userdata = nullptr );
	float SAHCost( uint32_t nodeIdx = 0 ) const;  // as BVH::SAHCost
	/// Parent links, child boxes inside parents, leaf ranges in primIdx, depth. False with a reason.
	bool Validate( std::string* reason = nullptr ) const;

	BVHNode* bvhNode = nullptr;              // the nodes; root at 0
	uint32_t* primIdx = nullptr;             // primitive indices, referenced by leaves
	uint32_t usedNodes = 0, allocatedNodes = 0;
	bvhvec4slice verts;                      // borrowed from the BVH it came from
	const uint32_t* vertIdx = nullptr;
	void ( *customGetAABB )( const unsigned, bvhvec3&, bvhvec3& ) = nullptr;
	bool refittable = true;                  // carried over from the BVH (false for SBVH trees)
	BVH bvh;                                 // the binary BVH this tree was made from (see ConvertFrom)

private:
	friend struct detail::Maintenance;
	void Release();
};

// ==== [layout.mbvh] ================================================================================

namespace detail {
/// The cost model of the SAH-optimal collapse (MBVH::ConvertFrom with leafPrims > 0): a wide node
/// costs kNodeCost times its surface area, a leaf its area times Leaf( prims ), paid per block of 4
/// triangles (the CPU layouts' leaf blocks), two blocks tested at once (AVX) at kPairCost.
/// Measured with BVH8_CPU over BuildHQ trees (bench_wide: samurai_monastry outside and inside,
/// bunny, 27 bunnies; best of 15 passes): node 1, block 1, pair 1.3 is 2-16% faster than the greedy
/// collapse; a pair at 1.6 or 2, a block at 0.5 or 1.5, or a node at 1.5 gain less.
struct WideCollapseCost
{
	static constexpr double kNodeCost = 1.0, kBlockCost = 1.0, kPairCost = 1.3;
	static double Leaf( uint32_t prims )
	{
		const uint32_t blocks = ( prims + 3 ) / 4;
		return ( blocks / 2 ) * kPairCost + ( blocks & 1 ) * kBlockCost;
	}
};
} // namespace detail

/// MBVH<M> (M = 4 or 8): the binary BVH collapsed into an M-wide tree, each node taking the children
/// of its largest-area descendants until it has M ("Getting Rid of Packets", Wald, Benthin, Boulos
/// 2008; "Shallow Bounding Volume Hierarchies", Dammertz et al. 2008), or, for the CPU wide layouts,
/// by the SAH-optimal collapse of Ylitie et al. 2017 (see ConvertFrom). The general wide tree that
/// every wide layout (BVH4_CPU, BVH8_CPU, BVH4_GPU, BVH8_CWBVH) converts from. Leaves reference
/// bvh.primIdx; no leaf of the source is split. Traversal here is plain
/// C++ with the watertight triangle test: the same hits as BVH::Intersect; it is the reference the
/// CPU layouts are checked against, not the fast path.
template <int M> class MBVH : public BVHBase, public detail::ConvertedBuilds<MBVH<M>>
{
	static_assert( M >= 2 && M <= 32, "MBVH width must be 2..32" );
public:
	/// 64 bytes for M = 4, 80 for M = 8. The first 32 bytes have the layout of BVH::BVHNode.
	/// Interior (triCount == 0): childCount children at mbvhNode[child[0 .. childCount)], all of them
	/// allocated together, so child[i] == child[0] + i; slots childCount .. M - 1 are 0. Leaf
	/// (triCount > 0): bvh.primIdx[firstTri .. firstTri + triCount). An interior node with no
	/// children is the root of an empty tree. Children always have larger indices than their parent.
	struct MBVHNode
	{
		bvhvec3 aabbMin; uint32_t firstTri;
		bvhvec3 aabbMax; uint32_t triCount;
		uint32_t child[M];
		uint32_t childCount;
		uint32_t dummy[( ( 30 - M ) & 3 ) + 1];  // pads the node to a multiple of 16 bytes
		bool isLeaf() const { return triCount > 0; }
	};
	MBVH( BVHContext ctx = {} ) : BVHBase( ctx ), bvh( ctx ) { layout = LAYOUT_MBVH; }
	MBVH( const MBVH& ) = delete;            // no copies (yet): convert again from a copy of bvh
	MBVH& operator=( const MBVH& ) = delete;
	~MBVH();
	/// Collapses source (copied into bvh first unless it is bvh itself). Build/BuildHQ/BuildAVX (from
	/// detail::ConvertedBuilds) build bvh and call this. False (LastError) when out of memory.
	/// leafPrims 0 keeps the source's leaves (greedy collapse by area). leafPrims > 0: the SAH-optimal
	/// collapse, which may also turn a subtree of at most leafPrims primitives whose references are
	/// contiguous in bvh.primIdx (true of every builder's tree) into one leaf, where its cost model
	/// (4-triangle blocks, see [convert.wide]) says that is cheaper.
	bool ConvertFrom( const BVH& source, uint32_t leafPrims = 0 );
	/// Closest hit, the same answer as BVH::Intersect; returns the number of nodes visited.
	int32_t Intersect( Ray& ray ) const;
	bool IsOccluded( const Ray& ray ) const;
	/// Recomputes every box from the current vertices (same triangle count, same order), in bvh
	/// (BVH::Refit) and in this tree; the topology is kept. False, with LastError, where BVH::Refit
	/// refuses (e.g. after BuildHQ); then nothing changed.
	bool Refit();
	/// Save writes bvh (BVH::Save: its format and checks); Load reads it back for these vertices and
	/// collapses it again (leafPrims as for ConvertFrom). False with LastError as BVH::Save / Load;
	/// a failed Load leaves the tree empty and usable.
	bool Save( const char* fileName ) const;
	bool Load( const char* fileName, const bvhvec4* vertices, uint32_t primCount, uint32_t leafPrims = 0 );
#ifndef NO_INDEXED_GEOMETRY
	bool Load( const char* fileName, const bvhvec4* vertices, const uint32_t* indices, uint32_t primCount, uint32_t leafPrims = 0 );
#endif
	float SAHCost() const;                   // the BVH::SAHCost formula over the wide tree
	int32_t NodeCount() const;               // nodes reachable from the root (leaves included)
	int32_t LeafCount() const;
	/// Every primitive reference of bvh exactly once, children inside their parent, children
	/// allocated contiguously after their parent. False with a reason.
	bool Validate( std::string* reason = nullptr ) const;

	BVH bvh;                                 // the binary BVH this tree was collapsed from
	MBVHNode* mbvhNode = nullptr;            // root at 0
	uint32_t usedNodes = 0, allocatedNodes = 0;
};

// ==== [layout.soa] =================================================================================

namespace detail {
/// A leaf block of BVH_SoA, BVH4_CPU and BVH8_CPU, 160 bytes: 4 triangles in SoA form, v[k][a][i]
/// coordinate a of vertex k of lane i. prim[i]: the triangle of lane i; the top bit of prim[0]
/// (CONTINUE_BIT) says that the next block belongs to the same leaf. An unused lane, and the lane
/// of a degenerate triangle (which the BVH never hits), repeats a used lane of its block, vertices
/// and prim; a block without one is zero. Tested 4 (with AVX 8) triangles at once by the BVH's
/// watertight test in SIMD (IntersectLanes, [trav.wide]).
struct TINYBVH_ALIGNED( 32 ) WideLeafBlock
{
	static const uint32_t CONTINUE_BIT = 0x80000000u;
	float v[3][3][4];
	uint32_t prim[4];
};
} // namespace detail

/// BVH_SoA: the binary BVH with both child boxes of an interior node stored in that node, per axis
/// as [left min, left max, right min, right max] (structure of arrays), so one 64-byte line gives
/// the ray everything it needs for a step (one level per step, one node read) and the SSE slab
/// test reads its operands without the transposes BVH needs (the node of Aila and Laine 2009,
/// "Understanding the Efficiency of Ray Traversal on GPUs", which stores the child boxes in the
/// parent; original tinybvh's BVH_SoA).
/// Leaves are not nodes: a child reference carries the leaf, so a leaf costs no node fetch. A
/// triangle leaf is a run of 4-triangle blocks (detail::WideLeafBlock, as in BVH4_CPU / BVH8_CPU),
/// tested 4 or 8 triangles at once with the BVH's watertight test in SIMD: same boxes, same order,
/// and a ray is inside or outside a triangle exactly where BVH::Intersect says (a ray through an
/// edge or a vertex is decided in double, as the BVH decides it); elsewhere t, u, v are computed in
/// float and differ from the BVH's in the last bits. As the blocks make a leaf of up to 8 triangles
/// about as cheap as one node step, ConvertFrom makes subtrees of up to 16 triangles one leaf where
/// that lowers the cost (an SAH with the wide layouts' leaf costs, see kSoACollapse): bvhNode has
/// fewer nodes than bvh. Custom geometry: bvh's tree as it is, leaves over primitive references,
/// and the BVH's callbacks (the very hits of bvh.Intersect). Without SSE (TINYBVH_NO_SIMD or a
/// non-x86 target) the same layout is traced with the scalar slab test and the block test on plain
/// arrays.
class BVH_SoA : public BVHBase, public detail::ConvertedBuilds<BVH_SoA>
{
public:
	/// 64 bytes. Child c (0 left, 1 right): box x in xxxx[2c .. 2c+1] (min, max), y, z likewise;
	/// count[c] == 0: interior, node index child[c]; count[c] > 0: a leaf of count[c] primitives,
	/// triangles in block[child[c] ..] (its blocks: ( count[c] + 3 ) / 4), custom geometry over
	/// bvh.primIdx[child[c] .. child[c] + count[c]).
	struct TINYBVH_ALIGNED( 64 ) BVHNode
	{
		float xxxx[4], yyyy[4], zzzz[4];
		uint32_t child[2], count[2];
	};
	BVH_SoA( BVHContext ctx = {} ) : BVHBase( ctx ), bvh( ctx ) { layout = LAYOUT_BVH_SOA; }
	BVH_SoA( const BVH_SoA& ) = delete;      // no copies: convert again from a copy of bvh
	BVH_SoA& operator=( const BVH_SoA& ) = delete;
	~BVH_SoA();
	using detail::ConvertedBuilds<BVH_SoA>::Build;  // Build / BuildHQ / BuildAVX: build bvh, convert
#ifndef NO_CUSTOM_GEOMETRY
	/// Custom geometry: as BVH::Build( getAABB, count ); set bvh.customIntersect / customIsOccluded.
	void Build( void ( *getAABB )( const unsigned i, bvhvec3& bmin, bvhvec3& bmax ), uint32_t primCount );
#endif
	/// Converts source (copied into bvh first unless it is bvh itself). False (LastError) when out
	/// of memory; the layout is then empty and every ray misses.
	bool ConvertFrom( const BVH& source );
	/// Closest hit, the answer of bvh.Intersect (t, u, v in float: see above); returns the
	/// traversal steps (one per node or leaf visited).
	int32_t Intersect( Ray& ray ) const;
	bool IsOccluded( const Ray& ray ) const;
	/// After the vertices moved (same triangles, same order): bvh.Refit() and convert again. False
	/// (LastError) when that fails (see BVH::Refit).
	bool Refit();
	/// bvh.Optimize( iterations, extreme ) and convert again.
	bool Optimize( uint32_t iterations = 25, bool extreme = false );
	/// The file holds bvh (BVH::Save's format); Load reads it for these vertices and converts.
	bool Save( const char* fileName ) const;
	bool Load( const char* fileName, const bvhvec4* vertices, uint32_t primCount );

	BVH bvh;                                 // the binary BVH this layout was converted from
	BVHNode* bvhNode = nullptr;              // interior nodes; the root at 0 unless rootCount > 0
	detail::WideLeafBlock* block = nullptr;  // the triangle leaves (nullptr for custom geometry)
	uint32_t rootCount = 0;                  // > 0: the whole tree is one leaf of rootCount primitives,
	                                         // from block 0 or primitive reference 0
	uint32_t usedNodes = 0, allocatedNodes = 0, usedBlocks = 0, allocatedBlocks = 0;
	/// Bytes of this layout's own arrays (nodes and leaf blocks), without bvh.
	size_t UsedBytes() const { return (size_t)usedNodes * sizeof( BVHNode ) + (size_t)usedBlocks * sizeof( detail::WideLeafBlock ); }
};

// ==== [layout.bvh4cpu] =============================================================================

namespace detail {

/// What BVH4_CPU (W = 4) and BVH8_CPU (W = 8) share: one implementation, two widths. The nodes are
/// those of "Accelerated single ray tracing for wide vector units" (Fuetterling, Lojewski, Pfreundt,
/// Ebert 2017): the W child boxes of a node stored axis by axis, so one ray is tested against all W
/// boxes with a few W-wide instructions; children hit are visited nearest first (sorted by entry
/// distance). Leaves are inlined into their parent as references to blocks of 4 triangles in SoA
/// form, tested at once with the BVH's watertight test (Woop, Benthin, Wald 2013) in SIMD
/// (IntersectLanes): a ray is inside or outside a triangle exactly where BVH::Intersect says, and a
/// ray exactly through an edge or a vertex is decided in double as the BVH decides it, with its t,
/// u and v; elsewhere t is computed in float and differs from the BVH's in the last bits
/// (tests/test_wide.cpp). Traversal reads only the nodes and blocks (the blocks hold copies of the
/// vertices); bvh, under mbvh, still borrows the vertices, for Refit and conversion.
/// Without TINYBVH_NO_SIMD and with SSE (W = 4) or AVX (W = 8) at compile time the tests use SIMD;
/// otherwise the same loop runs on plain C++ arrays (slower, same results).
template <int W> class WideCPU : public BVHBase
{
public:
	/// W = 4: 128 bytes, W = 8: 256 bytes, 64-byte aligned.
	/// bounds[2a][i] / bounds[2a + 1][i]: min / max of child i on axis a (a = x, y, z). An unused
	/// slot has the empty box min = 1e30, max = -1e30, which no ray enters. child[i]: an interior
	/// child's node index, or LEAF_BIT | the first LeafBlock of a leaf child.
	struct TINYBVH_ALIGNED( 64 ) Node
	{
		float bounds[6][W];
		uint32_t child[W];
		uint32_t dummy[W];  // pads to a multiple of 64 bytes
	};
	typedef WideLeafBlock LeafBlock;
	static const uint32_t LEAF_BIT = 0x80000000u, CONTINUE_BIT = WideLeafBlock::CONTINUE_BIT;
	WideCPU( BVHContext ctx, BVHLayout id ) : BVHBase( ctx ), mbvh( ctx ) { layout = id; }
	WideCPU( const WideCPU& ) = delete;
	WideCPU& operator=( const WideCPU& ) = delete;
	~WideCPU();
	/// Collapses source into mbvh (copying it into bvh first unless it is bvh itself), then converts.
	/// False (LastError) when out of memory or for custom geometry (triangles only).
	bool ConvertFrom( const BVH& source );
	/// Converts an MBVH<W> (copied into mbvh unless it is mbvh itself).
	bool ConvertFrom( const MBVH<W>& source );
	/// Closest hit into ray.hit (0 < t < ray.hit.t); returns the number of nodes visited.
	int32_t Intersect( Ray& ray ) const;
	bool IsOccluded( const Ray& ray ) const;
	/// After the vertices moved (same triangles, same order): refits mbvh (and bvh) and converts
	/// again. False, with LastError, when that fails (see BVH::Refit).
	bool Refit();
	/// Optimises bvh (BVH::Optimize, same arguments) and converts again. (A template only so that
	/// it is compiled where it is used.)
	template <class Tree = BVH> bool Optimize( uint32_t iterations = 25, bool extreme = false )
	{
		Tree& tree = bvh;
		if (!tree.Optimize( iterations, extreme )) { Fail( tree.LastError() ); return false; }
		return ConvertFrom( tree );
	}
	/// Save writes bvh (BVH::Save: its format and checks); Load reads it back for these vertices and
	/// converts again (milliseconds per million triangles). False with LastError as BVH::Load.
	bool Save( const char* fileName ) const;
	bool Load( const char* fileName, const bvhvec4* vertices, uint32_t primCount );
#ifndef NO_INDEXED_GEOMETRY
	bool Load( const char* fileName, const bvhvec4* vertices, const uint32_t* indices, uint32_t primCount );
#endif
	/// Bytes of this layout's own arrays (nodes and leaf blocks), without mbvh and bvh.
	size_t UsedBytes() const { return (size_t)usedNodes * sizeof( Node ) + (size_t)usedBlocks * sizeof( LeafBlock ); }

	/// Subtrees of at most this many primitives may become one leaf when collapsing a BVH: the
	/// SAH-optimal collapse (MBVH::ConvertFrom) decides per subtree; the tree's own leaves are kept
	/// whatever their size. 8 (two blocks, tested at once by BVH8_CPU with AVX) rather than 4: fewer,
	/// fuller nodes, 1.2-1.3x faster on 1.9M triangles (27 bunnies) with the greedy collapse; with
	/// the SAH-optimal one 16 measures the same as 8 (bench_wide, samurai_monastry, bunny, 27 bunnies).
	uint32_t leafPrims = 8;
	MBVH<W> mbvh;                            // the wide tree this layout was converted from
	BVH& bvh = mbvh.bvh;                     // ... and the binary BVH under it
	Node* node = nullptr;                    // root at 0; always interior (a one-leaf tree gets a root)
	LeafBlock* block = nullptr;
	uint32_t usedNodes = 0, usedBlocks = 0, allocatedNodes = 0, allocatedBlocks = 0;
};

} // namespace detail

/// BVH4_CPU: 4-wide nodes, leaves of 4-triangle SoA blocks, traced with SSE (detail::WideCPU<4>); with
/// AVX at compile time, leaves of several blocks are tested two blocks at once.
class BVH4_CPU : public detail::WideCPU<4>, public detail::ConvertedBuilds<BVH4_CPU>
{
public:
	BVH4_CPU( BVHContext ctx = {} ) : WideCPU( ctx, LAYOUT_BVH4_CPU ) {}
};

// ==== [layout.bvh8cpu] =============================================================================

/// BVH8_CPU: 8-wide nodes, leaves of 4-triangle SoA blocks, traced with AVX (detail::WideCPU<8>). Without
/// AVX at compile time it runs the same traversal in plain C++.
class BVH8_CPU : public detail::WideCPU<8>, public detail::ConvertedBuilds<BVH8_CPU>
{
public:
	BVH8_CPU( BVHContext ctx = {} ) : WideCPU( ctx, LAYOUT_BVH8_CPU ) {}
};

// ==== [layout.double] ==============================================================================

#ifndef NO_DOUBLE_PRECISION_SUPPORT
/// BVH_Double: a binary BVH in double precision, traced with RayEx, for scenes that float cannot
/// hold (far from the origin, or huge extents with small detail). The tree is built by the binned
/// SAH builder in float over the primitives' double boxes taken relative to the scene's centre and
/// rounded outwards (so the topology is as good as float allows at the scene's own scale), then
/// every box is recomputed bottom-up in double from the primitives: traversal and the triangle test
/// (the watertight test of [trav.common], evaluated in double) never see a float. Precision: boxes
/// are exact double bounds of the primitives; hits are as precise as a double ray/triangle test.
/// A primitive whose box is NaN, infinite or beyond +-1e300 stays out of the tree (never hit).
class BVH_Double : public BVHBase
{
public:
	/// 64 bytes: the layout of BVH::BVHNode in double (the slab test reads both through one template).
	struct BVHNode
	{
		bvhdbl3 aabbMin; uint64_t leftFirst;
		bvhdbl3 aabbMax; uint64_t triCount;
		bool isLeaf() const { return triCount > 0; }
	};
	BVH_Double( BVHContext ctx = {} ) : BVHBase( ctx ) { layout = LAYOUT_BVH_DOUBLE; }
	BVH_Double( const BVH_Double& ) = delete;  // no copies: build again
	BVH_Double& operator=( const BVH_Double& ) = delete;
	~BVH_Double();
	/// Triangles: 3 bvhdbl3 per triangle (borrowed until the next Build). False (LastError) on failure.
	bool Build( const bvhdbl3* vertices, uint32_t primCount );
#ifndef NO_CUSTOM_GEOMETRY
	/// Custom geometry in double: getAABB(i, bmin, bmax); then set customIntersect / customIsOccluded
	/// (same contract as BVH's, with RayEx).
	bool Build( void ( *getAABB )( const unsigned i, bvhdbl3& bmin, bvhdbl3& bmax ), uint32_t primCount );
#endif
	/// Double-precision TLAS over instances of BVH_Doubles ([tlas]); as BVH's TLAS build (arrays
	/// borrowed; rejected instances reported through LastError). ray.hit.inst holds the instance.
	bool Build( BLASInstanceEx* instances, uint64_t instCount, BVH_Double** blasList, uint64_t blasCount );
	/// Closest hit into ray.hit (0 < t < ray.hit.t); returns the number of nodes visited.
	int32_t Intersect( RayEx& ray ) const;
	/// True if any primitive is hit at 0 < t < ray.hit.t.
	bool IsOccluded( const RayEx& ray ) const;
	/// Every primitive in the tree once, children inside their parents, leaves around their
	/// primitives (in double). False with a reason.
	bool Validate( std::string* reason = nullptr ) const;

	const bvhdbl3* verts = nullptr;          // 3 per triangle (yours, borrowed); nullptr for custom geometry
	BVHNode* bvhNode = nullptr;              // root at 0; children of an interior node at leftFirst, +1
	uint32_t* primIdx = nullptr;             // primitive indices, referenced by leaves
	uint32_t usedNodes = 0;
	bvhdbl3 aabbMinEx = bvhdbl3( 1e300, 1e300, 1e300 ), aabbMaxEx = bvhdbl3( -1e300, -1e300, -1e300 );  // root bounds in double
	bool (*customIntersect)( RayEx&, const unsigned ) = nullptr;
	bool (*customIsOccluded)( const RayEx&, const unsigned ) = nullptr;
	void ( *customGetAABB )( const unsigned, bvhdbl3&, bvhdbl3& ) = nullptr;
	BLASInstanceEx* instList = nullptr;      // TLAS: the instances (borrowed)
	BVH_Double** blasList = nullptr;         // TLAS: the BLASes (borrowed)
	uint64_t blasCount = 0;
	bool isTLAS() const { return instList && customGetAABB == detail::InstanceBoxEx; }  // a later Build ends it
private:
	bool BuildFrom( uint32_t primCount, bool instances = false );  // the shared build of both overloads (and of the TLAS)
	void Release();
};
#endif

// ==== [layout.gpu] =================================================================================
// The GPU layouts. Their node structs, the ray/hit records of the kernels and the traversal limits are
// written once, below, in the common subset of C++ and OpenCL C 1.2 (plain structs of 32-bit scalars,
// 16-byte aligned, no member functions). kernels/tinybvh_cl.h copies the text between the two
// "[gpu.shared.types]" marker lines (and the "[gpu.shared.trav]" block of [trav.gpu]) out of this
// file and prepends it, with #line directives, to the kernel source: the kernels read exactly the
// bytes these structs describe, and compiler messages point back into tiny_bvh.h. The OpenCL side
// defines uint32_t and TINYBVH_ALIGNED itself (kernels/tinybvh_prelude.cl).
// Versus BVH::Intersect: the same hits (tests/test_gpu_layouts.cpp, tests/test_kernels.cpp), except
// that the GPU triangle test runs in float: a triangle whose edge-function products underflow float
// (edges below ~1e-19 in ray-relative coordinates) is missed where the BVH's double test hits it.
// Triangles only (no custom geometry); the layouts copy the triangles, so they keep working after
// the vertex array is gone.
// [gpu.shared.types] begin
/// Limits of the GPU traversals (the kernels size their stacks with these). The converters refuse
/// (Fail) a tree that would need more: BVH_GPU pushes at most one entry per level, BVH4_GPU three,
/// BVH8_CWBVH one node group (Ylitie et al. 2017) per level.
enum GPULimits
{
	GPU_STACK_BVH2 = 64, GPU_STACK_BVH4 = 192, GPU_STACK_CWBVH = 64,
	GPU_CWBVH_MAX_LEAF = 3    // triangles per CWBVH leaf (the 3-bit unary count of the meta byte)
};
/// A triangle as every GPU layout stores it, in leaf order (no index indirection): 48 bytes. prim:
/// the index given to Build; last: 1 on the last triangle of a BVH4_GPU leaf (else 0).
typedef struct TINYBVH_ALIGNED( 16 ) GPUTriangle
{
	float v0x, v0y, v0z; uint32_t prim;
	float v1x, v1y, v1z; uint32_t last;
	float v2x, v2y, v2z; uint32_t pad;
} GPUTriangle;
/// BVH_GPU node, 64 bytes (Aila and Laine 2009, "Understanding the Efficiency of Ray Traversal on
/// GPUs"): the boxes of both children are in the parent, so one fetch decides where to go. A child
/// with count > 0 is a leaf over triangles [ref, ref + count); count == 0: interior, node index ref.
/// An empty child has the box (1e30, -1e30), which every ray misses.
typedef struct TINYBVH_ALIGNED( 16 ) GPUNode2
{
	float lminx, lminy, lminz; uint32_t left;
	float lmaxx, lmaxy, lmaxz; uint32_t right;
	float rminx, rminy, rminz; uint32_t leftCount;
	float rmaxx, rmaxy, rmaxz; uint32_t rightCount;
} GPUNode2;
/// BVH4_GPU node, 64 bytes: four child boxes quantised to 8 bits per plane on the grid
/// p + q * 2^(e - 127) per axis (p: parent minimum; e: biased exponent byte, x in bits 0..7, y 8..15,
/// z 16..23 of 'e'), rounded outward (never loses a hit). qlo[a] / qhi[a]: byte i = child i on axis
/// a. child[i]: 0 = empty, 0x80000000 (leaf flag) | block offset of the leaf's first GPUTriangle (triangles follow
/// until one has last == 1), else the block offset of the child node. Blocks are 16 bytes: nodes and
/// their leaves' triangles share one buffer, triangles right after their node ("inline").
typedef struct TINYBVH_ALIGNED( 16 ) GPUNode4
{
	float px, py, pz; uint32_t e;
	uint32_t child[4];
	uint32_t qlo[3], qhi[3];
	uint32_t pad[2];
} GPUNode4;
/// BVH8_CWBVH node, 80 bytes (Ylitie, Karras, Laine 2017, "Efficient Incoherent Ray Traversal on GPUs
/// Through Compressed Wide BVHs"): p and exponents as in GPUNode4 (e: x, y, z bytes; imask in the top
/// byte: bit i set when slot i is an interior child); interior children are nodes childBase + the
/// number of interior slots below i; meta byte i: 0 empty, interior 0b001 << 5 | (24 + i), leaf:
/// unary triangle count (0b001, 0b011, 0b111) << 5 | offset of its first triangle from triBase (0..23).
/// q[0..5]: qlo x (children 0-3, 4-7), qlo y, qlo z; q[6..11]: qhi x, y, z. Slots are assigned per
/// octant of the child's centre (the kernel visits slot i ^ octant-of-ray order, nearest first).
typedef struct TINYBVH_ALIGNED( 16 ) GPUNodeCW
{
	float px, py, pz; uint32_t eimask;
	uint32_t childBase, triBase, meta[2];
	uint32_t q[12];
} GPUNodeCW;
/// Ray record of the batch kernels, 32 bytes: origin, tmax (the query distance), direction (used as
/// given; t is in units of its length), mask (read by the TLAS kernels only: instance i is traced when
/// mask & its mask != 0, as Ray::mask on the CPU).
typedef struct TINYBVH_ALIGNED( 16 ) GPURay
{
	float ox, oy, oz, tmax;
	float dx, dy, dz; uint32_t mask;
} GPURay;
/// Closest-hit result, 16 bytes: a miss leaves t = tmax and prim = 0xFFFFFFFF.
typedef struct TINYBVH_ALIGNED( 16 ) GPUHit
{
	float t, u, v; uint32_t prim;
} GPUHit;
/// TLAS_GPU instance, 112 bytes, stored in the TLAS's leaf order (no indirection): the top three rows
/// of the BLASInstance's transform (object to world) and invTransform (world to object), row-major
/// (the last row of an accepted instance is 0 0 0 1); blas: index into the GPUBLAS table; mask: as
/// BLASInstance::mask; inst: the index of the BLASInstance, which a hit reports.
typedef struct TINYBVH_ALIGNED( 16 ) GPUInstance
{
	float transform[12];
	float invTransform[12];
	uint32_t blas, mask, inst, pad;
} GPUInstance;
/// What a GPUBLAS holds (GPUBLAS::layout).
enum GPUBLASLayout { GPU_BLAS_BVH2 = 0, GPU_BLAS_BVH4 = 1, GPU_BLAS_CWBVH = 2 };
/// One BLAS of a TLAS_GPU, 16 bytes: its layout and where its data starts in the shared buffer of
/// 16-byte blocks (TLAS_GPU::blasData): nodeBlock is its first node (BVH4_GPU: its whole block
/// buffer, nodes and triangles), triBlock its first GPUTriangle (BVH_GPU, BVH8_CWBVH).
typedef struct TINYBVH_ALIGNED( 16 ) GPUBLAS
{
	uint32_t layout, nodeBlock, triBlock, pad;
} GPUBLAS;
/// Closest-hit result of the TLAS kernels, 32 bytes: the hit (prim: the BLAS's triangle) and the
/// instance (a miss: t = tmax, prim = inst = 0xFFFFFFFF).
typedef struct TINYBVH_ALIGNED( 16 ) GPUInstHit
{
	GPUHit hit;
	uint32_t inst, pad[3];
} GPUInstHit;
// [gpu.shared.types] end
static_assert( sizeof( GPUTriangle ) == 48 && sizeof( GPUNode2 ) == 64 && sizeof( GPUNode4 ) == 64, "GPU layout sizes" );
static_assert( sizeof( GPUNodeCW ) == 80 && sizeof( GPURay ) == 32 && sizeof( GPUHit ) == 16, "GPU layout sizes" );
static_assert( sizeof( GPUInstance ) == 112 && sizeof( GPUBLAS ) == 16 && sizeof( GPUInstHit ) == 32, "GPU TLAS sizes" );

/// BVH_GPU: the binary BVH in the node format of GPUNode2, depth-first (the nearer-looking child
/// first), triangles copied in leaf order. ConvertFrom is a single pass over the BVH.
class BVH_GPU : public BVHBase, public detail::ConvertedBuilds<BVH_GPU>
{
public:
	BVH_GPU( BVHContext ctx = {} ) : BVHBase( ctx ), bvh( ctx ) { layout = LAYOUT_BVH_GPU; }
	BVH_GPU( const BVH_GPU& ) = delete;
	BVH_GPU& operator=( const BVH_GPU& ) = delete;
	~BVH_GPU();
	/// From a triangle BVH (copied into bvh unless it is bvh); false (LastError) on custom geometry,
	/// a too deep tree or no memory, leaving an empty layout that every ray misses.
	bool ConvertFrom( const BVH& source );
	/// CPU reference of the kernel: the same traversal code (the [gpu.shared.trav] block).
	int32_t Intersect( Ray& ray ) const;
	bool IsOccluded( const Ray& ray ) const;
	BVH bvh;                                 // the binary BVH this was converted from
	GPUNode2* bvhNode = nullptr;             // root at 0
	GPUTriangle* tris = nullptr;             // idxCount triangles in leaf order
	uint32_t usedNodes = 0;
private:
	void Release();
};

/// BVH4_GPU: MBVH<4> in GPUNode4 nodes with the triangles of each node's leaves right after it, in
/// one buffer of 16-byte blocks (bvh4Data, blocks of them).
class BVH4_GPU : public BVHBase, public detail::ConvertedBuilds<BVH4_GPU>
{
public:
	BVH4_GPU( BVHContext ctx = {} ) : BVHBase( ctx ), bvh( ctx ) { layout = LAYOUT_BVH4_GPU; }
	BVH4_GPU( const BVH4_GPU& ) = delete;
	BVH4_GPU& operator=( const BVH4_GPU& ) = delete;
	~BVH4_GPU();
	bool ConvertFrom( const BVH& source );   // collapses through MBVH<4>; false as BVH_GPU::ConvertFrom
	bool ConvertFrom( const MBVH<4>& source );
	int32_t Intersect( Ray& ray ) const;     // CPU reference of the kernel (shared code)
	bool IsOccluded( const Ray& ray ) const;
	BVH bvh;
	bvhvec4* bvh4Data = nullptr;             // nodes (4 blocks) and triangles (3 blocks); root at block 0
	uint32_t blocks = 0;
private:
	void Release();
};

/// BVH8_CWBVH: MBVH<8> in GPUNodeCW nodes (leaves of more than 3 triangles are split while
/// converting), triangles in a separate buffer, per node contiguous. Costly to convert: Save / Load
/// cache it for static scenes.
class BVH8_CWBVH : public BVHBase, public detail::ConvertedBuilds<BVH8_CWBVH>
{
public:
	BVH8_CWBVH( BVHContext ctx = {} ) : BVHBase( ctx ), bvh( ctx ) { layout = LAYOUT_CWBVH; }
	BVH8_CWBVH( const BVH8_CWBVH& ) = delete;
	BVH8_CWBVH& operator=( const BVH8_CWBVH& ) = delete;
	~BVH8_CWBVH();
	bool ConvertFrom( const BVH& source );   // collapses through MBVH<8>; false as BVH_GPU::ConvertFrom
	bool ConvertFrom( const MBVH<8>& source );
	int32_t Intersect( Ray& ray ) const;     // CPU reference of the kernel (shared code)
	bool IsOccluded( const Ray& ray ) const;
	/// Writes nodes and triangles with a header (format version, layout, counts, a checksum of the
	/// vertices) and a checksum of it all. Load reads it back for the same vertices (and indices);
	/// false, with LastError, on a missing, foreign, truncated, corrupt or stale file. bvh stays
	/// empty after Load.
	bool Save( const char* fileName ) const;
	bool Load( const char* fileName, const bvhvec4* vertices, uint32_t primCount );
#ifndef NO_INDEXED_GEOMETRY
	bool Load( const char* fileName, const bvhvec4* vertices, const uint32_t* indices, uint32_t primCount );
#endif
	BVH bvh;
	GPUNodeCW* bvh8Node = nullptr;           // root at 0
	GPUTriangle* bvh8Tris = nullptr;
	uint32_t usedNodes = 0, usedTris = 0;
private:
	void Release();
	bool LoadFile( const char* fileName, const bvhvec4slice& vertices, const uint32_t* indices, uint32_t primCount );
	uint64_t sourceHash = 0;                 // checksum of the vertices Save records
};

/// TLAS_GPU: instancing for the kernels. A TLAS (the BVH that BVH::Build( instances, ... ) makes on
/// the CPU) in GPUNode2 nodes whose leaves hold GPUInstances (leaf ref = first instance, count =
/// instances), over BLASes in any of the GPU layouts (BVH_GPU, BVH4_GPU, BVH8_CWBVH, mixed). Four
/// plain buffers, uploaded as they are (kernels/tinybvh_cl.h, TLASScene): tlasNode, instances, blas
/// (the GPUBLAS table) and blasData, every BLAS's nodes and triangles concatenated in 16-byte blocks
/// at the offsets its GPUBLAS records (each layout's own buffers, unchanged: their internal indices
/// are relative to those offsets). Two steps, so a per-frame TLAS rebuild does not repack BLASes:
///   gpu.SetBLASes( gpuBlases, m );                          // once, and whenever a BLAS changes
///   cpuTlas.Build( inst, n, cpuBlases, m ); gpu.ConvertFrom( cpuTlas );      // per frame
/// cpuBlases[i] is the BVH gpuBlases[i] was converted from (its member bvh): the instance boxes come
/// from it. Build( inst, n, gpuBlases, m ) does all of that with the BLASes' own bvh members.
/// Hits as the CPU TLAS: prim is the BLAS's triangle, ray.hit.inst (or the top INST_IDX_BITS bits of
/// prim) the instance, t in world units.
class TLAS_GPU : public BVHBase
{
public:
	TLAS_GPU( BVHContext ctx = {} ) : BVHBase( ctx ), tlas( ctx ) { layout = LAYOUT_TLAS_GPU; }
	TLAS_GPU( const TLAS_GPU& ) = delete;
	TLAS_GPU& operator=( const TLAS_GPU& ) = delete;
	~TLAS_GPU();
	/// Packs the BLASes (each a BVH_GPU, BVH4_GPU or BVH8_CWBVH; blasIdx indexes this list) into
	/// blas / blasData. False (LastError) on a null or other layout, or no memory: no BLAS then.
	bool SetBLASes( const BVHBase* const* blases, uint32_t count );
	/// TLAS nodes and instances from a CPU TLAS over the same list of BLASes (in their CPU form).
	/// False (LastError) when source is no TLAS, an instance's blasIdx is outside the SetBLASes list,
	/// the tree is deeper than GPU_STACK_BVH2, or on no memory; every ray then misses.
	bool ConvertFrom( const BVH& source );
	/// SetBLASes( blases ), the CPU TLAS (member tlas) over their member bvh, ConvertFrom( tlas ).
	/// The BLASes' bvh must hold their tree (not so after BVH8_CWBVH::Load: use the two steps then).
	bool Build( BLASInstance* instances, uint32_t instCount, BVHBase** blases, uint32_t blasCount );
	/// CPU reference of trace_tlas / occluded_tlas (the same code, [gpu.shared.trav]).
	int32_t Intersect( Ray& ray ) const;
	bool IsOccluded( const Ray& ray ) const;
	BVH tlas;                                // the CPU TLAS that Build made
	GPUNode2* tlasNode = nullptr;            // root at 0
	GPUInstance* instances = nullptr;        // instCount, in leaf order
	GPUBLAS* blas = nullptr;                 // blasCount
	bvhvec4* blasData = nullptr;             // blasBlocks 16-byte blocks
	uint32_t usedNodes = 0, instCount = 0, blasCount = 0, blasBlocks = 0;
private:
	void ReleaseTLAS();
	void ReleaseBLASes();
	BVHBase** cpuBlases = nullptr;           // Build's list of the BLASes' bvh members (tlas borrows it)
};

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
#include <type_traits>
#include <utility>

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
	Free( bvhNode ), Free( primIdx ), Free( fragment ), Free( scratchNode ), Free( tlasPairs );
	bvhNode = nullptr, primIdx = nullptr, fragment = nullptr, scratchNode = nullptr, scratchSlots = 0, tlasPairs = nullptr;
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
	hqHalfBins = other.hqHalfBins, hqSlack = other.hqSlack, useFullSweep = other.useFullSweep, refittable = other.refittable;
	customIntersect = other.customIntersect, customIsOccluded = other.customIsOccluded;
	customGetAABB = other.customGetAABB;
	instList = other.instList, blasList = other.blasList, blasCount = other.blasCount;  // [tlas]: borrowed, like verts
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
	RefreshTLASPairs();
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
	scratchNode = other.scratchNode, scratchSlots = other.scratchSlots, rebuilds = other.rebuilds, usedNodes = other.usedNodes;
	allocatedNodes = other.allocatedNodes, allocatedPrims = other.allocatedPrims, tlasPairs = other.tlasPairs;
	other.bvhNode = nullptr, other.primIdx = nullptr, other.fragment = nullptr, other.scratchNode = nullptr, other.scratchSlots = 0;
	other.tlasPairs = nullptr;
	other.allocatedNodes = other.allocatedPrims = other.usedNodes = other.idxCount = other.triCount = 0;
	return *this;
}

namespace detail {

// ==== [impl.parallel] ==============================================================================
// Fork/join on plain std::threads: every thread started here is joined before the call (or, with a
// Team, the build) returns, so no build leaves a thread behind. If a thread cannot be started, its
// share runs on the caller.

inline uint32_t BuildThreads( uint32_t requested, uint32_t work )
{
	if (work < 20000) return 1;  // below this (20000 triangles, 1000 instances: BuildWork), starting threads costs more than it saves
	uint32_t n = requested ? requested : std::thread::hardware_concurrency();
	return n < 1 ? 1 : ( n > 64 ? 64 : n );
}

// A build's helper threads, started once for the whole build and spinning between its parallel
// phases. A thread started per Fork, or one that sleeps between phases, costs a wake-up at every
// Fork: up to a millisecond on a virtual machine, where BuildAVX with 2 threads forks 7 times in
// ~25 ms. While a Team lives, Fork on its thread hands jobs of its size to it; its threads are
// joined when it goes out of scope, before the build returns.
// Starts thread t running f; false (t left empty) when the system refuses another thread.
template <class F> bool StartThread( std::thread& t, F&& f )
{
#if defined( __cpp_exceptions ) || defined( _CPPUNWIND )
	try { t = std::thread( static_cast<F&&>( f ) ); }
	catch (...) { return false; }
#else
	t = std::thread( static_cast<F&&>( f ) );
#endif
	return true;
}

class Team
{
public:
	explicit Team( uint32_t threads ) : size( threads > 64 ? 64 : threads )
	{
		if (size > 1 && Current() && Current()->size == size) size = 1;  // this thread's team serves
		if (size <= 1) return;
		for (uint32_t i = 1; i < size; i++) started[i] = StartThread( pool[i], [this, i]() { Worker( this, i ); } );
		outer = Current(), Current() = this;
	}
	~Team()
	{
		if (size <= 1) return;
		Current() = outer;
		quit.store( true, std::memory_order_release );
		for (uint32_t i = 1; i < size; i++) if (started[i]) pool[i].join();
	}
	Team( const Team& ) = delete;
	Team& operator=( const Team& ) = delete;
	static Team*& Current() { static thread_local Team* team = nullptr; return team; }
	// Runs job( 0 .. threads - 1 ) on the team; false (nothing ran) when the size differs or the
	// team is busy (a Fork inside a job).
	template <class F> bool Run( uint32_t threads, F& job )
	{
		if (threads != size || busy) return false;
		busy = true;
		call = []( void* f, uint32_t i ) { ( *(F*)f )( i ); }, context = (void*)&job;
		uint32_t count = 0;
		for (uint32_t i = 1; i < size; i++) count += started[i] ? 1 : 0;
		pending.store( count, std::memory_order_relaxed );
		generation.fetch_add( 1, std::memory_order_release );
		job( 0u );
		for (uint32_t i = 1; i < size; i++) if (!started[i]) job( i );
		for (uint32_t spins = 0; pending.load( std::memory_order_acquire ) != 0; spins++) Wait( spins );
		busy = false;
		return true;
	}
private:
	static void Wait( uint32_t spins )
	{
#if TINYBVH_SSE
		if (spins < 4096) { _mm_pause(); return; }
#endif
		(void)spins;
		std::this_thread::yield();  // stays runnable: no wake-up to wait for
	}
	static void Worker( Team* team, uint32_t index )
	{
		uint32_t seen = 0;
		while (true)
		{
			uint32_t g, spins = 0;
			while (( g = team->generation.load( std::memory_order_acquire ) ) == seen && !team->quit.load( std::memory_order_acquire )) Wait( spins++ );
			if (g == seen) return;  // quit
			seen = g;
			team->call( team->context, index );
			team->pending.fetch_sub( 1, std::memory_order_release );
		}
	}
	uint32_t size;
	std::thread pool[64];
	bool started[64] = {};
	bool busy = false;
	Team* outer = nullptr;  // the team this thread had before (nested builds)
	void ( *call )( void*, uint32_t ) = nullptr;
	void* context = nullptr;
	std::atomic<uint32_t> generation{ 0 }, pending{ 0 };
	std::atomic<bool> quit{ false };
};

template <class F> void Fork( uint32_t threads, F&& job )  // job( threadIndex ), indices 0..threads-1
{
	if (threads <= 1) { job( 0u ); return; }
	if (Team* team = Team::Current()) if (team->Run( threads, job )) return;
	std::thread pool[64];
	bool started[64] = {};
	for (uint32_t i = 1; i < threads; i++) started[i] = StartThread( pool[i], [&job, i]() { job( i ); } );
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
// Refit's check of a leaf, on x, y, z: sum (of the vertices) is finite, lo >= -1e37, hi <= 1e37.
inline bool f4_usable_box( f4 sum, f4 lo, f4 hi )
{
	const __m128 ok = _mm_and_ps( _mm_cmpeq_ps( _mm_sub_ps( sum, sum ), _mm_setzero_ps() ),
		_mm_and_ps( _mm_cmpge_ps( lo, _mm_set1_ps( -1e37f ) ), _mm_cmple_ps( hi, _mm_set1_ps( 1e37f ) ) ) );
	return ( _mm_movemask_ps( ok ) & 7 ) == 7;
}
// p[0..2] = a.xyz, p[3] kept (a node's box row beside its leftFirst / triCount): one 16-byte store.
#ifdef __SSE4_1__
inline void f4_store3( float* p, f4 a ) { _mm_storeu_ps( p, _mm_blend_ps( a, _mm_loadu_ps( p ), 8 ) ); }  // refit: 4% faster
#else
inline void f4_store3( float* p, f4 a ) { _mm_storeu_ps( p, _mm_shuffle_ps( a, _mm_unpackhi_ps( a, _mm_loadu_ps( p ) ), _MM_SHUFFLE( 3, 0, 1, 0 ) ) ); }
#endif
#else
struct f4 { float v[4]; };
inline f4 f4_load( const float* p ) { return f4{ { p[0], p[1], p[2], p[3] } }; }
inline f4 f4_load3( const float* p ) { return f4{ { p[0], p[1], p[2], 0 } }; }
inline f4 f4_set( float a ) { return f4{ { a, a, a, a } }; }
inline f4 f4_load4( float a, float b, float c, float d ) { return f4{ { a, b, c, d } }; }
#define TINYBVH_F4_OP( name, expr ) \
	inline f4 name( f4 a, f4 b ) { f4 r; for (int i = 0; i < 4; i++) { const float x = a.v[i], y = b.v[i]; r.v[i] = expr; } return r; }
TINYBVH_F4_OP( f4_min, x < y ? x : y )  // as _mm_min_ps( a, b ): b on a NaN in either, and on ties
TINYBVH_F4_OP( f4_max, x > y ? x : y )  // as _mm_max_ps( a, b )
TINYBVH_F4_OP( f4_add, x + y )
TINYBVH_F4_OP( f4_sub, x - y )
TINYBVH_F4_OP( f4_mul, x * y )
#undef TINYBVH_F4_OP
inline void f4_store( float* p, f4 a ) { for (int i = 0; i < 4; i++) p[i] = a.v[i]; }
inline void f4_store3( float* p, f4 a ) { for (int i = 0; i < 3; i++) p[i] = a.v[i]; }
inline bool f4_usable_box( f4 sum, f4 lo, f4 hi )
{
	for (int i = 0; i < 3; i++) if (!( sum.v[i] - sum.v[i] == 0 && lo.v[i] >= -1e37f && hi.v[i] <= 1e37f )) return false;
	return true;
}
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
	float RelativeHalfArea( f4 inv ) const  // half area of the box scaled by inv (see SweepScale)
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
inline bool UsableVertex( const bvhvec3& v ) { return UsableCoord( v.x ) && UsableCoord( v.y ) && UsableCoord( v.z ); }

struct BuildInput
{
	bvhvec4slice verts;
	const uint32_t* indices = nullptr;
	void ( *getAABB )( const unsigned, bvhvec3&, bvhvec3& ) = nullptr;
	const int8_t* boxes = nullptr;  // or boxes in memory: min at boxes + i * boxStride, max 16 bytes on (TLAS)
	uint32_t boxStride = 0;
	uint32_t primCount = 0;
	bool instances = false;  // the primitives are TLAS instances (see InstanceCost)
};

// What the TLAS builds charge for a primitive: an instance test is a BLAS traversal, tens of node
// tests, not one triangle test. At c_int (1, as for a triangle) the SAH put two or three instances in
// a leaf, and a ray then traversed each of their BLASes where the TLAS could have ordered and culled
// them; one instance per leaf (leaves still shared by instances that no split can tell apart) measured
// 7-13% faster on the bench_tlas scene (64 randomly rotated bunnies; TLAS over BVH BLASes). Only the
// leaf decisions change: the split chosen for a node does not depend on the ratio of the two costs.
inline float InstanceCost( float c_trav, float c_int ) { return 100.0f * std::max( c_trav, c_int ); }
// Build work of the input in triangle-build units (BuildThreads): an instance node costs ~20 times
// a triangle's share, the TLAS builds having one instance per leaf.
inline uint32_t BuildWork( const BuildInput& in ) { return in.instances ? ( in.primCount > 0x7fffffffu / 20 ? 0x7fffffffu : in.primCount * 20 ) : in.primCount; }
inline float PrimitiveCost( const BVH& bvh, const BuildInput& in ) { return in.instances ? InstanceCost( bvh.c_trav, bvh.c_int ) : bvh.c_int; }

// The slice of an indexed overload that gets no vertex count: every index is taken as valid, so the
// slice spans the largest one.
inline bvhvec4slice IndexedSlice( const bvhvec4* vertices, const uint32_t* indices, uint32_t primCount )
{
	uint32_t maxIndex = 0;
	for (size_t i = 0; i < (size_t)primCount * 3; i++) maxIndex = std::max( maxIndex, indices[i] );
	return bvhvec4slice( vertices, primCount ? maxIndex + 1 : 0 );
}

// Every public triangle overload of Build, BuildQuick, BuildAVX and BuildHQ ends here: one input
// description, then the builder (STYLE.md 3: thin forwards, no copy per builder).
template <class Run> inline void BuildTriangles( BVH& bvh, const bvhvec4slice& verts, const uint32_t* indices, uint32_t primCount, Run run )
{
	BuildInput in;
	in.verts = verts, in.indices = indices, in.primCount = primCount;
	run( bvh, in );
}

// Box of primitive i, or false when it must stay out of the tree (see "odd input" at the top).
inline bool PrimitiveBox( const BuildInput& in, uint32_t i, bvhvec3& bmin, bvhvec3& bmax )
{
	if (in.getAABB || in.boxes)
	{
		if (in.boxes) bmin = *(const bvhvec3*)( in.boxes + (size_t)i * in.boxStride ), bmax = *(const bvhvec3*)( in.boxes + (size_t)i * in.boxStride + 16 );
		else in.getAABB( i, bmin, bmax );
		return UsableCoord( bmin.x ) && UsableCoord( bmin.y ) && UsableCoord( bmin.z ) && UsableCoord( bmax.x ) &&
			UsableCoord( bmax.y ) && UsableCoord( bmax.z ) && bmin.x <= bmax.x && bmin.y <= bmax.y && bmin.z <= bmax.z;
	}
	uint32_t i0 = i * 3, i1 = i0 + 1, i2 = i0 + 2;
	if (in.indices)
	{
		i0 = in.indices[i0], i1 = in.indices[i1], i2 = in.indices[i2];
		if (i0 >= in.verts.count || i1 >= in.verts.count || i2 >= in.verts.count) return false;
	}
	const bvhvec3 v0 = Vec3At( in.verts, i0 ), v1 = Vec3At( in.verts, i1 ), v2 = Vec3At( in.verts, i2 );
	if (!UsableVertex( v0 ) || !UsableVertex( v1 ) || !UsableVertex( v2 )) return false;
	bmin = tinybvh_min( tinybvh_min( v0, v1 ), v2 );
	bmax = tinybvh_max( tinybvh_max( v0, v1 ), v2 );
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
	uint32_t limit;  // BuildHQ: the node may use reference slots [first, limit) ([build.sbvh])
	Box4 cent;  // bounds of the centroid sums of the node's primitives
};

struct Split
{
	int axis = -1;        // -1: make a leaf
	uint32_t bin = 0;     // primitives whose bin on 'axis' is below this go left
	uint32_t bins = 2;    // bins on that axis
	float smin = 0, scale = 0;
	bool median = false;  // split at the object median instead (depth limit)
	bool bounds = false;  // BuildAVX: the children's boxes are known (from the bins)
	Box4 lbox, rbox;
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

// BinOf on all three axes at once: bin coordinates of a box's centroid sum, the same arithmetic in
// the same order, so binning and Partition agree.
struct BinScale
{
	f4 vmin, vscale;
	BinScale( const float smin[3], const float scale[3] )
		: vmin( f4_load4( smin[0], smin[1], smin[2], 0 ) ), vscale( f4_load4( scale[0], scale[1], scale[2], 0 ) ) {}
	void Pos( f4 lo, f4 hi, float pos[4] ) const { f4_store( pos, f4_mul( f4_sub( f4_add( lo, hi ), vmin ), vscale ) ); }
};

// Every SAH sweep prices boxes by their half areas in units of the node's largest extent: no
// overflow at 1e37, and a common scale leaves the ranking of costs unchanged. Costs are never divided
// by the node's area, so flat nodes are fine. False for a node without extent (all primitives at
// one point: a leaf).
inline bool SweepScale( const bvhvec3& bmin, const bvhvec3& bmax, float& invExt, float& area )
{
	const bvhvec3 ext = bmax - bmin;
	const float maxExt = std::max( std::max( ext.x, ext.y ), ext.z );
	if (!( maxExt > 0 )) return false;
	invExt = 1.0f / maxExt, area = RelativeHalfArea( bmin, bmax, f4_set( invExt ) );
	return true;
}

struct SweepState;
struct SpatialState;

struct Builder
{
	BVH& bvh;
	BVH::Fragment* frag;
	uint32_t* idx;
	BVH::BVHNode* slot;   // scratch: 2 slots per primitive
	uint32_t threads;
	bool quick;           // BuildQuick: midpoint splits
	float ctrav, cint;
	// The other builders hook in here (their node splitters are defined in their own sections).
	bool avx = false;                   // BuildAVX: frag holds the records themselves, in tree order
	BVH::Fragment* frag2 = nullptr;     // BuildAVX: records of odd-depth nodes (partitions go across)
	SweepState* sweep = nullptr;        // full-sweep SAH ([build.sweep])
	SpatialState* spatial = nullptr;    // BuildHQ ([build.sbvh])
	uint32_t capacity = 0;              // BuildHQ: reference slots of the root (0: n)
	template <uint32_t BINS> Split SplitAVX( const Task& t, const BVH::BVHNode& node, bool mayFork ) const;
	uint32_t PartitionRecords( const Task& t, const Split& s, Box4& lbox, Box4& rbox, Box4& lcent, Box4& rcent, bool mayFork ) const;
	bool SweepSplitNode( const Task& t, Task& left, Task& right ) const;
	bool SpatialSplitNode( const Task& t, Task& left, Task& right, bool mayFork ) const;
	static bool PrepareRecords( BVH& bvh, const BuildInput& in, uint32_t threads, Box4& rootCent, BVH::Fragment*& rec );
	static bool AlignedVertices( BVH& bvh, const bvhvec4slice& v, const char* who );
	// BuildAVX's records of node t: in the buffer of the node's depth parity (see PartitionRecords).
	BVH::Fragment* Records( const Task& t ) const { return ( ( t.depth & 1 ) ? frag2 : frag ) + t.first; }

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
		void Merge( const Bins& o )
		{
			for (int a = 0; a < 3; a++) for (uint32_t b = 0; b < BINS; b++) box[a][b].Grow( o.box[a][b] ), count[a][b] += o.count[a][b];
		}
		// An axis without extent (scale 0) bins everything to 0 and is skipped by the sweep.
		void Add( f4 lo, f4 hi, const BinScale& s )
		{
			float pos[4];
			s.Pos( lo, hi, pos );
			for (int a = 0; a < 3; a++)
			{
				const uint32_t b = std::min( (uint32_t)pos[a], BINS - 1 );
				box[a][b].Grow( lo, hi ), count[a][b]++;
			}
		}
	};

	template <uint32_t BINS> void BinRange( uint32_t first, uint32_t count, const float smin[3], const float scale[3], Bins<BINS>& out ) const
	{
		const BinScale bs( smin, scale );
		for (uint32_t i = first; i < first + count; i++)
		{
			const float* f = &frag[idx[i]].bmin.x;
			out.Add( f4_load3( f ), f4_load3( f + 4 ), bs );
		}
	}

	// Binned SAH with BINS bins per axis (a template argument, so the sweeps unroll).
	template <uint32_t BINS> Split SplitBinned( const Task& t, const BVH::BVHNode& node, bool mayFork ) const
	{
		float smin[3], scale[3];
		AxisScales( t.cent, BINS, smin, scale );
		Bins<BINS> bins;
		BinNode( t, mayFork, bins, [&]( uint32_t first, uint32_t count, Bins<BINS>& out ) { BinRange( first, count, smin, scale, out ); } );
		return SweepBins( t, node, bins, smin, scale );
	}

	// Threads for the work of one node: all of them for the big nodes at the top of the tree that the
	// caller splits alone (mayFork), else 1 (the node's thread).
	uint32_t ForkThreads( bool mayFork, uint32_t count ) const { return mayFork && count >= 65536 && threads > 1 ? threads : 1; }

	// Fills bins with binRange( first, count, bins ) over t's range; big nodes at the top of the tree
	// (mayFork) are binned on all threads, each into its own bins, merged in thread order.
	// B: Bins<BINS>, or any bins type with Merge (BuildAVX has its own).
	template <class B, class F> void BinNode( const Task& t, bool mayFork, B& bins, F&& binRange ) const
	{
		const uint32_t forkThreads = ForkThreads( mayFork, t.count );
		if (forkThreads == 1) { binRange( t.first, t.count, bins ); return; }
		B part[64];
		Fork( forkThreads, [&]( uint32_t ti ) {
			const uint64_t a = (uint64_t)t.count * ti / forkThreads, b = (uint64_t)t.count * ( ti + 1 ) / forkThreads;
			binRange( t.first + (uint32_t)a, (uint32_t)( b - a ), part[ti] );
		} );
		for (uint32_t ti = 0; ti < forkThreads; ti++) bins.Merge( part[ti] );
	}

	// The SAH sweep over filled bins (shared with BuildAVX, which fills them differently).
	template <uint32_t BINS> Split SweepBins( const Task& t, const BVH::BVHNode& node, const Bins<BINS>& bins,
		const float smin[3], const float scale[3] ) const
	{
		Split best;
		best.bins = BINS;
		float invExt, area;
		if (!SweepScale( node.aabbMin, node.aabbMax, invExt, area )) return best;
		const f4 inv = f4_set( invExt );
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

	// A small node (most nodes of a tree are): the sweep of SplitBinned over the few occupied bins only,
	// without filling BINS x 3 boxes (BuildAVX's too: -9% instructions of a 50000-triangle build).
	// The same split: a union of boxes is exact in any order, each candidate cost is the same
	// expression of the same values, and visiting the candidates in SweepBins' order (bins descending;
	// ties keep the first) picks the same bin. Bit for bit where the compiler contracts both
	// expressions alike (checked with -ffp-contract=off): an FMA in only one of them can round a
	// near-tie the other way.
	enum { SMALL_NODE = 4 };
	template <uint32_t BINS> Split SplitSmall( const Task& t, const BVH::BVHNode& node ) const
	{
		Split best;
		best.bins = BINS;
		float invExt, area;
		if (!SweepScale( node.aabbMin, node.aabbMax, invExt, area )) return best;
		const f4 inv = f4_set( invExt );
		float bestCost = cint * (float)t.count * area;
		float smin[3], scale[3];
		AxisScales( t.cent, BINS, smin, scale );
		const BinScale bs( smin, scale );
		const uint32_t n = t.count;
		f4 lo[SMALL_NODE], hi[SMALL_NODE];
		float pos[SMALL_NODE][4];
		const BVH::Fragment* rec = avx ? Records( t ) : nullptr;
		for (uint32_t i = 0; i < n; i++)
		{
			const float* f = avx ? &rec[i].bmin.x : &frag[idx[t.first + i]].bmin.x;
			lo[i] = f4_load3( f ), hi[i] = f4_load3( f + 4 );
			bs.Pos( lo[i], hi[i], pos[i] );
		}
		for (int a = 0; a < 3; a++) if (scale[a] > 0)
		{
			uint32_t bin[SMALL_NODE], order[SMALL_NODE];
			for (uint32_t i = 0; i < n; i++)  // insertion sort by bin
			{
				const uint32_t b = std::min( (uint32_t)pos[i][a], BINS - 1 );
				uint32_t j = i;
				for (; j > 0 && bin[j - 1] > b; j--) bin[j] = bin[j - 1], order[j] = order[j - 1];
				bin[j] = b, order[j] = i;
			}
			float leftArea[SMALL_NODE];
			Box4 acc;
			for (uint32_t k = 0; k + 1 < n; k++) acc.Grow( lo[order[k]], hi[order[k]] ), leftArea[k] = acc.RelativeHalfArea( inv );
			acc = Box4();
			for (uint32_t k = n - 1; k > 0; k--)  // candidate: the first k sorted go left
			{
				acc.Grow( lo[order[k]], hi[order[k]] );
				if (bin[k - 1] == bin[k]) continue;  // inside a bin
				const float cost = ctrav * area + cint * ( leftArea[k - 1] * (float)k + acc.RelativeHalfArea( inv ) * (float)( n - k ) );
				if (cost < bestCost) bestCost = cost, best.axis = a, best.bin = bin[k], best.smin = smin[a], best.scale = scale[a];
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
	// Returns false: t stays a leaf. BuildAVX takes the leaf's primitive indices from its records here,
	// while they are in cache (they lie in the buffer of the leaf's depth parity, see PartitionRecords).
	bool Leaf( const Task& t ) const
	{
		if (!avx) return false;
		const BVH::Fragment* rec = Records( t );
		for (uint32_t i = 0; i < t.count; i++) idx[t.first + i] = rec[i].primIdx;
		return false;
	}

	bool SplitNode( const Task& t, Task& left, Task& right, bool mayFork = false ) const
	{
		if (sweep) return SweepSplitNode( t, left, right );
		if (spatial) return SpatialSplitNode( t, left, right, mayFork );
		BVH::BVHNode& node = slot[t.node];
		node.leftFirst = t.first, node.triCount = t.count;  // a leaf unless split below
		if (t.count < 2) return Leaf( t );
		const bool top = t.count > TINYBVH_TOP_BINS_ABOVE;
		Split s = quick ? SplitMidpoint( t ) : top ? ( avx ? SplitAVX<TINYBVH_TOP_BINS>( t, node, mayFork ) : SplitBinned<TINYBVH_TOP_BINS>( t, node, mayFork ) )
			: t.count <= SMALL_NODE ? SplitSmall<BVHBINS>( t, node ) : avx ? SplitAVX<BVHBINS>( t, node, mayFork ) : SplitBinned<BVHBINS>( t, node, mayFork );
		if (s.axis < 0) return Leaf( t );
		if (t.depth >= 32)  // depth limit: object median on the longest centroid axis
			s.axis = LongestAxis( t.cent ), s.median = true;
		Box4 lbox, rbox;
		left.cent = Box4(), right.cent = Box4();
		const uint32_t leftCount = avx ? PartitionRecords( t, s, lbox, rbox, left.cent, right.cent, mayFork ) : Partition( t, s, lbox, rbox, left.cent, right.cent );
		if (leftCount == 0 || leftCount == t.count) return Leaf( t );  // cannot happen; stay safe
		const uint32_t pair = 2 * ( t.first + leftCount );
		BVH::BVHNode &l = slot[pair], &r = slot[pair + 1];
		l.aabbMin = lbox.Min(), l.aabbMax = lbox.Max(), r.aabbMin = rbox.Min(), r.aabbMax = rbox.Max();
		node.leftFirst = pair, node.triCount = 0;
		left.node = pair, left.first = t.first, left.count = leftCount, left.depth = t.depth + 1;
		right.node = pair + 1, right.first = t.first + leftCount, right.count = t.count - leftCount, right.depth = t.depth + 1;
		return true;
	}

	// Field by field, with loads as wide as the stores that wrote the task: a child is popped right after
	// its parent's partition wrote it, and a struct copy (32-byte loads over 4- and 16-byte stores) cannot
	// be forwarded from the store buffer, so it waits for every record store of that partition to drain
	// (~10% of BuildAVX's time).
	static void CopyTask( Task& d, const Task& s )
	{
		d.node = s.node, d.first = s.first, d.count = s.count, d.depth = s.depth, d.limit = s.limit;
		d.cent.bmin = s.cent.bmin, d.cent.bmax = s.cent.bmax;
	}

	// Builds the subtree of root on this thread; returns its interior node count (the pack needs it).
	uint32_t BuildSubtree( const Task& root ) const
	{
		Task stack[TINYBVH_MAX_DEPTH + 2];
		uint32_t sp = 0, interior = 0;
		stack[sp++] = root;
		while (sp > 0)
		{
			Task t;
			CopyTask( t, stack[--sp] );
			if (SplitNode( t, stack[sp + 1], stack[sp] )) sp += 2, interior++;  // children written in place (no copies), left on top
		}
		return interior;
	}

	// A subtree that one thread built whole: its root slot and interior node count.
	struct Whole { uint32_t node, interior; };
	enum { MAX_WHOLE = 4096 };

	void Run( const Box4& rootCent, uint32_t n )
	{
		BVH::BVHNode& root = slot[0];
		root.aabbMin = bvh.aabbMin, root.aabbMax = bvh.aabbMax;
		Task rootTask;
		rootTask.node = 0, rootTask.first = 0, rootTask.count = n, rootTask.depth = 0, rootTask.cent = rootCent;
		rootTask.limit = capacity ? capacity : n;
		Whole whole[MAX_WHOLE];
		uint32_t wholeCount = 0;
		bool wholeKnown = false;  // every subtree built whole is in whole[]: the pack can go parallel
		if (threads <= 1) BuildSubtree( rootTask );
		else
		{
			// Split the biggest pending node on this thread, binning on all threads, until there is
			// a node per thread. Then every thread takes the biggest pending node from a shared list:
			// a big one it splits and puts both children back, a small one it builds whole.
			enum { MAX_TASKS = 1024 };
			Task tasks[MAX_TASKS];
			uint32_t taskCount = 0, busy = 0;
			const uint32_t bigNode = std::min( std::max( n / ( threads * 32 ), 2048u ), n / ( threads * 2 ) );  // small (TLAS) builds: a few nodes per thread
			auto takeBiggest = [&]() {
				uint32_t best = 0;
				for (uint32_t i = 1; i < taskCount; i++) if (tasks[i].count > tasks[best].count) best = i;
				const Task t = tasks[best];
				tasks[best] = tasks[--taskCount];
				return t;
			};
			wholeKnown = true;
			auto built = [&]( uint32_t node, uint32_t interior ) {  // under the lock
				if (wholeCount < MAX_WHOLE) whole[wholeCount++] = { node, interior }; else wholeKnown = false;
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
					uint32_t interior = 0;
					if (t.count > bigNode) split = SplitNode( t, l, r );  // false: it became a leaf
					else interior = BuildSubtree( t );
					guard.lock();
					if (t.count <= bigNode) built( t.node, interior );
					else if (split && taskCount + 2 <= MAX_TASKS) tasks[taskCount++] = l, tasks[taskCount++] = r;
					else if (split)
					{
						guard.unlock();
						const uint32_t il = BuildSubtree( l ), ir = BuildSubtree( r );
						guard.lock();
						built( l.node, il ), built( r.node, ir );
					}
					busy--;
					wake.notify_all();
				}
			} );
		}
		Pack( whole, wholeKnown ? wholeCount : 0 );
	}

	// Depth-first, sibling pairs together, node 1 left unused (pairs on cache lines). A serial walk
	// over the top of the tree reserves for each subtree in whole[] the 2 x interior slots its pack
	// will take, as the one serial walk would; then the threads pack those subtrees in parallel.
	void Pack( Whole* whole, uint32_t wholeCount ) const
	{
		struct Job { uint32_t place, used; };  // a subtree built whole: where its root is, its first pair
		auto packSubtree = [&]( uint32_t at, uint32_t used, Job* jobs, uint32_t& jobCount ) {
			BVH::BVHNode* out = bvh.bvhNode;
			uint32_t stack[TINYBVH_MAX_DEPTH + 2][2], sp = 0;  // (place, source slot)
			if (!out[at].isLeaf()) stack[sp][0] = at, stack[sp++][1] = ~0u;
			while (sp > 0)
			{
				--sp;
				const uint32_t place = stack[sp][0], from = stack[sp][1];
				if (jobs && from != ~0u)
				{
					const Whole key{ from, 0 };
					const Whole* w = std::lower_bound( whole, whole + wholeCount, key, []( const Whole& a, const Whole& b ) { return a.node < b.node; } );
					if (w != whole + wholeCount && w->node == from)
					{
						if (w->interior) jobs[jobCount++] = { place, used };
						used += 2 * w->interior;
						continue;
					}
				}
				BVH::BVHNode& parent = out[place];
				const uint32_t src = parent.leftFirst, dst = used;
				used += 2;
				out[dst] = slot[src], out[dst + 1] = slot[src + 1], parent.leftFirst = dst;
				if (!out[dst + 1].isLeaf()) stack[sp][0] = dst + 1, stack[sp++][1] = src + 1;
				if (!out[dst].isLeaf()) stack[sp][0] = dst, stack[sp++][1] = src;
			}
			return used;
		};
		BVH::BVHNode* out = bvh.bvhNode;
		out[0] = slot[0];
		uint32_t used = 2;
		uint32_t none = 0;
		if (wholeCount == 0 || out[0].isLeaf()) used = packSubtree( 0, 2, nullptr, none );
		else
		{
			std::sort( whole, whole + wholeCount, []( const Whole& a, const Whole& b ) { return a.node < b.node; } );
			Job jobs[MAX_WHOLE];
			uint32_t jobCount = 0;
			used = packSubtree( 0, 2, jobs, jobCount );
			std::atomic<uint32_t> next{ 0 };
			Fork( threads, [&]( uint32_t ) {
				uint32_t unused = 0;
				for (uint32_t j; ( j = next.fetch_add( 1 ) ) < jobCount;) packSubtree( jobs[j].place, jobs[j].used, nullptr, unused );
			} );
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

	// What every builder does first: reset, buffers for 'capacity' references, fragments, the root
	// and the scratch nodes. False when there is nothing (more) to do: an empty tree, or a failure
	// (reported; the BVH stays empty and rays miss). prepare( threads, rootCent ) fills the fragments.
	template <class P> static bool Start( BVH& bvh, const BuildInput& in, uint32_t capacity, uint32_t& threads, Box4& rootCent, P&& prepare )
	{
		bvh.lastError[0] = 0;
		bvh.idxCount = 0, bvh.usedNodes = 0, bvh.refittable = true;
		bvh.verts = in.verts, bvh.vertIdx = in.indices, bvh.customGetAABB = in.getAABB;
		if (in.primCount > 0x7fffffffu || capacity > 0x7fffffffu) { bvh.Fail( "BVH::Build: more than 2^31 - 1 primitives" ); bvh.triCount = 0; return false; }
		if (in.verts.count && ( ( (uintptr_t)in.verts.data | in.verts.stride ) & 3 ))  // x, y, z are read as floats
		{
			char msg[160];
			snprintf( msg, sizeof( msg ), "BVH::Build: vertices must be 4-byte aligned with a stride that is a multiple of 4 (stride %u)", in.verts.stride );
			bvh.Fail( msg ), bvh.triCount = 0, bvh.verts = bvhvec4slice(), bvh.vertIdx = nullptr;
			return false;
		}
		if (!bvh.Reserve( capacity )) return false;
		bvh.triCount = in.primCount;
		threads = BuildThreads( bvh.buildThreads, BuildWork( in ) );
		prepare( threads, rootCent );
		BVH::BVHNode& root = bvh.bvhNode[0];
		root.aabbMin = bvh.aabbMin, root.aabbMax = bvh.aabbMax, root.leftFirst = 0, root.triCount = 0;
		bvh.usedNodes = 1;
		if (bvh.idxCount == 0) return false;  // empty tree: the root is an empty leaf-less node; rays miss
		const size_t slots = 2 * ( (size_t)bvh.idxCount + capacity - in.primCount );
		if (!bvh.scratchNode || slots > bvh.scratchSlots)
		{
			bvh.Free( bvh.scratchNode );
			bvh.scratchNode = (BVH::BVHNode*)bvh.Allocate( slots * sizeof( BVH::BVHNode ) );
			bvh.scratchSlots = bvh.scratchNode ? slots : 0;
		}
		if (!bvh.scratchNode) { bvh.idxCount = 0; return false; }
		return true;
	}

	// The first build of a BVH frees its scratch slots; from the second on, the BVH keeps them for the
	// next build (rebuilt every frame, it would otherwise pay fresh pages, ~5% of a build, each time).
	static void Finish( BVH& bvh )
	{
		// the unused slot: defined bytes (a Save of the same tree writes the same file), as in Pack
		if (bvh.bvhNode && bvh.allocatedNodes > 1) memset( (void*)( bvh.bvhNode + 1 ), 0, sizeof( BVH::BVHNode ) );
		if (bvh.rebuilds++ > 0) return;
		bvh.Free( bvh.scratchNode );
		bvh.scratchNode = nullptr, bvh.scratchSlots = 0;
	}

	static void Build( BVH& bvh, const BuildInput& in, bool quick )
	{
		if (bvh.useFullSweep && !quick) { BuildSweep( bvh, in ); return; }
		const Team team( BuildThreads( bvh.buildThreads, BuildWork( in ) ) );  // Start's thread count
		uint32_t threads;
		Box4 rootCent;
		if (!Start( bvh, in, in.primCount, threads, rootCent, [&]( uint32_t th, Box4& rc ) { Prepare( bvh, in, th, rc ); } )) return;
		Builder b{ bvh, bvh.fragment, bvh.primIdx, bvh.scratchNode, threads, quick, bvh.c_trav, PrimitiveCost( bvh, in ) };
		b.Run( rootCent, bvh.idxCount );
		Finish( bvh );
	}
	static void BuildAVX( BVH& bvh, const BuildInput& in );      // [build.avx]
	static void BuildSweep( BVH& bvh, const BuildInput& in );    // [build.sweep]
	static void BuildSpatial( BVH& bvh, const BuildInput& in );  // [build.sbvh]
};

} // namespace detail

// The triangle overloads of a builder (Build, BuildQuick, BuildAVX, BuildHQ) differ only in the
// entry point they hand to BuildTriangles: one definition serves all (undefined after BuildHQ's).
#define TINYBVH_TRIANGLE_BUILDS_FLAT( NAME, ENTRY ) \
	void BVH::NAME( const bvhvec4* vertices, uint32_t primCount ) { NAME( bvhvec4slice( vertices, primCount * 3 ) ); } \
	void BVH::NAME( const bvhvec4slice& vertices ) { detail::BuildTriangles( *this, vertices, nullptr, vertices.count / 3, ENTRY ); }
#ifndef NO_INDEXED_GEOMETRY
#define TINYBVH_TRIANGLE_BUILDS( NAME, ENTRY ) TINYBVH_TRIANGLE_BUILDS_FLAT( NAME, ENTRY ) \
	void BVH::NAME( const bvhvec4* vertices, const uint32_t* indices, uint32_t primCount ) \
	{ \
		NAME( detail::IndexedSlice( vertices, indices, primCount ), indices, primCount ); \
	} \
	void BVH::NAME( const bvhvec4slice& vertices, const uint32_t* indices, uint32_t primCount ) \
	{ \
		detail::BuildTriangles( *this, vertices, indices, primCount, ENTRY ); \
	}
#else
#define TINYBVH_TRIANGLE_BUILDS( NAME, ENTRY ) TINYBVH_TRIANGLE_BUILDS_FLAT( NAME, ENTRY )
#endif

static void RunBinned( BVH& bvh, const detail::BuildInput& in ) { detail::Builder::Build( bvh, in, false ); }
static void RunQuick( BVH& bvh, const detail::BuildInput& in ) { detail::Builder::Build( bvh, in, true ); }
TINYBVH_TRIANGLE_BUILDS( Build, RunBinned )

#ifndef NO_CUSTOM_GEOMETRY
void BVH::Build( void ( *getAABB )( const unsigned, bvhvec3&, bvhvec3& ), uint32_t primCount )
{
	detail::BuildInput in;
	in.getAABB = getAABB, in.primCount = primCount;
	detail::Builder::Build( *this, in, false );
}
#endif

TINYBVH_TRIANGLE_BUILDS_FLAT( BuildQuick, RunQuick )

// ==== [build.avx] ==================================================================================
// BuildAVX: Build's algorithm (the same bins, the same SAH costs up to rounding, the same split
// test; the same tree quality, measured on every shared scene by tests/test_builders.cpp), built
// faster. Build reaches each fragment through primIdx, so after the first few partitions every
// fragment read is a random access; here the 32-byte fragments themselves are partitioned
// ('records'), so binning and partitioning stream through memory in order. Records of even-depth
// nodes live in one buffer and of odd-depth nodes in a second: a partition copies across without
// branches. With AVX2 a bin holds its box in one 8-float register as [-min.xyz, 0, max.xyz, 0]:
// growing it is a single max, the three bin indices of a record come from one 4-wide convert, the
// children's boxes come from the bins and the SAH sweep evaluates eight split planes at once. The
// vertices are read with aligned 16-byte loads, hence the alignment rule. Without AVX2 (no __AVX2__,
// or TINYBVH_NO_SIMD) the same record builder runs with the SSE/scalar helpers and gives Build's
// tree exactly. The same tree for every thread count, like Build.

#if TINYBVH_SSE && defined( __AVX2__ )
#define TINYBVH_AVX2 1
#else
#define TINYBVH_AVX2 0
#endif

namespace detail {

#if TINYBVH_AVX2
// BuildAVX's bins: per axis and bin the box in one register as [-min.xyz, 0, max.xyz, 0]. The
// children's boxes then come from the bins, exactly (min and max round nothing); their centroid
// bounds are gathered by the partition, which touches every record anyway.
template <uint32_t BINS> struct AVXBins
{
	__m256 box[3][BINS];
	uint32_t count[3][BINS];
	AVXBins()
	{
		for (int a = 0; a < 3; a++) for (uint32_t b = 0; b < BINS; b++) box[a][b] = _mm256_set1_ps( -1e30f ), count[a][b] = 0;
	}
	void Merge( const AVXBins& o )
	{
		for (int a = 0; a < 3; a++) for (uint32_t b = 0; b < BINS; b++) box[a][b] = _mm256_max_ps( box[a][b], o.box[a][b] ), count[a][b] += o.count[a][b];
	}
	static Box4 ToBox4( __m256 m )
	{
		Box4 r;
		r.bmin = _mm_xor_ps( _mm256_castps256_ps128( m ), _mm_set1_ps( -0.0f ) ), r.bmax = _mm256_extractf128_ps( m, 1 );
		return r;
	}
};

// Half areas of eight packed boxes, extents scaled by inv: an 8x8 transpose gives one register per
// component (-min.x of all eight, ..., max.z of all eight), then three products and two sums.
inline __m256 PackedAreas8( const __m256* p, __m256 inv )
{
	const __m256 t0 = _mm256_unpacklo_ps( p[0], p[1] ), t1 = _mm256_unpackhi_ps( p[0], p[1] );
	const __m256 t2 = _mm256_unpacklo_ps( p[2], p[3] ), t3 = _mm256_unpackhi_ps( p[2], p[3] );
	const __m256 t4 = _mm256_unpacklo_ps( p[4], p[5] ), t5 = _mm256_unpackhi_ps( p[4], p[5] );
	const __m256 t6 = _mm256_unpacklo_ps( p[6], p[7] ), t7 = _mm256_unpackhi_ps( p[6], p[7] );
	const __m256 s0 = _mm256_shuffle_ps( t0, t2, _MM_SHUFFLE( 1, 0, 1, 0 ) ), s4 = _mm256_shuffle_ps( t4, t6, _MM_SHUFFLE( 1, 0, 1, 0 ) );
	const __m256 s1 = _mm256_shuffle_ps( t0, t2, _MM_SHUFFLE( 3, 2, 3, 2 ) ), s5 = _mm256_shuffle_ps( t4, t6, _MM_SHUFFLE( 3, 2, 3, 2 ) );
	const __m256 s2 = _mm256_shuffle_ps( t1, t3, _MM_SHUFFLE( 1, 0, 1, 0 ) ), s6 = _mm256_shuffle_ps( t5, t7, _MM_SHUFFLE( 1, 0, 1, 0 ) );
	const __m256 ex = _mm256_mul_ps( _mm256_add_ps( _mm256_permute2f128_ps( s0, s4, 0x31 ), _mm256_permute2f128_ps( s0, s4, 0x20 ) ), inv );
	const __m256 ey = _mm256_mul_ps( _mm256_add_ps( _mm256_permute2f128_ps( s1, s5, 0x31 ), _mm256_permute2f128_ps( s1, s5, 0x20 ) ), inv );
	const __m256 ez = _mm256_mul_ps( _mm256_add_ps( _mm256_permute2f128_ps( s2, s6, 0x31 ), _mm256_permute2f128_ps( s2, s6, 0x20 ) ), inv );
	return _mm256_add_ps( _mm256_add_ps( _mm256_mul_ps( ex, ey ), _mm256_mul_ps( ey, ez ) ), _mm256_mul_ps( ez, ex ) );
}

// Inclusive prefix sums of eight counts, plus carry in every lane: in registers, because eight scalar
// stores read back as one vector stall on store forwarding.
inline __m256i PrefixSum8( __m256i x, __m256i carry )
{
	x = _mm256_add_epi32( x, _mm256_slli_si256( x, 4 ) );
	x = _mm256_add_epi32( x, _mm256_slli_si256( x, 8 ) );
	const __m256i low = _mm256_shuffle_epi32( _mm256_permute2x128_si256( x, x, 0x08 ), 0xFF );  // sum of the low four, high half only
	return _mm256_add_epi32( _mm256_add_epi32( x, low ), carry );
}
#endif

template <uint32_t BINS> Split Builder::SplitAVX( const Task& t, const BVH::BVHNode& node, bool mayFork ) const
{
	float smin[3], scale[3];
	AxisScales( t.cent, BINS, smin, scale );
	const BVH::Fragment* records = Records( t ) - t.first;  // BinNode hands out ranges from t.first on
#if TINYBVH_AVX2
	AVXBins<BINS> packed;
	BinNode( t, mayFork, packed, [&]( uint32_t first, uint32_t count, AVXBins<BINS>& out ) {
		const BVH::Fragment* rec = records + first;
		const __m256 keep = _mm256_castsi256_ps( _mm256_setr_epi32( -1, -1, -1, 0, -1, -1, -1, 0 ) );
		const __m256 flipMin = _mm256_setr_ps( -0.0f, -0.0f, -0.0f, 0, 0, 0, 0, 0 );
		const __m128 vmin = _mm_setr_ps( smin[0], smin[1], smin[2], 0 ), vscale = _mm_setr_ps( scale[0], scale[1], scale[2], 0 );
		const __m128i maxBin = _mm_set1_epi32( (int)BINS - 1 );
		auto bin = [&]( AVXBins<BINS>& B, const BVH::Fragment& f ) {
			const __m256 r = _mm256_and_ps( _mm256_loadu_ps( &f.bmin.x ), keep );
			const __m128 c = _mm_add_ps( _mm256_castps256_ps128( r ), _mm256_extractf128_ps( r, 1 ) );
			const __m128i bi = _mm_min_epi32( _mm_cvttps_epi32( _mm_mul_ps( _mm_sub_ps( c, vmin ), vscale ) ), maxBin );
			const __m256 v = _mm256_xor_ps( r, flipMin );
			const uint32_t b0 = (uint32_t)_mm_cvtsi128_si32( bi ), b1 = (uint32_t)_mm_extract_epi32( bi, 1 ), b2 = (uint32_t)_mm_extract_epi32( bi, 2 );
			B.box[0][b0] = _mm256_max_ps( B.box[0][b0], v ), B.count[0][b0]++;
			B.box[1][b1] = _mm256_max_ps( B.box[1][b1], v ), B.count[1][b1]++;
			B.box[2][b2] = _mm256_max_ps( B.box[2][b2], v ), B.count[2][b2]++;
		};
		if (count < 512) { for (uint32_t i = 0; i < count; i++) bin( out, rec[i] ); return; }
		// Big ranges: a second set for the odd records. Neighbours often share a bin, and with one
		// set every update would wait for the previous one to go through memory.
		AVXBins<BINS> odd;
		uint32_t i = 0;
		for (; i + 1 < count; i += 2) bin( out, rec[i] ), bin( odd, rec[i + 1] );
		if (i < count) bin( out, rec[i] );
		out.Merge( odd );
	} );
	// The SAH sweep of SweepBins on the packed bins: prefix and suffix boxes are one max per bin, and
	// their areas are computed eight at a time (PackedAreas8), counts likewise (PrefixSum8; the right
	// count is the node's minus the left). The same costs as SweepBins up to rounding.
	Split s;
	s.bins = BINS;
	float invExt, area;
	if (!SweepScale( node.aabbMin, node.aabbMax, invExt, area )) return s;
	const __m256 inv8 = _mm256_set1_ps( invExt );
	const float leafCost = cint * (float)t.count * area;
	enum { PADDED = ( BINS + 7 ) & ~7u };
	// Lane j of group g evaluates the split before bin b = g + j + 1: left L[b - 1] (bins up to b - 1),
	// right R[b - 1] (bins from b on). Lanes from BINS - 1 on have no right side (count 0, never chosen).
	__m256 L[PADDED], R[PADDED];
	uint32_t padded[3][PADDED];  // counts, zero past BINS, when BINS is not a multiple of 8
	if (BINS != PADDED) for (int a = 0; a < 3; a++) for (uint32_t b = 0; b < PADDED; b++) padded[a][b] = b < BINS ? packed.count[a][b] : 0;
	const __m256 empty = _mm256_set1_ps( -1e30f );
	for (uint32_t b = BINS; b < PADDED; b++) L[b] = empty;
	for (uint32_t b = BINS - 1; b < PADDED; b++) R[b] = empty;
	const __m256 base = _mm256_set1_ps( ctrav * area ), vint = _mm256_set1_ps( cint ), none = _mm256_set1_ps( 1e30f );
	const __m256i total = _mm256_set1_epi32( (int)t.count ), last = _mm256_set1_epi32( 7 );
	// The costs of every plane first, then one search for the lowest; among equals the first axis and
	// then the first plane wins, as in a sequential sweep.
	__m256 cost[3][PADDED / 8], lowest = none;
	for (int a = 0; a < 3; a++)
	{
		for (uint32_t g = 0; g < PADDED; g += 8) cost[a][g / 8] = none;
		if (!( scale[a] > 0 )) continue;
		__m256 acc = empty;
		for (uint32_t b = 0; b < BINS; b++) acc = L[b] = _mm256_max_ps( acc, packed.box[a][b] );
		acc = empty;
		for (uint32_t b = BINS - 1; b-- > 0;) acc = R[b] = _mm256_max_ps( acc, packed.box[a][b + 1] );
		const uint32_t* counts = BINS == PADDED ? packed.count[a] : padded[a];
		__m256i carry = _mm256_setzero_si256();
		for (uint32_t g = 0; g < PADDED; g += 8)
		{
			const __m256i cl = PrefixSum8( _mm256_loadu_si256( (const __m256i*)( counts + g ) ), carry ), cr = _mm256_sub_epi32( total, cl );
			carry = _mm256_permutevar8x32_epi32( cl, last );
			const __m256 sum = _mm256_add_ps( _mm256_mul_ps( PackedAreas8( L + g, inv8 ), _mm256_cvtepi32_ps( cl ) ),
				_mm256_mul_ps( PackedAreas8( R + g, inv8 ), _mm256_cvtepi32_ps( cr ) ) );
			const __m256i bad = _mm256_or_si256( _mm256_cmpeq_epi32( cl, _mm256_setzero_si256() ), _mm256_cmpeq_epi32( cr, _mm256_setzero_si256() ) );
			cost[a][g / 8] = _mm256_blendv_ps( _mm256_add_ps( base, _mm256_mul_ps( vint, sum ) ), none, _mm256_castsi256_ps( bad ) );
			lowest = _mm256_min_ps( lowest, cost[a][g / 8] );
		}
	}
	__m256 m = _mm256_min_ps( lowest, _mm256_permute_ps( lowest, _MM_SHUFFLE( 2, 3, 0, 1 ) ) );
	m = _mm256_min_ps( m, _mm256_permute_ps( m, _MM_SHUFFLE( 1, 0, 3, 2 ) ) );
	m = _mm256_min_ps( m, _mm256_permute2f128_ps( m, m, 1 ) );
	if (!( _mm256_cvtss_f32( m ) < leafCost )) return s;
	for (int a = 0; a < 3; a++) for (uint32_t g = 0; g < PADDED; g += 8)
	{
		const int lanes = _mm256_movemask_ps( _mm256_cmp_ps( cost[a][g / 8], m, _CMP_EQ_OQ ) );
		if (!lanes) continue;
		uint32_t b = g + 1;
		while (!( lanes >> ( b - g - 1 ) & 1 )) b++;
		__m256 lo = empty, hi = empty;
		for (uint32_t i = 0; i < b; i++) lo = _mm256_max_ps( lo, packed.box[a][i] );
		for (uint32_t i = b; i < BINS; i++) hi = _mm256_max_ps( hi, packed.box[a][i] );
		s.axis = a, s.bin = b, s.smin = smin[a], s.scale = scale[a], s.bounds = true;
		s.lbox = AVXBins<BINS>::ToBox4( lo ), s.rbox = AVXBins<BINS>::ToBox4( hi );
		return s;
	}
	return s;
#else
	Bins<BINS> bins;
	BinNode( t, mayFork, bins, [&]( uint32_t first, uint32_t count, Bins<BINS>& out ) {
		const BVH::Fragment* rec = records + first;
		const BinScale bs( smin, scale );
		for (uint32_t i = 0; i < count; i++) out.Add( f4_load3( &rec[i].bmin.x ), f4_load3( &rec[i].bmax.x ), bs );
	} );
	return SweepBins( t, node, bins, smin, scale );
#endif
}

// Partition of the records themselves, with Partition's split test (the same primitives go left;
// only their order inside a child can differ). Big nodes at the top (mayFork) use all threads.
inline uint32_t Builder::PartitionRecords( const Task& t, const Split& s, Box4& lbox, Box4& rbox, Box4& lcent, Box4& rcent, bool mayFork ) const
{
	(void)mayFork;  // (only the AVX2 path forks)
	// Out of place, from this depth's buffer into the other one, without branches: every record is
	// written at both ends and only one end advances. The source stays intact, so a node that ends up
	// a leaf after all still finds its records where its depth says.
	BVH::Fragment* src = Records( t );
	BVH::Fragment* rec = ( ( t.depth & 1 ) ? frag : frag2 ) + t.first;
	const int a = s.axis;
	uint32_t leftCount;
	if (s.median)
	{
		leftCount = t.count / 2;
		std::nth_element( src, src + leftCount, src + t.count, [a]( const BVH::Fragment& x, const BVH::Fragment& y ) {
			const float sx = x.bmin[a] + x.bmax[a], sy = y.bmin[a] + y.bmax[a];
			return sx < sy || ( sx == sy && x.primIdx < y.primIdx );
		} );
		memcpy( rec, src, t.count * sizeof( BVH::Fragment ) );
	}
	else
	{
		uint32_t l = 0, r = t.count - 1;
#if TINYBVH_AVX2
		if (s.bounds)  // boxes from the bins; centroid bounds here, as [-c, c] with masked maxima
		{
			const __m256 keep = _mm256_castsi256_ps( _mm256_setr_epi32( -1, -1, -1, 0, -1, -1, -1, 0 ) );
			const __m256 flipMin = _mm256_setr_ps( -0.0f, -0.0f, -0.0f, 0, 0, 0, 0, 0 ), empty = _mm256_set1_ps( -1e30f );
			auto goesLeft = [&]( const BVH::Fragment& f ) { return BinOf( f.bmin[a] + f.bmax[a], s.smin, s.scale, s.bins ) < s.bin ? 1u : 0u; };
			// Records [i0, i1) to lefts from l up and rights from r down. 'exact': no record is written
			// outside its own place (the parallel case: the slots beyond belong to another thread).
			auto part = [&]( uint32_t i0, uint32_t i1, uint32_t l, uint32_t r, __m256& lc, __m256& rc, bool exact ) {
				lc = rc = empty;
				for (uint32_t i = i0; i < i1; i++)
				{
					const BVH::Fragment& f = src[i];
					const uint32_t left = goesLeft( f );
					const __m256 v = _mm256_and_ps( _mm256_loadu_ps( &f.bmin.x ), keep );
					const __m256 c = _mm256_add_ps( v, _mm256_permute2f128_ps( v, v, 1 ) );  // the sum in both halves
					const __m256 vc = _mm256_xor_ps( c, flipMin );
					const __m256 mask = _mm256_castsi256_ps( _mm256_set1_epi32( -(int)left ) );
					lc = _mm256_max_ps( lc, _mm256_blendv_ps( empty, vc, mask ) ), rc = _mm256_max_ps( rc, _mm256_blendv_ps( vc, empty, mask ) );
					if (exact) rec[left ? l : r] = f; else rec[l] = f, rec[r] = f;
					l += left, r -= 1 - left;
				}
				return l;
			};
			const uint32_t forkThreads = ForkThreads( mayFork, t.count );
			__m256 lc, rc;
			if (forkThreads == 1) l = part( 0, t.count, 0, t.count - 1, lc, rc, false );
			else
			{
				// The nodes at the top, on all threads: count each chunk's lefts, then partition every chunk
				// into its own part of both ends. Same order as one pass: lefts up, rights down.
				uint32_t chunk[65], lefts[64];
				__m256 lcs[64], rcs[64];
				for (uint32_t ti = 0; ti <= forkThreads; ti++) chunk[ti] = (uint32_t)( (uint64_t)t.count * ti / forkThreads );
				Fork( forkThreads, [&]( uint32_t ti ) {
					uint32_t k = 0;
					for (uint32_t i = chunk[ti]; i < chunk[ti + 1]; i++) k += goesLeft( src[i] );
					lefts[ti] = k;
				} );
				Fork( forkThreads, [&]( uint32_t ti ) {
					uint32_t lBefore = 0, rBefore = 0;
					for (uint32_t k = 0; k < ti; k++) lBefore += lefts[k], rBefore += chunk[k + 1] - chunk[k] - lefts[k];
					part( chunk[ti], chunk[ti + 1], lBefore, t.count - 1 - rBefore, lcs[ti], rcs[ti], true );
				} );
				lc = rc = empty, l = 0;
				for (uint32_t ti = 0; ti < forkThreads; ti++) lc = _mm256_max_ps( lc, lcs[ti] ), rc = _mm256_max_ps( rc, rcs[ti] ), l += lefts[ti];
			}
			lbox = s.lbox, rbox = s.rbox, lcent = AVXBins<4>::ToBox4( lc ), rcent = AVXBins<4>::ToBox4( rc );
			return l;
		}
#endif
		for (uint32_t i = 0; i < t.count; i++)
		{
			const BVH::Fragment& f = src[i];
			const uint32_t left = BinOf( f.bmin[a] + f.bmax[a], s.smin, s.scale, s.bins ) < s.bin ? 1 : 0;
			rec[l] = f, rec[r] = f;
			l += left, r -= 1 - left;
		}
		leftCount = l;
	}
	for (uint32_t i = 0; i < t.count; i++)
	{
		const f4 lo = f4_load3( &rec[i].bmin.x ), hi = f4_load3( &rec[i].bmax.x ), c = f4_add( lo, hi );
		if (i < leftCount) lbox.Grow( lo, hi ), lcent.Grow( c, c ); else rbox.Grow( lo, hi ), rcent.Grow( c, c );
	}
	return leftCount;
}

#if TINYBVH_AVX2
// PrepareRecords' record of triangle i by three aligned vector loads (see AlignedVertices), with
// primIdx in the w lane of bmin and clipped = 0 in that of bmax: one store each. False: unusable
// (an index out of range, a vertex beyond 1e37 or NaN), f left for the caller to empty.
inline bool AlignedTriangleRecord( const BuildInput& in, uint32_t i, BVH::Fragment& f )
{
	uint32_t i0 = i * 3, i1 = i0 + 1, i2 = i0 + 2;
	if (in.indices)
	{
		i0 = in.indices[i0], i1 = in.indices[i1], i2 = in.indices[i2];
		if (!( i0 < in.verts.count && i1 < in.verts.count && i2 < in.verts.count )) return false;
	}
	const __m128 v0 = _mm_load_ps( VertexAt( in.verts, i0 ) ), v1 = _mm_load_ps( VertexAt( in.verts, i1 ) ), v2 = _mm_load_ps( VertexAt( in.verts, i2 ) );
	const __m128 sign = _mm_set1_ps( -0.0f ), limit = _mm_set1_ps( 1e37f );
	const __m128 usable = _mm_and_ps( _mm_and_ps( _mm_cmple_ps( _mm_andnot_ps( sign, v0 ), limit ),
		_mm_cmple_ps( _mm_andnot_ps( sign, v1 ), limit ) ), _mm_cmple_ps( _mm_andnot_ps( sign, v2 ), limit ) );
	if (( _mm_movemask_ps( usable ) & 7 ) != 7) return false;  // NaN too
	const __m128 w0 = _mm_castsi128_ps( _mm_setr_epi32( -1, -1, -1, 0 ) );
	const __m128 lo = _mm_and_ps( _mm_min_ps( _mm_min_ps( v0, v1 ), v2 ), w0 ), hi = _mm_and_ps( _mm_max_ps( _mm_max_ps( v0, v1 ), v2 ), w0 );
	_mm_storeu_ps( &f.bmin.x, _mm_or_ps( lo, _mm_castsi128_ps( _mm_setr_epi32( 0, 0, 0, (int)i ) ) ) );
	_mm_storeu_ps( &f.bmax.x, hi );
	return true;
}
#endif

// Fragments (bvh.fragment, per primitive, as Prepare makes them) and the records: the usable ones,
// in primitive order. Two passes over threads: boxes and per-chunk counts, then the compaction.
inline bool Builder::PrepareRecords( BVH& bvh, const BuildInput& in, uint32_t threads, Box4& rootCent, BVH::Fragment*& rec )
{
	const uint32_t n = in.primCount;
	struct Part { Box4 box, cent; uint32_t valid = 0, offset = 0; } parts[64];
	auto chunk = [&]( uint32_t ti, uint32_t& a, uint32_t& b ) {
		a = (uint32_t)( (uint64_t)n * ti / threads ), b = (uint32_t)( (uint64_t)n * ( ti + 1 ) / threads );
	};
	Fork( threads, [&]( uint32_t ti ) {
		uint32_t a, b;
		chunk( ti, a, b );
		Part& part = parts[ti];
		for (uint32_t i = a; i < b; i++)
		{
			BVH::Fragment& f = bvh.fragment[i];
			f.primIdx = i, f.clipped = 0;
#if TINYBVH_AVX2
			const bool ok = in.boxes || in.getAABB ? PrimitiveBox( in, i, f.bmin, f.bmax ) : AlignedTriangleRecord( in, i, f );
#else
			const bool ok = PrimitiveBox( in, i, f.bmin, f.bmax );
#endif
			if (!ok) { f.bmin = bvhvec3( 1e30f, 1e30f, 1e30f ), f.bmax = bvhvec3( -1e30f, -1e30f, -1e30f ); continue; }
			const f4 lo = f4_load3( &f.bmin.x ), hi = f4_load3( &f.bmax.x ), c = f4_add( lo, hi );
			part.box.Grow( lo, hi ), part.cent.Grow( c, c ), part.valid++;
		}
	} );
	Box4 box;
	uint32_t valid = 0;
	for (uint32_t ti = 0; ti < threads; ti++) box.Grow( parts[ti].box ), rootCent.Grow( parts[ti].cent ), parts[ti].offset = valid, valid += parts[ti].valid;
	bvh.idxCount = valid;
	bvh.aabbMin = box.Min(), bvh.aabbMax = box.Max();
	if (valid == 0) return true;
	// Both buffers, in the node array when it has room (it always has: 2 nodes per primitive, nodes and
	// fragments 32 bytes each): the build writes its nodes to the scratch slots and packs them into
	// bvhNode only at the end, when the records are done with. A fresh allocation per build would cost
	// a page fault every 4 KiB (~8% of the build). Start's root write clobbers record 0: see BuildAVX.
	const size_t bytes = 2 * (size_t)valid * sizeof( BVH::Fragment );
	rec = bytes <= (size_t)bvh.allocatedNodes * sizeof( BVH::BVHNode ) ? (BVH::Fragment*)(void*)bvh.bvhNode : (BVH::Fragment*)bvh.Allocate( bytes );
	if (!rec) { bvh.idxCount = 0; return false; }
	Fork( threads, [&]( uint32_t ti ) {
		uint32_t a, b, o = parts[ti].offset;
		chunk( ti, a, b );
		for (uint32_t i = a; i < b; i++) if (bvh.fragment[i].bmin.x <= bvh.fragment[i].bmax.x) rec[o++] = bvh.fragment[i];
	} );
	return true;
}

// Shared by BuildAVX and BuildHQ: the rule that makes aligned vertex loads safe.
inline bool Builder::AlignedVertices( BVH& bvh, const bvhvec4slice& v, const char* who )
{
	if (v.count == 0 || ( ( (uintptr_t)v.data & 15 ) == 0 && ( v.stride & 15 ) == 0 )) return true;
	char msg[160];
	snprintf( msg, sizeof( msg ), "%s: vertices must be 16-byte aligned with a stride that is a multiple of 16 (stride %u)", who, v.stride );
	bvh.Release(), bvh.Fail( msg );
	return false;
}

inline void Builder::BuildAVX( BVH& bvh, const BuildInput& in )
{
	if (!AlignedVertices( bvh, in.verts, "BVH::BuildAVX" )) return;
	const Team team( BuildThreads( bvh.buildThreads, BuildWork( in ) ) );  // Start's thread count
	uint32_t threads;
	Box4 rootCent;
	BVH::Fragment* rec = nullptr;
	if (!Start( bvh, in, in.primCount, threads, rootCent, [&]( uint32_t th, Box4& rc ) { PrepareRecords( bvh, in, th, rc, rec ); } ))
	{
		if (rec != (BVH::Fragment*)(void*)bvh.bvhNode) bvh.Free( rec );
		return;
	}
	const bool inNodes = rec == (BVH::Fragment*)(void*)bvh.bvhNode;
	if (inNodes)  // Start wrote the root over record 0, the first usable fragment: put it back
	{
		uint32_t first = 0;
		while (!( bvh.fragment[first].bmin.x <= bvh.fragment[first].bmax.x )) first++;
		rec[0] = bvh.fragment[first];
	}
	Builder b{ bvh, rec, bvh.primIdx, bvh.scratchNode, threads, false, bvh.c_trav, PrimitiveCost( bvh, in ) };
	b.avx = true, b.frag2 = rec + bvh.idxCount;
	b.Run( rootCent, bvh.idxCount );  // primIdx too: see Leaf
	if (!inNodes) bvh.Free( rec );
	Finish( bvh );
}

} // namespace detail

TINYBVH_TRIANGLE_BUILDS( BuildAVX, detail::Builder::BuildAVX )

// ==== [build.sweep] ================================================================================
// Full-sweep SAH (MacDonald and Booth 1990), the quality baseline of the BVH-quality article: every
// split between neighbours in centroid order, on all three axes, is evaluated exactly. Primitives
// are sorted once per axis; a split partitions the three sorted lists stably, so they stay sorted:
// O(N log N) for the sorts, then O(N) per tree level. The lists and the area scratch are indexed by
// the node's range and the side flags by primitive, so subtrees on different threads never share an
// entry and the scheduler of [build.binned] runs it unchanged (the same tree for every thread count).
// Switched on with BVH::useFullSweep; it then serves every Build overload (BuildQuick ignores it).

namespace detail {

struct SweepState
{
	uint32_t* order[3];  // per axis: the primitives of a node's range sorted by centroid sum
	uint32_t* temp;      // stable-partition scratch, by range
	float* rightArea;    // sweep scratch, by range
	uint8_t* side;       // per primitive: 1 when it goes to the right child
};

// Sort key: centroid sum as an order-preserving integer above, primitive index below (ties).
inline uint64_t SweepKey( const BVH::Fragment& f, int a, uint32_t prim )
{
	const float s = f.bmin[a] + f.bmax[a];
	uint32_t u;
	memcpy( &u, &s, 4 );
	u = ( u & 0x80000000u ) ? ~u : ( u | 0x80000000u );
	return ( (uint64_t)u << 32 ) | prim;
}

// The node-level pieces of a full sweep over centroid-sorted lists, shared with BuildHQ ([build.sbvh],
// whose lists hold reference ids into its reference array instead of primitive indices). frag: the
// records the list values index; ord[a]: a node's values sorted on axis a.

// Lowers bestCost to the cost of the best split between neighbours of the three lists, and sets its
// axis and left count (untouched when no split beats bestCost). rightArea: count floats of scratch.
inline void SweepSortedLists( const BVH::Fragment* frag, const uint32_t* const ord[3], uint32_t count, const f4& inv, float area,
	float ctrav, float cint, float* rightArea, float& bestCost, int& bestAxis, uint32_t& bestPos )
{
	auto grow = [&]( Box4& b, uint32_t p ) { b.Grow( f4_load3( &frag[p].bmin.x ), f4_load3( &frag[p].bmax.x ) ); };
	for (int a = 0; a < 3; a++)
	{
		const uint32_t* o = ord[a];
		Box4 acc;
		for (uint32_t i = count - 1; i > 0; i--) grow( acc, o[i] ), rightArea[i] = acc.RelativeHalfArea( inv );
		acc = Box4();
		for (uint32_t i = 1; i < count; i++)
		{
			grow( acc, o[i - 1] );
			const float cost = ctrav * area + cint * ( acc.RelativeHalfArea( inv ) * (float)i + rightArea[i] * (float)( count - i ) );
			if (cost < bestCost) bestCost = cost, bestAxis = a, bestPos = i;
		}
	}
}

// Depth limit: the axis of the widest centroid spread (the caller splits its list at the median).
inline int WidestSortedAxis( const BVH::Fragment* frag, const uint32_t* const ord[3], uint32_t count )
{
	float widest = -1;
	int axis = 0;
	for (int a = 0; a < 3; a++)
	{
		const BVH::Fragment &lo = frag[ord[a][0]], &hi = frag[ord[a][count - 1]];
		const float spread = ( hi.bmin[a] + hi.bmax[a] ) - ( lo.bmin[a] + lo.bmax[a] );
		if (spread > widest) widest = spread, axis = a;
	}
	return axis;
}

// Boxes of the first pos and the remaining records of a sorted list; sumL / sumR: the sums of their
// relative half areas (BuildHQ shares its reference budget by them).
inline void SortedSplitBoxes( const BVH::Fragment* frag, const uint32_t* o, uint32_t count, uint32_t pos, const f4& inv,
	Box4& lbox, Box4& rbox, double* sumL = nullptr, double* sumR = nullptr )
{
	double s[2] = { 0, 0 };
	for (uint32_t i = 0; i < count; i++)
	{
		const f4 lo = f4_load3( &frag[o[i]].bmin.x ), hi = f4_load3( &frag[o[i]].bmax.x );
		( i < pos ? lbox : rbox ).Grow( lo, hi );
		if (sumL) s[i >= pos] += RelativeHalfArea( frag[o[i]].bmin, frag[o[i]].bmax, inv );
	}
	if (sumL) *sumL = s[0], *sumR = s[1];
}

// Splits the lists after position pos of list 'axis': flags each value's side (side[value]: 1 when it
// goes right), then partitions the other two lists stably, so all three stay sorted.
inline void PartitionSortedLists( uint32_t* const ord[3], uint32_t count, int axis, uint32_t pos, uint8_t* side, uint32_t* temp )
{
	for (uint32_t i = 0; i < count; i++) side[ord[axis][i]] = i >= pos;
	for (int a = 0; a < 3; a++) if (a != axis)
	{
		uint32_t *o = ord[a], l = 0, r = pos;
		for (uint32_t i = 0; i < count; i++) temp[side[o[i]] ? r++ : l++] = o[i];
		memcpy( o, temp, count * sizeof( uint32_t ) );
	}
}

// order[a][0, n): the values items[i] (i where items is null) sorted by the centroid sum of frag[value]
// on axis a, ties by value; the three sorts on up to three threads. keys: 3n of scratch.
inline void SortByCentroids( const BVH::Fragment* frag, const uint32_t* items, uint32_t n, uint32_t threads, uint32_t* const order[3], uint64_t* keys )
{
	const uint32_t sortThreads = std::min( threads, 3u );
	Fork( sortThreads, [&]( uint32_t ti ) {
		for (uint32_t a = ti; a < 3; a += sortThreads)
		{
			uint64_t* k = keys + (size_t)a * n;
			for (uint32_t i = 0; i < n; i++)
			{
				const uint32_t v = items ? items[i] : i;
				k[i] = SweepKey( frag[v], (int)a, v );
			}
			std::sort( k, k + n );
			for (uint32_t i = 0; i < n; i++) order[a][i] = (uint32_t)k[i];
		}
	} );
}

inline bool Builder::SweepSplitNode( const Task& t, Task& left, Task& right ) const
{
	BVH::BVHNode& node = slot[t.node];
	node.leftFirst = t.first, node.triCount = t.count;  // a leaf unless split below
	if (t.count < 2) return false;
	const SweepState& st = *sweep;
	float invExt, area;
	if (!SweepScale( node.aabbMin, node.aabbMax, invExt, area )) return false;
	const f4 inv = f4_set( invExt );
	float bestCost = cint * (float)t.count * area;
	int bestAxis = -1;
	uint32_t bestPos = 0;
	uint32_t* const ord[3] = { st.order[0] + t.first, st.order[1] + t.first, st.order[2] + t.first };
	SweepSortedLists( frag, ord, t.count, inv, area, ctrav, cint, st.rightArea + t.first, bestCost, bestAxis, bestPos );
	if (bestAxis < 0) return false;
	if (t.depth >= 32) bestAxis = WidestSortedAxis( frag, ord, t.count ), bestPos = t.count / 2;  // depth limit: object median
	Box4 lbox, rbox;
	SortedSplitBoxes( frag, ord[bestAxis], t.count, bestPos, inv, lbox, rbox );
	PartitionSortedLists( ord, t.count, bestAxis, bestPos, st.side, st.temp + t.first );
	const uint32_t pair = 2 * ( t.first + bestPos );  // slots as in [build.binned]
	BVH::BVHNode &l = slot[pair], &r = slot[pair + 1];
	l.aabbMin = lbox.Min(), l.aabbMax = lbox.Max(), r.aabbMin = rbox.Min(), r.aabbMax = rbox.Max();
	node.leftFirst = pair, node.triCount = 0;
	left.node = pair, left.first = t.first, left.count = bestPos, left.depth = t.depth + 1;
	right.node = pair + 1, right.first = t.first + bestPos, right.count = t.count - bestPos, right.depth = t.depth + 1;
	return true;
}

inline void Builder::BuildSweep( BVH& bvh, const BuildInput& in )
{
	const Team team( BuildThreads( bvh.buildThreads, BuildWork( in ) ) );  // Start's thread count
	uint32_t threads;
	Box4 rootCent;
	if (!Start( bvh, in, in.primCount, threads, rootCent, [&]( uint32_t th, Box4& rc ) { Prepare( bvh, in, th, rc ); } )) return;
	const uint32_t n = bvh.idxCount;
	SweepState st;
	uint32_t* lists = (uint32_t*)bvh.Allocate( (size_t)n * 5 * sizeof( uint32_t ) + bvh.triCount );
	uint64_t* keys = lists ? (uint64_t*)bvh.Allocate( (size_t)n * 3 * sizeof( uint64_t ) ) : nullptr;
	if (!keys) { bvh.Free( lists ), bvh.idxCount = 0, Finish( bvh ); return; }  // reported
	st.order[0] = lists, st.order[1] = lists + n, st.order[2] = lists + 2 * (size_t)n, st.temp = lists + 3 * (size_t)n;
	st.rightArea = (float*)( lists + 4 * (size_t)n ), st.side = (uint8_t*)( lists + 5 * (size_t)n );
	SortByCentroids( bvh.fragment, bvh.primIdx, n, threads, st.order, keys );
	bvh.Free( keys );
	Builder b{ bvh, bvh.fragment, bvh.primIdx, bvh.scratchNode, threads, false, bvh.c_trav, PrimitiveCost( bvh, in ) };
	b.sweep = &st;
	b.Run( rootCent, n );
	memcpy( bvh.primIdx, st.order[0], (size_t)n * sizeof( uint32_t ) );  // any list: each leaf's range holds its primitives
	bvh.Free( lists );
	Finish( bvh );
}

} // namespace detail


// ==== [build.sbvh] =================================================================================
// BuildHQ: SBVH (Stich, Friedrich, Dietrich 2009, "Spatial Splits in Bounding Volume Hierarchies").
// Each node weighs a leaf, the best object split and, when the two children of that object split
// overlap by more than alpha = 1e-5 of the root's area (the paper's test), the best spatial split.
// Object splits are exact, as in the paper: a full SAH sweep over the node's references sorted by
// centroid on each axis (the helpers of [build.sweep]). Spatial splits are binned: the node's box is
// cut into hqbvhbins equal slabs on each axis, every reference is clipped into each slab it spans (the
// triangle itself is clipped, then intersected with the reference's box, so repeated splits stay
// tight), and references are counted where they enter and leave. A chosen spatial split is followed
// by reference unsplitting (section 4.4 of the paper): a straddling reference goes to one side only
// when that is cheaper than duplicating it.
//
// Sorted lists: references live in one array by id (the primitives first, one new id per reference
// split in two); each node holds three lists of its ids, sorted by centroid sum on x, y and z, in its
// range of three list arrays. An object split partitions them stably, so they stay sorted; after a
// spatial split only the parts of split references have new boxes: each child sorts just those and
// merges them into its kept references, O(count + dup log dup) per node instead of a sort.
//
// Memory: every node owns the list slots [first, limit): its ids at the front, the rest its split
// budget. A spatial split may only add as many references as its budget; the children share what is
// left in proportion to the summed areas of their references (big references are the ones later
// planes cut), so the whole tree has at most (1 + hqSlack) x primitives references, all allocated up
// front (53 bytes per reference slot, plus 24 per primitive of sort keys). Ranges are disjoint, so the
// scheduler of [build.binned] builds subtrees on all threads; node pairs come from an atomic counter
// and the final depth-first pack (plus the leaf compaction below) gives the same tree for every thread
// count. hqHalfBins gives odd levels one bin more (the "half bin counts" of the BVH-quality article).
// Beyond depth 32 the object median is used, as in Build.
// Measured (samurai_monastry, 1 thread, C_INT = C_TRAV = 1, 8 bins, hqSlack 0.5): SAH 25.92 with
// 1.23x references (binned object splits and shares by count: 26.28 / 1.25x), vs 25.96 / 1.28x for
// Embree's rtcBuildBVH HIGH with spatial splits (given room for 2x); build 330 ms against Embree's
// 3322 ms in one bench run (the binned version: 501 ms, run next). The SAH moves by +-1% with the
// bin count without a trend (8..64 bins: 25.75..26.28), as the article found; hqSlack 1 gives
// 25.69 / 1.33x.

namespace detail {

struct SpatialState
{
	BuildInput in;                        // the triangles, for clipping
	BVH::Fragment* ref;                   // the references by id (primIdx, box of the part in this subtree)
	uint32_t* order[3];                   // per axis, by range: a node's reference ids by centroid sum
	uint32_t* temp;                       // by range: sweep and partition scratch
	uint64_t* keys;                       // by range: sort scratch for the parts of split references
	uint32_t* twin;                       // by id: the id of the right part of a reference split in two
	uint8_t* side;                        // by id: where a reference goes (spatial split: 0 left, 1 both, 2 right)
	std::atomic<uint32_t> nextRef{ 0 };   // ids for the right parts of split references
	std::atomic<uint32_t> nextSlot{ 2 };  // node pairs in the scratch array
	double minOverlap = 0;                // alpha x root half area
	uint32_t bins = HQBVHBINS;
	bool halfBins = false;
};

enum { HQ_MAX_BINS = 129 };

struct HQBins  // spatial bins: clipped boxes, references entering and leaving
{
	Box4 box[3][HQ_MAX_BINS];
	uint32_t enter[3][HQ_MAX_BINS], exit[3][HQ_MAX_BINS];
	void Clear( uint32_t nb )
	{
		for (int a = 0; a < 3; a++) for (uint32_t b = 0; b < nb; b++) box[a][b] = Box4(), enter[a][b] = exit[a][b] = 0;
	}
	void Merge( const HQBins& o, uint32_t nb )
	{
		for (int a = 0; a < 3; a++) for (uint32_t b = 0; b < nb; b++)
			box[a][b].Grow( o.box[a][b] ), enter[a][b] += o.enter[a][b], exit[a][b] += o.exit[a][b];
	}
};

inline void TriangleOf( const BuildInput& in, uint32_t prim, bvhvec3 v[3] )
{
	uint32_t i0 = prim * 3, i1 = i0 + 1, i2 = i0 + 2;
	if (in.indices) i0 = in.indices[i0], i1 = in.indices[i1], i2 = in.indices[i2];  // checked by Prepare
	v[0] = Vec3At( in.verts, i0 ), v[1] = Vec3At( in.verts, i1 ), v[2] = Vec3At( in.verts, i2 );
}

// Boxes of the parts of triangle v (that of r) in the count slabs [planes[s], planes[s + 1]] on axis a,
// each intersected with r's box: a part is bounded by the vertices inside its slab and the points
// where edges cross its two planes (each plane's crossings serve both slabs beside it). A part is
// empty (lo.x > hi.x) when rounding leaves nothing. emit( s, box ) receives them.
template <class F> inline void ClipSlabs( const bvhvec3 v[3], const BVH::Fragment& r, int a, const float* planes, uint32_t count, F&& emit )
{
	bvhvec3 lo[HQ_MAX_BINS], hi[HQ_MAX_BINS];
	for (uint32_t s = 0; s < count; s++) lo[s] = bvhvec3( 1e30f, 1e30f, 1e30f ), hi[s] = bvhvec3( -1e30f, -1e30f, -1e30f );
	auto add = [&]( uint32_t s, const bvhvec3& p ) { lo[s] = tinybvh_min( lo[s], p ), hi[s] = tinybvh_max( hi[s], p ); };
	for (int i = 0; i < 3; i++)
	{
		const bvhvec3 &p = v[i], &q = v[i == 2 ? 0 : i + 1];
		for (uint32_t s = 0; s < count; s++) if (p[a] >= planes[s] && p[a] <= planes[s + 1]) add( s, p );
		for (uint32_t k = 0; k <= count; k++)
		{
			const float c = planes[k];
			if (!( ( p[a] < c && q[a] > c ) || ( p[a] > c && q[a] < c ) )) continue;
			const float t = ( c - p[a] ) / ( q[a] - p[a] );
			bvhvec3 x = p + ( q - p ) * t;
			x[a] = c;
			if (k > 0) add( k - 1, x );
			if (k < count) add( k, x );
		}
	}
	for (uint32_t s = 0; s < count; s++)
	{
		bvhvec3 bmin = tinybvh_max( lo[s], r.bmin ), bmax = tinybvh_min( hi[s], r.bmax );
		bmin[a] = std::max( bmin[a], planes[s] ), bmax[a] = std::min( bmax[a], planes[s + 1] );
		Box4 b;
		if (bmin.x <= bmax.x && bmin.y <= bmax.y && bmin.z <= bmax.z)
			b.bmin = f4_load4( bmin.x, bmin.y, bmin.z, 0 ), b.bmax = f4_load4( bmax.x, bmax.y, bmax.z, 0 );
		emit( s, b );
	}
}

// Box of the part of the triangle of r between lo and hi on axis a (one slab of ClipSlabs).
inline Box4 ClipReference( const BuildInput& in, const BVH::Fragment& r, int a, float lo, float hi )
{
	const float planes[2] = { lo, hi };
	bvhvec3 v[3];
	TriangleOf( in, r.primIdx, v );
	Box4 part;
	ClipSlabs( v, r, a, planes, 1, [&]( uint32_t, const Box4& b ) { part = b; } );
	return part;
}

inline bool Empty( const Box4& b ) { return b.Min().x > b.Max().x; }
inline void StoreBox( BVH::Fragment& f, const Box4& b ) { f.bmin = b.Min(), f.bmax = b.Max(); }

// Spatial split, one axis: writes the reference ids of one child, sorted on axis a, to out. src: the
// node's list; keep: the side code of the child's own references (0 left, 2 right), which keep their
// boxes and so their order. The dup references split in two (code 1) have new boxes: they are sorted
// apart and merged in from the back. out has room for kept + dup ids; keys: dup of scratch.
inline void SpatialChildList( const SpatialState& st, const uint32_t* src, uint32_t count, int a, uint8_t keep, uint32_t kept,
	uint32_t dup, uint32_t* out, uint64_t* keys )
{
	uint32_t u = 0, c = kept;
	for (uint32_t i = 0; i < count; i++)
	{
		const uint32_t id = src[i], code = st.side[id];
		if (code == keep) out[u++] = id; else if (code == 1) out[c++] = keep ? st.twin[id] : id;
	}
	if (dup == 0) return;
	for (uint32_t j = 0; j < dup; j++) keys[j] = SweepKey( st.ref[out[kept + j]], a, j );
	std::sort( keys, keys + dup );
	for (uint32_t j = 0; j < dup; j++) keys[j] = ( keys[j] >> 32 << 32 ) | out[kept + (uint32_t)keys[j]];  // position -> id
	int64_t i = (int64_t)kept - 1, k = (int64_t)dup - 1;
	uint32_t w = kept + dup;
	while (k >= 0)
		if (i >= 0 && SweepKey( st.ref[out[i]], a, 0 ) >> 32 > keys[k] >> 32) out[--w] = out[i--];
		else out[--w] = (uint32_t)keys[k--];
}

inline bool Builder::SpatialSplitNode( const Task& t, Task& left, Task& right, bool mayFork ) const
{
	BVH::BVHNode& node = slot[t.node];
	node.leftFirst = t.first, node.triCount = t.count;  // a leaf unless split below
	if (t.count < 2) return false;
	const SpatialState& st = *spatial;
	BVH::Fragment* ref = st.ref;
	const uint32_t count = t.count, slack = t.limit - t.first - count;
	float invExt, area;
	if (!SweepScale( node.aabbMin, node.aabbMax, invExt, area )) return false;
	const f4 inv = f4_set( invExt );
	uint32_t* const ord[3] = { st.order[0] + t.first, st.order[1] + t.first, st.order[2] + t.first };
	// object split: the exact sweep over the sorted lists ([build.sweep])
	float bestCost = cint * (float)count * area;  // a leaf
	int objAxis = -1, spAxis = -1;
	uint32_t objPos = 0, spBin = 0;
	SweepSortedLists( ref, ord, count, inv, area, ctrav, cint, (float*)( st.temp + t.first ), bestCost, objAxis, objPos );
	Box4 objL, objR;
	double objSumL = 0, objSumR = 0;
	if (objAxis >= 0) SortedSplitBoxes( ref, ord[objAxis], count, objPos, inv, objL, objR, &objSumL, &objSumR );
	// spatial split: tried when the object split's children overlap noticeably (or there is none)
	uint32_t spLeft = 0, spRight = 0;
	Box4 spL, spR;
	bool trySpatial = slack > 0 && t.depth < 32;
	if (trySpatial && objAxis >= 0)
	{
		Box4 overlap;
		overlap.bmin = f4_max( objL.bmin, objR.bmin ), overlap.bmax = f4_min( objL.bmax, objR.bmax );
		trySpatial = HalfArea( overlap.Min(), overlap.Max() ) > st.minOverlap;
	}
	const uint32_t nb = st.bins + ( st.halfBins && ( t.depth & 1 ) ? 1 : 0 );
	const bvhvec3 nmin = node.aabbMin, ext = node.aabbMax - node.aabbMin;
	float spScale[3] = { 0, 0, 0 };
	auto spatialBin = [&]( int a, float x ) {
		const float p = ( x - nmin[a] ) * spScale[a];
		return p > 0 ? std::min( (uint32_t)p, nb - 1 ) : 0u;
	};
	auto plane = [&]( int a, uint32_t b ) { return nmin[a] + ext[a] / (float)nb * (float)b; };  // left side of bin b
	if (trySpatial)
	{
		for (int a = 0; a < 3; a++)
		{
			const float s = (float)nb / ext[a];
			spScale[a] = ( ext[a] > 0 && std::isfinite( s ) ) ? s : 0;
		}
		// bin: on all threads at the top of the tree (partial bins through the context, merged in order)
		HQBins bins;
		bins.Clear( nb );
		auto binRange = [&]( uint32_t first, uint32_t n, HQBins& out ) {
			for (uint32_t i = first; i < first + n; i++)
			{
				const BVH::Fragment& r = ref[ord[0][i]];
				bvhvec3 v[3];
				bool fetched = false;  // the triangle, once for all axes it straddles
				for (int a = 0; a < 3; a++) if (spScale[a] > 0)
				{
					const uint32_t b0 = spatialBin( a, r.bmin[a] ), b1 = spatialBin( a, r.bmax[a] );
					out.enter[a][b0]++, out.exit[a][b1]++;
					if (b0 == b1) { out.box[a][b0].Grow( f4_load3( &r.bmin.x ), f4_load3( &r.bmax.x ) ); continue; }
					if (!fetched) TriangleOf( st.in, r.primIdx, v ), fetched = true;
					float planes[HQ_MAX_BINS + 1];
					const uint32_t span = b1 - b0 + 1;
					planes[0] = r.bmin[a], planes[span] = r.bmax[a];
					for (uint32_t k = 1; k < span; k++) planes[k] = plane( a, b0 + k );
					ClipSlabs( v, r, a, planes, span, [&]( uint32_t k, const Box4& b ) { out.box[a][b0 + k].Grow( b ); } );
				}
			}
		};
		const uint32_t forkThreads = ForkThreads( mayFork, count );
		HQBins* part = forkThreads > 1 ? (HQBins*)bvh.Allocate( forkThreads * sizeof( HQBins ) ) : nullptr;
		if (!part) binRange( 0, count, bins );
		else
		{
			Fork( forkThreads, [&]( uint32_t ti ) {
				const uint32_t a = (uint32_t)( (uint64_t)count * ti / forkThreads ), b = (uint32_t)( (uint64_t)count * ( ti + 1 ) / forkThreads );
				part[ti].Clear( nb ), binRange( a, b - a, part[ti] );
			} );
			for (uint32_t ti = 0; ti < forkThreads; ti++) bins.Merge( part[ti], nb );
			bvh.Free( part );
		}
		// sweep the bins
		float leftArea[HQ_MAX_BINS];
		uint32_t leftCount[HQ_MAX_BINS];
		Box4 leftBox[HQ_MAX_BINS];
		for (int a = 0; a < 3; a++) if (spScale[a] > 0)
		{
			Box4 acc;
			uint32_t n = 0;
			for (uint32_t b = 0; b < nb - 1; b++)
				acc.Grow( bins.box[a][b] ), n += bins.enter[a][b], leftBox[b] = acc, leftArea[b] = n ? acc.RelativeHalfArea( inv ) : 0, leftCount[b] = n;
			acc = Box4(), n = 0;
			for (uint32_t b = nb - 1; b > 0; b--)
			{
				acc.Grow( bins.box[a][b] ), n += bins.exit[a][b];
				if (n == 0 || leftCount[b - 1] == 0 || leftCount[b - 1] + n > count + slack) continue;
				const float cost = ctrav * area + cint * ( leftArea[b - 1] * (float)leftCount[b - 1] + acc.RelativeHalfArea( inv ) * (float)n );
				if (cost < bestCost) bestCost = cost, spAxis = a, spBin = b, spL = leftBox[b - 1], spR = acc, spLeft = leftCount[b - 1], spRight = n;
			}
		}
	}
	if (objAxis < 0 && spAxis < 0) return false;  // a leaf is cheapest
	// partition: the children's boxes, sizes and sums of reference areas (which share the budget)
	uint32_t nl, nr, dup = 0;
	Box4 lbox, rbox;
	double sumL = 0, sumR = 0;
	if (t.depth >= 32 || spAxis < 0)
	{
		if (t.depth >= 32)  // depth limit: object median on the axis of the widest centroid spread
		{
			objAxis = WidestSortedAxis( ref, ord, count ), objPos = count / 2, objL = objR = Box4();
			SortedSplitBoxes( ref, ord[objAxis], count, objPos, inv, objL, objR, &objSumL, &objSumR );
		}
		PartitionSortedLists( ord, count, objAxis, objPos, st.side, st.temp + t.first );
		nl = objPos, nr = count - objPos, lbox = objL, rbox = objR, sumL = objSumL, sumR = objSumR;
	}
	else
	{
		// each reference goes left (code 0), right (2) or, when it straddles the plane, to one side or
		// to both, clipped (1): unsplitting puts it on one side when that is cheaper than duplicating it
		const int a = spAxis;
		const float pos = plane( a, spBin );
		const float aL = spL.RelativeHalfArea( inv ), aR = spR.RelativeHalfArea( inv );
		uint32_t n0 = 0, n2 = 0;
		auto add = [&]( Box4& box, double& sum, const Box4& b ) { box.Grow( b ), sum += b.RelativeHalfArea( inv ); };
		for (uint32_t i = 0; i < count; i++)
		{
			const uint32_t id = ord[a][i];
			BVH::Fragment& r = ref[id];
			Box4 b;
			b.Grow( f4_load3( &r.bmin.x ), f4_load3( &r.bmax.x ) );
			const uint32_t b0 = spatialBin( a, r.bmin[a] ), b1 = spatialBin( a, r.bmax[a] );
			uint32_t code = b1 < spBin ? 0 : b0 >= spBin ? 2 : 1;
			Box4 partL, partR;
			if (code == 1)
			{
				Box4 l = spL, rr = spR;
				l.Grow( b ), rr.Grow( b );
				const float cSplit = aL * (float)spLeft + aR * (float)spRight;
				const float cLeft = l.RelativeHalfArea( inv ) * (float)spLeft + aR * (float)( spRight - 1 );
				const float cRight = aL * (float)( spLeft - 1 ) + rr.RelativeHalfArea( inv ) * (float)spRight;
				if (dup < slack && cSplit <= cLeft && cSplit <= cRight)
				{
					partL = ClipReference( st.in, r, a, r.bmin[a], pos ), partR = ClipReference( st.in, r, a, pos, r.bmax[a] );
					if (Empty( partL )) code = 2; else if (Empty( partR )) code = 0;
				}
				else code = cLeft <= cRight ? 0 : 2;
				if (code == 0) spL = l, spRight--;
				else if (code == 2) spR = rr, spLeft--;
			}
			st.side[id] = (uint8_t)code;
			if (code == 0) add( lbox, sumL, b ), n0++;
			else if (code == 2) add( rbox, sumR, b ), n2++;
			else
			{
				const uint32_t id2 = spatial->nextRef.fetch_add( 1 );  // below limit: see BuildSpatial
				st.twin[id] = id2, ref[id2] = r, dup++;
				StoreBox( r, partL ), StoreBox( ref[id2], partR ), add( lbox, sumL, partL ), add( rbox, sumR, partR );
			}
		}
		nl = n0 + dup, nr = n2 + dup;
	}
	if (nl == 0 || nr == 0) return false;  // rounding left one side empty: stay a leaf
	// share the remaining budget by the children's sums of reference areas: big references are the
	// ones that straddle later planes (shares by count measured 0.7% higher SAH on samurai_monastry)
	const uint32_t remaining = slack - dup;
	const double sum = sumL + sumR;
	const uint32_t slackL = sum > 0 ? std::min( remaining, (uint32_t)( (double)remaining * ( sumL / sum ) ) )
		: (uint32_t)( (uint64_t)remaining * nl / ( nl + nr ) );
	for (int a = 0; a < 3; a++)  // the children's lists: left at the front, right after the left's budget
	{
		if (spAxis < 0 || t.depth >= 32) { if (slackL) memmove( ord[a] + nl + slackL, ord[a] + nl, (size_t)nr * sizeof( uint32_t ) ); continue; }
		uint32_t* src = st.temp + t.first;
		memcpy( src, ord[a], count * sizeof( uint32_t ) );
		SpatialChildList( st, src, count, a, 0, nl - dup, dup, ord[a], st.keys + t.first );
		SpatialChildList( st, src, count, a, 2, nr - dup, dup, ord[a] + nl + slackL, st.keys + t.first );
	}
	const uint32_t pair = spatial->nextSlot.fetch_add( 2 );
	BVH::BVHNode &l = slot[pair], &r = slot[pair + 1];
	l.aabbMin = lbox.Min(), l.aabbMax = lbox.Max(), r.aabbMin = rbox.Min(), r.aabbMax = rbox.Max();
	node.leftFirst = pair, node.triCount = 0;
	left.cent = right.cent = Box4();  // unused: the lists are sorted
	left.node = pair, left.first = t.first, left.count = nl, left.depth = t.depth + 1, left.limit = t.first + nl + slackL;
	right.node = pair + 1, right.first = t.first + nl + slackL, right.count = nr, right.depth = t.depth + 1, right.limit = t.limit;
	return true;
}

inline void Builder::BuildSpatial( BVH& bvh, const BuildInput& in )
{
	const float slackFraction = bvh.hqSlack >= 0 ? std::min( bvh.hqSlack, 4.0f ) : 0.0f;  // NaN: 0
	const uint64_t extra64 = (uint64_t)( (double)in.primCount * slackFraction );
	const uint32_t extra = (uint32_t)std::min<uint64_t>( extra64, in.primCount > 0x7fffffffu ? 0 : 0x7fffffffu - in.primCount );
	const Team team( BuildThreads( bvh.buildThreads, BuildWork( in ) ) );  // Start's thread count
	uint32_t threads;
	Box4 rootCent;
	if (!Start( bvh, in, in.primCount + extra, threads, rootCent, [&]( uint32_t th, Box4& rc ) { Prepare( bvh, in, th, rc ); } ))
	{
		bvh.refittable = false;
		return;
	}
	bvh.refittable = false;
	// Reference ids: the first n are the primitives; each split adds one, within the budget, so ids
	// stay below limit. Ids only address storage: every decision depends on boxes and list order
	// (ties by position), so the tree is the same for every thread count.
	const uint32_t n = bvh.idxCount, limit = n + extra;
	SpatialState st;
	st.ref = (BVH::Fragment*)bvh.Allocate( (size_t)limit * sizeof( BVH::Fragment ) );
	uint32_t* lists = st.ref ? (uint32_t*)bvh.Allocate( (size_t)limit * ( 5 * sizeof( uint32_t ) + 1 ) ) : nullptr;
	st.keys = lists ? (uint64_t*)bvh.Allocate( std::max( (size_t)limit, 3 * (size_t)n ) * sizeof( uint64_t ) ) : nullptr;
	if (!st.keys) { bvh.Free( lists ), bvh.Free( st.ref ), bvh.idxCount = 0, Finish( bvh ); return; }  // reported
	for (uint32_t a = 0; a < 3; a++) st.order[a] = lists + a * (size_t)limit;
	st.temp = lists + 3 * (size_t)limit, st.twin = lists + 4 * (size_t)limit, st.side = (uint8_t*)( lists + 5 * (size_t)limit );
	for (uint32_t i = 0; i < n; i++) st.ref[i] = bvh.fragment[bvh.primIdx[i]];
	SortByCentroids( st.ref, nullptr, n, threads, st.order, st.keys );
	st.nextRef = n, st.in = in, st.bins = std::max( 2u, std::min( bvh.hqbvhbins, (uint32_t)HQ_MAX_BINS - 1 ) ), st.halfBins = bvh.hqHalfBins;
	st.minOverlap = 1e-5 * HalfArea( bvh.aabbMin, bvh.aabbMax );
	Builder b{ bvh, bvh.fragment, bvh.primIdx, bvh.scratchNode, threads, false, bvh.c_trav, bvh.c_int };
	b.spatial = &st, b.capacity = limit;
	b.Run( rootCent, n );
	// leaves point into the lists, which have gaps: gather their primitives in node order
	uint32_t out = 0;
	for (uint32_t i = 0; i < bvh.usedNodes; i++) if (i != 1 && bvh.bvhNode[i].isLeaf())
	{
		BVH::BVHNode& leaf = bvh.bvhNode[i];
		for (uint32_t k = 0; k < leaf.triCount; k++) bvh.primIdx[out + k] = st.ref[st.order[0][leaf.leftFirst + k]].primIdx;
		leaf.leftFirst = out, out += leaf.triCount;
	}
	bvh.idxCount = out;
	bvh.Free( st.keys ), bvh.Free( lists ), bvh.Free( st.ref );
	Finish( bvh );
}

} // namespace detail

TINYBVH_TRIANGLE_BUILDS( BuildHQ, detail::Builder::BuildSpatial )
#undef TINYBVH_TRIANGLE_BUILDS
#undef TINYBVH_TRIANGLE_BUILDS_FLAT

// ==== [refit] ======================================================================================
// Every producer (the builders, Compact, CombineLeafs, SplitLeafs, ConvertFrom( BVH_Verbose ), Load)
// packs the nodes depth first with each child pair stored after its parent. One reverse pass over the
// array therefore meets both children before their parent: no recursion, no stack, and memory is
// streamed. The pass checks that order as it goes (it is what makes the pass correct) and counts the
// interior nodes: a packed tree without holes uses exactly 2 * interior + 2 slots (the root, the
// unused node 1 and one pair per interior node).

namespace detail {

enum RefitResult { PASS_OK, PASS_BAD_ORDER, PASS_RETRY };

// What needs the internals of BVH and BVH_Verbose beyond building: refit, leaf operations,
// conversions, files. Declared here, defined in the sections named.
struct Maintenance
{
	// [refit]
	template <int MODE, bool WIDE, bool FAST> static RefitResult RefitPass( BVH& bvh, uint32_t& interior, bool& usable, uint32_t& badNode );
	template <int MODE, bool WIDE> static RefitResult Refit( BVH& bvh, uint32_t& interior, bool& usable, uint32_t& badNode );
	static bool Refit( BVH& bvh );
	// [optimize]
	static bool Adopt( BVH& bvh, BVH::BVHNode* nodes, uint32_t used, uint32_t* prims, uint32_t refs, uint32_t cap );
	template <class Source> static bool Pack( BVH& bvh, const Source& src, uint32_t maxSplitPrims, const char* who );
	static bool CombineLeafs( BVH& bvh, uint32_t maxPrims );
	static bool ConvertToVerbose( BVH_Verbose& out, const BVH& bvh );
	static bool Optimize( BVH_Verbose& v, uint32_t iterations, bool extreme, OptimizeProgress progress, void* userdata );
	// [io]
	static bool Load( BVH& bvh, const char* fileName, const BuildInput& in );
};

// Vertex i of a slice as an f4 (w undefined): one 16-byte load when the stride allows it (WIDE: a
// stride below 16 could make that load run past the last vertex).
template <bool WIDE> inline f4 LoadVertex( const bvhvec4slice& v, uint32_t i )
{
	const float* p = VertexAt( v, i );
	return WIDE ? f4_load( p ) : f4_load4( p[0], p[1], p[2], 0 );
}

inline void StoreBox( BVH::BVHNode& n, f4 lo, f4 hi ) { f4_store3( &n.aabbMin.x, lo ), f4_store3( &n.aabbMax.x, hi ); }

// MODE 0: triangles, 1: indexed triangles, 2: custom geometry; WIDE: vertex stride >= 16.
// FAST: the common case only (every primitive usable, nothing to leave out): it gives up, with
// PASS_RETRY, at the first primitive that is not, and Refit runs the careful pass (FAST false, the
// build's rules one primitive at a time) over the whole tree instead. Giving up by branch, not by a
// flag that the loop carries, keeps each node's loads independent of the last node's checks; with
// the counts in locals (not through references, which every node store could alias) and a blend
// store, 0.85 instead of 1.01 ms on samurai_monastry (tinybvh_bench, Build+Refit). Fills interior
// (the count) and usable (false if a primitive in the tree is now unusable); PASS_BAD_ORDER at the
// first node that breaks the parent-before-child order or indexes outside the arrays (badNode).
template <int MODE, bool WIDE, bool FAST> RefitResult Maintenance::RefitPass( BVH& bvh, uint32_t& interiorOut, bool& usable, uint32_t& badNode )
{
	BuildInput in;  // the careful path: one primitive at a time, the build's own rules
	in.verts = bvh.verts, in.indices = bvh.vertIdx, in.getAABB = bvh.customGetAABB, in.primCount = bvh.triCount;
	// locals: a store to a node could alias the BVH's own fields, which would be reloaded per node
	const bvhvec4slice verts = bvh.verts;
	const uint32_t *const primIdx = bvh.primIdx, *const vertIdx = bvh.vertIdx;
	const uint32_t used = bvh.usedNodes, vertexCount = verts.count, tris = bvh.triCount, refs = bvh.idxCount;
	BVH::BVHNode* const nodes = bvh.bvhNode;
	uint32_t interior = 0;
	if (used == 2 || used == 0) { badNode = 0; return PASS_BAD_ORDER; }  // 1 (a root leaf) or 2 * interior + 2
	auto fit = [&]( const uint32_t i ) {
		BVH::BVHNode& n = nodes[i];
		const uint32_t first = n.leftFirst, count = n.triCount;
		f4 lo = f4_set( 1e30f ), hi = f4_set( -1e30f );
		if (!count)  // interior: the union of its pair, refitted already
		{
			if (first <= i || first + 1 >= used) { badNode = i; return PASS_BAD_ORDER; }
			interior++;
			const float *a = &nodes[first].aabbMin.x, *b = &nodes[first + 1].aabbMin.x;
			lo = f4_min( f4_load( a ), f4_load( b ) ), hi = f4_max( f4_load( a + 4 ), f4_load( b + 4 ) );  // lane 3 unused
		}
		else
		{
			if ((uint64_t)first + count > refs) { badNode = i; return PASS_BAD_ORDER; }
			const uint32_t* prim = primIdx + first;
			if (FAST)  // leaf of triangles: min/max over the vertices; the sum catches NaN and inf
			{
				f4 poison = f4_set( 0 );
				for (uint32_t k = 0; k < count; k++)
				{
					const uint32_t p = prim[k];
					uint32_t i0 = p * 3, i1 = i0 + 1, i2 = i0 + 2;
					if (p >= tris) return PASS_RETRY;
					if (MODE == 1)
					{
						i0 = vertIdx[i0], i1 = vertIdx[i1], i2 = vertIdx[i2];
						if (i0 >= vertexCount || i1 >= vertexCount || i2 >= vertexCount) return PASS_RETRY;
					}
					const f4 v0 = LoadVertex<WIDE>( verts, i0 ), v1 = LoadVertex<WIDE>( verts, i1 ), v2 = LoadVertex<WIDE>( verts, i2 );
					lo = f4_min( f4_min( lo, v0 ), f4_min( v1, v2 ) ), hi = f4_max( f4_max( hi, v0 ), f4_max( v1, v2 ) );
					poison = f4_add( poison, f4_add( v0, f4_add( v1, v2 ) ) );  // min/max may drop a NaN; a sum never does
				}
				if (!f4_usable_box( poison, lo, hi )) return PASS_RETRY;
			}
			else  // custom geometry, or the careful pass: the build's rules, one by one
			{
				for (uint32_t k = 0; k < count; k++)
				{
					bvhvec3 bmin, bmax;
					if (prim[k] >= tris || !PrimitiveBox( in, prim[k], bmin, bmax )) { usable = false; continue; }
					lo = f4_min( lo, f4_load4( bmin.x, bmin.y, bmin.z, 0 ) ), hi = f4_max( hi, f4_load4( bmax.x, bmax.y, bmax.z, 0 ) );
				}
			}
		}
		StoreBox( n, lo, hi );
		return PASS_OK;
	};
	for (uint32_t i = used - 1; i >= 2; i--) if (const RefitResult r = fit( i )) return r;  // slot 1 is unused
	if (const RefitResult r = fit( 0 )) return r;
	interiorOut = interior;
	return PASS_OK;
}

// The fast pass, then the careful one where the fast one gave up.
template <int MODE, bool WIDE> RefitResult Maintenance::Refit( BVH& bvh, uint32_t& interior, bool& usable, uint32_t& badNode )
{
	const RefitResult r = MODE == 2 ? PASS_RETRY : RefitPass<MODE, WIDE, true>( bvh, interior, usable, badNode );
	return r == PASS_RETRY ? RefitPass<MODE, WIDE, false>( bvh, interior, usable, badNode ) : r;
}

bool Maintenance::Refit( BVH& bvh )
{
	bvh.lastError[0] = 0;
	if (!bvh.refittable)
	{
		bvh.Fail( "BVH::Refit: this tree cannot be refitted (BuildHQ leaves bound clipped triangle parts; a TLAS is rebuilt): rebuild it" );
		return false;
	}
	if (!bvh.bvhNode || bvh.idxCount == 0 || bvh.usedNodes == 0) return true;  // empty: nothing to fit
	uint32_t interior = 0, badNode = 0;
	bool usable = true;
	RefitResult r;
#ifndef NO_CUSTOM_GEOMETRY
	if (bvh.customGetAABB) r = Refit<2, false>( bvh, interior, usable, badNode ); else
#endif
	if (bvh.verts.stride >= 16) r = bvh.vertIdx ? Refit<1, true>( bvh, interior, usable, badNode ) : Refit<0, true>( bvh, interior, usable, badNode );
	else r = bvh.vertIdx ? Refit<1, false>( bvh, interior, usable, badNode ) : Refit<0, false>( bvh, interior, usable, badNode );
	char msg[160];
	if (r != PASS_OK)
	{
		snprintf( msg, sizeof( msg ), "BVH::Refit: node %u is stored before a child or indexes outside the tree (not a packed tree): call Compact() first", badNode );
		bvh.Fail( msg );
		return false;
	}
	const uint32_t expected = bvh.bvhNode[0].isLeaf() ? 1 : 2 * interior + 2;
	if (bvh.usedNodes != expected)
	{
		snprintf( msg, sizeof( msg ), "BVH::Refit: the node array has holes (%u slots, %u in the tree): call Compact() first", bvh.usedNodes, expected );
		bvh.Fail( msg );
		return false;
	}
	bvh.aabbMin = bvh.bvhNode[0].aabbMin, bvh.aabbMax = bvh.bvhNode[0].aabbMax;
	if (!usable)
	{
		bvh.Fail( "BVH::Refit: a primitive in the tree now has a NaN, infinite or huge vertex (or a bad index); it is skipped: rebuild" );
		return false;
	}
	return true;
}

} // namespace detail

bool BVH::Refit() { return detail::Maintenance::Refit( *this ); }

// ==== [optimize] ===================================================================================
// Leaf operations and the conversion back from BVH_Verbose share one packer (Pack): it walks a source
// tree depth first and writes the canonical layout into fresh arrays (pairs at leftFirst, node 1
// unused, children after parents, leaf indices in depth-first order), collapsing marked subtrees into
// one leaf (CombineLeafs) or splitting big leaves (SplitLeafs) on the way. Nothing works in place: on
// out of memory or a broken source the tree is left as it was.

namespace detail {

static const uint32_t kNoNode = 0xffffffffu;
static const bvhvec3 kEmptyMin( 1e30f, 1e30f, 1e30f ), kEmptyMax( -1e30f, -1e30f, -1e30f );  // an empty box

// Fragments as a build makes them, from the primitives as they are now.
inline void PrimitiveFragments( const BuildInput& in, BVH::Fragment* frag )
{
	for (uint32_t i = 0; i < in.primCount; i++)
	{
		BVH::Fragment& f = frag[i];
		f.primIdx = i, f.clipped = 0;
		if (!PrimitiveBox( in, i, f.bmin, f.bmax )) f.bmin = kEmptyMin, f.bmax = kEmptyMax;
	}
}

inline BuildInput InputOf( const BVH& bvh )
{
	BuildInput in;
	in.verts = bvh.verts, in.indices = bvh.vertIdx, in.getAABB = bvh.customGetAABB, in.primCount = bvh.triCount;
	if (bvh.isTLAS() && bvh.triCount) in.boxes = (const int8_t*)&bvh.instList[0].aabbMin, in.boxStride = sizeof( BLASInstance );  // [tlas]
	return in;
}

// Installs packed arrays (nodes: 2 * cap slots, prims: cap) and frees the old ones. The fragments
// stay (reallocated when the capacity changes) or, with refill, are recomputed from the primitives.
bool Maintenance::Adopt( BVH& bvh, BVH::BVHNode* nodes, uint32_t used, uint32_t* prims, uint32_t refs, uint32_t cap )
{
	const bool refill = !bvh.fragment || bvh.allocatedPrims < bvh.triCount;
	BVH::Fragment* frag = bvh.fragment;
	if (cap != bvh.allocatedPrims || refill)
	{
		frag = (BVH::Fragment*)bvh.Allocate( (size_t)cap * sizeof( BVH::Fragment ) );
		if (!frag) { bvh.Free( nodes ), bvh.Free( prims ); return false; }
		if (refill) PrimitiveFragments( InputOf( bvh ), frag );
		else memcpy( frag, bvh.fragment, (size_t)bvh.triCount * sizeof( BVH::Fragment ) );
		bvh.Free( bvh.fragment );
	}
	bvh.Free( bvh.bvhNode ), bvh.Free( bvh.primIdx ), bvh.Free( bvh.scratchNode );
	bvh.bvhNode = nodes, bvh.primIdx = prims, bvh.fragment = frag, bvh.scratchNode = nullptr;
	bvh.usedNodes = used, bvh.idxCount = refs, bvh.allocatedPrims = cap, bvh.allocatedNodes = 2 * cap;
	bvh.aabbMin = nodes[0].aabbMin, bvh.aabbMax = nodes[0].aabbMax;
	bvh.RefreshTLASPairs();  // (Compact, SplitLeafs, CombineLeafs, Optimize may be applied to a TLAS)
	return true;
}

// Splits leaf 'node' of a packed tree (prims[first, first + count)) at the object median of the
// longest centroid axis until leaves hold at most maxPrims, within TINYBVH_MAX_DEPTH. Child boxes are
// the primitives' boxes clipped to the parent, so clipped (BuildHQ) leaves stay inside their parent.
inline void SplitLeaf( BVH::BVHNode* out, uint32_t* prims, const BuildInput& in, uint32_t node, uint32_t depth,
	uint32_t maxPrims, uint32_t& used )
{
	struct Part { uint32_t node, depth; } stack[TINYBVH_MAX_DEPTH + 2];
	uint32_t sp = 0;
	stack[sp++] = { node, depth };
	auto centroid = [&]( uint32_t prim, int axis, const BVH::BVHNode& parent ) {
		bvhvec3 lo, hi;
		if (!PrimitiveBox( in, prim, lo, hi )) return parent.aabbMin[axis] + parent.aabbMax[axis];
		return lo[axis] + hi[axis];
	};
	while (sp > 0)
	{
		const Part p = stack[--sp];
		BVH::BVHNode& n = out[p.node];
		if (n.triCount <= maxPrims || p.depth >= TINYBVH_MAX_DEPTH) continue;
		const uint32_t first = n.leftFirst, count = n.triCount, half = count / 2;
		bvhvec3 clo = kEmptyMin, chi = kEmptyMax;
		for (uint32_t i = 0; i < count; i++)
		{
			const bvhvec3 c( centroid( prims[first + i], 0, n ), centroid( prims[first + i], 1, n ), centroid( prims[first + i], 2, n ) );
			clo = tinybvh_min( clo, c ), chi = tinybvh_max( chi, c );
		}
		const bvhvec3 ext = chi - clo;
		const int axis = ext.x >= ext.y && ext.x >= ext.z ? 0 : ( ext.y >= ext.z ? 1 : 2 );
		std::nth_element( prims + first, prims + first + half, prims + first + count, [&]( uint32_t a, uint32_t b ) {
			const float ca = centroid( a, axis, n ), cb = centroid( b, axis, n );
			return ca < cb || ( ca == cb && a < b );
		} );
		const uint32_t pair = used;
		used += 2;
		for (uint32_t c = 0; c < 2; c++)
		{
			BVH::BVHNode& child = out[pair + c];
			child.leftFirst = first + c * half, child.triCount = c ? count - half : half;
			bvhvec3 lo = kEmptyMin, hi = kEmptyMax;
			for (uint32_t i = 0; i < child.triCount; i++)
			{
				bvhvec3 a, b;
				if (PrimitiveBox( in, prims[child.leftFirst + i], a, b )) lo = tinybvh_min( lo, a ), hi = tinybvh_max( hi, b );
			}
			child.aabbMin = tinybvh_max( lo, n.aabbMin ), child.aabbMax = tinybvh_min( hi, n.aabbMax );
			stack[sp++] = { pair + c, p.depth + 1 };
		}
		n.leftFirst = pair, n.triCount = 0;
	}
}

template <class Source> bool Maintenance::Pack( BVH& bvh, const Source& src, uint32_t maxSplitPrims, const char* who )
{
	const uint32_t refs = src.Refs();
	const uint32_t cap = std::max( std::max( bvh.allocatedPrims, std::max( refs, 1u ) ), std::max( bvh.triCount, src.NodeBound() / 2 + 1 ) );
	BVH::BVHNode* out = (BVH::BVHNode*)bvh.Allocate( 2 * (size_t)cap * sizeof( BVH::BVHNode ) );
	uint32_t* prims = out ? (uint32_t*)bvh.Allocate( (size_t)cap * sizeof( uint32_t ) ) : nullptr;
	if (!prims) { bvh.Free( out ); return false; }
	memset( out + 1, 0, sizeof( BVH::BVHNode ) );  // the unused slot: defined bytes (files, copies)
	const BuildInput in = InputOf( bvh );
	struct Item { uint32_t src, dst, depth; } stack[TINYBVH_MAX_DEPTH + 2];
	uint32_t sp = 0, used = 2, cursor = 0;
	stack[sp++] = { src.Root(), 0, 0 };
	const char* error = nullptr;
	while (sp > 0 && !error)
	{
		const Item it = stack[--sp];
		BVH::BVHNode& n = out[it.dst];
		if (!src.Valid( it.src, refs - cursor )) { error = "a node indexes outside the tree"; break; }
		src.Box( it.src, n.aabbMin, n.aabbMax );
		if (src.IsLeaf( it.src ))  // leaf: its indices (all of the subtree when collapsed) go next
		{
			n.leftFirst = cursor, n.triCount = src.Gather( it.src, prims + cursor );
			cursor += n.triCount;
			if (maxSplitPrims && n.triCount > maxSplitPrims) SplitLeaf( out, prims, in, it.dst, it.depth, maxSplitPrims, used );
			continue;
		}
		if (it.depth >= TINYBVH_MAX_DEPTH) { error = "the tree is deeper than TINYBVH_MAX_DEPTH"; break; }
		uint32_t l, r;
		src.Children( it.src, l, r );
		n.leftFirst = used, n.triCount = 0;  // descend: the pair goes to the next free slots
		stack[sp++] = { r, used + 1, it.depth + 1 }, stack[sp++] = { l, used, it.depth + 1 };
		used += 2;
	}
	if (error)
	{
		char msg[160];
		snprintf( msg, sizeof( msg ), "%s: %s", who, error );
		bvh.Free( out ), bvh.Free( prims ), bvh.Fail( msg );
		return false;
	}
	if (out[0].isLeaf()) used = 1;
	return Adopt( bvh, out, used, prims, cursor, cap );
}

// The canonical tree as a Pack source. collapse (optional): subtrees to emit as one leaf; dedupe:
// drop repeated indices in such a leaf (BuildHQ trees reference a triangle from several leaves).
struct PackFromBVH
{
	const BVH& bvh;
	const uint8_t* collapse = nullptr;
	bool dedupe = false;
	uint32_t Root() const { return 0; }
	uint32_t Refs() const { return bvh.idxCount; }
	uint32_t NodeBound() const { return bvh.usedNodes; }
	bool Valid( uint32_t i, uint32_t refsLeft ) const
	{
		if (i >= bvh.usedNodes) return false;
		const BVH::BVHNode& n = bvh.bvhNode[i];
		if (n.isLeaf()) return n.triCount <= refsLeft && (uint64_t)n.leftFirst + n.triCount <= bvh.idxCount;
		return n.leftFirst >= 2 && n.leftFirst + 1 < bvh.usedNodes && ( !collapse || !collapse[i] || PrimCountBelow( i ) <= refsLeft );
	}
	uint32_t PrimCountBelow( uint32_t i ) const { return (uint32_t)bvh.PrimCount( i ); }
	bool IsLeaf( uint32_t i ) const { return bvh.bvhNode[i].isLeaf() || ( collapse && collapse[i] ); }
	void Children( uint32_t i, uint32_t& l, uint32_t& r ) const { l = bvh.bvhNode[i].leftFirst, r = l + 1; }
	void Box( uint32_t i, bvhvec3& lo, bvhvec3& hi ) const { lo = bvh.bvhNode[i].aabbMin, hi = bvh.bvhNode[i].aabbMax; }
	uint32_t Gather( uint32_t i, uint32_t* out ) const
	{
		uint32_t count = 0, stack[TINYBVH_MAX_DEPTH + 2], sp = 0;
		stack[sp++] = i;
		while (sp > 0)  // collapse is only set on trees Compact has checked
		{
			const BVH::BVHNode& n = bvh.bvhNode[stack[--sp]];
			if (n.isLeaf()) { memcpy( out + count, bvh.primIdx + n.leftFirst, n.triCount * sizeof( uint32_t ) ), count += n.triCount; continue; }
			if (sp + 2 <= TINYBVH_MAX_DEPTH + 2) stack[sp++] = n.leftFirst + 1, stack[sp++] = n.leftFirst;
		}
		if (dedupe && count > 1) std::sort( out, out + count ), count = (uint32_t)( std::unique( out, out + count ) - out );
		return count;
	}
};

struct PackFromVerbose
{
	const BVH_Verbose& v;
	uint32_t Root() const { return 0; }
	uint32_t Refs() const { return v.idxCount; }
	uint32_t NodeBound() const { return v.usedNodes + 1; }
	bool Valid( uint32_t i, uint32_t refsLeft ) const
	{
		if (i >= v.usedNodes) return false;
		const BVH_Verbose::BVHNode& n = v.bvhNode[i];
		if (n.isLeaf()) return n.triCount <= refsLeft && (uint64_t)n.firstTri + n.triCount <= v.idxCount;
		return n.left < v.usedNodes && n.right < v.usedNodes;
	}
	bool IsLeaf( uint32_t i ) const { return v.bvhNode[i].isLeaf(); }
	void Children( uint32_t i, uint32_t& l, uint32_t& r ) const { l = v.bvhNode[i].left, r = v.bvhNode[i].right; }
	void Box( uint32_t i, bvhvec3& lo, bvhvec3& hi ) const { lo = v.bvhNode[i].aabbMin, hi = v.bvhNode[i].aabbMax; }
	uint32_t Gather( uint32_t i, uint32_t* out ) const
	{
		const BVH_Verbose::BVHNode& n = v.bvhNode[i];
		memcpy( out, v.primIdx + n.firstTri, n.triCount * sizeof( uint32_t ) );
		return n.triCount;
	}
};

// SAH-optimal leaf creation bottom-up on a packed tree: a subtree becomes one leaf when that costs no
// more than the subtree (c_int * count * area against c_trav * area + the children's best costs).
bool Maintenance::CombineLeafs( BVH& bvh, uint32_t maxPrims )
{
	if (!bvh.bvhNode || bvh.idxCount == 0) return true;
	if (!Pack( bvh, PackFromBVH{ bvh }, 0, "BVH::CombineLeafs" )) return false;  // packed: children after parents
	const uint32_t n = bvh.usedNodes;
	double* cost = (double*)bvh.Allocate( (size_t)n * ( sizeof( double ) + sizeof( uint32_t ) + 1 ) );
	if (!cost) return false;
	uint32_t* count = (uint32_t*)( cost + n );
	uint8_t* collapse = (uint8_t*)( count + n );
	memset( collapse, 0, n );
	for (uint32_t i = n; i-- > 0;)
	{
		if (i == 1) continue;
		const BVH::BVHNode& node = bvh.bvhNode[i];
		const double area = HalfArea( node.aabbMin, node.aabbMax );
		if (node.isLeaf()) { count[i] = node.triCount, cost[i] = bvh.c_int * area * node.triCount; continue; }
		const uint32_t l = node.leftFirst, r = l + 1;
		count[i] = count[l] + count[r];
		const double split = bvh.c_trav * area + cost[l] + cost[r], leaf = bvh.c_int * area * count[i];
		collapse[i] = count[i] <= maxPrims && leaf <= split;
		cost[i] = collapse[i] ? leaf : split;
	}
	PackFromBVH src{ bvh };
	src.collapse = collapse, src.dedupe = !bvh.refittable;
	const bool ok = Pack( bvh, src, 0, "BVH::CombineLeafs" );
	bvh.Free( cost );
	return ok;
}

bool Maintenance::ConvertToVerbose( BVH_Verbose& out, const BVH& bvh )
{
	out.Release();
	out.lastError[0] = 0;
	if (&bvh != &out.bvh)
	{
		out.bvh = bvh;
		if (out.bvh.LastError()[0]) { out.Fail( out.bvh.LastError() ); return false; }
	}
	out.verts = bvh.verts, out.vertIdx = bvh.vertIdx, out.customGetAABB = bvh.customGetAABB, out.refittable = bvh.refittable;
	out.triCount = bvh.triCount, out.c_trav = bvh.c_trav, out.c_int = bvh.c_int, out.aabbMin = bvh.aabbMin, out.aabbMax = bvh.aabbMax;
	if (!bvh.bvhNode || bvh.idxCount == 0 || bvh.usedNodes == 0) return true;  // empty: no nodes
	const uint32_t n = bvh.usedNodes;
	out.bvhNode = (BVH_Verbose::BVHNode*)out.Allocate( (size_t)n * sizeof( BVH_Verbose::BVHNode ) );
	out.primIdx = out.bvhNode ? (uint32_t*)out.Allocate( (size_t)bvh.idxCount * sizeof( uint32_t ) ) : nullptr;
	uint32_t* order = out.primIdx ? (uint32_t*)out.Allocate( (size_t)n * sizeof( uint32_t ) ) : nullptr;
	if (!order) { out.Release(); return false; }
	memcpy( out.primIdx, bvh.primIdx, (size_t)bvh.idxCount * sizeof( uint32_t ) );
	for (uint32_t i = 0; i < n; i++)  // every slot free until the walk reaches it
	{
		BVH_Verbose::BVHNode& v = out.bvhNode[i];
		v.aabbMin = bvh.bvhNode[i].aabbMin, v.aabbMax = bvh.bvhNode[i].aabbMax;
		v.left = v.right = v.parent = kNoNode, v.triCount = v.firstTri = v.height = 0;
	}
	// Preorder walk from the root: links, then heights in reverse preorder (children first).
	struct Item { uint32_t node, depth; } stack[TINYBVH_MAX_DEPTH + 2];
	uint32_t sp = 0, visited = 0;
	stack[sp++] = { 0, 0 };
	const char* error = nullptr;
	while (sp > 0 && !error)
	{
		const Item it = stack[--sp];
		const BVH::BVHNode& b = bvh.bvhNode[it.node];
		BVH_Verbose::BVHNode& v = out.bvhNode[it.node];
		if (visited == n) { error = "BVH_Verbose::ConvertFrom: a node is reached twice"; break; }
		order[visited++] = it.node;
		if (b.isLeaf())
		{
			if ((uint64_t)b.leftFirst + b.triCount > bvh.idxCount) { error = "BVH_Verbose::ConvertFrom: a leaf indexes past idxCount"; break; }
			v.firstTri = b.leftFirst, v.triCount = b.triCount;
			continue;
		}
		if (b.leftFirst < 2 || b.leftFirst + 1 >= n) { error = "BVH_Verbose::ConvertFrom: a node has children out of range"; break; }
		if (it.depth >= TINYBVH_MAX_DEPTH) { error = "BVH_Verbose::ConvertFrom: the tree is deeper than TINYBVH_MAX_DEPTH"; break; }
		v.left = b.leftFirst, v.right = b.leftFirst + 1;
		out.bvhNode[v.left].parent = out.bvhNode[v.right].parent = it.node;
		stack[sp++] = { v.right, it.depth + 1 }, stack[sp++] = { v.left, it.depth + 1 };
	}
	for (uint32_t k = visited; k-- > 0 && !error;)
	{
		BVH_Verbose::BVHNode& v = out.bvhNode[order[k]];
		if (!v.isLeaf()) v.height = 1 + std::max( out.bvhNode[v.left].height, out.bvhNode[v.right].height );
	}
	out.Free( order );
	if (error) { out.Release(), out.Fail( error ); return false; }
	out.usedNodes = out.allocatedNodes = n, out.idxCount = bvh.idxCount;
	return true;
}

// Bittner, Hapala, Havran 2013, "Fast Insertion-Based Optimization of Bounding Volume Hierarchies".
// A move takes an interior node N out together with its parent P (N's sibling takes P's place) and
// reinserts N's two children, each where a best-first branch-and-bound search finds the smallest
// increase of the SAH: inserting L as the sibling of x costs area( x + L ) for the new parent plus
// the growth of every ancestor of x (the 'induced' cost, which only grows on the way down, so a
// subtree whose induced cost plus area( L ) exceeds the best found is cut). Only interior areas
// change, so the SAH change of a move is exactly (insert costs - removal gain) * c_trav. Unlike the
// paper, a move that does not lower the SAH is undone (the same topology rebuilt, boxes recomputed,
// so bit for bit the tree before), which makes the optimizer monotone: no snapshot is needed.
struct Reinsertion
{
	typedef BVH_Verbose::BVHNode Node;
	struct Candidate { float cost; uint32_t node, depth; };
	Node* n;
	uint32_t root;
	Candidate* heap;
	uint32_t *stamp = nullptr, epoch = 0;  // optional: when each node last changed (see Treelet)
	// The stamps a move replaced, so that undoing it also undoes them: a move that is tried and
	// undone changes no treelet, and the next treelet pass may skip them (samurai_monastry: the
	// passes after the first took 22-28 ms whatever they gained, as most nodes were touched by
	// undone moves). When the log is full the stamps stay: that only costs a pass some work.
	struct Stamped { uint32_t node, stamp; } log[512];
	uint32_t logged = 0;
	bool logFull = false;

	void Touch( uint32_t i )
	{
		if (!stamp || stamp[i] == epoch) return;
		if (logged < sizeof( log ) / sizeof( log[0] )) log[logged++] = { i, stamp[i] }; else logFull = true;
		stamp[i] = epoch;
	}
	void BeginMove() { logged = 0, logFull = false; }
	void UndoStamps()
	{
		if (!logFull) while (logged > 0) logged--, stamp[log[logged].node] = log[logged].stamp;
	}

	static float Area( const Node& a ) { return tinybvh_half_area( a.aabbMax - a.aabbMin ); }
	static float UnionArea( const Node& a, const Node& b )
	{
		return tinybvh_half_area( tinybvh_max( a.aabbMax, b.aabbMax ) - tinybvh_min( a.aabbMin, b.aabbMin ) );
	}
	uint32_t Sibling( uint32_t i ) const { const Node& p = n[n[i].parent]; return p.left == i ? p.right : p.left; }
	void Replace( uint32_t parent, uint32_t from, uint32_t to )  // relink: 'to' takes 'from's place under parent
	{
		if (parent == kNoNode) root = to; else if (n[parent].left == from) n[parent].left = to; else n[parent].right = to;
		if (parent != kNoNode) Touch( parent );
		n[to].parent = parent;
	}
	// Recomputes boxes and heights from i up to the root (stopping where nothing changes); returns the
	// total area decrease.
	double RefitUp( uint32_t i )
	{
		double gain = 0;
		for (; i != kNoNode; i = n[i].parent)
		{
			Node& a = n[i];
			const Node &l = n[a.left], &r = n[a.right];
			const bvhvec3 lo = tinybvh_min( l.aabbMin, r.aabbMin ), hi = tinybvh_max( l.aabbMax, r.aabbMax );
			const uint32_t h = 1 + std::max( l.height, r.height );
			if (lo.x == a.aabbMin.x && lo.y == a.aabbMin.y && lo.z == a.aabbMin.z && hi.x == a.aabbMax.x &&
				hi.y == a.aabbMax.y && hi.z == a.aabbMax.z && h == a.height) break;
			const float before = Area( a );
			a.aabbMin = lo, a.aabbMax = hi, a.height = h, Touch( i );
			gain += (double)before - Area( a );
		}
		return gain;
	}
	// Takes subtree L out; its sibling takes the parent's place. Returns the freed parent slot and
	// adds the area that leaves the tree to gain.
	uint32_t Detach( uint32_t L, double& gain )
	{
		const uint32_t P = n[L].parent, S = Sibling( L ), G = n[P].parent;
		gain += Area( n[P] );
		Replace( G, P, S );
		if (G != kNoNode) gain += RefitUp( G );
		n[L].parent = kNoNode;
		return P;
	}
	// Puts subtree L beside x under the free slot F.
	void Attach( uint32_t L, uint32_t x, uint32_t F )
	{
		const uint32_t G = n[x].parent;
		Node& f = n[F];
		f.left = x, f.right = L, f.triCount = 0, f.height = 0;
		f.aabbMin = kEmptyMin, f.aabbMax = kEmptyMax;
		Replace( G, x, F );
		n[x].parent = F, n[L].parent = F;
		RefitUp( F );
	}
	// Best-first search (a binary heap on the induced cost) for the sibling of L with the smallest
	// SAH increase that keeps every leaf within TINYBVH_MAX_DEPTH, if that is below 'bound' (a
	// move is kept only if its insertions cost less than its removal gained: the caller's bound,
	// and the cut it gives from the start, ends most searches of a failing move early; samurai_
	// monastry: the rounds' moves -45%). kNoNode if there is none.
	uint32_t FindBest( uint32_t L, float& bestCost, double bound )
	{
		const Node& l = n[L];
		const float areaL = Area( l );
		auto later = []( const Candidate& a, const Candidate& b ) { return a.cost > b.cost; };
		uint32_t best = kNoNode, size = 0;
		// (widened by a float rounding: a cost at the bound still fails the caller's exact test)
		bestCost = bound > 0 ? (float)( bound * ( 1 + 1e-6 ) ) : 0.0f;
		if (bestCost <= areaL) return kNoNode;  // (a NaN bound searches nothing either)
		heap[size++] = { 0, root, 0 };
		while (size > 0)
		{
			std::pop_heap( heap, heap + size, later );
			const Candidate c = heap[--size];
			if (c.cost + areaL >= bestCost) break;  // nothing left can beat the best
			const Node& x = n[c.node];
			const float total = c.cost + UnionArea( x, l );
			if (total < bestCost && c.depth + 1 + std::max( l.height, x.height ) <= TINYBVH_MAX_DEPTH) bestCost = total, best = c.node;
			if (x.isLeaf()) continue;
			const float induced = total - Area( x );
			if (induced + areaL >= bestCost) continue;
			heap[size++] = { induced, x.left, c.depth + 1 }, std::push_heap( heap, heap + size, later );
			heap[size++] = { induced, x.right, c.depth + 1 }, std::push_heap( heap, heap + size, later );
		}
		return best;
	}
	// The plain reinsertion (extreme mode adds it): subtree N moves as a whole to its best place.
	double MoveSubtree( uint32_t N, double minGain )
	{
		if (N == root || n[N].parent == kNoNode) return 0;
		BeginMove();
		const uint32_t S = Sibling( N );
		double gain = 0, ignored = 0;
		const uint32_t freeP = Detach( N, gain );
		float cost = 0;
		const uint32_t x = FindBest( N, cost, gain - minGain );
		if (x != kNoNode)
		{
			Attach( N, x, freeP );
			if (gain - cost > minGain) return gain - cost;
			Detach( N, ignored );
		}
		Attach( N, S, freeP );  // undo
		UndoStamps();
		return 0;
	}
	// One move (see above); returns the SAH area decrease it made (0 when undone or impossible).
	double Move( uint32_t N, double minGain )
	{
		if (N == root || n[N].isLeaf() || n[N].parent == kNoNode || n[N].parent == N) return 0;
		BeginMove();
		const uint32_t S = Sibling( N );
		uint32_t A = n[N].left, B = n[N].right;
		if (Area( n[B] ) > Area( n[A] )) std::swap( A, B );  // the larger child first
		double gain = Area( n[N] );
		const uint32_t freeP = Detach( N, gain ), freeN = N;
		n[A].parent = n[B].parent = kNoNode;
		float costA = 0, costB = 0;
		const uint32_t xA = FindBest( A, costA, gain - minGain - Area( n[B] ) );  // (B's insertion costs at least its area)
		if (xA != kNoNode)
		{
			Attach( A, xA, freeP );
			const uint32_t xB = FindBest( B, costB, gain - minGain - costA );
			if (xB != kNoNode)
			{
				Attach( B, xB, freeN );
				const double net = gain - costA - costB;
				if (net > minGain) return net;
				double ignored = 0;
				Detach( B, ignored );
			}
			double ignored = 0;
			Detach( A, ignored );
		}
		// undo: N over A and B again, beside S under P
		Node& m = n[freeN];
		m.left = A, m.right = B, m.triCount = 0, m.height = 1 + std::max( n[A].height, n[B].height );
		m.aabbMin = tinybvh_min( n[A].aabbMin, n[B].aabbMin ), m.aabbMax = tinybvh_max( n[A].aabbMax, n[B].aabbMax );
		n[A].parent = n[B].parent = freeN;
		Touch( freeN );
		Attach( freeN, S, freeP );
		UndoStamps();
		return 0;
	}
};

// Karras, Aila 2013, "Fast Parallel Construction of High-Quality Bounding Volume Hierarchies",
// section 4: treelet restructuring. A treelet grows from a root by replacing its largest-area leaf
// that is an interior node of the tree with that node's two children, until it has kLeaves leaves.
// Dynamic programming over the subsets of those leaves then finds the binary tree over them with
// the smallest sum of interior areas (the leaves' subtrees stay as they are, so that sum is all of
// the treelet's share of the SAH), and the treelet is rewritten in its own slots when that is lower.
// Reinsertion moves one subtree at a time; this reorders a neighbourhood at once, and the two
// alternate (see Maintenance::Optimize). Cost: 2^7 subset boxes and 3^7 / 2 splits per treelet.
struct Treelet
{
	typedef BVH_Verbose::BVHNode Node;
	struct Visit { uint32_t node, depth; };
	static const uint32_t kLeaves = 7, kSets = 1u << kLeaves;
	Node* n;
	// Optional change stamps (Reinsertion sets them too): pass 'epoch' skips a treelet none of whose
	// nodes changed since pass epoch - 1 began, as its best topology is then the one it has.
	uint32_t *stamp = nullptr, epoch = 0;
	uint32_t leaf[kLeaves], inner[kLeaves - 1], leafs, inners;
	// Areas in double (HalfArea), as SAHCost sums them: huge coordinates overflow float areas.
	double cost[kSets];            // subset -> least area sum of a subtree over it, its own node included
	uint8_t part[kSets];           // subset -> the part of that best split that holds its lowest leaf
	uint32_t slot[kSets];          // subset -> its node in the rewritten treelet
	bvhvec3 lo[kSets], hi[kSets];  // subset -> the union of its leaves' boxes

	static double Area( const Node& a ) { return HalfArea( a.aabbMin, a.aabbMax ); }
	void Grow( uint32_t root )
	{
		leafs = 2, inners = 1, inner[0] = root, leaf[0] = n[root].left, leaf[1] = n[root].right;
		while (leafs < kLeaves)
		{
			uint32_t best = kNoNode;
			double bestArea = -1;
			for (uint32_t i = 0; i < leafs; i++)
			{
				const double a = n[leaf[i]].isLeaf() ? -1 : Area( n[leaf[i]] );
				if (a > bestArea) bestArea = a, best = i;
			}
			if (best == kNoNode) break;  // only tree leaves left
			const uint32_t x = leaf[best];
			inner[inners++] = x, leaf[best] = n[x].left, leaf[leafs++] = n[x].right;
		}
	}
	// Restructures the treelet under root (at depth 'depth'); returns the area decrease, 0 if kept.
	double Restructure( uint32_t root, uint32_t depth, double minGain )
	{
		Grow( root );
		if (leafs < 3) return 0;  // two leaves have one topology
		if (stamp)
		{
			bool changed = false;
			for (uint32_t i = 0; i < inners; i++) changed |= stamp[inner[i]] + 1 >= epoch;
			for (uint32_t i = 0; i < leafs; i++) changed |= stamp[leaf[i]] + 1 >= epoch;
			if (!changed) return 0;
		}
		for (uint32_t i = 0; i < leafs; i++) lo[1u << i] = n[leaf[i]].aabbMin, hi[1u << i] = n[leaf[i]].aabbMax, cost[1u << i] = 0;
		const uint32_t full = ( 1u << leafs ) - 1;
		for (uint32_t s = 3; s <= full; s++)  // subsets after their subsets
		{
			const uint32_t low = s & ( 0u - s ), rest = s ^ low;
			if (rest == 0) continue;  // one leaf
			lo[s] = tinybvh_min( lo[rest], lo[low] ), hi[s] = tinybvh_max( hi[rest], hi[low] );
			double best = std::numeric_limits<double>::infinity();
			uint32_t bestPart = low;  // a local: a store to part (bytes) could alias cost in the loop
			for (uint32_t q = ( rest - 1 ) & rest;; q = ( q - 1 ) & rest)  // each split once: 'low' joins q (q != rest)
			{
				const double c = cost[low | q] + cost[rest ^ q];
				if (c < best) best = c, bestPart = low | q;
				if (q == 0) break;
			}
			cost[s] = HalfArea( lo[s], hi[s] ) + best, part[s] = (uint8_t)bestPart;
		}
		// plan: the interior subsets top-down (breadth first) and the height the treelet would have
		uint32_t plan[kLeaves - 1], planDepth[kLeaves - 1], count = 0, height = 0;
		double before = 0;
		const double after = cost[full];
		for (uint32_t i = 0; i < inners; i++) before += Area( n[inner[i]] );
		plan[count] = full, planDepth[count++] = 0;
		for (uint32_t k = 0; k < count; k++)
		{
			const uint32_t sets[2] = { part[plan[k]], plan[k] ^ part[plan[k]] };
			for (const uint32_t c : sets)
			{
				if (c & ( c - 1 )) { plan[count] = c, planDepth[count++] = planDepth[k] + 1; continue; }
				uint32_t i = 0;
				while (!( c >> i & 1 )) i++;
				slot[c] = leaf[i], height = std::max( height, planDepth[k] + 1 + n[leaf[i]].height );
			}
		}
		if (!( before - after > minGain ) || depth + height > TINYBVH_MAX_DEPTH) return 0;  // (NaN: kept)
		// rewrite in the treelet's slots (the root keeps its own and its parent); heights bottom-up
		for (uint32_t k = 0; k < count; k++) slot[plan[k]] = inner[k];
		for (uint32_t k = 0; k < count; k++)
		{
			Node& a = n[inner[k]];
			a.left = slot[part[plan[k]]], a.right = slot[plan[k] ^ part[plan[k]]], a.triCount = 0;
			a.aabbMin = lo[plan[k]], a.aabbMax = hi[plan[k]];
			n[a.left].parent = n[a.right].parent = inner[k];
		}
		for (uint32_t k = count; k-- > 0;)
		{
			n[inner[k]].height = 1 + std::max( n[n[inner[k]].left].height, n[n[inner[k]].right].height );
			if (stamp) stamp[inner[k]] = epoch;
		}
		for (uint32_t i = n[root].parent; i != kNoNode; i = n[i].parent)  // the heights above may change either way
		{
			const uint32_t h = 1 + std::max( n[n[i].left].height, n[n[i].right].height );
			if (h == n[i].height) break;
			n[i].height = h;
			if (stamp) stamp[i] = epoch;
		}
		return before - after;
	}
	// One bottom-up pass: every interior node under root, after all nodes below it, as a treelet
	// root (a rewrite only reuses slots below its root, which the pass has visited already). order:
	// room for every slot. Returns the area decrease.
	double Pass( uint32_t root, Visit* order, double minGain )
	{
		Visit stack[TINYBVH_MAX_DEPTH + 2];
		uint32_t count = 0, sp = 0;
		stack[sp++] = { root, 0 };
		while (sp > 0)  // preorder; read backwards, every node comes after its descendants
		{
			const Visit it = stack[--sp];
			const Node& a = n[it.node];
			if (a.isLeaf()) continue;
			order[count++] = it;
			stack[sp++] = { a.right, it.depth + 1 }, stack[sp++] = { a.left, it.depth + 1 };
		}
		double gain = 0;
		while (count > 0) --count, gain += Restructure( order[count].node, order[count].depth, minGain );
		return gain;
	}
};

// Moves the root from slot r to slot 0 (the node there moves to r), fixing every link to either.
inline void RootToSlotZero( BVH_Verbose::BVHNode* n, uint32_t r )
{
	if (r == 0) return;
	const uint32_t xParent = n[0].parent;  // the node at 0 is in the tree (freed slots are reused at once)
	std::swap( n[0], n[r] );
	BVH_Verbose::BVHNode &root = n[0], &x = n[r];
	if (root.left == 0) root.left = r; else if (root.right == 0) root.right = r;  // x was a child of the root
	n[root.left].parent = n[root.right].parent = 0;
	if (!x.isLeaf()) n[x.left].parent = n[x.right].parent = r;
	if (xParent == r) x.parent = 0;
	else if (n[xParent].left == 0) n[xParent].left = r;
	else n[xParent].right = r;
}

bool Maintenance::Optimize( BVH_Verbose& v, uint32_t iterations, bool extreme, OptimizeProgress progress, void* userdata )
{
	v.lastError[0] = 0;
	if (!v.bvhNode || v.usedNodes < 3 || v.bvhNode[0].isLeaf() || iterations == 0) return true;
	const uint32_t slots = v.usedNodes;
	struct Score { float m; uint32_t node; };
	Reinsertion r;
	r.n = v.bvhNode, r.root = 0;
	r.heap = (Reinsertion::Candidate*)v.Allocate( ( (size_t)slots + 2 ) * sizeof( Reinsertion::Candidate ) );
	Score* score = r.heap ? (Score*)v.Allocate( (size_t)slots * sizeof( Score ) ) : nullptr;
	Treelet t;
	t.n = v.bvhNode;
	Treelet::Visit* order = score ? (Treelet::Visit*)v.Allocate( (size_t)slots * ( sizeof( Treelet::Visit ) + sizeof( uint32_t ) ) ) : nullptr;
	if (!order) { v.Free( r.heap ), v.Free( score ); return false; }
	t.stamp = r.stamp = (uint32_t*)( order + slots );
	memset( t.stamp, 0, (size_t)slots * sizeof( uint32_t ) );
	const float startSAH = v.SAHCost();
	const double rootArea = std::max( (double)Reinsertion::Area( v.bvhNode[0] ), 1e-30 );
	double cost = startSAH * rootArea / v.c_trav;  // in area units of c_trav (only those change)
	const float invRoot = (float)( 1.0 / rootArea );
	// Rounds: a treelet pass over the whole tree, then score the interior nodes by area inefficiency
	// (M_sum * M_min * M_area of Bittner et al.) and move the worst fraction; stop when a round gains
	// less than 0.01% of the SAH. Measured on samurai_monastry (binned SAH 31.59, 1 thread, best of
	// several runs, BVH::Optimize with CombineLeafs): reinsertion alone, 10% per round: 25.74
	// (0.14 s); with the treelet passes, 10%: 25.61 (0.25 s), 15% (the default): 25.58 (0.27 s), 20%
	// 25.57 (0.33 s); all nodes every round, extreme: 25.52 (2.2 s). Treelets of 9 or 10 leaves, a
	// sweep-SAH start, or leaves split to single primitives first all end at 25.5 to 25.7: that is
	// where these local moves converge on this scene (an exact optimum of every subtree of up to 12
	// primitives would gain 0.03 more). The passes are cheap after the first because of the stamps.
	// From the classic 8-bin binned tree (TINYBVH_TOP_BINS 8: SAH 33.45) the same rounds reach 25.66,
	// -23.3%; the times of the bounded searches and undone stamps: tinybvh_bench_optimize (bench/).
	const float fraction = extreme ? 0.25f : 0.15f;
	for (uint32_t round = 0; round < iterations; round++)
	{
		const double minGain = 1e-7 * cost;
		t.epoch = r.epoch = round + 1;
		double gained = t.Pass( r.root, order, minGain );
		cost -= gained;
		uint32_t count = 0, stack[TINYBVH_MAX_DEPTH + 2], sp = 0;
		stack[sp++] = r.root;
		while (sp > 0)
		{
			const uint32_t i = stack[--sp];
			const BVH_Verbose::BVHNode& a = v.bvhNode[i];
			if (a.isLeaf()) continue;
			if (i != r.root)
			{
				const float area = Reinsertion::Area( a ) * invRoot, al = Reinsertion::Area( v.bvhNode[a.left] ) * invRoot;
				const float ar = Reinsertion::Area( v.bvhNode[a.right] ) * invRoot;
				score[count++] = { area * area * area / ( std::max( 0.5f * ( al + ar ), 1e-30f ) * std::max( std::min( al, ar ), 1e-30f ) ), i };
			}
			stack[sp++] = a.right, stack[sp++] = a.left;
		}
		if (count == 0) break;
		const uint32_t batch = std::max( 1u, std::min( count, (uint32_t)( fraction * (float)count ) ) );
		auto worse = []( const Score& a, const Score& b ) { return a.m > b.m || ( a.m == b.m && a.node < b.node ); };
		std::nth_element( score, score + batch - 1, score + count, worse );
		std::sort( score, score + batch, worse );
		double moved = 0;
		for (uint32_t k = 0; k < batch; k++)
		{
			const uint32_t N = score[k].node;
			moved += r.Move( N, minGain );
			if (!extreme) continue;
			moved += r.MoveSubtree( N, minGain );
			if (!v.bvhNode[N].isLeaf())
			{
				const uint32_t a = v.bvhNode[N].left, b = v.bvhNode[N].right;
				moved += r.MoveSubtree( a, minGain ), moved += r.MoveSubtree( b, minGain );
			}
		}
		cost -= moved, gained += moved;
		if (progress && !progress( round + 1, iterations, (float)( cost * v.c_trav / rootArea ), userdata )) break;
		if (gained < 1e-4 * cost) break;
	}
	RootToSlotZero( v.bvhNode, r.root );
	v.Free( r.heap ), v.Free( score ), v.Free( order );
	v.aabbMin = v.bvhNode[0].aabbMin, v.aabbMax = v.bvhNode[0].aabbMax;
	return true;
}

} // namespace detail

BVH_Verbose::~BVH_Verbose() { Release(); }

void BVH_Verbose::Release()
{
	Free( bvhNode ), Free( primIdx );
	bvhNode = nullptr, primIdx = nullptr;
	usedNodes = allocatedNodes = idxCount = 0;
}

bool BVH_Verbose::ConvertFrom( const BVH& original ) { return detail::Maintenance::ConvertToVerbose( *this, original ); }

bool BVH_Verbose::Optimize( uint32_t iterations, bool extreme, OptimizeProgress progress, void* userdata )
{
	return detail::Maintenance::Optimize( *this, iterations, extreme, progress, userdata );
}

float BVH_Verbose::SAHCost( uint32_t nodeIdx ) const
{
	if (!bvhNode || idxCount == 0 || nodeIdx >= usedNodes) return 0;
	const double rootArea = detail::HalfArea( bvhNode[nodeIdx].aabbMin, bvhNode[nodeIdx].aabbMax );
	double cost = 0;
	uint32_t stack[TINYBVH_MAX_DEPTH + 2], sp = 0;
	stack[sp++] = nodeIdx;
	while (sp > 0)
	{
		const BVHNode& n = bvhNode[stack[--sp]];
		const double p = rootArea > 0 ? detail::HalfArea( n.aabbMin, n.aabbMax ) / rootArea : 1.0;
		if (n.isLeaf()) { cost += c_int * p * n.triCount; continue; }
		cost += c_trav * p;
		if (sp + 2 > TINYBVH_MAX_DEPTH + 2) return -1;
		stack[sp++] = n.left, stack[sp++] = n.right;
	}
	return (float)cost;
}

bool BVH_Verbose::Validate( std::string* reason ) const
{
	auto fail = [&]( const char* what, uint32_t node ) {
		if (reason) *reason = std::string( what ) + " (node " + std::to_string( node ) + ")";
		return false;
	};
	if (!bvhNode || idxCount == 0) return true;
	if (bvhNode[0].parent != detail::kNoNode) return fail( "the root has a parent", 0 );
	struct Item { uint32_t node, depth; } stack[TINYBVH_MAX_DEPTH + 2];
	uint32_t sp = 0, seen = 0;
	stack[sp++] = { 0, 0 };
	while (sp > 0)
	{
		const Item it = stack[--sp];
		const BVHNode& n = bvhNode[it.node];
		if (++seen > usedNodes) return fail( "a node is reached twice", it.node );
		if (n.isLeaf())
		{
			if ((uint64_t)n.firstTri + n.triCount > idxCount) return fail( "a leaf indexes past idxCount", it.node );
			if (n.height != 0) return fail( "a leaf with a height", it.node );
			continue;
		}
		if (it.depth >= TINYBVH_MAX_DEPTH) return fail( "deeper than TINYBVH_MAX_DEPTH", it.node );
		if (n.left >= usedNodes || n.right >= usedNodes || n.left == n.right) return fail( "children out of range", it.node );
		const BVHNode &l = bvhNode[n.left], &r = bvhNode[n.right];
		if (l.parent != it.node || r.parent != it.node) return fail( "a child does not point back", it.node );
		if (n.height != 1 + std::max( l.height, r.height )) return fail( "a wrong height", it.node );
		for (const BVHNode* c : { &l, &r })
			if (c->aabbMin.x < n.aabbMin.x || c->aabbMin.y < n.aabbMin.y || c->aabbMin.z < n.aabbMin.z ||
				c->aabbMax.x > n.aabbMax.x || c->aabbMax.y > n.aabbMax.y || c->aabbMax.z > n.aabbMax.z) return fail( "a child sticks out", it.node );
		stack[sp++] = { n.right, it.depth + 1 }, stack[sp++] = { n.left, it.depth + 1 };
	}
	return true;
}

bool BVH::ConvertFrom( const BVH_Verbose& original )
{
	lastError[0] = 0;
	const bool sameInput = verts.data == original.verts.data && vertIdx == original.vertIdx && triCount == original.triCount &&
		customGetAABB == original.customGetAABB;
	verts = original.verts, vertIdx = original.vertIdx, customGetAABB = original.customGetAABB, refittable = original.refittable;
	triCount = original.triCount, c_trav = original.c_trav, c_int = original.c_int;
	if (!sameInput) Free( fragment ), fragment = nullptr;  // Adopt recomputes them for the new input
	if (!original.bvhNode || original.idxCount == 0)  // the empty tree
	{
		if (!Reserve( triCount )) return false;
		triCount = original.triCount, idxCount = 0, usedNodes = 1;
		bvhNode[0].aabbMin = detail::kEmptyMin, bvhNode[0].aabbMax = detail::kEmptyMax, bvhNode[0].leftFirst = bvhNode[0].triCount = 0;
		detail::PrimitiveFragments( detail::InputOf( *this ), fragment );
		aabbMin = bvhNode[0].aabbMin, aabbMax = bvhNode[0].aabbMax;
		return true;
	}
	return detail::Maintenance::Pack( *this, detail::PackFromVerbose{ original }, 0, "BVH::ConvertFrom" );
}

bool BVH::Compact()
{
	lastError[0] = 0;
	if (!bvhNode || idxCount == 0) return true;
	return detail::Maintenance::Pack( *this, detail::PackFromBVH{ *this }, 0, "BVH::Compact" );
}

bool BVH::SplitLeafs( uint32_t maxPrims )
{
	lastError[0] = 0;
	if (!bvhNode || idxCount == 0) return true;
	return detail::Maintenance::Pack( *this, detail::PackFromBVH{ *this }, maxPrims < 1 ? 1 : maxPrims, "BVH::SplitLeafs" );
}

bool BVH::CombineLeafs( uint32_t maxPrims )
{
	lastError[0] = 0;
	return detail::Maintenance::CombineLeafs( *this, maxPrims < 1 ? 1 : maxPrims );
}

bool BVH::Optimize( uint32_t iterations, bool extreme, OptimizeProgress progress, void* userdata )
{
	lastError[0] = 0;
	if (!bvhNode || idxCount == 0) return true;
	const float before = SAHCost();
	// (Splitting leaves into single primitives first, optimising and recombining was measured too:
	// no better than optimising the leaves as built, and slower.)
	BVH_Verbose verbose( context );
	verbose.bvh = *this;  // the work copy: the optimised tree replaces this one only if it is better
	BVH& work = verbose.bvh;
	if (work.lastError[0]) { Fail( work.lastError ); return false; }
	bool ok = verbose.ConvertFrom( work ) && verbose.Optimize( iterations, extreme, progress, userdata ) && work.ConvertFrom( verbose );
	if (ok) ok = work.CombineLeafs();  // moved subtrees can make cheaper leaves
	if (!ok) { Fail( verbose.LastError()[0] ? verbose.LastError() : work.LastError() ); return false; }
	if (work.SAHCost() < before) *this = static_cast<BVH&&>( work );
	return true;
}

// ==== [convert.wide] ===============================================================================

template <int M> MBVH<M>::~MBVH() { Free( mbvhNode ); }

// Two collapses. Greedy (Wald et al. 2008), for leafPrims 0: a wide node starts with the two
// children of its binary node and repeatedly replaces its interior child of largest surface area
// by that child's two children, until it has M children or only leaves. Taking the largest first
// removes the boxes that rays visit most often. SAH-optimal (Ylitie, Karras, Laine 2017, "Efficient
// Incoherent Ray Traversal on GPUs Through Compressed Wide BVHs", section 4.1), for leafPrims > 0:
// dynamic programming over the binary tree chooses which binary nodes become wide nodes, which
// subtrees become leaves and how the slots of a wide node are shared among its descendants, for the
// lowest wide-tree cost. cost(n, k): the least cost of the subtree n as at most k children of one
// wide node; cost(n, 1) is n as a leaf or as a wide node (kNodeCost * area + its children in M
// slots); cost(n, k) for k > 1 also allows giving k - j slots to one child and j to the other.
// Either way each wide node maps to a distinct binary node, so bvh.usedNodes slots suffice. The
// cost model: detail::WideCollapseCost ([layout.mbvh]).

namespace detail {
// The conversions' walk of a BVH: its nodes depth first into order (room for bvh.usedNodes; read
// backwards, children come before parents), or only the checks when order is null. False for a
// tree no conversion may trust (see BVH::Validate): a child pair or a leaf range out of bounds,
// deeper than TINYBVH_MAX_DEPTH, more nodes reached than it has (a cycle), or leaves over more
// references than idxCount (overlapping ranges: a conversion sizes its copies by idxCount). count:
// the nodes.
inline bool DepthFirstOrder( const BVH& bvh, uint32_t* order, uint32_t& count )
{
	const BVH::BVHNode* src = bvh.bvhNode;
	const uint32_t slots = bvh.usedNodes;
	uint32_t stack[TINYBVH_MAX_DEPTH + 2], sp = 0;
	uint64_t refs = 0;
	count = 0;
	if (!src || slots == 0) return false;
	stack[sp++] = 0;
	while (sp > 0)
	{
		if (count == slots) return false;
		const uint32_t i = stack[--sp];
		const BVH::BVHNode& n = src[i];
		if (order) order[count] = i;
		count++;
		if (n.isLeaf())
		{
			if (n.leftFirst > bvh.idxCount || n.triCount > bvh.idxCount - n.leftFirst || ( refs += n.triCount ) > bvh.idxCount) return false;
			continue;
		}
		if (n.leftFirst >= slots - 1 || sp + 2 > TINYBVH_MAX_DEPTH + 2) return false;
		stack[sp++] = n.leftFirst, stack[sp++] = n.leftFirst + 1;
	}
	return true;
}
} // namespace detail

template <int M> bool MBVH<M>::ConvertFrom( const BVH& source, uint32_t leafPrims )
{
	lastError[0] = 0;
	if (&source != &bvh) bvh = source;
	usedNodes = 0;
	const uint32_t need = bvh.usedNodes > 1 ? bvh.usedNodes : 1;
	if (need > allocatedNodes || !mbvhNode)
	{
		Free( mbvhNode );
		mbvhNode = (MBVHNode*)Allocate( (size_t)need * sizeof( MBVHNode ) );
		allocatedNodes = mbvhNode ? need : 0;
		if (!mbvhNode) { triCount = idxCount = 0; return false; }  // reported; rays miss
	}
	triCount = bvh.triCount, idxCount = bvh.idxCount, aabbMin = bvh.aabbMin, aabbMax = bvh.aabbMax;
	c_trav = bvh.c_trav, c_int = bvh.c_int;
	usedNodes = 1;
	if (!bvh.bvhNode || bvh.idxCount == 0)
	{
		memset( mbvhNode, 0, sizeof( MBVHNode ) );  // empty tree: an interior root without children
		mbvhNode[0].aabbMin = aabbMin, mbvhNode[0].aabbMax = aabbMax;
		return true;
	}
	const BVH::BVHNode* src = bvh.bvhNode;
	uint32_t walked = 0;
	auto malformed = [&]() {
		Fail( "MBVH::ConvertFrom: the source BVH is malformed (see BVH::Validate)" );
		usedNodes = 0, triCount = idxCount = 0;  // every ray misses
		return false;
	};
	if (leafPrims == 0 && !detail::DepthFirstOrder( bvh, nullptr, walked )) return malformed();
	// With leafPrims: per binary node, the range of primIdx its subtree covers, when contiguous, and
	// the tables of the SAH-optimal collapse: cost[n * M + k - 1] = cost(n, k); split[n * M + k - 1]:
	// the slots of the left child in cost(n, k), 0 where cost(n, k - 1) is as low (k > 1), and for
	// k = 1: 1 where n is best a wide node, 0 a leaf; nodeSplit[n]: the left child's slots when n
	// is a wide node.
	struct Range { uint32_t first, count; };
	Range* range = nullptr;
	float* cost = nullptr;  // one allocation: cost, range, a node order, split, nodeSplit
	uint8_t *split = nullptr, *nodeSplit = nullptr;
	const size_t slots = bvh.usedNodes;
	if (leafPrims > 0)
	{
		cost = (float*)Allocate( slots * ( M * sizeof( float ) + sizeof( Range ) + sizeof( uint32_t ) + M + 1 ) );
		if (!cost) { usedNodes = 0, triCount = idxCount = 0; return false; }  // reported; rays miss
		range = (Range*)( cost + slots * M );
		uint32_t* order = (uint32_t*)( range + slots );
		split = (uint8_t*)( order + slots ), nodeSplit = split + slots * M;
		if (!detail::DepthFirstOrder( bvh, order, walked )) { Free( cost ); return malformed(); }
		const uint32_t broken = 0xffffffffu;  // count of a subtree whose references are not contiguous
		typedef detail::WideCollapseCost Cost;
		// Costs in float (half the table of double), relative to the root's area so that they stay
		// finite for huge coordinates. (That did not change the collapse's time measurably:
		// samurai_monastry 6.5-7 ms against 3.5 for the greedy collapse.)
		const double invRoot = 1.0 / std::max( detail::HalfArea( src[0].aabbMin, src[0].aabbMax ), 1e-300 );
		while (walked-- > 0)
		{
			const uint32_t i = order[walked];
			const BVH::BVHNode& n = src[i];
			Range& r = range[i];
			float* c = cost + i * (size_t)M;
			uint8_t* s = split + i * (size_t)M;
			const float area = (float)( detail::HalfArea( n.aabbMin, n.aabbMax ) * invRoot );
			if (n.isLeaf())
			{
				r = { n.leftFirst, n.triCount };
				for (int k = 0; k < M; k++) c[k] = area * (float)Cost::Leaf( n.triCount ), s[k] = 0;
				continue;
			}
			const Range &a = range[n.leftFirst], &b = range[n.leftFirst + 1];
			const bool joined = a.count != broken && b.count != broken && ( a.first + a.count == b.first || b.first + b.count == a.first );
			r = { std::min( a.first, b.first ), joined ? a.count + b.count : broken };
			const float *L = cost + n.leftFirst * (size_t)M, *R = L + M;
			float shared[M + 1];  // shared[k]: both children in k slots, the best division
			uint8_t left[M + 1];
			for (int k = 2; k <= M; k++)
			{
				shared[k] = std::numeric_limits<float>::infinity(), left[k] = 1;
				for (int j = 1; j < k; j++) if (L[j - 1] + R[k - j - 1] < shared[k]) shared[k] = L[j - 1] + R[k - j - 1], left[k] = (uint8_t)j;
			}
			const float asNode = (float)Cost::kNodeCost * area + shared[M];
			const float asLeaf = r.count <= leafPrims ? area * (float)Cost::Leaf( r.count ) : std::numeric_limits<float>::infinity();
			c[0] = std::min( asNode, asLeaf ), s[0] = asLeaf <= asNode ? 0 : 1, nodeSplit[i] = left[M];
			for (int k = 2; k <= M; k++)
			{
				if (shared[k] < c[k - 2]) c[k - 1] = shared[k], s[k - 1] = left[k];
				else c[k - 1] = c[k - 2], s[k - 1] = 0;
			}
		}
	}
	auto isLeaf = [&]( uint32_t i ) { return src[i].isLeaf() || ( split && split[i * (size_t)M] == 0 ); };
	auto init = [&]( MBVHNode& dst, uint32_t i ) {
		memset( &dst, 0, sizeof( MBVHNode ) );
		dst.aabbMin = src[i].aabbMin, dst.aabbMax = src[i].aabbMax;
		if (src[i].isLeaf()) dst.firstTri = src[i].leftFirst, dst.triCount = src[i].triCount;
		else if (isLeaf( i )) dst.firstTri = range[i].first, dst.triCount = range[i].count;
	};
	// The children of wide node i: its binary children, each given its slots, descended while a
	// subtree's slots are divided among its own children (SAH-optimal) or the largest interior child
	// opened until there are M (greedy).
	auto gather = [&]( uint32_t i, uint32_t* child ) {
		uint32_t count = 0;
		if (split)
		{
			struct Share { uint32_t node, k; } todo[M + 1];
			uint32_t top = 0;
			const uint32_t l = src[i].leftFirst, j = nodeSplit[i];
			todo[top++] = { l + 1, M - j }, todo[top++] = { l, j };
			while (top > 0)
			{
				Share t = todo[--top];
				while (t.k > 1 && !src[t.node].isLeaf() && split[t.node * (size_t)M + t.k - 1] == 0) t.k--;
				if (t.k == 1 || src[t.node].isLeaf()) { child[count++] = t.node; continue; }
				const uint32_t lj = split[t.node * (size_t)M + t.k - 1], cl = src[t.node].leftFirst;
				todo[top++] = { cl + 1, t.k - lj }, todo[top++] = { cl, lj };
			}
			return count;
		}
		child[0] = src[i].leftFirst, child[1] = child[0] + 1, count = 2;
		while (count < M)  // open the largest interior child
		{
			int best = -1;
			double bestArea = -1;
			for (uint32_t c = 0; c < count; c++) if (!isLeaf( child[c] ))
			{
				const double a = detail::HalfArea( src[child[c]].aabbMin, src[child[c]].aabbMax );
				if (a > bestArea) bestArea = a, best = (int)c;
			}
			if (best < 0) break;
			const uint32_t opened = child[best];
			child[best] = src[opened].leftFirst, child[count++] = src[opened].leftFirst + 1;
		}
		return count;
	};
	init( mbvhNode[0], 0 );
	struct Item { uint32_t src, dst; } stack[TINYBVH_MAX_DEPTH * M + 1];
	uint32_t sp = 0;
	if (!isLeaf( 0 )) stack[sp++] = { 0, 0 };
	while (sp > 0)
	{
		const Item it = stack[--sp];
		uint32_t child[M];
		const uint32_t count = gather( it.src, child );
		MBVHNode& node = mbvhNode[it.dst];
		node.childCount = count;
		for (uint32_t i = 0; i < count; i++)
		{
			const uint32_t dst = usedNodes++;
			node.child[i] = dst;
			init( mbvhNode[dst], child[i] );
			if (!isLeaf( child[i] )) stack[sp++] = { child[i], dst };
		}
	}
	Free( cost );
	return true;
}

template <int M> bool MBVH<M>::Refit()
{
	// The binary tree first (BVH::Refit; it refuses trees that cannot be refitted, e.g. BuildHQ's).
	if (!bvh.Refit()) { Fail( bvh.LastError() ); return false; }
	if (!mbvhNode || idxCount == 0) return true;
	detail::BuildInput in;
	in.verts = bvh.verts, in.indices = bvh.vertIdx, in.getAABB = bvh.customGetAABB, in.primCount = bvh.triCount;
	auto leafBox = [&]( uint32_t first, uint32_t count, bvhvec3& lo, bvhvec3& hi ) {
		lo = bvhvec3( 1e30f, 1e30f, 1e30f ), hi = bvhvec3( -1e30f, -1e30f, -1e30f );
		for (uint32_t j = 0; j < count; j++)
		{
			bvhvec3 a, b;
			if (detail::PrimitiveBox( in, bvh.primIdx[first + j], a, b )) lo = tinybvh_min( lo, a ), hi = tinybvh_max( hi, b );
		}
	};
	// Children have larger indices than their parent: one backward sweep is bottom-up.
	for (uint32_t i = usedNodes; i-- > 0;)
	{
		MBVHNode& n = mbvhNode[i];
		if (n.isLeaf()) { leafBox( n.firstTri, n.triCount, n.aabbMin, n.aabbMax ); continue; }
		bvhvec3 lo( 1e30f, 1e30f, 1e30f ), hi( -1e30f, -1e30f, -1e30f );
		for (uint32_t j = 0; j < n.childCount; j++)
			lo = tinybvh_min( lo, mbvhNode[n.child[j]].aabbMin ), hi = tinybvh_max( hi, mbvhNode[n.child[j]].aabbMax );
		n.aabbMin = lo, n.aabbMax = hi;
	}
	aabbMin = mbvhNode[0].aabbMin, aabbMax = mbvhNode[0].aabbMax;
	return true;
}

template <int M> bool MBVH<M>::Save( const char* fileName ) const
{
	if (bvh.Save( fileName )) return true;
	Fail( bvh.LastError() );
	return false;
}

template <int M> bool MBVH<M>::Load( const char* fileName, const bvhvec4* vertices, uint32_t primCount, uint32_t leafPrims )
{
	const bool loaded = bvh.Load( fileName, vertices, primCount );
	const bool converted = ConvertFrom( bvh, leafPrims );  // after a failure bvh is empty: so is this tree
	if (!loaded) Fail( bvh.LastError() );
	return loaded && converted;
}

#ifndef NO_INDEXED_GEOMETRY
template <int M> bool MBVH<M>::Load( const char* fileName, const bvhvec4* vertices, const uint32_t* indices, uint32_t primCount, uint32_t leafPrims )
{
	const bool loaded = bvh.Load( fileName, vertices, indices, primCount );
	const bool converted = ConvertFrom( bvh, leafPrims );
	if (!loaded) Fail( bvh.LastError() );
	return loaded && converted;
}
#endif

// The MBVH's metrics and checks sit here, beside the collapse whose output they describe.
template <int M> float MBVH<M>::SAHCost() const
{
	if (!mbvhNode || idxCount == 0) return 0;
	const double rootArea = detail::HalfArea( mbvhNode[0].aabbMin, mbvhNode[0].aabbMax );
	double cost = 0;
	for (uint32_t i = 0; i < usedNodes; i++)  // every used node is reachable (see Validate)
	{
		const MBVHNode& n = mbvhNode[i];
		const double p = rootArea > 0 ? detail::HalfArea( n.aabbMin, n.aabbMax ) / rootArea : 1.0;
		cost += n.isLeaf() ? c_int * p * n.triCount : c_trav * p;
	}
	return (float)cost;
}

template <int M> int32_t MBVH<M>::NodeCount() const { return (int32_t)usedNodes; }

template <int M> int32_t MBVH<M>::LeafCount() const
{
	int32_t count = 0;
	for (uint32_t i = 0; i < usedNodes; i++) count += mbvhNode[i].isLeaf() ? 1 : 0;
	return count;
}

template <int M> bool MBVH<M>::Validate( std::string* reason ) const
{
	char msg[160];
	msg[0] = 0;
	if (idxCount == 0) return true;
	if (!mbvhNode || !bvh.primIdx) { if (reason) *reason = "no nodes or indices"; return false; }
	uint8_t* seen = (uint8_t*)context.malloc( (size_t)idxCount + usedNodes, context.userdata );
	if (!seen) { if (reason) *reason = "out of memory while validating"; return false; }
	memset( seen, 0, (size_t)idxCount + usedNodes );
	uint8_t* reached = seen + idxCount;
	uint32_t refs = 0, stack[TINYBVH_MAX_DEPTH * M + 1], sp = 0;
	stack[sp++] = 0, reached[0] = 1;
	auto inside = []( const MBVHNode& c, const MBVHNode& p ) {
		return c.aabbMin.x >= p.aabbMin.x && c.aabbMin.y >= p.aabbMin.y && c.aabbMin.z >= p.aabbMin.z &&
			c.aabbMax.x <= p.aabbMax.x && c.aabbMax.y <= p.aabbMax.y && c.aabbMax.z <= p.aabbMax.z;
	};
	while (sp > 0 && !msg[0])
	{
		const uint32_t i = stack[--sp];
		const MBVHNode& n = mbvhNode[i];
		if (n.isLeaf())
		{
			if ((uint64_t)n.firstTri + n.triCount > idxCount) { snprintf( msg, sizeof( msg ), "leaf %u indexes past idxCount", i ); break; }
			for (uint32_t j = n.firstTri; j < n.firstTri + n.triCount; j++) if (seen[j]++) snprintf( msg, sizeof( msg ), "index slot %u referenced twice", j );
			refs += n.triCount;
			continue;
		}
		if (2 > n.childCount || n.childCount > (uint32_t)M) { snprintf( msg, sizeof( msg ), "node %u has %u children", i, n.childCount ); break; }
		for (uint32_t j = 0; j < n.childCount && !msg[0]; j++)
		{
			const uint32_t c = n.child[j];
			if (c <= i || c >= usedNodes || c != n.child[0] + j) snprintf( msg, sizeof( msg ), "node %u: child %u out of place", i, c );
			else if (reached[c]++) snprintf( msg, sizeof( msg ), "node %u reached twice", c );
			else if (!inside( mbvhNode[c], n )) snprintf( msg, sizeof( msg ), "child %u sticks out of node %u", c, i );
			else if (sp >= TINYBVH_MAX_DEPTH * M) snprintf( msg, sizeof( msg ), "tree deeper than TINYBVH_MAX_DEPTH" );
			else stack[sp++] = c;
		}
	}
	if (!msg[0] && refs != idxCount) snprintf( msg, sizeof( msg ), "%u references in leaves, idxCount is %u", refs, idxCount );
	for (uint32_t i = 0; i < usedNodes && !msg[0]; i++) if (!reached[i]) snprintf( msg, sizeof( msg ), "node %u is unreachable", i );
	context.free( seen, context.userdata );
	if (msg[0] && reason) *reason = msg;
	return !msg[0];
}

namespace detail {

template <int W> WideCPU<W>::~WideCPU() { Free( node ), Free( block ); }

template <int W> bool WideCPU<W>::ConvertFrom( const BVH& source )
{
	if (mbvh.ConvertFrom( source, leafPrims )) return ConvertFrom( mbvh );
	usedNodes = usedBlocks = triCount = idxCount = 0;  // every ray misses (not the previous tree)
	Fail( mbvh.LastError()[0] ? mbvh.LastError() : "BVH4_CPU / BVH8_CPU: out of memory" );
	return false;
}

template <class R> inline bool Degenerate( const R* a, const R* b, const R* c );  // [trav.common]

// The triangles of bvh's primitive references first .. first + count as ( count + 3 ) / 4 leaf
// blocks at out, all but the last with CONTINUE_BIT; returns their number. A degenerate triangle
// (never hit, see IntersectTriangleT) and the unused lanes of the last block repeat a used lane of
// their block, vertices and prim (the same hit twice changes nothing; a zero lane would send every
// block to the double test of IntersectLanes); where a block has none, its lanes stay zero (never
// hit).
inline uint32_t EmitLeafBlocks( const BVH& bvh, const uint32_t* refs, uint32_t count, WideLeafBlock* out )
{
	const uint32_t blocks = ( count + 3 ) / 4;
	memset( out, 0, blocks * sizeof( WideLeafBlock ) );
	for (uint32_t j = 0; j < blocks; j++)
	{
		WideLeafBlock& b = out[j];
		int used[4], n = 0;
		for (uint32_t lane = 0; lane < 4 && j * 4 + lane < count; lane++)
		{
			const uint32_t prim = refs[j * 4 + lane];
			uint32_t vi[3] = { prim * 3, prim * 3 + 1, prim * 3 + 2 };
			if (bvh.vertIdx) for (int k = 0; k < 3; k++) vi[k] = bvh.vertIdx[vi[k]];
			const float* v[3] = { VertexAt( bvh.verts, vi[0] ), VertexAt( bvh.verts, vi[1] ), VertexAt( bvh.verts, vi[2] ) };  // x, y, z
			b.prim[lane] = prim;
			if (Degenerate( v[0], v[1], v[2] )) continue;
			for (int k = 0; k < 3; k++) for (int a = 0; a < 3; a++) b.v[k][a][lane] = v[k][a];
			used[n++] = (int)lane;
		}
		for (int lane = 0, u = 0; n > 0 && lane < 4; lane++)
			if (u < n && used[u] == lane) u++;
			else
			{
				for (int k = 0; k < 3; k++) for (int a = 0; a < 3; a++) b.v[k][a][lane] = b.v[k][a][used[0]];
				b.prim[lane] = b.prim[used[0]];
			}
	}
	for (uint32_t i = 0; i + 1 < blocks; i++) out[i].prim[0] |= WideLeafBlock::CONTINUE_BIT;
	return blocks;
}

// MBVH<W> -> WideCPU<W>: one node per interior MBVH node (depth first, so children follow their
// parent), its leaf children inlined as runs of 4-triangle blocks.
template <int W> bool WideCPU<W>::ConvertFrom( const MBVH<W>& source )
{
	lastError[0] = 0;
	usedNodes = usedBlocks = triCount = idxCount = 0;  // until the conversion succeeds, every ray misses
	if (&source != &mbvh && !mbvh.ConvertFrom( source.bvh, leafPrims )) { Fail( mbvh.LastError() ); return false; }
	if (bvh.customGetAABB) { Fail( "BVH4_CPU / BVH8_CPU: custom geometry is not supported (triangles only)" ); return false; }
	typedef typename MBVH<W>::MBVHNode MNode;
	const MNode* src = mbvh.mbvhNode;
	if (!src) { Fail( "BVH4_CPU / BVH8_CPU: the MBVH is empty (out of memory?)" ); return false; }
	uint32_t nodes = 1, blocks = 0;  // the root is always a node of ours, even over a single leaf
	for (uint32_t i = 0; i < mbvh.usedNodes; i++)
		if (src[i].isLeaf()) blocks += ( src[i].triCount + 3 ) / 4; else nodes += i > 0 ? 1 : 0;
	auto grow = [this]( auto*& buffer, uint32_t& capacity, uint32_t need ) {
		if (need <= capacity && buffer) return true;
		Free( buffer );
		buffer = (typename std::remove_reference<decltype( buffer )>::type)Allocate( (size_t)( need ? need : 1 ) * sizeof( *buffer ) );
		capacity = buffer ? need : 0;
		return buffer != nullptr;
	};
	if (!grow( node, allocatedNodes, nodes ) || !grow( block, allocatedBlocks, blocks )) return false;  // reported; rays miss
	triCount = mbvh.triCount, idxCount = mbvh.idxCount, aabbMin = mbvh.aabbMin, aabbMax = mbvh.aabbMax;
	c_trav = mbvh.c_trav, c_int = mbvh.c_int;
	auto emitLeaf = [&]( const MNode& leaf ) {
		const uint32_t first = usedBlocks;
		usedBlocks += EmitLeafBlocks( bvh, bvh.primIdx + leaf.firstTri, leaf.triCount, block + first );
		return LEAF_BIT | first;
	};
	// Fills our node dst with the given MBVH children; interior ones are queued.
	struct Item { uint32_t src, dst; } stack[TINYBVH_MAX_DEPTH * W + 1];
	uint32_t sp = 0;
	auto fill = [&]( uint32_t dst, const uint32_t* children, uint32_t count ) {
		Node& n = node[dst];
		for (int a = 0; a < 3; a++) for (int i = 0; i < W; i++) n.bounds[2 * a][i] = 1e30f, n.bounds[2 * a + 1][i] = -1e30f;
		for (int i = 0; i < W; i++) n.child[i] = 0, n.dummy[i] = 0;
		for (uint32_t i = 0; i < count; i++)
		{
			const MNode& c = src[children[i]];
			for (int a = 0; a < 3; a++) n.bounds[2 * a][i] = c.aabbMin[a], n.bounds[2 * a + 1][i] = c.aabbMax[a];
			if (c.isLeaf()) n.child[i] = emitLeaf( c );
			else n.child[i] = usedNodes++, stack[sp++] = { children[i], n.child[i] };
		}
	};
	usedNodes = 1;
	if (src[0].isLeaf()) { const uint32_t only = 0; fill( 0, &only, 1 ); }
	else fill( 0, src[0].child, mbvh.idxCount ? src[0].childCount : 0 );
	while (sp > 0)
	{
		const Item it = stack[--sp];
		fill( it.dst, src[it.src].child, src[it.src].childCount );
	}
	return true;
}

template <int W> bool WideCPU<W>::Refit()
{
	if (!mbvh.Refit()) { Fail( mbvh.LastError() ); return false; }
	return ConvertFrom( mbvh );
}

template <int W> bool WideCPU<W>::Save( const char* fileName ) const
{
	if (mbvh.Save( fileName )) return true;
	Fail( mbvh.LastError() );
	return false;
}

template <int W> bool WideCPU<W>::Load( const char* fileName, const bvhvec4* vertices, uint32_t primCount )
{
	const bool loaded = mbvh.Load( fileName, vertices, primCount, leafPrims );
	const bool converted = ConvertFrom( mbvh );  // after a failure mbvh is empty: so is this layout
	if (!loaded) Fail( mbvh.LastError() );
	return loaded && converted;
}

#ifndef NO_INDEXED_GEOMETRY
template <int W> bool WideCPU<W>::Load( const char* fileName, const bvhvec4* vertices, const uint32_t* indices, uint32_t primCount )
{
	const bool loaded = mbvh.Load( fileName, vertices, indices, primCount, leafPrims );
	const bool converted = ConvertFrom( mbvh );
	if (!loaded) Fail( mbvh.LastError() );
	return loaded && converted;
}
#endif

} // namespace detail

// ==== [convert.gpu] ================================================================================
// BVH -> BVH_GPU in one depth-first pass; MBVH<4> -> BVH4_GPU and MBVH<8> -> BVH8_CWBVH quantise the
// child boxes (QuantiseChildren) and copy the triangles in leaf order (no index indirection).

namespace detail {

// Why a source cannot become a GPU layout, or nullptr.
inline const char* GPUSourceProblem( const BVH& bvh )
{
	if (bvh.customGetAABB) return "GPU layouts: custom geometry is not supported (triangles only)";
	if (bvh.idxCount > 0 && ( !bvh.verts || !bvh.bvhNode || !bvh.primIdx )) return "GPU layouts: the source BVH has no triangle data";
	return nullptr;
}

inline bvhvec3 GPUVertex( const BVH& bvh, const uint32_t prim, const uint32_t k )
{
	const size_t i = (size_t)prim * 3 + k;
	return Vec3At( bvh.verts, bvh.vertIdx ? bvh.vertIdx[i] : i );
}

// FNV-1a over the coordinates of primCount triangles: what a CWBVH file records of its vertices.
inline uint64_t GPUVertexHash( const bvhvec4slice& verts, const uint32_t* indices, const uint32_t primCount )
{
	uint64_t h = 14695981039346656037ull;
	for (size_t i = 0; i < (size_t)primCount * 3; i++)
	{
		const size_t v = indices ? indices[i] : i;
		uint32_t bits[3] = { 0, 0, 0 };
		if (v < verts.count) memcpy( bits, VertexAt( verts, v ), 12 );
		for (int k = 0; k < 3; k++) for (int b = 0; b < 4; b++) h = ( h ^ ( ( bits[k] >> ( 8 * b ) ) & 255 ) ) * 1099511628211ull;
	}
	return h;
}

inline void GPUFillTriangle( GPUTriangle& t, const BVH& bvh, const uint32_t prim, const bool last )
{
	const bvhvec3 a = GPUVertex( bvh, prim, 0 ), b = GPUVertex( bvh, prim, 1 ), c = GPUVertex( bvh, prim, 2 );
	t = GPUTriangle{ a.x, a.y, a.z, prim, b.x, b.y, b.z, last ? 1u : 0u, c.x, c.y, c.z, 0 };
}

inline void GPUTriangleBox( const BVH& bvh, const uint32_t prim, bvhvec3& bmin, bvhvec3& bmax )
{
	const bvhvec3 a = GPUVertex( bvh, prim, 0 ), b = GPUVertex( bvh, prim, 1 ), c = GPUVertex( bvh, prim, 2 );
	bmin = tinybvh_min( tinybvh_min( bmin, a ), tinybvh_min( b, c ) ), bmax = tinybvh_max( tinybvh_max( bmax, a ), tinybvh_max( b, c ) );
}

// Quantises n child boxes (Ylitie et al. 2017, section 3.1) on the grid p + q * 2^k per axis: p the
// minimum of their union, 2^k the smallest power of two with 255 steps covering the union. Each plane
// is rounded outward and then checked in the kernel's own float arithmetic (p + q * scale: the product
// is exact, one rounding) and moved out further if rounding made it cut the box: the quantised box
// always contains the child, so quantisation never loses a hit. Writes p, the exponent bytes (x, y,
// z in bits 0..23 of e) and the bytes of child i into byte i % 4 of the words lo/hi[axis][i / 4].
template <uint32_t N> void QuantiseChildren( const bvhvec3* bmin, const bvhvec3* bmax, const uint32_t n, float p[3],
	uint32_t& e, uint32_t lo[3][( N + 3 ) / 4], uint32_t hi[3][( N + 3 ) / 4] )
{
	e = 0;
	for (int a = 0; a < 3; a++)
	{
		float umin = 1e30f, umax = -1e30f;
		for (uint32_t i = 0; i < n; i++) umin = tinybvh_min( umin, bmin[i][a] ), umax = tinybvh_max( umax, bmax[i][a] );
		if (n == 0) umin = umax = 0;
		p[a] = umin;
		uint32_t eb = 0;  // biased exponent; 0: a flat axis, spacing 0
		if (umax > umin)
		{
			const float step = ( umax - umin ) / 255.0f;
			uint32_t bits;
			memcpy( &bits, &step, 4 );
			eb = ( bits >> 23 ) & 255;
			if (eb < 1) eb = 1;
			for (;; eb++)
			{
				const uint32_t sb = eb << 23;
				float s;
				memcpy( &s, &sb, 4 );
				if (umin + 255.0f * s >= umax) break;
			}
		}
		e |= eb << ( 8 * a );
		const uint32_t sb = eb << 23;
		float s;
		memcpy( &s, &sb, 4 );
		for (uint32_t w = 0; w < ( N + 3 ) / 4; w++) lo[a][w] = hi[a][w] = 0;
		for (uint32_t i = 0; i < n; i++)
		{
			uint32_t ql = 0, qh = 0;
			if (s > 0)
			{
				const float fl = std::floor( ( bmin[i][a] - umin ) / s ), fh = std::ceil( ( bmax[i][a] - umin ) / s );
				ql = fl <= 0 ? 0 : fl >= 255 ? 255 : (uint32_t)fl, qh = fh <= 0 ? 0 : fh >= 255 ? 255 : (uint32_t)fh;
				while (ql > 0 && umin + (float)ql * s > bmin[i][a]) ql--;
				while (qh < 255 && umin + (float)qh * s < bmax[i][a]) qh++;
			}
			lo[a][i / 4] |= ql << ( 8 * ( i & 3 ) ), hi[a][i / 4] |= qh << ( 8 * ( i & 3 ) );
		}
	}
}

// A growable array allocated through a layout's context (the CWBVH converter cannot size its
// output before it has split the large leaves).
template <class T> struct GPUGrowable
{
	T* data = nullptr;
	uint32_t size = 0, capacity = 0;
	template <class Alloc, class Release> bool Reserve( uint32_t need, Alloc&& alloc, Release&& release )
	{
		if (need <= capacity) return true;
		uint32_t cap = capacity ? capacity : 64;
		while (cap < need) cap *= 2;
		T* fresh = (T*)alloc( (size_t)cap * sizeof( T ) );
		if (!fresh) return false;
		if (data) memcpy( (void*)fresh, (const void*)data, (size_t)size * sizeof( T ) ), release( data );
		data = fresh, capacity = cap;
		return true;
	}
};

// GPUNode2 slots a binary BVH needs: a binary tree of L leaves has L - 1 interior nodes (at least 1).
inline uint32_t GPUNode2Slots( const BVH& bvh ) { return bvh.usedNodes / 2 + 1; }

// The depth-first packing of a binary BVH into GPUNode2 nodes (BVH_GPU over triangles, TLAS_GPU over
// instances): leaf( node ) stores the items of a leaf and returns the index of the first. nodes has
// GPUNode2Slots( bvh ) entries; used: the nodes written (the root, 0, at least: an empty tree is one
// node of two empty children). Returns why it failed, or nullptr.
template <class Leaf> const char* PackGPUNode2( const BVH& bvh, GPUNode2* nodes, uint32_t& used, Leaf&& leaf )
{
	const BVH::BVHNode* src = bvh.bvhNode;
	const uint32_t slots = GPUNode2Slots( bvh );
	const GPUNode2 empty = { 1e30f, 1e30f, 1e30f, 0, -1e30f, -1e30f, -1e30f, 0, 1e30f, 1e30f, 1e30f, 0, -1e30f, -1e30f, -1e30f, 0 };
	nodes[0] = empty;
	used = 1;
	if (bvh.idxCount == 0) return nullptr;
	uint32_t reached;
	if (!DepthFirstOrder( bvh, nullptr, reached )) return "GPU layouts: the source tree is malformed (see BVH::Validate)";
	// child c of node into side 0 (left) / 1 (right) of dst; an interior child gets its slot later
	auto place = [&]( GPUNode2& dst, const int side, const BVH::BVHNode& c ) {
		float* box = side ? &dst.rminx : &dst.lminx;
		box[0] = c.aabbMin.x, box[1] = c.aabbMin.y, box[2] = c.aabbMin.z, box[4] = c.aabbMax.x, box[5] = c.aabbMax.y, box[6] = c.aabbMax.z;
		( side ? dst.rightCount : dst.leftCount ) = c.triCount;
		if (c.isLeaf()) ( side ? dst.right : dst.left ) = leaf( c );
	};
	if (src[0].isLeaf()) { place( nodes[0], 0, src[0] ); return nullptr; }
	// depth first: each interior node takes the next slot when it is popped (left subtree first)
	struct Item { uint32_t src, parent, side, depth; } stack[2 * GPU_STACK_BVH2 + 2];
	uint32_t sp = 0;
	stack[sp++] = { 0, 0, 2, 1 };
	while (sp > 0)
	{
		const Item it = stack[--sp];
		if (it.depth > GPU_STACK_BVH2) return "GPU layouts: the tree is deeper than the kernel stack (GPU_STACK_BVH2)";
		if (used >= slots) return "GPU layouts: the source tree is malformed (more interior nodes than slots)";
		const uint32_t self = it.side == 2 ? 0 : used++;
		if (it.side == 0) nodes[it.parent].left = self;
		if (it.side == 1) nodes[it.parent].right = self;
		GPUNode2& node = nodes[self];
		node = empty;
		const BVH::BVHNode &l = src[src[it.src].leftFirst], &r = src[src[it.src].leftFirst + 1];
		place( node, 0, l ), place( node, 1, r );
		if (!r.isLeaf()) stack[sp++] = { src[it.src].leftFirst + 1, self, 1, it.depth + 1 };
		if (!l.isLeaf()) stack[sp++] = { src[it.src].leftFirst, self, 0, it.depth + 1 };
	}
	return nullptr;
}

} // namespace detail

void BVH_GPU::Release()
{
	Free( bvhNode ), Free( tris );
	bvhNode = nullptr, tris = nullptr, usedNodes = 0;
}
BVH_GPU::~BVH_GPU() { Release(); }

bool BVH_GPU::ConvertFrom( const BVH& source )
{
	lastError[0] = 0;
	if (&source != &bvh) bvh = source;
	Release();
	triCount = bvh.triCount, idxCount = bvh.idxCount, aabbMin = bvh.aabbMin, aabbMax = bvh.aabbMax;
	c_trav = bvh.c_trav, c_int = bvh.c_int;
	if (const char* why = detail::GPUSourceProblem( bvh )) { Fail( why ); idxCount = 0; return false; }
	bvhNode = (GPUNode2*)Allocate( (size_t)detail::GPUNode2Slots( bvh ) * sizeof( GPUNode2 ) );
	tris = (GPUTriangle*)Allocate( (size_t)( idxCount ? idxCount : 1 ) * sizeof( GPUTriangle ) );
	if (!bvhNode || !tris) { Release(); idxCount = 0; return false; }
	uint32_t triCursor = 0;
	const char* why = detail::PackGPUNode2( bvh, bvhNode, usedNodes, [&]( const BVH::BVHNode& leaf ) {
		for (uint32_t i = 0; i < leaf.triCount; i++)
			detail::GPUFillTriangle( tris[triCursor + i], bvh, bvh.primIdx[leaf.leftFirst + i], i + 1 == leaf.triCount );
		triCursor += leaf.triCount;
		return triCursor - leaf.triCount;
	} );
	if (why) { Fail( why ); Release(); idxCount = 0; return false; }
	return true;
}

void BVH4_GPU::Release()
{
	Free( bvh4Data );
	bvh4Data = nullptr, blocks = 0;
}
BVH4_GPU::~BVH4_GPU() { Release(); }

bool BVH4_GPU::ConvertFrom( const BVH& source )
{
	lastError[0] = 0;
	if (const char* why = detail::GPUSourceProblem( source )) { Fail( why ); Release(); idxCount = 0; return false; }
	MBVH<4> wide( context );
	if (!wide.ConvertFrom( source )) { Fail( wide.LastError() ); Release(); idxCount = 0; return false; }
	return ConvertFrom( wide );
}

bool BVH4_GPU::ConvertFrom( const MBVH<4>& source )
{
	lastError[0] = 0;
	if (&source.bvh != &bvh) bvh = source.bvh;
	Release();
	triCount = bvh.triCount, idxCount = bvh.idxCount, aabbMin = bvh.aabbMin, aabbMax = bvh.aabbMax;
	c_trav = bvh.c_trav, c_int = bvh.c_int;
	if (const char* why = detail::GPUSourceProblem( bvh )) { Fail( why ); idxCount = 0; return false; }
	typedef MBVH<4>::MBVHNode WNode;
	const WNode* src = source.mbvhNode;
	const bool rootLeaf = idxCount > 0 && src[0].isLeaf();
	uint32_t interior = 1;
	if (idxCount > 0 && !rootLeaf) for (uint32_t i = 1; i < source.usedNodes; i++) interior += src[i].isLeaf() ? 0 : 1;
	const uint64_t need = (uint64_t)interior * 4 + (uint64_t)idxCount * 3;
	if (need > 0x7fffffffu) { Fail( "BVH4_GPU::ConvertFrom: more than 2^31 blocks (the child words hold 31 bits)" ); idxCount = 0; return false; }
	bvh4Data = (bvhvec4*)Allocate( (size_t)need * sizeof( bvhvec4 ) );
	if (!bvh4Data) { idxCount = 0; return false; }
	memset( (void*)bvh4Data, 0, (size_t)need * sizeof( bvhvec4 ) );
	blocks = 4;  // the root
	if (idxCount == 0) return true;
	// node at block 'at' from the children of src node s (the root leaf: itself as the only child)
	auto emit = [&]( const uint32_t at, const uint32_t* child, const uint32_t n, const WNode* const* nodes ) {
		GPUNode4& dst = *(GPUNode4*)( bvh4Data + at );
		bvhvec3 bmin[4], bmax[4];
		float p[3];
		for (uint32_t i = 0; i < n; i++) bmin[i] = nodes[i]->aabbMin, bmax[i] = nodes[i]->aabbMax;
		detail::QuantiseChildren<4>( bmin, bmax, n, p, dst.e, (uint32_t( * )[1])dst.qlo, (uint32_t( * )[1])dst.qhi );
		dst.px = p[0], dst.py = p[1], dst.pz = p[2];
		for (uint32_t i = 0; i < n; i++)
		{
			if (!nodes[i]->isLeaf()) { dst.child[i] = child[i]; continue; }  // patched with the block when emitted
			dst.child[i] = 0x80000000u | blocks;
			GPUTriangle* t = (GPUTriangle*)( bvh4Data + blocks );
			for (uint32_t k = 0; k < nodes[i]->triCount; k++)
				detail::GPUFillTriangle( t[k], bvh, bvh.primIdx[nodes[i]->firstTri + k], k + 1 == nodes[i]->triCount );
			blocks += 3 * nodes[i]->triCount;
		}
	};
	if (rootLeaf)
	{
		const WNode* self = &src[0];
		emit( 0, nullptr, 1, &self );
		return true;
	}
	// depth first: a node, its leaves' triangles, then its interior children
	struct Item { uint32_t src, at, depth; } stack[GPU_STACK_BVH4 + 8];
	uint32_t sp = 0;
	stack[sp++] = { 0, 0, 1 };
	while (sp > 0)
	{
		const Item it = stack[--sp];
		if (3 * it.depth > GPU_STACK_BVH4) { Fail( "BVH4_GPU::ConvertFrom: the tree is deeper than the kernel stack (GPU_STACK_BVH4)" ); Release(); idxCount = 0; return false; }
		const WNode& s = src[it.src];
		const WNode* nodes[4];
		for (uint32_t i = 0; i < s.childCount; i++) nodes[i] = &src[s.child[i]];
		emit( it.at, s.child, s.childCount, nodes );
		GPUNode4& dst = *(GPUNode4*)( bvh4Data + it.at );
		for (int i = (int)s.childCount - 1; i >= 0; i--) if (!nodes[i]->isLeaf())
		{
			stack[sp++] = { dst.child[i], 0, it.depth + 1 };
			dst.child[i] = 0;  // placeholder; set when the child is placed
		}
		// place the interior children now, in order, so their blocks follow this node's triangles
		for (uint32_t k = sp, i = 0; i < s.childCount; i++) if (!nodes[i]->isLeaf())
		{
			Item& child = stack[--k];
			child.at = blocks, blocks += 4;
			dst.child[i] = child.at;
		}
	}
	return true;
}

void BVH8_CWBVH::Release()
{
	Free( bvh8Node ), Free( bvh8Tris );
	bvh8Node = nullptr, bvh8Tris = nullptr, usedNodes = usedTris = 0;
}
BVH8_CWBVH::~BVH8_CWBVH() { Release(); }

bool BVH8_CWBVH::ConvertFrom( const BVH& source )
{
	lastError[0] = 0;
	if (const char* why = detail::GPUSourceProblem( source )) { Fail( why ); Release(); idxCount = 0; return false; }
	MBVH<8> wide( context );
	if (!wide.ConvertFrom( source )) { Fail( wide.LastError() ); Release(); idxCount = 0; return false; }
	return ConvertFrom( wide );
}

// One CWBVH node per task, in the order the tasks are made (breadth first, so that the interior
// children of a node are contiguous, as the format needs). A task is an MBVH node or, for a source
// leaf of more than 3 triangles that does not fit in its parent's free slots as leaves of 3, a
// range of primitives split here: sorted along the longest centroid axis, cut into up to 8 chunks.
bool BVH8_CWBVH::ConvertFrom( const MBVH<8>& source )
{
	lastError[0] = 0;
	if (&source.bvh != &bvh) bvh = source.bvh;
	Release();
	triCount = bvh.triCount, idxCount = bvh.idxCount, aabbMin = bvh.aabbMin, aabbMax = bvh.aabbMax;
	c_trav = bvh.c_trav, c_int = bvh.c_int;
	if (const char* why = detail::GPUSourceProblem( bvh )) { Fail( why ); idxCount = 0; return false; }
	typedef MBVH<8>::MBVHNode WNode;
	struct Task { uint32_t mbvh, first, count, depth; };          // count > 0: primitives [first, first + count)
	struct Item { bvhvec3 bmin, bmax; uint32_t mbvh, first, count; };  // count 0: MBVH node; 1..3: leaf; more: range
	const WNode* src = source.mbvhNode;
	auto alloc = [this]( size_t bytes ) { return Allocate( bytes ); };
	auto release = [this]( void* p ) { Free( p ); };
	detail::GPUGrowable<Task> tasks;
	detail::GPUGrowable<GPUNodeCW> nodes;
	uint32_t* prims = (uint32_t*)Allocate( (size_t)( idxCount ? idxCount : 1 ) * 4 );
	bvh8Tris = (GPUTriangle*)Allocate( (size_t)( idxCount ? idxCount : 1 ) * sizeof( GPUTriangle ) );
	bool ok = prims && bvh8Tris && tasks.Reserve( 1, alloc, release ) && nodes.Reserve( 1, alloc, release );
	if (ok && idxCount > 0) memcpy( prims, bvh.primIdx, (size_t)idxCount * 4 );
	if (ok)
	{
		tasks.size = nodes.size = 1;
		tasks.data[0] = Task{ 0, 0, 0, 1 };
		memset( (void*)nodes.data, 0, sizeof( GPUNodeCW ) );
		if (idxCount > 0 && src[0].isLeaf()) tasks.data[0].first = src[0].firstTri, tasks.data[0].count = src[0].triCount;
	}
	auto rangeBox = [&]( Item& it ) {
		it.bmin = bvhvec3( 1e30f, 1e30f, 1e30f ), it.bmax = bvhvec3( -1e30f, -1e30f, -1e30f );
		for (uint32_t i = 0; i < it.count; i++) detail::GPUTriangleBox( bvh, prims[it.first + i], it.bmin, it.bmax );
	};
	// up to 8 items from a range: leaves of 3 when it has at most 24 primitives, else 8 chunks
	auto split = [&]( const uint32_t first, const uint32_t count, Item* out ) {
		bvhvec3 cmin( 1e30f, 1e30f, 1e30f ), cmax( -1e30f, -1e30f, -1e30f );
		auto centre = [&]( const uint32_t prim ) {
			bvhvec3 bmin( 1e30f, 1e30f, 1e30f ), bmax( -1e30f, -1e30f, -1e30f );
			detail::GPUTriangleBox( bvh, prim, bmin, bmax );
			return bmin + bmax;
		};
		for (uint32_t i = 0; i < count; i++) { const bvhvec3 c = centre( prims[first + i] ); cmin = tinybvh_min( cmin, c ), cmax = tinybvh_max( cmax, c ); }
		const bvhvec3 ext = cmax - cmin;
		const int axis = ext.x > ext.y ? ( ext.x > ext.z ? 0 : 2 ) : ( ext.y > ext.z ? 1 : 2 );
		std::sort( prims + first, prims + first + count, [&]( uint32_t a, uint32_t b ) {
			const float ca = centre( a )[axis], cb = centre( b )[axis];
			return ca < cb || ( ca == cb && a < b );
		} );
		const uint32_t chunk = count <= 8 * GPU_CWBVH_MAX_LEAF ? (uint32_t)GPU_CWBVH_MAX_LEAF : ( count + 7 ) / 8;
		uint32_t n = 0;
		for (uint32_t at = 0; at < count; at += chunk, n++)
		{
			out[n].mbvh = 0, out[n].first = first + at, out[n].count = std::min( chunk, count - at );
			rangeBox( out[n] );
		}
		return n;
	};
	for (uint32_t ni = 0; ok && ni < tasks.size && idxCount > 0; ni++)
	{
		const Task task = tasks.data[ni];
		if (task.depth > GPU_STACK_CWBVH) { Fail( "BVH8_CWBVH::ConvertFrom: the tree is deeper than the kernel stack (GPU_STACK_CWBVH)" ); ok = false; break; }
		// gather the children
		Item item[8];
		uint32_t n = 0;
		if (task.count > 0) n = split( task.first, task.count, item );
		else for (uint32_t i = 0; i < src[task.mbvh].childCount; i++)
		{
			const WNode& c = src[src[task.mbvh].child[i]];
			item[n++] = Item{ c.aabbMin, c.aabbMax, src[task.mbvh].child[i], c.isLeaf() ? c.firstTri : 0, c.triCount };
		}
		// open large leaves into leaves of 3 while the slots last (smallest first)
		while (true)
		{
			int best = -1;
			for (uint32_t i = 0; i < n; i++) if (item[i].count > GPU_CWBVH_MAX_LEAF && item[i].count <= 8 * GPU_CWBVH_MAX_LEAF &&
				n - 1 + ( item[i].count + 2 ) / 3 <= 8 && ( best < 0 || item[i].count < item[best].count )) best = (int)i;
			if (best < 0) break;
			Item opened[8];
			const uint32_t k = split( item[best].first, item[best].count, opened );
			item[best] = opened[0];
			for (uint32_t i = 1; i < k; i++) item[n++] = opened[i];
		}
		// slots by octant (Ylitie et al. 2017, section 3.2): slot s suits the child that lies furthest
		// against the direction with signs (s & 4, s & 2, s & 1 set: negative); greedy assignment
		bvhvec3 pmin( 1e30f, 1e30f, 1e30f ), pmax( -1e30f, -1e30f, -1e30f );
		for (uint32_t i = 0; i < n; i++) pmin = tinybvh_min( pmin, item[i].bmin ), pmax = tinybvh_max( pmax, item[i].bmax );
		const bvhvec3 pc = ( pmin + pmax ) * 0.5f;
		int slotOf[8], itemIn[8];
		for (int i = 0; i < 8; i++) slotOf[i] = itemIn[i] = -1;
		for (uint32_t round = 0; round < n; round++)
		{
			float bestCost = 1e38f;
			int bs = 0, bi = 0;
			for (int s = 0; s < 8; s++) if (itemIn[s] < 0) for (uint32_t i = 0; i < n; i++) if (slotOf[i] < 0)
			{
				const bvhvec3 d = ( item[i].bmin + item[i].bmax ) * 0.5f - pc;
				const float cost = ( s & 4 ? -d.x : d.x ) + ( s & 2 ? -d.y : d.y ) + ( s & 1 ? -d.z : d.z );
				if (cost < bestCost) bestCost = cost, bs = s, bi = (int)i;
			}
			slotOf[bi] = bs, itemIn[bs] = bi;
		}
		// the node: quantised boxes by slot, interior children as new tasks, leaf triangles appended
		bvhvec3 bmin[8], bmax[8];
		for (int s = 0; s < 8; s++)
			bmin[s] = itemIn[s] < 0 ? pmin : item[itemIn[s]].bmin, bmax[s] = itemIn[s] < 0 ? pmin : item[itemIn[s]].bmax;
		GPUNodeCW node;
		memset( &node, 0, sizeof( node ) );
		float p[3];
		uint32_t e;
		detail::QuantiseChildren<8>( bmin, bmax, 8, p, e, (uint32_t( * )[2])node.q, (uint32_t( * )[2])( node.q + 6 ) );
		node.px = p[0], node.py = p[1], node.pz = p[2];
		node.childBase = nodes.size, node.triBase = usedTris;
		uint32_t imask = 0;
		for (uint32_t s = 0; s < 8 && ok; s++) if (itemIn[s] >= 0)
		{
			const Item& it = item[itemIn[s]];
			uint32_t meta;
			if (it.count == 0 || it.count > GPU_CWBVH_MAX_LEAF)  // interior: an MBVH node or a range
			{
				if (!tasks.Reserve( tasks.size + 1, alloc, release ) || !nodes.Reserve( nodes.size + 1, alloc, release )) { ok = false; break; }
				tasks.data[tasks.size++] = Task{ it.mbvh, it.first, it.count, task.depth + 1 };
				nodes.size++;
				imask |= 1u << s, meta = ( 1u << 5 ) | ( 24 + s );
			}
			else
			{
				meta = ( ( ( 1u << it.count ) - 1 ) << 5 ) | ( usedTris - node.triBase );
				for (uint32_t k = 0; k < it.count; k++) detail::GPUFillTriangle( bvh8Tris[usedTris++], bvh, prims[it.first + k], false );
			}
			node.meta[s >> 2] |= meta << ( 8 * ( s & 3 ) );
		}
		node.eimask = e | ( imask << 24 );
		nodes.data[ni] = node;
	}
	Free( prims );
	Free( tasks.data );
	if (!ok) { Free( nodes.data ); Release(); idxCount = 0; return false; }
	bvh8Node = nodes.data, usedNodes = nodes.size;
	sourceHash = detail::GPUVertexHash( bvh.verts, bvh.vertIdx, bvh.triCount );
	return true;
}

// CWBVH files (here rather than in [io]: the format is this layout's own). Header, then the nodes,
// then the triangles, then a Checksum ([io]) of all three. Load checks the sum and then every node
// and triangle reference, so a corrupt file is refused instead of making traversal read out of
// bounds or trace damaged triangles.
namespace detail {
inline uint64_t Checksum( const void* data, size_t bytes, uint64_t h );  // [io]
struct CWBVHFileHeader
{
	char magic[8];  // "TBVHCW8" and a zero
	uint32_t fileVersion, layout, triCount, idxCount, usedNodes, usedTris;
	float bmin[3], bmax[3];
	uint64_t vertexHash;
};
inline uint64_t CWBVHChecksum( const CWBVHFileHeader& h, const GPUNodeCW* nodes, const GPUTriangle* tris )
{
	const uint64_t sum = Checksum( &h, sizeof( h ), 0xcbf29ce484222325ull );
	return Checksum( tris, (size_t)h.usedTris * sizeof( GPUTriangle ), Checksum( nodes, (size_t)h.usedNodes * sizeof( GPUNodeCW ), sum ) );
}
}

bool BVH8_CWBVH::Save( const char* fileName ) const
{
	if (!bvh8Node) { Fail( "BVH8_CWBVH::Save: nothing to save (convert first)" ); return false; }
	detail::CWBVHFileHeader h;
	memset( &h, 0, sizeof( h ) );
	memcpy( h.magic, "TBVHCW8", 8 );
	h.fileVersion = TINYBVH_FILE_VERSION, h.layout = LAYOUT_CWBVH, h.triCount = triCount, h.idxCount = idxCount;
	h.usedNodes = usedNodes, h.usedTris = usedTris, h.vertexHash = sourceHash;
	for (int a = 0; a < 3; a++) h.bmin[a] = aabbMin[a], h.bmax[a] = aabbMax[a];
	FILE* f = fileName ? fopen( fileName, "wb" ) : nullptr;
	if (!f) { Fail( "BVH8_CWBVH::Save: cannot open the file for writing" ); return false; }
	const uint64_t sum = detail::CWBVHChecksum( h, bvh8Node, bvh8Tris );
	bool ok = fwrite( &h, sizeof( h ), 1, f ) == 1 && fwrite( bvh8Node, sizeof( GPUNodeCW ), usedNodes, f ) == usedNodes &&
		( usedTris == 0 || fwrite( bvh8Tris, sizeof( GPUTriangle ), usedTris, f ) == usedTris ) && fwrite( &sum, 8, 1, f ) == 1;
	ok = ( fclose( f ) == 0 ) && ok;
	if (!ok) Fail( "BVH8_CWBVH::Save: writing failed" );
	return ok;
}

bool BVH8_CWBVH::Load( const char* fileName, const bvhvec4* vertices, uint32_t primCount )
{
	return LoadFile( fileName, bvhvec4slice( vertices, primCount * 3 ), nullptr, primCount );
}
#ifndef NO_INDEXED_GEOMETRY
bool BVH8_CWBVH::Load( const char* fileName, const bvhvec4* vertices, const uint32_t* indices, uint32_t primCount )
{
	uint32_t maxIndex = 0;
	for (size_t i = 0; i < (size_t)primCount * 3; i++) maxIndex = std::max( maxIndex, indices[i] );
	return LoadFile( fileName, bvhvec4slice( vertices, primCount ? maxIndex + 1 : 0 ), indices, primCount );
}
#endif

bool BVH8_CWBVH::LoadFile( const char* fileName, const bvhvec4slice& vertices, const uint32_t* indices, uint32_t primCount )
{
	lastError[0] = 0;
	Release();
	bvh = BVH( context );
	idxCount = 0;
	FILE* f = fileName ? fopen( fileName, "rb" ) : nullptr;
	if (!f) { Fail( "BVH8_CWBVH::Load: cannot open the file" ); return false; }
	detail::CWBVHFileHeader h;
	const char* why = nullptr;
	if (fread( &h, sizeof( h ), 1, f ) != 1) why = "BVH8_CWBVH::Load: the file is truncated";
	else if (memcmp( h.magic, "TBVHCW8", 8 ) != 0 || h.layout != LAYOUT_CWBVH) why = "BVH8_CWBVH::Load: not a CWBVH file";
	else if (h.fileVersion != TINYBVH_FILE_VERSION) why = "BVH8_CWBVH::Load: the file has another format version";
	else if (h.triCount != primCount || h.vertexHash != detail::GPUVertexHash( vertices, indices, primCount ))
		why = "BVH8_CWBVH::Load: the file was made for other vertices";
	else if (h.usedNodes == 0 || h.usedTris != h.idxCount || h.idxCount > h.triCount) why = "BVH8_CWBVH::Load: the file is corrupt";
	if (!why)  // the size the header promises, before allocating what it asks for
	{
		const long at = ftell( f );
		const bool sized = fseek( f, 0, SEEK_END ) == 0;
		const uint64_t bytes = sized ? (uint64_t)ftell( f ) : 0, want = sizeof( h ) + (uint64_t)h.usedNodes * sizeof( GPUNodeCW ) + (uint64_t)h.usedTris * sizeof( GPUTriangle ) + 8;
		if (!sized || fseek( f, at, SEEK_SET ) != 0 || bytes < want) why = "BVH8_CWBVH::Load: the file is truncated";
		else if (bytes > want) why = "BVH8_CWBVH::Load: the file is corrupt (longer than its header says)";
	}
	if (!why)
	{
		bvh8Node = (GPUNodeCW*)Allocate( (size_t)h.usedNodes * sizeof( GPUNodeCW ) );
		bvh8Tris = (GPUTriangle*)Allocate( (size_t)( h.usedTris ? h.usedTris : 1 ) * sizeof( GPUTriangle ) );
		if (!bvh8Node || !bvh8Tris) why = "";  // reported by Allocate
		else
		{
			uint64_t sum = 0;
			if (fread( bvh8Node, sizeof( GPUNodeCW ), h.usedNodes, f ) != h.usedNodes || fread( bvh8Tris, sizeof( GPUTriangle ), h.usedTris, f ) != h.usedTris ||
				fread( &sum, 8, 1, f ) != 1) why = "BVH8_CWBVH::Load: the file is truncated";
			else if (sum != detail::CWBVHChecksum( h, bvh8Node, bvh8Tris )) why = "BVH8_CWBVH::Load: the file is corrupt (checksum)";
		}
	}
	fclose( f );
	// every reference inside the arrays, children after their parent (so traversal terminates), no
	// path deeper than the kernels' stack (in index order every parent comes before its children)
	uint8_t* depth = why ? nullptr : (uint8_t*)Allocate( h.usedNodes );
	if (!why && !depth) why = "";  // reported by Allocate
	if (depth) memset( depth, 0, h.usedNodes ), depth[0] = 1;
	for (uint32_t i = 0; !why && i < h.usedNodes; i++)
	{
		const GPUNodeCW& n = bvh8Node[i];
		const uint32_t imask = n.eimask >> 24;
		uint32_t inner = 0;
		for (uint32_t s = 0; s < 8 && !why; s++)
		{
			const uint32_t meta = ( n.meta[s >> 2] >> ( 8 * ( s & 3 ) ) ) & 255;
			if (imask & ( 1u << s )) { inner++; if (meta != ( ( 1u << 5 ) | ( 24 + s ) )) why = "BVH8_CWBVH::Load: the file is corrupt"; }
			else if (meta != 0)
			{
				const uint32_t bits = meta >> 5, first = meta & 31, k = bits == 7 ? 3 : bits == 3 ? 2 : 1;
				if (( bits != 1 && bits != 3 && bits != 7 ) || first + k > 24 || (uint64_t)n.triBase + first + k > h.usedTris)
					why = "BVH8_CWBVH::Load: the file is corrupt";  // the triangle bits must stay below bit 24
			}
		}
		if (!why && inner > 0 && ( n.childBase <= i || (uint64_t)n.childBase + inner > h.usedNodes )) why = "BVH8_CWBVH::Load: the file is corrupt";
		if (!why && inner > 0 && depth[i] >= GPU_STACK_CWBVH) why = "BVH8_CWBVH::Load: the tree is deeper than the kernel stack (GPU_STACK_CWBVH)";
		for (uint32_t k = 0; !why && k < inner; k++) depth[n.childBase + k] = std::max( depth[n.childBase + k], (uint8_t)( depth[i] + 1 ) );
	}
	Free( depth );
	for (uint32_t i = 0; !why && i < h.usedTris; i++) if (bvh8Tris[i].prim >= h.triCount) why = "BVH8_CWBVH::Load: the file is corrupt";
	if (why)
	{
		if (*why) Fail( why );
		Release();
		return false;
	}
	triCount = h.triCount, idxCount = h.idxCount, usedNodes = h.usedNodes, usedTris = h.usedTris, sourceHash = h.vertexHash;
	aabbMin = bvhvec3( h.bmin[0], h.bmin[1], h.bmin[2] ), aabbMax = bvhvec3( h.bmax[0], h.bmax[1], h.bmax[2] );
	return true;
}

namespace detail {

// ==== [trav.common] ================================================================================

// Forced inlining for the small functions of the traversal loops (box tests, triangle test, tree
// accessors): they are called from many loops, and once the unit is large the compiler's growth
// limits turn them into calls, one per node or triangle (measured: BVH::Intersect lost 7-10% that
// way when the wide and GPU layouts arrived).
#if defined( _MSC_VER )
#define TINYBVH_INLINE __forceinline
#else
#define TINYBVH_INLINE inline __attribute__( ( always_inline ) )
#endif

// Per-ray constants of the box and triangle tests, in the precision R of the layout (float: BVH,
// BVH_SoA, the wide layouts; double: BVH_Double). One set of tests serves both precisions.
template <class R> struct RayQueryT
{
	R ox, oy, oz, rx, ry, rz;
	uint32_t nx, ny, nz;   // offsets (in R) in a node of the slab nearest the origin (0..2 min, 4..6 max)
	uint32_t kx, ky, kz;   // watertight test: kz is the dominant axis of D
	R sx, sy, sz;          // shear constants
	R okx, oky, okz;       // origin permuted to (kx, ky, kz)
};
struct RayQuery : RayQueryT<float>
{
#if TINYBVH_SSE
	__m128 o4[3], r4[3];  // PairEntries: origin and reciprocal per axis
#endif
};

inline uint32_t LowestBit( uint32_t m )  // index of the lowest set bit; m != 0
{
#if defined( __GNUC__ ) || defined( __clang__ )
	return (uint32_t)__builtin_ctz( m );
#else
	uint32_t i = 0;  // portable (MSVC compiles this to a bit scan)
	while (!( m & 1 )) m >>= 1, i++;
	return i;
#endif
}
inline uint32_t HighestBit( uint32_t m )  // index of the highest set bit; m != 0
{
#if defined( __GNUC__ ) || defined( __clang__ )
	return 31u - (uint32_t)__builtin_clz( m );
#else
	uint32_t i = 31;
	while (!( m >> i & 1 )) i--;
	return i;
#endif
}

inline bool Finite3( const bvhvec3& v ) { return std::isfinite( v.x ) && std::isfinite( v.y ) && std::isfinite( v.z ); }
#ifndef NO_DOUBLE_PRECISION_SUPPORT
inline bool Finite3( const bvhdbl3& v ) { return std::isfinite( v.x ) && std::isfinite( v.y ) && std::isfinite( v.z ); }
#endif
template <class V> inline auto Axis( const V& v, uint32_t a ) -> decltype( v.x ) { return ( &v.x )[a]; }  // x, y, z are adjacent
template <class R> constexpr R Miss() { return std::numeric_limits<R>::infinity(); }
// Factor that widens slab exits by at least 2 gamma(3) of the precision (see BoxEntryT).
constexpr float WidenExit( float ) { return 1.0000004f; }
constexpr double WidenExit( double ) { return 1.000000000000001; }

// False for rays that must miss: NaN/inf origin or direction, zero direction. V: bvhvec3 or bvhdbl3.
template <class V> TINYBVH_INLINE bool ValidRay( const V& O, const V& D )
{
	return Finite3( O ) && Finite3( D ) && !( D.x == 0 && D.y == 0 && D.z == 0 );
}

// The octant of a direction: bit a set where rD[a] has its sign bit set (-0.0 included).
template <class V> TINYBVH_INLINE uint32_t OctantOf( const V& rD )
{
	return ( std::signbit( rD.x ) ? 1u : 0u ) | ( std::signbit( rD.y ) ? 2u : 0u ) | ( std::signbit( rD.z ) ? 4u : 0u );
}

// The watertight test's part of FillQueryT (Intersect256Rays fills just this).
template <class R, class V> TINYBVH_INLINE void FillTriangleQueryT( const V& O, const V& D, const V& rD, RayQueryT<R>& q )
{
	// Watertight ray/triangle test setup (Woop, Benthin, Wald 2013, "Watertight Ray/Triangle Intersection").
	// No branches: the dominant axis and the signs of incoherent rays are unpredictable. (With
	// selects in the source GCC still branched on kz and on the sign; without those branches,
	// tinybvh_bench_ab on bunny and samurai_monastry: BVH8_CPU and BVH4_CPU diffuse rays 1.04-1.13x,
	// primary 1.00x, shadow 0.98-0.99x.)
	const R ax = std::fabs( D.x ), ay = std::fabs( D.y ), az = std::fabs( D.z );
	const uint32_t gxy = ax > ay, gxz = ax > az, gyz = ay > az;
	uint32_t kz = 2 - 2 * ( gxy & gxz ) - ( ( gxy ^ 1 ) & gyz );  // ax > ay ? ( ax > az ? 0 : 2 ) : ( ay > az ? 1 : 2 )
#if defined( __GNUC__ ) || defined( __clang__ )
	__asm__( "" : "+r"( kz ) );  // an opaque value: the compiler would branch on it again
#endif
	const uint32_t kx = ( 9u >> ( 2 * kz ) ) & 3, ky = ( 9u >> ( 2 * kx ) ) & 3;  // the next axis: 0 -> 1 -> 2 -> 0
	q.sz = Axis( rD, kz );  // rD = 1 / D (the same division), with the sign of D[kz] (never 0: the largest)
	const uint32_t flip = 0u - (uint32_t)std::signbit( q.sz );  // D[kz] < 0: keep the winding, as the paper does
	const uint32_t swap = ( kx ^ ky ) & flip;
	q.kz = kz, q.kx = kx ^ swap, q.ky = ky ^ swap;
	q.sx = Axis( D, q.kx ) * q.sz, q.sy = Axis( D, q.ky ) * q.sz;
	q.okx = Axis( O, q.kx ), q.oky = Axis( O, q.ky ), q.okz = Axis( O, q.kz );
}

// The per-ray constants of a valid ray (ValidRay); octant: OctantOf( rD ). TRIANGLES false: only
// what the box tests read (a TLAS tests no triangles).
template <class R, class V, bool TRIANGLES = true> TINYBVH_INLINE void FillQueryT( const V& O, const V& D, const V& rD, uint32_t octant, RayQueryT<R>& q )
{
	q.ox = O.x, q.oy = O.y, q.oz = O.z, q.rx = rD.x, q.ry = rD.y, q.rz = rD.z;
	// Near slab by the sign bit (-0.0 behaves as a negative direction): min at 0..2, max at 4..6.
	q.nx = ( octant & 1 ) << 2, q.ny = 1 + ( ( octant & 2 ) << 1 ), q.nz = 2 + ( octant & 4 );
	if (TRIANGLES) FillTriangleQueryT( O, D, rD, q );
}

template <class R, class V, bool TRIANGLES = true> TINYBVH_INLINE bool SetupQueryT( const V& O, const V& D, const V& rD, RayQueryT<R>& q )
{
	if (!ValidRay( O, D )) return false;
	FillQueryT<R, V, TRIANGLES>( O, D, rD, OctantOf( rD ), q );
	return true;
}

// OctantOf( ray.rD ); with SSE one movemask (rD is followed by the hit record: the load stays in the Ray).
TINYBVH_INLINE uint32_t RayOctant( const Ray& ray )
{
#if TINYBVH_SSE
	return (uint32_t)_mm_movemask_ps( _mm_loadu_ps( &ray.rD.x ) ) & 7;
#else
	return OctantOf( ray.rD );
#endif
}

#if TINYBVH_SSE
// Lanes of v (floats, as integer bits) that hold inf or NaN: all exponent bits set.
TINYBVH_INLINE __m128i NonFiniteSSE( const __m128i v )
{
	const __m128i e = _mm_set1_epi32( 0x7f800000 );
	return _mm_cmpeq_epi32( _mm_and_si128( v, e ), e );
}
#endif

template <bool TRIANGLES = true> TINYBVH_INLINE bool SetupQuery( const Ray& ray, RayQuery& q )
{
#if TINYBVH_SSE
	// ValidRay on the bits, three axes at once: lane 3 is the 4 bytes that follow each vector in the
	// Ray (mask, instIdx, hit), so the loads stay inside it; it is read and ignored. Non-finite: all
	// exponent bits set; zero: no magnitude bit set.
	const __m128i o = _mm_loadu_si128( (const __m128i*)&ray.O.x ), d = _mm_loadu_si128( (const __m128i*)&ray.D.x );
	const __m128i nonFinite = _mm_or_si128( NonFiniteSSE( o ), NonFiniteSSE( d ) );
	const __m128i zero = _mm_cmpeq_epi32( _mm_and_si128( d, _mm_set1_epi32( 0x7fffffff ) ), _mm_setzero_si128() );
	if (( _mm_movemask_ps( _mm_castsi128_ps( nonFinite ) ) & 7 ) != 0 || ( _mm_movemask_ps( _mm_castsi128_ps( zero ) ) & 7 ) == 7) return false;
	const __m128 O = _mm_castsi128_ps( o ), rD = _mm_loadu_ps( &ray.rD.x ), farSign = _mm_setr_ps( 1, -1.0000006f, 1, -1.0000006f );
	FillQueryT<float, bvhvec3, TRIANGLES>( ray.O, ray.D, ray.rD, RayOctant( ray ), q );
	// Lanes hold [near 1, far 1, near 2, far 2] of a child pair; far lanes are negated and widened
	// (see PairEntries), so one running max yields both the entries and the exits.
	q.o4[0] = _mm_shuffle_ps( O, O, 0x00 ), q.r4[0] = _mm_mul_ps( _mm_shuffle_ps( rD, rD, 0x00 ), farSign );
	q.o4[1] = _mm_shuffle_ps( O, O, 0x55 ), q.r4[1] = _mm_mul_ps( _mm_shuffle_ps( rD, rD, 0x55 ), farSign );
	q.o4[2] = _mm_shuffle_ps( O, O, 0xaa ), q.r4[2] = _mm_mul_ps( _mm_shuffle_ps( rD, rD, 0xaa ), farSign );
	return true;
#else
	return SetupQueryT<float, bvhvec3, TRIANGLES>( ray.O, ray.D, ray.rD, q );
#endif
}
template <class RayT> struct QueryFor { typedef RayQuery type; };  // the query of each ray type
#ifndef NO_DOUBLE_PRECISION_SUPPORT
template <> struct QueryFor<RayEx> { typedef RayQueryT<double> type; };
template <bool TRIANGLES = true> inline bool SetupQuery( const RayEx& ray, RayQueryT<double>& q )
{
	return SetupQueryT<double, bvhdbl3, TRIANGLES>( ray.O, ray.D, ray.rD, q );
}
#endif

static const float kMiss = std::numeric_limits<float>::infinity();

// Slab test (Kay and Kajiya; near/far slab picked by the sign of D as in Williams et al. 2005). A
// zero direction component gives (b - o) * inf: +-inf outside or inside the slab, NaN exactly on its
// plane; the compare-selects below drop NaNs, which is right there (the ray runs inside the closed
// slab). The exit distance is widened by 2 gamma(3) (Ize 2013, "Robust BVH Ray Traversal") so rounding
// never loses a box that the triangle test would hit. Returns the entry distance or kMiss.
// SlabEntry: that test on the near / far plane distances per axis. BoxEntryT: on a box as
// [min x, y, z, -, max x, y, z] in R (the layout of BVH::BVHNode and BVH_Double's node) and a query,
// or (the TLAS's test of a BLAS's bounds, where no query is set up) on its corners and a ray.
template <class R> TINYBVH_INLINE R SlabEntry( R txn, R txf, R tyn, R tyf, R tzn, R tzf, const R tmax )
{
	R tnear = 0, tfar = Miss<R>();
	tnear = txn > tnear ? txn : tnear, tnear = tyn > tnear ? tyn : tnear, tnear = tzn > tnear ? tzn : tnear;
	tfar = txf < tfar ? txf : tfar, tfar = tyf < tfar ? tyf : tfar, tfar = tzf < tfar ? tzf : tfar;
	tfar *= WidenExit( tfar );
	return ( tnear <= tfar && tnear < tmax ) ? tnear : Miss<R>();
}
template <class R> TINYBVH_INLINE R BoxEntryT( const R* b, const RayQueryT<R>& q, const R tmax )
{
	return SlabEntry( ( b[q.nx] - q.ox ) * q.rx, ( b[q.nx ^ 4] - q.ox ) * q.rx, ( b[q.ny] - q.oy ) * q.ry,
		( b[q.ny ^ 4] - q.oy ) * q.ry, ( b[q.nz] - q.oz ) * q.rz, ( b[q.nz ^ 4] - q.oz ) * q.rz, tmax );
}
template <class R, class V> TINYBVH_INLINE R BoxEntryT( const V& bmin, const V& bmax, const V& O, const V& rD, const R tmax )
{
	const bool sx = std::signbit( rD.x ), sy = std::signbit( rD.y ), sz = std::signbit( rD.z );
	return SlabEntry( ( ( sx ? bmax.x : bmin.x ) - O.x ) * rD.x, ( ( sx ? bmin.x : bmax.x ) - O.x ) * rD.x,
		( ( sy ? bmax.y : bmin.y ) - O.y ) * rD.y, ( ( sy ? bmin.y : bmax.y ) - O.y ) * rD.y,
		( ( sz ? bmax.z : bmin.z ) - O.z ) * rD.z, ( ( sz ? bmin.z : bmax.z ) - O.z ) * rD.z, tmax );
}
TINYBVH_INLINE float BoxEntry( const BVH::BVHNode& node, const RayQuery& q, const float tmax ) { return BoxEntryT( &node.aabbMin.x, q, tmax ); }

// The octant of a ray: bit a is set where rD[a] is negative (-0.0 included). Loops over the pair
// layouts are instantiated per octant (WithOctant below), so which plane of a slab is near becomes a
// lane order fixed at compile time instead of a select per node and axis (measured: BVH::Intersect
// 8-11% faster on bunny and samurai_monastry). kAnyOctant: the signs are read at run time (q.r4).
constexpr uint32_t kAnyOctant = 8;

#if TINYBVH_SSE
TINYBVH_INLINE __m128 SelectSSE( __m128 a, __m128 b, __m128 mask )
{
#if defined( __SSE4_1__ ) || defined( __AVX__ )
	return _mm_blendv_ps( a, b, mask );
#else
	return _mm_or_ps( _mm_andnot_ps( mask, a ), _mm_and_ps( mask, b ) );
#endif
}
// All ones in the lanes whose sign bit is set (-0.0 and negative NaN too): a mask for SelectSSE.
TINYBVH_INLINE __m128 SignMaskSSE( __m128 x ) { return _mm_castsi128_ps( _mm_srai_epi32( _mm_castps_si128( x ), 31 ) ); }

// The corner form of BoxEntryT (float) with the three axes in one vector: the same slab distances
// and the same NaN rule (_mm_max_ps / _mm_min_ps return their second operand on NaN), so the same
// answer in a third fewer instructions (callgrind, the TLAS's root-bounds test).
TINYBVH_INLINE float BoxEntryT( const bvhvec3& bmin, const bvhvec3& bmax, const bvhvec3& O, const bvhvec3& rD, const float tmax )
{
	const __m128 o = _mm_setr_ps( O.x, O.y, O.z, 0 ), r = _mm_setr_ps( rD.x, rD.y, rD.z, 0 );
	const __m128 lo = _mm_mul_ps( _mm_sub_ps( _mm_setr_ps( bmin.x, bmin.y, bmin.z, 0 ), o ), r );
	const __m128 hi = _mm_mul_ps( _mm_sub_ps( _mm_setr_ps( bmax.x, bmax.y, bmax.z, 0 ), o ), r );
	const __m128 negative = SignMaskSSE( r );
	const __m128 n = _mm_max_ps( SelectSSE( lo, hi, negative ), _mm_setzero_ps() );
	const __m128 f = _mm_min_ps( SelectSSE( hi, lo, negative ), _mm_set1_ps( Miss<float>() ) );
	const float tnear = _mm_cvtss_f32( _mm_max_ps( _mm_max_ps( n, _mm_shuffle_ps( n, n, 1 ) ), _mm_shuffle_ps( n, n, 2 ) ) );
	const float tfar = _mm_cvtss_f32( _mm_min_ps( _mm_min_ps( f, _mm_shuffle_ps( f, f, 1 ) ), _mm_shuffle_ps( f, f, 2 ) ) ) * WidenExit( 0.0f );
	return ( tnear <= tfar && tnear < tmax ) ? tnear : Miss<float>();
}

// The best hit so far as the pair tests take it: [0, -tmax, 0, -tmax], where their running max
// starts. The BVH's tree declares it as its Limit, and TraverseTree remakes it only
// when a hit lowers tmax, not per node (A/B, the bench's primary rays: BVH::Intersect 2% faster).
struct PairLimit
{
	__m128 v;
	explicit PairLimit( float tmax ) : v( _mm_setr_ps( 0, -tmax, 0, -tmax ) ) {}
};

// BoxEntry for both boxes of a pair at once (siblings are adjacent: 64 bytes), on per-axis vectors
// whose lanes are [near 1, far 1, near 2, far 2] (NearFarAxes: where D is negative the min / max
// lanes are swapped). Far distances are negated, so a single max over the axes (NaNs dropped:
// _mm_max_ps returns its second operand on NaN) gives [entry 1, -exit 1, entry 2, -exit 2]; a box is
// hit where its entry <= its exit: hit is all ones in both lanes of a box entered.
TINYBVH_INLINE __m128 PairEntries( const __m128 axis[3], const RayQuery& q, const PairLimit& limit, __m128& hit )
{
	const __m128 tx = _mm_mul_ps( _mm_sub_ps( axis[0], q.o4[0] ), q.r4[0] );
	const __m128 ty = _mm_mul_ps( _mm_sub_ps( axis[1], q.o4[1] ), q.r4[1] );
	const __m128 tz = _mm_mul_ps( _mm_sub_ps( axis[2], q.o4[2] ), q.r4[2] );
	// _mm_max_ps returns its second operand when either is NaN: a NaN slab distance (origin on the
	// plane of a zero direction component) must meet an operand that is never NaN, hence this order.
	const __m128 m = _mm_max_ps( tz, _mm_max_ps( ty, _mm_max_ps( tx, limit.v ) ) );
	hit = _mm_cmple_ps( m, _mm_xor_ps( _mm_shuffle_ps( m, m, _MM_SHUFFLE( 2, 3, 0, 1 ) ), _mm_set1_ps( -0.0f ) ) );
	return m;
}

template <uint32_t OCT, int A> TINYBVH_INLINE __m128 NearFar( const __m128 v, const RayQuery& q )
{
	const __m128 swapped = _mm_shuffle_ps( v, v, _MM_SHUFFLE( 2, 3, 0, 1 ) );
	if constexpr (OCT < kAnyOctant) return ( OCT >> A ) & 1 ? swapped : v;
	else
	{
		const __m128 r = _mm_shuffle_ps( q.r4[A], q.r4[A], 0 );  // rD[A] in every lane
		return SelectSSE( v, swapped, SignMaskSSE( r ) );
	}
}

// On per-axis vectors [min1, max1, min2, max2], the form BVH_SoA stores its nodes in: in near / far
// order.
template <uint32_t OCT> TINYBVH_INLINE void NearFarAxes( const float* xxxx, const float* yyyy, const float* zzzz, const RayQuery& q, __m128 nearFar[3] )
{
	nearFar[0] = NearFar<OCT, 0>( _mm_load_ps( xxxx ), q ), nearFar[1] = NearFar<OCT, 1>( _mm_load_ps( yyyy ), q ), nearFar[2] = NearFar<OCT, 2>( _mm_load_ps( zzzz ), q );
}

// A BVH sibling pair, transposed to per-axis vectors; the octant being known, the transpose's last
// shuffle puts the near plane first (one instruction, the same count as without the swap). For
// kAnyOctant (custom geometry: one instantiation) NearFar swaps by the signs at run time.
template <uint32_t OCT> TINYBVH_INLINE void NearFarAxes( const BVH::BVHNode* pair, const RayQuery& q, __m128 nearFar[3] )
{
	const float* p = &pair->aabbMin.x;
	const __m128 A = _mm_loadu_ps( p ), B = _mm_loadu_ps( p + 4 ), C = _mm_loadu_ps( p + 8 ), D = _mm_loadu_ps( p + 12 );
	const __m128 ab0 = _mm_unpacklo_ps( A, B ), cd0 = _mm_unpacklo_ps( C, D );  // [min x, max x, min y, max y]
	const __m128 ab1 = _mm_unpackhi_ps( A, B ), cd1 = _mm_unpackhi_ps( C, D );  // [min z, max z, -, -]
	if constexpr (OCT < kAnyOctant)
	{
		constexpr int X = OCT & 1 ? _MM_SHUFFLE( 0, 1, 0, 1 ) : _MM_SHUFFLE( 1, 0, 1, 0 );
		constexpr int Y = OCT & 2 ? _MM_SHUFFLE( 2, 3, 2, 3 ) : _MM_SHUFFLE( 3, 2, 3, 2 );
		constexpr int Z = OCT & 4 ? _MM_SHUFFLE( 0, 1, 0, 1 ) : _MM_SHUFFLE( 1, 0, 1, 0 );
		nearFar[0] = _mm_shuffle_ps( ab0, cd0, X ), nearFar[1] = _mm_shuffle_ps( ab0, cd0, Y ), nearFar[2] = _mm_shuffle_ps( ab1, cd1, Z );
	}
	else
	{
		nearFar[0] = NearFar<OCT, 0>( _mm_shuffle_ps( ab0, cd0, _MM_SHUFFLE( 1, 0, 1, 0 ) ), q );
		nearFar[1] = NearFar<OCT, 1>( _mm_shuffle_ps( ab0, cd0, _MM_SHUFFLE( 3, 2, 3, 2 ) ), q );
		nearFar[2] = NearFar<OCT, 2>( _mm_shuffle_ps( ab1, cd1, _MM_SHUFFLE( 1, 0, 1, 0 ) ), q );
	}
}
#endif

// Calls f( std::integral_constant<uint32_t, OCT>() ) with the octant of ray.rD (RayOctant; see
// kAnyOctant): the traversal loops of the pair layouts are instantiated once per octant. Without
// SSE there is nothing to specialise, and f gets kAnyOctant.
template <class F> TINYBVH_INLINE decltype( auto ) WithOctant( const Ray& ray, F&& f )
{
#if TINYBVH_SSE
	switch (RayOctant( ray ))
	{
	case 0: return f( std::integral_constant<uint32_t, 0>() );
	case 1: return f( std::integral_constant<uint32_t, 1>() );
	case 2: return f( std::integral_constant<uint32_t, 2>() );
	case 3: return f( std::integral_constant<uint32_t, 3>() );
	case 4: return f( std::integral_constant<uint32_t, 4>() );
	case 5: return f( std::integral_constant<uint32_t, 5>() );
	case 6: return f( std::integral_constant<uint32_t, 6>() );
	default: return f( std::integral_constant<uint32_t, 7>() );
	}
#else
	(void)ray;
	return f( std::integral_constant<uint32_t, kAnyOctant>() );
#endif
}

// Woop, Benthin, Wald 2013, "Watertight Ray/Triangle Intersection": shear the triangle into ray
// space (in float: a vertex gets the same sheared value in every triangle that shares it), then
// evaluate the three 2D edge functions in double. A product of two floats is exact in double, so the
// edge functions are correctly rounded whatever the compiler does (it may fuse a multiply and a
// subtract into an FMA): a shared edge gives exactly opposite values in its two triangles, so no ray
// slips between them, and a degenerate triangle gets exactly zero. This replaces the paper's
// "redo in double when an edge function is zero" with "always double", at a few percent of traversal
// time, and also removes float overflow at large coordinates.
// In double precision (BVH_Double; R = double) the same code shears and evaluates in double: the
// products are no longer exact, so the test is watertight up to double rounding (not bit-exact).
// True when the triangle has no area (coinciding or collinear vertices): such a triangle is never
// hit. The shear above rounds each vertex on its own, which can give a collinear triangle a tiny
// area in ray space, so the check is made in 3D: differences of floats and products of those are
// exact in double, so the edge cross product is exactly zero for exactly collinear vertices. Only
// candidate hits pay for it.
template <class R> inline bool Degenerate( const R* a, const R* b, const R* c )
{
	const double ex = (double)b[0] - a[0], ey = (double)b[1] - a[1], ez = (double)b[2] - a[2];
	const double fx = (double)c[0] - a[0], fy = (double)c[1] - a[1], fz = (double)c[2] - a[2];
	return ey * fz == ez * fy && ez * fx == ex * fz && ex * fy == ey * fx;
}
// c - a * b and a * b + c, rounded once where the CPU has FMA (as the SIMD form of this test in
// IntersectLanes computes them) and twice where it has not, whatever the compiler's contraction
// setting: the BVH and the wide layouts then compute the same bits.
template <class R> TINYBVH_INLINE R NegMulAdd( R a, R b, R c )
{
#ifdef __FMA__
	return std::fma( -a, b, c );
#else
	return c - a * b;
#endif
}
template <class R> TINYBVH_INLINE R MulAdd( R a, R b, R c )
{
#ifdef __FMA__
	return std::fma( a, b, c );
#else
	return a * b + c;
#endif
}
template <class R> TINYBVH_INLINE bool IntersectTriangleT( const R* p0, const R* p1, const R* p2, const RayQueryT<R>& q, R& t, R& u, R& v )
{
	const R az = p0[q.kz] - q.okz, bz = p1[q.kz] - q.okz, cz = p2[q.kz] - q.okz;
	const R ax = NegMulAdd( q.sx, az, p0[q.kx] - q.okx ), ay = NegMulAdd( q.sy, az, p0[q.ky] - q.oky );
	const R bx = NegMulAdd( q.sx, bz, p1[q.kx] - q.okx ), by = NegMulAdd( q.sy, bz, p1[q.ky] - q.oky );
	const R cx = NegMulAdd( q.sx, cz, p2[q.kx] - q.okx ), cy = NegMulAdd( q.sy, cz, p2[q.ky] - q.oky );
	const double U = (double)cx * by - (double)cy * bx, V = (double)ax * cy - (double)ay * cx, W = (double)bx * ay - (double)by * ax;
	if (( U < 0 || V < 0 || W < 0 ) && ( U > 0 || V > 0 || W > 0 )) return false;  // outside an edge
	const double det = U + V + W;
	if (det == 0) return false;  // degenerate, or the ray lies in the triangle's plane
	const double tt = MulAdd( W, (double)cz, MulAdd( V, (double)bz, U * az ) ) * q.sz / det;
	if (!( tt > 0 && tt < t )) return false;
	if (Degenerate( p0, p1, p2 )) return false;
	t = (R)tt, u = (R)( V / det ), v = (R)( W / det );
	return true;
}

// ==== [trav.bvh] ===================================================================================
// One loop for every tree traced with the exact box and triangle tests: binary (BVH, BVH_SoA,
// BVH_Double, BVH_Verbose) and wide (MBVH), closest and any hit (ANY_HIT), any primitive test and
// either precision R. A Tree says how its nodes are read:
//   Ref                         what the loop holds and stacks for a node
//   Root( q, tmax, ref )        false if the ray misses the root box
//   Leaf( ref, first, count )   true for a leaf over the primitive references first .. first + count
//   Prim( i )                   the primitive of reference i
//   Children( ref, q, tmax, c1, d1, c2, d2 )  both children; returns which the ray enters
//                               (kEnter1: c1, kEnter2: c2), with their entry distances in d1, d2 (a
//                               child not entered may leave any value there)
//   Width                       in a wide tree: children per node (> 2); its Children( ref, q,
//                               tmax, push ) calls push( child, entry distance ) for each child entered
//   TwoLevel                    true in a tree that steps two levels (BVH with SSE; see
//                               EnterSlots): instead of Children, Enter<SORTED>( ref, q, limit, push )
//                               sets ref to the nearest node entered two levels down, pushes the
//                               others and is false if none; Limit: what it takes for tmax; Width 4
//                               sizes the stack (up to 3 pushes per step)
// test( i, tmax ), for reference i (for BVH_SoA's triangles: a leaf's first block), returns true on
// a hit closer than tmax, which it lowers. Ordered: the nearer child first, the others pushed (wide:
// sorted, farthest deepest).

// What a binary Tree's Children returns: the bits of the children the ray enters. Bits 0 and 2 are
// the entry lanes of PairEntries' mask, which BVH_SoA's tree then returns as it is (converted to
// bits 0 and 1 it traced 2-7% slower).
constexpr uint32_t kEnter1 = 1, kEnter2 = 4;

template <class Entry, class Ref, class R> TINYBVH_INLINE bool Pop( const Entry* stack, uint32_t& sp, Ref& node, const R tmax )
{
	while (sp > 0) if (stack[--sp].dist < tmax) { node = stack[sp].node; return true; }
	return false;
}
// Children per node of a Tree: its Width where it declares one, else 2.
template <class Tree, class = void> struct TreeWidth { static constexpr uint32_t value = 2; };
template <class Tree> struct TreeWidth<Tree, std::void_t<decltype( Tree::Width )>> { static constexpr uint32_t value = Tree::Width; };
// What a two-level Tree's Enter takes for the best hit so far: its Limit, made from tmax (R for the
// other trees, which take tmax itself and never read it).
template <class Tree, class R, class = void> struct LimitOf { typedef R type; };
template <class Tree, class R> struct LimitOf<Tree, R, std::void_t<typename Tree::Limit>> { typedef typename Tree::Limit type; };
// True for a Tree that steps two levels at a time (see EnterSlots): it declares TwoLevel.
template <class Tree, class = void> struct StepsTwoLevels : std::false_type {};
template <class Tree> struct StepsTwoLevels<Tree, std::void_t<decltype( Tree::TwoLevel )>> : std::bool_constant<Tree::TwoLevel> {};

// Forced inline: each instantiation has one caller (its lambda is unique), which then compiles the
// query set-up, the loop and the primitive test as one function (callgrind, 640 x 400 primary rays:
// -4% instructions per ray for the BVH and for a TLAS over BVH BLASes; 4-7% less time for the TLAS).
template <bool ANY_HIT, class Tree, class Query, class R, class PrimTest>
TINYBVH_INLINE int32_t TraverseTree( const Tree& treeRef, const Query& q, R& tmaxRef, PrimTest&& test, bool& found )
{
	typedef typename Tree::Ref Ref;
	found = false;
	// Local copies: the compiler keeps them in registers (through the references it would have to
	// reload them after every store of the primitive test).
	const Tree tree = treeRef;
	R tmax = tmaxRef;
	struct WriteBack { R& to; const R& from; ~WriteBack() { to = from; } } writeBack{ tmaxRef, tmax };
	Ref node;
	if (!tree.Root( q, tmax, node )) return 1;
	// The stack keeps each pushed node's entry distance: closest-hit queries skip popped nodes that
	// start beyond the best hit found since they were pushed. A step leaves at most Width - 1
	// entries (Width pushed and one popped, or a two-level step's up to 3 pushed), and the steps
	// pending on the stack are at most one per interior ancestor of the current node; no tree is
	// deeper than TINYBVH_MAX_DEPTH.
	constexpr uint32_t W = TreeWidth<Tree>::value;
	struct Entry { Ref node; R dist; } stack[TINYBVH_MAX_DEPTH * ( W - 1 ) + 1];
	uint32_t sp = 0;
	int32_t steps = 0;
	typedef typename LimitOf<Tree, R>::type Limit;
	Limit limit( tmax );
	while (true)
	{
		steps++;
		uint32_t first, count;
		if (tree.Leaf( node, first, count ))  // leaf
		{
			for (uint32_t i = 0; i < count; i++) if (test( first + i, tmax ))
			{
				found = true;
				if (ANY_HIT) return steps;
				limit = Limit( tmax );
			}
			if (!Pop( stack, sp, node, tmax )) break;
			continue;
		}
		if constexpr (StepsTwoLevels<Tree>::value)  // descend two levels: the tree picks the node, pushes the rest
		{
			if (!tree.template Enter<!ANY_HIT>( node, q, limit, [&]( Ref c, R d ) { stack[sp++] = { c, d }; } ) && !Pop( stack, sp, node, tmax )) break;
		}
		else if constexpr (W > 2)  // descend, wide: the children entered sorted onto the stack, the nearest popped
		{
			const uint32_t base = sp;
			tree.Children( node, q, tmax, [&]( Ref c, R d ) {
				uint32_t j = sp++;
				while (j > base && stack[j - 1].dist < d) stack[j] = stack[j - 1], j--;
				stack[j] = { c, d };
			} );
			if (!Pop( stack, sp, node, tmax )) break;
		}
		else
		{
			// Descend. Branches on which children the ray enters, not on their distances: a step
			// into one child then compares nothing, and of two the nearer is picked with selects.
			// A/B against the branches on compares of d1, d2 (BVH_SoA; bunny, samurai_monastry,
			// the 2.95M voxel scene; primary, shadow, diffuse rays): 2-11% faster.
			Ref c1, c2;
			R d1, d2;
			const uint32_t entered = tree.Children( node, q, tmax, c1, d1, c2, d2 );
			if (entered == 0) { if (!Pop( stack, sp, node, tmax )) break; continue; }
			if (entered == kEnter1) { node = c1; continue; }  // (branches: the next node's fetch
			if (entered == kEnter2) { node = c2; continue; }  // starts before the box test completes)
			const bool swap = d2 < d1;
			node = swap ? c2 : c1;
			stack[sp++] = { swap ? c1 : c2, swap ? d1 : d2 };
		}
	}
	return steps;
}

// Where a binary node keeps its links. PairLinks: BVH::BVHNode and BVH_Double::BVHNode, whose
// leftFirst is the index of the child pair (interior) or the first primitive reference (leaf).
// VerboseLinks: BVH_Verbose::BVHNode, children anywhere (left, right: the optimizer moves subtrees).
struct PairLinks
{
	template <class Node> static TINYBVH_INLINE uint32_t First( const Node& n ) { return (uint32_t)n.leftFirst; }
	template <class Node> static TINYBVH_INLINE void Children( const Node& n, uint32_t& c1, uint32_t& c2 ) { c1 = (uint32_t)n.leftFirst, c2 = c1 + 1; }
};
struct VerboseLinks
{
	static TINYBVH_INLINE uint32_t First( const BVH_Verbose::BVHNode& n ) { return n.firstTri; }
	static TINYBVH_INLINE void Children( const BVH_Verbose::BVHNode& n, uint32_t& c1, uint32_t& c2 ) { c1 = n.left, c2 = n.right; }
};

// BVH, BVH_Double and BVH_Verbose (Node: their node; Links: where it keeps children and leaf
// ranges): a Ref is a node index; both children get the slab test of BoxEntryT.
template <class Node, class R, class Query, class Links = PairLinks> struct BinaryTree
{
	const Node* nodes;
	const uint32_t* primIdx;
	typedef uint32_t Ref;
	TINYBVH_INLINE bool Root( const Query& q, R tmax, Ref& r ) const { r = 0; return BoxEntryT( &nodes[0].aabbMin.x, q, tmax ) != Miss<R>(); }
	TINYBVH_INLINE bool Leaf( Ref r, uint32_t& first, uint32_t& count ) const
	{
		first = Links::First( nodes[r] ), count = (uint32_t)nodes[r].triCount;
		return count > 0;
	}
	TINYBVH_INLINE uint32_t Prim( uint32_t i ) const { return primIdx[i]; }
	TINYBVH_INLINE uint32_t Children( Ref r, const Query& q, R tmax, Ref& c1, R& d1, Ref& c2, R& d2 ) const
	{
		Links::Children( nodes[r], c1, c2 );
		d1 = BoxEntryT( &nodes[c1].aabbMin.x, q, tmax ), d2 = BoxEntryT( &nodes[c2].aabbMin.x, q, tmax );
		return ( d1 != Miss<R>() ? kEnter1 : 0 ) | ( d2 != Miss<R>() ? kEnter2 : 0 );
	}
};
typedef BinaryTree<BVH_Verbose::BVHNode, float, RayQuery, VerboseLinks> VerboseTree;

#if TINYBVH_SSE
// Two levels per step (BVH, with SSE). From an interior node the loop tests the boxes one
// level further down: each child's two children, or the child itself where it is a leaf. Up to four
// boxes, in two pair tests; the children's own boxes are not tested (a box lies inside its parent's,
// so that test would cull nothing more). Half the steps, and half the decisions of where to go next.
// The entered slots, a 4-bit mask, pick a case of a switch that knows which slots it reads, so the
// next node comes out of predicted branches: the processor runs on into it while the box tests
// complete. Through the data (a bit scan, then the child at that index, as in TraverseWide) it could
// not. Measured, A/B against the one-level loop on the bench's primary rays (bunny, samurai_monastry):
// two levels with a bit scan 0.66-0.79x its speed; with this switch 1.06-1.12x.
// Slots 0, 1: the children of the first child, or (a leaf) that child in slot 0; slots 2, 3: those
// of the second, or it in slot 3. A leaf child's box is read from the pair it is in, with the other
// slot of that pair masked off.
constexpr uint32_t SlotCount( uint32_t mask ) { return ( mask & 1 ) + ( mask >> 1 & 1 ) + ( mask >> 2 & 1 ) + ( mask >> 3 & 1 ); }
constexpr uint32_t NthSlot( uint32_t mask, uint32_t n )  // the slot of the n-th set bit
{
	uint32_t s = 0;
	while (!( mask >> s & 1 ) || n-- > 0) s++;
	return s;
}
template <uint32_t S> TINYBVH_INLINE float SlotEntry( const __m128 lo, const __m128 hi )  // lanes 0, 2 of PairEntries
{
	const __m128 m = S < 2 ? lo : hi;
	return _mm_cvtss_f32( S & 1 ? _mm_movehl_ps( m, m ) : m );
}
// The slots of MASK: the nearest (any, for any hit: !SORTED) becomes node, the others are pushed,
// farthest first. Sorted by compare-exchanges on branches (see above).
template <bool SORTED, uint32_t MASK, class Ref, class Push, size_t... I>
TINYBVH_INLINE void EnterSlots( const Ref* slot, const __m128 lo, const __m128 hi, Ref& node, Push& push, std::index_sequence<I...> )
{
	constexpr uint32_t N = sizeof...( I );
	Ref c[N] = { slot[NthSlot( MASK, I )]... };
	float d[N] = { SlotEntry<NthSlot( MASK, I )>( lo, hi )... };
	if constexpr (SORTED && N == 2)
	{
		if (d[1] < d[0]) push( c[0], d[0] ), node = c[1];
		else push( c[1], d[1] ), node = c[0];
		return;
	}
	auto order = [&]( uint32_t a, uint32_t b ) { if (d[b] < d[a]) std::swap( d[a], d[b] ), std::swap( c[a], c[b] ); };
	if (SORTED && N == 3) order( 0, 1 ), order( 1, 2 ), order( 0, 1 );
	if (SORTED && N == 4) order( 0, 1 ), order( 2, 3 ), order( 0, 2 ), order( 1, 3 ), order( 1, 2 );
	for (uint32_t i = N - 1; i > 0; i--) push( c[i], d[i] );
	node = c[0];
}
// c ? a : b without a branch: which pair a step reads depends on whether a child is a leaf, and
// near the leaves that follows no pattern a branch predictor could learn.
TINYBVH_INLINE uint32_t Choose( bool c, uint32_t a, uint32_t b ) { return b ^ ( ( a ^ b ) & ( 0u - (uint32_t)c ) ); }
// The step: the two pairs as near / far axes (NearFarAxes) and the references of their four
// slots; aInner, bInner: whether the first and the second child are interior (else the child is a
// leaf whose box is in slot 0, or 3, and the other slot of its pair holds none). False when no slot
// is entered.
template <bool SORTED, class Ref, class Push> TINYBVH_INLINE bool EnterMask( const __m128 pairLo[3], const __m128 pairHi[3], const bool aInner,
	const bool bInner, const Ref* slot, const RayQuery& q, const PairLimit& limit, Ref& node, Push& push )
{
	__m128 hitLo, hitHi;
	const __m128 lo = PairEntries( pairLo, q, limit, hitLo ), hi = PairEntries( pairHi, q, limit, hitHi );
	const uint32_t valid = 1u + 2u * aInner + ( 8u | 4u * bInner );
	const uint32_t mask = (uint32_t)_mm_movemask_ps( _mm_shuffle_ps( hitLo, hitHi, _MM_SHUFFLE( 2, 0, 2, 0 ) ) ) & valid;
	auto enter = [&]( auto m ) {
		constexpr uint32_t M = decltype( m )::value;
		EnterSlots<SORTED, M>( slot, lo, hi, node, push, std::make_index_sequence<SlotCount( M )>() );
		return true;
	};
	using std::integral_constant;
	switch (mask)
	{
	case 1: return enter( integral_constant<uint32_t, 1>() );    case 2: return enter( integral_constant<uint32_t, 2>() );
	case 3: return enter( integral_constant<uint32_t, 3>() );    case 4: return enter( integral_constant<uint32_t, 4>() );
	case 5: return enter( integral_constant<uint32_t, 5>() );    case 6: return enter( integral_constant<uint32_t, 6>() );
	case 7: return enter( integral_constant<uint32_t, 7>() );    case 8: return enter( integral_constant<uint32_t, 8>() );
	case 9: return enter( integral_constant<uint32_t, 9>() );    case 10: return enter( integral_constant<uint32_t, 10>() );
	case 11: return enter( integral_constant<uint32_t, 11>() );  case 12: return enter( integral_constant<uint32_t, 12>() );
	case 13: return enter( integral_constant<uint32_t, 13>() );  case 14: return enter( integral_constant<uint32_t, 14>() );
	case 15: return enter( integral_constant<uint32_t, 15>() );
	default: return false;
	}
}
#endif

// The BVH, for rays of octant OCT (see WithOctant): with SSE two levels per step (above).
template <uint32_t OCT> struct BVHTreeT : BinaryTree<BVH::BVHNode, float, RayQuery>
{
#if TINYBVH_SSE
	typedef PairLimit Limit;
	static constexpr bool TwoLevel = true;
	static constexpr uint32_t Width = 4;  // for the stack: up to 3 entries per step
	template <bool SORTED, class Push> TINYBVH_INLINE bool Enter( Ref& node, const RayQuery& q, const Limit& limit, Push&& push ) const
	{
		const uint32_t first = nodes[node].leftFirst;  // the children
		const bool aInner = nodes[first].triCount == 0, bInner = nodes[first + 1].triCount == 0;
		const uint32_t a = Choose( aInner, nodes[first].leftFirst, first ), b = Choose( bInner, nodes[first + 1].leftFirst, first );  // the pairs read
		const Ref slot[4] = { a, a + 1, b, b + 1 };
		__m128 lo[3], hi[3];
		NearFarAxes<OCT>( nodes + a, q, lo ), NearFarAxes<OCT>( nodes + b, q, hi );
		return EnterMask<SORTED>( lo, hi, aInner, bInner, slot, q, limit, node, push );
	}
#endif
};

// Vertex fetch for plain and indexed triangles.
struct TriangleFetch
{
	const bvhvec4slice& verts;
	const uint32_t* indices;
	TINYBVH_INLINE void Get( uint32_t prim, const float*& a, const float*& b, const float*& c ) const  // x, y, z each
	{
#ifndef NO_INDEXED_GEOMETRY
		if (indices)
		{
			a = VertexAt( verts, indices[prim * 3] ), b = VertexAt( verts, indices[prim * 3 + 1] ), c = VertexAt( verts, indices[prim * 3 + 2] );
			return;
		}
#endif
		a = VertexAt( verts, prim * 3 ), b = VertexAt( verts, prim * 3 + 1 ), c = VertexAt( verts, prim * 3 + 2 );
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
#ifndef NO_DOUBLE_PRECISION_SUPPORT
inline void StoreHit( RayEx& ray, uint32_t prim, double t, double u, double v )
{
	ray.hit.t = t, ray.hit.u = u, ray.hit.v = v, ray.hit.prim = prim, ray.hit.inst = ray.instIdx;
}
#endif

// Vertices of the triangle of primitive reference i: through the reference list and the user's
// vertices.
struct IndexedFetch
{
	TriangleFetch tri;
	const uint32_t* primIdx;
	template <class R> TINYBVH_INLINE void Get( uint32_t i, const R*& a, const R*& b, const R*& c ) const { tri.Get( primIdx[i], a, b, c ); }
};

// Closest hit and any hit of one ray through a Tree over the primitives of owner (a BVH or a
// BVH_Double: its idxCount and custom-geometry callbacks; fetch gives the vertices of a primitive
// reference as R*). What BVH, BVH_Double, MBVH and BVH_SoA over custom geometry share: they differ in Tree,
// fetch and R.
// Forced inline as TraverseTree is: a TLAS then enters a BVH BLAS without a call (callgrind: 0.9%
// fewer instructions per TLAS ray over BVH BLASes).
// KINDS: which primitives an instantiation traces. kEitherPrims reads the owner's kind at run time;
// kTrianglePrims and kCustomPrims serve callers that dispatched already, so that the per-octant
// copies of BVH compile no custom-geometry loop.
enum PrimKinds { kEitherPrims, kTrianglePrims, kCustomPrims };
template <PrimKinds KINDS = kEitherPrims, class Owner, class Fetch, class Tree, class RayT> TINYBVH_INLINE int32_t ClosestHit( const Owner& owner,
	const Fetch& fetch, const Tree& tree, RayT& ray )
{
	typedef decltype( ray.hit.t ) R;
	typename QueryFor<RayT>::type q;
	if (!tree.nodes || owner.idxCount == 0 || !SetupQuery( ray, q )) return 0;
	R tmax = ray.hit.t;
	bool found;
#ifndef NO_CUSTOM_GEOMETRY
	if (KINDS == kCustomPrims || ( KINDS == kEitherPrims && owner.customGetAABB ))
	{
		if (!owner.customIntersect) return 0;
		return TraverseTree<false>( tree, q, tmax, [&]( uint32_t ref, R& t ) {
			if (!owner.customIntersect( ray, tree.Prim( ref ) ) || !( ray.hit.t < t )) return false;
			t = ray.hit.t;
			return true;
		}, found );
	}
#endif
	if constexpr (KINDS == kCustomPrims)
	{
		(void)fetch;
		return 0;  // (not reached)
	}
	else
	{
		uint32_t bestRef = 0;
		R bu = 0, bv = 0;
		const int32_t steps = TraverseTree<false>( tree, q, tmax, [&]( uint32_t ref, R& t ) {
			const R *a, *b, *c;
			fetch.Get( ref, a, b, c );
			R u, v;
			if (!IntersectTriangleT( a, b, c, q, t, u, v )) return false;
			bestRef = ref, bu = u, bv = v;
			return true;
		}, found );
		if (found) StoreHit( ray, tree.Prim( bestRef ), tmax, bu, bv );
		return steps;
	}
}

template <PrimKinds KINDS = kEitherPrims, class Owner, class Fetch, class Tree, class RayT> TINYBVH_INLINE bool AnyHit( const Owner& owner,
	const Fetch& fetch, const Tree& tree, const RayT& ray )
{
	typedef decltype( ray.hit.t ) R;
	typename QueryFor<RayT>::type q;
	if (!tree.nodes || owner.idxCount == 0 || !SetupQuery( ray, q )) return false;
	R tmax = ray.hit.t;
	bool found;
#ifndef NO_CUSTOM_GEOMETRY
	if (KINDS == kCustomPrims || ( KINDS == kEitherPrims && owner.customGetAABB ))
	{
		if (!owner.customIsOccluded) return false;
		TraverseTree<true>( tree, q, tmax, [&]( uint32_t ref, R& ) { return owner.customIsOccluded( ray, tree.Prim( ref ) ); }, found );
		return found;
	}
#endif
	if constexpr (KINDS == kCustomPrims)
	{
		(void)fetch;
		return false;  // (not reached)
	}
	else
	{
		TraverseTree<true>( tree, q, tmax, [&]( uint32_t ref, R& t ) {
			const R *a, *b, *c;
			fetch.Get( ref, a, b, c );
			R tt = t, u, v;
			return IntersectTriangleT( a, b, c, q, tt, u, v );
		}, found );
		return found;
	}
}

} // namespace detail

// The member bvh answers for the primitive count and the custom-geometry callbacks (ConvertFrom
// copied them); the nodes and references are this tree's.
int32_t BVH_Verbose::Intersect( Ray& ray ) const
{
	return detail::ClosestHit( bvh, detail::IndexedFetch{ { verts, vertIdx }, primIdx }, detail::VerboseTree{ bvhNode, primIdx }, ray );
}

bool BVH_Verbose::IsOccluded( const Ray& ray ) const
{
	return detail::AnyHit( bvh, detail::IndexedFetch{ { verts, vertIdx }, primIdx }, detail::VerboseTree{ bvhNode, primIdx }, ray );
}

namespace detail {

// A tree whose root box the caller has already tested: the TLAS's root-bounds test of a BLAS
// (TraceBLAS). Testing it again would only cull (the box tests below it and the triangle tests
// decide every hit).
template <class Tree> struct EnteredTree : Tree
{
	explicit EnteredTree( const Tree& t ) : Tree( t ) {}
	template <class Q, class R> TINYBVH_INLINE bool Root( const Q&, R, typename Tree::Ref& r ) const { r = 0; return true; }
};

// BVH::Intersect / IsOccluded of a BVH that is no TLAS: triangles or custom geometry, per octant.
// ROOT_TESTED: entered from a TLAS, its root box already tested (EnterBLAS).
// Custom geometry takes one instantiation whose box tests read the octant at run time (kAnyOctant;
// a callback per primitive costs more than that), not one per octant: less code to compile.
template <bool ANY_HIT, bool ROOT_TESTED, class RayT> TINYBVH_INLINE int32_t TraceBVH( const BVH& bvh, RayT& ray )
{
	const IndexedFetch fetch{ { bvh.verts, bvh.vertIdx }, bvh.primIdx };
	auto trace = [&]( auto oct, auto kinds ) -> int32_t {
		typedef BVHTreeT<decltype( oct )::value> Plain;
		typedef std::conditional_t<ROOT_TESTED, EnteredTree<Plain>, Plain> Tree;
		const Tree tree( Plain{ { bvh.bvhNode, bvh.primIdx } } );
		constexpr PrimKinds K = decltype( kinds )::value;
		if constexpr (ANY_HIT) return (int32_t)AnyHit<K>( bvh, fetch, tree, ray );
		else return ClosestHit<K>( bvh, fetch, tree, ray );
	};
#ifndef NO_CUSTOM_GEOMETRY
	if (bvh.customGetAABB) return trace( std::integral_constant<uint32_t, kAnyOctant>(), std::integral_constant<PrimKinds, kCustomPrims>() );
#endif
	return WithOctant( ray, [&]( auto oct ) -> int32_t { return trace( oct, std::integral_constant<PrimKinds, kTrianglePrims>() ); } );
}

} // namespace detail

int32_t BVH::Intersect( Ray& ray ) const
{
	if (instList && isTLAS()) return detail::TLASIntersect( *this, tlasPairs, ray );  // [tlas]
	return detail::TraceBVH<false, false>( *this, ray );
}

bool BVH::IsOccluded( const Ray& ray ) const
{
	if (instList && isTLAS()) return detail::TLASIsOccluded( *this, tlasPairs, ray );  // [tlas]
	return detail::TraceBVH<true, false>( *this, ray ) != 0;
}

// ==== [trav.packet] ================================================================================
// BVH::Intersect256Rays: 256 rays with one origin traverse the BVH together, as a range
// [first, last) of active rays (Overbeck, Ramamoorthi, Mark 2008, "Large Ray Packets for Real-time
// Whitted Ray Tracing": a child's range starts at its first ray that hits it and ends after its
// last). A box the whole packet misses is skipped after one interval-arithmetic test (Boulos et al.
// 2006, "Geometric and Arithmetic Culling Methods for Entire Ray Packets"), else the rays are tested
// 8 at a time (AVX; one at a time without it). Same hits as 256 Intersect calls: every per-ray box
// test accepts at least what BoxEntry / PairEntries accept, and every hit is decided by the same
// watertight IntersectTriangle with the ray's own RayQuery; the 8-wide float test in front of it
// only skips rays that certainly miss a triangle (see PacketRejects). The triangle test's per-ray
// constants are made for a group of 8 when it first reaches a leaf. Invalid rays (NaN, zero
// direction) stay inactive and miss; a packet whose origins differ, custom geometry and a failed
// allocation take the single-ray path.

namespace detail {

struct alignas( 64 ) Packet256
{
	float rx[256], ry[256], rz[256], t[256];      // reciprocal directions; tmax (lowered by hits)
	float sx[256], sy[256], sz[256];              // the watertight test's shear constants ...
	uint8_t kx[256], ky[256], kz[256];            // ... and axes (PacketGroupSetup)
	float u[256], v[256];
	uint32_t ref[256];                            // reference of the closest hit so far
	uint8_t hit[256], valid[256];
	uint8_t ready[32];                            // group of 8: its shear constants and axes are set
	uint8_t uniformK[32];                         // group of 8 shares kx, ky, kz
	const Ray* rays;
	float ox, oy, oz;
	float rmin[3], rmax[3];                       // bounds of rD over the packet (interval test)
	bool interval;                                // all rD finite: the interval test is valid
};

// Exit widening of the packet's box test: accepts everything BoxEntry (1.0000004 after the product)
// and PairEntries (1.0000006 on rD before it) accept, with a rounding error to spare.
static const float kPacketWiden = 1.000001f;

// Interval arithmetic over the packet: every ray's entry is at least the largest lower bound of
// the per-axis entries, every exit at most the smallest upper bound of the exits; products of one
// float with the extreme rD are exact bounds because rounding is monotonic.
inline bool IntervalMissesBox( const float o[3], const float rmin[3], const float rmax[3], const float* b )
{
	float lo = 0, hi = kMiss;
	for (int a = 0; a < 3; a++)
	{
		const float d0 = b[a] - o[a], d1 = b[a + 4] - o[a];
		const float p0 = d0 * rmin[a], p1 = d0 * rmax[a], p2 = d1 * rmin[a], p3 = d1 * rmax[a];
		const float entry = std::min( std::min( p0, p1 ), std::min( p2, p3 ) );  // lower bound of min(t0, t1)
		const float exit = std::max( std::max( p0, p1 ), std::max( p2, p3 ) );   // upper bound of max(t0, t1)
		lo = std::max( lo, entry ), hi = std::min( hi, exit );
	}
	return lo > hi * kPacketWiden;
}
inline bool PacketMissesBox( const Packet256& P, const float* b )
{
	const float o[3] = { P.ox, P.oy, P.oz };
	return P.interval && IntervalMissesBox( o, P.rmin, P.rmax, b );
}

// Which of the 8 rays g .. g + 7 hit box b ([min xyz, -, max xyz]) with entry <= their tmax.
inline uint32_t PacketBoxMask( const Packet256& P, uint32_t g, const float* b )
{
#if TINYBVH_SSE && defined( __AVX__ )
	const __m256 r[3] = { _mm256_load_ps( P.rx + g ), _mm256_load_ps( P.ry + g ), _mm256_load_ps( P.rz + g ) };
	const float o[3] = { P.ox, P.oy, P.oz };
	__m256 tn = _mm256_setzero_ps(), tf = _mm256_set1_ps( kMiss );
	for (int a = 0; a < 3; a++)
	{
		// The sign bit of rD picks the near plane per lane, as BoxEntry does; NaNs are dropped by
		// max/min (they return the second operand).
		const __m256 lo = _mm256_set1_ps( b[a] ), hi = _mm256_set1_ps( b[a + 4] ), oa = _mm256_set1_ps( o[a] );
		const __m256 nearPlane = _mm256_blendv_ps( lo, hi, r[a] ), farPlane = _mm256_blendv_ps( hi, lo, r[a] );
		tn = _mm256_max_ps( _mm256_mul_ps( _mm256_sub_ps( nearPlane, oa ), r[a] ), tn );
		tf = _mm256_min_ps( _mm256_mul_ps( _mm256_sub_ps( farPlane, oa ), r[a] ), tf );
	}
	tf = _mm256_mul_ps( tf, _mm256_set1_ps( kPacketWiden ) );
	const __m256 ok = _mm256_and_ps( _mm256_cmp_ps( tn, tf, _CMP_LE_OQ ), _mm256_cmp_ps( tn, _mm256_load_ps( P.t + g ), _CMP_LE_OQ ) );
	return (uint32_t)_mm256_movemask_ps( ok );
#else
	const float o[3] = { P.ox, P.oy, P.oz };
	const float* r[3] = { P.rx + g, P.ry + g, P.rz + g };
	uint32_t mask = 0;
	for (uint32_t l = 0; l < 8; l++)
	{
		float tn = 0, tf = kMiss;
		for (int a = 0; a < 3; a++)
		{
			const bool neg = std::signbit( r[a][l] );
			const float n = ( ( neg ? b[a + 4] : b[a] ) - o[a] ) * r[a][l], f = ( ( neg ? b[a] : b[a + 4] ) - o[a] ) * r[a][l];
			tn = n > tn ? n : tn, tf = f < tf ? f : tf;
		}
		if (tn <= tf * kPacketWiden && tn <= P.t[g + l]) mask |= 1u << l;
	}
	return mask;
#endif
}

// Over the 256 rays at r: do all share r[0].O (same)? Are every O, D and rD finite (finite)? The
// bounds of rD per axis (rmin, rmax; for the interval test). No early exit: one pass of loads.
inline void PacketPrepass( const Ray* r, bool& same, bool& finite, float rmin[3], float rmax[3] )
{
#if TINYBVH_SSE
	// Lane 3 of each load is the word after the vector (see SetupQuery); it is read and ignored.
	const __m128 o = _mm_loadu_ps( &r[0].O.x );
	__m128 lo = _mm_set1_ps( kMiss ), hi = _mm_set1_ps( -kMiss ), differ = _mm_setzero_ps();
	__m128i bad = _mm_setzero_si128();
	for (uint32_t i = 0; i < 256; i++)
	{
		const __m128 O = _mm_loadu_ps( &r[i].O.x ), D = _mm_loadu_ps( &r[i].D.x ), rD = _mm_loadu_ps( &r[i].rD.x );
		differ = _mm_or_ps( differ, _mm_cmpneq_ps( O, o ) );  // (NaN origins differ: the single-ray path)
		lo = _mm_min_ps( lo, rD ), hi = _mm_max_ps( hi, rD );
		bad = _mm_or_si128( bad, _mm_or_si128( NonFiniteSSE( _mm_castps_si128( D ) ), NonFiniteSSE( _mm_castps_si128( rD ) ) ) );
	}
	same = ( _mm_movemask_ps( differ ) & 7 ) == 0, finite = ( _mm_movemask_ps( _mm_castsi128_ps( bad ) ) & 7 ) == 0 && Finite3( r[0].O );
	float l[4], h[4];
	_mm_storeu_ps( l, lo ), _mm_storeu_ps( h, hi );
	for (int a = 0; a < 3; a++) rmin[a] = l[a], rmax[a] = h[a];
#else
	uint32_t equal = 1, fin = Finite3( r[0].O ) ? 1 : 0;
	for (int a = 0; a < 3; a++) rmin[a] = kMiss, rmax[a] = -kMiss;
	for (uint32_t i = 0; i < 256; i++)
	{
		equal &= ( r[i].O.x == r[0].O.x ) & ( r[i].O.y == r[0].O.y ) & ( r[i].O.z == r[0].O.z );
		for (int a = 0; a < 3; a++)
		{
			const float rd = Axis( r[i].rD, a ), d = Axis( r[i].D, a );
			rmin[a] = std::min( rmin[a], rd ), rmax[a] = std::max( rmax[a], rd );
			fin &= ( std::fabs( rd ) <= std::numeric_limits<float>::max() ) & ( std::fabs( d ) <= std::numeric_limits<float>::max() );
		}
	}
	same = equal != 0, finite = fin != 0;
#endif
}

// Bits of lanes g + l (l < 8) with first <= g + l < last.
inline uint32_t PacketLanes( uint32_t g, uint32_t first, uint32_t last )
{
	const uint32_t lo = first > g ? std::min( first - g, 8u ) : 0, hi = last > g ? std::min( last - g, 8u ) : 0;
	return ( ( 1u << hi ) - 1 ) & ~( ( 1u << lo ) - 1 );
}

// Narrows [first, last) to the rays that hit box b; false if none does.
inline bool PacketRange( const Packet256& P, const float* b, uint32_t& first, uint32_t& last )
{
	if (PacketMissesBox( P, b )) return false;
	uint32_t f = 256, g = first & ~7u;
	for (; g < last; g += 8)
	{
		const uint32_t m = PacketBoxMask( P, g, b ) & PacketLanes( g, first, last );
		if (m) { f = g + LowestBit( m ); break; }
	}
	if (f == 256) return false;
	for (g = ( last - 1 ) & ~7u;; g -= 8)  // ends: ray f hits
	{
		const uint32_t m = PacketBoxMask( P, g, b ) & PacketLanes( g, f, last );
		if (m) { last = g + HighestBit( m ) + 1; break; }
	}
	first = f;
	return true;
}

// The triangle test's constants of the 8 rays from g, made when the group first reaches a leaf (a
// ray that only crosses interior boxes never needs them): FillTriangleQueryT's axes and shear,
// whether the 8 share their axes (PacketRejects needs that), and zeros for a ray that must miss.
inline void PacketGroupSetup( Packet256& P, uint32_t g )
{
	for (uint32_t i = g; i < g + 8; i++)
	{
		RayQueryT<float> q{};
		if (P.valid[i]) FillTriangleQueryT( P.rays[i].O, P.rays[i].D, P.rays[i].rD, q );
		P.kx[i] = (uint8_t)q.kx, P.ky[i] = (uint8_t)q.ky, P.kz[i] = (uint8_t)q.kz, P.sx[i] = q.sx, P.sy[i] = q.sy, P.sz[i] = q.sz;
	}
	bool same = P.valid[g] != 0;  // (an invalid ray is never tested against a triangle)
	for (uint32_t i = g + 1; i < g + 8; i++) same = same && P.kx[i] == P.kx[g] && P.ky[i] == P.ky[g];
	P.uniformK[g >> 3] = same ? 1 : 0, P.ready[g >> 3] = 1;  // (kx, ky fix kz)
}

// Ray i's query as FillTriangleQueryT makes it (the fields IntersectTriangleT reads; the others
// stay zero): its axes and shear, and the packet's one origin permuted.
TINYBVH_INLINE RayQueryT<float> PacketQuery( const Packet256& P, uint32_t i )
{
	const float o[3] = { P.ox, P.oy, P.oz };
	RayQueryT<float> q{};
	q.kx = P.kx[i], q.ky = P.ky[i], q.kz = P.kz[i], q.sx = P.sx[i], q.sy = P.sy[i], q.sz = P.sz[i];
	q.okx = o[q.kx], q.oky = o[q.ky], q.okz = o[q.kz];
	return q;
}

// Lanes of group g that certainly miss triangle (v0, v1, v2): the watertight test's edge functions
// in float, 8 rays at once, rejected only where two of them have opposite signs by a margin above
// every difference from IntersectTriangle's values, so that it would reject these rays too. Per
// vertex i, M = |dx| + |dy| + (|sx| + |sy|) |dz| bounds the unprojected terms and A = |X| + |Y| the
// projected ones. The sheared X, Y here and there differ by at most 2^-22 M (a multiply-add may be
// fused in one and not the other), and the float products here add 2^-23 of A1 A2, so edge
// function U (vertices 1, 2) differs by at most 2^-22 (M1 A2 + M2 A1 + A1 A2). The margin is 1e-6
// (about 4x that) of this sum, plus 1e-30 for denormal products, whose error is absolute. The old
// margin, 1e-5 M1 M2, grew with the distance to the triangle instead of its projected size and let
// through most rays near small distant triangles. Needs the 8 rays to share kx, ky, kz. NaN or
// overflow compares false: such lanes are not rejected.
inline uint32_t PacketRejects( const Packet256& P, uint32_t g, const float* v0, const float* v1, const float* v2 )
{
#if TINYBVH_SSE && defined( __AVX__ )
	const uint32_t kx = P.kx[g], ky = P.ky[g], kz = P.kz[g];  // shared by the 8 rays
	const float o[3] = { P.ox, P.oy, P.oz };
	const __m256 sx = _mm256_load_ps( P.sx + g ), sy = _mm256_load_ps( P.sy + g );
	const __m256 asx = _mm256_andnot_ps( _mm256_set1_ps( -0.0f ), sx ), asy = _mm256_andnot_ps( _mm256_set1_ps( -0.0f ), sy );
	const __m256 absMask = _mm256_castsi256_ps( _mm256_set1_epi32( 0x7fffffff ) );
	__m256 X[3], Y[3], M[3], A[3];
	const float* v[3] = { v0, v1, v2 };
	for (int i = 0; i < 3; i++)
	{
		const float dz = v[i][kz] - o[kz], dx = v[i][kx] - o[kx], dy = v[i][ky] - o[ky];
		const __m256 z = _mm256_set1_ps( dz );
		X[i] = _mm256_sub_ps( _mm256_set1_ps( dx ), _mm256_mul_ps( sx, z ) );
		Y[i] = _mm256_sub_ps( _mm256_set1_ps( dy ), _mm256_mul_ps( sy, z ) );
		M[i] = _mm256_add_ps( _mm256_set1_ps( std::fabs( dx ) + std::fabs( dy ) ), _mm256_mul_ps( _mm256_add_ps( asx, asy ), _mm256_set1_ps( std::fabs( dz ) ) ) );
		A[i] = _mm256_add_ps( _mm256_and_ps( X[i], absMask ), _mm256_and_ps( Y[i], absMask ) );
	}
	const __m256 k = _mm256_set1_ps( 1e-6f ), floor = _mm256_set1_ps( 1e-30f );
	auto margin = [&]( int i, int j ) {
		const __m256 sum = _mm256_add_ps( _mm256_add_ps( _mm256_mul_ps( M[i], A[j] ), _mm256_mul_ps( M[j], A[i] ) ), _mm256_mul_ps( A[i], A[j] ) );
		return _mm256_add_ps( _mm256_mul_ps( k, sum ), floor );
	};
	const __m256 U = _mm256_sub_ps( _mm256_mul_ps( X[2], Y[1] ), _mm256_mul_ps( Y[2], X[1] ) ), mU = margin( 1, 2 );
	const __m256 V = _mm256_sub_ps( _mm256_mul_ps( X[0], Y[2] ), _mm256_mul_ps( Y[0], X[2] ) ), mV = margin( 0, 2 );
	const __m256 W = _mm256_sub_ps( _mm256_mul_ps( X[1], Y[0] ), _mm256_mul_ps( Y[1], X[0] ) ), mW = margin( 0, 1 );
	const __m256 zero = _mm256_setzero_ps();
	const __m256 neg = _mm256_or_ps( _mm256_or_ps( _mm256_cmp_ps( _mm256_add_ps( U, mU ), zero, _CMP_LT_OQ ),
		_mm256_cmp_ps( _mm256_add_ps( V, mV ), zero, _CMP_LT_OQ ) ), _mm256_cmp_ps( _mm256_add_ps( W, mW ), zero, _CMP_LT_OQ ) );
	const __m256 pos = _mm256_or_ps( _mm256_or_ps( _mm256_cmp_ps( _mm256_sub_ps( U, mU ), zero, _CMP_GT_OQ ),
		_mm256_cmp_ps( _mm256_sub_ps( V, mV ), zero, _CMP_GT_OQ ) ), _mm256_cmp_ps( _mm256_sub_ps( W, mW ), zero, _CMP_GT_OQ ) );
	return (uint32_t)_mm256_movemask_ps( _mm256_and_ps( neg, pos ) );
#else
	(void)P, (void)g, (void)v0, (void)v1, (void)v2;
	return 0;  // no prefilter: every lane takes the exact test
#endif
}

inline void PacketLeaf( const BVH& bvh, const TriangleFetch& fetch, Packet256& P, const BVH::BVHNode& leaf, uint32_t first, uint32_t last )
{
	for (uint32_t g = first & ~7u; g < last; g += 8)
	{
		const uint32_t lanes = PacketBoxMask( P, g, &leaf.aabbMin.x ) & PacketLanes( g, first, last );
		if (!lanes) continue;
		if (!P.ready[g >> 3]) PacketGroupSetup( P, g );
		for (uint32_t j = 0; j < leaf.triCount; j++)
		{
			const uint32_t ref = leaf.leftFirst + j;
			const float *a, *b, *c;
			fetch.Get( bvh.primIdx[ref], a, b, c );
			uint32_t m = lanes & ~( P.uniformK[g >> 3] ? PacketRejects( P, g, a, b, c ) : 0u );
			for (; m; m &= m - 1)
			{
				const uint32_t i = g + LowestBit( m );
				float u, v;
				if (IntersectTriangleT( a, b, c, PacketQuery( P, i ), P.t[i], u, v )) P.u[i] = u, P.v[i] = v, P.ref[i] = ref, P.hit[i] = 1;
			}
		}
	}
}

} // namespace detail

void BVH::Intersect256Rays( Ray* first ) const
{
	if (!first) return;
	bool coherent = bvhNode && idxCount > 0 && !customGetAABB, finite = false;
	const float o[3] = { first[0].O.x, first[0].O.y, first[0].O.z };
	float rmin[3], rmax[3];
	if (coherent)
	{
		detail::PacketPrepass( first, coherent, finite, rmin, rmax );
		// A packet that misses the root box as a whole is done before any per-ray setup.
		if (coherent && finite && detail::IntervalMissesBox( o, rmin, rmax, &bvhNode[0].aabbMin.x )) return;
	}
	// The packet state is about 11 KB: from the context rather than the caller's stack.
	detail::Packet256* heap = coherent ? (detail::Packet256*)context.malloc( sizeof( detail::Packet256 ), context.userdata ) : nullptr;
	if (!heap)  // different origins, custom geometry, an empty tree or no memory: one ray at a time
	{
		for (uint32_t i = 0; i < 256; i++) Intersect( first[i] );
		return;
	}
	detail::Packet256& P = *heap;
	// setup; a ray that must miss (NaN, zero direction) stays inactive: tmax -1 fails every box test
	// (The interval test uses the bounds above; a ray that stays inactive only widens them.)
	P.ox = o[0], P.oy = o[1], P.oz = o[2], P.interval = finite, P.rays = first;
	for (int a = 0; a < 3; a++) P.rmin[a] = rmin[a], P.rmax[a] = rmax[a];
	for (uint32_t i = 0; i < 256; i++)
	{
		const Ray& r = first[i];
		// finite: every O, D and rD is finite, so ValidRay only asks for a nonzero D
		P.hit[i] = 0, P.valid[i] = ( finite ? !( r.D.x == 0 && r.D.y == 0 && r.D.z == 0 ) : detail::ValidRay( r.O, r.D ) ) ? 1 : 0;
		if (P.valid[i]) P.rx[i] = r.rD.x, P.ry[i] = r.rD.y, P.rz[i] = r.rD.z, P.t[i] = r.hit.t;
		else P.rx[i] = P.ry[i] = P.rz[i] = 1, P.t[i] = -1;
	}
	memset( P.ready, 0, sizeof( P.ready ) );
	// traverse: nearer child first by the sign of ray 0 on the axis that separates the children most
	const detail::TriangleFetch fetch{ verts, vertIdx };
	struct Entry { uint32_t node, first, last; } stack[TINYBVH_MAX_DEPTH + 1];
	uint32_t sp = 0, node = 0, lo = 0, hi = 256;
	bool active = detail::PacketRange( P, &bvhNode[0].aabbMin.x, lo, hi );
	while (active)
	{
		const BVHNode& n = bvhNode[node];
		if (n.isLeaf()) detail::PacketLeaf( *this, fetch, P, n, lo, hi );
		else
		{
			const BVHNode &c1 = bvhNode[n.leftFirst], &c2 = bvhNode[n.leftFirst + 1];
			const bvhvec3 d = ( c2.aabbMin + c2.aabbMax ) - ( c1.aabbMin + c1.aabbMax );
			const int axis = std::fabs( d.x ) > std::fabs( d.y ) ? ( std::fabs( d.x ) > std::fabs( d.z ) ? 0 : 2 ) : ( std::fabs( d.y ) > std::fabs( d.z ) ? 1 : 2 );
			const float dir = axis == 0 ? first[0].D.x : axis == 1 ? first[0].D.y : first[0].D.z;
			const uint32_t nearIdx = ( ( axis == 0 ? d.x : axis == 1 ? d.y : d.z ) >= 0 ) == ( dir >= 0 ) ? n.leftFirst : n.leftFirst + 1;
			const uint32_t farIdx = nearIdx ^ 1;  // siblings sit at an even index and the next odd one
			uint32_t nf = lo, nl = hi, ff = lo, fl = hi;
			const bool hitNear = detail::PacketRange( P, &bvhNode[nearIdx].aabbMin.x, nf, nl );
			const bool hitFar = detail::PacketRange( P, &bvhNode[farIdx].aabbMin.x, ff, fl );
			if (hitFar && hitNear) stack[sp++] = { farIdx, ff, fl };
			if (hitNear) { node = nearIdx, lo = nf, hi = nl; continue; }
			if (hitFar) { node = farIdx, lo = ff, hi = fl; continue; }
		}
		if (sp == 0) break;  // pop
		sp--, node = stack[sp].node, lo = stack[sp].first, hi = stack[sp].last;
	}
	for (uint32_t i = 0; i < 256; i++) if (P.hit[i]) detail::StoreHit( first[i], primIdx[P.ref[i]], P.t[i], P.u[i], P.v[i] );
	context.free( heap, context.userdata );
}

// ==== [trav.double] ================================================================================
// BVH_Double: its build (here, beside the traversal it serves; see the class for the method) and
// traversal, which is TraverseTree / ClosestHit / AnyHit instantiated in double.

#ifndef NO_DOUBLE_PRECISION_SUPPORT
namespace detail {

inline bool UsableDouble( const bvhdbl3& v )
{
	return v.x >= -1e300 && v.x <= 1e300 && v.y >= -1e300 && v.y <= 1e300 && v.z >= -1e300 && v.z <= 1e300;  // NaN fails
}
// d rounded to a float that is <= d (down) or >= d (up), clamped to +-1e37 (the builder's range).
inline float RoundOut( double d, bool up )
{
	if (d > 1e37) return 1e37f;
	if (d < -1e37) return -1e37f;
	float f = (float)d;
	if (up && (double)f < d) f = std::nextafter( f, 1e38f );
	if (!up && (double)f > d) f = std::nextafter( f, -1e38f );
	return f;
}

struct DoubleFetch
{
	const bvhdbl3* verts;
	const uint32_t* primIdx;
	TINYBVH_INLINE void Get( uint32_t i, const double*& a, const double*& b, const double*& c ) const
	{
		const size_t p = (size_t)primIdx[i] * 3;
		a = &verts[p].x, b = &verts[p + 1].x, c = &verts[p + 2].x;
	}
};
typedef BinaryTree<BVH_Double::BVHNode, double, RayQueryT<double>> DoubleTree;

} // namespace detail

void BVH_Double::Release()
{
	Free( bvhNode ), Free( primIdx );
	bvhNode = nullptr, primIdx = nullptr, usedNodes = idxCount = triCount = 0;
}

BVH_Double::~BVH_Double() { Release(); }

bool BVH_Double::Build( const bvhdbl3* vertices, uint32_t primCount )
{
	verts = vertices, customGetAABB = nullptr;
	return BuildFrom( vertices ? primCount : 0 );
}

#ifndef NO_CUSTOM_GEOMETRY
bool BVH_Double::Build( void ( *getAABB )( const unsigned, bvhdbl3&, bvhdbl3& ), uint32_t primCount )
{
	verts = nullptr, customGetAABB = getAABB;
	return BuildFrom( getAABB ? primCount : 0 );
}
#endif

bool BVH_Double::BuildFrom( uint32_t primCount, bool instances )
{
	Release();
	lastError[0] = 0;
	const bvhdbl3 empty( 1e300, 1e300, 1e300 ), inverted( -1e300, -1e300, -1e300 );
	aabbMinEx = empty, aabbMaxEx = inverted;
	if (primCount > 0x7fffffffu) { Fail( "BVH_Double::Build: more than 2^31 - 1 primitives" ); return false; }
	triCount = primCount;
	// Exact double boxes of the primitives; unusable ones get an inverted box.
	bvhdbl3* box = (bvhdbl3*)Allocate( ( 2 * (size_t)primCount + 1 ) * sizeof( bvhdbl3 ) );
	bvhvec4* fbox = (bvhvec4*)Allocate( ( 3 * (size_t)primCount + 1 ) * sizeof( bvhvec4 ) );
	bvhNode = (BVHNode*)Allocate( sizeof( BVHNode ) );
	if (!box || !fbox || !bvhNode) { Free( box ), Free( fbox ), Release(); return false; }
	bvhdbl3 lo = empty, hi = inverted;
	for (uint32_t i = 0; i < primCount; i++)
	{
		bvhdbl3 bmin, bmax;
		bool ok;
		if (customGetAABB)
		{
			customGetAABB( i, bmin, bmax );
			ok = detail::UsableDouble( bmin ) && detail::UsableDouble( bmax ) && bmin.x <= bmax.x && bmin.y <= bmax.y && bmin.z <= bmax.z;
		}
		else
		{
			const bvhdbl3 &a = verts[i * 3], &b = verts[i * 3 + 1], &c = verts[i * 3 + 2];
			ok = detail::UsableDouble( a ) && detail::UsableDouble( b ) && detail::UsableDouble( c );
			bmin = bvhdbl3( std::min( std::min( a.x, b.x ), c.x ), std::min( std::min( a.y, b.y ), c.y ), std::min( std::min( a.z, b.z ), c.z ) );
			bmax = bvhdbl3( std::max( std::max( a.x, b.x ), c.x ), std::max( std::max( a.y, b.y ), c.y ), std::max( std::max( a.z, b.z ), c.z ) );
		}
		if (!ok) { box[2 * i] = empty, box[2 * i + 1] = inverted; continue; }
		box[2 * i] = bmin, box[2 * i + 1] = bmax;
		lo = bvhdbl3( std::min( lo.x, bmin.x ), std::min( lo.y, bmin.y ), std::min( lo.z, bmin.z ) );
		hi = bvhdbl3( std::max( hi.x, bmax.x ), std::max( hi.y, bmax.y ), std::max( hi.z, bmax.z ) );
	}
	// Float boxes relative to the centre, rounded outwards: the float build sees the scene at its own
	// scale, wherever it is. Each box goes to the builder as the triangle (min, max, max), whose box
	// it is; a NaN vertex keeps an unusable primitive out of the tree.
	const bool any = lo.x <= hi.x;
	const bvhdbl3 centre( any ? ( lo.x + hi.x ) * 0.5 : 0, any ? ( lo.y + hi.y ) * 0.5 : 0, any ? ( lo.z + hi.z ) * 0.5 : 0 );
	const float nan = std::numeric_limits<float>::quiet_NaN();
	for (uint32_t i = 0; i < primCount; i++)
	{
		const bvhdbl3 &bmin = box[2 * i], &bmax = box[2 * i + 1];
		bvhvec4* tri = fbox + 3 * (size_t)i;
		if (!( bmin.x <= bmax.x )) { tri[0] = tri[1] = tri[2] = bvhvec4( nan, nan, nan, 0 ); continue; }
		tri[0] = bvhvec4( detail::RoundOut( bmin.x - centre.x, false ), detail::RoundOut( bmin.y - centre.y, false ),
			detail::RoundOut( bmin.z - centre.z, false ), 0 );
		tri[1] = tri[2] = bvhvec4( detail::RoundOut( bmax.x - centre.x, true ), detail::RoundOut( bmax.y - centre.y, true ),
			detail::RoundOut( bmax.z - centre.z, true ), 0 );
	}
	BVH topology( context );
	topology.buildThreads = buildThreads, topology.c_trav = c_trav, topology.c_int = instances ? detail::InstanceCost( c_trav, c_int ) : c_int;
	topology.Build( bvhvec4slice( fbox, 3 * primCount ) );
	Free( fbox );
	if (topology.LastError()[0]) { Fail( topology.LastError() ); Free( box ); Release(); return false; }
	// Copy the topology; then every box bottom-up in double (children always follow their parent).
	const uint32_t nodes = topology.usedNodes > 0 ? topology.usedNodes : 1;
	Free( bvhNode );
	bvhNode = (BVHNode*)Allocate( (size_t)nodes * sizeof( BVHNode ) );
	primIdx = (uint32_t*)Allocate( ( (size_t)topology.idxCount + 1 ) * sizeof( uint32_t ) );
	if (!bvhNode || !primIdx) { Free( box ); Release(); return false; }
	memcpy( primIdx, topology.primIdx, (size_t)topology.idxCount * sizeof( uint32_t ) );
	for (uint32_t i = nodes; i-- > 0;)
	{
		const BVH::BVHNode& src = topology.bvhNode[i];
		BVHNode& n = bvhNode[i];
		n.leftFirst = src.leftFirst, n.triCount = src.triCount;
		n.aabbMin = empty, n.aabbMax = inverted;
		if (i == 1 || topology.idxCount == 0) { n.leftFirst = n.triCount = 0; continue; }  // unused slot / empty tree
		auto grow = [&n]( const bvhdbl3& a, const bvhdbl3& b ) {
			n.aabbMin = bvhdbl3( std::min( n.aabbMin.x, a.x ), std::min( n.aabbMin.y, a.y ), std::min( n.aabbMin.z, a.z ) );
			n.aabbMax = bvhdbl3( std::max( n.aabbMax.x, b.x ), std::max( n.aabbMax.y, b.y ), std::max( n.aabbMax.z, b.z ) );
		};
		if (src.isLeaf()) for (uint32_t j = 0; j < src.triCount; j++) grow( box[2 * (size_t)primIdx[src.leftFirst + j]], box[2 * (size_t)primIdx[src.leftFirst + j] + 1] );
		else for (uint32_t c = 0; c < 2; c++) grow( bvhNode[src.leftFirst + c].aabbMin, bvhNode[src.leftFirst + c].aabbMax );
	}
	Free( box );
	usedNodes = nodes, idxCount = topology.idxCount;
	if (idxCount > 0) aabbMinEx = bvhNode[0].aabbMin, aabbMaxEx = bvhNode[0].aabbMax;
	return true;
}

int32_t BVH_Double::Intersect( RayEx& ray ) const
{
	if (instList && isTLAS()) return detail::TLASIntersect( *this, ray );  // [tlas]
	return detail::ClosestHit( *this, detail::DoubleFetch{ verts, primIdx }, detail::DoubleTree{ bvhNode, primIdx }, ray );
}

bool BVH_Double::IsOccluded( const RayEx& ray ) const
{
	if (instList && isTLAS()) return detail::TLASIsOccluded( *this, ray );  // [tlas]
	return detail::AnyHit( *this, detail::DoubleFetch{ verts, primIdx }, detail::DoubleTree{ bvhNode, primIdx }, ray );
}

bool BVH_Double::Validate( std::string* reason ) const
{
	auto fail = [&]( const char* text ) { if (reason) *reason = text; return false; };
	if (idxCount == 0) return true;
	if (!bvhNode || !primIdx || idxCount > triCount) return fail( "no nodes or indices, or more references than primitives" );
	uint8_t* seen = (uint8_t*)context.malloc( (size_t)triCount + 1, context.userdata );
	if (!seen) return fail( "out of memory while validating" );
	memset( seen, 0, (size_t)triCount + 1 );
	struct Release { const BVHContext& c; uint8_t* p; ~Release() { c.free( p, c.userdata ); } } release{ context, seen };
	struct Item { uint32_t node, depth; } stack[TINYBVH_MAX_DEPTH + 2];
	uint32_t sp = 0, refs = 0;
	stack[sp++] = { 0, 0 };
	auto inside = []( const bvhdbl3& lo, const bvhdbl3& hi, const BVHNode& n ) {
		return lo.x >= n.aabbMin.x && lo.y >= n.aabbMin.y && lo.z >= n.aabbMin.z && hi.x <= n.aabbMax.x && hi.y <= n.aabbMax.y && hi.z <= n.aabbMax.z;
	};
	while (sp > 0)
	{
		const Item it = stack[--sp];
		if (it.node >= usedNodes) return fail( "child index out of range" );
		const BVHNode& n = bvhNode[it.node];
		if (n.isLeaf())
		{
			if (n.leftFirst + n.triCount > idxCount) return fail( "leaf indexes past idxCount" );
			for (uint64_t j = 0; j < n.triCount; j++)
			{
				const uint32_t p = primIdx[n.leftFirst + j];
				if (p >= triCount || seen[p]++) return fail( "primitive out of range or referenced twice" );
				refs++;
				bvhdbl3 lo, hi;
				if (isTLAS()) lo = instList[p].aabbMin, hi = instList[p].aabbMax;  // (InstanceBoxEx only answers during a build)
				else if (customGetAABB) customGetAABB( p, lo, hi );
				else
				{
					const bvhdbl3 &a = verts[p * 3], &b = verts[p * 3 + 1], &c = verts[p * 3 + 2];
					lo = bvhdbl3( std::min( std::min( a.x, b.x ), c.x ), std::min( std::min( a.y, b.y ), c.y ), std::min( std::min( a.z, b.z ), c.z ) );
					hi = bvhdbl3( std::max( std::max( a.x, b.x ), c.x ), std::max( std::max( a.y, b.y ), c.y ), std::max( std::max( a.z, b.z ), c.z ) );
				}
				if (!inside( lo, hi, n )) return fail( "leaf does not contain its primitive" );
			}
			continue;
		}
		if (it.depth >= TINYBVH_MAX_DEPTH || n.leftFirst < 2 || n.leftFirst + 1 >= usedNodes) return fail( "too deep, or children out of range" );
		for (uint32_t c = 0; c < 2; c++)
		{
			const BVHNode& ch = bvhNode[n.leftFirst + c];
			if (!inside( ch.aabbMin, ch.aabbMax, n )) return fail( "child sticks out of its parent" );
			stack[sp++] = { (uint32_t)n.leftFirst + c, it.depth + 1 };
		}
	}
	return refs == idxCount ? true : fail( "reference count differs from idxCount" );
}
#endif

// ==== [trav.wide] ==================================================================================

namespace detail {

// MBVH: the reference wide traversal, TraverseTree over a wide Tree, with the BVH's box and
// triangle tests and its custom-geometry callbacks (ClosestHit / AnyHit), so the hits are those of
// BVH::Intersect. A Ref is a node index. An MBVHNode starts with the layout of a BVHNode.
template <int M> struct MBVHTree
{
	typedef typename MBVH<M>::MBVHNode Node;
	static_assert( offsetof( Node, aabbMin ) == offsetof( BVH::BVHNode, aabbMin ) && offsetof( Node, aabbMax ) == offsetof( BVH::BVHNode, aabbMax ), "MBVHNode must start like BVHNode" );
	static constexpr uint32_t Width = M;
	const Node* nodes;
	const uint32_t* primIdx;
	typedef uint32_t Ref;
	TINYBVH_INLINE bool Root( const RayQuery& q, float tmax, Ref& r ) const { r = 0; return BoxEntryT( &nodes[0].aabbMin.x, q, tmax ) != kMiss; }
	TINYBVH_INLINE bool Leaf( Ref r, uint32_t& first, uint32_t& count ) const { first = nodes[r].firstTri, count = nodes[r].triCount; return count > 0; }
	TINYBVH_INLINE uint32_t Prim( uint32_t i ) const { return primIdx[i]; }
	template <class Push> TINYBVH_INLINE void Children( Ref r, const RayQuery& q, float tmax, Push&& push ) const
	{
		const Node& n = nodes[r];
		for (uint32_t i = 0; i < n.childCount; i++)
		{
			const float d = BoxEntryT( &nodes[n.child[i]].aabbMin.x, q, tmax );
			if (d != kMiss) push( n.child[i], d );
		}
	}
};

} // namespace detail

template <int M> int32_t MBVH<M>::Intersect( Ray& ray ) const
{
	if (!mbvhNode || usedNodes == 0) return 0;
	return detail::ClosestHit( bvh, detail::IndexedFetch{ { bvh.verts, bvh.vertIdx }, bvh.primIdx }, detail::MBVHTree<M>{ mbvhNode, bvh.primIdx }, ray );
}

template <int M> bool MBVH<M>::IsOccluded( const Ray& ray ) const
{
	if (!mbvhNode || usedNodes == 0) return false;
	return detail::AnyHit( bvh, detail::IndexedFetch{ { bvh.verts, bvh.vertIdx }, bvh.primIdx }, detail::MBVHTree<M>{ mbvhNode, bvh.primIdx }, ray );
}

template class MBVH<4>;
template class MBVH<8>;

namespace detail {

// W floats for the wide layouts: SSE for 4, AVX for 8 where compiled in; plain C++ otherwise, with
// the same NaN behaviour (Max/Min return b when a comparison with a fails, as _mm_max_ps does).
// Mask functions return one bit per lane.
// Keeps the compiler from fusing the multiply that produced x into a following add or subtract
// (GCC and clang contract vector arithmetic too); no instruction.
#if defined( __GNUC__ ) || defined( __clang__ )
#define TINYBVH_UNFUSED( x ) __asm__( "" : "+x"( x ) )
#else
#define TINYBVH_UNFUSED( x ) (void)( x )  // MSVC does not contract intrinsics
#endif
template <int W> struct WideOps
{
	struct V { float v[W]; };
	static V Load( const float* p ) { V r; for (int i = 0; i < W; i++) r.v[i] = p[i]; return r; }
	static V Set( float a ) { V r; for (int i = 0; i < W; i++) r.v[i] = a; return r; }
	static void Store( float* p, V a ) { for (int i = 0; i < W; i++) p[i] = a.v[i]; }
#define TINYBVH_WIDE_OP( name, expr ) \
	static V name( V a, V b ) { V r; for (int i = 0; i < W; i++) { const float x = a.v[i], y = b.v[i]; r.v[i] = expr; } return r; }
	TINYBVH_WIDE_OP( Add, x + y ) TINYBVH_WIDE_OP( Sub, x - y ) TINYBVH_WIDE_OP( Mul, x * y ) TINYBVH_WIDE_OP( Div, x / y )
	TINYBVH_WIDE_OP( Max, x > y ? x : y ) TINYBVH_WIDE_OP( Min, x < y ? x : y )
	TINYBVH_WIDE_OP( SignOf, std::signbit( y ) ? -x : x )  // a, negated where b has its sign bit set
#undef TINYBVH_WIDE_OP
	static V Abs( V a ) { V r; for (int i = 0; i < W; i++) r.v[i] = std::fabs( a.v[i] ); return r; }
	// a * b - c rounded once, as an FMA (the product of two floats is exact in double).
	static V Fms( V a, V b, V c ) { V r; for (int i = 0; i < W; i++) r.v[i] = (float)( (double)a.v[i] * b.v[i] - c.v[i] ); return r; }
	static V NegMulAdd( V a, V b, V c ) { V r; for (int i = 0; i < W; i++) r.v[i] = detail::NegMulAdd( a.v[i], b.v[i], c.v[i] ); return r; }
	// a * b rounded to float on its own, never fused into a following add (the cast forbids it).
	static V Product( V a, V b ) { V r; for (int i = 0; i < W; i++) r.v[i] = (float)( (double)a.v[i] * b.v[i] ); return r; }
#define TINYBVH_WIDE_CMP( name, expr ) \
	static uint32_t name( V a, V b ) { uint32_t m = 0; for (int i = 0; i < W; i++) { const float x = a.v[i], y = b.v[i]; m |= ( expr ) ? 1u << i : 0; } return m; }
	TINYBVH_WIDE_CMP( LessEq, x <= y ) TINYBVH_WIDE_CMP( Less, x < y ) TINYBVH_WIDE_CMP( NotEq, x != y )
#undef TINYBVH_WIDE_CMP
};
#if TINYBVH_SSE
template <> struct WideOps<4>
{
	typedef __m128 V;
	static V Load( const float* p ) { return _mm_load_ps( p ); }
	static V Set( float a ) { return _mm_set1_ps( a ); }
	static void Store( float* p, V a ) { _mm_storeu_ps( p, a ); }
	static V Add( V a, V b ) { return _mm_add_ps( a, b ); }
	static V Sub( V a, V b ) { return _mm_sub_ps( a, b ); }
	static V Mul( V a, V b ) { return _mm_mul_ps( a, b ); }
	static V Product( V a, V b ) { V p = _mm_mul_ps( a, b ); TINYBVH_UNFUSED( p ); return p; }
	static V Div( V a, V b ) { return _mm_div_ps( a, b ); }
	static V Max( V a, V b ) { return _mm_max_ps( a, b ); }
	static V Min( V a, V b ) { return _mm_min_ps( a, b ); }
	static V SignOf( V a, V b ) { return _mm_xor_ps( a, _mm_and_ps( b, _mm_set1_ps( -0.0f ) ) ); }
	static V Abs( V a ) { return _mm_andnot_ps( _mm_set1_ps( -0.0f ), a ); }
#ifdef __FMA__
	static V Fms( V a, V b, V c ) { return _mm_fmsub_ps( a, b, c ); }
	static V NegMulAdd( V a, V b, V c ) { return _mm_fnmadd_ps( a, b, c ); }
#else
	static V Fms( V a, V b, V c ) { return _mm_sub_ps( _mm_mul_ps( a, b ), c ); }  // two roundings: see SetupWideQuery
	static V NegMulAdd( V a, V b, V c ) { return _mm_sub_ps( c, _mm_mul_ps( a, b ) ); }  // as detail::NegMulAdd
#endif

#ifdef __AVX512VL__
	// AVX-512: a compare writes a mask register, one instruction less on the path from a node's
	// boxes to the child choice: BVH8_CPU 1-3% faster, BVH4_CPU the same (bench_wide,
	// samurai_monastry and bunny, 4 runs alternating with the movemask build).
	static uint32_t LessEq( V a, V b ) { return (uint32_t)_mm_cmp_ps_mask( a, b, _CMP_LE_OQ ); }
	static uint32_t Less( V a, V b ) { return (uint32_t)_mm_cmp_ps_mask( a, b, _CMP_LT_OQ ); }
	static uint32_t NotEq( V a, V b ) { return (uint32_t)_mm_cmp_ps_mask( a, b, _CMP_NEQ_UQ ); }
#else
	static uint32_t LessEq( V a, V b ) { return (uint32_t)_mm_movemask_ps( _mm_cmple_ps( a, b ) ); }
	static uint32_t Less( V a, V b ) { return (uint32_t)_mm_movemask_ps( _mm_cmplt_ps( a, b ) ); }
	static uint32_t NotEq( V a, V b ) { return (uint32_t)_mm_movemask_ps( _mm_cmpneq_ps( a, b ) ); }
#endif
};
#endif
#if TINYBVH_SSE && defined( __AVX__ )
template <> struct WideOps<8>
{
	typedef __m256 V;
	static V Load( const float* p ) { return _mm256_load_ps( p ); }
	static V Set( float a ) { return _mm256_set1_ps( a ); }
	static void Store( float* p, V a ) { _mm256_storeu_ps( p, a ); }
	static V Add( V a, V b ) { return _mm256_add_ps( a, b ); }
	static V Sub( V a, V b ) { return _mm256_sub_ps( a, b ); }
	static V Mul( V a, V b ) { return _mm256_mul_ps( a, b ); }
	static V Product( V a, V b ) { V p = _mm256_mul_ps( a, b ); TINYBVH_UNFUSED( p ); return p; }
	static V Div( V a, V b ) { return _mm256_div_ps( a, b ); }
	static V Max( V a, V b ) { return _mm256_max_ps( a, b ); }
	static V Min( V a, V b ) { return _mm256_min_ps( a, b ); }
	static V SignOf( V a, V b ) { return _mm256_xor_ps( a, _mm256_and_ps( b, _mm256_set1_ps( -0.0f ) ) ); }
	static V Abs( V a ) { return _mm256_andnot_ps( _mm256_set1_ps( -0.0f ), a ); }
#ifdef __FMA__
	static V Fms( V a, V b, V c ) { return _mm256_fmsub_ps( a, b, c ); }
	static V NegMulAdd( V a, V b, V c ) { return _mm256_fnmadd_ps( a, b, c ); }
#else
	static V Fms( V a, V b, V c ) { return _mm256_sub_ps( _mm256_mul_ps( a, b ), c ); }
	static V NegMulAdd( V a, V b, V c ) { return _mm256_sub_ps( c, _mm256_mul_ps( a, b ) ); }
#endif

#ifdef __AVX512VL__  // compare straight into a mask register (see WideOps<4>)
	static uint32_t LessEq( V a, V b ) { return (uint32_t)_mm256_cmp_ps_mask( a, b, _CMP_LE_OQ ); }
	static uint32_t Less( V a, V b ) { return (uint32_t)_mm256_cmp_ps_mask( a, b, _CMP_LT_OQ ); }
	static uint32_t NotEq( V a, V b ) { return (uint32_t)_mm256_cmp_ps_mask( a, b, _CMP_NEQ_UQ ); }
#else
	static uint32_t LessEq( V a, V b ) { return (uint32_t)_mm256_movemask_ps( _mm256_cmp_ps( a, b, _CMP_LE_OQ ) ); }
	static uint32_t Less( V a, V b ) { return (uint32_t)_mm256_movemask_ps( _mm256_cmp_ps( a, b, _CMP_LT_OQ ) ); }
	static uint32_t NotEq( V a, V b ) { return (uint32_t)_mm256_movemask_ps( _mm256_cmp_ps( a, b, _CMP_NEQ_UQ ) ); }
#endif
};
#endif

#undef TINYBVH_UNFUSED

// N doubles, for the exact watertight test on N triangles (ExactLanes): with AVX 4 in a register
// and 8 in two (the test is rare: no need for AVX-512); plain C++ otherwise. From( f ) widens the N
// floats of WideOps<N>::V f. Compare functions return one bit per lane.
template <int N> struct WideOpsD
{
	struct V { double v[N]; };
	static V Set( double a ) { V r; for (int i = 0; i < N; i++) r.v[i] = a; return r; }
	static V From( typename WideOps<N>::V f )
	{
		float x[N];
		WideOps<N>::Store( x, f );
		V r;
		for (int i = 0; i < N; i++) r.v[i] = x[i];
		return r;
	}
	static void StoreFloat( float* p, V a ) { for (int i = 0; i < N; i++) p[i] = (float)a.v[i]; }
#define TINYBVH_WIDE_OP( name, expr ) \
	static V name( V a, V b ) { V r; for (int i = 0; i < N; i++) { const double x = a.v[i], y = b.v[i]; r.v[i] = expr; } return r; }
	TINYBVH_WIDE_OP( Add, x + y ) TINYBVH_WIDE_OP( Sub, x - y ) TINYBVH_WIDE_OP( Mul, x * y ) TINYBVH_WIDE_OP( Div, x / y )
	TINYBVH_WIDE_OP( Max, x > y ? x : y ) TINYBVH_WIDE_OP( Min, x < y ? x : y )
#undef TINYBVH_WIDE_OP
	static V Product( V a, V b ) { return Mul( a, b ); }  // (of floats: exact)
	static V MulAdd( V a, V b, V c ) { V r; for (int i = 0; i < N; i++) r.v[i] = detail::MulAdd( a.v[i], b.v[i], c.v[i] ); return r; }
	static uint32_t Less( V a, V b ) { uint32_t m = 0; for (int i = 0; i < N; i++) m |= a.v[i] < b.v[i] ? 1u << i : 0; return m; }
	static uint32_t NotEq( V a, V b ) { uint32_t m = 0; for (int i = 0; i < N; i++) m |= a.v[i] != b.v[i] ? 1u << i : 0; return m; }
};
#if TINYBVH_SSE && defined( __AVX__ )
template <> struct WideOpsD<4>
{
	typedef __m256d V;
	static V Set( double a ) { return _mm256_set1_pd( a ); }
	static V From( __m128 f ) { return _mm256_cvtps_pd( f ); }
	static void StoreFloat( float* p, V a ) { _mm_storeu_ps( p, _mm256_cvtpd_ps( a ) ); }
	static V Add( V a, V b ) { return _mm256_add_pd( a, b ); }
	static V Sub( V a, V b ) { return _mm256_sub_pd( a, b ); }
	static V Mul( V a, V b ) { return _mm256_mul_pd( a, b ); }
	static V Product( V a, V b ) { return _mm256_mul_pd( a, b ); }  // (of floats: exact)
	static V Div( V a, V b ) { return _mm256_div_pd( a, b ); }
	static V Max( V a, V b ) { return _mm256_max_pd( a, b ); }
	static V Min( V a, V b ) { return _mm256_min_pd( a, b ); }
#ifdef __FMA__
	static V MulAdd( V a, V b, V c ) { return _mm256_fmadd_pd( a, b, c ); }
#else
	static V MulAdd( V a, V b, V c ) { return _mm256_add_pd( _mm256_mul_pd( a, b ), c ); }
#endif
#ifdef __AVX512VL__
	static uint32_t Less( V a, V b ) { return (uint32_t)_mm256_cmp_pd_mask( a, b, _CMP_LT_OQ ); }
	static uint32_t NotEq( V a, V b ) { return (uint32_t)_mm256_cmp_pd_mask( a, b, _CMP_NEQ_UQ ); }
#else
	static uint32_t Less( V a, V b ) { return (uint32_t)_mm256_movemask_pd( _mm256_cmp_pd( a, b, _CMP_LT_OQ ) ); }
	static uint32_t NotEq( V a, V b ) { return (uint32_t)_mm256_movemask_pd( _mm256_cmp_pd( a, b, _CMP_NEQ_UQ ) ); }
#endif
};
template <> struct WideOpsD<8>  // two halves of 4
{
	typedef WideOpsD<4> H;
	struct V { H::V lo, hi; };
	static V Set( double a ) { return { H::Set( a ), H::Set( a ) }; }
	static V From( __m256 f ) { return { H::From( _mm256_castps256_ps128( f ) ), H::From( _mm256_extractf128_ps( f, 1 ) ) }; }
	static void StoreFloat( float* p, V a ) { H::StoreFloat( p, a.lo ), H::StoreFloat( p + 4, a.hi ); }
#define TINYBVH_WIDE_OP( name ) static V name( V a, V b ) { return { H::name( a.lo, b.lo ), H::name( a.hi, b.hi ) }; }
	TINYBVH_WIDE_OP( Add ) TINYBVH_WIDE_OP( Sub ) TINYBVH_WIDE_OP( Mul ) TINYBVH_WIDE_OP( Product ) TINYBVH_WIDE_OP( Div )
	TINYBVH_WIDE_OP( Max ) TINYBVH_WIDE_OP( Min )
#undef TINYBVH_WIDE_OP
	static V MulAdd( V a, V b, V c ) { return { H::MulAdd( a.lo, b.lo, c.lo ), H::MulAdd( a.hi, b.hi, c.hi ) }; }
	static uint32_t Less( V a, V b ) { return H::Less( a.lo, b.lo ) | H::Less( a.hi, b.hi ) << 4; }
	static uint32_t NotEq( V a, V b ) { return H::NotEq( a.lo, b.lo ) | H::NotEq( a.hi, b.hi ) << 4; }
};
#endif

// What the triangle blocks' test (IntersectLanes) takes of a ray: the watertight test's constants
// (see FillTriangleQueryT), broadcast to 4 lanes.
struct LaneQuery
{
	WideOps<4>::V ok[3], s[2];  // origin on axes kx, ky, kz; shear sx, sy
	float sz;
	uint32_t k[3];              // kx, ky, kz
};
inline void FillLaneQuery( const RayQueryT<float>& q, LaneQuery& l )
{
	l.k[0] = q.kx, l.k[1] = q.ky, l.k[2] = q.kz, l.sz = q.sz;
	l.ok[0] = WideOps<4>::Set( q.okx ), l.ok[1] = WideOps<4>::Set( q.oky ), l.ok[2] = WideOps<4>::Set( q.okz );
	l.s[0] = WideOps<4>::Set( q.sx ), l.s[1] = WideOps<4>::Set( q.sy );
}

// Per-ray constants of the wide traversal: origin and reciprocal direction per axis, broadcast to W
// lanes for the boxes; the near row of each axis; and those of the triangle blocks (LaneQuery).
template <int W> struct WideQuery : LaneQuery
{
	typename WideOps<W>::V rNear[3], rFar[3], orNear[3], orFar[3];  // o * r, o nudged for entries / exits
	uint32_t nearRow[3];
};

template <int W> inline bool SetupWideQuery( const Ray& ray, WideQuery<W>& w )
{
	// Rays that must miss (as SetupQuery decides, without its triangle-test setup): a NaN or inf in
	// O or D (x - x is 0 only for finite x), or a zero direction.
	const float finite = ( ray.O.x - ray.O.x ) + ( ray.O.y - ray.O.y ) + ( ray.O.z - ray.O.z ) +
		( ray.D.x - ray.D.x ) + ( ray.D.y - ray.D.y ) + ( ray.D.z - ray.D.z );
	if (!( finite == 0 ) || ( ray.D.x == 0 && ray.D.y == 0 && ray.D.z == 0 )) return false;
	for (int a = 0; a < 3; a++)
	{
		// A slab distance is one FMA, plane * r - o * r (WideBoxes). Reciprocals are clamped to
		// +-1e30 and to 1e37 / |o|: o * r is then finite and plane * r - o * r never NaN (no
		// inf - inf), so the slab distances can be combined in any order. The origin is nudged by
		// four ulps against D for the exits and along D for the entries: this covers the rounding of
		// o * r (and, without FMA, of plane * r), and an origin exactly on a plane, with a zero
		// direction component, counts as inside the slab (entry < 0 < exit) as the NaN rule of
		// BoxEntry has it; elsewhere this only widens boxes by a few ulps. The far reciprocal is
		// widened by 2 gamma(3) (Ize 2013, "Robust BVH Ray Traversal"), as BoxEntry widens the exit.
		const float ao = std::fabs( ray.O[a] ), limit = ao > 1e7f ? 1e37f / ao : 1e30f;
		const float r = std::fabs( ray.rD[a] ) < limit ? ray.rD[a] : std::copysign( limit, ray.rD[a] );
		const float nudge = std::copysign( ao * 4.8e-7f + 1e-30f, r ), rFar = r * 1.0000004f;  // 4.8e-7 > 2^-21
		w.rNear[a] = WideOps<W>::Set( r ), w.rFar[a] = WideOps<W>::Set( rFar );
		w.orNear[a] = WideOps<W>::Set( ( ray.O[a] + nudge ) * r ), w.orFar[a] = WideOps<W>::Set( ( ray.O[a] - nudge ) * rFar );
		w.nearRow[a] = 2 * a + ( std::signbit( ray.rD[a] ) ? 1 : 0 );  // -0.0 counts as negative
	}
	RayQueryT<float> q;
	FillTriangleQueryT( ray.O, ray.D, ray.rD, q );
	FillLaneQuery( q, w );
	return true;
}

// The W slab tests of a node (Kay and Kajiya; near/far rows by the signs of D): entry distances into
// dist, one bit per child entered before its exit and before tmax. Empty slots (min 1e30, max -1e30)
// get entry +inf, exit -inf. The min/max are taken as trees, two instructions deep. One FMA per
// slab (plane * r - o * r, o * r per ray: see SetupWideQuery): 5-10% faster than subtract then
// multiply (bench_wide, BVH4_CPU and BVH8_CPU on bunny, samurai_monastry, 27 bunnies).
template <int W> TINYBVH_INLINE uint32_t WideBoxes( const typename WideCPU<W>::Node& n, const WideQuery<W>& w, float tmax, float* dist )
{
	typedef WideOps<W> O;
	typedef typename O::V V;
	const uint32_t nx = w.nearRow[0], ny = w.nearRow[1], nz = w.nearRow[2];
	auto slab = [&]( uint32_t row, int a, bool nearSide ) {
		return nearSide ? O::Fms( O::Load( n.bounds[row] ), w.rNear[a], w.orNear[a] )
			: O::Fms( O::Load( n.bounds[row] ), w.rFar[a], w.orFar[a] );
	};
	const V txn = slab( nx, 0, true ), tyn = slab( ny, 1, true ), tzn = slab( nz, 2, true );
	const V txf = slab( nx ^ 1, 0, false ), tyf = slab( ny ^ 1, 1, false ), tzf = slab( nz ^ 1, 2, false );
	const V tn = O::Max( O::Max( txn, tyn ), O::Max( tzn, O::Set( 0 ) ) );
	const V tf = O::Min( O::Min( txf, tyf ), O::Min( tzf, O::Set( tmax ) ) );
	O::Store( dist, tn );
	return O::LessEq( tn, tf );
}

// What the triangle test reads for one block (PAIR false: 4 lanes) or, with AVX, two consecutive
// blocks at once (PAIR true: 8 lanes, lanes 4-7 from the next block): the float and double ops,
// a row of the block(s), a 4-lane ray constant widened to the lanes.
template <bool PAIR> struct LaneIO
{
	typedef WideOps<4> O;
	typedef WideOpsD<4> D;
	static O::V Row( const float* row ) { return O::Load( row ); }
	static O::V Quad( O::V q ) { return q; }
};
#if TINYBVH_SSE && defined( __AVX__ )
template <> struct LaneIO<true>
{
	typedef WideOps<8> O;
	typedef WideOpsD<8> D;
	static O::V Row( const float* row )
	{
		const size_t next = sizeof( WideLeafBlock ) / sizeof( float );  // the same row of the next block
		return _mm256_insertf128_ps( _mm256_castps128_ps256( _mm_load_ps( row ) ), _mm_load_ps( row + next ), 1 );
	}
	static O::V Quad( __m128 q ) { return _mm256_set_m128( q, q ); }
};
#endif

// The shear of IntersectTriangleT, in float, operation for operation, on the lanes: x[i], y[i], z[i]
// of vertex i relative to the origin.
template <class L> TINYBVH_INLINE void ShearLanes( const WideLeafBlock& b, const LaneQuery& w, typename L::O::V* x, typename L::O::V* y, typename L::O::V* z )
{
	typedef typename L::O O;
	const uint32_t kx = w.k[0], ky = w.k[1], kz = w.k[2];
	const typename O::V okx = L::Quad( w.ok[0] ), oky = L::Quad( w.ok[1] ), okz = L::Quad( w.ok[2] ), sx = L::Quad( w.s[0] ), sy = L::Quad( w.s[1] );
	for (int i = 0; i < 3; i++)
	{
		z[i] = O::Sub( L::Row( b.v[i][kz] ), okz );
		x[i] = O::NegMulAdd( sx, z[i], O::Sub( L::Row( b.v[i][kx] ), okx ) );
		y[i] = O::NegMulAdd( sy, z[i], O::Sub( L::Row( b.v[i][ky] ), oky ) );
	}
}

// IntersectTriangleT's edge functions on the lanes (O: float or double ops), from the sheared
// vertices, each product rounded on its own (O::Product); lo, hi: the smallest and the largest.
template <class T> struct EdgeLanes { T U, V, W, lo, hi; };
template <class O, class T> TINYBVH_INLINE EdgeLanes<T> EdgeFunctions( const T* x, const T* y )
{
	EdgeLanes<T> e;
	e.U = O::Sub( O::Product( x[2], y[1] ), O::Product( y[2], x[1] ) );
	e.V = O::Sub( O::Product( x[0], y[2] ), O::Product( y[0], x[2] ) );
	e.W = O::Sub( O::Product( x[1], y[0] ), O::Product( y[1], x[0] ) );
	e.lo = O::Min( O::Min( e.U, e.V ), e.W ), e.hi = O::Max( O::Max( e.U, e.V ), e.W );
	return e;
}

// IntersectTriangleT on the lanes, in double where it computes in double: the BVH's hits, with its
// t, u and v. For the lanes IntersectLanes cannot decide; out of line, so that the hot path keeps
// its values in registers.
template <bool PAIR>
#if defined( __GNUC__ ) || defined( __clang__ )
__attribute__( ( noinline, cold ) )
#endif
uint32_t ExactLanes( const WideLeafBlock& b, const LaneQuery& w, float tmax, float* t, float* u, float* v )
{
	typedef LaneIO<PAIR> L;
	typedef typename L::D D;
	typedef typename D::V DV;
	typename L::O::V xf[3], yf[3], z[3];
	ShearLanes<L>( b, w, xf, yf, z );
	DV x[3], y[3];
	for (int i = 0; i < 3; i++) x[i] = D::From( xf[i] ), y[i] = D::From( yf[i] );
	// The products of floats are exact in double: one rounding, as in IntersectTriangleT.
	const EdgeLanes<DV> e = EdgeFunctions<D>( x, y );
	const DV U = e.U, Vv = e.V, Ww = e.W, zero = D::Set( 0 ), det = D::Add( D::Add( U, Vv ), Ww );
	const uint32_t outside = D::Less( e.lo, zero ) & D::Less( zero, e.hi );
	uint32_t mask = D::NotEq( det, zero ) & ~outside;
	if (!mask) return 0;
	const DV num = D::MulAdd( Ww, D::From( z[2] ), D::MulAdd( Vv, D::From( z[1] ), D::Mul( U, D::From( z[0] ) ) ) );
	const DV tt = D::Div( D::Mul( num, D::Set( w.sz ) ), det );
	mask &= D::Less( zero, tt ) & D::Less( tt, D::Set( tmax ) );  // (NaN: neither)
	if (mask) D::StoreFloat( t, tt ), D::StoreFloat( u, D::Div( Vv, det ) ), D::StoreFloat( v, D::Div( Ww, det ) );
	return mask;
}

// The watertight test of IntersectTriangleT on the lanes of LaneIO<PAIR>: bit i set where lane i is
// hit at 0 < t < tmax; t, u, v per lane. The shear is IntersectTriangleT's (ShearLanes). The edge
// functions are evaluated in float with each product rounded on its own (Product): rounding is
// monotonic, so a nonzero float edge function has the sign of the exact one (IntersectTriangleT's,
// in double), and the lanes inside and outside are those of the BVH. Where a lane that is not
// outside has an edge function of zero or NaN (a ray through an edge or a vertex, or an overflow),
// ExactLanes decides the block; else t is computed in float (it differs from the BVH's t in the
// last bits). Unused and degenerate lanes repeat a used lane of their block (ConvertFrom).
// Measured against the Moeller-Trumbore test with a rounding band that this replaced (bench rays
// of bunny and samurai_monastry, BVH8_CPU over BuildHQ, best of 4 alternating runs): primary rays
// 4-8% faster, shadow rays 9-16%, diffuse rays 3-4% slower.
template <bool PAIR, bool ANY_HIT> TINYBVH_INLINE uint32_t IntersectLanes( const WideLeafBlock& b, const LaneQuery& w, float tmax, float* t, float* u, float* v )
{
	typedef typename LaneIO<PAIR>::O O;
	typedef typename O::V V;
	V x[3], y[3], z[3];
	ShearLanes<LaneIO<PAIR>>( b, w, x, y, z );
	const EdgeLanes<V> e = EdgeFunctions<O>( x, y );
	const V U = e.U, Vv = e.V, Ww = e.W, lo = e.lo, hi = e.hi, zero = O::Set( 0 );
	const uint32_t lanes = PAIR ? 0xff : 0xf, notOutside = ~( O::Less( lo, zero ) & O::Less( zero, hi ) ) & lanes;
	// Inside: U, V, W nonzero, of one sign, and so is det = U + V + W. The others not outside (an
	// edge function zero, or NaN, which makes det NaN) go to ExactLanes. (No early exit where every
	// lane is outside: one unpredictable branch less, measured faster on diffuse rays.)
	const V det = O::Add( O::Add( U, Vv ), Ww ), adet = O::Abs( det );
	const uint32_t inside = ( O::Less( zero, lo ) | O::Less( hi, zero ) ) & ~O::NotEq( det, det );
	if (notOutside & ~inside) return ExactLanes<PAIR>( b, w, tmax, t, u, v );
	const V T = O::SignOf( O::Mul( O::Add( O::Add( O::Mul( U, z[0] ), O::Mul( Vv, z[1] ) ), O::Mul( Ww, z[2] ) ), O::Set( w.sz ) ), det );
	uint32_t mask = inside & O::Less( zero, T ) & O::Less( T, O::Mul( O::Set( tmax ), adet ) );
	if (!mask || ANY_HIT) return mask;  // (an any-hit query needs no t, u, v)
	const V inv = O::Div( O::Set( 1 ), adet ), ht = O::Mul( T, inv );
	mask &= O::Less( ht, O::Set( tmax ) );  // after rounding, too
	O::Store( t, ht ), O::Store( u, O::Mul( O::Abs( Vv ), inv ) ), O::Store( v, O::Mul( O::Abs( Ww ), inv ) );
	return mask;
}

// A leaf: its blocks from b on, while CONTINUE_BIT says the next one belongs to it. Leaves of more
// than one block: with AVX, BVH8_CPU and BVH4_CPU test them two blocks at a time (with leafPrims 8,
// bench_wide on bunny and samurai_monastry: BVH8_CPU 4-8% faster than block by block, BVH4_CPU
// 1-8%). Closest hit: true on a hit closer than t, which it lowers, with its u, v and primitive; any
// hit: true on a hit before t.
template <bool ANY_HIT> TINYBVH_INLINE bool LeafHit( const WideLeafBlock* b, const LaneQuery& w, float& t, float& u, float& v, uint32_t& prim )
{
	constexpr uint32_t CONTINUE = WideLeafBlock::CONTINUE_BIT;
	bool hit = false;
	while (true)
	{
		alignas( 32 ) float tt[8], uu[8], vv[8];
#if TINYBVH_SSE && defined( __AVX__ )
		const bool pair = ( b->prim[0] & CONTINUE ) != 0;
		uint32_t mask = pair ? IntersectLanes<true, ANY_HIT>( *b, w, t, tt, uu, vv ) : IntersectLanes<false, ANY_HIT>( *b, w, t, tt, uu, vv );
#else
		const bool pair = false;
		uint32_t mask = IntersectLanes<false, ANY_HIT>( *b, w, t, tt, uu, vv );
#endif
		if (ANY_HIT && mask) return true;
		while (mask)
		{
			const uint32_t i = LowestBit( mask );
			mask &= mask - 1;
			if (tt[i] < t) t = tt[i], u = uu[i], v = vv[i], prim = b[i >> 2].prim[i & 3] & ~CONTINUE, hit = true;
		}
		const WideLeafBlock& last = b[pair ? 1 : 0];
		b += pair ? 2 : 1;
		if (!( last.prim[0] & CONTINUE )) return hit;
	}
}

// child[slot], read through a branch on slot: the address of the load is then the node's, not a
// value computed from the box test, so where the branch predictor guesses the slot (coherent rays
// take the same paths) the next node's fetch starts before this node's boxes are tested. A/B
// against child[slot] (tinybvh_bench_ab, BuildHQ trees, bunny and samurai_monastry, 7 passes):
// BVH8_CPU primary 1.09-1.18x, shadow 1.04-1.31x, diffuse 1.01-1.08x; BVH4_CPU 1.07-1.16x,
// 1.18-1.28x, 1.06-1.11x. (Branch-free selects of the nearer of two children: 0.87-0.95x.) In a
// slow phase of this VM (about 0.6x its usual speed, the cause unknown) the gain shrinks:
// against the same baseline BVH8_CPU bunny 0.95-1.03x, samurai_monastry 1.00-1.15x.
template <int W> TINYBVH_INLINE uint32_t SlotChild( const uint32_t* child, uint32_t slot )
{
#if defined( __GNUC__ ) || defined( __clang__ )
	uint32_t r;  // the empty asm keeps the compiler from turning the branches back into child[slot]
#define TINYBVH_SLOT( K ) { r = child[K]; __asm__( "" : "+r"( r ) ); return r; }
	if constexpr (W == 4)  // two conditional branches: BVH4_CPU 1.03-1.07x a switch (which BVH8_CPU keeps)
	{
		if (slot & 2) { if (slot & 1) TINYBVH_SLOT( 3 ) else TINYBVH_SLOT( 2 ) }
		else { if (slot & 1) TINYBVH_SLOT( 1 ) else TINYBVH_SLOT( 0 ) }
	}
	else
	{
		static_assert( W == 8, "SlotChild: W is 4 or 8" );
		switch (slot)
		{
		case 0: TINYBVH_SLOT( 0 ) case 1: TINYBVH_SLOT( 1 ) case 2: TINYBVH_SLOT( 2 ) case 3: TINYBVH_SLOT( 3 )
		case 4: TINYBVH_SLOT( 4 ) case 5: TINYBVH_SLOT( 5 ) case 6: TINYBVH_SLOT( 6 ) default: TINYBVH_SLOT( 7 )
		}
	}
#undef TINYBVH_SLOT
#else
	return child[slot];
#endif
}

// The wide loop, closest (ANY_HIT false) or any hit. leaf( firstBlock, tmax ) tests a leaf's
// blocks and returns true on a hit closer than tmax, which it lowers. Forced inline (GCC stopped
// inlining it into Intersect / IsOccluded once SlotChild made it longer): 1.02-1.15x.
template <bool ANY_HIT, int W, class LeafTest>
TINYBVH_INLINE int32_t TraverseWide( const WideCPU<W>& tree, const WideQuery<W>& wRef, float& tmaxRef, LeafTest&& leaf, bool& found )
{
	typedef WideCPU<W> T;
	// Local copies: kept in registers (through the references they would be reloaded after every
	// store to the stack, which may alias them). (A copy of the query made no difference.)
	const WideQuery<W>& w = wRef;
	const typename T::Node* const nodes = tree.node;
	float tmax = tmaxRef;
	struct WriteBack { float& to; const float& from; ~WriteBack() { to = from; } } writeBack{ tmaxRef, tmax };
	struct Entry { uint32_t node; float dist; } stack[TINYBVH_MAX_DEPTH * W + 1];
	uint32_t sp = 0, node = 0;
	int32_t steps = 0;
	found = false;
	alignas( 64 ) float dist[W];
	// A pushed child is fetched into the cache while the nearer one is traversed: the traversal is
	// bound by the latency of node and leaf loads (perf on samurai_monastry: the hottest
	// instructions are the first loads of a node and of a leaf block).
	auto fetch = [&]( uint32_t ref ) {
#if defined( __GNUC__ ) || defined( __clang__ )
		const char* p = ( ref & T::LEAF_BIT ) ? (const char*)( tree.block + ( ref & ~T::LEAF_BIT ) ) : (const char*)( nodes + ref );
		__builtin_prefetch( p ), __builtin_prefetch( p + 64 ), __builtin_prefetch( p + 128 );
		if (W == 8) __builtin_prefetch( p + 192 );
#else
		(void)ref;
#endif
	};
	while (true)
	{
		steps++;
		if (node & T::LEAF_BIT)  // leaf
		{
			if (leaf( node & ~T::LEAF_BIT, tmax ))
			{
				found = true;
				if (ANY_HIT) return steps;
			}
			if (!Pop( stack, sp, node, tmax )) break;
			continue;
		}
		const typename T::Node& n = nodes[node];  // descend
		uint32_t mask = WideBoxes<W>( n, w, tmax, dist );
		if (mask == 0)
		{
			if (!Pop( stack, sp, node, tmax )) break;
			continue;
		}
		const uint32_t c0 = LowestBit( mask );
		mask &= mask - 1;
		// One or two children (most of the steps that enter any): the nearer next, the other pushed
		// only if there is one. Closest hit takes one child here too: one branch on the child count
		// less, diffuse rays 3-5% faster, primary rays the same (tinybvh_bench_ab --fresh); any hit
		// measured no gain or a loss that way, so its single child takes the line below.
		if (( mask & ( mask - 1 ) ) == 0 && ( !ANY_HIT || mask ))
		{
			const uint32_t c1 = mask ? LowestBit( mask ) : c0;
			bool swap = dist[c1] < dist[c0];
			if (ANY_HIT)  // a leaf and a node: the leaf first, whatever their distances (its hit
			{             // ends the query): shadow rays 2-11% faster (tinybvh_bench_ab, both layouts)
				const bool l0 = ( n.child[c0] & T::LEAF_BIT ) != 0, l1 = ( n.child[c1] & T::LEAF_BIT ) != 0;
				if (l0 != l1) swap = l1;
			}
			const uint32_t nearC = swap ? c1 : c0, farC = swap ? c0 : c1;
			stack[sp] = { n.child[farC], dist[farC] };  // (a stale slot above the stack where there is none)
			fetch( n.child[farC] );
			sp += mask != 0;
			node = SlotChild<W>( n.child, nearC );
			continue;
		}
		if (mask == 0) { node = SlotChild<W>( n.child, c0 ); continue; }  // any hit, one child: no stack
		mask |= 1u << c0;  // three or more
		// Any hit ends the query, so 3+ children are pushed unsorted: shadow rays 2-10% faster on BVH8_CPU
		// (bench_wide, bunny and samurai_monastry). (Also unsorted for two: no gain. Of 3+, a leaf
		// child first, or all leaves pushed last: 0-2% either way.)
		if (ANY_HIT)
		{
			const uint32_t last = HighestBit( mask );  // taken next, the others pushed
			mask &= ~( 1u << last );
			do
			{
				const uint32_t i = LowestBit( mask );
				mask &= mask - 1;
				stack[sp++] = { n.child[i], dist[i] };
				fetch( n.child[i] );
			} while (mask);
			node = SlotChild<W>( n.child, last );
			continue;
		}
		const uint32_t base = sp;  // more: sort them onto the stack, farthest deepest, take the nearest
		uint32_t nearest = 0;
		float nearestDist = kMiss;  // (+inf: the first child is always taken)
		do
		{
			const uint32_t i = LowestBit( mask );
			mask &= mask - 1;
			const float d = dist[i];
			if (d <= nearestDist) nearestDist = d, nearest = i;  // the one the sort puts on top
			uint32_t j = sp++;
			while (j > base && stack[j - 1].dist < d) stack[j] = stack[j - 1], j--;
			stack[j] = { n.child[i], d };
			fetch( n.child[i] );
		} while (mask);
		sp--;
		node = SlotChild<W>( n.child, nearest );
	}
	return steps;
}

} // namespace detail

template <int W> int32_t detail::WideCPU<W>::Intersect( Ray& ray ) const
{
	WideQuery<W> w;
	if (!node || idxCount == 0 || !SetupWideQuery( ray, w )) return 0;
	float tmax = ray.hit.t, bu = 0, bv = 0;
	uint32_t bestPrim = 0;
	bool found;
	const int32_t steps = TraverseWide<false>( *this, w, tmax, [&]( uint32_t first, float& t ) { return LeafHit<false>( block + first, w, t, bu, bv, bestPrim ); }, found );
	if (found) StoreHit( ray, bestPrim, tmax, bu, bv );
	return steps;
}

template <int W> bool detail::WideCPU<W>::IsOccluded( const Ray& ray ) const
{
	WideQuery<W> w;
	if (!node || idxCount == 0 || !SetupWideQuery( ray, w )) return false;
	float tmax = ray.hit.t;
	bool found;
	TraverseWide<true>( *this, w, tmax, [&]( uint32_t first, float& t ) {
		float u, v;
		uint32_t prim;
		return LeafHit<true>( block + first, w, t, u, v, prim );
	}, found );
	return found;
}

template class detail::WideCPU<4>;
template class detail::WideCPU<8>;

// ==== [trav.soa] ===================================================================================
// BVH_SoA: conversion (here, beside the traversal it serves) and the Tree accessor of TraverseTree.

BVH_SoA::~BVH_SoA() { Free( bvhNode ), Free( block ); }

#ifndef NO_CUSTOM_GEOMETRY
void BVH_SoA::Build( void ( *getAABB )( const unsigned, bvhvec3&, bvhvec3& ), uint32_t primCount )
{
	bvh.Build( getAABB, primCount );
	ConvertFrom( bvh );
}
#endif

bool BVH_SoA::Refit()
{
	if (!bvh.Refit()) { Fail( bvh.LastError() ); return false; }
	return ConvertFrom( bvh );
}

bool BVH_SoA::Optimize( uint32_t iterations, bool extreme )
{
	if (!bvh.Optimize( iterations, extreme )) { Fail( bvh.LastError() ); return false; }
	return ConvertFrom( bvh );
}

bool BVH_SoA::Save( const char* fileName ) const
{
	if (bvh.Save( fileName )) return true;
	Fail( bvh.LastError() );
	return false;
}

bool BVH_SoA::Load( const char* fileName, const bvhvec4* vertices, uint32_t primCount )
{
	if (!bvh.Load( fileName, vertices, primCount ))
	{
		char why[sizeof( lastError )];
		snprintf( why, sizeof( why ), "%s", bvh.LastError()[0] ? bvh.LastError() : "BVH_SoA::Load: BVH::Load failed" );
		ConvertFrom( bvh );  // empty and usable
		Fail( why );
		return false;
	}
	return ConvertFrom( bvh );
}

// Subtrees of at most kSoACollapse primitives may become one leaf (blocks tested two at a time with
// AVX): the SAH-optimal choice of which, per binary node: a leaf costs its area times
// WideCollapseCost::Leaf( prims ), an interior node kSoANodeCost times its area plus its children.
static const uint32_t kSoACollapse = 16;
static const float kSoANodeCost = 2.0f;

namespace detail {
// Child c's box in a BVH_SoA node (BVH_SoA::ConvertFrom, and a TLAS's pairs: BVH::RefreshTLASPairs).
inline void SetPairBox( BVH_SoA::BVHNode& n, uint32_t c, const BVH::BVHNode& child )
{
	n.xxxx[2 * c] = child.aabbMin.x, n.xxxx[2 * c + 1] = child.aabbMax.x;
	n.yyyy[2 * c] = child.aabbMin.y, n.yyyy[2 * c + 1] = child.aabbMax.y;
	n.zzzz[2 * c] = child.aabbMin.z, n.zzzz[2 * c + 1] = child.aabbMax.z;
}
} // namespace detail

bool BVH_SoA::ConvertFrom( const BVH& source )
{
	lastError[0] = 0;
	if (&source != &bvh) bvh = source;
	c_trav = bvh.c_trav, c_int = bvh.c_int, aabbMin = bvh.aabbMin, aabbMax = bvh.aabbMax;
	triCount = bvh.triCount, idxCount = bvh.idxCount, rootCount = 0, usedNodes = usedBlocks = 0;
	// One node per interior node of the source: at most half its slots (pairs), plus the root.
	const uint32_t needed = bvh.usedNodes / 2 + 1;
	if (needed > allocatedNodes || !bvhNode)
	{
		Free( bvhNode );
		allocatedNodes = 0;
		bvhNode = (BVHNode*)Allocate( (size_t)needed * sizeof( BVHNode ) );
		if (!bvhNode) { idxCount = 0; return false; }  // reported; every ray misses
		allocatedNodes = needed;
	}
	memset( bvhNode, 0, sizeof( BVHNode ) );
	usedNodes = 1;
	Free( block );
	block = nullptr, allocatedBlocks = 0;
	if (!bvh.bvhNode || bvh.idxCount == 0) return true;  // empty: rays miss (bvh.idxCount == 0)
	const BVH::BVHNode* src = bvh.bvhNode;
	const uint32_t slots = bvh.usedNodes;
	auto malformed = [&]() {
		Fail( "BVH_SoA::ConvertFrom: the source BVH is malformed (see BVH::Validate)" );
		usedNodes = usedBlocks = 0, idxCount = 0;
		return false;
	};
	// Either way the tree is checked (DepthFirstOrder) before any node is made: below, every child
	// and leaf range is in bounds and the leaves cover at most idxCount references.
	uint32_t walked = 0;
	uint8_t* asLeaf = nullptr;  // per source node: 1 where its subtree becomes one leaf (triangles)
	if (bvh.customGetAABB || !bvh.verts)
	{
		if (!detail::DepthFirstOrder( bvh, nullptr, walked )) return malformed();
	}
	else
	{
		// Per node: the cost of its subtree and its primitives (up to kSoACollapse + 1), computed
		// in reverse depth-first order (children before parents).
		// One allocation: asLeaf (kept until the nodes are made), then order, prims and cost.
		const size_t flagBytes = ( (size_t)slots + 3 ) & ~(size_t)3;
		asLeaf = (uint8_t*)Allocate( flagBytes + (size_t)slots * ( 2 * sizeof( uint32_t ) + sizeof( float ) ) );
		if (!asLeaf) { usedNodes = 0, idxCount = 0; return false; }  // reported; every ray misses
		uint32_t* order = (uint32_t*)( asLeaf + flagBytes );
		uint32_t* prims = order + slots;
		float* cost = (float*)( prims + slots );
		if (!detail::DepthFirstOrder( bvh, order, walked )) { Free( asLeaf ); return malformed(); }
		const double invRoot = 1.0 / std::max( detail::HalfArea( src[0].aabbMin, src[0].aabbMax ), 1e-300 );
		size_t blocks = 0;  // an upper bound: every leaf of the source in blocks of its own (at most
		                    // one per reference, so at most idxCount)
		while (walked-- > 0)
		{
			const uint32_t i = order[walked];
			const BVH::BVHNode& n = src[i];
			const float area = (float)( detail::HalfArea( n.aabbMin, n.aabbMax ) * invRoot );
			asLeaf[i] = n.isLeaf();
			if (n.isLeaf())
			{
				prims[i] = std::min( n.triCount, kSoACollapse + 1 ), cost[i] = area * (float)detail::WideCollapseCost::Leaf( n.triCount );
				blocks += ( (size_t)n.triCount + 3 ) / 4;
				continue;
			}
			const uint32_t l = n.leftFirst, r = l + 1;
			prims[i] = std::min( prims[l] + prims[r], kSoACollapse + 1 );
			const float asNode = kSoANodeCost * area + cost[l] + cost[r];
			const float leafCost = prims[i] <= kSoACollapse ? area * (float)detail::WideCollapseCost::Leaf( prims[i] ) : std::numeric_limits<float>::infinity();
			asLeaf[i] = leafCost < asNode, cost[i] = std::min( leafCost, asNode );
		}
		block = (detail::WideLeafBlock*)Allocate( std::max( blocks, (size_t)1 ) * sizeof( detail::WideLeafBlock ) );
		if (!block) { Free( asLeaf ); usedNodes = 0, idxCount = 0; return false; }
		allocatedBlocks = (uint32_t)blocks;
	}
	// The leaf at source node i (a leaf, or for triangles a subtree that becomes one): its first
	// block, or primitive reference (custom geometry), and its primitives. False: malformed.
	auto leaf = [&]( uint32_t i, uint32_t& ref, uint32_t& count ) {
		const BVH::BVHNode& x = src[i];
		uint32_t gathered[kSoACollapse];
		const uint32_t* refs = gathered;
		count = 0;
		if (x.isLeaf())
		{
			ref = x.leftFirst, count = x.triCount, refs = bvh.primIdx + x.leftFirst;
			if (!block) return true;
		}
		else
		{
			uint32_t stack[kSoACollapse], sp = 0;  // a subtree of at most kSoACollapse leaves
			stack[sp++] = i;
			while (sp > 0)
			{
				const BVH::BVHNode& y = src[stack[--sp]];
				if (!y.isLeaf())
				{
					if (sp + 2 > kSoACollapse) return false;
					stack[sp++] = y.leftFirst + 1, stack[sp++] = y.leftFirst;
					continue;
				}
				if (y.triCount > kSoACollapse - count) return false;
				for (uint32_t k = 0; k < y.triCount; k++) gathered[count++] = bvh.primIdx[y.leftFirst + k];
			}
		}
		if (( count + 3 ) / 4 > allocatedBlocks - usedBlocks) return false;
		ref = usedBlocks, usedBlocks += detail::EmitLeafBlocks( bvh, refs, count, block + usedBlocks );
		return true;
	};
	auto done = [&]( bool ok ) { Free( asLeaf ); return ok ? true : malformed(); };
	if (src[0].isLeaf()) { uint32_t ref; return done( leaf( 0, ref, rootCount ) ); }
	// Depth first, so a subtree's nodes stay together as in the source.
	struct Item { uint32_t from, to; } stack[TINYBVH_MAX_DEPTH + 2];
	uint32_t sp = 0;
	stack[sp++] = { 0, 0 };
	while (sp > 0)
	{
		const Item it = stack[--sp];
		BVHNode& out = bvhNode[it.to];
		for (uint32_t c = 0; c < 2; c++)
		{
			const uint32_t i = src[it.from].leftFirst + c;
			const BVH::BVHNode& ch = src[i];
			detail::SetPairBox( out, c, ch );
			if (ch.isLeaf() || ( asLeaf && asLeaf[i] ))
			{
				if (!leaf( i, out.child[c], out.count[c] )) return done( false );
				continue;
			}
			if (usedNodes >= allocatedNodes || sp >= TINYBVH_MAX_DEPTH + 2) return done( false );
			out.child[c] = usedNodes, out.count[c] = 0;
			stack[sp++] = { i, usedNodes++ };
		}
	}
	return done( true );
}

namespace detail {

// A Ref is a node index or a leaf (count > 0); the root box is the source's. BLOCKS: triangle
// leaves, whose blocks the primitive test takes as one (Leaf gives count 1: the leaf's first
// block); else custom geometry, a leaf over primitive references.
template <uint32_t OCT, bool BLOCKS> struct SoATreeT  // for rays of octant OCT (see WithOctant)
{
	const BVH_SoA::BVHNode* nodes;
	const uint32_t* primIdx;
	const BVH::BVHNode* root;
	uint32_t rootCount;
	struct Ref { uint32_t index, count; };
	TINYBVH_INLINE bool Root( const RayQuery& q, float tmax, Ref& r ) const { r = { 0, rootCount }; return BoxEntry( *root, q, tmax ) != kMiss; }
	TINYBVH_INLINE bool Leaf( Ref r, uint32_t& first, uint32_t& count ) const
	{
		first = r.index, count = BLOCKS ? r.count != 0 : r.count;
		return r.count > 0;
	}
	TINYBVH_INLINE uint32_t Prim( uint32_t i ) const { return primIdx[i]; }
	// One level per step: both child boxes are in the node, one pair test. (Two levels per step, as
	// the BVH takes them, three nodes read per step: 4-13% slower over the collapsed tree,
	// tinybvh_bench_ab on bunny and samurai_monastry, primary, shadow and diffuse rays.)
	TINYBVH_INLINE uint32_t Children( Ref r, const RayQuery& q, float tmax, Ref& c1, float& d1, Ref& c2, float& d2 ) const
	{
		const BVH_SoA::BVHNode& n = nodes[r.index];
		c1 = { n.child[0], n.count[0] }, c2 = { n.child[1], n.count[1] };
#if TINYBVH_SSE
		__m128 axes[3], hit;
		NearFarAxes<OCT>( n.xxxx, n.yyyy, n.zzzz, q, axes );
		const __m128 m = PairEntries( axes, q, PairLimit( tmax ), hit );
		d1 = _mm_cvtss_f32( m ), d2 = _mm_cvtss_f32( _mm_movehl_ps( m, m ) );
		return (uint32_t)_mm_movemask_ps( hit ) & ( kEnter1 | kEnter2 );
#else
		const float b1[8] = { n.xxxx[0], n.yyyy[0], n.zzzz[0], 0, n.xxxx[1], n.yyyy[1], n.zzzz[1], 0 };
		const float b2[8] = { n.xxxx[2], n.yyyy[2], n.zzzz[2], 0, n.xxxx[3], n.yyyy[3], n.zzzz[3], 0 };
		d1 = BoxEntryT( b1, q, tmax ), d2 = BoxEntryT( b2, q, tmax );
		return ( d1 != kMiss ? kEnter1 : 0 ) | ( d2 != kMiss ? kEnter2 : 0 );
#endif
	}
};

// Triangles: TraverseTree with the leaf blocks' test (LeafHit), closest or any hit.
template <bool ANY_HIT, uint32_t OCT, class RayT> TINYBVH_INLINE int32_t SoABlocksHit( const BVH_SoA& s, RayT& ray )
{
	RayQuery q;
	if (s.idxCount == 0 || !SetupQuery( ray, q )) return 0;
	LaneQuery lanes;
	FillLaneQuery( q, lanes );
	float tmax = ray.hit.t, u = 0, v = 0;
	uint32_t prim = 0;
	bool found;
	const SoATreeT<OCT, true> tree{ s.bvhNode, s.bvh.primIdx, s.bvh.bvhNode, s.rootCount };
	const int32_t steps = TraverseTree<ANY_HIT>( tree, q, tmax, [&]( uint32_t first, float& t ) {
		return LeafHit<ANY_HIT>( s.block + first, lanes, t, u, v, prim );
	}, found );
	if constexpr (!ANY_HIT) if (found) StoreHit( ray, prim, tmax, u, v );
	return ANY_HIT ? (int32_t)found : steps;
}

} // namespace detail

int32_t BVH_SoA::Intersect( Ray& ray ) const
{
	if (usedNodes == 0) return 0;
	if (block) return detail::WithOctant( ray, [&]( auto oct ) { return detail::SoABlocksHit<false, oct.value>( *this, ray ); } );
	// Custom geometry: one instantiation, signs read at run time.
	const detail::SoATreeT<detail::kAnyOctant, false> tree{ bvhNode, bvh.primIdx, bvh.bvhNode, rootCount };
	return detail::ClosestHit( bvh, detail::IndexedFetch{ { bvh.verts, bvh.vertIdx }, bvh.primIdx }, tree, ray );
}

bool BVH_SoA::IsOccluded( const Ray& ray ) const
{
	if (usedNodes == 0) return false;
	if (block) return detail::WithOctant( ray, [&]( auto oct ) { return detail::SoABlocksHit<true, oct.value>( *this, ray ) != 0; } );
	const detail::SoATreeT<detail::kAnyOctant, false> tree{ bvhNode, bvh.primIdx, bvh.bvhNode, rootCount };
	return detail::AnyHit( bvh, detail::IndexedFetch{ { bvh.verts, bvh.vertIdx }, bvh.primIdx }, tree, ray );
}

// ==== [trav.gpu] ===================================================================================
// The traversals of the three GPU layouts and of TLAS_GPU (the BVH_GPU walk over instances, each
// tracing its BLAS in any of the three), written once in the common subset of C++ and OpenCL C:
// kernels/tinybvh_cl.h prepends the "[gpu.shared.trav]" block to the kernels, and the CPU
// Intersect / IsOccluded below call the very same functions, so the CPU reference cannot drift from
// the kernels. Closest hit and any hit are one body each (anyHit is a constant after inlining).
// Robustness as in [trav.common]: rays with a NaN/inf component or a zero direction miss; IEEE
// reciprocals (+-inf for +-0) and NaN-dropping fmin/fmax make zero direction components safe; exits
// are widened by 2 gamma(3); the triangle test is Woop et al.'s watertight test in float, its edge
// functions exactly antisymmetric (no FMA contraction: the kernels compile with FP_CONTRACT OFF;
// here the products are exact in double), so no ray slips through a shared edge.

namespace detail {

// C++ versions of the helpers the shared block uses (the OpenCL ones: kernels/tinybvh_prelude.cl).
#define TINYBVH_GPU_GLOBAL
inline float tbvh_fmin( const float a, const float b ) { return std::fmin( a, b ); }  // drops a NaN operand
inline float tbvh_fmax( const float a, const float b ) { return std::fmax( a, b ); }
inline float tbvh_fabs( const float a ) { return std::fabs( a ); }
inline int tbvh_isfinite( const float a ) { return std::isfinite( a ) ? 1 : 0; }
inline uint32_t tbvh_as_uint( const float f ) { uint32_t u; memcpy( &u, &f, 4 ); return u; }
inline float tbvh_as_float( const uint32_t u ) { float f; memcpy( &f, &u, 4 ); return f; }
inline uint32_t tbvh_popc( uint32_t x ) { uint32_t n = 0; for (; x; x &= x - 1) n++; return n; }
inline uint32_t tbvh_msb( uint32_t x ) { uint32_t n = 0; while (x >>= 1) n++; return n; }  // x != 0
inline float tbvh_edge( const float a, const float b, const float c, const float d ) { return (float)( (double)a * b - (double)c * d ); }

// [gpu.shared.trav] begin
/// Per-ray constants: origin, IEEE reciprocal direction, which slab plane is near, the watertight
/// shear (kx, ky, kz, sx, sy, sz) and, for CWBVH, 7 - the octant of the direction.
typedef struct GPUQuery
{
	float o[3], rd[3], sx, sy, sz;
	uint32_t neg[3], kx, ky, kz, octinv;
} GPUQuery;

/// 0 for rays that must miss (NaN/inf component, zero direction).
static inline int tinybvh_gpu_setup( const float ox, const float oy, const float oz, const float dx, const float dy,
	const float dz, GPUQuery* q )
{
	if (!( tbvh_isfinite( ox ) && tbvh_isfinite( oy ) && tbvh_isfinite( oz ) && tbvh_isfinite( dx ) && tbvh_isfinite( dy ) &&
		tbvh_isfinite( dz ) ) || ( dx == 0 && dy == 0 && dz == 0 )) return 0;
	const float d[3] = { dx, dy, dz };
	q->o[0] = ox, q->o[1] = oy, q->o[2] = oz;
	for (uint32_t a = 0; a < 3; a++) q->rd[a] = 1.0f / d[a], q->neg[a] = tbvh_as_uint( d[a] ) >> 31;
	const float ax = tbvh_fabs( dx ), ay = tbvh_fabs( dy ), az = tbvh_fabs( dz );
	q->kz = ax > ay ? ( ax > az ? 0 : 2 ) : ( ay > az ? 1 : 2 );
	q->kx = q->kz == 2 ? 0 : q->kz + 1, q->ky = q->kx == 2 ? 0 : q->kx + 1;
	if (d[q->kz] < 0) { const uint32_t k = q->kx; q->kx = q->ky, q->ky = k; }  // keep the winding
	q->sz = 1.0f / d[q->kz], q->sx = d[q->kx] * q->sz, q->sy = d[q->ky] * q->sz;
	q->octinv = 7 - ( ( q->neg[0] << 2 ) | ( q->neg[1] << 1 ) | q->neg[2] );
	return 1;
}

/// Entry distance of the box, or INFINITY when the ray misses it or enters at or beyond tmax.
static inline float tinybvh_gpu_box( const float lx, const float ly, const float lz, const float hx, const float hy,
	const float hz, const GPUQuery* q, const float tmax )
{
	const float txn = ( ( q->neg[0] ? hx : lx ) - q->o[0] ) * q->rd[0], txf = ( ( q->neg[0] ? lx : hx ) - q->o[0] ) * q->rd[0];
	const float tyn = ( ( q->neg[1] ? hy : ly ) - q->o[1] ) * q->rd[1], tyf = ( ( q->neg[1] ? ly : hy ) - q->o[1] ) * q->rd[1];
	const float tzn = ( ( q->neg[2] ? hz : lz ) - q->o[2] ) * q->rd[2], tzf = ( ( q->neg[2] ? lz : hz ) - q->o[2] ) * q->rd[2];
	const float tnear = tbvh_fmax( tbvh_fmax( tbvh_fmax( txn, tyn ), tzn ), 0.0f );
	const float tfar = tbvh_fmin( tbvh_fmin( tbvh_fmin( txf, tyf ), tzf ), INFINITY ) * 1.0000004f;
	return ( tnear <= tfar && tnear < tmax ) ? tnear : INFINITY;
}

/// Watertight ray/triangle test (Woop, Benthin, Wald 2013); on a hit at 0 < t < hit->t, writes hit.
static inline int tinybvh_gpu_triangle( TINYBVH_GPU_GLOBAL const GPUTriangle* tri, const GPUQuery* q, GPUHit* hit )
{
	TINYBVH_GPU_GLOBAL const float* p0 = &tri->v0x;
	TINYBVH_GPU_GLOBAL const float* p1 = &tri->v1x;
	TINYBVH_GPU_GLOBAL const float* p2 = &tri->v2x;
	const float okx = q->o[q->kx], oky = q->o[q->ky], okz = q->o[q->kz];
	const float az = p0[q->kz] - okz, bz = p1[q->kz] - okz, cz = p2[q->kz] - okz;
	const float ax = p0[q->kx] - okx - q->sx * az, ay = p0[q->ky] - oky - q->sy * az;
	const float bx = p1[q->kx] - okx - q->sx * bz, by = p1[q->ky] - oky - q->sy * bz;
	const float cx = p2[q->kx] - okx - q->sx * cz, cy = p2[q->ky] - oky - q->sy * cz;
	const float U = tbvh_edge( cx, by, cy, bx ), V = tbvh_edge( ax, cy, ay, cx ), W = tbvh_edge( bx, ay, by, ax );
	if (( U < 0 || V < 0 || W < 0 ) && ( U > 0 || V > 0 || W > 0 )) return 0;  // outside an edge
	const float det = U + V + W;
	if (det == 0) return 0;  // degenerate, or the ray lies in the triangle's plane
	const float t = ( U * az + V * bz + W * cz ) * q->sz / det;
	if (!( t > 0 && t < hit->t )) return 0;
	hit->t = t, hit->u = V / det, hit->v = W / det, hit->prim = tri->prim;
	return 1;
}

/// Triangles from tri on, at most count, up to and including the first with last != 0.
static inline int tinybvh_gpu_leaf( TINYBVH_GPU_GLOBAL const GPUTriangle* tri, const uint32_t count, const GPUQuery* q,
	const int anyHit, GPUHit* hit )
{
	int found = 0;
	for (uint32_t i = 0; i < count; i++)
	{
		if (tinybvh_gpu_triangle( tri + i, q, hit )) { found = 1; if (anyHit) return 1; }
		if (tri[i].last) break;
	}
	return found;
}

/// Pops the nearest-pushed entry that starts before tmax; 0 when the stack runs empty.
static inline int tinybvh_gpu_pop( const uint32_t* stackNode, const float* stackDist, uint32_t* sp, uint32_t* node,
	const float tmax )
{
	while (*sp > 0) { *sp -= 1; if (stackDist[*sp] < tmax) { *node = stackNode[*sp]; return 1; } }
	return 0;
}

/// Grid spacing 2^(e - 127) of a quantised node from its exponent byte (0: spacing 0, a flat axis).
static inline float tinybvh_gpu_scale( const uint32_t e, const uint32_t axis ) { return tbvh_as_float( ( ( e >> ( 8 * axis ) ) & 255 ) << 23 ); }
/// Plane q (byte 'slot' of the word) of a quantised node: p + q * scale, exact product, one rounding.
static inline float tinybvh_gpu_plane( const float p, const uint32_t word, const uint32_t slot, const float scale )
{
	return p + (float)( ( word >> ( 8 * slot ) ) & 255 ) * scale;
}

/// The walk over a tree of BVH_GPU nodes (Aila and Laine 2009; a BLAS or the TLAS of TLAS_GPU): the
/// stack of (node, entry distance), the node being visited, and of its two children the entry
/// distances d (INFINITY: missed or beyond tmax), refs c and leaf counts cnt (0: interior).
typedef struct GPUWalk2
{
	uint32_t stackNode[GPU_STACK_BVH2];
	float stackDist[GPU_STACK_BVH2], d[2];
	uint32_t sp, node, c[2], cnt[2];
} GPUWalk2;

/// Visits w->node: tests its two child boxes.
static inline void tinybvh_gpu_visit2( TINYBVH_GPU_GLOBAL const GPUNode2* nodes, const GPUQuery* q, const float tmax, GPUWalk2* w )
{
	TINYBVH_GPU_GLOBAL const GPUNode2* n = nodes + w->node;
	w->d[0] = tinybvh_gpu_box( n->lminx, n->lminy, n->lminz, n->lmaxx, n->lmaxy, n->lmaxz, q, tmax );
	w->d[1] = tinybvh_gpu_box( n->rminx, n->rminy, n->rminz, n->rmaxx, n->rmaxy, n->rmaxz, q, tmax );
	w->c[0] = n->left, w->c[1] = n->right, w->cnt[0] = n->leftCount, w->cnt[1] = n->rightCount;
}

/// After the leaf children of the visited node were handled: descends into the nearer interior child
/// that still starts before tmax and pushes the other, or pops. 0 when the walk is done.
static inline int tinybvh_gpu_next2( GPUWalk2* w, const float tmax )
{
	float d1 = w->cnt[0] == 0 && w->d[0] < tmax ? w->d[0] : INFINITY, d2 = w->cnt[1] == 0 && w->d[1] < tmax ? w->d[1] : INFINITY;
	uint32_t c1 = w->c[0], c2 = w->c[1];
	if (d2 < d1) { const float t = d1; d1 = d2, d2 = t; const uint32_t k = c1; c1 = c2, c2 = k; }
	if (d1 == INFINITY) return tinybvh_gpu_pop( w->stackNode, w->stackDist, &w->sp, &w->node, tmax );
	w->node = c1;
	if (d2 != INFINITY) w->stackNode[w->sp] = c2, w->stackDist[w->sp] = d2, w->sp++;
	return 1;
}

/// BVH_GPU: ordered, with a stack of (node, entry distance). hit->t is the query distance on entry;
/// a hit sets hit->prim. Returns the number of nodes visited.
static inline uint32_t tinybvh_gpu_trace_bvh2( TINYBVH_GPU_GLOBAL const GPUNode2* nodes, TINYBVH_GPU_GLOBAL const GPUTriangle* tris,
	const GPUQuery* q, const int anyHit, GPUHit* hit )
{
	GPUWalk2 w;
	uint32_t steps = 0;
	w.sp = 0, w.node = 0;
	do
	{
		steps++, tinybvh_gpu_visit2( nodes, q, hit->t, &w );
		for (uint32_t k = 0; k < 2; k++)  // leaf children: intersected right away
			if (w.cnt[k] > 0 && w.d[k] < hit->t && tinybvh_gpu_leaf( tris + w.c[k], w.cnt[k], q, anyHit, hit ) && anyHit) return steps;
	} while (tinybvh_gpu_next2( &w, hit->t ));
	return steps;
}

/// BVH4_GPU: data is the block buffer (4 floats per block). Leaf children first, then the hit
/// interior children nearest first (the others pushed, farthest first).
static inline uint32_t tinybvh_gpu_trace_bvh4( TINYBVH_GPU_GLOBAL const float* data, const GPUQuery* q, const int anyHit, GPUHit* hit )
{
	uint32_t stackNode[GPU_STACK_BVH4];
	float stackDist[GPU_STACK_BVH4];
	uint32_t sp = 0, node = 0, steps = 0;
	while (1)
	{
		steps++;
		TINYBVH_GPU_GLOBAL const GPUNode4* n = (TINYBVH_GPU_GLOBAL const GPUNode4*)( data + 4 * (size_t)node );
		const float sx = tinybvh_gpu_scale( n->e, 0 ), sy = tinybvh_gpu_scale( n->e, 1 ), sz = tinybvh_gpu_scale( n->e, 2 );
		float dist[4];
		uint32_t child[4], count = 0;
		for (uint32_t i = 0; i < 4; i++)
		{
			const uint32_t c = n->child[i];
			if (c == 0) continue;
			const float d = tinybvh_gpu_box( tinybvh_gpu_plane( n->px, n->qlo[0], i, sx ), tinybvh_gpu_plane( n->py, n->qlo[1], i, sy ),
				tinybvh_gpu_plane( n->pz, n->qlo[2], i, sz ), tinybvh_gpu_plane( n->px, n->qhi[0], i, sx ),
				tinybvh_gpu_plane( n->py, n->qhi[1], i, sy ), tinybvh_gpu_plane( n->pz, n->qhi[2], i, sz ), q, hit->t );
			if (!( d < hit->t )) continue;
			if (c & 0x80000000u)  // leaf
			{
				TINYBVH_GPU_GLOBAL const GPUTriangle* tri = (TINYBVH_GPU_GLOBAL const GPUTriangle*)( data + 4 * (size_t)( c & 0x7fffffffu ) );
				if (tinybvh_gpu_leaf( tri, 0xffffffffu, q, anyHit, hit ) && anyHit) return steps;
				continue;
			}
			uint32_t j = count++;  // insertion: dist ascending
			while (j > 0 && dist[j - 1] > d) dist[j] = dist[j - 1], child[j] = child[j - 1], j--;
			dist[j] = d, child[j] = c;
		}
		while (count > 0 && !( dist[count - 1] < hit->t )) count--;  // a leaf may have lowered hit->t
		if (count == 0) { if (!tinybvh_gpu_pop( stackNode, stackDist, &sp, &node, hit->t )) break; continue; }
		for (uint32_t j = count - 1; j > 0; j--) stackNode[sp] = child[j], stackDist[sp] = dist[j], sp++;
		node = child[0];
	}
	return steps;
}

/// BVH8_CWBVH (Ylitie et al. 2017, algorithm 1): a node group is (base index, bits): bits 24..31 the
/// hit interior children still to visit (as 24 + slot ^ octinv: the highest bit is the nearest),
/// bits 0..7 the imask of their parent; a triangle group is (base index, one bit per triangle).
static inline uint32_t tinybvh_gpu_trace_cwbvh( TINYBVH_GPU_GLOBAL const GPUNodeCW* nodes, TINYBVH_GPU_GLOBAL const GPUTriangle* tris,
	const GPUQuery* q, const int anyHit, GPUHit* hit )
{
	uint32_t stackBase[GPU_STACK_CWBVH], stackBits[GPU_STACK_CWBVH];
	uint32_t sp = 0, steps = 0, nodeBase = 0, nodeBits = 0x80000000u, triBase = 0, triBits = 0;  // the root: slot 7 ^ octinv
	while (1)
	{
		if (nodeBits > 0x00ffffffu)  // descend into the nearest remaining interior child
		{
			const uint32_t bit = tbvh_msb( nodeBits ), imask = nodeBits & 255;
			nodeBits &= ~( 1u << bit );
			if (nodeBits > 0x00ffffffu) stackBase[sp] = nodeBase, stackBits[sp] = nodeBits, sp++;
			const uint32_t slot = ( bit - 24 ) ^ q->octinv;
			TINYBVH_GPU_GLOBAL const GPUNodeCW* n = nodes + nodeBase + tbvh_popc( imask & ~( 0xffffffffu << slot ) );
			steps++;
			const float sx = tinybvh_gpu_scale( n->eimask, 0 ), sy = tinybvh_gpu_scale( n->eimask, 1 ), sz = tinybvh_gpu_scale( n->eimask, 2 );
			uint32_t hits = 0;
			for (uint32_t i = 0; i < 8; i++)
			{
				const uint32_t w = i >> 2, s = i & 3, meta = ( n->meta[w] >> ( 8 * s ) ) & 255;
				if (meta == 0) continue;
				const float d = tinybvh_gpu_box( tinybvh_gpu_plane( n->px, n->q[w], s, sx ), tinybvh_gpu_plane( n->py, n->q[2 + w], s, sy ),
					tinybvh_gpu_plane( n->pz, n->q[4 + w], s, sz ), tinybvh_gpu_plane( n->px, n->q[6 + w], s, sx ),
					tinybvh_gpu_plane( n->py, n->q[8 + w], s, sy ), tinybvh_gpu_plane( n->pz, n->q[10 + w], s, sz ), q, hit->t );
				if (!( d < hit->t )) continue;
				const uint32_t inner = ( meta & 0x18 ) == 0x18;  // 24 + slot; leaf offsets stay below 24
				hits |= ( meta >> 5 ) << ( inner ? ( ( meta & 31 ) ^ q->octinv ) : ( meta & 31 ) );
			}
			nodeBase = n->childBase, nodeBits = ( hits & 0xff000000u ) | ( n->eimask >> 24 );
			triBase = n->triBase, triBits = hits & 0x00ffffffu;
		}
		while (triBits != 0)  // leaf triangles of the node just visited
		{
			const uint32_t b = tbvh_msb( triBits );
			triBits &= ~( 1u << b );
			if (tinybvh_gpu_triangle( tris + triBase + b, q, hit ) && anyHit) return steps;
		}
		if (nodeBits <= 0x00ffffffu)  // pop
		{
			if (sp == 0) break;
			sp--, nodeBase = stackBase[sp], nodeBits = stackBits[sp];
		}
	}
	return steps;
}

/// One instance of a TLAS_GPU: the world ray (o, d) moved into object space by invTransform, the
/// direction not renormalised (so t stays the world t), traced through the instance's BLAS in its
/// layout. A closer hit (anyHit: any hit) sets *inst to the instance index. Returns nodes visited.
static inline uint32_t tinybvh_gpu_instance( TINYBVH_GPU_GLOBAL const GPUInstance* in, TINYBVH_GPU_GLOBAL const GPUBLAS* blases,
	TINYBVH_GPU_GLOBAL const float* data, const float* o, const float* d, const uint32_t mask, const int anyHit, GPUHit* hit, uint32_t* inst )
{
	if (( in->mask & mask ) == 0) return 0;
	TINYBVH_GPU_GLOBAL const float* m = in->invTransform;
	GPUQuery q;
	if (!tinybvh_gpu_setup( m[0] * o[0] + m[1] * o[1] + m[2] * o[2] + m[3], m[4] * o[0] + m[5] * o[1] + m[6] * o[2] + m[7],
		m[8] * o[0] + m[9] * o[1] + m[10] * o[2] + m[11], m[0] * d[0] + m[1] * d[1] + m[2] * d[2], m[4] * d[0] + m[5] * d[1] + m[6] * d[2],
		m[8] * d[0] + m[9] * d[1] + m[10] * d[2], &q )) return 0;
	const GPUBLAS b = blases[in->blas];
	TINYBVH_GPU_GLOBAL const float* nodes = data + 4 * (size_t)b.nodeBlock;
	TINYBVH_GPU_GLOBAL const GPUTriangle* tris = (TINYBVH_GPU_GLOBAL const GPUTriangle*)( data + 4 * (size_t)b.triBlock );
	const float before = hit->t;
	uint32_t steps;
	if (b.layout == GPU_BLAS_BVH4) steps = tinybvh_gpu_trace_bvh4( nodes, &q, anyHit, hit );
	else if (b.layout == GPU_BLAS_CWBVH) steps = tinybvh_gpu_trace_cwbvh( (TINYBVH_GPU_GLOBAL const GPUNodeCW*)nodes, tris, &q, anyHit, hit );
	else steps = tinybvh_gpu_trace_bvh2( (TINYBVH_GPU_GLOBAL const GPUNode2*)nodes, tris, &q, anyHit, hit );
	if (hit->t < before) *inst = in->inst;
	return steps;
}

/// TLAS_GPU: the BVH_GPU loop over the TLAS, whose leaves are runs of instances. q: the world ray
/// (o, d) set up; hit->t the query distance on entry; *inst 0xFFFFFFFF on entry, the hit's instance
/// after. Returns the TLAS and BLAS nodes visited.
static inline uint32_t tinybvh_gpu_trace_tlas( TINYBVH_GPU_GLOBAL const GPUNode2* nodes, TINYBVH_GPU_GLOBAL const GPUInstance* instances,
	TINYBVH_GPU_GLOBAL const GPUBLAS* blases, TINYBVH_GPU_GLOBAL const float* data, const float* o, const float* d, const uint32_t mask,
	const GPUQuery* q, const int anyHit, GPUHit* hit, uint32_t* inst )
{
	GPUWalk2 w;
	uint32_t steps = 0;
	w.sp = 0, w.node = 0;
	do
	{
		steps++, tinybvh_gpu_visit2( nodes, q, hit->t, &w );
		for (uint32_t k = 0; k < 2; k++)  // leaf children: their instances right away
			for (uint32_t i = 0; w.cnt[k] > 0 && w.d[k] < hit->t && i < w.cnt[k]; i++)
			{
				steps += tinybvh_gpu_instance( instances + w.c[k] + i, blases, data, o, d, mask, anyHit, hit, inst );
				if (anyHit && *inst != 0xffffffffu) return steps;
			}
	} while (tinybvh_gpu_next2( &w, hit->t ));
	return steps;
}
// [gpu.shared.trav] end
#undef TINYBVH_GPU_GLOBAL

// What the CPU references of the three layouts share: the query, the hit record, the result.
template <class Trace> int32_t GPUClosest( Ray& ray, const bool ready, Trace&& trace )
{
	GPUQuery q;
	if (!ready || !tinybvh_gpu_setup( ray.O.x, ray.O.y, ray.O.z, ray.D.x, ray.D.y, ray.D.z, &q )) return 0;
	GPUHit hit = { ray.hit.t, 0, 0, 0xffffffffu };
	const int32_t steps = (int32_t)trace( &q, 0, &hit );
	if (hit.prim != 0xffffffffu) StoreHit( ray, hit.prim, hit.t, hit.u, hit.v );
	return steps;
}
template <class Trace> bool GPUAnyHit( const Ray& ray, const bool ready, Trace&& trace )
{
	GPUQuery q;
	if (!ready || !tinybvh_gpu_setup( ray.O.x, ray.O.y, ray.O.z, ray.D.x, ray.D.y, ray.D.z, &q )) return false;
	GPUHit hit = { ray.hit.t, 0, 0, 0xffffffffu };
	trace( &q, 1, &hit );
	return hit.prim != 0xffffffffu;
}

} // namespace detail

int32_t BVH_GPU::Intersect( Ray& ray ) const
{
	return detail::GPUClosest( ray, bvhNode && idxCount, [&]( const detail::GPUQuery* q, int any, GPUHit* h ) { return detail::tinybvh_gpu_trace_bvh2( bvhNode, tris, q, any, h ); } );
}
bool BVH_GPU::IsOccluded( const Ray& ray ) const
{
	return detail::GPUAnyHit( ray, bvhNode && idxCount, [&]( const detail::GPUQuery* q, int any, GPUHit* h ) { return detail::tinybvh_gpu_trace_bvh2( bvhNode, tris, q, any, h ); } );
}
int32_t BVH4_GPU::Intersect( Ray& ray ) const
{
	return detail::GPUClosest( ray, bvh4Data && idxCount, [&]( const detail::GPUQuery* q, int any, GPUHit* h ) { return detail::tinybvh_gpu_trace_bvh4( &bvh4Data->x, q, any, h ); } );
}
bool BVH4_GPU::IsOccluded( const Ray& ray ) const
{
	return detail::GPUAnyHit( ray, bvh4Data && idxCount, [&]( const detail::GPUQuery* q, int any, GPUHit* h ) { return detail::tinybvh_gpu_trace_bvh4( &bvh4Data->x, q, any, h ); } );
}
int32_t BVH8_CWBVH::Intersect( Ray& ray ) const
{
	return detail::GPUClosest( ray, bvh8Node && idxCount, [&]( const detail::GPUQuery* q, int any, GPUHit* h ) { return detail::tinybvh_gpu_trace_cwbvh( bvh8Node, bvh8Tris, q, any, h ); } );
}
bool BVH8_CWBVH::IsOccluded( const Ray& ray ) const
{
	return detail::GPUAnyHit( ray, bvh8Node && idxCount, [&]( const detail::GPUQuery* q, int any, GPUHit* h ) { return detail::tinybvh_gpu_trace_cwbvh( bvh8Node, bvh8Tris, q, any, h ); } );
}

// ==== [tlas] =======================================================================================
// Instancing: a TLAS is a BVH over the world boxes of BLASInstances, built by the binned builder
// (the instances' boxes are its build input) and traced by the loop of [trav.bvh]; its "primitive
// test" moves the ray into the instance's object space and traces the BLAS through VisitBLAS, the
// one place that knows the layouts a BLAS may have. Also BVH::IntersectSphere.

namespace detail {

template <> const int InstIdxBitsCheck<INST_IDX_BITS>::value = INST_IDX_BITS;

// True when all n values are finite: x * 0 is 0 for a finite x and NaN for inf or NaN, so one sum
// tells, without a branch per value (Update checks 24 values per instance). Like std::isfinite, it
// needs IEEE arithmetic: -ffast-math (finite-math-only) may fold it to true.
template <class T> inline bool AllFinite( const T* v, int n )
{
	T z = 0;
	for (int i = 0; i < n; i++) z += v[i] * (T)0;
	return z == 0;
}

// 4x4 inverse by cofactors, in double. Only affine matrices (last row 0 0 0 1) are accepted: the
// traversal moves rays as affine maps (ObjectRay). False when singular (|det| tiny against the
// scale of the 3x3 part) or when anything is not finite.
template <class T> inline bool InvertAffine( const T* m, T* inv )
{
	if (!AllFinite( m, 12 ) || m[12] != 0 || m[13] != 0 || m[14] != 0 || m[15] != 1) return false;
	const double a = m[0], b = m[1], c = m[2], d = m[4], e = m[5], f = m[6], g = m[8], h = m[9], k = m[10];
	const double A = e * k - f * h, B = f * g - d * k, C = d * h - e * g;
	const double det = a * A + b * B + c * C;
	double s = 0;
	for (int i = 0; i < 11; i++) if (( i & 3 ) != 3) s = std::max( s, std::fabs( (double)m[i] ) );
	if (!( std::fabs( det ) > 1e-12 * s * s * s )) return false;
	// Straight into named doubles, converted once: a double[12] on the stack, read back as vector
	// conversions, stalled on store forwarding (Update: 90 -> 57 ns per instance, 1 thread).
	const double r = 1.0 / det, tx = m[3], ty = m[7], tz = m[11];
	const double i0 = A * r, i1 = ( c * h - b * k ) * r, i2 = ( b * f - c * e ) * r;
	const double i4 = B * r, i5 = ( a * k - c * g ) * r, i6 = ( c * d - a * f ) * r;
	const double i8 = C * r, i9 = ( b * g - a * h ) * r, i10 = ( a * e - b * d ) * r;
	const T out[12] = { (T)i0, (T)i1, (T)i2, (T)-( i0 * tx + i1 * ty + i2 * tz ),  // translation: -R^-1 t
		(T)i4, (T)i5, (T)i6, (T)-( i4 * tx + i5 * ty + i6 * tz ), (T)i8, (T)i9, (T)i10, (T)-( i8 * tx + i9 * ty + i10 * tz ) };
	if (!AllFinite( out, 12 )) return false;  // a float inverse can overflow
	for (int i = 0; i < 12; i++) inv[i] = out[i];
	inv[12] = inv[13] = inv[14] = 0, inv[15] = 1;
	return true;
}

// World box of an object box under an affine m (Arvo 1990, "Transforming Axis-Aligned Bounding
// Boxes", Graphics Gems): per output axis, the translation plus the smaller / larger product per term.
template <class T, class V> inline void TransformBox( const T* m, const V& bmin, const V& bmax, V& omin, V& omax )
{
	for (int row = 0; row < 3; row++)
	{
		T lo = m[row * 4 + 3], hi = lo;
		for (int col = 0; col < 3; col++)
		{
			const T p = m[row * 4 + col] * bmin[col], q = m[row * 4 + col] * bmax[col];
			lo += std::min( p, q ), hi += std::max( p, q );
		}
		omin[row] = lo, omax[row] = hi;
	}
}

inline const BVH& BaseBVH( const BVH& b ) { return b; }
inline const BVH& BaseBVH( const BVH_SoA& b ) { return b.bvh; }
template <int W> inline const BVH& BaseBVH( const WideCPU<W>& b ) { return b.bvh; }

// The one dispatch over BLAS layouts (STYLE.md section 5): f( layout ) for the supported ones,
// fallback otherwise. Adding a layout: one case here (it needs Intersect, IsOccluded, BaseBVH).
template <class Ret, class F> TINYBVH_INLINE Ret VisitBLAS( const BVHBase* b, Ret fallback, F&& f )
{
	switch (b->layout)
	{
	case BVHBase::LAYOUT_BVH: return f( *static_cast<const BVH*>( b ) );
	case BVHBase::LAYOUT_BVH_SOA: return f( *static_cast<const BVH_SoA*>( b ) );
	case BVHBase::LAYOUT_BVH4_CPU: return f( *static_cast<const BVH4_CPU*>( b ) );
	case BVHBase::LAYOUT_BVH8_CPU: return f( *static_cast<const BVH8_CPU*>( b ) );
	default: return fallback;  // BVH_Double goes under a double TLAS; GPU / verbose layouts: no CPU BLAS
	}
}

inline void SetInstance( Intersection& hit, uint32_t inst )
{
#if INST_IDX_BITS == 32
	hit.inst = inst;
#else
	hit.prim = ( hit.prim & ( ( 1u << ( 32 - INST_IDX_BITS ) ) - 1 ) ) | ( inst << ( 32 - INST_IDX_BITS ) );
#endif
}

// The ray in an instance's object space: O and D through invTransform (affine: Update accepts no
// other), D not renormalised (so t is the world t), rD recomputed. Float (BLASInstance) and double
// (BLASInstanceEx). With SSE the lanes are the matrix columns: the products and sums of the scalar
// form in its order, 3 divisions in one (callgrind: 1% fewer instructions per TLAS ray).
inline Ray ObjectRay( const Ray& ray, const BLASInstance& b, uint32_t i )
{
	Ray r;
	const float* m = b.invTransform.cell;
#if TINYBVH_SSE
	__m128 c0 = _mm_loadu_ps( m ), c1 = _mm_loadu_ps( m + 4 ), c2 = _mm_loadu_ps( m + 8 ), c3 = _mm_setzero_ps();
	_MM_TRANSPOSE4_PS( c0, c1, c2, c3 );  // columns; c3 is the translation
	auto rotate = [&]( const bvhvec3& v ) {
		return _mm_add_ps( _mm_add_ps( _mm_mul_ps( c0, _mm_set1_ps( v.x ) ), _mm_mul_ps( c1, _mm_set1_ps( v.y ) ) ), _mm_mul_ps( c2, _mm_set1_ps( v.z ) ) );
	};
	const __m128 d = rotate( ray.D );
	alignas( 16 ) float o4[4], d4[4], r4[4];
	_mm_store_ps( o4, _mm_add_ps( rotate( ray.O ), c3 ) ), _mm_store_ps( d4, d ), _mm_store_ps( r4, _mm_div_ps( _mm_set1_ps( 1 ), d ) );
	r.O = bvhvec3( o4[0], o4[1], o4[2] ), r.D = bvhvec3( d4[0], d4[1], d4[2] ), r.rD = bvhvec3( r4[0], r4[1], r4[2] );
#else
	const bvhvec3 &o = ray.O, &d = ray.D;
	r.O = bvhvec3( m[0] * o.x + m[1] * o.y + m[2] * o.z + m[3], m[4] * o.x + m[5] * o.y + m[6] * o.z + m[7], m[8] * o.x + m[9] * o.y + m[10] * o.z + m[11] );
	r.D = bvhvec3( m[0] * d.x + m[1] * d.y + m[2] * d.z, m[4] * d.x + m[5] * d.y + m[6] * d.z, m[8] * d.x + m[9] * d.y + m[10] * d.z );
	r.rD = bvhvec3( 1.0f / r.D.x, 1.0f / r.D.y, 1.0f / r.D.z );
#endif
	r.mask = ray.mask, r.instIdx = INST_IDX_BITS == 32 ? i : i << ( ( 32 - INST_IDX_BITS ) & 31 );
	return r;
}

// A BLAS entered from the TLAS after its root bounds passed (TraceBLAS): a BVH traces inline,
// without its own root test and the call through BVH::Intersect (TraceBVH with ROOT_TESTED;
// callgrind, 64 bunny instances: 4% fewer instructions per TLAS ray over BVH BLASes). A TLAS used
// as a BLAS and the other layouts go through their Intersect / IsOccluded.
template <bool ANY_HIT, class L> TINYBVH_INLINE int32_t EnterBLAS( const L& l, Ray& r ) { return ANY_HIT ? (int32_t)l.IsOccluded( r ) : l.Intersect( r ); }
template <bool ANY_HIT> inline int32_t EnterBLAS( const BVH& l, Ray& r )
{
	if (l.isTLAS()) return EnterBLAS<ANY_HIT, BVH>( l, r );  // the generic form above
	return TraceBVH<ANY_HIT, true>( l, r );
}

// The BLAS traced with the object ray r up to t: 0 or 1 (any hit), its steps (closest hit). The root
// bounds (the box Update transformed) are tested first, the slab test of the BLAS's own root: a third
// of the instances whose world box a ray enters are missed in object space (rotated instances, the
// TLAS benchmark), and that test is cheaper than the query set-up of a BLAS traversal.
template <bool ANY_HIT> TINYBVH_INLINE int32_t TraceBLAS( const BVHBase* blas, Ray& r, float t )
{
	return VisitBLAS( blas, 0, [&]( const auto& l ) -> int32_t {
		const BVH& base = BaseBVH( l );
		if (BoxEntryT( base.aabbMin, base.aabbMax, r.O, r.rD, t ) == Miss<float>()) return ANY_HIT ? 0 : 1;
		return EnterBLAS<ANY_HIT>( l, r );
	} );
}
#ifndef NO_DOUBLE_PRECISION_SUPPORT
inline RayEx ObjectRay( const RayEx& ray, const BLASInstanceEx& b, uint32_t i )
{
	const double* m = b.invTransform;
	RayEx r;
	const bvhdbl3 &o = ray.O, &d = ray.D;
	r.O = bvhdbl3( m[0] * o.x + m[1] * o.y + m[2] * o.z + m[3], m[4] * o.x + m[5] * o.y + m[6] * o.z + m[7], m[8] * o.x + m[9] * o.y + m[10] * o.z + m[11] );
	r.D = bvhdbl3( m[0] * d.x + m[1] * d.y + m[2] * d.z, m[4] * d.x + m[5] * d.y + m[6] * d.z, m[8] * d.x + m[9] * d.y + m[10] * d.z );
	r.rD = bvhdbl3( 1.0 / r.D.x, 1.0 / r.D.y, 1.0 / r.D.z );
	r.mask = ray.mask, r.instIdx = i;
	return r;
}
template <bool ANY_HIT> TINYBVH_INLINE int32_t TraceBLAS( const BVH_Double* blas, RayEx& r, double )
{
	return ANY_HIT ? (int32_t)blas->IsOccluded( r ) : blas->Intersect( r );
}
inline void SetInstance( IntersectionEx& hit, uint32_t inst ) { hit.inst = inst; }
#endif

// Closest hit (out: the hit record to improve) or any hit (out unused) through a TLAS (BVH or
// BVH_Double, with tree its node reader); the instance test is the "primitive" test of the loop.
template <bool ANY_HIT, class TLAS, class Tree, class RayT> inline int32_t TraverseTLAS( const TLAS& tlas, const Tree& tree,
	const RayT& ray, decltype( RayT::hit )* out, bool& found )
{
	typedef decltype( ray.hit.t ) R;
	found = false;
	typename QueryFor<RayT>::type q;
	if (!tlas.bvhNode || tlas.idxCount == 0 || !SetupQuery<false>( ray, q )) return 0;
	R tmax = ray.hit.t;
	int32_t blasSteps = 0;
	const uint32_t* primIdx = tlas.primIdx;
	const int32_t steps = TraverseTree<ANY_HIT>( tree, q, tmax, [&]( uint32_t ref, R& t ) {
		const uint32_t i = primIdx[ref];
		const auto& b = tlas.instList[i];
		if (!( b.mask & ray.mask )) return false;
		RayT r = ObjectRay( ray, b, i );
		r.hit = ANY_HIT ? ray.hit : *out, r.hit.t = t;
		if (ANY_HIT) return TraceBLAS<true>( tlas.blasList[b.blasIdx], r, t ) != 0;
		blasSteps += TraceBLAS<false>( tlas.blasList[b.blasIdx], r, t );
		if (!( r.hit.t < t )) return false;
		*out = r.hit, t = r.hit.t;
		SetInstance( *out, i );  // also for custom-geometry BLASes, whose callbacks write hit themselves
		return true;
	}, found );
	return steps + blasSteps;
}

// A TLAS's nodes again in BVH_SoA's form (both child boxes of a node in one, tested in one pair
// test), which its traversal reads: tinybvh_bench_tlas, 64 instances, 1.04-1.08x the rays per
// second of the traversal over the BVH nodes, the same hits. One allocation: this header, then the
// nodes. Made by RefreshTLASPairs after every change of a TLAS's nodes (its build, a copy, a
// Pack); without them (no memory, or nodes not in the canonical layout) the traversal reads the BVH
// nodes (one instantiation for all rays).
struct alignas( 64 ) TLASPairs
{
	uint32_t rootCount;  // > 0: the root is a leaf of that many instances
	uint32_t capacity;   // nodes the block has room for (a rebuild reuses it: no fresh pages)
	const BVH_SoA::BVHNode* Nodes() const { return reinterpret_cast<const BVH_SoA::BVHNode*>( this + 1 ); }
	BVH_SoA::BVHNode* Nodes() { return reinterpret_cast<BVH_SoA::BVHNode*>( this + 1 ); }
};

template <bool ANY_HIT> inline bool TLASTrace( const BVH& tlas, const TLASPairs* pairs, const Ray& ray, Intersection* out, int32_t& steps )
{
	bool found = false;
	if (!pairs)
	{
		steps = TraverseTLAS<ANY_HIT>( tlas, BVHTreeT<kAnyOctant>{ { tlas.bvhNode, tlas.primIdx } }, ray, out, found );
		return found;
	}
	steps = WithOctant( ray, [&]( auto oct ) {
		const SoATreeT<oct.value, false> tree{ pairs->Nodes(), tlas.primIdx, tlas.bvhNode, pairs->rootCount };
		return TraverseTLAS<ANY_HIT>( tlas, tree, ray, out, found );
	} );
	return found;
}

int32_t TLASIntersect( const BVH& tlas, const TLASPairs* pairs, Ray& ray )
{
	int32_t steps;
	TLASTrace<false>( tlas, pairs, ray, &ray.hit, steps );
	return steps;
}

bool TLASIsOccluded( const BVH& tlas, const TLASPairs* pairs, const Ray& ray )
{
	int32_t steps;
	return TLASTrace<true>( tlas, pairs, ray, nullptr, steps );
}

} // namespace detail

void BVH::RefreshTLASPairs()
{
	const bool tlas = isTLAS() && bvhNode && idxCount > 0 && usedNodes > 0;
	const uint32_t capacity = usedNodes / 2 + 1;  // one per interior node (as BVH_SoA::ConvertFrom)
	detail::TLASPairs* p = tlasPairs;
	tlasPairs = nullptr;  // (until it is made)
	if (p && ( !tlas || p->capacity < capacity )) context.free( p, context.userdata ), p = nullptr;
	if (!tlas) return;
	if (!p)
	{
		void* block = context.malloc ? context.malloc( sizeof( detail::TLASPairs ) + (size_t)capacity * sizeof( BVH_SoA::BVHNode ), context.userdata ) : nullptr;
		if (!block) return;  // no error: the traversal reads the BVH nodes instead
		p = new ( block ) detail::TLASPairs;
		p->capacity = capacity;
	}
	// The canonical layout (the root's pair at 2, every pair at an even slot, as the builders and Pack
	// make it): pair k (slots 2k, 2k + 1) becomes node k - 1, in one sequential pass (a depth-first
	// walk took 4 ms for 100000 instances, a fifth of their build; holes give nodes nothing reaches).
	// Another layout (a tree edited by hand) gets no pairs.
	bool canonical = bvhNode[0].isLeaf() || bvhNode[0].leftFirst == 2;
	p->rootCount = bvhNode[0].isLeaf() ? bvhNode[0].triCount : 0;
	BVH_SoA::BVHNode* out = p->Nodes();
	for (uint32_t k = 1; 2 * k + 1 < usedNodes && p->rootCount == 0 && canonical; k++)
		for (uint32_t c = 0; c < 2; c++)
		{
			const BVHNode& ch = bvhNode[2 * k + c];
			BVH_SoA::BVHNode& n = out[k - 1];
			detail::SetPairBox( n, c, ch );
			n.child[c] = ch.isLeaf() ? ch.leftFirst : ch.leftFirst / 2 - 1, n.count[c] = ch.triCount;
			canonical = canonical && ( ch.isLeaf() || ( ( ch.leftFirst & 1 ) == 0 && ch.leftFirst + 1 < usedNodes ) );
		}
	if (canonical) tlasPairs = p; else context.free( p, context.userdata );
}

namespace detail {

#ifndef NO_DOUBLE_PRECISION_SUPPORT
int32_t TLASIntersect( const BVH_Double& tlas, RayEx& ray )
{
	bool found;
	return TraverseTLAS<false>( tlas, DoubleTree{ tlas.bvhNode, tlas.primIdx }, ray, &ray.hit, found );
}

bool TLASIsOccluded( const BVH_Double& tlas, const RayEx& ray )
{
	bool found;
	TraverseTLAS<true>( tlas, DoubleTree{ tlas.bvhNode, tlas.primIdx }, ray, (IntersectionEx*)nullptr, found );
	return found;
}

// BVH_Double builds from a box callback without user data: the double TLAS build hands its instances
// to the callback through this (per thread: BuildFrom asks for the boxes on the calling thread).
static thread_local const BLASInstanceEx* instancesBeingBuilt = nullptr;
void InstanceBoxEx( const unsigned i, bvhdbl3& bmin, bvhdbl3& bmax )
{
	if (instancesBeingBuilt) bmin = instancesBeingBuilt[i].aabbMin, bmax = instancesBeingBuilt[i].aabbMax;
	else bmin = bvhdbl3( 1e300, 1e300, 1e300 ), bmax = bvhdbl3( -1e300, -1e300, -1e300 );  // outside a build: unusable
}
#endif

// IntersectSphere's vector (bvhdbl3 may be compiled out by NO_DOUBLE_PRECISION_SUPPORT).
struct Dbl3 { double x, y, z; };
inline Dbl3 operator+( const Dbl3& a, const Dbl3& b ) { return { a.x + b.x, a.y + b.y, a.z + b.z }; }
inline Dbl3 operator-( const Dbl3& a, const Dbl3& b ) { return { a.x - b.x, a.y - b.y, a.z - b.z }; }
inline Dbl3 operator*( const Dbl3& a, const double s ) { return { a.x * s, a.y * s, a.z * s }; }
inline double Dot( const Dbl3& a, const Dbl3& b ) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline Dbl3 ToDbl3( const bvhvec3& v ) { return { v.x, v.y, v.z }; }

// Squared distance from p to the triangle a, b, c (closest point by Voronoi regions, Ericson 2005,
// "Real-Time Collision Detection", 5.1.5), in double.
inline double PointTriangleDist2( const Dbl3& p, const Dbl3& a, const Dbl3& b, const Dbl3& c )
{
	const Dbl3 ab = b - a, ac = c - a, ap = p - a;
	auto dist2 = [&]( const Dbl3& q ) { const Dbl3 d = p - q; return Dot( d, d ); };
	const double d1 = Dot( ab, ap ), d2 = Dot( ac, ap );
	if (d1 <= 0 && d2 <= 0) return dist2( a );
	const Dbl3 bp = p - b;
	const double d3 = Dot( ab, bp ), d4 = Dot( ac, bp );
	if (d3 >= 0 && d4 <= d3) return dist2( b );
	const double vc = d1 * d4 - d3 * d2;
	if (vc <= 0 && d1 >= 0 && d3 <= 0) return dist2( a + ab * ( d1 / ( d1 - d3 ) ) );
	const Dbl3 cp = p - c;
	const double d5 = Dot( ab, cp ), d6 = Dot( ac, cp );
	if (d6 >= 0 && d5 <= d6) return dist2( c );
	const double vb = d5 * d2 - d1 * d6;
	if (vb <= 0 && d2 >= 0 && d6 <= 0) return dist2( a + ac * ( d2 / ( d2 - d6 ) ) );
	const double va = d3 * d6 - d5 * d4;
	if (va <= 0 && ( d4 - d3 ) >= 0 && ( d5 - d6 ) >= 0) return dist2( b + ( c - b ) * ( ( d4 - d3 ) / ( ( d4 - d3 ) + ( d5 - d6 ) ) ) );
	const double sum = va + vb + vc;
	if (!( sum > 0 )) return dist2( a );  // degenerate triangle: its vertices are all that is left
	return dist2( a + ab * ( vb / sum ) + ac * ( vc / sum ) );
}

} // namespace detail

bool BLASInstance::Update( BVHBase* blas )
{
	aabbMin = bvhvec3( 1e30f, 1e30f, 1e30f ), aabbMax = bvhvec3( -1e30f, -1e30f, -1e30f );
	const BVH* base = blas ? detail::VisitBLAS( blas, (const BVH*)nullptr, []( const auto& l ) { return &detail::BaseBVH( l ); } ) : nullptr;
	if (!base || !detail::InvertAffine( transform.cell, invTransform.cell )) return false;
	if (base->idxCount == 0 || !( base->aabbMin.x <= base->aabbMax.x )) return true;  // empty BLAS: never hit
	detail::TransformBox( transform.cell, base->aabbMin, base->aabbMax, aabbMin, aabbMax );
	return true;
}

void BVH::Build( BLASInstance* instances, uint32_t instCount, BVHBase** blases, uint32_t count )
{
	static_assert( offsetof( BLASInstance, aabbMax ) == offsetof( BLASInstance, aabbMin ) + 16, "box layout the builder reads" );
	const bool tooMany = INST_IDX_BITS < 32 && (uint64_t)instCount > ( 1ull << INST_IDX_BITS );
	if (( !instances && instCount ) || ( !blases && count ) || tooMany) instCount = 0;
	std::atomic<uint32_t> rejected{ 0 }, firstRejected{ ~0u };
	detail::BuildInput in;
	in.boxes = instCount ? (const int8_t*)&instances[0].aabbMin : nullptr, in.boxStride = sizeof( BLASInstance );
	in.primCount = instCount, in.instances = true;
	const uint32_t threads = detail::BuildThreads( buildThreads, detail::BuildWork( in ) );
	const detail::Team team( threads );  // Update and the build share its threads
	detail::Fork( threads, [&]( uint32_t ti ) {
		const uint32_t a = (uint32_t)( (uint64_t)instCount * ti / threads ), e = (uint32_t)( (uint64_t)instCount * ( ti + 1 ) / threads );
		for (uint32_t i = a; i < e; i++)
		{
			BLASInstance& inst = instances[i];
			if (inst.Update( inst.blasIdx < count ? blases[inst.blasIdx] : nullptr )) continue;
			rejected++;
			uint32_t f = firstRejected.load();
			while (i < f && !firstRejected.compare_exchange_weak( f, i )) {}
		}
	} );
	// BuildAVX's record builder: Build's bins and SAH, but the boxes are copied once and then streamed
	// instead of reached through primIdx (2 threads: 0.63x the time at 100000 instances, 0.83x at 10000,
	// the same SAH; without AVX2, where the records go through Build's Bins, 0.67x and 0.77x).
	// The full sweep, when asked for, is Build's.
	if (useFullSweep) detail::Builder::Build( *this, in, false ); else detail::Builder::BuildAVX( *this, in );
	instList = instances ? instances : (BLASInstance*)this;  // non-null even when empty: still a TLAS (rays miss)
	blasList = blases, blasCount = count, refittable = false;
	RefreshTLASPairs();
	char msg[160];
	if (tooMany) snprintf( msg, sizeof( msg ), "BVH::Build (TLAS): more than 2^%d instances (INST_IDX_BITS)", INST_IDX_BITS ), Fail( msg );
	else if (instCount == 0 && ( !instances || !blases ) && ( instances || blases )) Fail( "BVH::Build (TLAS): null instance or BLAS list" );
	else if (rejected) snprintf( msg, sizeof( msg ), "BVH::Build (TLAS): %u instance(s) left out (first: %u): singular or non-affine transform, bad blasIdx, or unsupported BLAS layout",
		rejected.load(), firstRejected.load() ), Fail( msg );
}

#ifndef NO_DOUBLE_PRECISION_SUPPORT
bool BLASInstanceEx::Update( const BVH_Double* blas )
{
	aabbMin = bvhdbl3( 1e300, 1e300, 1e300 ), aabbMax = bvhdbl3( -1e300, -1e300, -1e300 );
	if (!blas || !detail::InvertAffine( transform, invTransform )) return false;
	if (blas->idxCount == 0 || !( blas->aabbMinEx.x <= blas->aabbMaxEx.x )) return true;  // empty BLAS: never hit
	detail::TransformBox( transform, blas->aabbMinEx, blas->aabbMaxEx, aabbMin, aabbMax );
	return true;
}

bool BVH_Double::Build( BLASInstanceEx* instances, uint64_t instCount, BVH_Double** blases, uint64_t count )
{
	uint32_t rejected = 0, firstRejected = 0;
	if (!instances || !blases || instCount > 0x7fffffffu) instCount = 0;
	for (uint64_t i = 0; i < instCount; i++)
		if (!instances[i].Update( instances[i].blasIdx < count ? blases[instances[i].blasIdx] : nullptr ))
			if (rejected++ == 0) firstRejected = (uint32_t)i;
	verts = nullptr, customGetAABB = detail::InstanceBoxEx;
	detail::instancesBeingBuilt = instances;
	const bool ok = BuildFrom( (uint32_t)instCount, true );
	detail::instancesBeingBuilt = nullptr;
	instList = instances ? instances : (BLASInstanceEx*)this;  // non-null: an empty TLAS is still a TLAS
	blasList = blases, blasCount = count;
	if (!ok) return false;
	if (rejected)
	{
		char msg[160];
		snprintf( msg, sizeof( msg ), "BVH_Double::Build (TLAS): %u instance(s) left out (first: %u): singular or non-affine transform, or bad blasIdx",
			rejected, firstRejected );
		Fail( msg );
	}
	return true;
}
#endif

bool BVH::IntersectSphere( const bvhvec3& pos, const float r ) const
{
	if (!bvhNode || idxCount == 0 || !verts || !( r >= 0 ) || !detail::Finite3( pos )) return false;
	const double r2 = (double)r * r;
	const detail::Dbl3 p = detail::ToDbl3( pos );
	detail::TriangleFetch fetch{ verts, vertIdx };
	uint32_t stack[TINYBVH_MAX_DEPTH + 1], sp = 0, n = 0;
	while (true)
	{
		const BVHNode& node = bvhNode[n];
		double d2 = 0;  // squared distance from pos to the node's box
		for (int a = 0; a < 3; a++)
		{
			const double lo = node.aabbMin[a], hi = node.aabbMax[a], v = pos[a];
			const double d = v < lo ? lo - v : ( v > hi ? v - hi : 0 );
			d2 += d * d;
		}
		if (d2 <= r2 && node.aabbMin.x <= node.aabbMax.x)
		{
			if (!node.isLeaf()) { stack[sp++] = node.leftFirst + 1, n = node.leftFirst; continue; }
			for (uint32_t i = 0; i < node.triCount; i++)
			{
				const float *a, *b, *c;
				fetch.Get( primIdx[node.leftFirst + i], a, b, c );
				if (detail::PointTriangleDist2( p, { a[0], a[1], a[2] }, { b[0], b[1], b[2] }, { c[0], c[1], c[2] } ) <= r2) return true;
			}
		}
		if (sp == 0) return false;
		n = stack[--sp];
	}
}

// ==== [tlas.gpu] ===================================================================================
// TLAS_GPU: the BLASes packed into one buffer of 16-byte blocks (each layout's own buffers, copied
// as they are), the CPU TLAS packed into GPUNode2 nodes over GPUInstances in leaf order
// (PackGPUNode2 of [convert.gpu]), and the CPU reference traversal: tinybvh_gpu_trace_tlas of
// [trav.gpu], the kernels' own code.

namespace detail {

// Where a BLAS in a GPU layout keeps its buffers (in 16-byte blocks) and the BVH it came from. An
// empty BLAS (also one whose conversion failed: it has idxCount 0) becomes one empty BVH_GPU node,
// which every ray misses. False for other layouts and for a non-empty one without its buffers.
struct GPUBLASParts
{
	const void* nodes; size_t nodeBlocks;
	const void* tris; size_t triBlocks;
	uint32_t layout;
	const BVH* source;
};
inline bool GPUBLASPartsOf( const BVHBase* b, GPUBLASParts& p )
{
	static const GPUNode2 emptyNode = { 1e30f, 1e30f, 1e30f, 0, -1e30f, -1e30f, -1e30f, 0, 1e30f, 1e30f, 1e30f, 0, -1e30f, -1e30f, -1e30f, 0 };
	if (!b) return false;
	bool ok = false;
	switch (b->layout)
	{
	case BVHBase::LAYOUT_BVH_GPU:
	{
		const BVH_GPU& g = *static_cast<const BVH_GPU*>( b );
		p = { g.bvhNode, (size_t)g.usedNodes * 4, g.tris, (size_t)g.idxCount * 3, GPU_BLAS_BVH2, &g.bvh }, ok = g.bvhNode && g.tris;
		break;
	}
	case BVHBase::LAYOUT_BVH4_GPU:
	{
		const BVH4_GPU& g = *static_cast<const BVH4_GPU*>( b );
		p = { g.bvh4Data, (size_t)g.blocks, nullptr, 0, GPU_BLAS_BVH4, &g.bvh }, ok = g.bvh4Data != nullptr;
		break;
	}
	case BVHBase::LAYOUT_CWBVH:
	{
		const BVH8_CWBVH& g = *static_cast<const BVH8_CWBVH*>( b );
		p = { g.bvh8Node, (size_t)g.usedNodes * 5, g.bvh8Tris, (size_t)g.usedTris * 3, GPU_BLAS_CWBVH, &g.bvh }, ok = g.bvh8Node && g.bvh8Tris;
		break;
	}
	default: return false;
	}
	if (b->idxCount == 0) p.nodes = &emptyNode, p.nodeBlocks = 4, p.tris = nullptr, p.triBlocks = 0, p.layout = GPU_BLAS_BVH2, ok = true;
	return ok;
}

} // namespace detail

void TLAS_GPU::ReleaseTLAS()
{
	Free( tlasNode ), Free( instances );
	tlasNode = nullptr, instances = nullptr, usedNodes = instCount = idxCount = 0;
}
void TLAS_GPU::ReleaseBLASes()
{
	Free( blas ), Free( blasData );
	blas = nullptr, blasData = nullptr, blasCount = blasBlocks = 0;
}
TLAS_GPU::~TLAS_GPU() { ReleaseTLAS(), ReleaseBLASes(), Free( cpuBlases ); }

bool TLAS_GPU::SetBLASes( const BVHBase* const* blases, uint32_t count )
{
	lastError[0] = 0;
	ReleaseBLASes();
	if (!blases && count) { Fail( "TLAS_GPU::SetBLASes: null BLAS list" ); return false; }
	detail::GPUBLASParts p = {};
	size_t total = 0;
	for (uint32_t i = 0; i < count; i++)
	{
		if (!detail::GPUBLASPartsOf( blases[i], p ))
		{
			char msg[160];
			snprintf( msg, sizeof( msg ), "TLAS_GPU::SetBLASes: BLAS %u is not a converted BVH_GPU, BVH4_GPU or BVH8_CWBVH", i );
			Fail( msg );
			return false;
		}
		total += p.nodeBlocks + p.triBlocks;
	}
	if (total > 0xffffffffu) { Fail( "TLAS_GPU::SetBLASes: more than 2^32 blocks of BLAS data" ); return false; }
	blas = (GPUBLAS*)Allocate( (size_t)( count ? count : 1 ) * sizeof( GPUBLAS ) );
	blasData = (bvhvec4*)Allocate( ( total ? total : 1 ) * sizeof( bvhvec4 ) );
	if (!blas || !blasData) { ReleaseBLASes(); return false; }
	uint32_t at = 0;
	for (uint32_t i = 0; i < count; i++)
	{
		detail::GPUBLASPartsOf( blases[i], p );
		blas[i] = GPUBLAS{ p.layout, at, at + (uint32_t)p.nodeBlocks, 0 };
		if (p.nodeBlocks) memcpy( (void*)( blasData + at ), p.nodes, p.nodeBlocks * 16 );
		if (p.triBlocks) memcpy( (void*)( blasData + at + p.nodeBlocks ), p.tris, p.triBlocks * 16 );
		at += (uint32_t)( p.nodeBlocks + p.triBlocks );
	}
	blasCount = count, blasBlocks = (uint32_t)total;
	return true;
}

bool TLAS_GPU::ConvertFrom( const BVH& source )
{
	lastError[0] = 0;
	ReleaseTLAS();
	triCount = source.triCount, aabbMin = source.aabbMin, aabbMax = source.aabbMax;
	if (!source.instList || ( source.idxCount > 0 && ( !source.bvhNode || !source.primIdx ) ))
	{
		Fail( "TLAS_GPU::ConvertFrom: the source is not a TLAS (made by BVH::Build( instances, ... ))" );
		return false;
	}
	tlasNode = (GPUNode2*)Allocate( (size_t)detail::GPUNode2Slots( source ) * sizeof( GPUNode2 ) );
	instances = (GPUInstance*)Allocate( (size_t)( source.idxCount ? source.idxCount : 1 ) * sizeof( GPUInstance ) );
	if (!tlasNode || !instances) { ReleaseTLAS(); return false; }
	uint32_t cursor = 0;
	const char* bad = nullptr;
	const char* why = detail::PackGPUNode2( source, tlasNode, usedNodes, [&]( const BVH::BVHNode& leaf ) {
		for (uint32_t i = 0; i < leaf.triCount; i++)
		{
			const uint32_t idx = source.primIdx[leaf.leftFirst + i];
			const BLASInstance& b = source.instList[idx];
			if (b.blasIdx >= blasCount) bad = "TLAS_GPU::ConvertFrom: an instance's blasIdx is outside the list given to SetBLASes";
			GPUInstance& g = instances[cursor + i];
			memcpy( g.transform, b.transform.cell, sizeof( g.transform ) ), memcpy( g.invTransform, b.invTransform.cell, sizeof( g.invTransform ) );
			g.blas = b.blasIdx, g.mask = b.mask, g.inst = idx, g.pad = 0;
		}
		cursor += leaf.triCount;
		return cursor - leaf.triCount;
	} );
	if (!why) why = bad;
	if (why) { Fail( why ); ReleaseTLAS(); return false; }
	instCount = idxCount = cursor;
	return true;
}

bool TLAS_GPU::Build( BLASInstance* instList, uint32_t count, BVHBase** blases, uint32_t blasListCount )
{
	ReleaseTLAS();
	if (!SetBLASes( blases, blasListCount )) return false;
	Free( cpuBlases );
	cpuBlases = (BVHBase**)Allocate( (size_t)( blasListCount ? blasListCount : 1 ) * sizeof( BVHBase* ) );
	if (!cpuBlases) return false;
	detail::GPUBLASParts p = {};
	for (uint32_t i = 0; i < blasListCount; i++) detail::GPUBLASPartsOf( blases[i], p ), cpuBlases[i] = const_cast<BVH*>( p.source );
	tlas.Build( instList, count, cpuBlases, blasListCount );
	const bool ok = ConvertFrom( tlas );
	if (ok && tlas.LastError()[0]) Fail( tlas.LastError() );  // instances left out: the rest still works, as for BVH
	return ok;
}

int32_t TLAS_GPU::Intersect( Ray& ray ) const
{
	uint32_t inst = 0xffffffffu;
	const float o[3] = { ray.O.x, ray.O.y, ray.O.z }, d[3] = { ray.D.x, ray.D.y, ray.D.z };
	const int32_t steps = detail::GPUClosest( ray, tlasNode && instCount && blasData, [&]( const detail::GPUQuery* q, int any, GPUHit* h ) {
		return detail::tinybvh_gpu_trace_tlas( tlasNode, instances, blas, &blasData->x, o, d, ray.mask, q, any, h, &inst ); } );
	if (inst != 0xffffffffu) detail::SetInstance( ray.hit, inst );
	return steps;
}
bool TLAS_GPU::IsOccluded( const Ray& ray ) const
{
	uint32_t inst = 0xffffffffu;
	const float o[3] = { ray.O.x, ray.O.y, ray.O.z }, d[3] = { ray.D.x, ray.D.y, ray.D.z };
	return detail::GPUAnyHit( ray, tlasNode && instCount && blasData, [&]( const detail::GPUQuery* q, int any, GPUHit* h ) {
		return detail::tinybvh_gpu_trace_tlas( tlasNode, instances, blas, &blasData->x, o, d, ray.mask, q, any, h, &inst ); } );
}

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
	// A spatially split tree (BuildHQ: refittable is false) may reference a primitive in several
	// leaves, each bounding only its clipped part: there each usable primitive is needed at least once
	// and a leaf box must overlap, not contain, the primitive's box.
	if (refittable && idxCount > triCount) return fail( "more primitive references than primitives" );
	uint32_t* seen = (uint32_t*)context.malloc( ( (size_t)triCount + usedNodes ) * sizeof( uint32_t ), context.userdata );
	if (!seen) return fail( "out of memory while validating" );
	memset( seen, 0, ( (size_t)triCount + usedNodes ) * sizeof( uint32_t ) );
	uint32_t* nodeSeen = seen + triCount;
	// Leaf boxes are checked against the primitives as they are now (vertices or callback), not
	// against the cached fragments, so a moved vertex without a rebuild or refit is caught.
	detail::BuildInput in;
	in.verts = verts, in.indices = vertIdx, in.getAABB = customGetAABB, in.primCount = triCount;
	if (isTLAS() && triCount) in.boxes = (const int8_t*)&instList[0].aabbMin, in.boxStride = sizeof( BLASInstance );  // [tlas]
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
				if (seen[prim]++ && refittable) { snprintf( msg, sizeof( msg ), "primitive %u referenced twice", prim ), ok = false; break; }
				bvhvec3 lo, hi;
				if (!detail::PrimitiveBox( in, prim, lo, hi )) { snprintf( msg, sizeof( msg ), "primitive %u is unusable but in the tree", prim ), ok = false; break; }
				if (!refittable ? ( hi.x < n.aabbMin.x || hi.y < n.aabbMin.y || hi.z < n.aabbMin.z || lo.x > n.aabbMax.x || lo.y > n.aabbMax.y || lo.z > n.aabbMax.z )
					: ( lo.x < n.aabbMin.x || lo.y < n.aabbMin.y || lo.z < n.aabbMin.z || hi.x > n.aabbMax.x || hi.y > n.aabbMax.y || hi.z > n.aabbMax.z ))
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
			if (usable && ( refittable ? seen[i] != 1 : seen[i] == 0 )) { snprintf( msg, sizeof( msg ), "primitive %u is not in the tree", i ), ok = false; break; }
			refs += seen[i];
		}
		if (ok && refs != idxCount) snprintf( msg, sizeof( msg ), "%u references in leaves, idxCount is %u", refs, idxCount ), ok = false;
	}
	context.free( seen, context.userdata );
	return ok ? true : fail( msg );
}

// End-point overlap, Aila, Karras, Laine 2013, "On Quality Metrics of Bounding Volume Hierarchies":
// EPO = sum over nodes n of C(n) * A( triangles outside n's subtree, clipped to n's box ) / A( all
// triangles ), with C(n) = c_trav for interior nodes and c_int * count for leaves. Per triangle, a walk
// from the root: a node holds the triangle when one of its leaves does (preorder numbers: n holds
// leaf l when pre(n) <= pre(l) < pre(n) + size(n)); a node that neither holds nor meets the triangle
// ends the walk down that branch. Triangles are clipped to boxes in double (Sutherland-Hodgman).
namespace detail {

inline double ClippedTriangleArea( const bvhvec3& a, const bvhvec3& b, const bvhvec3& c, const bvhvec3& lo, const bvhvec3& hi )
{
	double poly[2][9][3];
	const bvhvec3* v[3] = { &a, &b, &c };
	for (int i = 0; i < 3; i++) poly[0][i][0] = v[i]->x, poly[0][i][1] = v[i]->y, poly[0][i][2] = v[i]->z;
	int count = 3, cur = 0;
	for (int plane = 0; plane < 6 && count > 0; plane++)  // keep the side inside min (0..2) / max (3..5)
	{
		const int axis = plane % 3;
		const double bound = plane < 3 ? (double)lo[axis] : (double)hi[axis], sign = plane < 3 ? 1 : -1;
		int out = 0;
		for (int i = 0; i < count; i++)
		{
			const double* p = poly[cur][i];
			const double* q = poly[cur][( i + 1 ) % count];
			const double dp = ( p[axis] - bound ) * sign, dq = ( q[axis] - bound ) * sign;
			if (dp >= 0) { for (int k = 0; k < 3; k++) poly[1 - cur][out][k] = p[k]; out++; }
			if (( dp >= 0 ) != ( dq >= 0 ))
			{
				const double t = dp / ( dp - dq );
				for (int k = 0; k < 3; k++) poly[1 - cur][out][k] = p[k] + ( q[k] - p[k] ) * t;
				out++;
			}
		}
		count = out, cur = 1 - cur;
	}
	double cx = 0, cy = 0, cz = 0;  // area of the convex polygon: a fan from its first vertex
	for (int i = 1; i + 1 < count; i++)
	{
		const double* o = poly[cur][0];
		const double e[3] = { poly[cur][i][0] - o[0], poly[cur][i][1] - o[1], poly[cur][i][2] - o[2] };
		const double f[3] = { poly[cur][i + 1][0] - o[0], poly[cur][i + 1][1] - o[1], poly[cur][i + 1][2] - o[2] };
		cx += e[1] * f[2] - e[2] * f[1], cy += e[2] * f[0] - e[0] * f[2], cz += e[0] * f[1] - e[1] * f[0];
	}
	return 0.5 * std::sqrt( cx * cx + cy * cy + cz * cz );
}

} // namespace detail

float BVH::EPOCost() const
{
	if (!bvhNode || idxCount == 0 || customGetAABB || !verts) return 0;
	// preorder numbers and subtree sizes; the preorder number of the leaf of every reference
	const uint32_t n = usedNodes;
	uint32_t* pre = (uint32_t*)context.malloc( ( 2 * (size_t)n + 2 * (size_t)idxCount ) * sizeof( uint32_t ), context.userdata );
	if (!pre) return 0;
	uint32_t *size = pre + n, *ref = size + n;  // ref: (prim, leaf preorder number) pairs, sorted by prim
	uint32_t sp = 0, counter = 0;
	struct Frame { uint32_t node; bool done; } frames[2 * TINYBVH_MAX_DEPTH + 4];
	frames[sp++] = { 0, false };
	while (sp > 0)  // iterative postorder for the sizes
	{
		const Frame f = frames[--sp];
		const BVHNode& node = bvhNode[f.node];
		if (f.done) { size[f.node] = counter - pre[f.node]; continue; }
		pre[f.node] = counter++;
		frames[sp++] = { f.node, true };
		if (node.isLeaf())
		{
			for (uint32_t i = 0; i < node.triCount; i++) ref[2 * ( node.leftFirst + i )] = primIdx[node.leftFirst + i], ref[2 * ( node.leftFirst + i ) + 1] = pre[f.node];
			continue;
		}
		if (sp + 2 > 2 * TINYBVH_MAX_DEPTH + 4) break;
		frames[sp++] = { node.leftFirst + 1, false }, frames[sp++] = { node.leftFirst, false };
	}
	struct Pair { uint32_t prim, leaf; };
	Pair* refs = (Pair*)ref;
	std::sort( refs, refs + idxCount, []( const Pair& a, const Pair& b ) { return a.prim < b.prim || ( a.prim == b.prim && a.leaf < b.leaf ); } );
	const detail::TriangleFetch fetch{ verts, vertIdx };
	const uint32_t threads = detail::BuildThreads( buildThreads, idxCount * 4 );
	double partEPO[64] = {}, partArea[64] = {};
	detail::Fork( threads, [&]( uint32_t ti ) {
		const uint32_t a = (uint32_t)( (uint64_t)idxCount * ti / threads ), b = (uint32_t)( (uint64_t)idxCount * ( ti + 1 ) / threads );
		uint32_t st[TINYBVH_MAX_DEPTH + 2];
		for (uint32_t r = a; r < b; r++)
		{
			if (r > 0 && refs[r].prim == refs[r - 1].prim) continue;  // once per triangle, by its first reference
			uint32_t last = r;
			while (last + 1 < idxCount && refs[last + 1].prim == refs[r].prim) last++;
			const float *p0, *p1, *p2;
			fetch.Get( refs[r].prim, p0, p1, p2 );
			const bvhvec3 v0( p0[0], p0[1], p0[2] ), v1( p1[0], p1[1], p1[2] ), v2( p2[0], p2[1], p2[2] );
			const bvhvec3 tlo = tinybvh_min( tinybvh_min( v0, v1 ), v2 ), thi = tinybvh_max( tinybvh_max( v0, v1 ), v2 );
			partArea[ti] += 0.5 * tinybvh_length( tinybvh_cross( v1 - v0, v2 - v0 ) );
			uint32_t top = 0;
			st[top++] = 0;
			while (top > 0)
			{
				const uint32_t ni = st[--top];
				const BVHNode& node = bvhNode[ni];
				bool holds = false;
				for (uint32_t k = r; k <= last && !holds; k++) holds = refs[k].leaf >= pre[ni] && refs[k].leaf < pre[ni] + size[ni];
				if (!holds)
				{
					if (thi.x < node.aabbMin.x || thi.y < node.aabbMin.y || thi.z < node.aabbMin.z || tlo.x > node.aabbMax.x ||
						tlo.y > node.aabbMax.y || tlo.z > node.aabbMax.z) continue;
					const double area = detail::ClippedTriangleArea( v0, v1, v2, node.aabbMin, node.aabbMax );
					if (area <= 0) continue;
					partEPO[ti] += area * ( node.isLeaf() ? (double)c_int * node.triCount : (double)c_trav );
				}
				if (!node.isLeaf() && top + 2 <= TINYBVH_MAX_DEPTH + 2) st[top++] = node.leftFirst, st[top++] = node.leftFirst + 1;
			}
		}
	} );
	context.free( pre, context.userdata );
	double epo = 0, area = 0;
	for (uint32_t ti = 0; ti < threads; ti++) epo += partEPO[ti], area += partArea[ti];
	return area > 0 ? (float)( epo / area ) : 0;
}

// ==== [io] =========================================================================================
// File format, version TINYBVH_FILE_VERSION (1); independent of the library version. Integers and
// floats in the byte order of the writer; a reader of the other byte order sees a wrong magic.
//
//   header, 96 bytes:
//     0  char[8] magic "tinybvh\0"    8 u32 0x01020304 (byte order)  12 u32 format version
//    16  u32 layout (BVHBase::BVHLayout id)  20 u32 flags: 1 indexed, 2 custom geometry, 4 not refittable
//    24  u32 library version (major << 16 | minor << 8 | sub; informative)  28 u32 block count
//    32  u32 triCount  36 u32 idxCount  40 u64 input fingerprint: Checksum of the x, y, z of every
//        vertex (and of the indices) the tree was built over  48 f32 c_trav  52 f32 c_int
//    56  f32 aabbMin[3]  68 f32 aabbMax[3]  80 u32 reserved[2] (0)  88 u64 Checksum of bytes 0..87
//   then 'block count' blocks, each:
//     u32 tag (four characters)  u32 element bytes  u64 element count  payload  u64 Checksum of payload
//   BVH (layout 1): "NODE" usedNodes x 32 bytes (BVHNode as in memory: indices, no pointers), then
//   "PIDX" idxCount x 4 bytes.
// Checksum: 64-bit FNV-style over 32-bit words, h = ( h ^ word ) * 0x100000001b3, so any change of
// a single word always changes it. Load checks all of it, then the fingerprint against the vertices
// it is given, then the tree itself (Validate). Another layout adds Save/Load in a few lines: a
// FileHeader, WriteHeader / WriteBlock for its arrays, and ReadHeader / ReadBlock on the way back.

namespace detail {

inline uint64_t Checksum( const void* data, size_t bytes, uint64_t h = 0xcbf29ce484222325ull )
{
	const uint8_t* p = (const uint8_t*)data;
	for (size_t i = 0; i + 4 <= bytes; i += 4)
	{
		uint32_t w;
		memcpy( &w, p + i, 4 );
		h = ( h ^ w ) * 0x100000001b3ull;
	}
	uint32_t tail = 0;  // the last 1..3 bytes, then the length
	if (bytes & 3) memcpy( &tail, p + ( bytes & ~(size_t)3 ), bytes & 3 );
	h = ( h ^ tail ) * 0x100000001b3ull;
	return ( h ^ (uint64_t)bytes ) * 0x100000001b3ull;
}

// Fingerprint of what a tree was built over: x, y, z of the triangle vertices (or of every vertex of
// the slice, plus the indices). Identical input, identical fingerprint.
inline uint64_t InputFingerprint( const BuildInput& in )
{
	uint64_t h = Checksum( &in.primCount, 4 );
	const uint32_t vertices = in.indices ? in.verts.count : in.primCount * 3;
	for (uint32_t i = 0; i < vertices && in.verts; i++) h = Checksum( VertexAt( in.verts, i ), 12, h );
	if (in.indices) h = Checksum( in.indices, (size_t)in.primCount * 3 * sizeof( uint32_t ), h );
	return h;
}

struct FileHeader
{
	uint32_t layout = 0, flags = 0, blockCount = 0, triCount = 0, idxCount = 0;
	uint64_t fingerprint = 0;
	float c_trav = 0, c_int = 0;
	bvhvec3 aabbMin, aabbMax;
	enum { INDEXED = 1, CUSTOM = 2, NOT_REFITTABLE = 4, BYTES = 96 };
};

inline uint32_t FileTag( const char* s ) { return (uint32_t)s[0] | (uint32_t)s[1] << 8 | (uint32_t)s[2] << 16 | (uint32_t)s[3] << 24; }

// Writes; after the first failure every call does nothing and ok stays false.
struct FileOut
{
	FILE* f = nullptr;
	bool ok = false;
	void Put( const void* data, size_t bytes ) { ok = ok && fwrite( data, 1, bytes, f ) == bytes; }
};

// Reads; error holds the first failure (nullptr while all is well). remaining: bytes left in the file.
struct FileIn
{
	FILE* f = nullptr;
	uint64_t remaining = 0;
	const char* error = nullptr;
	bool Get( void* data, size_t bytes )
	{
		if (error) return false;
		if (bytes > remaining || fread( data, 1, bytes, f ) != bytes) { error = "the file is truncated"; return false; }
		remaining -= bytes;
		return true;
	}
};

inline void WriteHeader( FileOut& out, const FileHeader& h )
{
	uint8_t b[FileHeader::BYTES] = {};
	const uint32_t words[8] = { 0x01020304u, TINYBVH_FILE_VERSION, h.layout, h.flags,
		TINY_BVH_VERSION_MAJOR << 16 | TINY_BVH_VERSION_MINOR << 8 | TINY_BVH_VERSION_SUB, h.blockCount, h.triCount, h.idxCount };
	memcpy( b, "tinybvh", 8 ), memcpy( b + 8, words, 32 ), memcpy( b + 40, &h.fingerprint, 8 );
	memcpy( b + 48, &h.c_trav, 4 ), memcpy( b + 52, &h.c_int, 4 ), memcpy( b + 56, &h.aabbMin.x, 12 ), memcpy( b + 68, &h.aabbMax.x, 12 );
	const uint64_t sum = Checksum( b, 88 );
	memcpy( b + 88, &sum, 8 );
	out.Put( b, sizeof( b ) );
}

// Reads and checks a header: magic, byte order, checksum, format version, layout.
inline bool ReadHeader( FileIn& in, FileHeader& h, uint32_t layout )
{
	uint8_t b[FileHeader::BYTES];
	if (!in.Get( b, sizeof( b ) )) return false;
	uint32_t words[8];
	uint64_t sum;
	memcpy( words, b + 8, 32 ), memcpy( &sum, b + 88, 8 );
	if (memcmp( b, "tinybvh", 8 ) != 0 || words[0] != 0x01020304u) { in.error = "not a tinybvh file (or written on a machine of another byte order)"; return false; }
	if (sum != Checksum( b, 88 )) { in.error = "the header is corrupt (checksum)"; return false; }
	if (words[1] != TINYBVH_FILE_VERSION) { in.error = "the file has another format version"; return false; }
	if (words[2] != layout) { in.error = "the file holds another layout"; return false; }
	h.layout = words[2], h.flags = words[3], h.blockCount = words[5], h.triCount = words[6], h.idxCount = words[7];
	memcpy( &h.fingerprint, b + 40, 8 ), memcpy( &h.c_trav, b + 48, 4 ), memcpy( &h.c_int, b + 52, 4 );
	memcpy( &h.aabbMin.x, b + 56, 12 ), memcpy( &h.aabbMax.x, b + 68, 12 );
	return true;
}

inline void WriteBlock( FileOut& out, const char* tag, const void* data, uint32_t elementBytes, uint64_t count )
{
	const uint32_t head[2] = { FileTag( tag ), elementBytes };
	const uint64_t sum = Checksum( data, (size_t)( elementBytes * count ) );
	out.Put( head, 8 ), out.Put( &count, 8 );
	if (count) out.Put( data, (size_t)( elementBytes * count ) );
	out.Put( &sum, 8 );
}

// A block's header: the tag and element size must match, the count must be in [minCount, maxCount]
// and fit in what is left of the file (so a corrupt count never drives an allocation).
inline bool ReadBlockHeader( FileIn& in, const char* tag, uint32_t elementBytes, uint64_t minCount, uint64_t maxCount, uint64_t& count )
{
	uint32_t head[2];
	if (!in.Get( head, 8 ) || !in.Get( &count, 8 )) return false;
	if (head[0] != FileTag( tag ) || head[1] != elementBytes) { in.error = "a block has the wrong tag or element size"; return false; }
	if (count < minCount || count > maxCount || count * elementBytes + 8 > in.remaining) { in.error = "a block has an impossible count"; return false; }
	return true;
}

inline bool ReadBlockPayload( FileIn& in, void* data, size_t bytes )
{
	uint64_t sum;
	if (!in.Get( data, bytes ) || !in.Get( &sum, 8 )) return false;
	if (sum != Checksum( data, bytes )) { in.error = "a block is corrupt (checksum)"; return false; }
	return true;
}

bool Maintenance::Load( BVH& bvh, const char* fileName, const BuildInput& input )
{
	bvh.lastError[0] = 0;
	BVH tmp( bvh.context );  // filled, checked, then moved into bvh; bvh is emptied on failure
	tmp.buildThreads = bvh.buildThreads, tmp.hqbvhbins = bvh.hqbvhbins, tmp.hqHalfBins = bvh.hqHalfBins;
	tmp.hqSlack = bvh.hqSlack, tmp.useFullSweep = bvh.useFullSweep;
	FileIn in;
	FileHeader h;
	in.f = fileName ? fopen( fileName, "rb" ) : nullptr;
	std::string why;
	if (!in.f) in.error = "cannot open the file";
	else if (fseek( in.f, 0, SEEK_END ) != 0 || ftell( in.f ) < 0) in.error = "cannot read the file";
	else in.remaining = (uint64_t)ftell( in.f ), fseek( in.f, 0, SEEK_SET );
	if (!in.error && ReadHeader( in, h, BVHBase::LAYOUT_BVH ))
	{
		if (h.flags & FileHeader::CUSTOM) in.error = "the file holds a custom-geometry tree";
		else if (( ( h.flags & FileHeader::INDEXED ) != 0 ) != ( input.indices != nullptr )) in.error = "indexed and non-indexed input do not match";
		else if (h.triCount != input.primCount) in.error = "the triangle count does not match";
		else if (h.blockCount != 2 || h.idxCount > 8 * (uint64_t)h.triCount) in.error = "the header has impossible counts";
		else if (h.fingerprint != InputFingerprint( input )) in.error = "the vertices differ from those the tree was built over";
	}
	uint64_t nodes = 0, refs = 0;
	if (!in.error && ReadBlockHeader( in, "NODE", sizeof( BVH::BVHNode ), 1, 2 * (uint64_t)std::max( h.idxCount, 1u ), nodes ))
	{
		const uint32_t prims = std::max( std::max( h.triCount, h.idxCount ), (uint32_t)( nodes + 1 ) / 2 );
		if (!tmp.Reserve( prims )) in.error = "out of memory";
		else if (ReadBlockPayload( in, tmp.bvhNode, (size_t)nodes * sizeof( BVH::BVHNode ) ) &&
			ReadBlockHeader( in, "PIDX", 4, h.idxCount, h.idxCount, refs ) && ReadBlockPayload( in, tmp.primIdx, (size_t)refs * 4 ) &&
			in.remaining != 0) in.error = "the file has trailing bytes";
	}
	if (in.f) fclose( in.f );
	if (!in.error)
	{
		tmp.triCount = h.triCount, tmp.idxCount = h.idxCount, tmp.usedNodes = (uint32_t)nodes;
		tmp.verts = input.verts, tmp.vertIdx = input.indices, tmp.c_trav = h.c_trav, tmp.c_int = h.c_int;
		tmp.aabbMin = h.aabbMin, tmp.aabbMax = h.aabbMax, tmp.refittable = !( h.flags & FileHeader::NOT_REFITTABLE );
		PrimitiveFragments( input, tmp.fragment );
		const BVH::BVHNode& root = tmp.bvhNode[0];
		if (!tmp.Validate( &why )) why = "the tree in it is invalid: " + why, in.error = why.c_str();
		else if (h.idxCount > 0 && ( memcmp( &root.aabbMin, &h.aabbMin, 12 ) != 0 || memcmp( &root.aabbMax, &h.aabbMax, 12 ) != 0 ))
			in.error = "the root bounds do not match the header";
		else if (h.idxCount == 0 && ( !root.isLeaf() ? root.leftFirst != 0 || nodes != 1 : true )) in.error = "the empty tree is malformed";
	}
	if (in.error)
	{
		char msg[160];
		snprintf( msg, sizeof( msg ), "BVH::Load( %.40s ): %s", fileName ? fileName : "(null)", in.error );
		bvh = BVH( bvh.context );  // empty and usable
		bvh.buildThreads = tmp.buildThreads, bvh.hqbvhbins = tmp.hqbvhbins, bvh.hqHalfBins = tmp.hqHalfBins;
		bvh.hqSlack = tmp.hqSlack, bvh.useFullSweep = tmp.useFullSweep;
		bvh.Fail( msg );
		return false;
	}
	bvh = static_cast<BVH&&>( tmp );
	return true;
}

} // namespace detail

bool BVH::Save( const char* fileName ) const
{
	lastError[0] = 0;
	if (customGetAABB) { Fail( "BVH::Save: custom-geometry trees cannot be saved (Load takes vertices)" ); return false; }
	if (!bvhNode || usedNodes == 0) { Fail( "BVH::Save: there is no tree: build one first" ); return false; }
	detail::FileHeader h;
	h.layout = LAYOUT_BVH, h.flags = ( vertIdx ? h.INDEXED : 0 ) | ( refittable ? 0 : h.NOT_REFITTABLE ), h.blockCount = 2;
	h.triCount = triCount, h.idxCount = idxCount, h.c_trav = c_trav, h.c_int = c_int, h.aabbMin = bvhNode[0].aabbMin, h.aabbMax = bvhNode[0].aabbMax;
	detail::BuildInput in = detail::InputOf( *this );
	h.fingerprint = detail::InputFingerprint( in );
	detail::FileOut out;
	out.f = fileName ? fopen( fileName, "wb" ) : nullptr;
	out.ok = out.f != nullptr;
	detail::WriteHeader( out, h );
	detail::WriteBlock( out, "NODE", bvhNode, sizeof( BVHNode ), usedNodes );
	detail::WriteBlock( out, "PIDX", primIdx, 4, idxCount );
	if (out.f && fclose( out.f ) != 0) out.ok = false;
	if (!out.ok) { Fail( "BVH::Save: cannot write the file" ); return false; }
	return true;
}

bool BVH::Load( const char* fileName, const bvhvec4* vertices, uint32_t primCount )
{
	detail::BuildInput in;
	in.verts = bvhvec4slice( vertices, primCount * 3 ), in.primCount = primCount;
	return detail::Maintenance::Load( *this, fileName, in );
}

#ifndef NO_INDEXED_GEOMETRY
bool BVH::Load( const char* fileName, const bvhvec4* vertices, const uint32_t* indices, uint32_t primCount )
{
	uint32_t maxIndex = 0;  // as Build: the slice spans the largest index
	for (size_t i = 0; i < (size_t)primCount * 3; i++) maxIndex = std::max( maxIndex, indices[i] );
	detail::BuildInput in;
	in.verts = bvhvec4slice( vertices, primCount ? maxIndex + 1 : 0 ), in.indices = indices, in.primCount = primCount;
	return detail::Maintenance::Load( *this, fileName, in );
}
#endif

} // namespace tinybvh

#undef TINYBVH_SSE
#undef TINYBVH_AVX2
#undef TINYBVH_INLINE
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
