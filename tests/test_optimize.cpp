// test_optimize.cpp - BVH_Verbose (conversions both ways), Optimize (never a higher SAH, answers
// still those of brute force), the leaf operations (SplitLeafs, CombineLeafs, Compact) and EPOCost
// (against an independent Monte Carlo estimate).
#include <algorithm>
#include <cmath>

#include "maint_checks.h"

using tinybvh::bvhvec3;
using tinybvh::bvhvec4;
using tinybvh::BVH;
using tinybvh::BVH_Verbose;

namespace
{

class SceneOptimize : public ::testing::TestWithParam<std::string>
{
};

TEST_P( SceneOptimize, VerboseRoundTripKeepsTheTree )
{
	TBT_LOAD_SCENE( mesh, GetParam() );
	BVH bvh;
	bvh.Build( mesh.tris.data(), mesh.triCount );
	BVH_Verbose verbose;
	ASSERT_TRUE( verbose.ConvertFrom( bvh ) ) << verbose.LastError();
	std::string why;
	ASSERT_TRUE( verbose.Validate( &why ) ) << why;
	EXPECT_FLOAT_EQ( verbose.SAHCost(), bvh.SAHCost() );
	EXPECT_EQ( verbose.idxCount, bvh.idxCount );
	BVH back;
	ASSERT_TRUE( back.ConvertFrom( verbose ) ) << back.LastError();
	ASSERT_TRUE( tbt::ValidBVH( back ) );
	// the same tree in the same depth-first order: the same nodes, bit for bit
	EXPECT_TRUE( tbt::SameTree( back, bvh ) );
	EXPECT_TRUE( back.Refit() ) << back.LastError();  // packed parent-before-child
}

// BVH_Verbose as a layout (API.md: Build / BuildHQ, Intersect, IsOccluded, member bvh): built
// directly, optimised in place and traced through its own left / right links, against brute force.
TEST_P( SceneOptimize, VerboseBuildsAndTracesLikeTheOracle )
{
	TBT_LOAD_SCENE( mesh, GetParam() );
	const uint32_t rays = mesh.triCount > 50000 ? 5000 : 20000;
	BVH_Verbose verbose;
	verbose.Build( mesh.tris.data(), mesh.triCount );
	std::string why;
	ASSERT_TRUE( verbose.Validate( &why ) ) << why;
	EXPECT_EQ( verbose.bvh.idxCount, verbose.idxCount );
	EXPECT_FLOAT_EQ( verbose.SAHCost(), verbose.bvh.SAHCost() );
	EXPECT_TRUE( tbt::MatchesOracle( verbose, mesh.tris, rays, 43 ) );
	const float before = verbose.SAHCost();
	ASSERT_TRUE( verbose.Optimize( 3 ) ) << verbose.LastError();
	EXPECT_LT( verbose.SAHCost(), before );
	ASSERT_TRUE( verbose.Validate( &why ) ) << why;
	EXPECT_TRUE( tbt::MatchesOracle( verbose, mesh.tris, rays, 44 ) ) << "after Optimize";
	BVH_Verbose hq;
	hq.BuildHQ( mesh.tris.data(), mesh.triCount );
	ASSERT_TRUE( hq.Validate( &why ) ) << why;
	EXPECT_TRUE( tbt::MatchesOracle( hq, mesh.tris, rays, 45 ) ) << "BuildHQ";
	BVH_Verbose empty;  // no tree: every ray misses
	tinybvh::Ray ray( bvhvec3( 0, 0, -10 ), bvhvec3( 0, 0, 1 ) );
	EXPECT_EQ( empty.Intersect( ray ), 0 );
	EXPECT_EQ( ray.hit.t, 1e30f );
	EXPECT_FALSE( empty.IsOccluded( ray ) );
}

TEST_P( SceneOptimize, OptimizeLowersSAHAndKeepsAnswers )
{
	TBT_LOAD_SCENE( mesh, GetParam() );
	BVH bvh;
	bvh.Build( mesh.tris.data(), mesh.triCount );
	const float before = bvh.SAHCost();
	ASSERT_TRUE( bvh.Optimize() ) << bvh.LastError();
	const float after = bvh.SAHCost();
	EXPECT_LE( after, before );
	EXPECT_LT( after, before ) << "no gain at all on a real scene";
	ASSERT_TRUE( tbt::ValidBVH( bvh ) );
	EXPECT_TRUE( tbt::MatchesOracle( bvh, mesh.tris, mesh.triCount > 50000 ? 5000 : 20000, 41 ) );
	// the optimised tree is packed like a build: a refit works
	EXPECT_TRUE( bvh.Refit() ) << bvh.LastError();
	EXPECT_NEAR( bvh.SAHCost(), after, 1e-4f * after );
}

INSTANTIATE_TEST_SUITE_P( Scenes, SceneOptimize, ::testing::Values( "teapot", "bunny_lowres", "legocar", "dragon_lowres", "samurai_monastry" ) );

// BuildHQ trees: triangles in several leaves, leaf boxes around clipped parts. The optimiser only
// moves boxes, so it works on them too; the result stays unrefittable and gets the lowest SAH of all.
TEST( Optimize, SpatialSplitTrees )
{
	TBT_LOAD_SCENE( mesh, "legocar" );
	BVH binned, hq;
	binned.Build( mesh.tris.data(), mesh.triCount );
	hq.BuildHQ( mesh.tris.data(), mesh.triCount );
	std::string why;
	ASSERT_TRUE( hq.Validate( &why ) ) << why;  // (the tests' own walk expects whole triangles in leaves)
	const float before = hq.SAHCost();
	ASSERT_TRUE( hq.Optimize() ) << hq.LastError();
	ASSERT_TRUE( binned.Optimize() );
	EXPECT_LE( hq.SAHCost(), before );
	EXPECT_LT( hq.SAHCost(), binned.SAHCost() );
	EXPECT_FALSE( hq.refittable );
	EXPECT_FALSE( hq.Refit() );
	EXPECT_TRUE( hq.Validate( &why ) ) << why;
	EXPECT_TRUE( tbt::MatchesOracle( hq, mesh.tris, 10000, 17 ) );
	EXPECT_LT( hq.EPOCost(), binned.EPOCost() );
}

TEST( Optimize, VerboseFlowOfTheManualNeverRaisesSAH )
{
	TBT_LOAD_SCENE( mesh, "legocar" );
	BVH bvh;
	bvh.Build( mesh.tris.data(), mesh.triCount );
	BVH_Verbose verbose;
	ASSERT_TRUE( verbose.ConvertFrom( bvh ) );
	float last = verbose.SAHCost();
	const float first = last;
	for (int pass = 0; pass < 4; pass++)  // repeated calls: each one no worse than the one before
	{
		ASSERT_TRUE( verbose.Optimize( 3, pass & 1 ) );
		std::string why;
		ASSERT_TRUE( verbose.Validate( &why ) ) << why;
		const float now = verbose.SAHCost();
		EXPECT_LE( now, last * ( 1 + 1e-6f ) ) << "pass " << pass;
		last = now;
	}
	EXPECT_LT( last, first );
	BVH optimised;
	ASSERT_TRUE( optimised.ConvertFrom( verbose ) );
	ASSERT_TRUE( tbt::ValidBVH( optimised ) );
	EXPECT_NEAR( optimised.SAHCost(), last, 1e-4f * last );
	EXPECT_TRUE( tbt::MatchesOracle( optimised, mesh.tris, 10000, 3 ) );
}

TEST( Optimize, ExtremeModeProgressAndStop )
{
	TBT_LOAD_SCENE( mesh, "dragon_lowres" );
	BVH bvh;
	bvh.Build( mesh.tris.data(), mesh.triCount );
	const float before = bvh.SAHCost();
	struct Log { std::vector<float> sah; uint32_t stopAfter; } log{ {}, 1000 };
	auto progress = []( uint32_t round, uint32_t rounds, float sah, void* user ) {
		Log& l = *(Log*)user;
		EXPECT_LE( round, rounds );
		l.sah.push_back( sah );
		return round < l.stopAfter;
	};
	BVH extreme( bvh );
	ASSERT_TRUE( extreme.Optimize( 50, true, progress, &log ) );
	ASSERT_FALSE( log.sah.empty() );
	for (size_t i = 1; i < log.sah.size(); i++) EXPECT_LE( log.sah[i], log.sah[i - 1] * ( 1 + 1e-5f ) );
	EXPECT_LT( extreme.SAHCost(), before );
	ASSERT_TRUE( tbt::ValidBVH( extreme ) );
	EXPECT_TRUE( tbt::MatchesOracle( extreme, mesh.tris, 10000, 4 ) );
	// returning false from the callback stops after that round
	log.sah.clear(), log.stopAfter = 2;
	BVH stopped( bvh );
	ASSERT_TRUE( stopped.Optimize( 50, false, progress, &log ) );
	EXPECT_EQ( log.sah.size(), 2u );
	EXPECT_LE( stopped.SAHCost(), before );
}

TEST( Optimize, OddInput )
{
	BVH none;
	EXPECT_TRUE( none.Optimize() );
	BVH empty;
	empty.Build( (const bvhvec4*)nullptr, 0 );
	EXPECT_TRUE( empty.Optimize() );
	EXPECT_EQ( empty.idxCount, 0u );
	BVH_Verbose v;
	EXPECT_TRUE( v.ConvertFrom( empty ) );
	EXPECT_TRUE( v.Optimize() );
	BVH back;
	EXPECT_TRUE( back.ConvertFrom( v ) );
	EXPECT_EQ( back.idxCount, 0u );
	tinybvh::Ray miss( bvhvec3( 0 ), bvhvec3( 0, 0, 1 ) );
	back.Intersect( miss );
	EXPECT_EQ( miss.hit.t, 1e30f );
	// one and two triangles
	std::vector<bvhvec4> tris = { bvhvec4( 0, 0, 0, 0 ), bvhvec4( 1, 0, 0, 0 ), bvhvec4( 0, 1, 0, 0 ),
		bvhvec4( 5, 0, 0, 0 ), bvhvec4( 6, 0, 0, 0 ), bvhvec4( 5, 1, 0, 0 ) };
	for (uint32_t n = 1; n <= 2; n++)
	{
		BVH b;
		b.Build( tris.data(), n );
		EXPECT_TRUE( b.Optimize() );
		EXPECT_TRUE( tbt::ValidBVH( b ) );
	}
	// coincident triangles (zero-area boxes everywhere) and a soup of duplicates
	std::vector<bvhvec4> same;
	for (int i = 0; i < 300; i++) same.insert( same.end(), tris.begin(), tris.begin() + 3 );
	BVH dup;
	dup.Build( same.data(), 300 );
	const float before = dup.SAHCost();
	EXPECT_TRUE( dup.Optimize( 10, true ) );
	EXPECT_LE( dup.SAHCost(), before );
	EXPECT_TRUE( tbt::ValidBVH( dup ) );
}

std::vector<bvhvec3> g_boxes;
void BoxOf( const unsigned i, bvhvec3& bmin, bvhvec3& bmax ) { bmin = g_boxes[i], bmax = g_boxes[i] + bvhvec3( 0.2f ); }

TEST( Optimize, CustomGeometryUsesOnlyBoxes )
{
	tbt::Rng rng( 9 );
	g_boxes.resize( 5000 );
	for (bvhvec3& b : g_boxes) b = bvhvec3( rng.Range( -4, 4 ), rng.Range( -1, 1 ), rng.Range( -4, 4 ) );
	BVH bvh;
	bvh.Build( BoxOf, (uint32_t)g_boxes.size() );
	const float before = bvh.SAHCost();
	ASSERT_TRUE( bvh.Optimize() );
	EXPECT_LE( bvh.SAHCost(), before );
	std::string why;
	EXPECT_TRUE( bvh.Validate( &why ) ) << why;
}

// ---- leaf operations ---------------------------------------------------------------------------------

TEST( LeafOps, SplitCombineCompact )
{
	TBT_LOAD_SCENE( mesh, "bunny_lowres" );
	BVH bvh;
	bvh.Build( mesh.tris.data(), mesh.triCount );
	const float built = bvh.SAHCost();
	BVH split( bvh );
	ASSERT_TRUE( split.SplitLeafs( 1 ) ) << split.LastError();
	ASSERT_TRUE( tbt::ValidBVH( split ) );
	EXPECT_EQ( split.LeafCount(), (int32_t)mesh.triCount );
	EXPECT_EQ( (int32_t)split.usedNodes, split.NodeCount() + 1 );
	const tbt::TreeWalk walk = tbt::WalkTree( split );
	EXPECT_LE( walk.maxDepth, (uint32_t)TINYBVH_MAX_DEPTH );
	EXPECT_TRUE( tbt::MatchesOracle( split, mesh.tris, 10000, 5 ) );
	EXPECT_TRUE( split.Refit() ) << split.LastError();
	// SplitLeafs( 4 ): no leaf above 4
	BVH four( bvh );
	ASSERT_TRUE( four.SplitLeafs( 4 ) );
	bool small = true;
	for (uint32_t i = 0; i < four.usedNodes; i++) if (i != 1 && four.bvhNode[i].triCount > 4) small = false;
	EXPECT_TRUE( small );
	// CombineLeafs is SAH-optimal leaf creation: never worse than the tree it is given
	const float splitSAH = split.SAHCost();
	ASSERT_TRUE( split.CombineLeafs() ) << split.LastError();
	ASSERT_TRUE( tbt::ValidBVH( split ) );
	EXPECT_LE( split.SAHCost(), splitSAH );
	EXPECT_LE( split.SAHCost(), built * 1.0001f ) << "combining the split tree should reach the built leaves or better";
	for (uint32_t i = 0; i < split.usedNodes; i++) EXPECT_TRUE( i == 1 || split.bvhNode[i].triCount <= 16u );
	EXPECT_TRUE( tbt::MatchesOracle( split, mesh.tris, 10000, 6 ) );
	BVH capped( bvh );
	ASSERT_TRUE( capped.SplitLeafs( 1 ) && capped.CombineLeafs( 2 ) );
	for (uint32_t i = 0; i < capped.usedNodes; i++) EXPECT_TRUE( i == 1 || capped.bvhNode[i].triCount <= 2u );
	// Compact of a packed tree changes nothing
	BVH compact( bvh );
	ASSERT_TRUE( compact.Compact() );
	EXPECT_TRUE( tbt::SameTree( compact, bvh ) );
}

TEST( LeafOps, CompactRemovesHolesAndCycles )
{
	TBT_LOAD_SCENE( mesh, "teapot" );
	BVH bvh;
	bvh.Build( mesh.tris.data(), mesh.triCount );
	// a hole: an interior node over two leaves made one leaf, in place
	uint32_t merged = 0;
	for (uint32_t i = 2; i < bvh.usedNodes && merged < 5; i++)
	{
		BVH::BVHNode& n = bvh.bvhNode[i];
		if (n.isLeaf()) continue;
		const BVH::BVHNode &l = bvh.bvhNode[n.leftFirst], &r = bvh.bvhNode[n.leftFirst + 1];
		if (l.isLeaf() && r.isLeaf() && l.leftFirst + l.triCount == r.leftFirst) n.leftFirst = l.leftFirst, n.triCount += l.triCount + r.triCount, merged++;
	}
	ASSERT_EQ( merged, 5u );
	ASSERT_TRUE( tbt::ValidBVH( bvh ) );
	const uint32_t slotsBefore = bvh.usedNodes;
	ASSERT_TRUE( bvh.Compact() );
	EXPECT_EQ( bvh.usedNodes, slotsBefore - 10 );
	ASSERT_TRUE( tbt::ValidBVH( bvh ) );
	EXPECT_TRUE( bvh.Refit() );
	// a cycle (a node that is its own descendant) is refused, the tree left as it was
	BVH broken( bvh );
	broken.bvhNode[broken.bvhNode[0].leftFirst].leftFirst = broken.bvhNode[0].leftFirst, broken.bvhNode[broken.bvhNode[0].leftFirst].triCount = 0;
	const uint32_t used = broken.usedNodes;
	EXPECT_FALSE( broken.Compact() );
	EXPECT_STRNE( broken.LastError(), "" );
	EXPECT_EQ( broken.usedNodes, used );
	BVH_Verbose v;
	EXPECT_FALSE( v.ConvertFrom( broken ) );
	EXPECT_STRNE( v.LastError(), "" );
}

// ---- EPO ---------------------------------------------------------------------------------------------

// Monte Carlo EPO: points spread uniformly over the triangles (area-weighted); each point adds, for
// every node whose box holds it and whose subtree does not hold its triangle, that node's cost.
double MonteCarloEPO( const BVH& bvh, const std::vector<bvhvec4>& tris, uint32_t samplesPerTri, uint64_t seed )
{
	const uint32_t n = (uint32_t)( tris.size() / 3 );
	std::vector<uint32_t> leafOf( n, 0 );  // prim -> leaf node
	std::vector<uint32_t> parent( bvh.usedNodes, 0xffffffffu );
	for (uint32_t i = 0; i < bvh.usedNodes; i++)
	{
		if (i == 1) continue;
		const BVH::BVHNode& node = bvh.bvhNode[i];
		if (node.isLeaf()) for (uint32_t k = 0; k < node.triCount; k++) leafOf[bvh.primIdx[node.leftFirst + k]] = i;
		else parent[node.leftFirst] = parent[node.leftFirst + 1] = i;
	}
	tbt::Rng rng( seed );
	double total = 0, area = 0;
	for (uint32_t t = 0; t < n; t++)
	{
		const bvhvec3 a = tris[t * 3], b = tris[t * 3 + 1], c = tris[t * 3 + 2];
		const double triArea = 0.5 * tinybvh::tinybvh_length( tinybvh::tinybvh_cross( b - a, c - a ) );
		area += triArea;
		std::vector<uint8_t> holds( bvh.usedNodes, 0 );
		for (uint32_t x = leafOf[t]; x != 0xffffffffu; x = parent[x]) holds[x] = 1;
		for (uint32_t s = 0; s < samplesPerTri; s++)
		{
			float u = rng.Uniform(), v = rng.Uniform();
			if (u + v > 1) u = 1 - u, v = 1 - v;
			const bvhvec3 p = a + ( b - a ) * u + ( c - a ) * v;
			uint32_t stack[128], sp = 0;
			stack[sp++] = 0;
			while (sp > 0)
			{
				const uint32_t i = stack[--sp];
				const BVH::BVHNode& node = bvh.bvhNode[i];
				if (p.x < node.aabbMin.x || p.y < node.aabbMin.y || p.z < node.aabbMin.z || p.x > node.aabbMax.x || p.y > node.aabbMax.y || p.z > node.aabbMax.z) continue;
				if (!holds[i]) total += triArea / samplesPerTri * ( node.isLeaf() ? bvh.c_int * node.triCount : bvh.c_trav );
				if (!node.isLeaf()) stack[sp++] = node.leftFirst, stack[sp++] = node.leftFirst + 1;
			}
		}
	}
	return total / area;
}

TEST( EPO, MatchesMonteCarloEstimate )
{
	TBT_LOAD_SCENE( mesh, "teapot" );
	BVH bvh;
	bvh.Build( mesh.tris.data(), mesh.triCount );
	const float epo = bvh.EPOCost();
	const double estimate = MonteCarloEPO( bvh, mesh.tris, 400, 12 );
	EXPECT_GT( epo, 0.0f );
	EXPECT_NEAR( epo, estimate, 0.03 * estimate ) << "EPO " << epo << ", Monte Carlo " << estimate;
	// a single leaf has no overlap with anything outside it
	std::vector<bvhvec4> one( mesh.tris.begin(), mesh.tris.begin() + 3 );
	BVH single;
	single.Build( one.data(), 1 );
	EXPECT_EQ( single.EPOCost(), 0.0f );
	BVH empty;
	EXPECT_EQ( empty.EPOCost(), 0.0f );
}

TEST( EPO, BetterTreesHaveLowerEPO )
{
	TBT_LOAD_SCENE( mesh, "legocar" );
	BVH quick, binned;
	quick.BuildQuick( mesh.tris.data(), mesh.triCount );
	binned.Build( mesh.tris.data(), mesh.triCount );
	EXPECT_LT( binned.EPOCost(), quick.EPOCost() );
	const double estimate = MonteCarloEPO( binned, mesh.tris, 40, 3 );
	EXPECT_NEAR( binned.EPOCost(), estimate, 0.05 * estimate );
}

// ---- treelet restructuring (Karras, Aila 2013): the pass Optimize alternates with reinsertion ----

// Rounds of the optimiser one call at a time (each call: one treelet pass, then one reinsertion
// round): each call keeps the tree valid (links, heights, depth) and never raises the SAH.
float OneRoundAtATime( BVH_Verbose& v, int calls )
{
	float last = v.SAHCost();
	for (int call = 0; call < calls; call++)
	{
		EXPECT_TRUE( v.Optimize( 1 ) ) << v.LastError();
		std::string why;
		EXPECT_TRUE( v.Validate( &why ) ) << why << " after call " << call;
		const float now = v.SAHCost();
		EXPECT_LE( now, last ) << "call " << call;
		last = now;
	}
	return last;
}

class SceneTreelet : public ::testing::TestWithParam<std::string>
{
};

TEST_P( SceneTreelet, RoundsNeverRaiseSAHAndKeepAnswers )
{
	TBT_LOAD_SCENE( mesh, GetParam() );
	const uint32_t rays = mesh.triCount > 50000 ? 5000 : 20000;
	BVH bvh;
	bvh.Build( mesh.tris.data(), mesh.triCount );
	const float built = bvh.SAHCost();
	BVH_Verbose v;
	ASSERT_TRUE( v.ConvertFrom( bvh ) );
	EXPECT_LT( OneRoundAtATime( v, 4 ), built ) << "no gain at all on a real scene";
	EXPECT_TRUE( tbt::MatchesOracle( v, mesh.tris, rays, 61 ) );
	// the whole optimiser: a packed tree that traces like brute force, and the same tree every time
	BVH a( bvh ), b( bvh );
	ASSERT_TRUE( a.Optimize() ) << a.LastError();
	ASSERT_TRUE( b.Optimize() ) << b.LastError();
	EXPECT_LT( a.SAHCost(), built );
	ASSERT_TRUE( tbt::ValidBVH( a ) );
	EXPECT_TRUE( tbt::MatchesOracle( a, mesh.tris, rays, 62 ) );
	EXPECT_TRUE( tbt::SameTree( a, b ) ) << "not deterministic";
}

INSTANTIATE_TEST_SUITE_P( Scenes, SceneTreelet, ::testing::Values( "teapot", "legocar", "dragon_lowres", "samurai_monastry" ) );

// n triangles at geometrically growing x (ratio per step): deep, chain-like trees
std::vector<bvhvec4> GeometricChain( uint32_t n, float ratio )
{
	std::vector<bvhvec4> tris;
	float x = 1;
	for (uint32_t i = 0; i < n; i++, x *= ratio) tris.insert( tris.end(), { bvhvec4( x, 0, 0, 0 ), bvhvec4( x * 1.1f, 0, 0, 0 ), bvhvec4( x, x * 0.1f, 0, 0 ) } );
	return tris;
}

// Built, optimised one round at a time as a verbose tree and then as a BVH: never a higher SAH,
// valid, within TINYBVH_MAX_DEPTH, and (oracle) the answers of brute force.
void CheckOddTree( const std::vector<bvhvec4>& tris, bool extreme, bool oracle )
{
	BVH bvh;
	bvh.Build( tris.data(), (uint32_t)( tris.size() / 3 ) );
	BVH_Verbose v;
	ASSERT_TRUE( v.ConvertFrom( bvh ) );
	OneRoundAtATime( v, 3 );
	const float before = bvh.SAHCost();
	ASSERT_TRUE( bvh.Optimize( 10, extreme ) ) << bvh.LastError();
	EXPECT_LE( bvh.SAHCost(), before );
	EXPECT_TRUE( tbt::ValidBVH( bvh ) );
	EXPECT_LE( tbt::WalkTree( bvh ).maxDepth, (uint32_t)TINYBVH_MAX_DEPTH );
	if (oracle) { EXPECT_TRUE( tbt::MatchesOracle( bvh, tris, 5000, 63 ) ); }
}

TEST( Treelet, OddInput )
{
	std::vector<bvhvec4> same;  // coincident triangles: every box equal, nothing to gain
	for (int i = 0; i < 200; i++) same.insert( same.end(), { bvhvec4( 0, 0, 0, 0 ), bvhvec4( 1, 0, 0, 0 ), bvhvec4( 0, 1, 0, 0 ) } );
	CheckOddTree( same, false, false );
	CheckOddTree( GeometricChain( 120, 1.4f ), true, true );
	// coordinates up to 1e36: areas overflow float (inf - inf once raised the SAH here)
	CheckOddTree( GeometricChain( 500, 1.18f ), false, false );
}

} // namespace
