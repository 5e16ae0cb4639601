// test_layouts_nosimd.cpp - the scalar fallbacks: tiny_bvh.h compiled here with TINYBVH_NO_SIMD (its
// own implementation; it links only the oracle library, which includes nothing of tiny_bvh.h).
// BVH_SoA, BVH::Intersect256Rays and BVH_Double must run and give the same answers as the plain
// BVH (and the oracle) without any intrinsics.
#define TINYBVH_NO_SIMD
#define TINYBVH_IMPLEMENTATION
#include "tiny_bvh.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "oracle.h"
#include "shapes.h"

using namespace tinybvh;

namespace
{

struct Scene
{
	std::vector<bvhvec4> tris;
	uint32_t n = 0;
};
Scene MakeScene()
{
	tbt::Shape s = tbt::GridCube( 6 );
	tbt::Shape ball = tbt::Icosphere( 3 );
	ball.Transform( 0.3f, 0.5f, 0.5f, 0.5f );  // inside the cube
	s.Append( ball );
	tbt::Shape soup = tbt::RandomSoup( 2000, 0.2f, 17 );
	soup.Transform( 0.4f, 2.0f, 0.5f, 0.5f );
	s.Append( soup );
	const std::vector<float> f = s.Flat4();
	Scene sc;
	sc.n = s.TriCount();
	for (size_t i = 0; i < f.size(); i += 4) sc.tris.push_back( bvhvec4( f[i], f[i + 1], f[i + 2], 0 ) );
	return sc;
}

uint64_t g_seed = 7;
float Rand() { g_seed = g_seed * 6364136223846793005ull + 1442695040888963407ull; return (float)( g_seed >> 40 ) / 16777216.0f; }

TEST( NoSimd, SoAGivesTheHitsOfThePlainBVH )
{
	const Scene s = MakeScene();
	BVH bvh;
	BVH_SoA soa;
	bvh.Build( s.tris.data(), s.n ), soa.Build( s.tris.data(), s.n );
	int hits = 0, ties = 0;
	for (int i = 0; i < 20000; i++)
	{
		const bvhvec3 o( Rand() * 4 - 1, Rand() * 2 - 0.5f, Rand() * 2 - 0.5f );
		bvhvec3 d( Rand() - 0.5f, Rand() - 0.5f, Rand() - 0.5f );
		if (i % 5 == 0) d = bvhvec3( i % 2 ? 1.0f : -1.0f, 0, 0 );  // axis-parallel: rD = inf
		Ray a( o, d ), b( o, d );
		bvh.Intersect( a ), soa.Intersect( b );  // (the SoA's leaves: its t in float, the BVH's in double)
		ASSERT_EQ( a.hit.t < 1e30f, b.hit.t < 1e30f ) << i;
		ASSERT_NEAR( a.hit.t, b.hit.t, 1e-5f * std::max( 1.0f, a.hit.t ) ) << i;
		ties += a.hit.prim != b.hit.prim;  // only at the same t (shared edges)
		hits += a.hit.t < 1e30f;
		const float tmax = a.hit.t < 1e30f ? a.hit.t * ( i % 2 ? 0.9f : 1.1f ) : 3.0f;
		EXPECT_EQ( bvh.IsOccluded( Ray( o, d, tmax ) ), soa.IsOccluded( Ray( o, d, tmax ) ) ) << i;
	}
	EXPECT_GT( hits, 2000 );
	EXPECT_LT( ties, hits / 1000 + 2 );
	Ray bad( bvhvec3( 0, 0, 0 ), bvhvec3( NAN, 0, 1 ) );
	EXPECT_EQ( soa.Intersect( bad ), 0 );
}

TEST( NoSimd, PacketsGiveTheHitsOfSingleRays )
{
	const Scene s = MakeScene();
	BVH bvh;
	bvh.Build( s.tris.data(), s.n );
	size_t hits = 0, ties = 0;
	for (int k = 0; k < 20; k++)
	{
		const bvhvec3 eye( -1.5f + 0.1f * (float)k, 0.4f, -2.0f );
		Ray packet[256], single[256];
		for (uint32_t i = 0; i < 256; i++)
		{
			const uint32_t px = ( i >> 4 ) & 3, py = i >> 6, sx = i & 3, sy = ( i >> 2 ) & 3;
			const float x = (float)( px * 4 + sx ) / 16.0f, y = (float)( py * 4 + sy ) / 16.0f;
			packet[i] = single[i] = Ray( eye, bvhvec3( x - 0.2f + 0.1f * (float)k, y - 0.5f, 1.0f ) );
		}
		bvh.Intersect256Rays( packet );
		for (Ray& r : single) bvh.Intersect( r );
		for (int i = 0; i < 256; i++)
		{
			hits += single[i].hit.t < 1e30f;
			ASSERT_EQ( packet[i].hit.t, single[i].hit.t ) << k << " " << i;
			ties += packet[i].hit.prim != single[i].hit.prim;  // only at exactly equal t (shared edges)
		}
	}
	EXPECT_GT( hits, 500u );
	EXPECT_LT( ties, 10u );
}

TEST( NoSimd, DoubleMatchesFloat )
{
	const Scene s = MakeScene();
	std::vector<bvhdbl3> dv;
	for (const bvhvec4& v : s.tris) dv.push_back( bvhdbl3( v.x, v.y, v.z ) );
	BVH bvh;
	bvh.Build( s.tris.data(), s.n );
	BVH_Double dbl;
	ASSERT_TRUE( dbl.Build( dv.data(), s.n ) );
	EXPECT_TRUE( dbl.Validate() );
	int same = 0, total = 0;
	for (int i = 0; i < 5000; i++)
	{
		const bvhvec3 o( Rand() * 4 - 1, Rand() * 2 - 0.5f, Rand() * 2 - 0.5f ), d( Rand() - 0.5f, Rand() - 0.5f, Rand() - 0.5f );
		Ray a( o, d );
		RayEx b( bvhdbl3( o.x, o.y, o.z ), bvhdbl3( d.x, d.y, d.z ) );
		bvh.Intersect( a ), dbl.Intersect( b );
		total++;
		same += ( a.hit.t == 1e30f && b.hit.t == 1e300 ) || ( a.hit.prim == b.hit.prim && std::fabs( a.hit.t - b.hit.t ) < 1e-4 );
	}
	EXPECT_GE( same, total - 5 );
}

} // namespace

