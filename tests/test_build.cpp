// test_build.cpp - the build entry points: every input form of Build gives the same answers,
// BuildQuick is correct, custom geometry, rebuilding after the vertices moved, and the statistics
// (SAHCost, NodeCount, LeafCount, PrimCount) against an independent walk of the tree.
#include <cmath>
#include <cstring>
#include <limits>

#include "test_common.h"

using tinybvh::bvhvec3;
using tinybvh::bvhvec4;
using tinybvh::bvhvec4slice;
using tinybvh::BVH;

namespace
{

const float kNaN = std::numeric_limits<float>::quiet_NaN();

class SceneBuild : public ::testing::TestWithParam<std::string>
{
};

// Copies each vertex into a record of 'stride' bytes whose other bytes hold NaN (only the first 12
// bytes of a vertex may be read).
std::vector<bvhvec4> Interleave( const std::vector<bvhvec4>& v, uint32_t stride )
{
	const size_t per = stride / sizeof( bvhvec4 );
	std::vector<bvhvec4> out( v.size() * per, bvhvec4( kNaN ) );
	for (size_t i = 0; i < v.size(); i++) out[i * per] = bvhvec4( v[i].x, v[i].y, v[i].z, kNaN );
	return out;
}

TEST_P( SceneBuild, EveryInputFormGivesIdenticalHits )
{
	TBT_LOAD_SCENE( mesh, GetParam() );
	const uint32_t n = mesh.triCount;
	const tbt::SceneBounds bounds = tbt::BoundsOf( tbt::Floats( mesh.tris ), n );
	const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( tbt::Floats( mesh.tris ), n, bounds, tbt::TestRayCount( 50000 ), 77 );
	std::vector<float> occT( rays.size() );
	for (size_t i = 0; i < rays.size(); i++) occT[i] = (float)( bounds.extent * ( 0.05 + 0.9 * ( i % 97 ) / 97.0 ) );

	BVH reference;
	reference.Build( mesh.tris.data(), n );
	ASSERT_TRUE( tbt::ValidBVH( reference ) );
	EXPECT_EQ( reference.triCount, n );
	EXPECT_EQ( reference.idxCount, n );
	const std::vector<tbt::LibHit> want = tbt::TraceClosest( reference, rays );
	const std::vector<uint8_t> wantOcc = tbt::TraceOccluded( reference, rays, occT );

	const auto same = [&]( const BVH& bvh, const char* what ) {
		ASSERT_TRUE( tbt::ValidBVH( bvh ) ) << what;
		EXPECT_EQ( bvh.idxCount, n ) << what;
		std::string why;
		EXPECT_TRUE( tbt::IdenticalHits( want, tbt::TraceClosest( bvh, rays ), &why ) ) << what << ": " << why;
		EXPECT_TRUE( tbt::TraceOccluded( bvh, rays, occT ) == wantOcc ) << what << ": occlusion differs";
	};

	// triangles with garbage in w
	std::vector<bvhvec4> nanW = mesh.tris;
	for (bvhvec4& v : nanW) v.w = kNaN;
	{ BVH b; b.Build( nanW.data(), n ); same( b, "Build(verts with w = NaN, n)" ); }
	{ BVH b; b.Build( bvhvec4slice( mesh.tris.data(), n * 3 ) ); same( b, "Build(slice)" ); }
	const std::vector<bvhvec4> tri32 = Interleave( mesh.tris, 32 ), tri48 = Interleave( mesh.tris, 48 );
	{ BVH b; b.Build( bvhvec4slice( tri32.data(), n * 3, 32 ) ); same( b, "Build(slice, stride 32)" ); }
	{ BVH b; b.Build( bvhvec4slice( tri48.data(), n * 3, 48 ) ); same( b, "Build(slice, stride 48)" ); }
	const uint32_t vc = (uint32_t)mesh.positions.size();
	{ BVH b; b.Build( mesh.positions.data(), mesh.indices.data(), n ); same( b, "Build(verts, indices, n)" ); }
	{ BVH b; b.Build( bvhvec4slice( mesh.positions.data(), vc ), mesh.indices.data(), n ); same( b, "Build(slice, indices, n)" ); }
	const std::vector<bvhvec4> pos32 = Interleave( mesh.positions, 32 ), pos48 = Interleave( mesh.positions, 48 );
	{ BVH b; b.Build( bvhvec4slice( pos32.data(), vc, 32 ), mesh.indices.data(), n ); same( b, "Build(slice stride 32, indices, n)" ); }
	{ BVH b; b.Build( bvhvec4slice( pos48.data(), vc, 48 ), mesh.indices.data(), n ); same( b, "Build(slice stride 48, indices, n)" ); }
}

// A rasterizer's vertex buffer (the advanced manual's case for slices): x, y, z followed by other
// attributes, packed (strides 12, 20, 24), only 4-byte aligned. Every layout built from it gives the
// hits of the aligned input, and Refit works on it. Data or stride that is not a multiple of 4 is
// refused with a reason, leaving an empty and usable BVH.
TEST_P( SceneBuild, PackedStridesNeedOnlyFloatAlignment )
{
	TBT_LOAD_SCENE( mesh, GetParam() );
	const uint32_t n = mesh.triCount;
	const tbt::SceneBounds bounds = tbt::BoundsOf( tbt::Floats( mesh.tris ), n );
	const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( tbt::Floats( mesh.tris ), n, bounds, tbt::TestRayCount( 20000 ), 78 );
	BVH reference;
	reference.Build( mesh.tris.data(), n );
	tinybvh::BVH8_CPU wideRef;
	wideRef.Build( mesh.tris.data(), n );
	tinybvh::BVH_SoA soaRef;
	soaRef.Build( mesh.tris.data(), n );
	const std::vector<tbt::LibHit> want = tbt::TraceClosest( reference, rays ), wantWide = tbt::TraceClosest( wideRef, rays );
	const std::vector<tbt::LibHit> wantSoA = tbt::TraceClosest( soaRef, rays );
	for (uint32_t stride : { 12u, 20u, 24u })
	{
		std::vector<uint8_t> bytes( (size_t)n * 3 * stride + 8, 0xff );  // 0xff..: NaN in the other attributes
		uint8_t* base = bytes.data() + 4;  // 4-byte aligned, not 16
		if (( (uintptr_t)base & 15 ) == 0) base += 4;
		for (uint32_t i = 0; i < n * 3; i++) memcpy( base + (size_t)i * stride, &mesh.tris[i].x, 12 );
		const bvhvec4slice packed( (const bvhvec4*)(const void*)base, n * 3, stride );
		std::string why;
		BVH b;
		b.Build( packed );
		ASSERT_TRUE( tbt::ValidBVH( b ) ) << "stride " << stride;
		EXPECT_TRUE( tbt::IdenticalHits( want, tbt::TraceClosest( b, rays ), &why ) ) << "stride " << stride << ": " << why;
		EXPECT_TRUE( b.Refit() ) << b.LastError();
		EXPECT_TRUE( tbt::IdenticalHits( want, tbt::TraceClosest( b, rays ), &why ) ) << "stride " << stride << " after Refit: " << why;
		tinybvh::BVH8_CPU wide;
		wide.Build( packed );
		EXPECT_TRUE( tbt::IdenticalHits( wantWide, tbt::TraceClosest( wide, rays ), &why ) ) << "BVH8_CPU, stride " << stride << ": " << why;
		tinybvh::BVH_SoA soa;
		soa.Build( packed );
		EXPECT_TRUE( tbt::IdenticalHits( wantSoA, tbt::TraceClosest( soa, rays ), &why ) ) << "BVH_SoA, stride " << stride << ": " << why;
	}
	std::vector<uint8_t> bytes( (size_t)n * 3 * 16 + 16 );
	const bvhvec4slice odd[2] = { bvhvec4slice( (const bvhvec4*)(const void*)( bytes.data() + 2 ), n * 3, 16 ),
		bvhvec4slice( (const bvhvec4*)(const void*)bytes.data(), n * 3 - 3, 13 ) };
	for (const bvhvec4slice& s : odd)
	{
		BVH b;
		b.Build( s );
		EXPECT_NE( std::string( b.LastError() ).find( "4-byte aligned" ), std::string::npos ) << b.LastError();
		EXPECT_EQ( b.idxCount, 0u );
		tinybvh::Ray r( bvhvec3( 0, 0, -1e3f ), bvhvec3( 0, 0, 1 ) );
		b.Intersect( r );
		EXPECT_EQ( r.hit.t, 1e30f );
		b.Build( mesh.tris.data(), n );  // usable afterwards
		EXPECT_TRUE( tbt::ValidBVH( b ) );
		EXPECT_STREQ( b.LastError(), "" );
	}
}

TEST_P( SceneBuild, BuildQuickMatchesBruteForce )
{
	TBT_LOAD_SCENE( mesh, GetParam() );
	const uint32_t n = mesh.triCount;
	BVH quick;
	quick.BuildQuick( mesh.tris.data(), n );
	ASSERT_TRUE( tbt::ValidBVH( quick ) );
	const tbt::SceneBounds bounds = tbt::BoundsOf( tbt::Floats( mesh.tris ), n );
	const tbt::Tolerance tol = tbt::ToleranceFor( bounds );
	const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( tbt::Floats( mesh.tris ), n, bounds, tbt::TestRayCount( 50000 ), 5 );
	const tbt::TriangleOracle oracle( tbt::Floats( mesh.tris ), n );
	std::vector<tbt::OHit> expected( rays.size() );
	oracle.Closest( rays.data(), rays.size(), 1e30f, expected.data() );
	const std::vector<float> occT = tbt::OcclusionDistances( expected, bounds.extent, 6 );
	tbt::CheckReport closest, occlusion;
	tbt::CheckClosest( oracle, rays, 1e30f, expected, tbt::TraceClosest( quick, rays ), tol, closest );
	tbt::CheckOccluded( oracle, rays, occT, expected, tbt::TraceOccluded( quick, rays, occT ), tol, occlusion );
	EXPECT_EQ( closest.failures, 0u ) << closest.Summary();
	EXPECT_EQ( occlusion.failures, 0u ) << occlusion.Summary();

	// the slice overload builds the same tree
	BVH quick2;
	quick2.BuildQuick( bvhvec4slice( mesh.tris.data(), n * 3 ) );
	ASSERT_TRUE( tbt::ValidBVH( quick2 ) );
	std::string why;
	EXPECT_TRUE( tbt::IdenticalHits( tbt::TraceClosest( quick, rays ), tbt::TraceClosest( quick2, rays ), &why ) ) << why;

	// binned SAH is at least as good as midpoint splits
	BVH binned;
	binned.Build( mesh.tris.data(), n );
	EXPECT_GT( quick.SAHCost(), 0.0f );
	EXPECT_LE( binned.SAHCost(), quick.SAHCost() ) << "binned SAH build worse than BuildQuick";
}

TEST_P( SceneBuild, StatisticsAgreeWithTreeWalk )
{
	TBT_LOAD_SCENE( mesh, GetParam() );
	for (int builder = 0; builder < 2; builder++)
	{
		BVH bvh;
		if (builder == 0) bvh.Build( mesh.tris.data(), mesh.triCount );
		else bvh.BuildQuick( mesh.tris.data(), mesh.triCount );
		const char* what = builder == 0 ? "Build" : "BuildQuick";
		ASSERT_TRUE( tbt::ValidBVH( bvh ) ) << what;  // includes NodeCount/LeafCount/PrimCount(0) vs walk
		const tbt::TreeWalk w = tbt::WalkTree( bvh );
		ASSERT_TRUE( w.ok ) << w.error;
		EXPECT_EQ( w.refs.size(), mesh.triCount );
		EXPECT_GE( bvh.usedNodes, w.nodes + 1 ) << what << ": node 1 is unused, so usedNodes > NodeCount";
		EXPECT_EQ( w.nodes, w.interior + w.leaves );
		EXPECT_EQ( w.leaves, w.interior + 1 ) << "binary tree";
		EXPECT_GT( bvh.SAHCost(), 0.0f );
		EXPECT_NEAR( bvh.SAHCost(), w.sah, 1e-4 * w.sah ) << what;
		// PrimCount and SAHCost of subtrees
		const auto areaOf = [&]( uint32_t node ) {
			const BVH::BVHNode& r = bvh.bvhNode[node];
			const double x = r.aabbMax.x - r.aabbMin.x, y = r.aabbMax.y - r.aabbMin.y, z = r.aabbMax.z - r.aabbMin.z;
			return x * y + y * z + z * x;
		};
		uint32_t checked = 0;
		for (uint32_t node = 0; node < bvh.usedNodes && checked < 64; node += 1 + bvh.usedNodes / 61)
		{
			if (node == 1 || w.subtreePrims[node] == 0) continue;
			checked++;
			EXPECT_EQ( bvh.PrimCount( node ), (int32_t)w.subtreePrims[node] ) << what << " node " << node;
			// manual subtree SAH, normalised by the area of the subtree's root (the implementation's
			// reading of "normalised by the root's area"; SAHCost(0) is the whole tree's cost)
			const double rootArea = areaOf( node );
			double sah = 0;
			std::vector<uint32_t> stack = { node };
			while (!stack.empty())
			{
				const BVH::BVHNode& n = bvh.bvhNode[stack.back()];
				stack.pop_back();
				const double x = n.aabbMax.x - n.aabbMin.x, y = n.aabbMax.y - n.aabbMin.y, z = n.aabbMax.z - n.aabbMin.z;
				const double a = ( x * y + y * z + z * x ) / rootArea;
				if (n.isLeaf()) sah += bvh.c_int * n.triCount * a;
				else sah += bvh.c_trav * a, stack.push_back( n.leftFirst ), stack.push_back( n.leftFirst + 1 );
			}
			EXPECT_NEAR( bvh.SAHCost( node ), sah, 1e-4 * sah + 1e-7 ) << what << " node " << node;
		}
		EXPECT_GT( checked, 0u );
		// root bounds: the scene's bounds
		const tbt::SceneBounds b = tbt::BoundsOf( tbt::Floats( mesh.tris ), mesh.triCount );
		EXPECT_EQ( bvh.aabbMin.x, (float)b.bmin[0] ) << what;
		EXPECT_EQ( bvh.aabbMin.y, (float)b.bmin[1] ) << what;
		EXPECT_EQ( bvh.aabbMin.z, (float)b.bmin[2] ) << what;
		EXPECT_EQ( bvh.aabbMax.x, (float)b.bmax[0] ) << what;
		EXPECT_EQ( bvh.aabbMax.y, (float)b.bmax[1] ) << what;
		EXPECT_EQ( bvh.aabbMax.z, (float)b.bmax[2] ) << what;
		EXPECT_EQ( bvh.bvhNode[0].aabbMin.x, bvh.aabbMin.x );
		EXPECT_EQ( bvh.bvhNode[0].aabbMax.z, bvh.aabbMax.z );
	}
}

INSTANTIATE_TEST_SUITE_P( Scenes, SceneBuild, ::testing::ValuesIn( tbt::SceneNames() ),
	[]( const ::testing::TestParamInfo<std::string>& info ) { return info.param; } );

// ---- statistics on tiny inputs ------------------------------------------------------------------

std::vector<bvhvec4> SmallCluster( uint32_t count )
{
	std::vector<bvhvec4> v;
	for (uint32_t i = 0; i < count; i++)
	{
		const float x = (float)i * 0.25f;
		v.push_back( bvhvec4( x, 0, 0, 0 ) ), v.push_back( bvhvec4( x + 1, 0, 0.1f, 0 ) ), v.push_back( bvhvec4( x, 1, 0.2f, 0 ) );
	}
	return v;
}

TEST( BuildStatistics, SingleTriangleIsOneLeafCostingCInt )
{
	const std::vector<bvhvec4> v = SmallCluster( 1 );
	BVH bvh;
	bvh.Build( v.data(), 1 );
	ASSERT_TRUE( tbt::ValidBVH( bvh ) );
	EXPECT_EQ( bvh.NodeCount(), 1 );
	EXPECT_EQ( bvh.LeafCount(), 1 );
	EXPECT_EQ( bvh.PrimCount(), 1 );
	EXPECT_FLOAT_EQ( bvh.SAHCost(), bvh.c_int );
}

TEST( BuildStatistics, LeafOnlyTreeCostsCIntTimesN )
{
	// With a prohibitive traversal cost no split pays off: the SAH-optimal tree is one leaf.
	const std::vector<bvhvec4> v = SmallCluster( 4 );
	for (const float cInt : { 1.0f, 3.0f })
	{
		BVH bvh;
		bvh.c_trav = 1e6f, bvh.c_int = cInt;
		bvh.Build( v.data(), 4 );
		ASSERT_TRUE( tbt::ValidBVH( bvh ) );
		EXPECT_EQ( bvh.LeafCount(), 1 ) << "c_trav = 1e6 should make splitting 4 triangles pointless";
		EXPECT_FLOAT_EQ( bvh.SAHCost(), cInt * 4 ) << "c_int = " << cInt;
	}
	// and with the default costs on the same input the cost is what the walk says
	BVH bvh;
	bvh.Build( v.data(), 4 );
	ASSERT_TRUE( tbt::ValidBVH( bvh ) );
	const tbt::TreeWalk w = tbt::WalkTree( bvh );
	EXPECT_NEAR( bvh.SAHCost(), w.sah, 1e-5 * w.sah );
}

// ---- custom geometry ----------------------------------------------------------------------------------

struct Sphere
{
	float c[3], r;
};
std::vector<Sphere> g_spheres;

void SphereAABB( const unsigned i, bvhvec3& bmin, bvhvec3& bmax )
{
	const Sphere& s = g_spheres[i];
	bmin = bvhvec3( s.c[0] - s.r, s.c[1] - s.r, s.c[2] - s.r );
	bmax = bvhvec3( s.c[0] + s.r, s.c[1] + s.r, s.c[2] + s.r );
}

// Nearest root t > 0 of |O + tD - c| = r (D unit), computed in double (the callbacks are ours:
// only the library's traversal is under test here); false if none.
double SphereTd( const Sphere& s, const double o[3], const double d[3] )
{
	const double ox = o[0] - s.c[0], oy = o[1] - s.c[1], oz = o[2] - s.c[2];
	const double b = ox * d[0] + oy * d[1] + oz * d[2], c = ox * ox + oy * oy + oz * oz - (double)s.r * s.r;
	const double disc = b * b - c;
	if (disc < 0) return -1;
	const double q = std::sqrt( disc );
	return -b - q > 0 ? -b - q : -b + q;
}
bool SphereT( const Sphere& s, const bvhvec3& O, const bvhvec3& D, float& t )
{
	const double o[3] = { O.x, O.y, O.z }, d[3] = { D.x, D.y, D.z };
	const double td = SphereTd( s, o, d );
	t = (float)td;
	return td > 0;
}

bool SphereIntersect( tinybvh::Ray& ray, const unsigned i )
{
	float t;
	if (!SphereT( g_spheres[i], ray.O, ray.D, t ) || t >= ray.hit.t) return false;
	ray.hit.t = t, ray.hit.prim = i, ray.hit.u = ray.hit.v = 0;
	return true;
}

bool SphereOccluded( const tinybvh::Ray& ray, const unsigned i )
{
	float t;
	return SphereT( g_spheres[i], ray.O, ray.D, t ) && t < ray.hit.t;
}

TEST( CustomGeometry, SpheresMatchBruteForce )
{
	tbt::Rng rng( 42 );
	g_spheres.clear();
	for (int i = 0; i < 3000; i++)
		g_spheres.push_back( { { rng.Range( -10, 10 ), rng.Range( -10, 10 ), rng.Range( -10, 10 ) }, rng.Range( 0.05f, 0.6f ) } );
	BVH bvh;
	bvh.Build( SphereAABB, (uint32_t)g_spheres.size() );
	bvh.customIntersect = SphereIntersect;
	bvh.customIsOccluded = SphereOccluded;
	ASSERT_TRUE( tbt::ValidBVH( bvh, nullptr, false ) );
	EXPECT_EQ( bvh.idxCount, g_spheres.size() );
	// leaf boxes contain their spheres' boxes
	const tbt::TreeWalk w = tbt::WalkTree( bvh, false );
	for (uint32_t node = 0; node < bvh.usedNodes; node++)
	{
		if (node == 1 || node >= w.subtreePrims.size() || w.subtreePrims[node] == 0 || !bvh.bvhNode[node].isLeaf()) continue;
		const BVH::BVHNode& n = bvh.bvhNode[node];
		for (uint32_t j = n.leftFirst; j < n.leftFirst + n.triCount; j++)
		{
			bvhvec3 lo, hi;
			SphereAABB( bvh.primIdx[j], lo, hi );
			ASSERT_TRUE( lo.x >= n.aabbMin.x && lo.y >= n.aabbMin.y && lo.z >= n.aabbMin.z && hi.x <= n.aabbMax.x &&
				hi.y <= n.aabbMax.y && hi.z <= n.aabbMax.z ) << "leaf " << node << " does not contain sphere " << bvh.primIdx[j];
		}
	}

	const uint32_t count = tbt::TestRayCount( 50000 );
	size_t hits = 0, occludedCount = 0;
	for (uint32_t k = 0; k < count; k++)
	{
		float o[3], d[3];
		if (k & 1) for (float& c : o) c = rng.Range( -11, 11 );
		else { tbt::RandomUnit( rng, o ); for (float& c : o) c *= 30; }
		tbt::RandomUnit( rng, d );
		if (!( k & 1 ) && d[0] * o[0] + d[1] * o[1] + d[2] * o[2] > 0) for (float& c : d) c = -c;  // outside rays look inward
		const bvhvec3 O( o[0], o[1], o[2] ), D( d[0], d[1], d[2] );
		tinybvh::Ray ray( O, D );
		// brute force over all spheres, with the ray as the library stores it
		double best = 1e30;
		uint32_t bestPrim = tbt::kMiss;
		const double od[3] = { ray.O.x, ray.O.y, ray.O.z }, dd[3] = { ray.D.x, ray.D.y, ray.D.z };
		for (uint32_t i = 0; i < g_spheres.size(); i++)
		{
			const double t = SphereTd( g_spheres[i], od, dd );
			if (t > 0 && (float)t < 1e30f && t < best) best = t, bestPrim = i;
		}
		bvh.Intersect( ray );
		const bool libHit = ray.hit.t < 1e30f;
		ASSERT_EQ( libHit, bestPrim != tbt::kMiss ) << "ray " << k << ": library t=" << ray.hit.t << " prim=" << ray.hit.prim
													 << ", brute force t=" << best << " prim=" << bestPrim;
		if (libHit)
		{
			hits++;
			ASSERT_NEAR( ray.hit.t, best, 1e-5 * best ) << "ray " << k;
			if (ray.hit.prim != bestPrim)
			{
				float t2;
				ASSERT_TRUE( SphereT( g_spheres[ray.hit.prim], ray.O, ray.D, t2 ) && std::fabs( t2 - best ) < 1e-5 * best )
					<< "ray " << k << ": library prim " << ray.hit.prim << ", brute force " << bestPrim;
			}
		}
		const float occT = libHit ? (float)best * ( ( k % 3 ) ? 0.7f : 1.3f ) : 40.0f;
		const bool occ = bvh.IsOccluded( tinybvh::Ray( O, D, occT ) );
		occludedCount += occ;
		ASSERT_EQ( occ, bestPrim != tbt::kMiss && best < occT ) << "ray " << k << " occlusion at " << occT << ", nearest " << best;
	}
	EXPECT_GT( hits, count / 10 );
	EXPECT_GT( occludedCount, count / 20 );
}

// ---- rebuilding after the vertices moved ---------------------------------------------------------------

TEST( Rebuild, MovedVerticesGiveCorrectHits )
{
	TBT_LOAD_SCENE( mesh, "bunny_lowres" );
	std::vector<bvhvec4> verts = mesh.tris;
	const uint32_t n = mesh.triCount;
	const tbt::SceneBounds b0 = tbt::BoundsOf( tbt::Floats( verts ), n );
	BVH bvh;
	bvh.Build( verts.data(), n );
	ASSERT_TRUE( tbt::ValidBVH( bvh ) );
	const uint32_t count = tbt::TestRayCount( 20000 );
	for (int frame = 1; frame <= 4; frame++)
	{
		// a wave through the mesh, plus a shift that moves it out of its old bounds
		const float a = (float)( 0.05 * b0.extent ), shift = (float)( 0.3 * b0.extent * frame );
		for (size_t i = 0; i < verts.size(); i++)
		{
			const bvhvec4& s = mesh.tris[i];
			verts[i] = bvhvec4( s.x + shift, s.y + a * std::sin( frame + 7 * s.x / (float)b0.extent ), s.z, 0 );
		}
		bvh.Build( verts.data(), n );  // same object, same buffer
		ASSERT_TRUE( tbt::ValidBVH( bvh ) ) << "frame " << frame;
		const tbt::SceneBounds b = tbt::BoundsOf( tbt::Floats( verts ), n );
		EXPECT_FLOAT_EQ( bvh.aabbMin.x, (float)b.bmin[0] ) << "frame " << frame;
		const tbt::TriangleOracle oracle( tbt::Floats( verts ), n );
		const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( tbt::Floats( verts ), n, b, count, 100 + frame );
		std::vector<tbt::OHit> expected( rays.size() );
		oracle.Closest( rays.data(), rays.size(), 1e30f, expected.data() );
		tbt::CheckReport report;
		tbt::CheckClosest( oracle, rays, 1e30f, expected, tbt::TraceClosest( bvh, rays ), tbt::ToleranceFor( b ), report );
		EXPECT_EQ( report.failures, 0u ) << "frame " << frame << ": " << report.Summary();
	}
}

TEST( Rebuild, SameObjectAcrossDifferentMeshes )
{
	// grow, shrink, grow again, switch input forms: the reused buffers must not leak old state
	BVH bvh;
	const char* order[] = { "teapot", "legocar", "teapot", "bunny_lowres", "legocar" };
	for (int step = 0; step < 5; step++)
	{
		TBT_LOAD_SCENE( mesh, order[step] );
		if (step == 3) bvh.Build( mesh.positions.data(), mesh.indices.data(), mesh.triCount );
		else if (step == 4) bvh.BuildQuick( mesh.tris.data(), mesh.triCount );
		else bvh.Build( mesh.tris.data(), mesh.triCount );
		ASSERT_TRUE( tbt::ValidBVH( bvh ) ) << "step " << step << " " << order[step];
		EXPECT_EQ( bvh.triCount, mesh.triCount );
		EXPECT_EQ( bvh.vertIdx != nullptr, step == 3 ) << "step " << step;
		const tbt::SceneBounds b = tbt::BoundsOf( tbt::Floats( mesh.tris ), mesh.triCount );
		const tbt::TriangleOracle oracle( tbt::Floats( mesh.tris ), mesh.triCount );
		const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( tbt::Floats( mesh.tris ), mesh.triCount, b, 3000, step );
		std::vector<tbt::OHit> expected( rays.size() );
		oracle.Closest( rays.data(), rays.size(), 1e30f, expected.data() );
		tbt::CheckReport report;
		tbt::CheckClosest( oracle, rays, 1e30f, expected, tbt::TraceClosest( bvh, rays ), tbt::ToleranceFor( b ), report );
		EXPECT_EQ( report.failures, 0u ) << "step " << step << " " << order[step] << ": " << report.Summary();
	}
}

} // namespace
