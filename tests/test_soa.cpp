// test_soa.cpp - BVH_SoA against the plain BVH it is converted from and against the brute-force
// oracle: every builder (Build, BuildHQ, BuildAVX, indexed Build, BuildQuick) on every shared scene
// must give the closest hits of BVH (the same hit or miss, t within the scene's tolerance: its
// leaves are 4-triangle blocks tested in SIMD, t computed in float, and small subtrees become one
// leaf; another prim only at the same t) and the same occlusion answers; plus the odd inputs
// (empty, one triangle, NaN / zero / axis-parallel rays), custom geometry (the BVH's own tests: the
// very same hits), Refit, Optimize, Save / Load and an allocator that fails.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <string>

#include "shapes.h"
#include "test_common.h"

using tinybvh::bvhvec3;
using tinybvh::bvhvec4;
using tinybvh::BVH;
using tinybvh::BVH_SoA;
using tinybvh::Ray;

namespace
{

enum class Builder { Build, BuildHQ, BuildAVX, Indexed, Quick };
const Builder kBuilders[] = { Builder::Build, Builder::BuildHQ, Builder::BuildAVX, Builder::Indexed, Builder::Quick };
const char* Name( Builder b )
{
	switch (b)
	{
	case Builder::Build: return "Build";
	case Builder::BuildHQ: return "BuildHQ";
	case Builder::BuildAVX: return "BuildAVX";
	case Builder::Indexed: return "indexed Build";
	default: return "BuildQuick";
	}
}

// The same builder on the plain BVH and on the SoA layout (whose bvh member it builds).
void BuildBoth( Builder b, const tbx::Mesh& mesh, BVH& bvh, BVH_SoA& soa )
{
	const bvhvec4* v = mesh.tris.data();
	switch (b)
	{
	case Builder::Build: bvh.Build( v, mesh.triCount ), soa.Build( v, mesh.triCount ); break;
	case Builder::BuildHQ: bvh.BuildHQ( v, mesh.triCount ), soa.BuildHQ( v, mesh.triCount ); break;
	case Builder::BuildAVX: bvh.BuildAVX( v, mesh.triCount ), soa.BuildAVX( v, mesh.triCount ); break;
	case Builder::Indexed:
		bvh.Build( mesh.positions.data(), mesh.indices.data(), mesh.triCount );
		soa.Build( mesh.positions.data(), mesh.indices.data(), mesh.triCount );
		break;
	case Builder::Quick: bvh.BuildQuick( v, mesh.triCount ), soa.bvh.BuildQuick( v, mesh.triCount ), soa.ConvertFrom( soa.bvh ); break;
	}
}

std::vector<tbt::OHit> AsOracleHits( const std::vector<tbt::LibHit>& h )
{
	std::vector<tbt::OHit> o( h.size() );
	for (size_t i = 0; i < h.size(); i++) if (h[i].hit) o[i].t = h[i].t, o[i].prim = h[i].prim;
	return o;
}

// Closest hits (t within tolT) and occlusion of soa are bvh's, ray by ray.
::testing::AssertionResult SameAsBVH( const BVH& bvh, const BVH_SoA& soa, const std::vector<tbt::ORay>& rays, double extent )
{
	const std::vector<tbt::LibHit> want = tbt::TraceClosest( bvh, rays );
	const std::vector<float> occT = tbt::OcclusionDistances( AsOracleHits( want ), extent, 77 );
	const tbt::LayoutDiff d = tbt::CompareLayout( soa, rays, want, tbt::TraceOccluded( bvh, rays, occT ), occT, 1e-4 * extent );
	if (d.Bad() > 0) return ::testing::AssertionFailure() << d.Summary();
	return ::testing::AssertionSuccess();
}

// The leaves of soa (nodes and the root leaf) hold bvh.idxCount primitive references in all; each
// leaf's blocks lie in block[0 .. usedBlocks), and the subtrees collapsed into one leaf have at most
// 16 (a leaf of the source may be larger); fewer nodes than the source's interior nodes (the
// collapse happened). The tree's shape, against an independent walk of the layout.
::testing::AssertionResult LeavesHoldEveryReference( const BVH& bvh, const BVH_SoA& soa )
{
	uint64_t refs = soa.rootCount;
	uint32_t sourceLeafMax = 0, interior = 0;
	for (uint32_t i = 0; i < bvh.usedNodes; i++) if (i != 1)
	{
		if (bvh.bvhNode[i].isLeaf()) sourceLeafMax = std::max( sourceLeafMax, bvh.bvhNode[i].triCount );
		else interior++;
	}
	for (uint32_t i = 0; i < soa.usedNodes && soa.rootCount == 0; i++) for (int c = 0; c < 2; c++)
	{
		const uint32_t n = soa.bvhNode[i].count[c], first = soa.bvhNode[i].child[c];
		if (n == 0) { if (first >= soa.usedNodes) return ::testing::AssertionFailure() << "node " << i << ": child " << first << " out of range"; continue; }
		if (n > std::max( 16u, sourceLeafMax )) return ::testing::AssertionFailure() << "node " << i << ": a leaf of " << n << " primitives";
		if (first + ( n + 3 ) / 4 > soa.usedBlocks) return ::testing::AssertionFailure() << "node " << i << ": blocks out of range";
		refs += n;
	}
	if (refs != bvh.idxCount) return ::testing::AssertionFailure() << "leaves hold " << refs << " references, the BVH " << bvh.idxCount;
	if (interior > 2 && soa.usedNodes >= interior) return ::testing::AssertionFailure() << soa.usedNodes << " nodes, no fewer than the BVH's " << interior;
	return ::testing::AssertionSuccess();
}

class SoAScene : public ::testing::TestWithParam<std::string>
{
};

TEST_P( SoAScene, EveryBuilderGivesTheHitsOfThePlainBVH )
{
	const std::string name = GetParam();
	TBT_LOAD_SCENE( mesh, name );
	const tbt::SceneBounds bounds = tbt::BoundsOf( tbt::Floats( mesh.tris ), mesh.triCount );
	const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( tbt::Floats( mesh.tris ), mesh.triCount, bounds, tbt::TestRayCount( 30000 ), 4321 );
	for (Builder b : kBuilders)
	{
		BVH bvh;
		BVH_SoA soa;
		BuildBoth( b, mesh, bvh, soa );
		ASSERT_STREQ( soa.LastError(), "" ) << name << " " << Name( b );
		ASSERT_STREQ( soa.bvh.LastError(), "" ) << name << " " << Name( b );
		ASSERT_TRUE( soa.bvh.Validate() ) << name << " " << Name( b );
		EXPECT_EQ( soa.bvh.usedNodes, bvh.usedNodes ) << name << " " << Name( b ) << ": not the same tree";
		EXPECT_TRUE( SameAsBVH( bvh, soa, rays, bounds.extent ) ) << name << " " << Name( b );
		EXPECT_TRUE( LeavesHoldEveryReference( bvh, soa ) ) << name << " " << Name( b );
	}
}

TEST_P( SoAScene, ClosestHitAndOcclusionMatchBruteForce )
{
	// Independent of BVH: the SoA answers against the oracle.
	const std::string name = GetParam();
	TBT_LOAD_SCENE( mesh, name );
	BVH_SoA soa;
	soa.Build( mesh.tris.data(), mesh.triCount );
	const tbt::SceneBounds bounds = tbt::BoundsOf( tbt::Floats( mesh.tris ), mesh.triCount );
	const tbt::Tolerance tol = tbt::ToleranceFor( bounds );
	const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( tbt::Floats( mesh.tris ), mesh.triCount, bounds, tbt::TestRayCount( 30000 ), 99 );
	const tbt::TriangleOracle oracle( tbt::Floats( mesh.tris ), mesh.triCount );
	std::vector<tbt::OHit> expected( rays.size() );
	oracle.Closest( rays.data(), rays.size(), 1e30f, expected.data() );
	const std::vector<float> occT = tbt::OcclusionDistances( expected, bounds.extent, 5 );
	tbt::CheckReport closest, occlusion;
	tbt::CheckClosest( oracle, rays, 1e30f, expected, tbt::TraceClosest( soa, rays ), tol, closest );
	tbt::CheckOccluded( oracle, rays, occT, expected, tbt::TraceOccluded( soa, rays, occT ), tol, occlusion );
	EXPECT_EQ( closest.failures, 0u ) << name << ": " << closest.Summary();
	EXPECT_EQ( occlusion.failures, 0u ) << name << ": " << occlusion.Summary();
	EXPECT_GT( closest.oracleHits, rays.size() / 4 ) << name;
}

INSTANTIATE_TEST_SUITE_P( Scenes, SoAScene, ::testing::ValuesIn( tbt::SceneNames() ),
	[]( const ::testing::TestParamInfo<std::string>& p ) { return p.param; } );

// Rays that make the slab test divide by zero or run along planes, NaN and degenerate rays.
std::vector<tbt::ORay> OddRays()
{
	std::vector<tbt::ORay> rays;
	const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
	const float dirs[6][3] = { { 1, 0, 0 }, { -1, 0, 0 }, { 0, 1, 0 }, { 0, -1, 0 }, { 0, 0, 1 }, { 0, 0, -1 } };
	for (int d = 0; d < 6; d++) for (int i = 0; i <= 16; i++) for (int j = 0; j <= 16; j++)
	{
		// origins on the grid lines of the cube's faces (0, 1/8, ...), so rays run exactly along
		// face planes and edges, and just outside the cube
		const float a = -0.0625f + i * 0.0703125f, b = -0.0625f + j * 0.0703125f, c = -2.0f * ( dirs[d][0] + dirs[d][1] + dirs[d][2] ) + 0.5f;
		float o[3];
		const int axis = dirs[d][0] != 0 ? 0 : dirs[d][1] != 0 ? 1 : 2;
		o[axis] = c, o[( axis + 1 ) % 3] = a, o[( axis + 2 ) % 3] = b;
		rays.push_back( tbt::MakeORay( o[0], o[1], o[2], dirs[d][0], dirs[d][1], dirs[d][2], false ) );
		rays.push_back( tbt::MakeORay( o[0], o[1], o[2], dirs[d][0] + 1e-7f, dirs[d][1] - 1e-7f, dirs[d][2] + 1e-7f ) );
	}
	rays.push_back( tbt::MakeORay( nan, 0.5f, 0.5f, 1, 0, 0, false ) );
	rays.push_back( tbt::MakeORay( -2, 0.5f, 0.5f, nan, 0, 0, false ) );
	rays.push_back( tbt::MakeORay( -2, 0.5f, 0.5f, 0, 0, 0, false ) );
	rays.push_back( tbt::MakeORay( -inf, 0.5f, 0.5f, 1, 0, 0, false ) );
	rays.push_back( tbt::MakeORay( 0.5f, 0.5f, 0.5f, 1, 1, 1 ) );  // from inside
	return rays;
}

TEST( SoAOddInput, AxisParallelNaNAndDegenerateRaysOnAGridCube )
{
	const tbt::Shape cube = tbt::GridCube( 8 );
	const std::vector<float> flat = cube.Flat4();
	const bvhvec4* v = (const bvhvec4*)flat.data();
	BVH bvh;
	BVH_SoA soa;
	bvh.Build( v, cube.TriCount() ), soa.Build( v, cube.TriCount() );
	const std::vector<tbt::ORay> rays = OddRays();
	EXPECT_TRUE( SameAsBVH( bvh, soa, rays, 2.0 ) );
	// and in double precision against the oracle
	const tbt::TriangleOracle oracle( flat.data(), cube.TriCount() );
	const tbt::SceneBounds bounds = tbt::BoundsOf( flat.data(), cube.TriCount() );
	const tbt::Tolerance tol = tbt::ToleranceFor( bounds );
	const std::vector<tbt::LibHit> got = tbt::TraceClosest( soa, rays );
	size_t hits = 0;
	for (size_t i = 0; i < rays.size(); i++)
	{
		std::string why;
		const bool finite = std::isfinite( rays[i].o[0] ) && std::isfinite( rays[i].d[0] ) && ( rays[i].d[0] != 0 || rays[i].d[1] != 0 || rays[i].d[2] != 0 );
		if (!finite) { EXPECT_FALSE( got[i].hit ) << "invalid ray " << i << " must miss"; continue; }
		EXPECT_TRUE( tbt::CheckOneExact( oracle, rays[i], 1e30f, got[i], tol, &why ) ) << "ray " << i << ": " << why;
		hits += got[i].hit;
	}
	EXPECT_GT( hits, rays.size() / 4 );
}

TEST( SoAOddInput, EmptyOneTriangleAndOneLeafTrees )
{
	BVH_SoA empty;
	empty.Build( (const bvhvec4*)nullptr, 0 );
	Ray r( bvhvec3( 0, 0, -1 ), bvhvec3( 0, 0, 1 ) );
	EXPECT_EQ( empty.Intersect( r ), 0 );
	EXPECT_EQ( r.hit.t, 1e30f );
	EXPECT_FALSE( empty.IsOccluded( r ) );
	BVH_SoA never;  // never built or converted
	EXPECT_EQ( never.Intersect( r ), 0 );
	EXPECT_FALSE( never.IsOccluded( r ) );

	// one triangle: the root is a leaf (the layout's rootCount path)
	const bvhvec4 tri[3] = { bvhvec4( -1, -1, 0, 0 ), bvhvec4( 1, -1, 0, 0 ), bvhvec4( 0, 1, 0, 0 ) };
	BVH_SoA one;
	one.Build( tri, 1 );
	EXPECT_EQ( one.rootCount, 1u );
	Ray a( bvhvec3( 0, 0, -1 ), bvhvec3( 0, 0, 1 ) );
	one.Intersect( a );
	EXPECT_FLOAT_EQ( a.hit.t, 1.0f );
	EXPECT_EQ( a.hit.prim, 0u );
	EXPECT_TRUE( one.IsOccluded( Ray( bvhvec3( 0, 0, -1 ), bvhvec3( 0, 0, 1 ), 2 ) ) );
	EXPECT_FALSE( one.IsOccluded( Ray( bvhvec3( 0, 0, -1 ), bvhvec3( 0, 0, 1 ), 0.5f ) ) );
	Ray miss( bvhvec3( 5, 0, -1 ), bvhvec3( 0, 0, 1 ) );
	one.Intersect( miss );
	EXPECT_EQ( miss.hit.t, 1e30f );

	// a NaN triangle stays out; the valid one is still hit
	const float nan = std::numeric_limits<float>::quiet_NaN();
	const bvhvec4 two[6] = { bvhvec4( nan, 0, 0, 0 ), bvhvec4( 1, 0, 0, 0 ), bvhvec4( 0, 1, 0, 0 ), tri[0], tri[1], tri[2] };
	BVH_SoA withNaN;
	withNaN.Build( two, 2 );
	Ray b( bvhvec3( 0, 0, -1 ), bvhvec3( 0, 0, 1 ) );
	withNaN.Intersect( b );
	EXPECT_EQ( b.hit.prim, 1u );
	EXPECT_FLOAT_EQ( b.hit.t, 1.0f );
}

// Custom geometry: spheres of radius 0.05 on a grid; the SoA uses bvh's callbacks.
bvhvec3 SphereCentre( unsigned i ) { return bvhvec3( (float)( i % 10 ), (float)( ( i / 10 ) % 10 ), (float)( i / 100 ) ) * 0.3f; }
void SphereBox( const unsigned i, bvhvec3& bmin, bvhvec3& bmax ) { bmin = SphereCentre( i ) - 0.05f, bmax = SphereCentre( i ) + 0.05f; }
bool SphereHit( const Ray& ray, unsigned i, float& t )
{
	const bvhvec3 oc = ray.O - SphereCentre( i );
	const float b = tinybvh::tinybvh_dot( oc, ray.D ), c = tinybvh::tinybvh_dot( oc, oc ) - 0.0025f, d = b * b - c;
	if (d < 0) return false;
	t = -b - std::sqrt( d );
	return t > 0 && t < ray.hit.t;
}
bool SphereIntersect( Ray& ray, const unsigned i )
{
	float t;
	if (!SphereHit( ray, i, t )) return false;
	ray.hit.t = t, ray.hit.prim = i, ray.hit.u = ray.hit.v = 0;
	return true;
}
bool SphereOccluded( const Ray& ray, const unsigned i )
{
	float t;
	return SphereHit( ray, i, t );
}

TEST( SoACustom, SpheresGiveTheHitsOfThePlainBVH )
{
	BVH bvh;
	BVH_SoA soa;
	bvh.Build( SphereBox, 1000 ), soa.Build( SphereBox, 1000 );
	bvh.customIntersect = soa.bvh.customIntersect = SphereIntersect;
	bvh.customIsOccluded = soa.bvh.customIsOccluded = SphereOccluded;
	EXPECT_EQ( soa.block, nullptr );
	std::vector<tbt::ORay> rays;
	for (int i = 0; i < 4000; i++)
	{
		const float a = (float)( i % 63 ) / 63.0f, b = (float)( i / 63 ) / 63.0f;
		rays.push_back( tbt::MakeORay( -1, a * 3, b * 3, 1, 0.3f * ( a - 0.5f ), 0.2f * ( b - 0.5f ) ) );
	}
	EXPECT_TRUE( SameAsBVH( bvh, soa, rays, 5.0 ) );
	// custom geometry: bvh's tree and callbacks, the very same hits
	std::string why;
	EXPECT_TRUE( tbt::IdenticalHits( tbt::TraceClosest( bvh, rays ), tbt::TraceClosest( soa, rays ), &why ) ) << why;
	size_t hits = 0;
	for (const tbt::LibHit& h : tbt::TraceClosest( soa, rays )) hits += h.hit;
	EXPECT_GT( hits, 100u );
}

TEST( SoAMaintenance, RefitOptimizeSaveLoad )
{
	TBT_LOAD_SCENE( mesh, "bunny_lowres" );
	std::vector<bvhvec4> verts = mesh.tris;
	const tbt::SceneBounds bounds = tbt::BoundsOf( tbt::Floats( verts ), mesh.triCount );
	const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( tbt::Floats( verts ), mesh.triCount, bounds, tbt::TestRayCount( 20000 ), 8 );
	BVH_SoA soa;
	soa.Build( verts.data(), mesh.triCount );
	BVH ref;
	ref.Build( verts.data(), mesh.triCount );
	// refit after a deformation: the same hits as a refitted BVH
	for (bvhvec4& v : verts) v = bvhvec4( v.x * 1.1f, v.y + 0.3f * v.x, v.z, 0 );
	ASSERT_TRUE( soa.Refit() ) << soa.LastError();
	ASSERT_TRUE( ref.Refit() ) << ref.LastError();
	EXPECT_TRUE( soa.bvh.Validate() );
	EXPECT_TRUE( SameAsBVH( ref, soa, rays, bounds.extent ) ) << "after Refit";
	// optimise: the layout follows its bvh
	const float before = soa.bvh.SAHCost();
	ASSERT_TRUE( soa.Optimize( 2 ) ) << soa.LastError();
	EXPECT_LE( soa.bvh.SAHCost(), before * 1.0001f );
	EXPECT_TRUE( SameAsBVH( soa.bvh, soa, rays, bounds.extent ) ) << "after Optimize";
	// save and load into a fresh layout
	const std::string file = ::testing::TempDir() + "tbt_soa.bvh";
	ASSERT_TRUE( soa.Save( file.c_str() ) ) << soa.LastError();
	BVH_SoA loaded;
	ASSERT_TRUE( loaded.Load( file.c_str(), verts.data(), mesh.triCount ) ) << loaded.LastError();
	std::string why;
	EXPECT_TRUE( tbt::IdenticalHits( tbt::TraceClosest( soa, rays ), tbt::TraceClosest( loaded, rays ), &why ) ) << why;
	// a file for other vertices is refused; the layout stays usable and empty
	BVH_SoA wrong;
	EXPECT_FALSE( wrong.Load( file.c_str(), verts.data(), mesh.triCount - 1 ) );
	EXPECT_STRNE( wrong.LastError(), "" );
	Ray r = tbt::ToRay( rays[0] );
	EXPECT_EQ( wrong.Intersect( r ), 0 );
	std::remove( file.c_str() );
}

// A malformed source (a cycle, a child or a leaf range out of bounds) is refused with a reason, the
// layout then misses every ray, and a good source converts again.
TEST( SoAOddInput, MalformedSourceIsRefused )
{
	BVH_SoA soa;
	tbt::ExpectMalformedSourcesRefused( soa, [&]( const BVH& b ) { return soa.ConvertFrom( b ); } );
}

// An allocator that fails after a number of allocations.
struct Budget { int left; };
void* LimitedMalloc( size_t size, void* user )
{
	Budget* b = (Budget*)user;
	if (b->left-- <= 0) return nullptr;
	return tinybvh::malloc64( size, nullptr );
}
void LimitedFree( void* p, void* ) { tinybvh::free64( p, nullptr ); }

TEST( SoAMemory, FailedAllocationIsReportedAndRaysMiss )
{
	TBT_LOAD_SCENE( mesh, "teapot" );
	BVH source;
	source.Build( mesh.tris.data(), mesh.triCount );
	for (int allowed = 3; allowed <= 5; allowed++)  // source copy (3 buffers) ok, then nodes or triangles fail
	{
		Budget budget{ allowed };
		tinybvh::BVHContext ctx;
		ctx.malloc = LimitedMalloc, ctx.free = LimitedFree, ctx.userdata = &budget;
		BVH_SoA soa( ctx );
		source.context = ctx;  // the copy into soa.bvh allocates through the source's context
		const bool ok = soa.ConvertFrom( source );
		source.context = tinybvh::BVHContext();
		Ray r( bvhvec3( 0, 0, -100 ), bvhvec3( 0, 0, 1 ) );
		if (!ok)
		{
			EXPECT_STRNE( soa.LastError(), "" ) << allowed;
			EXPECT_EQ( soa.Intersect( r ), 0 ) << allowed;
			EXPECT_FALSE( soa.IsOccluded( r ) ) << allowed;
		}
		else EXPECT_GE( allowed, 5 );
	}
}

} // namespace