// The TLAS build without intrinsics (BuildAVX's record builder on its scalar helpers): 1500
// instances (several build threads), some rejected, the first among them; hits against one plain
// BVH over the transformed triangles of the accepted instances.
TEST( NoSimd, TLASMatchesFlattenedBVH )
{
	tbt::Shape ball = tbt::Icosphere( 1 );
	const std::vector<float> f = ball.Flat4();
	std::vector<bvhvec4> tris;
	for (size_t i = 0; i < f.size(); i += 4) tris.push_back( bvhvec4( f[i], f[i + 1], f[i + 2], 0 ) );
	BVH blas;
	blas.Build( tris.data(), (uint32_t)tris.size() / 3 );
	BVHBase* list[1] = { &blas };
	const uint32_t n = 1500;
	std::vector<BLASInstance> inst( n );
	std::vector<bvhvec4> flat;
	uint32_t accepted = 0;
	for (uint32_t i = 0; i < n; i++)
	{
		const float a = Rand() * 6.2831853f, s = 0.2f + Rand() * 0.8f;
		bvhmat4& m = inst[i].transform;
		m[0] = std::cos( a ) * s, m[2] = std::sin( a ) * s, m[8] = -std::sin( a ) * s, m[10] = std::cos( a ) * s, m[5] = s;
		m[3] = Rand() * 40, m[7] = Rand() * 40, m[11] = Rand() * 40;
		if (i % 97 == 0) { m[5] = 0; continue; }  // singular: left out (instance 0 too)
		accepted++;
		for (const bvhvec4& v : tris)
			flat.push_back( bvhvec4( m[0] * v.x + m[1] * v.y + m[2] * v.z + m[3], m[4] * v.x + m[5] * v.y + m[6] * v.z + m[7],
				m[8] * v.x + m[9] * v.y + m[10] * v.z + m[11], 0 ) );
	}
	BVH tlas, ref;
	tlas.buildThreads = 2;
	tlas.Build( inst.data(), n, list, 1 );
	const std::string left = std::to_string( n - accepted ) + " instance(s) left out (first: 0)";
	EXPECT_NE( std::string( tlas.LastError() ).find( left ), std::string::npos ) << tlas.LastError();
	std::string why;
	EXPECT_TRUE( tlas.Validate( &why ) ) << why;
	EXPECT_EQ( tlas.idxCount, accepted );
	ref.Build( flat.data(), (uint32_t)flat.size() / 3 );
	int hits = 0, bad = 0;
	for (int i = 0; i < 20000; i++)
	{
		const bvhvec3 o( Rand() * 40, Rand() * 40, -5.0f ), d( Rand() - 0.5f, Rand() - 0.5f, 1.0f );
		Ray a( o, d ), b( o, d );
		tlas.Intersect( a ), ref.Intersect( b );
		hits += b.hit.t < 1e30f;
		bad += ( a.hit.t < 1e30f ) != ( b.hit.t < 1e30f ) || std::fabs( a.hit.t - b.hit.t ) > 1e-3f;  // edges: rounding of the transforms
	}
	EXPECT_GT( hits, 1000 );
	EXPECT_LE( bad, 40 );
}
