// test_refit.cpp - BVH::Refit: after animating the vertices (plain, indexed, custom geometry) the
// refitted tree is valid and answers like brute force and like a fresh build; refusals (trees that
// are not refittable, node arrays with holes or out of order) leave a clear error; odd input.
#include <cmath>
#include <limits>

#include "maint_checks.h"

using tinybvh::bvhvec3;
using tinybvh::bvhvec4;
using tinybvh::BVH;

namespace
{

class SceneRefit : public ::testing::TestWithParam<std::string>
{
};

// Same hit or miss and the same distance (within the oracle's tolerance) per ray; the primitive may
// differ only where two triangles are hit at the same distance (shared edges).
::testing::AssertionResult SameAnswers( const std::vector<tbt::LibHit>& a, const std::vector<tbt::LibHit>& b, double tolT )
{
	size_t differentPrim = 0;
	for (size_t i = 0; i < a.size(); i++)
	{
		if (a[i].hit != b[i].hit || ( a[i].hit && std::fabs( (double)a[i].t - b[i].t ) > tolT ))
			return ::testing::AssertionFailure() << "ray " << i << ": " << ( a[i].hit ? "hit" : "miss" ) << " t=" << a[i].t
												 << " vs " << ( b[i].hit ? "hit" : "miss" ) << " t=" << b[i].t;
		differentPrim += a[i].hit && a[i].prim != b[i].prim;
	}
	if (differentPrim * 1000 > a.size()) return ::testing::AssertionFailure() << differentPrim << " rays hit another primitive";
	return ::testing::AssertionSuccess();
}

TEST_P( SceneRefit, AnimatedRefitMatchesBruteForceAndFreshBuild )
{
	TBT_LOAD_SCENE( mesh, GetParam() );
	const uint32_t n = mesh.triCount;
	std::vector<bvhvec4> tris = mesh.tris;
	const float extent = tbt::ExtentOf( tris );
	BVH bvh;
	bvh.Build( tris.data(), n );
	ASSERT_TRUE( tbt::ValidBVH( bvh ) );
	const int frames = n > 50000 ? 1 : 3;  // brute force over the big scene is the slow part
	for (int frame = 1; frame <= frames; frame++)
	{
		for (size_t i = 0; i < tris.size(); i++) tris[i] = tbt::Animate( mesh.tris[i], 0.7f * (float)frame, 0.02f, extent );
		ASSERT_TRUE( bvh.Refit() ) << bvh.LastError();
		EXPECT_STREQ( bvh.LastError(), "" );
		ASSERT_TRUE( tbt::ValidBVH( bvh ) ) << "frame " << frame;
		EXPECT_TRUE( tbt::MatchesOracle( bvh, tris, 20000, 100 + (uint64_t)frame ) ) << "frame " << frame;
	}
	// the root bounds follow, and a fresh build over the same vertices gives the same answers
	EXPECT_EQ( bvh.aabbMin.x, bvh.bvhNode[0].aabbMin.x );
	EXPECT_EQ( bvh.aabbMax.z, bvh.bvhNode[0].aabbMax.z );
	BVH fresh;
	fresh.Build( tris.data(), n );
	const tbt::SceneBounds bounds = tbt::BoundsOf( tbt::Floats( tris ), n );
	const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( tbt::Floats( tris ), n, bounds, tbt::TestRayCount( 20000 ), 9 );
	EXPECT_TRUE( SameAnswers( tbt::TraceClosest( bvh, rays ), tbt::TraceClosest( fresh, rays ), tbt::ToleranceFor( bounds ).tolT ) );
	// refitting back to the original vertices gives the tree of the original build, bit for bit
	tris = mesh.tris;
	ASSERT_TRUE( bvh.Refit() );
	BVH original;
	original.Build( mesh.tris.data(), n );
	ASSERT_EQ( bvh.usedNodes, original.usedNodes );
	EXPECT_TRUE( tbt::SameTree( bvh, original ) );
}

TEST_P( SceneRefit, IndexedRefitFollowsSharedVertices )
{
	TBT_LOAD_SCENE( mesh, GetParam() );
	const uint32_t n = mesh.triCount;
	std::vector<bvhvec4> pos = mesh.positions;
	const float extent = tbt::ExtentOf( mesh.tris );
	BVH bvh;
	bvh.Build( pos.data(), mesh.indices.data(), n );
	for (size_t i = 0; i < pos.size(); i++) pos[i] = tbt::Animate( mesh.positions[i], 1.3f, 0.03f, extent );
	ASSERT_TRUE( bvh.Refit() ) << bvh.LastError();
	ASSERT_TRUE( tbt::ValidBVH( bvh ) );
	std::vector<bvhvec4> flat( (size_t)n * 3 );
	for (size_t i = 0; i < flat.size(); i++) flat[i] = pos[mesh.indices[i]];
	EXPECT_TRUE( tbt::MatchesOracle( bvh, flat, n > 50000 ? 5000 : 20000, 31 ) );
}

INSTANTIATE_TEST_SUITE_P( Scenes, SceneRefit, ::testing::Values( "teapot", "bunny_lowres", "legocar", "dragon_lowres", "samurai_monastry" ) );

TEST( Refit, StridedSlice )
{
	TBT_LOAD_SCENE( mesh, "legocar" );
	const uint32_t n = mesh.triCount;
	// vertices in 48-byte records whose other bytes hold NaN: only x, y, z may be read. (A stride
	// below 16 takes the 12-byte-load path of the refit; it is not tested here because the slice's
	// operator[] then binds a misaligned bvhvec4, which UBSan reports.)
	const float extent = tbt::ExtentOf( mesh.tris );
	std::vector<float> records( (size_t)n * 3 * 12, std::numeric_limits<float>::quiet_NaN() );
	auto fill = [&]( float phase ) {
		for (size_t i = 0; i < (size_t)n * 3; i++)
		{
			const bvhvec4 v = tbt::Animate( mesh.tris[i], phase, 0.02f, extent );
			records[i * 12] = v.x, records[i * 12 + 1] = v.y, records[i * 12 + 2] = v.z;
		}
	};
	fill( 0 );
	BVH bvh;
	bvh.Build( tinybvh::bvhvec4slice( (const bvhvec4*)records.data(), n * 3, 48 ) );
	fill( 2.0f );
	ASSERT_TRUE( bvh.Refit() ) << bvh.LastError();
	ASSERT_TRUE( tbt::ValidBVH( bvh ) );
	std::vector<bvhvec4> flat( (size_t)n * 3 );
	for (size_t i = 0; i < flat.size(); i++) flat[i] = bvhvec4( records[i * 12], records[i * 12 + 1], records[i * 12 + 2], 0 );
	EXPECT_TRUE( tbt::MatchesOracle( bvh, flat, 10000, 3 ) );
}

// Custom geometry: the boxes come from the callback, so moving them and refitting works too.
std::vector<bvhvec3> g_centers;
void SphereBox( const unsigned i, bvhvec3& bmin, bvhvec3& bmax )
{
	bmin = g_centers[i] - bvhvec3( 0.1f ), bmax = g_centers[i] + bvhvec3( 0.1f );
}

TEST( Refit, CustomGeometry )
{
	tbt::Rng rng( 5 );
	g_centers.resize( 3000 );
	for (bvhvec3& c : g_centers) c = bvhvec3( rng.Range( -5, 5 ), rng.Range( -5, 5 ), rng.Range( -5, 5 ) );
	BVH bvh;
	bvh.Build( SphereBox, (uint32_t)g_centers.size() );
	ASSERT_TRUE( tbt::ValidBVH( bvh, nullptr, false ) );
	for (bvhvec3& c : g_centers) c = c * 1.5f + bvhvec3( 0, 2, 0 );
	ASSERT_TRUE( bvh.Refit() ) << bvh.LastError();
	std::string why;
	EXPECT_TRUE( bvh.Validate( &why ) ) << why;  // Validate checks leaf boxes against the callback
	EXPECT_NEAR( bvh.aabbMin.y, -5.5f - 0.1f, 0.1f );
}

TEST( Refit, RefusesTreesThatAreNotRefittable )
{
	TBT_LOAD_SCENE( mesh, "teapot" );
	BVH bvh;
	bvh.Build( mesh.tris.data(), mesh.triCount );
	const BVH before( bvh );
	bvh.refittable = false;  // what BuildHQ (and a TLAS build) leaves
	EXPECT_FALSE( bvh.Refit() );
	EXPECT_NE( std::string( bvh.LastError() ).find( "cannot be refitted" ), std::string::npos ) << bvh.LastError();
	EXPECT_TRUE( tbt::SameTree( bvh, before ) ) << "a refused refit changed the tree";
	bvh.Build( mesh.tris.data(), mesh.triCount );  // a new build makes it refittable again
	EXPECT_TRUE( bvh.refittable );
	EXPECT_TRUE( bvh.Refit() ) << bvh.LastError();
	// a real spatial-split tree
	BVH hq;
	hq.BuildHQ( mesh.tris.data(), mesh.triCount );
	ASSERT_FALSE( hq.refittable );
	const BVH hqBefore( hq );
	EXPECT_FALSE( hq.Refit() );
	EXPECT_NE( std::string( hq.LastError() ).find( "BuildHQ" ), std::string::npos ) << hq.LastError();
	EXPECT_TRUE( tbt::SameTree( hq, hqBefore ) );
}

// Turns an interior node whose children are both leaves into one leaf in place: the children's
// slots become a hole (what an in-place leaf merge leaves behind).
bool PunchHole( BVH& bvh )
{
	for (uint32_t i = 2; i < bvh.usedNodes; i++)
	{
		BVH::BVHNode& n = bvh.bvhNode[i];
		if (n.isLeaf()) continue;
		const BVH::BVHNode &l = bvh.bvhNode[n.leftFirst], &r = bvh.bvhNode[n.leftFirst + 1];
		if (!l.isLeaf() || !r.isLeaf() || l.leftFirst + l.triCount != r.leftFirst) continue;
		n.leftFirst = l.leftFirst, n.triCount = l.triCount + r.triCount;
		return true;
	}
	return false;
}

TEST( Refit, RefusesHolesUntilCompacted )
{
	TBT_LOAD_SCENE( mesh, "bunny_lowres" );
	std::vector<bvhvec4> tris = mesh.tris;
	BVH bvh;
	bvh.Build( tris.data(), mesh.triCount );
	ASSERT_TRUE( PunchHole( bvh ) );
	ASSERT_TRUE( tbt::ValidBVH( bvh ) );  // still a correct tree, just not packed
	EXPECT_FALSE( bvh.Refit() );
	EXPECT_NE( std::string( bvh.LastError() ).find( "holes" ), std::string::npos ) << bvh.LastError();
	ASSERT_TRUE( bvh.Compact() ) << bvh.LastError();
	EXPECT_EQ( (int32_t)bvh.usedNodes, bvh.NodeCount() + 1 );
	const float extent = tbt::ExtentOf( tris );
	for (size_t i = 0; i < tris.size(); i++) tris[i] = tbt::Animate( mesh.tris[i], 0.5f, 0.05f, extent );
	EXPECT_TRUE( bvh.Refit() ) << bvh.LastError();
	ASSERT_TRUE( tbt::ValidBVH( bvh ) );
	EXPECT_TRUE( tbt::MatchesOracle( bvh, tris, 10000, 8 ) );
}

TEST( Refit, RefusesParentsStoredAfterChildren )
{
	TBT_LOAD_SCENE( mesh, "teapot" );
	BVH bvh;
	bvh.Build( mesh.tris.data(), mesh.triCount );
	// reverse the order of the sibling pairs: the same tree, but most pairs now sit before their parent
	const uint32_t pairs = ( bvh.usedNodes - 2 ) / 2;
	ASSERT_GT( pairs, 10u );
	auto moved = [&]( uint32_t slot ) { return 2 * ( pairs + 1 - slot / 2 ) + ( slot & 1 ); };
	const std::vector<BVH::BVHNode> copy( bvh.bvhNode, bvh.bvhNode + bvh.usedNodes );
	for (uint32_t s = 2; s < bvh.usedNodes; s++) bvh.bvhNode[moved( s )] = copy[s];
	for (uint32_t s = 0; s < bvh.usedNodes; s++)
		if (s != 1 && !bvh.bvhNode[s].isLeaf()) bvh.bvhNode[s].leftFirst = moved( bvh.bvhNode[s].leftFirst );
	ASSERT_TRUE( tbt::ValidBVH( bvh ) );
	EXPECT_FALSE( bvh.Refit() );
	EXPECT_NE( std::string( bvh.LastError() ).find( "Compact" ), std::string::npos ) << bvh.LastError();
	ASSERT_TRUE( bvh.Compact() ) << bvh.LastError();
	EXPECT_TRUE( bvh.Refit() ) << bvh.LastError();
	ASSERT_TRUE( tbt::ValidBVH( bvh ) );
	EXPECT_TRUE( tbt::MatchesOracle( bvh, mesh.tris, 5000, 2 ) );
}

TEST( Refit, OddInput )
{
	// never built, empty, one triangle
	BVH none;
	EXPECT_TRUE( none.Refit() );
	BVH empty;
	empty.Build( (const bvhvec4*)nullptr, 0 );
	EXPECT_TRUE( empty.Refit() );
	std::vector<bvhvec4> one = { bvhvec4( 0, 0, 0, 0 ), bvhvec4( 1, 0, 0, 0 ), bvhvec4( 0, 1, 0, 0 ) };
	BVH single;
	single.Build( one.data(), 1 );
	one[2].y = 3;
	ASSERT_TRUE( single.Refit() );
	EXPECT_EQ( single.bvhNode[0].aabbMax.y, 3.0f );
	ASSERT_TRUE( tbt::ValidBVH( single ) );

	// a vertex that becomes NaN: the refit finishes (no crash, the other triangles still fit) but says so
	TBT_LOAD_SCENE( mesh, "teapot" );
	std::vector<bvhvec4> tris = mesh.tris;
	BVH bvh;
	bvh.Build( tris.data(), mesh.triCount );
	tris[30].x = std::numeric_limits<float>::quiet_NaN();
	tris[61].z = std::numeric_limits<float>::infinity();
	EXPECT_FALSE( bvh.Refit() );
	EXPECT_NE( std::string( bvh.LastError() ).find( "rebuild" ), std::string::npos ) << bvh.LastError();
	for (uint32_t i = 0; i < bvh.usedNodes; i++)
	{
		if (i == 1) continue;
		EXPECT_TRUE( std::isfinite( bvh.bvhNode[i].aabbMin.x ) && std::isfinite( bvh.bvhNode[i].aabbMax.z ) ) << "node " << i;
	}
	// rebuilding leaves the two triangles out, and a refit is clean again
	bvh.Build( tris.data(), mesh.triCount );
	EXPECT_EQ( bvh.idxCount, mesh.triCount - 2 );
	EXPECT_TRUE( bvh.Refit() ) << bvh.LastError();

	// a triangle left out at build time (NaN) stays out after a refit that makes it usable again
	tris[30] = mesh.tris[30], tris[61] = mesh.tris[61];
	EXPECT_TRUE( bvh.Refit() );
	EXPECT_EQ( bvh.idxCount, mesh.triCount - 2 );
}

} // namespace
