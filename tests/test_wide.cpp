// test_wide.cpp - the wide layouts: MBVH<4>, MBVH<8> (collapsed trees, traced with the BVH's exact
// tests) and BVH4_CPU, BVH8_CPU (SIMD nodes, SIMD watertight triangle leaves). Every layout over every
// builder on every shared scene is checked ray by ray against the plain BVH it was made from and
// against the brute-force oracle; plus deep trees, NaN / zero / axis-parallel rays, tiny scenes whose
// leaves have empty lanes, refit, optimize, save / load and custom geometry (MBVH: traced through
// the callbacks, as the BVH; the CPU layouts refuse it).
//
// Tolerance: MBVH must agree with the BVH on every ray (same box and triangle tests; on an exact tie
// between two triangles the prim may differ, t may not). The CPU layouts run the BVH's watertight
// test in SIMD, in/out exactly as the BVH decides but t in float (last bits differ) except where an
// edge function is zero (decided in double, as the BVH): they must agree with the BVH on every hit, miss and occlusion too (t within the
// set's tolerance; other prims at equal t are counted and printed).
#include <array>
#include <cmath>
#include <cstdio>
#include <limits>
#include <set>

#include "shapes.h"
#include "spheres.h"
#include "test_common.h"

namespace
{

using tinybvh::bvhvec3;
using tinybvh::bvhvec4;

// The four wide layouts made from one BVH (bvh8's), each validated.
struct WideSet
{
	tinybvh::BVH8_CPU b8;
	tinybvh::BVH4_CPU b4;
	tinybvh::MBVH<4> m4;
	tinybvh::MBVH<8> m8;
	::testing::AssertionResult Convert()
	{
		std::string why;
		if (!b4.ConvertFrom( b8.bvh ) || !m4.ConvertFrom( b8.bvh ) || !m8.ConvertFrom( b8.bvh ))
			return ::testing::AssertionFailure() << "ConvertFrom failed: " << b4.LastError() << m4.LastError() << m8.LastError();
		if (!m4.Validate( &why ) || !m8.Validate( &why ) || !b8.mbvh.Validate( &why ) || !b4.mbvh.Validate( &why ))
			return ::testing::AssertionFailure() << "an MBVH is invalid: " << why;
		return ::testing::AssertionSuccess();
	}
};

// Checks all four against bvh8's BVH on the rays: MBVH exactly, the CPU layouts with t within tolT.
void CheckSet( const WideSet& s, const std::string& label, const std::vector<tbt::ORay>& rays, const std::vector<float>& occT,
	double tolT, bool print = true )
{
	const std::vector<tbt::LibHit> ref = tbt::TraceClosest( s.b8.bvh, rays );
	const std::vector<uint8_t> refOcc = tbt::TraceOccluded( s.b8.bvh, rays, occT );
	const tbt::LayoutDiff d4 = tbt::CompareLayout( s.m4, rays, ref, refOcc, occT, tolT ), d8 = tbt::CompareLayout( s.m8, rays, ref, refOcc, occT, tolT );
	EXPECT_EQ( d4.Bad(), 0u ) << label << " MBVH<4>: " << d4.Summary();
	EXPECT_EQ( d8.Bad(), 0u ) << label << " MBVH<8>: " << d8.Summary();
	const tbt::LayoutDiff c4 = tbt::CompareLayout( s.b4, rays, ref, refOcc, occT, tolT ), c8 = tbt::CompareLayout( s.b8, rays, ref, refOcc, occT, tolT );
	EXPECT_EQ( c4.Bad(), 0u ) << label << " BVH4_CPU: " << c4.Summary();
	EXPECT_EQ( c8.Bad(), 0u ) << label << " BVH8_CPU: " << c8.Summary();
	if (print)
		printf( "  %-34s BVH4_CPU differs on %zu, BVH8_CPU on %zu of %zu rays (other prim at equal t: %zu, %zu)\n", label.c_str(), c4.Bad(),
			c8.Bad(), rays.size(), c4.primDiff, c8.primDiff );
}

// ---- every layout x every builder x every shared scene ----------------------------------------------

// A scene's rays (tbt::MakeSceneRays), the oracle's closest hits for them and occlusion distances.
struct SceneRays
{
	SceneRays( const std::vector<bvhvec4>& tris, uint32_t triCount, size_t count, uint32_t seed, uint32_t occSeed )
		: bounds( tbt::BoundsOf( tbt::Floats( tris ), triCount ) ), tol( tbt::ToleranceFor( bounds ) ),
		rays( tbt::MakeSceneRays( tbt::Floats( tris ), triCount, bounds, tbt::TestRayCount( count ), seed ) ),
		oracle( tbt::Floats( tris ), triCount ), expected( rays.size() )
	{
		oracle.Closest( rays.data(), rays.size(), 1e30f, expected.data() );
		occT = tbt::OcclusionDistances( expected, bounds.extent, occSeed );
	}
	tbt::SceneBounds bounds;
	tbt::Tolerance tol;
	std::vector<tbt::ORay> rays;
	tbt::TriangleOracle oracle;
	std::vector<tbt::OHit> expected;
	std::vector<float> occT;
};

class WideScenes : public ::testing::TestWithParam<std::string>
{
};

TEST_P( WideScenes, EveryBuilderMatchesBVHAndOracle )
{
	const std::string name = GetParam();
	TBT_LOAD_SCENE( mesh, name );
	const SceneRays scene( mesh.tris, mesh.triCount, 30000, 4321, 77 );
	const tbt::Tolerance& tol = scene.tol;
	const std::vector<tbt::ORay>& rays = scene.rays;
	const tbt::TriangleOracle& oracle = scene.oracle;
	const std::vector<tbt::OHit>& expected = scene.expected;
	const std::vector<float>& occT = scene.occT;
	const bvhvec4* v = mesh.tris.data();
	const uint32_t n = mesh.triCount;
	struct Builder { const char* name; void ( *make )( tinybvh::BVH8_CPU&, const bvhvec4*, uint32_t ); };
	const Builder builders[] = {
		{ "Build", []( tinybvh::BVH8_CPU& l, const bvhvec4* p, uint32_t c ) { l.Build( p, c ); } },
		{ "BuildHQ", []( tinybvh::BVH8_CPU& l, const bvhvec4* p, uint32_t c ) { l.BuildHQ( p, c ); } },
		{ "BuildAVX", []( tinybvh::BVH8_CPU& l, const bvhvec4* p, uint32_t c ) { l.BuildAVX( p, c ); } },
		{ "Build (full sweep)", []( tinybvh::BVH8_CPU& l, const bvhvec4* p, uint32_t c ) { l.bvh.useFullSweep = true; l.Build( p, c ); } },
		{ "Build + Optimize", []( tinybvh::BVH8_CPU& l, const bvhvec4* p, uint32_t c ) { l.Build( p, c ); l.Optimize( 2 ); } },
	};
	for (const Builder& b : builders)
	{
		WideSet s;
		b.make( s.b8, v, n );
		std::string why;
		if (s.b8.bvh.refittable) ASSERT_TRUE( tbt::ValidBVH( s.b8.bvh ) ) << name << " " << b.name;
		else ASSERT_TRUE( s.b8.bvh.Validate( &why ) ) << name << " " << b.name << ": " << why;  // BuildHQ: split references
		ASSERT_TRUE( s.Convert() ) << name << " " << b.name;
		const std::string label = name + " / " + b.name;
		CheckSet( s, label, rays, occT, tol.tolT );
		// and the fast layouts against the independent oracle (closest hit)
		tbt::CheckReport r8, r4;
		tbt::CheckClosest( oracle, rays, 1e30f, expected, tbt::TraceClosest( s.b8, rays ), tol, r8 );
		tbt::CheckClosest( oracle, rays, 1e30f, expected, tbt::TraceClosest( s.b4, rays ), tol, r4 );
		EXPECT_EQ( r8.failures, 0u ) << label << " BVH8_CPU vs oracle: " << r8.Summary();
		EXPECT_EQ( r4.failures, 0u ) << label << " BVH4_CPU vs oracle: " << r4.Summary();
	}
}

INSTANTIATE_TEST_SUITE_P( Scenes, WideScenes, ::testing::ValuesIn( tbt::SceneNames() ),
	[]( const ::testing::TestParamInfo<std::string>& info ) { return info.param; } );

// Leaves of 2 and 3 blocks (leafPrims 8 and 12): BVH8_CPU tests such leaves two blocks at a time
// (with AVX), then the odd block alone; the hits must stay those of the BVH and of the oracle.
TEST( Wide, LeavesOfSeveralBlocks )
{
	TBT_LOAD_SCENE( mesh, "bunny_lowres" );
	const SceneRays scene( mesh.tris, mesh.triCount, 20000, 99, 5 );
	const std::vector<tbt::ORay>& rays = scene.rays;
	for (uint32_t leafPrims : { 8u, 12u })
	{
		WideSet s;
		s.b8.leafPrims = s.b4.leafPrims = leafPrims;
		s.b8.Build( mesh.tris.data(), mesh.triCount );
		ASSERT_TRUE( s.Convert() );
		uint32_t leaves = 0;  // leaf references; fewer than blocks: some leaves have several blocks
		for (uint32_t i = 0; i < s.b8.usedNodes; i++) for (int c = 0; c < 8; c++)
			leaves += ( s.b8.node[i].child[c] & tinybvh::BVH8_CPU::LEAF_BIT ) ? 1 : 0;
		EXPECT_LT( leaves + leaves / 4, s.b8.usedBlocks ) << leafPrims;
		const std::string label = "leafPrims " + std::to_string( leafPrims );
		CheckSet( s, label, rays, scene.occT, scene.tol.tolT );
		tbt::CheckReport r8;
		tbt::CheckClosest( scene.oracle, rays, 1e30f, scene.expected, tbt::TraceClosest( s.b8, rays ), scene.tol, r8 );
		EXPECT_EQ( r8.failures, 0u ) << label << " BVH8_CPU vs oracle: " << r8.Summary();
	}
}

// ---- structure ----------------------------------------------------------------------------------------

TEST( Wide, CollapseFillsNodesAndKeepsEveryPrimitive )
{
	TBT_LOAD_SCENE( mesh, "bunny_lowres" );
	tinybvh::MBVH<8> m8;
	m8.Build( mesh.tris.data(), mesh.triCount );
	std::string why;
	ASSERT_TRUE( m8.Validate( &why ) ) << why;
	EXPECT_LT( m8.NodeCount() - m8.LeafCount(), ( m8.bvh.NodeCount() - m8.bvh.LeafCount() ) / 3 );  // 8-wide: far fewer interior nodes
	EXPECT_EQ( m8.LeafCount(), m8.bvh.LeafCount() );                // leafPrims 0: the BVH's own leaves
	EXPECT_GT( m8.SAHCost(), 0.0f );
	tinybvh::BVH8_CPU b8;
	b8.Build( mesh.tris.data(), mesh.triCount );
	ASSERT_TRUE( b8.mbvh.Validate( &why ) ) << why;
	EXPECT_LE( b8.mbvh.LeafCount(), m8.LeafCount() );  // small subtrees merged into one block
	// every triangle in exactly one block, each lane holding its prim's vertices; the unused lanes
	// of a block repeat one of its used lanes
	std::vector<int> seen( mesh.triCount, 0 );
	for (uint32_t i = 0; i < b8.usedBlocks; i++)
	{
		const auto& bl = b8.block[i];
		std::set<uint32_t> prims;
		for (int l = 0; l < 4; l++)
		{
			const uint32_t prim = bl.prim[l] & 0x7fffffffu;
			ASSERT_LT( prim, mesh.triCount );
			prims.insert( prim );
			for (int k = 0; k < 3; k++) for (int a = 0; a < 3; a++)
				ASSERT_EQ( bl.v[k][a][l], mesh.tris[prim * 3 + k][a] ) << "block " << i << " lane " << l;
		}
		for (const uint32_t prim : prims) seen[prim]++;
	}
	for (uint32_t i = 0; i < mesh.triCount; i++) EXPECT_EQ( seen[i], 1 ) << "triangle " << i;
	EXPECT_GT( b8.UsedBytes(), 0u );
}

// The SAH-optimal collapse (leafPrims > 0) against its cost model, which the test evaluates itself:
// on small trees its cost equals the least cost over every way to collapse them, found by
// enumerating the cuts of each binary subtree (the sets of at most 8 descendants that cover it);
// on the shared scenes it is never above the greedy collapse (leafPrims 0), one of those ways.
namespace
{
typedef tinybvh::detail::WideCollapseCost WideCost;
double Area( const bvhvec3& lo, const bvhvec3& hi )
{
	const double dx = (double)hi.x - lo.x, dy = (double)hi.y - lo.y, dz = (double)hi.z - lo.z;
	return dx >= 0 && dy >= 0 && dz >= 0 ? dx * dy + dy * dz + dz * dx : 0;
}
double CollapsedCost( const tinybvh::MBVH<8>& m, uint32_t i = 0 )
{
	const auto& n = m.mbvhNode[i];
	if (n.isLeaf()) return Area( n.aabbMin, n.aabbMax ) * WideCost::Leaf( n.triCount );
	double c = WideCost::kNodeCost * Area( n.aabbMin, n.aabbMax );
	for (uint32_t k = 0; k < n.childCount; k++) c += CollapsedCost( m, n.child[k] );
	return c;
}
struct BruteCollapse
{
	const tinybvh::BVH& bvh;
	uint32_t leafPrims;
	std::vector<double> best;  // per binary node: least cost as one child slot (a leaf or a wide node)
	std::vector<uint32_t> prims;
	uint32_t Prims( uint32_t i )
	{
		const auto& n = bvh.bvhNode[i];
		return prims[i] = n.isLeaf() ? n.triCount : Prims( n.leftFirst ) + Prims( n.leftFirst + 1 );
	}
	// Every cut of subtree i with at most 'room' members, as lists of nodes.
	void Cuts( uint32_t i, uint32_t room, std::vector<std::vector<uint32_t>>& out )
	{
		out.push_back( { i } );
		const auto& n = bvh.bvhNode[i];
		if (n.isLeaf() || room < 2) return;
		std::vector<std::vector<uint32_t>> left, right;
		Cuts( n.leftFirst, room - 1, left );
		for (const auto& a : left)
		{
			right.clear();
			Cuts( n.leftFirst + 1, room - (uint32_t)a.size(), right );
			for (const auto& b : right) { out.push_back( a ); out.back().insert( out.back().end(), b.begin(), b.end() ); }
		}
	}
	double Best( uint32_t i )
	{
		const auto& n = bvh.bvhNode[i];
		const double area = Area( n.aabbMin, n.aabbMax );
		if (n.isLeaf()) return best[i] = area * WideCost::Leaf( n.triCount );
		Best( n.leftFirst ), Best( n.leftFirst + 1 );
		std::vector<std::vector<uint32_t>> left, right;
		double children = 1e300;
		Cuts( n.leftFirst, 7, left );
		for (const auto& a : left)
		{
			right.clear();
			Cuts( n.leftFirst + 1, 8 - (uint32_t)a.size(), right );
			double ca = 0;
			for (uint32_t c : a) ca += best[c];
			for (const auto& b : right)
			{
				double cb = ca;
				for (uint32_t c : b) cb += best[c];
				children = std::min( children, cb );
			}
		}
		const double asNode = WideCost::kNodeCost * area + children;
		return best[i] = prims[i] <= leafPrims ? std::min( asNode, area * WideCost::Leaf( prims[i] ) ) : asNode;
	}
	double Run()
	{
		best.assign( bvh.usedNodes, 0 ), prims.assign( bvh.usedNodes, 0 );
		Prims( 0 );
		return Best( 0 );
	}
};
} // namespace

TEST( Wide, SAHOptimalCollapseIsOptimal )
{
	for (uint64_t seed = 1; seed <= 12; seed++)
	{
		const tbt::Shape soup = tbt::RandomSoup( 40 + 10 * (uint32_t)seed, 0.3f, seed );
		const std::vector<float> flat = soup.Flat4();
		tinybvh::MBVH<8> m;
		m.bvh.BuildQuick( (const bvhvec4*)flat.data(), soup.TriCount() );  // midpoint splits: uneven, deep trees
		for (uint32_t leafPrims : { 1u, 4u, 8u, 13u })
		{
			ASSERT_TRUE( m.ConvertFrom( m.bvh, leafPrims ) );
			std::string why;
			ASSERT_TRUE( m.Validate( &why ) ) << why;
			const double got = CollapsedCost( m ), want = BruteCollapse{ m.bvh, leafPrims, {}, {} }.Run();
			// (the collapse sums its costs in float: near-ties may go either way)
			EXPECT_NEAR( got, want, 1e-5 * want ) << "seed " << seed << " leafPrims " << leafPrims;
		}
	}
	for (const std::string& name : tbt::SceneNames())
	{
		TBT_LOAD_SCENE( mesh, name );
		tinybvh::MBVH<8> greedy, optimal;
		greedy.Build( mesh.tris.data(), mesh.triCount );
		ASSERT_TRUE( optimal.ConvertFrom( greedy.bvh, 8 ) );
		std::string why;
		ASSERT_TRUE( optimal.Validate( &why ) ) << name << ": " << why;
		EXPECT_LT( CollapsedCost( optimal ), CollapsedCost( greedy ) ) << name;
	}
}

// Triangles halving in size towards a corner: a tree at the depth limit.
TEST( Wide, DeepTree )
{
	std::vector<bvhvec4> v;
	float s = 1;
	for (int i = 0; i < 120; i++, s *= 0.5f)
		v.push_back( bvhvec4( s, 0, 0, 0 ) ), v.push_back( bvhvec4( s * 1.5f, 0, 0, 0 ) ), v.push_back( bvhvec4( s, s * 0.5f, s * 0.25f, 0 ) );
	WideSet set;
	set.b8.Build( v.data(), 120 );
	ASSERT_TRUE( set.Convert() );
	std::vector<tbt::ORay> rays;
	std::vector<float> occT;
	s = 1;
	for (uint32_t i = 0; i < 120; i++, s *= 0.5f)  // straight at every triangle, from both sides, from its own scale
	{
		const bvhvec3 c = ( bvhvec3( v[i * 3] ) + bvhvec3( v[i * 3 + 1] ) + bvhvec3( v[i * 3 + 2] ) ) * ( 1.0f / 3 );
		const bvhvec3 nrm = tinybvh::tinybvh_normalize( tinybvh::tinybvh_cross( bvhvec3( v[i * 3 + 1] ) - bvhvec3( v[i * 3] ), bvhvec3( v[i * 3 + 2] ) - bvhvec3( v[i * 3] ) ) );
		for (float side : { 1.0f, -1.0f })
		{
			const bvhvec3 o = c + nrm * ( side * s );
			rays.push_back( tbt::MakeORay( o.x, o.y, o.z, -nrm.x * side, -nrm.y * side, -nrm.z * side ) );
			occT.push_back( 1.5f * s );
		}
	}
	CheckSet( set, "deep", rays, occT, 1e-5, false );
	const std::vector<tbt::LibHit> got = tbt::TraceClosest( set.b8, rays );
	size_t hits = 0;
	for (const auto& h : got) hits += h.hit ? 1 : 0;
	// Below about 2^-36 the triangles are too small for float (and the BVH's) ray arithmetic at
	// their own scale and every layout misses them alike; the 36 largest, 36 levels down, are hit.
	EXPECT_GE( hits, 60u );
}

// ---- odd rays -----------------------------------------------------------------------------------------

TEST( Wide, NaNInfAndZeroDirectionRaysMiss )
{
	TBT_LOAD_SCENE( mesh, "teapot" );
	WideSet s;
	s.b8.Build( mesh.tris.data(), mesh.triCount );
	ASSERT_TRUE( s.Convert() );
	const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
	const bvhvec3 c = ( mesh.bmin + mesh.bmax ) * 0.5f;
	std::vector<tinybvh::Ray> bad;
	for (int k = 0; k < 6; k++)
	{
		tinybvh::Ray r( c - bvhvec3( 0, 0, 10 ), bvhvec3( 0, 0, 1 ) );
		float* f = k < 3 ? &r.O.x : &r.D.x;
		f[k % 3] = nan;
		bad.push_back( r );
		f[k % 3] = inf;
		bad.push_back( r );
	}
	tinybvh::Ray zero( c - bvhvec3( 0, 0, 10 ), bvhvec3( 0, 0, 1 ) );
	zero.D = bvhvec3( 0, 0, 0 );
	bad.push_back( zero );
	bad.push_back( tinybvh::Ray( c - bvhvec3( 0, 0, 10 ), bvhvec3( 0, 0, 0 ) ) );  // normalised: NaN
	auto check = [&]( const auto& layout, const char* name ) {
		for (size_t i = 0; i < bad.size(); i++)
		{
			tinybvh::Ray r = bad[i];
			const float t0 = r.hit.t;
			EXPECT_EQ( layout.Intersect( r ), 0 ) << name << " ray " << i;
			EXPECT_EQ( r.hit.t, t0 ) << name << " ray " << i;
			EXPECT_FALSE( layout.IsOccluded( bad[i] ) ) << name << " ray " << i;
		}
	};
	check( s.b8, "BVH8_CPU" ), check( s.b4, "BVH4_CPU" ), check( s.m4, "MBVH<4>" ), check( s.m8, "MBVH<8>" );
}

// Axis-aligned rays on the planes of an axis-aligned mesh (a grid cube): zero direction components,
// origins exactly on box planes, rays along faces and edges.
// The cube [-scale, scale]^3. scale = 1e9 checks the clamp of SetupWideQuery that keeps o * r finite
// (o * 1e30 overflows for |o| > 3.4e8; the slab test would then see inf - inf).
static void AxisParallelRays( float scale )
{
	tbt::Shape cube = tbt::GridCube( 4 );
	cube.Transform( 2.0f * scale, -scale, -scale, -scale );  // grid lines at -1, -0.5, 0, 0.5, 1 (times scale)
	const std::vector<float> f4 = cube.Flat4();
	WideSet s;
	s.b8.Build( (const bvhvec4*)f4.data(), cube.TriCount() );
	ASSERT_TRUE( s.Convert() );
	std::vector<tbt::ORay> rays;
	const float coords[] = { -1.0f, -0.75f, -0.5f, 0.0f, 0.25f, 0.5f, 1.0f, 0.3f };
	for (int axis = 0; axis < 3; axis++) for (float a : coords) for (float b : coords) for (float sign : { 1.0f, -1.0f })
	{
		float o[3], d[3] = { 0, 0, 0 };
		o[axis] = -3 * sign * scale, o[( axis + 1 ) % 3] = a * scale, o[( axis + 2 ) % 3] = b * scale, d[axis] = sign;
		rays.push_back( tbt::MakeORay( o[0], o[1], o[2], d[0], d[1], d[2], false ) );
		d[( axis + 1 ) % 3] = -0.0f;  // negative zero components too
		rays.push_back( tbt::MakeORay( o[0], o[1], o[2], d[0], d[1], d[2], false ) );
	}
	const std::vector<float> occT( rays.size(), 10.0f * scale );
	// Rays along a face or an edge may legitimately differ between tests (a grazing hit): compare
	// only against the bound, and require the many clean rays to hit.
	// Far from the origin the float test's t is off by more than 1e-5 (rounding of O - v0 at 1e9):
	// there t is compared at the scale of the cube.
	CheckSet( s, "axis-parallel", rays, occT, scale == 1.0f ? 1e-5 : 10.0 * scale, false );
	size_t hits = 0;
	for (const auto& h : tbt::TraceClosest( s.b8, rays )) hits += h.hit ? 1 : 0;
	EXPECT_GT( hits, rays.size() / 2 ) << "scale " << scale;
}

TEST( Wide, AxisParallelRays ) { AxisParallelRays( 1.0f ); }
TEST( Wide, AxisParallelRaysFarFromTheOrigin ) { AxisParallelRays( 1e9f ); }

// ---- watertightness: rays through shared edges and vertices ---------------------------------------------

// Rays aimed at every vertex and edge midpoint of a closed icosphere (radius 1), from origins at
// distance 'dist': none may miss in any layout, and t must be the BVH's. With the float test alone
// a ray through a shared edge could miss both triangles when its origin is far from them (the bench
// rays of samurai_monastry had 2 such rays in 1.36M, bunny 1 in 1.39M). IntersectLanes now runs the
// watertight test itself (float edge functions exact in sign, the zero ones decided in double).
TEST( Wide, RaysThroughSharedEdgesAndVerticesNeverMiss )
{
	const tbt::Shape sphere = tbt::Icosphere( 4 );
	const std::vector<float> f4 = sphere.Flat4();
	WideSet s;
	s.b8.Build( (const bvhvec4*)f4.data(), sphere.TriCount() );
	ASSERT_TRUE( s.Convert() );
	std::vector<std::array<float, 3>> targets;
	for (uint32_t i = 0; i < sphere.VertexCount(); i++) targets.push_back( { sphere.pos[i * 3], sphere.pos[i * 3 + 1], sphere.pos[i * 3 + 2] } );
	for (uint32_t t = 0; t < sphere.TriCount(); t++) for (int e = 0; e < 3; e++)
	{
		const uint32_t a = sphere.idx[t * 3 + e], b = sphere.idx[t * 3 + ( e + 1 ) % 3];
		targets.push_back( { ( sphere.pos[a * 3] + sphere.pos[b * 3] ) * 0.5f, ( sphere.pos[a * 3 + 1] + sphere.pos[b * 3 + 1] ) * 0.5f,
			( sphere.pos[a * 3 + 2] + sphere.pos[b * 3 + 2] ) * 0.5f } );
	}
	for (const float dist : { 3.0f, 300.0f, 30000.0f })
	{
		tbt::Rng rng( 5 );
		std::vector<tbt::ORay> rays;
		for (const auto& tg : targets)
		{
			// from outside, roughly along the outward normal (jittered), straight at the target
			const float o[3] = { tg[0] * ( 1 + dist ) + rng.Range( -0.3f, 0.3f ) * dist, tg[1] * ( 1 + dist ) + rng.Range( -0.3f, 0.3f ) * dist,
				tg[2] * ( 1 + dist ) + rng.Range( -0.3f, 0.3f ) * dist };
			rays.push_back( tbt::MakeORay( o[0], o[1], o[2], tg[0] - o[0], tg[1] - o[1], tg[2] - o[2] ) );
		}
		const std::vector<tbt::LibHit> ref = tbt::TraceClosest( s.b8.bvh, rays );
		const std::vector<tbt::LibHit> got4 = tbt::TraceClosest( s.b4, rays ), got8 = tbt::TraceClosest( s.b8, rays );
		const std::vector<float> occT( rays.size(), 2 * dist + 2 );
		const std::vector<uint8_t> occ4 = tbt::TraceOccluded( s.b4, rays, occT ), occ8 = tbt::TraceOccluded( s.b8, rays, occT );
		size_t refMiss = 0, bad4 = 0, bad8 = 0;
		std::string first;
		for (size_t i = 0; i < rays.size(); i++)
		{
			refMiss += ref[i].hit ? 0 : 1;
			const double tol = 1e-5 * ( dist + 1 );
			const bool ok4 = got4[i].hit && std::fabs( (double)got4[i].t - ref[i].t ) <= tol && occ4[i];
			const bool ok8 = got8[i].hit && std::fabs( (double)got8[i].t - ref[i].t ) <= tol && occ8[i];
			bad4 += ok4 ? 0 : 1, bad8 += ok8 ? 0 : 1;
			if (( !ok4 || !ok8 ) && first.empty())
				first = "ray " + std::to_string( i ) + ": BVH t " + std::to_string( ref[i].t ) + ", BVH4_CPU " + ( got4[i].hit ? std::to_string( got4[i].t ) : "miss" ) +
					", BVH8_CPU " + ( got8[i].hit ? std::to_string( got8[i].t ) : "miss" );
		}
		EXPECT_EQ( refMiss, 0u ) << "distance " << dist << ": the BVH (watertight) missed";
		EXPECT_EQ( bad4, 0u ) << "distance " << dist << ": BVH4_CPU missed or was wrong on " << bad4 << " of " << rays.size() << "; " << first;
		EXPECT_EQ( bad8, 0u ) << "distance " << dist << ": BVH8_CPU missed or was wrong on " << bad8 << " of " << rays.size() << "; " << first;
		printf( "  distance %8.0f: %zu rays at vertices and edges, BVH4_CPU wrong on %zu, BVH8_CPU on %zu\n", dist, rays.size(), bad4, bad8 );
	}
}

// Rays exactly through the edges and vertices of a flat integer grid, straight down and straight
// up: every edge function there is exactly zero, so IntersectLanes hands the blocks to ExactLanes,
// the BVH's test in double. Inside the grid no ray may miss; on its open boundary hit or miss is
// the BVH's; t, u and v are the BVH's bit for bit, and the prim is one that the BVH's test hits
// there at that t (a ray through a shared edge hits both triangles at the same t).
TEST( Wide, RaysExactlyThroughGridEdgesTakeTheExactTest )
{
	const int n = 8;  // n x n unit squares at z = 0, two triangles each (diagonal (i, j)-(i+1, j+1))
	std::vector<float> f4;
	auto put = [&]( int i, int j ) { f4.insert( f4.end(), { (float)i, (float)j, 0.0f, 0.0f } ); };
	for (int j = 0; j < n; j++) for (int i = 0; i < n; i++)
		put( i, j ), put( i + 1, j ), put( i + 1, j + 1 ), put( i, j ), put( i + 1, j + 1 ), put( i, j + 1 );
	const uint32_t triCount = (uint32_t)( f4.size() / 12 );
	WideSet s;
	s.b8.Build( (const bvhvec4*)f4.data(), triCount );
	ASSERT_TRUE( s.Convert() );
	std::vector<tbt::ORay> rays;
	for (int l = 0; l <= 2 * n; l++) for (int k = 0; k <= 2 * n; k++) for (const float dz : { -1.0f, 1.0f })
		rays.push_back( tbt::MakeORay( k * 0.5f, l * 0.5f, -5 * dz, 0, 0, dz ) );  // vertices, edge and diagonal midpoints
	const std::vector<tbt::LibHit> ref = tbt::TraceClosest( s.b8.bvh, rays );
	for (const char* name : { "BVH4_CPU", "BVH8_CPU" })
	{
		const std::vector<tbt::LibHit> got = name[3] == '4' ? tbt::TraceClosest( s.b4, rays ) : tbt::TraceClosest( s.b8, rays );
		size_t inner = 0;
		for (size_t i = 0; i < rays.size(); i++)
		{
			const float x = rays[i].o[0], y = rays[i].o[1];
			const bool interior = x > 0 && x < n && y > 0 && y < n;
			inner += interior ? 1 : 0;
			if (interior)
			{
				ASSERT_TRUE( ref[i].hit ) << "the BVH missed inside the grid at " << x << ", " << y;
			}
			ASSERT_EQ( got[i].hit, ref[i].hit ) << name << " at " << x << ", " << y;
			if (!ref[i].hit) continue;
			EXPECT_EQ( got[i].t, ref[i].t ) << name << " at " << x << ", " << y;
			// the prim it reports, alone: the BVH's test hits it there at the same t
			tinybvh::BVH one;
			one.Build( (const bvhvec4*)f4.data() + got[i].prim * 3, 1 );
			const std::vector<tbt::LibHit> alone = tbt::TraceClosest( one, { rays[i] } );
			ASSERT_TRUE( alone[0].hit ) << name << " reports prim " << got[i].prim << " at " << x << ", " << y;
			EXPECT_EQ( alone[0].t, got[i].t );
			EXPECT_EQ( alone[0].u, got[i].u );
			EXPECT_EQ( alone[0].v, got[i].v );
		}
		EXPECT_GT( inner, rays.size() / 2 );
	}
}

// Rays at the open edges of a curved patch (its boundary, where no neighbour catches a ray the
// test rounds away) and at its inner edges and vertices, from near and far: hit or miss, occlusion
// and t must be the BVH's, whose watertight test decides those rays (IntersectLanes: the float
// edge functions have the exact signs; the zero ones go to ExactLanes).
TEST( Wide, RaysAtOpenEdgesAgreeWithBVH )
{
	const int n = 6;  // n x n quads, two triangles each, over a height field
	auto at = [&]( int i, int j ) {
		const float x = (float)i / n * 2 - 1, y = (float)j / n * 2 - 1;
		return std::array<float, 3>{ x, y, 0.3f * std::sin( 2 * x ) * std::cos( 3 * y ) };
	};
	std::vector<float> f4;
	auto put = [&]( const std::array<float, 3>& v ) { f4.insert( f4.end(), { v[0], v[1], v[2], 0.0f } ); };
	for (int j = 0; j < n; j++) for (int i = 0; i < n; i++)
		put( at( i, j ) ), put( at( i + 1, j ) ), put( at( i + 1, j + 1 ) ), put( at( i, j ) ), put( at( i + 1, j + 1 ) ), put( at( i, j + 1 ) );
	const uint32_t triCount = (uint32_t)( f4.size() / 12 );
	WideSet s;
	s.b8.Build( (const bvhvec4*)f4.data(), triCount );
	ASSERT_TRUE( s.Convert() );
	tbt::Rng rng( 23 );
	std::vector<std::array<float, 3>> targets;  // points on every edge, edge ends included
	for (uint32_t t = 0; t < triCount; t++) for (int e = 0; e < 3; e++)
	{
		const float* a = &f4[( t * 3 + e ) * 4];
		const float* b = &f4[( t * 3 + ( e + 1 ) % 3 ) * 4];
		for (int k = 0; k < 8; k++)
		{
			const float w = k == 0 ? 0.0f : rng.Uniform();
			targets.push_back( { a[0] + ( b[0] - a[0] ) * w, a[1] + ( b[1] - a[1] ) * w, a[2] + ( b[2] - a[2] ) * w } );
		}
	}
	for (const float dist : { 3.0f, 300.0f, 30000.0f })
	{
		std::vector<tbt::ORay> rays;
		for (const auto& tg : targets)
		{
			// from above or below the patch, at a slant, straight at the target
			float d[3];
			tbt::RandomUnit( rng, d );
			if (std::fabs( d[2] ) < 0.3f) d[2] = d[2] < 0 ? -0.3f : 0.3f;
			const float o[3] = { tg[0] + d[0] * dist, tg[1] + d[1] * dist, tg[2] + d[2] * dist };
			rays.push_back( tbt::MakeORay( o[0], o[1], o[2], tg[0] - o[0], tg[1] - o[1], tg[2] - o[2] ) );
		}
		const std::vector<tbt::LibHit> ref = tbt::TraceClosest( s.b8.bvh, rays );
		const std::vector<tbt::LibHit> got4 = tbt::TraceClosest( s.b4, rays ), got8 = tbt::TraceClosest( s.b8, rays );
		const std::vector<float> occT( rays.size(), 2 * dist + 2 );
		const std::vector<uint8_t> occRef = tbt::TraceOccluded( s.b8.bvh, rays, occT );
		const std::vector<uint8_t> occ4 = tbt::TraceOccluded( s.b4, rays, occT ), occ8 = tbt::TraceOccluded( s.b8, rays, occT );
		size_t refHits = 0, bad4 = 0, bad8 = 0;
		std::string first;
		const double tol = 1e-5 * ( dist + 1 );
		auto same = [&]( const tbt::LibHit& g, const tbt::LibHit& r, uint8_t occ, uint8_t occR ) {
			return g.hit == r.hit && occ == occR && ( !r.hit || std::fabs( (double)g.t - r.t ) <= tol );
		};
		for (size_t i = 0; i < rays.size(); i++)
		{
			refHits += ref[i].hit ? 1 : 0;
			const bool ok4 = same( got4[i], ref[i], occ4[i], occRef[i] ), ok8 = same( got8[i], ref[i], occ8[i], occRef[i] );
			bad4 += ok4 ? 0 : 1, bad8 += ok8 ? 0 : 1;
			if (( !ok4 || !ok8 ) && first.empty())
				first = "ray " + std::to_string( i ) + ": BVH " + ( ref[i].hit ? std::to_string( ref[i].t ) : "miss" ) + ", BVH4_CPU " +
					( got4[i].hit ? std::to_string( got4[i].t ) : "miss" ) + ", BVH8_CPU " + ( got8[i].hit ? std::to_string( got8[i].t ) : "miss" );
		}
		EXPECT_GT( refHits, rays.size() / 2 ) << "distance " << dist << ": too few hits for a meaningful test";
		EXPECT_EQ( bad4, 0u ) << "distance " << dist << ": BVH4_CPU differs from the BVH on " << bad4 << " of " << rays.size() << "; " << first;
		EXPECT_EQ( bad8, 0u ) << "distance " << dist << ": BVH8_CPU differs from the BVH on " << bad8 << " of " << rays.size() << "; " << first;
		printf( "  distance %8.0f: %zu rays at edges (%zu hits), BVH4_CPU differs on %zu, BVH8_CPU on %zu\n", dist, rays.size(), refHits, bad4, bad8 );
	}
}

// ---- small scenes: empty lanes, padded blocks, single leaves -------------------------------------------

TEST( Wide, TinyScenesNeverGiveFalseOrDuplicateHits )
{
	for (uint32_t count : { 0u, 1u, 2u, 3u, 4u, 5u, 7u, 9u, 17u })
	{
		tbt::Shape soup = tbt::RandomSoup( count, 0.8f, 100 + count );
		const std::vector<float> f4 = soup.Flat4();
		const bvhvec4* v = count ? (const bvhvec4*)f4.data() : nullptr;
		WideSet s;
		s.b8.Build( v, count );
		ASSERT_TRUE( s.Convert() ) << count;
		EXPECT_GE( s.b8.usedNodes, 1u ) << count;
		// rays through the origin (where the unused lanes' zero triangles would be) and random ones
		std::vector<tbt::ORay> rays;
		for (int i = 0; i < 200; i++)
		{
			const float a = i * 0.37f, b = i * 0.11f;
			rays.push_back( tbt::MakeORay( 3 * std::cos( a ) * std::cos( b ), 3 * std::sin( b ), 3 * std::sin( a ) * std::cos( b ),
				-std::cos( a ) * std::cos( b ), -std::sin( b ), -std::sin( a ) * std::cos( b ) ) );
			rays.push_back( tbt::MakeORay( 2.0f - i * 0.02f, 0.5f, -2, 0.1f * ( i % 7 ) - 0.3f, 0.05f * ( i % 5 ), 1 ) );
		}
		const std::vector<float> occT( rays.size(), 3.0f );
		CheckSet( s, "soup " + std::to_string( count ), rays, occT, 1e-5, false );
		if (count == 0)
		{
			for (const auto& h : tbt::TraceClosest( s.b8, rays )) EXPECT_FALSE( h.hit );
		}
		// closest hits are real: the oracle agrees
		if (count > 0)
		{
			const tbt::TriangleOracle oracle( f4.data(), count );
			std::vector<tbt::OHit> expected( rays.size() );
			oracle.Closest( rays.data(), rays.size(), 1e30f, expected.data() );
			tbt::CheckReport r;
			tbt::CheckClosest( oracle, rays, 1e30f, expected, tbt::TraceClosest( s.b8, rays ), tbt::Tolerance{ 1e-5, 1e-6 }, r );
			EXPECT_EQ( r.failures, 0u ) << "soup " << count << ": " << r.Summary();
		}
	}
}

// ---- maintenance and files ------------------------------------------------------------------------

TEST( Wide, RefitFollowsMovedVertices )
{
	tbt::Shape sphere = tbt::Icosphere( 3 );
	std::vector<float> f4 = sphere.Flat4();
	const uint32_t n = sphere.TriCount();
	tinybvh::BVH8_CPU b8;
	tinybvh::BVH4_CPU b4;
	b8.Build( (const bvhvec4*)f4.data(), n );
	b4.Build( (const bvhvec4*)f4.data(), n );
	for (size_t i = 0; i < f4.size(); i += 4) f4[i] = f4[i] * 1.7f + 0.3f, f4[i + 1] *= 0.6f;  // stretch and move
	ASSERT_TRUE( b8.Refit() ) << b8.LastError();
	ASSERT_TRUE( b4.Refit() ) << b4.LastError();
	std::string why;
	ASSERT_TRUE( b8.mbvh.Validate( &why ) ) << why;
	ASSERT_TRUE( tbt::ValidBVH( b8.bvh ) );
	tinybvh::BVH fresh;
	fresh.Build( (const bvhvec4*)f4.data(), n );
	std::vector<tbt::ORay> rays;
	for (int i = 0; i < 2000; i++)
	{
		const float a = i * 0.61f, b = std::sin( i * 0.13f );
		rays.push_back( tbt::MakeORay( 4 * std::cos( a ), 4 * b, 4 * std::sin( a ), -std::cos( a ) + 0.1f, -b, -std::sin( a ) ) );
	}
	const std::vector<tbt::LibHit> ref = tbt::TraceClosest( fresh, rays );
	const std::vector<float> occT( rays.size(), 4.0f );
	const std::vector<uint8_t> refOcc = tbt::TraceOccluded( fresh, rays, occT );
	EXPECT_EQ( tbt::CompareLayout( b8, rays, ref, refOcc, occT, 1e-5 ).Bad(), 0u );
	EXPECT_EQ( tbt::CompareLayout( b4, rays, ref, refOcc, occT, 1e-5 ).Bad(), 0u );
	EXPECT_EQ( tbt::CompareLayout( b8.mbvh, rays, ref, refOcc, occT, 1e-5 ).Bad(), 0u );
	EXPECT_EQ( tbt::CompareLayout( b8.bvh, rays, ref, refOcc, occT, 1e-5 ).Bad(), 0u );
	// a tree with clipped leaves (BuildHQ) refuses, and stays as it was
	tinybvh::BVH8_CPU hq;
	hq.BuildHQ( (const bvhvec4*)f4.data(), n );
	if (!hq.bvh.refittable)
	{
		EXPECT_FALSE( hq.Refit() );
		EXPECT_STRNE( hq.LastError(), "" );
	}
}

TEST( Wide, OptimizeKeepsHitsAndDoesNotRaiseSAH )
{
	TBT_LOAD_SCENE( mesh, "bunny_lowres" );
	tinybvh::BVH8_CPU b8;
	b8.Build( mesh.tris.data(), mesh.triCount );
	const float before = b8.bvh.SAHCost();
	ASSERT_TRUE( b8.Optimize( 3 ) ) << b8.LastError();
	EXPECT_LE( b8.bvh.SAHCost(), before * 1.0001f );
	std::string why;
	ASSERT_TRUE( b8.mbvh.Validate( &why ) ) << why;
	const tbt::SceneBounds bounds = tbt::BoundsOf( tbt::Floats( mesh.tris ), mesh.triCount );
	const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( tbt::Floats( mesh.tris ), mesh.triCount, bounds, 5000, 55 );
	const std::vector<float> occT( rays.size(), (float)bounds.extent * 0.3f );
	const std::vector<tbt::LibHit> ref = tbt::TraceClosest( b8.bvh, rays );
	EXPECT_EQ( tbt::CompareLayout( b8, rays, ref, tbt::TraceOccluded( b8.bvh, rays, occT ), occT, tbt::ToleranceFor( bounds ).tolT ).Bad(), 0u );
}

TEST( Wide, SaveAndLoad )
{
	TBT_LOAD_SCENE( mesh, "bunny_lowres" );
	const std::string file = ::testing::TempDir() + "tinybvh_test_wide.bvh";
	tinybvh::BVH8_CPU b8;
	b8.Build( mesh.tris.data(), mesh.triCount );
	ASSERT_TRUE( b8.Save( file.c_str() ) ) << b8.LastError();
	tinybvh::BVH8_CPU l8;
	tinybvh::BVH4_CPU l4;
	tinybvh::MBVH<8> lm;
	ASSERT_TRUE( l8.Load( file.c_str(), mesh.tris.data(), mesh.triCount ) ) << l8.LastError();
	ASSERT_TRUE( l4.Load( file.c_str(), mesh.tris.data(), mesh.triCount ) ) << l4.LastError();
	ASSERT_TRUE( lm.Load( file.c_str(), mesh.tris.data(), mesh.triCount ) ) << lm.LastError();
	EXPECT_EQ( l8.usedNodes, b8.usedNodes );
	EXPECT_EQ( l8.usedBlocks, b8.usedBlocks );
	const tbt::SceneBounds bounds = tbt::BoundsOf( tbt::Floats( mesh.tris ), mesh.triCount );
	const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( tbt::Floats( mesh.tris ), mesh.triCount, bounds, 3000, 66 );
	std::string why;
	EXPECT_TRUE( tbt::IdenticalHits( tbt::TraceClosest( b8, rays ), tbt::TraceClosest( l8, rays ), &why ) ) << why;
	// other vertices: refused, and the layout is empty (every ray misses)
	std::vector<bvhvec4> moved = mesh.tris;
	moved[5].x += 0.5f;
	EXPECT_FALSE( l8.Load( file.c_str(), moved.data(), mesh.triCount ) );
	EXPECT_STRNE( l8.LastError(), "" );
	for (const auto& h : tbt::TraceClosest( l8, rays )) EXPECT_FALSE( h.hit );
	EXPECT_FALSE( l4.Load( ( file + ".missing" ).c_str(), mesh.tris.data(), mesh.triCount ) );
	std::remove( file.c_str() );
}

TEST( Wide, CustomGeometryIsRefusedWithAMessage )
{
	tinybvh::BVH custom;
	custom.Build( []( const unsigned i, bvhvec3& bmin, bvhvec3& bmax ) { bmin = bvhvec3( (float)i ), bmax = bvhvec3( (float)i + 1 ); }, 10 );
	tinybvh::BVH8_CPU b8;
	EXPECT_FALSE( b8.ConvertFrom( custom ) );
	EXPECT_STRNE( b8.LastError(), "" );
	tinybvh::Ray r( bvhvec3( -1, 0.5f, 0.5f ), bvhvec3( 1, 0, 0 ) );
	EXPECT_EQ( b8.Intersect( r ), 0 );  // nothing to trace: a miss, no crash
	tinybvh::MBVH<4> m4;
	EXPECT_TRUE( m4.ConvertFrom( custom ) );  // the MBVH takes custom geometry (next test); without callbacks nothing is hit
	EXPECT_EQ( m4.Intersect( r ), 0 );
	EXPECT_FALSE( m4.IsOccluded( r ) );
}

// A malformed source tree (a cycle, children or leaves out of range) is refused, by both collapses
// and by the layouts made from them, and rays then miss; a good tree converts again.
TEST( Wide, MalformedSourceIsRefused )
{
	tinybvh::MBVH<4> m4;
	tinybvh::MBVH<8> m8;
	tinybvh::BVH4_CPU b4;
	tinybvh::BVH8_CPU b8;
	{
		SCOPED_TRACE( "MBVH<4>, greedy" );
		tbt::ExpectMalformedSourcesRefused( m4, [&]( const tinybvh::BVH& b ) { return m4.ConvertFrom( b ); } );
	}
	{
		SCOPED_TRACE( "MBVH<8>, SAH-optimal" );
		tbt::ExpectMalformedSourcesRefused( m8, [&]( const tinybvh::BVH& b ) { return m8.ConvertFrom( b, 8 ); } );
	}
	{
		SCOPED_TRACE( "BVH4_CPU" );
		tbt::ExpectMalformedSourcesRefused( b4, [&]( const tinybvh::BVH& b ) { return b4.ConvertFrom( b ); } );
	}
	{
		SCOPED_TRACE( "BVH8_CPU" );
		tbt::ExpectMalformedSourcesRefused( b8, [&]( const tinybvh::BVH& b ) { return b8.ConvertFrom( b ); } );
	}
}

#ifndef NO_CUSTOM_GEOMETRY
// MBVH traces custom geometry through the callbacks of its bvh, as the plain BVH does: spheres,
// the BVH's closest hits and occlusion answers on every ray.
TEST( Wide, MBVHCustomGeometryGivesTheHitsOfTheBVH )
{
	tbt::Rng rng( 17 );
	std::vector<bvhvec4>& spheres = tbx::Spheres();
	spheres.clear();
	for (int i = 0; i < 3000; i++) spheres.push_back( bvhvec4( rng.Range( -5, 5 ), rng.Range( -5, 5 ), rng.Range( -5, 5 ), rng.Range( 0.02f, 0.3f ) ) );
	tinybvh::BVH bvh;
	tbx::BuildSpheres( bvh );
	ASSERT_TRUE( tbt::ValidBVH( bvh, nullptr, false ) );
	std::vector<tbt::ORay> rays;
	std::vector<float> occT;
	for (uint32_t k = 0, n = tbt::TestRayCount( 20000 ); k < n; k++)
	{
		float d[3];
		tbt::RandomUnit( rng, d );
		rays.push_back( tbt::MakeORay( rng.Range( -6, 6 ), rng.Range( -6, 6 ), rng.Range( -6, 6 ), d[0], d[1], d[2] ) );
		occT.push_back( rng.Range( 0, 6 ) );
	}
	const std::vector<tbt::LibHit> ref = tbt::TraceClosest( bvh, rays );
	const std::vector<uint8_t> refOcc = tbt::TraceOccluded( bvh, rays, occT );
	size_t hits = 0, occluded = 0;
	for (size_t i = 0; i < rays.size(); i++) hits += ref[i].hit, occluded += refOcc[i];
	EXPECT_GT( hits, rays.size() / 4 );
	EXPECT_GT( occluded, rays.size() / 10 );
	EXPECT_LT( occluded, hits );
	tinybvh::MBVH<4> m4;
	tinybvh::MBVH<8> m8;
	ASSERT_TRUE( m4.ConvertFrom( bvh ) && m8.ConvertFrom( bvh ) );
	std::string why;
	ASSERT_TRUE( m4.Validate( &why ) && m8.Validate( &why ) ) << why;
	const tbt::LayoutDiff d4 = tbt::CompareLayout( m4, rays, ref, refOcc, occT, 0 ), d8 = tbt::CompareLayout( m8, rays, ref, refOcc, occT, 0 );
	EXPECT_EQ( d4.Bad() + d4.primDiff, 0u ) << "MBVH<4>: " << d4.Summary();
	EXPECT_EQ( d8.Bad() + d8.primDiff, 0u ) << "MBVH<8>: " << d8.Summary();
}
#endif

} // namespace
