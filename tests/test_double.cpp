// test_double.cpp - BVH_Double and RayEx: on every shared scene the same closest prims (t within
// tolerance) and occlusion as the float BVH; a scene 1e7 from the origin whose detail float cannot
// resolve (float fails, double succeeds, both shown); custom geometry in double; odd input.
#include <cmath>
#include <limits>
#include <string>

#include "shapes.h"
#include "test_common.h"

using tinybvh::bvhdbl3;
using tinybvh::bvhvec3;
using tinybvh::bvhvec4;
using tinybvh::BVH;
using tinybvh::BVH_Double;
using tinybvh::Ray;
using tinybvh::RayEx;

namespace
{

std::vector<bvhdbl3> ToDouble( const float* v, size_t vertexCount, size_t stride = 4 )
{
	std::vector<bvhdbl3> d( vertexCount );
	for (size_t i = 0; i < vertexCount; i++) d[i] = bvhdbl3( v[i * stride], v[i * stride + 1], v[i * stride + 2] );
	return d;
}
RayEx ToRayEx( const tbt::ORay& r, double tmax = 1e300 )
{
	return RayEx( bvhdbl3( r.o[0], r.o[1], r.o[2] ), bvhdbl3( r.d[0], r.d[1], r.d[2] ), tmax );
}

class DoubleScene : public ::testing::TestWithParam<std::string>
{
};

TEST_P( DoubleScene, SameHitsAsTheFloatBVH )
{
	const std::string name = GetParam();
	TBT_LOAD_SCENE( mesh, name );
	const std::vector<bvhdbl3> dv = ToDouble( tbt::Floats( mesh.tris ), mesh.tris.size() );
	BVH_Double dbl;
	ASSERT_TRUE( dbl.Build( dv.data(), mesh.triCount ) ) << dbl.LastError();
	std::string why;
	ASSERT_TRUE( dbl.Validate( &why ) ) << name << ": " << why;
	EXPECT_EQ( dbl.idxCount, mesh.triCount );
	BVH bvh;
	bvh.Build( mesh.tris.data(), mesh.triCount );
	const tbt::SceneBounds bounds = tbt::BoundsOf( tbt::Floats( mesh.tris ), mesh.triCount );
	const tbt::Tolerance tol = tbt::ToleranceFor( bounds );
	const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( tbt::Floats( mesh.tris ), mesh.triCount, bounds, tbt::TestRayCount( 30000 ), 2024 );
	const std::vector<tbt::LibHit> want = tbt::TraceClosest( bvh, rays );
	const tbt::TriangleOracle oracle( tbt::Floats( mesh.tris ), mesh.triCount );
	size_t mismatches = 0, primDiffs = 0, hits = 0;
	std::vector<tbt::OHit> closest( rays.size() );
	for (size_t i = 0; i < rays.size(); i++)
	{
		RayEx r = ToRayEx( rays[i] );
		dbl.Intersect( r );
		const bool hit = r.hit.t < 1e300;
		hits += hit;
		if (want[i].hit) closest[i].t = want[i].t, closest[i].prim = want[i].prim;
		if (hit == want[i].hit && ( !hit || ( std::fabs( r.hit.t - want[i].t ) <= tol.tolT && r.hit.prim == want[i].prim ) )) continue;
		// a different answer must be right in double precision (grazing rays, shared edges)
		tbt::LibHit h;
		h.hit = hit, h.t = (float)r.hit.t, h.u = (float)r.hit.u, h.v = (float)r.hit.v, h.prim = (uint32_t)r.hit.prim;
		std::string reason;
		if (hit && want[i].hit && r.hit.prim != want[i].prim) primDiffs++;
		if (!tbt::CheckOneExact( oracle, rays[i], 1e30f, h, tol, &reason ) && mismatches++ < 5)
			ADD_FAILURE() << name << " ray " << i << ": " << reason;
	}
	EXPECT_EQ( mismatches, 0u ) << name;
	EXPECT_LT( primDiffs, rays.size() / 1000 + 2 ) << name;
	EXPECT_GT( hits, rays.size() / 4 ) << name;
	// occlusion at distances well away from the hits: exactly the float BVH's answers
	const std::vector<float> occT = tbt::OcclusionDistances( closest, bounds.extent, 31 );
	const std::vector<uint8_t> occ = tbt::TraceOccluded( bvh, rays, occT );
	size_t occDiffs = 0;
	for (size_t i = 0; i < rays.size(); i++) occDiffs += dbl.IsOccluded( ToRayEx( rays[i], occT[i] ) ) != ( occ[i] != 0 );
	EXPECT_EQ( occDiffs, 0u ) << name;
}

INSTANTIATE_TEST_SUITE_P( Scenes, DoubleScene, ::testing::ValuesIn( tbt::SceneNames() ),
	[]( const ::testing::TestParamInfo<std::string>& p ) { return p.param; } );

// 100 x 100 quads of 1 cm, 1e7 from the origin: float spacing there is 1, so in float every quad
// collapses to a point or a line; double resolves them.
TEST( DoubleFarAway, DoubleResolvesWhatFloatCannot )
{
	const double O = 1e7, s = 0.01;
	std::vector<bvhdbl3> v;
	for (int j = 0; j < 100; j++) for (int i = 0; i < 100; i++)
	{
		const double x = O + i * s, y = O - j * s;
		const bvhdbl3 a( x, y, O ), b( x + s, y, O ), c( x + s, y + s, O ), d( x, y + s, O );
		v.push_back( a ), v.push_back( b ), v.push_back( c ), v.push_back( a ), v.push_back( c ), v.push_back( d );
	}
	std::vector<bvhvec4> f;
	for (const bvhdbl3& p : v) f.push_back( bvhvec4( (float)p.x, (float)p.y, (float)p.z, 0 ) );
	const uint32_t n = (uint32_t)( v.size() / 3 );
	BVH_Double dbl;
	ASSERT_TRUE( dbl.Build( v.data(), n ) );
	std::string why;
	ASSERT_TRUE( dbl.Validate( &why ) ) << why;
	BVH flt;
	flt.Build( f.data(), n );
	int dblRight = 0, fltRight = 0, total = 0;
	for (int j = 0; j < 100; j++) for (int i = 0; i < 100; i++)
	{
		// a point in the upper-left triangle (a, c, d) of quad (i, j), 5 units in front
		const double x = O + ( i + 0.3 ) * s, y = O - j * s + 0.6 * s;
		const uint32_t expect = (uint32_t)( ( j * 100 + i ) * 2 + 1 );
		RayEx r( bvhdbl3( x, y, O - 5 ), bvhdbl3( 0, 0, 1 ) );
		dbl.Intersect( r );
		dblRight += r.hit.prim == expect && std::fabs( r.hit.t - 5 ) < 1e-9;
		EXPECT_FALSE( dbl.IsOccluded( RayEx( bvhdbl3( x, y, O - 5 ), bvhdbl3( 0, 0, 1 ), 4.999999 ) ) );
		EXPECT_TRUE( dbl.IsOccluded( RayEx( bvhdbl3( x, y, O - 5 ), bvhdbl3( 0, 0, 1 ), 5.000001 ) ) );
		Ray fr( bvhvec3( (float)x, (float)y, (float)( O - 5 ) ), bvhvec3( 0, 0, 1 ) );
		flt.Intersect( fr );
		fltRight += fr.hit.t < 1e30f && fr.hit.prim == expect;
		total++;
	}
	EXPECT_EQ( dblRight, total ) << "double precision must find every quad";
	EXPECT_LT( fltRight, total / 10 ) << "float was expected to fail here (else the test shows nothing)";
	RecordProperty( "double_correct", dblRight );
	RecordProperty( "float_correct", fltRight );
}

// Spheres of radius 1e-4, 1e-3 apart, near (1e7, 1e7, 1e7), intersected in double.
const double kFar = 1e7, kR = 1e-4, kGap = 1e-3;
bvhdbl3 Centre( unsigned i ) { return bvhdbl3( kFar + ( i % 20 ) * kGap, kFar + ( ( i / 20 ) % 20 ) * kGap, kFar + ( i / 400 ) * kGap ); }
void FarBox( const unsigned i, bvhdbl3& bmin, bvhdbl3& bmax )
{
	const bvhdbl3 c = Centre( i );
	bmin = bvhdbl3( c.x - kR, c.y - kR, c.z - kR ), bmax = bvhdbl3( c.x + kR, c.y + kR, c.z + kR );
}
bool FarHit( const RayEx& ray, unsigned i, double& t )
{
	const bvhdbl3 c = Centre( i ), oc( ray.O.x - c.x, ray.O.y - c.y, ray.O.z - c.z );
	const double b = oc.x * ray.D.x + oc.y * ray.D.y + oc.z * ray.D.z, cc = oc.x * oc.x + oc.y * oc.y + oc.z * oc.z - kR * kR, d = b * b - cc;
	if (d < 0) return false;
	t = -b - std::sqrt( d );
	return t > 0 && t < ray.hit.t;
}
bool FarIntersect( RayEx& ray, const unsigned i )
{
	double t;
	if (!FarHit( ray, i, t )) return false;
	ray.hit.t = t, ray.hit.prim = i;
	return true;
}
bool FarOccluded( const RayEx& ray, const unsigned i )
{
	double t;
	return FarHit( ray, i, t );
}

TEST( DoubleCustom, FarAwaySpheresMatchBruteForce )
{
	const unsigned n = 20 * 20 * 5;
	BVH_Double dbl;
	ASSERT_TRUE( dbl.Build( FarBox, n ) );
	std::string why;
	ASSERT_TRUE( dbl.Validate( &why ) ) << why;
	dbl.customIntersect = FarIntersect, dbl.customIsOccluded = FarOccluded;
	int hits = 0;
	for (int k = 0; k < 2000; k++)
	{
		const double a = ( k % 47 ) / 47.0, b = ( k / 47 ) / 43.0;
		const bvhdbl3 o( kFar - 0.01, kFar + a * 20 * kGap, kFar + b * 5 * kGap );
		const bvhdbl3 c = Centre( (unsigned)( k * 7 ) % n );  // every other ray aims at a sphere
		const bvhdbl3 d = k % 2 ? bvhdbl3( 1, 0.01 * ( a - 0.5 ), 0.01 * ( b - 0.5 ) ) : bvhdbl3( c.x - o.x, c.y - o.y, c.z - o.z );
		RayEx r( o, d ), brute( o, d );
		dbl.Intersect( r );
		double best = 1e300;
		unsigned bestPrim = ~0u;
		for (unsigned i = 0; i < n; i++) { double t; brute.hit.t = best; if (FarHit( brute, i, t )) best = t, bestPrim = i; }
		if (bestPrim == ~0u) { EXPECT_EQ( r.hit.t, 1e300 ) << k; continue; }
		hits++;
		EXPECT_EQ( r.hit.prim, bestPrim ) << k;
		EXPECT_EQ( r.hit.t, best ) << k;
		EXPECT_TRUE( dbl.IsOccluded( RayEx( o, d, best * 1.0001 ) ) ) << k;
		EXPECT_FALSE( dbl.IsOccluded( RayEx( o, d, best * 0.9999 ) ) ) << k;
	}
	EXPECT_GT( hits, 900 );
	// without the callbacks every ray misses
	BVH_Double bare;
	bare.Build( FarBox, n );
	RayEx r( bvhdbl3( kFar - 0.01, kFar, kFar ), bvhdbl3( 1, 0, 0 ) );
	EXPECT_EQ( bare.Intersect( r ), 0 );
	EXPECT_FALSE( bare.IsOccluded( r ) );
}

TEST( DoubleOddInput, EmptyNaNAndAxisParallel )
{
	BVH_Double empty;
	EXPECT_TRUE( empty.Build( (const bvhdbl3*)nullptr, 0 ) );
	RayEx r( bvhdbl3( 0, 0, -1 ), bvhdbl3( 0, 0, 1 ) );
	EXPECT_EQ( empty.Intersect( r ), 0 );
	EXPECT_FALSE( empty.IsOccluded( r ) );
	BVH_Double never;
	EXPECT_EQ( never.Intersect( r ), 0 );

	const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
	const bvhdbl3 tris[9] = { bvhdbl3( nan, 0, 0 ), bvhdbl3( 1, 0, 0 ), bvhdbl3( 0, 1, 0 ),
		bvhdbl3( -1, -1, 0 ), bvhdbl3( 1, -1, 0 ), bvhdbl3( 0, 1, 0 ), bvhdbl3( 0, 0, inf ), bvhdbl3( 1, 0, 0 ), bvhdbl3( 0, 1, 0 ) };
	BVH_Double d;
	ASSERT_TRUE( d.Build( tris, 3 ) );
	EXPECT_EQ( d.idxCount, 1u );
	std::string why;
	EXPECT_TRUE( d.Validate( &why ) ) << why;
	RayEx a( bvhdbl3( 0, 0, -1 ), bvhdbl3( 0, 0, 1 ) );
	d.Intersect( a );
	EXPECT_EQ( a.hit.prim, 1u );
	EXPECT_DOUBLE_EQ( a.hit.t, 1.0 );
	RayEx bad[3] = { RayEx( bvhdbl3( nan, 0, -1 ), bvhdbl3( 0, 0, 1 ) ), RayEx( bvhdbl3( 0, 0, -1 ), bvhdbl3( 0, 0, 0 ) ),
		RayEx( bvhdbl3( 0, 0, -1 ), bvhdbl3( nan, 0, 1 ) ) };
	for (RayEx& b : bad)
	{
		EXPECT_EQ( d.Intersect( b ), 0 );
		EXPECT_EQ( b.hit.t, 1e300 );
		EXPECT_FALSE( d.IsOccluded( b ) );
	}

	// axis-parallel rays along the faces and edges of a grid cube: the float BVH's answers (exact
	// coordinates, so both precisions see the same geometry), checked in double where they differ
	const tbt::Shape cube = tbt::GridCube( 8 );
	const std::vector<float> flat = cube.Flat4();
	const std::vector<bvhdbl3> dv = ToDouble( flat.data(), flat.size() / 4 );
	BVH_Double dc;
	ASSERT_TRUE( dc.Build( dv.data(), cube.TriCount() ) );
	const tbt::TriangleOracle oracle( flat.data(), cube.TriCount() );
	const tbt::Tolerance tol = tbt::ToleranceFor( tbt::BoundsOf( flat.data(), cube.TriCount() ) );
	const float dirs[6][3] = { { 1, 0, 0 }, { -1, 0, 0 }, { 0, 1, 0 }, { 0, -1, 0 }, { 0, 0, 1 }, { 0, 0, -1 } };
	int hits = 0;
	for (int k = 0; k < 6; k++) for (int i = 0; i <= 16; i++) for (int j = 0; j <= 16; j++)
	{
		const int axis = dirs[k][0] != 0 ? 0 : dirs[k][1] != 0 ? 1 : 2;
		float o[3];
		o[axis] = -2.0f * ( dirs[k][0] + dirs[k][1] + dirs[k][2] ) + 0.5f, o[( axis + 1 ) % 3] = i / 16.0f, o[( axis + 2 ) % 3] = j / 16.0f;
		const tbt::ORay ray = tbt::MakeORay( o[0], o[1], o[2], dirs[k][0], dirs[k][1], dirs[k][2], false );
		RayEx re = ToRayEx( ray );
		dc.Intersect( re );
		tbt::LibHit h;
		h.hit = re.hit.t < 1e300, h.t = (float)re.hit.t, h.u = (float)re.hit.u, h.v = (float)re.hit.v, h.prim = (uint32_t)re.hit.prim;
		hits += h.hit;
		std::string reason;
		EXPECT_TRUE( tbt::CheckOneExact( oracle, ray, 1e30f, h, tol, &reason ) ) << reason;
	}
	EXPECT_GT( hits, 6 * 17 * 17 / 2 );  // rays along faces and edges still hit: watertight
}

} // namespace
