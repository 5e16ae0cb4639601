// test_builders.cpp - the builders beyond Build: BuildAVX ([build.avx]), the full-sweep SAH switch
// useFullSweep ([build.sweep]) and BuildHQ, the SBVH ([build.sbvh]). Every builder on every shared
// scene against the brute-force oracle (closest hit and occlusion), Validate() after every build, the
// tree-quality relations they promise, determinism across thread counts, the indexed overloads, the
// SBVH's memory budget and bin settings, and the odd inputs (0/1/2 triangles, degenerate, huge,
// tiny, axis-aligned, NaN vertices, unaligned strides for BuildAVX), checked ray by ray in double.
#include <cmath>
#include <cstring>
#include <limits>

#include "shapes.h"
#include "test_common.h"

using tinybvh::bvhvec3;
using tinybvh::bvhvec4;
using tinybvh::bvhvec4slice;
using tinybvh::BVH;
using tinybvh::Ray;

namespace
{

enum Builder { BUILD, BUILD_AVX, FULL_SWEEP, BUILD_HQ, BUILD_HQ_16_HALF, BUILDER_COUNT };
const char* kBuilderName[BUILDER_COUNT] = { "Build", "BuildAVX", "full sweep", "BuildHQ", "BuildHQ(16 bins, half bins)" };

void Configure( BVH& bvh, Builder b )
{
	bvh.useFullSweep = b == FULL_SWEEP;
	if (b == BUILD_HQ_16_HALF) bvh.hqbvhbins = 16, bvh.hqHalfBins = true;
}

void BuildWith( BVH& bvh, Builder b, const bvhvec4* v, uint32_t n )
{
	Configure( bvh, b );
	if (b == BUILD_AVX) bvh.BuildAVX( v, n );
	else if (b == BUILD_HQ || b == BUILD_HQ_16_HALF) bvh.BuildHQ( v, n );
	else bvh.Build( v, n );
}

void BuildIndexedWith( BVH& bvh, Builder b, const bvhvec4* v, const uint32_t* idx, uint32_t n )
{
	Configure( bvh, b );
	if (b == BUILD_AVX) bvh.BuildAVX( v, idx, n );
	else if (b == BUILD_HQ || b == BUILD_HQ_16_HALF) bvh.BuildHQ( v, idx, n );
	else bvh.Build( v, idx, n );
}

// ValidBVH for trees whose primitives appear once; for a spatially split tree (refittable false):
// Validate(), the independent walk, and every primitive of the tree referenced at least once.
::testing::AssertionResult Valid( const BVH& bvh, const std::vector<uint8_t>* inTree = nullptr )
{
	if (bvh.refittable) return tbt::ValidBVH( bvh, inTree );
	std::string why;
	if (!bvh.Validate( &why )) return ::testing::AssertionFailure() << "Validate: " << why;
	const tbt::TreeWalk w = tbt::WalkTree( bvh, false );
	if (!w.ok) return ::testing::AssertionFailure() << "walk: " << w.error;
	if (w.prims != bvh.idxCount) return ::testing::AssertionFailure() << w.prims << " references in leaves, idxCount " << bvh.idxCount;
	if (w.maxDepth > TINYBVH_MAX_DEPTH) return ::testing::AssertionFailure() << "depth " << w.maxDepth;
	if (bvh.PrimCount() != (int32_t)bvh.idxCount) return ::testing::AssertionFailure() << "PrimCount " << bvh.PrimCount();
	for (uint32_t i = 0; i < bvh.triCount; i++)
	{
		const bool expected = inTree ? ( *inTree )[i] != 0 : true;
		if (expected && w.refs[i] == 0) return ::testing::AssertionFailure() << "primitive " << i << " is in no leaf";
		if (!expected && w.refs[i] != 0) return ::testing::AssertionFailure() << "unusable primitive " << i << " is in a leaf";
	}
	return ::testing::AssertionSuccess();
}

// ---- every builder on every scene against brute force ------------------------------------------------

class BuilderScenes : public ::testing::TestWithParam<std::string>
{
};

TEST_P( BuilderScenes, EveryBuilderMatchesBruteForce )
{
	const std::string name = GetParam();
	TBT_LOAD_SCENE( mesh, name );
	const uint32_t n = mesh.triCount;
	const tbt::SceneBounds bounds = tbt::BoundsOf( tbt::Floats( mesh.tris ), n );
	const tbt::Tolerance tol = tbt::ToleranceFor( bounds );
	const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( tbt::Floats( mesh.tris ), n, bounds, tbt::TestRayCount( 20000 ), 4321 );
	const tbt::TriangleOracle oracle( tbt::Floats( mesh.tris ), n );
	std::vector<tbt::OHit> expected( rays.size() );
	oracle.Closest( rays.data(), rays.size(), 1e30f, expected.data() );
	const std::vector<float> occT = tbt::OcclusionDistances( expected, bounds.extent, 77 );
	float sah[BUILDER_COUNT] = {};
	for (int k = 0; k < BUILDER_COUNT; k++)
	{
		const Builder b = (Builder)k;
		BVH bvh;
		BuildWith( bvh, b, mesh.tris.data(), n );
		ASSERT_STREQ( bvh.LastError(), "" ) << name << " " << kBuilderName[k];
		ASSERT_TRUE( Valid( bvh ) ) << name << " " << kBuilderName[k];
		sah[k] = bvh.SAHCost();
		tbt::CheckReport closest, occlusion;
		tbt::CheckClosest( oracle, rays, 1e30f, expected, tbt::TraceClosest( bvh, rays ), tol, closest );
		tbt::CheckOccluded( oracle, rays, occT, expected, tbt::TraceOccluded( bvh, rays, occT ), tol, occlusion );
		EXPECT_EQ( closest.failures, 0u ) << name << " " << kBuilderName[k] << " closest: " << closest.Summary();
		EXPECT_EQ( occlusion.failures, 0u ) << name << " " << kBuilderName[k] << " occlusion: " << occlusion.Summary();
		if (b == BUILD_HQ || b == BUILD_HQ_16_HALF)
		{
			EXPECT_FALSE( bvh.refittable ) << name;
			EXPECT_GE( bvh.idxCount, n ) << name;
			EXPECT_LE( bvh.idxCount, (uint32_t)( n * 1.5 ) ) << name << ": beyond the default split budget";
		}
		else EXPECT_TRUE( bvh.refittable ) << name << " " << kBuilderName[k];
		std::printf( "[ builders ] %-16s %-28s SAH %8.3f  refs %u\n", name.c_str(), kBuilderName[k], sah[k], bvh.idxCount );
	}
	// quality: BuildAVX is Build's algorithm (same bins; costs equal up to rounding); spatial splits
	// only add options, so the SBVH is not worse than the binned tree
	EXPECT_NEAR( sah[BUILD_AVX], sah[BUILD], 0.005 * sah[BUILD] ) << name;
	EXPECT_LE( sah[BUILD_HQ], sah[BUILD] * 1.005f ) << name;
	EXPECT_GT( sah[FULL_SWEEP], 0.0f ) << name;
}

INSTANTIATE_TEST_SUITE_P( Scenes, BuilderScenes, ::testing::ValuesIn( tbt::SceneNames() ),
	[]( const ::testing::TestParamInfo<std::string>& info ) { return info.param; } );

// ---- determinism, indexed overloads, the SBVH settings ---------------------------------------------------

TEST( Builders, SameTreeForEveryThreadCount )
{
	TBT_LOAD_SCENE( mesh, "bunny" );  // large enough for the multithreaded paths
	for (const Builder b : { BUILD_AVX, FULL_SWEEP, BUILD_HQ, BUILD_HQ_16_HALF })
	{
		BVH one;
		one.buildThreads = 1;
		BuildWith( one, b, mesh.tris.data(), mesh.triCount );
		for (const uint32_t threads : { 2u, 3u, 8u })
		{
			BVH many;
			many.buildThreads = threads;
			BuildWith( many, b, mesh.tris.data(), mesh.triCount );
			EXPECT_TRUE( tbt::SameTree( one, many ) ) << kBuilderName[b] << " with " << threads << " threads";
		}
	}
}

TEST( Builders, IndexedOverloadsGiveTheFlatTree )
{
	for (const char* name : { "legocar", "dragon_lowres" })
	{
		TBT_LOAD_SCENE( mesh, name );
		ASSERT_EQ( mesh.indices.size(), 3 * (size_t)mesh.triCount ) << name;
		for (const Builder b : { BUILD_AVX, FULL_SWEEP, BUILD_HQ })
		{
			BVH flat, indexed, sliced;
			BuildWith( flat, b, mesh.tris.data(), mesh.triCount );
			BuildIndexedWith( indexed, b, mesh.positions.data(), mesh.indices.data(), mesh.triCount );
			ASSERT_TRUE( Valid( indexed ) ) << name << " " << kBuilderName[b];
			EXPECT_TRUE( tbt::SameTree( flat, indexed ) ) << name << " " << kBuilderName[b];
			// the slice overloads: indexed with an explicit vertex count, and flat
			Configure( sliced, b );
			const bvhvec4slice pos( mesh.positions.data(), (uint32_t)mesh.positions.size() );
			if (b == BUILD_AVX) sliced.BuildAVX( pos, mesh.indices.data(), mesh.triCount );
			else if (b == BUILD_HQ) sliced.BuildHQ( pos, mesh.indices.data(), mesh.triCount );
			else sliced.Build( pos, mesh.indices.data(), mesh.triCount );
			EXPECT_TRUE( tbt::SameTree( flat, sliced ) ) << name << " " << kBuilderName[b] << " (slice, indices)";
			BVH flatSlice;
			Configure( flatSlice, b );
			const bvhvec4slice tris( mesh.tris.data(), mesh.triCount * 3 );
			if (b == BUILD_AVX) flatSlice.BuildAVX( tris );
			else if (b == BUILD_HQ) flatSlice.BuildHQ( tris );
			else flatSlice.Build( tris );
			EXPECT_TRUE( tbt::SameTree( flat, flatSlice ) ) << name << " " << kBuilderName[b] << " (slice)";
			// the indexed tree against brute force over the flattened triangles
			const tbt::SceneBounds bounds = tbt::BoundsOf( tbt::Floats( mesh.tris ), mesh.triCount );
			const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( tbt::Floats( mesh.tris ), mesh.triCount, bounds, tbt::TestRayCount( 5000 ), 17 );
			const tbt::TriangleOracle oracle( tbt::Floats( mesh.tris ), mesh.triCount );
			std::vector<tbt::OHit> expected( rays.size() );
			oracle.Closest( rays.data(), rays.size(), 1e30f, expected.data() );
			tbt::CheckReport closest;
			tbt::CheckClosest( oracle, rays, 1e30f, expected, tbt::TraceClosest( indexed, rays ), tbt::ToleranceFor( bounds ), closest );
			EXPECT_EQ( closest.failures, 0u ) << name << " " << kBuilderName[b] << " indexed: " << closest.Summary();
		}
	}
}

TEST( Builders, SpatialSplitBudgetAndSettings )
{
	TBT_LOAD_SCENE( mesh, "legocar" );
	const uint32_t n = mesh.triCount;
	const tbt::SceneBounds bounds = tbt::BoundsOf( tbt::Floats( mesh.tris ), n );
	const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( tbt::Floats( mesh.tris ), n, bounds, tbt::TestRayCount( 3000 ), 5 );
	const tbt::TriangleOracle oracle( tbt::Floats( mesh.tris ), n );
	std::vector<tbt::OHit> expected( rays.size() );
	oracle.Closest( rays.data(), rays.size(), 1e30f, expected.data() );
	BVH binned;
	binned.Build( mesh.tris.data(), n );
	struct Setting { float slack; uint32_t bins; bool half; };
	const float nan = std::numeric_limits<float>::quiet_NaN();
	for (const Setting s : { Setting{ 0.0f, 8, false }, Setting{ 0.1f, 8, false }, Setting{ 0.5f, 2, false }, Setting{ 0.5f, 16, true },
			 Setting{ 0.5f, 64, false }, Setting{ 1.0f, 128, true }, Setting{ 4.0f, 8, true }, Setting{ 100.0f, 1000, false },
			 Setting{ -1.0f, 0, false }, Setting{ nan, 8, false } })
	{
		BVH hq;
		hq.hqSlack = s.slack, hq.hqbvhbins = s.bins, hq.hqHalfBins = s.half;
		hq.BuildHQ( mesh.tris.data(), n );
		const std::string what = "slack " + std::to_string( s.slack ) + ", " + std::to_string( s.bins ) + " bins" + ( s.half ? ", half bins" : "" );
		ASSERT_TRUE( Valid( hq ) ) << what;
		EXPECT_FALSE( hq.refittable ) << what;
		const double budget = std::isfinite( s.slack ) ? std::min( std::max( (double)s.slack, 0.0 ), 4.0 ) : 0.0;
		EXPECT_LE( hq.idxCount, (uint32_t)( n * ( 1 + budget ) ) ) << what;
		if (budget == 0) { EXPECT_EQ( hq.idxCount, n ) << what << ": no budget, no duplicates"; }
		if (s.bins >= 8 && budget > 0) { EXPECT_LT( hq.SAHCost(), binned.SAHCost() ) << what; }
		tbt::CheckReport closest;
		tbt::CheckClosest( oracle, rays, 1e30f, expected, tbt::TraceClosest( hq, rays ), tbt::ToleranceFor( bounds ), closest );
		EXPECT_EQ( closest.failures, 0u ) << what << ": " << closest.Summary();
	}
	// a copy keeps the flag (the maintenance calls check it), a rebuild with Build clears it
	BVH hq;
	hq.BuildHQ( mesh.tris.data(), n );
	BVH copy( hq );
	EXPECT_FALSE( copy.refittable );
	EXPECT_TRUE( Valid( copy ) );
	hq.Build( mesh.tris.data(), n );
	EXPECT_TRUE( hq.refittable );
	EXPECT_TRUE( Valid( hq ) );
}

TEST( Builders, FullSweepIsTheExactGreedySAH )
{
	// On a small soup the full sweep's root split is at least as cheap as every binned one: compare the
	// root's local SAH (children areas x counts) of the two trees.
	const tbt::Shape soup = tbt::RandomSoup( 2000, 0.2f, 99 );
	const std::vector<float> f = soup.Flat4();
	const bvhvec4* v = (const bvhvec4*)f.data();
	BVH sweep, binned;
	sweep.useFullSweep = true;
	sweep.Build( v, soup.TriCount() );
	binned.Build( v, soup.TriCount() );
	ASSERT_TRUE( Valid( sweep ) );
	auto rootCost = []( const BVH& b ) {
		const BVH::BVHNode& r = b.bvhNode[0];
		double c = 0;
		for (uint32_t i = 0; i < 2; i++)
		{
			const BVH::BVHNode& ch = b.bvhNode[r.leftFirst + i];
			const bvhvec3 e = ch.aabbMax - ch.aabbMin;
			c += ( (double)e.x * e.y + (double)e.y * e.z + (double)e.z * e.x ) * b.PrimCount( r.leftFirst + i );
		}
		return c;
	};
	EXPECT_LE( rootCost( sweep ), rootCost( binned ) * ( 1 + 1e-5 ) );
	BVH quick;
	quick.BuildQuick( v, soup.TriCount() );
	EXPECT_LT( sweep.SAHCost(), quick.SAHCost() );
	// BuildQuick ignores the switch
	BVH q2;
	q2.useFullSweep = true;
	q2.BuildQuick( v, soup.TriCount() );
	EXPECT_TRUE( tbt::SameTree( quick, q2 ) );
}

// ---- BuildAVX's alignment rule -------------------------------------------------------------------------

TEST( Builders, BuildAVXRefusesUnalignedVertices )
{
	const tbt::Shape sphere = tbt::Icosphere( 3 );
	const std::vector<float> f = sphere.Flat4();
	const uint32_t n = sphere.TriCount();
	// stride 20: five floats per vertex
	std::vector<float> packed5( (size_t)n * 3 * 5 + 8 );
	for (size_t i = 0; i < (size_t)n * 3; i++) for (int k = 0; k < 4; k++) packed5[i * 5 + k] = f[i * 4 + k];
	std::string errors;
	BVH bvh;
	bvh.context.userdata = &errors;
	bvh.context.onError = []( const char* m, void* u ) { *(std::string*)u += m; };
	bvh.BuildAVX( (const bvhvec4*)f.data(), n );  // a good build first: the failure must empty it
	ASSERT_TRUE( Valid( bvh ) );
	bvh.BuildAVX( bvhvec4slice( (const bvhvec4*)packed5.data(), n * 3, 20 ) );
	EXPECT_NE( std::string( bvh.LastError() ).find( "16-byte aligned" ), std::string::npos ) << bvh.LastError();
	EXPECT_FALSE( errors.empty() );
	EXPECT_EQ( bvh.idxCount, 0u );
	Ray ray( bvhvec3( 0, 0, -5 ), bvhvec3( 0, 0, 1 ) );
	bvh.Intersect( ray );
	EXPECT_EQ( ray.hit.t, 1e30f );
	EXPECT_FALSE( bvh.IsOccluded( ray ) );
	// a 16-aligned stride but a misaligned start
	std::vector<float> shifted( f.size() + 4 );
	memcpy( shifted.data() + 1, f.data(), f.size() * sizeof( float ) );
	BVH b2;
	b2.BuildAVX( bvhvec4slice( (const bvhvec4*)( shifted.data() + 1 ), n * 3, 16 ) );
	EXPECT_STRNE( b2.LastError(), "" );
	EXPECT_EQ( b2.idxCount, 0u );
	// stride 32 (a vertex with extra data) is fine and gives Build's tree
	std::vector<bvhvec4> wide( (size_t)n * 6 );
	for (size_t i = 0; i < (size_t)n * 3; i++) wide[i * 2] = bvhvec4( f[i * 4], f[i * 4 + 1], f[i * 4 + 2], 0 ), wide[i * 2 + 1] = bvhvec4( 7.0f );
	BVH w, ref;
	w.BuildAVX( bvhvec4slice( wide.data(), n * 3, 32 ) );
	ref.BuildAVX( (const bvhvec4*)f.data(), n );
	EXPECT_STREQ( w.LastError(), "" );
	EXPECT_TRUE( tbt::SameTree( w, ref ) );
	// BuildHQ has no alignment rule: stride 48 (not a power of two)
	std::vector<float> wide12( (size_t)n * 3 * 12 );
	for (size_t i = 0; i < (size_t)n * 3; i++) for (int k = 0; k < 4; k++) wide12[i * 12 + k] = f[i * 4 + k];
	BVH hq, hqRef;
	hq.BuildHQ( bvhvec4slice( (const bvhvec4*)wide12.data(), n * 3, 48 ) );
	hqRef.BuildHQ( (const bvhvec4*)f.data(), n );
	EXPECT_TRUE( Valid( hq ) );
	EXPECT_TRUE( tbt::SameTree( hq, hqRef ) );
}

// ---- odd inputs, every builder, every ray in double ---------------------------------------------------

// Rays at random points of random triangles (with a margin) from random directions, plus rays along
// the axes through the triangles' centres (hard for axis-aligned geometry).
std::vector<tbt::ORay> RaysAt( const std::vector<float>& f, size_t count, uint64_t seed, float reach )
{
	tbt::Rng rng( seed );
	std::vector<tbt::ORay> rays;
	const size_t tris = f.size() / 12;
	for (size_t i = 0; i < count && tris > 0; i++)
	{
		const float* t = &f[rng.Below( (uint32_t)tris ) * 12];
		float a = rng.Range( -0.2f, 1.2f ), b = rng.Range( -0.2f, 1.2f );
		if (a + b > 1.2f) a = 1.2f - a, b = 1.2f - b;
		float target[3], dir[3];
		for (int k = 0; k < 3; k++) target[k] = t[k] + a * ( t[4 + k] - t[k] ) + b * ( t[8 + k] - t[k] );
		tbt::RandomUnit( rng, dir );
		if (i % 4 == 0) dir[0] = dir[1] = dir[2] = 0, dir[i / 4 % 3] = ( i & 8 ) ? 1.0f : -1.0f;
		tbt::ORay r;
		for (int k = 0; k < 3; k++) r.o[k] = target[k] - dir[k] * reach, r.d[k] = dir[k];
		if (std::isfinite( r.o[0] + r.o[1] + r.o[2] )) rays.push_back( r );
	}
	return rays;
}

// Builds f (4 floats per vertex) with every builder; checks the tree, and every ray's closest hit and
// occlusion in double precision against the oracle. inTree: which triangles must be in the tree.
void CheckAllBuilders( const std::vector<float>& f, const char* what, const std::vector<uint8_t>* inTree, float reach, size_t rayCount = 300 )
{
	const uint32_t n = (uint32_t)( f.size() / 12 );
	const tbt::TriangleOracle oracle( f.data(), n );
	const tbt::Tolerance tol = tbt::ToleranceFor( tbt::BoundsOf( f.data(), n ) );
	const std::vector<tbt::ORay> rays = RaysAt( f, rayCount, 1234, reach );
	for (int k = 0; k < BUILDER_COUNT; k++)
	{
		BVH bvh;
		BuildWith( bvh, (Builder)k, n ? (const bvhvec4*)f.data() : nullptr, n );
		ASSERT_STREQ( bvh.LastError(), "" ) << what << " " << kBuilderName[k];
		ASSERT_TRUE( Valid( bvh, inTree ) ) << what << " " << kBuilderName[k];
		size_t failures = 0;
		std::string text;
		for (const tbt::ORay& r : rays)
		{
			Ray ray = tbt::ToRay( r );
			bvh.Intersect( ray );
			tbt::LibHit h;
			h.hit = ray.hit.t < 1e30f, h.t = ray.hit.t, h.u = ray.hit.u, h.v = ray.hit.v, h.prim = ray.hit.prim;
			std::string why;
			if (!tbt::CheckOneExact( oracle, r, 1e30f, h, tol, &why ) && failures++ < 3) text += "\n  closest: " + why;
			const float d = h.hit ? h.t * 1.5f : 1e30f;
			const bool occ = bvh.IsOccluded( tbt::ToRay( r, d ) );
			const tbt::OExact ex = oracle.Exact( r, d, tol.tolT, tol.eps );
			if (( occ ? !( ex.tLoose < 1e299 ) : ex.tStrict < 1e299 ) && failures++ < 3) text += std::string( "\n  occlusion " ) + ( occ ? "true" : "false" );
		}
		EXPECT_EQ( failures, 0u ) << what << " " << kBuilderName[k] << ":" << text;
	}
}

std::vector<float> Tri( float ax, float ay, float az, float bx, float by, float bz, float cx, float cy, float cz )
{
	return { ax, ay, az, 0, bx, by, bz, 0, cx, cy, cz, 0 };
}

void Append( std::vector<float>& to, const std::vector<float>& f ) { to.insert( to.end(), f.begin(), f.end() ); }

TEST( BuildersOddInput, ZeroOneAndTwoTriangles )
{
	for (int k = 0; k < BUILDER_COUNT; k++)
	{
		BVH bvh;
		BuildWith( bvh, (Builder)k, nullptr, 0 );
		EXPECT_TRUE( Valid( bvh ) ) << kBuilderName[k];
		EXPECT_EQ( bvh.idxCount, 0u );
		EXPECT_EQ( bvh.NodeCount(), 1 ) << kBuilderName[k];
		EXPECT_EQ( bvh.LeafCount(), 0 ) << kBuilderName[k];
		Ray ray( bvhvec3( 0, 0, -1 ), bvhvec3( 0, 0, 1 ) );
		bvh.Intersect( ray );
		EXPECT_EQ( ray.hit.t, 1e30f );
	}
	const std::vector<float> one = Tri( 0, 0, 0, 1, 0, 0, 0, 1, 0 );
	CheckAllBuilders( one, "one triangle", nullptr, 2 );
	std::vector<float> two = one;
	Append( two, Tri( 0, 0, 1, 1, 0, 1, 0, 1, 1 ) );
	CheckAllBuilders( two, "two triangles", nullptr, 3 );
	std::vector<float> crossing = Tri( -1, 0, -1, 1, 0, -1, 0, 0, 1 );  // two large triangles through each other
	Append( crossing, Tri( 0, -1, -1, 0, 1, -1, 0, 0, 1 ) );
	CheckAllBuilders( crossing, "two crossing triangles", nullptr, 3 );
}

TEST( BuildersOddInput, DegenerateTriangles )
{
	std::vector<float> f;
	for (int i = 0; i < 200; i++)
	{
		const float x = (float)( i % 20 ), y = (float)( i / 20 );
		if (i % 3 == 0) Append( f, Tri( x, y, 0, x, y, 0, x, y, 0 ) );                    // a point
		else if (i % 3 == 1) Append( f, Tri( x, y, 0, x + 1, y, 0, x + 0.5f, y, 0 ) );   // a segment
		else Append( f, Tri( x, y, 0, x + 0.9f, y, 0, x, y + 0.9f, 0 ) );               // a real one
	}
	CheckAllBuilders( f, "degenerate triangles", nullptr, 30 );
	std::vector<float> same;  // 500 copies of one point
	for (int i = 0; i < 500; i++) Append( same, Tri( 1, 2, 3, 1, 2, 3, 1, 2, 3 ) );
	CheckAllBuilders( same, "one point, 500 times", nullptr, 5, 50 );
}

TEST( BuildersOddInput, HugeAndTinyTriangles )
{
	tbt::Shape s = tbt::RandomSoup( 400, 0.5f, 7 );
	std::vector<float> unit = s.Flat4();
	for (const float scale : { 1e30f, 1e36f, 1e-30f })
	{
		std::vector<float> f = unit;
		for (size_t i = 0; i < f.size(); i++) if (i % 4 != 3) f[i] *= scale;
		CheckAllBuilders( f, ( "scale " + std::to_string( scale ) ).c_str(), nullptr, 4 * scale );
	}
	// huge and tiny together: a triangle spanning +-1e37 with small ones around the origin
	std::vector<float> mixed = Tri( -1e37f, -1e37f, 0, 1e37f, -1e37f, 0, 0, 1e37f, 1 );
	Append( mixed, unit );
	CheckAllBuilders( mixed, "huge plus unit triangles", nullptr, 4 );
}

TEST( BuildersOddInput, AxisAlignedGeometry )
{
	tbt::Shape cube = tbt::GridCube( 12 );  // closed, every triangle in an axis-aligned plane
	CheckAllBuilders( cube.Flat4(), "grid cube", nullptr, 3, 600 );
	// stacked axis-aligned planes, touching and overlapping: many equal coordinates
	std::vector<float> f;
	for (int z = 0; z < 10; z++) for (int i = 0; i < 10; i++)
	{
		const float x = (float)i, zz = (float)( z / 2 );
		Append( f, Tri( x, 0, zz, x + 1.5f, 0, zz, x, 1, zz ) );
		Append( f, Tri( x, 0, zz, x, 1, zz, x, 0, zz + 1 ) );
	}
	CheckAllBuilders( f, "axis-aligned planes", nullptr, 20 );
}

TEST( BuildersOddInput, NaNAndInfVerticesAreLeftOut )
{
	const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
	tbt::Shape s = tbt::RandomSoup( 3000, 0.3f, 11 );
	std::vector<float> f = s.Flat4();
	const uint32_t n = s.TriCount();
	std::vector<uint8_t> inTree( n, 1 );
	for (uint32_t i = 0; i < n; i += 7)
	{
		f[i * 12 + ( i % 3 ) * 4 + ( i % 5 ) % 3] = ( i % 2 ) ? nan : ( i % 3 ? inf : 2e37f );
		inTree[i] = 0;
	}
	CheckAllBuilders( f, "NaN / inf / beyond 1e37 vertices", &inTree, 4, 400 );
	// all unusable: an empty tree
	std::vector<float> bad = Tri( nan, 0, 0, 1, 0, 0, 0, 1, 0 );
	Append( bad, Tri( 0, inf, 0, 1, 0, 0, 0, 1, 0 ) );
	const std::vector<uint8_t> none( 2, 0 );
	for (int k = 0; k < BUILDER_COUNT; k++)
	{
		BVH bvh;
		BuildWith( bvh, (Builder)k, (const bvhvec4*)bad.data(), 2 );
		EXPECT_TRUE( Valid( bvh, &none ) ) << kBuilderName[k];
		EXPECT_EQ( bvh.idxCount, 0u ) << kBuilderName[k];
	}
	// indexed, with indices out of range: left out too
	const std::vector<float> pos = s.Pos4();
	std::vector<uint32_t> idx = s.idx;
	std::vector<uint8_t> inTreeIdx( n, 1 );
	for (uint32_t i = 0; i < n; i += 11) idx[i * 3 + 1] = 0x7fffffffu, inTreeIdx[i] = 0;
	for (const Builder b : { BUILD_AVX, FULL_SWEEP, BUILD_HQ })
	{
		BVH bvh;
		Configure( bvh, b );
		const bvhvec4slice v( (const bvhvec4*)pos.data(), s.VertexCount() );
		if (b == BUILD_AVX) bvh.BuildAVX( v, idx.data(), n );
		else if (b == BUILD_HQ) bvh.BuildHQ( v, idx.data(), n );
		else bvh.Build( v, idx.data(), n );
		EXPECT_TRUE( Valid( bvh, &inTreeIdx ) ) << kBuilderName[b] << " indexed";
	}
}

TEST( BuildersOddInput, ManyIdenticalAndNestedTriangles )
{
	// identical triangles: no split separates them (binned, sweep and spatial alike)
	std::vector<float> same;
	for (int i = 0; i < 3000; i++) Append( same, Tri( 0, 0, 0, 1, 0, 0, 0, 1, 0 ) );
	CheckAllBuilders( same, "3000 identical triangles", nullptr, 2, 100 );
	// nested shrinking triangles around one point: pushes the depth bound
	std::vector<float> nested;
	float size = 1;
	for (int i = 0; i < 400; i++, size *= 0.9f) Append( nested, Tri( -size, -size, (float)i * 1e-3f, size, -size, (float)i * 1e-3f, 0, size, (float)i * 1e-3f ) );
	CheckAllBuilders( nested, "nested triangles", nullptr, 2, 200 );
}

} // namespace

