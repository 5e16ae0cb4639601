// test_common.h - what the tinybvh unit tests share: scene loading, ray sets, checking library
// answers against the brute-force oracle (oracle.h), and an independent walk of the tree.
// Built with the default configuration of tiny_bvh.h (the config tests use only oracle.h).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "mesh.h"  // tbx::Mesh, tbx::LoadOBJ, tbx::SharedPath
#include "oracle.h"
#include "tiny_bvh.h"

namespace tbt
{

// ---- scenes ------------------------------------------------------------------------------------------

/// The scenes in ../shared/scenes, smallest first.
const std::vector<std::string>& SceneNames();
/// Loads scenes/<name>.obj once per process; nullptr (and *error) when it cannot be loaded.
const tbx::Mesh* LoadScene( const std::string& name, std::string* error = nullptr );
/// Shorthand for tests: the scene, or a fatal gtest failure.
#define TBT_LOAD_SCENE( var, name )                                                  \
	std::string var##_error;                                                         \
	const tbx::Mesh* var##_ptr = tbt::LoadScene( name, &var##_error );               \
	ASSERT_NE( var##_ptr, nullptr ) << "cannot load scene " << name << ": " << var##_error; \
	const tbx::Mesh& var = *var##_ptr

inline const float* Floats( const std::vector<tinybvh::bvhvec4>& v ) { return &v[0].x; }

// ---- bounds, tolerances, rays ------------------------------------------------------------------------

struct SceneBounds
{
	double bmin[3] = { 1e300, 1e300, 1e300 }, bmax[3] = { -1e300, -1e300, -1e300 };
	double extent = 0;  // length of the diagonal
	double maxAbs = 0;  // largest absolute coordinate
};
/// Bounds of the finite vertices of triCount triangles (3 vertices each, vertexStride floats apart).
SceneBounds BoundsOf( const float* verts, size_t triCount, size_t vertexStride = 4 );

/// How far a library answer may be from the exact one: tolT along the ray (1e-4 x extent), eps
/// across a triangle edge (1e-5 x the larger of extent and the largest coordinate).
struct Tolerance
{
	double tolT = 0, eps = 0;
};
Tolerance ToleranceFor( const SceneBounds& b );

/// A third each: camera rays from four viewpoints around the bounds, rays with random origins
/// inside the bounds and random directions, rays leaving random points on random triangles into
/// the hemisphere of a random side, origin offset 1e-4 x extent along the normal.
std::vector<ORay> MakeSceneRays( const float* verts, size_t triCount, const SceneBounds& b, size_t count,
	uint64_t seed, size_t vertexStride = 4 );

/// Occlusion query distances: for rays the oracle sees hit, the hit distance times a random factor
/// in [0.5, 1.5]; for the others a random distance up to twice the extent.
std::vector<float> OcclusionDistances( const std::vector<OHit>& closest, double extent, uint64_t seed );

inline tinybvh::Ray ToRay( const ORay& r, float tmax = 1e30f )
{
	return tinybvh::Ray( tinybvh::bvhvec3( r.o[0], r.o[1], r.o[2] ), tinybvh::bvhvec3( r.d[0], r.d[1], r.d[2] ), tmax );
}
inline ORay MakeORay( float ox, float oy, float oz, float dx, float dy, float dz, bool normalize = true )
{
	ORay r{ { ox, oy, oz }, { dx, dy, dz } };
	if (normalize) Normalize( r.d );
	return r;
}

// ---- library answers ------------------------------------------------------------------------------

struct LibHit
{
	bool hit = false;
	float t = 0, u = 0, v = 0;
	uint32_t prim = kMiss;
};

/// Closest hits of one BVH (any layout with Intersect(Ray&)), single-threaded.
template <class Layout> std::vector<LibHit> TraceClosest( const Layout& bvh, const std::vector<ORay>& rays, float tmax = 1e30f )
{
	std::vector<LibHit> out( rays.size() );
	for (size_t i = 0; i < rays.size(); i++)
	{
		tinybvh::Ray ray = ToRay( rays[i], tmax );
		bvh.Intersect( ray );
		LibHit& h = out[i];
		h.hit = ray.hit.t < tmax;
		h.t = ray.hit.t, h.u = ray.hit.u, h.v = ray.hit.v, h.prim = ray.hit.prim;
	}
	return out;
}
template <class Layout> std::vector<uint8_t> TraceOccluded( const Layout& bvh, const std::vector<ORay>& rays,
	const std::vector<float>& tmax )
{
	std::vector<uint8_t> out( rays.size() );
	for (size_t i = 0; i < rays.size(); i++) out[i] = bvh.IsOccluded( ToRay( rays[i], tmax[i] ) ) ? 1 : 0;
	return out;
}

// ---- a layout against the plain BVH ----------------------------------------------------------------

/// How a layout's answers differ from the reference's (the plain BVH's) on the same rays.
struct LayoutDiff
{
	size_t rays = 0, hitMiss = 0, tDiff = 0, primDiff = 0, occDiff = 0;
	std::string first;  // the first disagreement
	size_t Bad() const { return hitMiss + tDiff + occDiff; }
	std::string Summary() const;
};
/// Per ray: both hit or both miss, t within tolT, the same occlusion for occT; another prim at
/// (nearly) the same t is counted in primDiff, not as bad (shared edges, coplanar duplicates).
LayoutDiff CompareLayout( const std::vector<ORay>& rays, const std::vector<LibHit>& ref, const std::vector<uint8_t>& refOcc,
	const std::vector<LibHit>& got, const std::vector<uint8_t>& occ, double tolT );
template <class Layout> LayoutDiff CompareLayout( const Layout& layout, const std::vector<ORay>& rays, const std::vector<LibHit>& ref,
	const std::vector<uint8_t>& refOcc, const std::vector<float>& occT, double tolT )
{
	return CompareLayout( rays, ref, refOcc, TraceClosest( layout, rays ), TraceOccluded( layout, rays, occT ), tolT );
}

// ---- checking against the oracle ------------------------------------------------------------------

/// Counts and the first failures of a check. Acceptance rule, per ray: float oracle and library
/// agree (both miss, or both hit with |dt| <= tolT; a different prim is then accepted only if the
/// ray really hits it there: shared edges, coplanar duplicates). Otherwise the ray is 'disputed' and
/// settled in double precision: a library miss is right only if no hit is robustly inside a
/// triangle; a library hit is right only if its t lies between the closest loose and the closest
/// strict exact hit and its prim is really hit at that t.
struct CheckReport
{
	size_t rays = 0, libHits = 0, oracleHits = 0, primDiffs = 0, disputes = 0, failures = 0;
	std::string details;  // the first failures, one per line, with the full ray
	std::string Summary() const;
	void Fail( const std::string& line );
};

void CheckClosest( const TriangleOracle& oracle, const std::vector<ORay>& rays, float tmax,
	const std::vector<OHit>& expected, const std::vector<LibHit>& got, const Tolerance& tol, CheckReport& report );
/// occT: the query distance of each ray; closest: the oracle's closest hits with no distance limit.
void CheckOccluded( const TriangleOracle& oracle, const std::vector<ORay>& rays, const std::vector<float>& occT,
	const std::vector<OHit>& closest, const std::vector<uint8_t>& got, const Tolerance& tol, CheckReport& report );
/// Closest hit of one ray checked in double precision only (for small adversarial inputs).
bool CheckOneExact( const TriangleOracle& oracle, const ORay& ray, float tmax, const LibHit& got, const Tolerance& tol,
	std::string* why );

/// Per ray, whether two runs gave bit-identical hits (t, u, v, prim); the first difference in *why.
bool IdenticalHits( const std::vector<LibHit>& a, const std::vector<LibHit>& b, std::string* why );

// ---- the tree, walked without the library's statistics -----------------------------------------------

struct TreeWalk
{
	bool ok = true;
	std::string error;
	uint32_t nodes = 0, interior = 0, leaves = 0, prims = 0, maxDepth = 0;  // depth: edges from the root
	double sah = 0;                 // c_trav per interior node, c_int per prim, area-weighted / root area
	std::vector<uint32_t> refs;     // references per primitive index
	std::vector<uint32_t> subtreePrims;  // per node index: prims below it (0 for unreached nodes)
};
/// Walks bvhNode from the root; checks child indices, cycles, child boxes inside parents, leaf
/// ranges inside primIdx, and (checkTriangles) leaf boxes around their triangles' vertices.
TreeWalk WalkTree( const tinybvh::BVH& bvh, bool checkTriangles = true );

/// Validate() plus WalkTree() plus NodeCount/LeafCount/PrimCount against the walk, depth bound, and
/// every primitive i with inTree[i] referenced exactly once (all of [0, triCount) if inTree is null).
::testing::AssertionResult ValidBVH( const tinybvh::BVH& bvh, const std::vector<uint8_t>* inTree = nullptr,
	bool checkTriangles = true );

/// The same tree bit for bit: node and index counts, every node in use (slot 1 is documented as
/// unused, so its bytes are not compared) and primIdx; names the first difference.
::testing::AssertionResult SameTree( const tinybvh::BVH& a, const tinybvh::BVH& b );

/// Leaves, and instances past the first of their leaf, of a float or double TLAS (slot 1 is unused
/// and skipped); each of those extra instances goes to extra( first of the leaf, extra one ).
template <class TLAS, class F> void CountLeafSharing( const TLAS& tlas, uint64_t& leaves, uint64_t& shared, F&& extra )
{
	for (uint64_t i = 0; i < tlas.usedNodes; i++)
	{
		const auto& n = tlas.bvhNode[i];
		if (i == 1 || !n.isLeaf()) continue;
		leaves++;
		for (uint64_t k = 1; k < n.triCount; k++) shared++, extra( tlas.primIdx[n.leftFirst], tlas.primIdx[n.leftFirst + k] );
	}
}

/// Threads of this process (entries in /proc/self/task); -1 where that cannot be read.
int ThreadCount();

/// The good tree that ExpectMalformedSourcesRefused spoils: the BVH of GridCube( 8 ) (shapes.h),
/// with its vertices kept alive, and a ray that hits it.
const tinybvh::BVH& MalformedTestSource( tinybvh::Ray& ray );

/// MalformedTestSource made malformed five ways: a cycle, children out of range, a leaf past
/// primIdx, a leaf of absurd size, a leaf over every reference (overlapping the others).
/// convert( bad ) must return false with "malformed" in layout.LastError(), every ray must then
/// miss, and convert( good ) must work again, with good's hit.
template <class Layout, class Convert> void ExpectMalformedSourcesRefused( Layout& layout, Convert&& convert )
{
	tinybvh::Ray ray;
	const tinybvh::BVH& good = MalformedTestSource( ray );
	tinybvh::Ray expect = ray;
	good.Intersect( expect );
	ASSERT_LT( expect.hit.t, 1e30f );
	ASSERT_FALSE( good.bvhNode[0].isLeaf() );
	uint32_t inner = 0, leaf = 2;  // an interior node below the root, a leaf
	for (uint32_t i = 2; i < good.usedNodes && !inner; i++) if (!good.bvhNode[i].isLeaf()) inner = i;
	ASSERT_NE( inner, 0u );
	while (!good.bvhNode[leaf].isLeaf()) leaf++;
	for (int kind = 0; kind < 5; kind++)
	{
		tinybvh::BVH bad = good;
		if (kind == 0) bad.bvhNode[inner].leftFirst = good.bvhNode[0].leftFirst;  // back to the root's children
		if (kind == 1) bad.bvhNode[inner].leftFirst = good.usedNodes + 10;
		if (kind == 2) bad.bvhNode[leaf].leftFirst = good.idxCount;
		if (kind == 3) bad.bvhNode[leaf].triCount = 0xfffffff0u;
		if (kind == 4) bad.bvhNode[leaf].leftFirst = 0, bad.bvhNode[leaf].triCount = good.idxCount;
		EXPECT_FALSE( convert( bad ) ) << kind;
		EXPECT_NE( std::string( layout.LastError() ).find( "malformed" ), std::string::npos ) << kind << ": " << layout.LastError();
		tinybvh::Ray r = ray;
		EXPECT_EQ( layout.Intersect( r ), 0 ) << kind;
		EXPECT_EQ( r.hit.t, 1e30f ) << kind;
		EXPECT_FALSE( layout.IsOccluded( ray ) ) << kind;
		ASSERT_TRUE( convert( good ) ) << kind << ": " << layout.LastError();
		layout.Intersect( r );
		EXPECT_NEAR( r.hit.t, expect.hit.t, 1e-5f * expect.hit.t ) << kind;
	}
}

} // namespace tbt
