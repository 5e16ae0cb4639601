// test_threads.cpp - the multithreaded build: the same tree for every thread count, no thread left
// behind after many builds, and many threads tracing one BVH at once.
#include <thread>

#include "test_common.h"

using tinybvh::BVH;

namespace
{

class ThreadScene : public ::testing::TestWithParam<std::string>
{
};

TEST_P( ThreadScene, SameTreeForEveryThreadCount )
{
	TBT_LOAD_SCENE( mesh, GetParam() );
	for (int form = 0; form < 3; form++)
	{
		const auto build = [&]( BVH& bvh, uint32_t threads ) {
			bvh.buildThreads = threads;
			if (form == 0) bvh.Build( mesh.tris.data(), mesh.triCount );
			else if (form == 1) bvh.Build( mesh.positions.data(), mesh.indices.data(), mesh.triCount );
			else bvh.BuildQuick( mesh.tris.data(), mesh.triCount );
		};
		BVH reference;
		build( reference, 1 );
		ASSERT_TRUE( tbt::ValidBVH( reference ) );
		for (uint32_t threads : { 2u, 3u, 8u, 0u, 1u })
		{
			BVH bvh;
			build( bvh, threads );
			ASSERT_TRUE( tbt::ValidBVH( bvh ) ) << "buildThreads " << threads;
			EXPECT_TRUE( tbt::SameTree( reference, bvh ) ) << GetParam() << " form " << form << " (0 flat, 1 indexed, 2 quick), buildThreads "
													  << threads << " vs 1";
		}
		// and rebuilding one object with changing thread counts
		BVH again;
		for (uint32_t threads : { 8u, 1u, 3u })
		{
			build( again, threads );
			EXPECT_TRUE( tbt::SameTree( reference, again ) ) << "rebuild with buildThreads " << threads;
		}
	}
}

INSTANTIATE_TEST_SUITE_P( Scenes, ThreadScene, ::testing::Values( "bunny", "samurai_monastry" ),
	[]( const ::testing::TestParamInfo<std::string>& info ) { return info.param; } );

TEST( Threads, ManyBuildsLeaveNoThreadBehind )
{
	TBT_LOAD_SCENE( dragon, "dragon_lowres" );
	TBT_LOAD_SCENE( bunny, "bunny" );
	const uint32_t bigCount = 50000;  // above the threshold of the threaded build
	ASSERT_GE( bunny.triCount, bigCount );
	const int before = tbt::ThreadCount();
	ASSERT_GT( before, 0 ) << "cannot count threads in /proc/self/task";
	BVH bvh;
	for (int i = 0; i < 1000; i++)
	{
		bvh.buildThreads = i % 4 == 3 ? 8 : 0;
		bvh.Build( dragon.tris.data(), dragon.triCount );
	}
	ASSERT_TRUE( tbt::ValidBVH( bvh ) );
	EXPECT_EQ( tbt::ThreadCount(), before ) << "after 1000 builds of " << dragon.triCount << " triangles";
	BVH big;
	for (int i = 0; i < 1000; i++)
	{
		big.buildThreads = i % 4 == 3 ? 8 : 0;
		if (i % 2) big.Build( bunny.tris.data(), bigCount );
		else big.Build( bunny.positions.data(), bunny.indices.data(), bigCount );
	}
	ASSERT_TRUE( tbt::ValidBVH( big ) );
	EXPECT_EQ( tbt::ThreadCount(), before ) << "after 1000 builds of " << bigCount << " triangles";
}

TEST( Threads, EightThreadsTraceLikeOne )
{
	TBT_LOAD_SCENE( mesh, "samurai_monastry" );
	BVH bvh;
	bvh.Build( mesh.tris.data(), mesh.triCount );
	ASSERT_TRUE( tbt::ValidBVH( bvh ) );
	const tbt::SceneBounds b = tbt::BoundsOf( tbt::Floats( mesh.tris ), mesh.triCount );
	const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( tbt::Floats( mesh.tris ), mesh.triCount, b, tbt::TestRayCount( 40000 ), 8 );
	std::vector<float> occT( rays.size() );
	for (size_t i = 0; i < rays.size(); i++) occT[i] = (float)( b.extent * ( 0.02 + ( i % 50 ) / 50.0 ) );
	const std::vector<tbt::LibHit> want = tbt::TraceClosest( bvh, rays );
	const std::vector<uint8_t> wantOcc = tbt::TraceOccluded( bvh, rays, occT );
	std::vector<std::vector<tbt::LibHit>> got( 8 );
	std::vector<std::vector<uint8_t>> gotOcc( 8 );
	std::vector<std::thread> pool;
	for (int t = 0; t < 8; t++)
		pool.emplace_back( [&, t]() {
			// each thread its own order, so the threads are at different rays at any moment
			std::vector<tbt::ORay> mine( rays.size() );
			std::vector<float> mineT( rays.size() );
			for (size_t i = 0; i < rays.size(); i++) mine[i] = rays[( i * 7 + t * 1009 ) % rays.size()], mineT[i] = occT[( i * 7 + t * 1009 ) % rays.size()];
			const std::vector<tbt::LibHit> h = tbt::TraceClosest( bvh, mine );
			const std::vector<uint8_t> o = tbt::TraceOccluded( bvh, mine, mineT );
			got[t].resize( rays.size() ), gotOcc[t].resize( rays.size() );
			for (size_t i = 0; i < rays.size(); i++) got[t][( i * 7 + t * 1009 ) % rays.size()] = h[i], gotOcc[t][( i * 7 + t * 1009 ) % rays.size()] = o[i];
		} );
	for (std::thread& th : pool) th.join();
	for (int t = 0; t < 8; t++)
	{
		std::string why;
		EXPECT_TRUE( tbt::IdenticalHits( want, got[t], &why ) ) << "thread " << t << ": " << why;
		EXPECT_TRUE( wantOcc == gotOcc[t] ) << "thread " << t << ": occlusion differs";
	}
}

} // namespace