// ---- BuildHQ's object splits are the full sweep's ------------------------------------------------------

namespace
{

// The same nodes (boxes, counts, interior links) and the same primitives, in order, in every leaf;
// leaf offsets may differ (BuildHQ numbers its leaves in node order, the full sweep by range).
bool SameTreeAndLeaves( const BVH& a, const BVH& b, std::string* why )
{
	if (a.usedNodes != b.usedNodes || a.idxCount != b.idxCount)
	{
		*why = "usedNodes " + std::to_string( a.usedNodes ) + " vs " + std::to_string( b.usedNodes ) + ", idxCount " +
			std::to_string( a.idxCount ) + " vs " + std::to_string( b.idxCount );
		return false;
	}
	for (uint32_t i = 0; i < a.usedNodes; i++) if (i != 1)
	{
		const BVH::BVHNode &x = a.bvhNode[i], &y = b.bvhNode[i];
		const bool same = memcmp( &x.aabbMin, &y.aabbMin, sizeof( bvhvec3 ) ) == 0 && memcmp( &x.aabbMax, &y.aabbMax, sizeof( bvhvec3 ) ) == 0 &&
			x.triCount == y.triCount && ( x.isLeaf() ? memcmp( a.primIdx + x.leftFirst, b.primIdx + y.leftFirst, x.triCount * sizeof( uint32_t ) ) == 0
			: x.leftFirst == y.leftFirst );
		if (!same) { *why = "node " + std::to_string( i ) + " differs"; return false; }
	}
	return true;
}

} // namespace

TEST( Builders, SpatialSplitsWithoutBudgetGiveTheFullSweepTree )
{
	// With hqSlack 0 BuildHQ can make no spatial split; its object splits are the exact sweep of
	// [build.sweep] over the same sorted lists, so it must build the full-sweep tree node for node.
	for (const char* name : { "legocar", "bunny_lowres" })
	{
		TBT_LOAD_SCENE( mesh, name );
		BVH sweep, hq;
		sweep.useFullSweep = true;
		sweep.Build( mesh.tris.data(), mesh.triCount );
		hq.hqSlack = 0;
		hq.BuildHQ( mesh.tris.data(), mesh.triCount );
		ASSERT_TRUE( Valid( hq ) ) << name;
		std::string why;
		EXPECT_TRUE( SameTreeAndLeaves( sweep, hq, &why ) ) << name << ": " << why;
		// with a budget, spatial splits are extra options: the SBVH is cheaper still
		BVH sbvh;
		sbvh.BuildHQ( mesh.tris.data(), mesh.triCount );
		ASSERT_TRUE( Valid( sbvh ) ) << name;
		EXPECT_LT( sbvh.SAHCost(), sweep.SAHCost() ) << name;
	}
	const tbt::Shape soup = tbt::RandomSoup( 3000, 0.3f, 7 );
	const std::vector<float> f = soup.Flat4();
	BVH sweep, hq;
	sweep.useFullSweep = true, hq.hqSlack = 0;
	sweep.Build( (const bvhvec4*)f.data(), soup.TriCount() );
	hq.BuildHQ( (const bvhvec4*)f.data(), soup.TriCount() );
	std::string why;
	EXPECT_TRUE( SameTreeAndLeaves( sweep, hq, &why ) ) << "random soup: " << why;
}
