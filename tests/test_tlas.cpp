// test_tlas.cpp - TLAS / BLAS instancing ([tlas]): hits through a TLAS against the brute-force oracle
// over one flattened list of all transformed triangles (random transforms with scale, rotation and
// mirroring), per BLAS layout, masks, 1 / 2 / 10k instances, empty BLASes, singular transforms,
// custom geometry under a TLAS, the TLAS's test of BLAS root bounds against each BLAS's own hits,
// and BVH::IntersectSphere against a brute-force distance.
#include <algorithm>
#include <cmath>
#include <cstring>

#include "hits.h"
#include "shapes.h"
#include "spheres.h"
#include "test_common.h"

using namespace tinybvh;

namespace
{

// A random affine transform: rotation (random axis and angle), scale per axis in [0.3, 2] (one
// axis mirrored with probability 1/2), translation in [-spread, spread]^3.
bvhmat4 RandomTransform( tbt::Rng& rng, float spread )
{
	float axis[3];
	tbt::RandomUnit( rng, axis );
	const double a = rng.Range( 0, 6.2831853f ), c = std::cos( a ), s = std::sin( a ), C = 1 - c;
	const double x = axis[0], y = axis[1], z = axis[2];
	const double R[9] = { c + x * x * C, x * y * C - z * s, x * z * C + y * s, y * x * C + z * s, c + y * y * C, y * z * C - x * s,
		z * x * C - y * s, z * y * C + x * s, c + z * z * C };
	double S[3] = { rng.Range( 0.3f, 2 ), rng.Range( 0.3f, 2 ), rng.Range( 0.3f, 2 ) };
	if (rng.Uniform() < 0.5f) S[rng.Below( 3 )] *= -1;  // mirror
	bvhmat4 m;
	for (int r = 0; r < 3; r++)
	{
		for (int k = 0; k < 3; k++) m[r * 4 + k] = (float)( R[r * 3 + k] * S[k] );
		m[r * 4 + 3] = rng.Range( -spread, spread );
	}
	return m;
}

// World-space triangles of one instance (transform applied in double, then rounded).
void AppendTransformed( const std::vector<bvhvec4>& tris, const bvhmat4& m, std::vector<float>& out )
{
	for (const bvhvec4& v : tris)
	{
		for (int r = 0; r < 3; r++)
			out.push_back( (float)( (double)m[r * 4] * v.x + (double)m[r * 4 + 1] * v.y + (double)m[r * 4 + 2] * v.z + m[r * 4 + 3] ) );
		out.push_back( 0 );
	}
}

// The ray counts below are already small; TINYBVH_TEST_RAYS (the sanitizer run) may only lower them.
uint32_t RayCount( uint32_t n ) { return std::min( tbt::TestRayCount( n ), n ); }

uint32_t InstOf( const Ray& ray ) { return tbx::HitInstance( ray.hit ); }
uint32_t PrimOf( const Ray& ray ) { return tbx::HitPrimitive( ray.hit ); }

// Random rays through the world box of the instances (origins in a box 1.5x as large).
std::vector<tbt::ORay> WorldRays( const std::vector<float>& flat, size_t count, uint64_t seed )
{
	const tbt::SceneBounds b = tbt::BoundsOf( flat.data(), flat.size() / 12 );
	return tbt::MakeSceneRays( flat.data(), flat.size() / 12, b, count, seed );
}

struct Scene
{
	std::vector<BLASInstance> inst;
	std::vector<float> flat;           // transformed triangles of the instances that are traced
	std::vector<uint32_t> flatInst, flatPrim;
};

// Traces every ray through the TLAS and compares with the oracle over scene.flat: the same hit or
// miss, t within tolerance, and (where t agrees) the same instance and primitive, except on the
// few rays that graze an edge (rounding of the transforms differs between the two): at most 0.2%.
void CompareWithFlattened( const BVH& tlas, const Scene& scene, const std::vector<tbt::ORay>& rays, uint32_t rayMask = 0xFFFF )
{
	const size_t n = scene.flat.size() / 12;
	tbt::TriangleOracle oracle( scene.flat.data(), n );
	std::vector<tbt::OHit> expected( rays.size() );
	oracle.Closest( rays.data(), rays.size(), 1e30f, expected.data() );
	const tbt::SceneBounds b = tbt::BoundsOf( scene.flat.data(), n );
	const double tol = 1e-4 * b.extent;
	size_t bad = 0, hits = 0, occBad = 0;
	std::string first;
	for (size_t i = 0; i < rays.size(); i++)
	{
		Ray ray = tbt::ToRay( rays[i] );
		ray.mask = rayMask;
		tlas.Intersect( ray );
		const bool libHit = ray.hit.t < 1e30f, oHit = expected[i].prim != tbt::kMiss;
		bool ok = libHit == oHit;
		if (ok && libHit)
		{
			hits++;
			ok = std::fabs( ray.hit.t - expected[i].t ) <= tol;
			const uint32_t p = expected[i].prim;
			if (ok && ( InstOf( ray ) != scene.flatInst[p] || PrimOf( ray ) != scene.flatPrim[p] ))
				ok = std::fabs( ray.hit.t - expected[i].t ) <= 1e-6 * b.extent;  // coincident surfaces
		}
		if (!ok)
		{
			if (bad++ == 0)
				first = "ray " + std::to_string( i ) + ": lib t " + std::to_string( ray.hit.t ) + " oracle t " +
					std::to_string( expected[i].t ) + " (oracle prim " + std::to_string( expected[i].prim ) + ")";
		}
		// any hit: occluded before the closest hit distance * 1.01, not occluded before * 0.99
		if (oHit)
		{
			Ray a = tbt::ToRay( rays[i], expected[i].t * 1.01f + (float)tol ), c = tbt::ToRay( rays[i], expected[i].t * 0.99f - (float)tol );
			a.mask = c.mask = rayMask;
			if (!tlas.IsOccluded( a ) || tlas.IsOccluded( c )) occBad++;
		}
		else
		{
			Ray a = tbt::ToRay( rays[i] );
			a.mask = rayMask;
			if (tlas.IsOccluded( a )) occBad++;
		}
	}
	EXPECT_GT( hits, rays.size() / 20 ) << "too few hits for a meaningful test";
	EXPECT_LE( bad, rays.size() / 500 ) << bad << " of " << rays.size() << " rays differ; first: " << first;
	EXPECT_LE( occBad, rays.size() / 500 ) << occBad << " occlusion answers differ";
}

// n instances of the BLASes in list (instance i uses blas i % list.size(), triangles tris[...]).
Scene MakeScene( uint32_t n, const std::vector<const std::vector<bvhvec4>*>& tris, uint64_t seed, float spread )
{
	Scene s;
	tbt::Rng rng( seed );
	for (uint32_t i = 0; i < n; i++)
	{
		BLASInstance bi( i % (uint32_t)tris.size() );
		bi.transform = RandomTransform( rng, spread );
		s.inst.push_back( bi );
		const std::vector<bvhvec4>& t = *tris[bi.blasIdx];
		AppendTransformed( t, bi.transform, s.flat );
		for (uint32_t p = 0; p < t.size() / 3; p++) s.flatInst.push_back( i ), s.flatPrim.push_back( p );
	}
	return s;
}

// The instances i of all (one mesh of triCount triangles each) for which keep( i ) holds: the
// oracle's scene when a mask leaves the others out.
template <class F> Scene SubScene( const Scene& all, uint32_t triCount, F&& keep )
{
	Scene sub;
	const size_t perInst = (size_t)triCount * 12;
	for (uint32_t i = 0; i < (uint32_t)all.inst.size(); i++) if (keep( i ))
	{
		sub.flat.insert( sub.flat.end(), all.flat.begin() + i * perInst, all.flat.begin() + ( i + 1 ) * perInst );
		for (uint32_t p = 0; p < triCount; p++) sub.flatInst.push_back( i ), sub.flatPrim.push_back( p );
	}
	return sub;
}

// One BVH over tris as the only BLAS and n random instances of it (MakeScene); the TLAS is left to
// the test, which may edit the instances first.
struct OneBLAS
{
	BVH blas;
	BVHBase* list[1] = { &blas };
	Scene scene;
	OneBLAS( const std::vector<bvhvec4>& tris, uint32_t n, uint64_t seed, float spread ) : scene( MakeScene( n, { &tris }, seed, spread ) )
	{
		blas.Build( tris.data(), (uint32_t)tris.size() / 3 );
	}
	OneBLAS( const OneBLAS& ) = delete;  // list points at this blas
};

std::vector<bvhvec4> ToVec4( const std::vector<float>& f )
{
	std::vector<bvhvec4> v( f.size() / 4 );
	memcpy( v.data(), f.data(), f.size() * sizeof( float ) );
	return v;
}

// The unit cube around the origin, 12 triangles: the BLAS of the many-instance tests.
std::vector<bvhvec4> CenteredCube()
{
	tbt::Shape cube = tbt::GridCube( 1 );
	cube.Transform( 1, -0.5f, -0.5f, -0.5f );
	return ToVec4( cube.Flat4() );
}

} // namespace

TEST( TLAS, MatchesFlattenedBVH )
{
	TBT_LOAD_SCENE( bunny, "bunny_lowres" );
	TBT_LOAD_SCENE( teapot, "teapot" );
	BVH b0, b1;
	b0.Build( bunny.tris.data(), bunny.triCount );
	b1.BuildHQ( teapot.tris.data(), teapot.triCount );
	BVHBase* list[2] = { &b0, &b1 };
	for (uint32_t n : { 1u, 2u, 17u })
	{
		SCOPED_TRACE( "instances " + std::to_string( n ) );
		Scene s = MakeScene( n, { &bunny.tris, &teapot.tris }, 100 + n, 0.5f * n );
		BVH tlas;
		tlas.Build( s.inst.data(), n, list, 2 );
		EXPECT_STREQ( tlas.LastError(), "" );
		EXPECT_TRUE( tlas.isTLAS() );
		EXPECT_FALSE( tlas.Refit() ) << "a TLAS is rebuilt, not refitted";
		CompareWithFlattened( tlas, s, WorldRays( s.flat, RayCount( 8000 ), n ) );
	}
}

// The TLAS traverses a second copy of its nodes (pairs, [tlas]) that every change of the nodes must
// remake: copies, moves, repacks, leaf operations and Optimize keep the oracle's hits.
TEST( TLAS, CopiesAndNodeChangesKeepHits )
{
	TBT_LOAD_SCENE( bunny, "bunny_lowres" );
	OneBLAS one( bunny.tris, 40, 71, 6 );
	const std::vector<tbt::ORay> rays = WorldRays( one.scene.flat, RayCount( 6000 ), 72 );
	BVH tlas;
	tlas.Build( one.scene.inst.data(), 40, one.list, 1 );
	ASSERT_STREQ( tlas.LastError(), "" );
	{
		SCOPED_TRACE( "built" );
		CompareWithFlattened( tlas, one.scene, rays );
	}
	{
		SCOPED_TRACE( "copy-constructed, then the original rebuilt from fewer instances" );
		BVH copy( tlas );
		BVH other;
		other.Build( one.scene.inst.data(), 3, one.list, 1 );
		copy = other;  // copy-assigned over a TLAS
		copy = tlas;
		CompareWithFlattened( copy, one.scene, rays );
		BVH moved( static_cast<BVH&&>( copy ) );
		CompareWithFlattened( moved, one.scene, rays );
		other = static_cast<BVH&&>( moved );
		CompareWithFlattened( other, one.scene, rays );
	}
	for (int op = 0; op < 3; op++)
	{
		const char* names[3] = { "Compact", "CombineLeafs", "Optimize" };
		SCOPED_TRACE( names[op] );
		BVH t( tlas );
		const bool ok = op == 0 ? t.Compact() : op == 1 ? t.CombineLeafs() : t.Optimize();
		ASSERT_TRUE( ok ) << t.LastError();
		EXPECT_TRUE( t.isTLAS() );
		std::string why;
		EXPECT_TRUE( t.Validate( &why ) ) << why;
		CompareWithFlattened( t, one.scene, rays );
	}
}

TEST( TLAS, EveryBLASLayoutAndInstanceIndex )
{
	TBT_LOAD_SCENE( bunny, "bunny_lowres" );
	TBT_LOAD_SCENE( dragon, "dragon_lowres" );
	BVH bvh;
	BVH_SoA soa;
	BVH4_CPU b4;
	BVH8_CPU b8;
	bvh.Build( bunny.tris.data(), bunny.triCount );
	soa.Build( dragon.tris.data(), dragon.triCount );
	b4.Build( bunny.tris.data(), bunny.triCount );
	b8.Build( dragon.tris.data(), dragon.triCount );
	BVHBase* list[4] = { &bvh, &soa, &b4, &b8 };
	Scene s = MakeScene( 12, { &bunny.tris, &dragon.tris, &bunny.tris, &dragon.tris }, 7, 4 );
	BVH tlas;
	tlas.Build( s.inst.data(), 12, list, 4 );
	EXPECT_STREQ( tlas.LastError(), "" );
	CompareWithFlattened( tlas, s, WorldRays( s.flat, RayCount( 8000 ), 3 ) );
}

TEST( TLAS, TenThousandInstances )
{
	const std::vector<bvhvec4> tris = CenteredCube();
	OneBLAS cubes( tris, 10000, 5, 60 );
	Scene& s = cubes.scene;
	BVH tlas;
	tlas.Build( s.inst.data(), 10000, cubes.list, 1 );
	EXPECT_STREQ( tlas.LastError(), "" );
	EXPECT_TRUE( tbt::ValidBVH( tlas, nullptr, false ) );
	CompareWithFlattened( tlas, s, WorldRays( s.flat, RayCount( 6000 ), 11 ) );
}

// From 1000 instances on, the TLAS build runs on several threads (BuildWork weighs an instance as 20
// triangles); like the triangle builds it gives the same tree for every thread count, also when one
// object is rebuilt with changing counts.
TEST( TLAS, SameTreeForEveryThreadCount )
{
	const std::vector<bvhvec4> tris = CenteredCube();
	OneBLAS cubes( tris, 3000, 21, 40 );
	std::vector<BLASInstance>& inst = cubes.scene.inst;
	BVH reference;
	reference.buildThreads = 1;
	reference.Build( inst.data(), (uint32_t)inst.size(), cubes.list, 1 );
	ASSERT_STREQ( reference.LastError(), "" );
	ASSERT_TRUE( tbt::ValidBVH( reference, nullptr, false ) );
	BVH again;
	for (uint32_t threads : { 2u, 3u, 8u, 0u, 1u, 2u })
	{
		BVH fresh;
		fresh.buildThreads = again.buildThreads = threads;
		fresh.Build( inst.data(), (uint32_t)inst.size(), cubes.list, 1 );
		again.Build( inst.data(), (uint32_t)inst.size(), cubes.list, 1 );
		EXPECT_TRUE( tbt::SameTree( reference, fresh ) ) << "buildThreads " << threads << " vs 1";
		EXPECT_TRUE( tbt::SameTree( reference, again ) ) << "rebuild with buildThreads " << threads;
	}
	CompareWithFlattened( again, cubes.scene, WorldRays( cubes.scene.flat, RayCount( 4000 ), 23 ) );
}

#ifndef NO_CUSTOM_GEOMETRY
// The TLAS build runs BuildAVX's record builder over the instance boxes. Its tree has the cost of
// Build's binned tree over the same boxes (custom geometry at the instance cost InstanceCost: 100
// with c_int = c_trav = 1), within rounding; rejected instances (the first one among them) are left
// out on every thread count.
const BLASInstance* g_boxes = nullptr;
void InstanceBox( const unsigned i, bvhvec3& bmin, bvhvec3& bmax ) { bmin = g_boxes[i].aabbMin, bmax = g_boxes[i].aabbMax; }
TEST( TLAS, RecordBuildMatchesBinnedBuild )
{
	const std::vector<bvhvec4> tris = CenteredCube();
	OneBLAS cubes( tris, 5000, 31, 60 );
	std::vector<BLASInstance>& inst = cubes.scene.inst;
	Scene kept;  // the scene without the rejected instances
	std::vector<uint8_t> inTree( inst.size(), 1 );
	uint32_t rejected = 0;
	for (uint32_t i = 0; i < inst.size(); i++)
	{
		if (i % 61 == 0) { inTree[i] = 0, rejected++; inst[i].transform[4] = inst[i].transform[5] = inst[i].transform[6] = 0; continue; }  // singular (instance 0 too)
		AppendTransformed( tris, inst[i].transform, kept.flat );
		for (uint32_t p = 0; p < tris.size() / 3; p++) kept.flatInst.push_back( i ), kept.flatPrim.push_back( p );
	}
	BVH tlas;
	tlas.buildThreads = 1;
	tlas.Build( inst.data(), (uint32_t)inst.size(), cubes.list, 1 );
	const std::string left = std::to_string( rejected ) + " instance(s) left out (first: 0)";
	EXPECT_NE( std::string( tlas.LastError() ).find( left ), std::string::npos ) << tlas.LastError();
	ASSERT_EQ( tlas.idxCount, 5000u - rejected );
	ASSERT_TRUE( tbt::ValidBVH( tlas, &inTree, false ) );
	BVH binned;
	binned.c_int = 100;  // InstanceCost( 1, 1 )
	g_boxes = inst.data();
	binned.Build( InstanceBox, (uint32_t)inst.size() );
	g_boxes = nullptr;
	binned.c_int = 1;
	ASSERT_EQ( binned.idxCount, tlas.idxCount );
	EXPECT_NEAR( tlas.SAHCost(), binned.SAHCost(), 1e-4 * binned.SAHCost() );
	EXPECT_EQ( tlas.usedNodes, binned.usedNodes );
	for (uint32_t threads : { 2u, 8u })
	{
		BVH other;
		other.buildThreads = threads;
		other.Build( inst.data(), (uint32_t)inst.size(), cubes.list, 1 );
		EXPECT_TRUE( tbt::SameTree( tlas, other ) ) << "buildThreads " << threads << " vs 1";
	}
	CompareWithFlattened( tlas, kept, WorldRays( kept.flat, RayCount( 4000 ), 37 ) );
}
#endif

// The TLAS builders price an instance as a BLAS traversal (InstanceCost), not as one triangle: every
// leaf holds one instance, except instances with the same box, which no split can tell apart. (At the
// triangle cost, a third of the leaves of this scene held two or more.) Float and double TLAS, binned
// and full-sweep builds; the hits still match the flattened scene, and c_int is left as it was.
TEST( TLAS, LeavesHoldOneInstance )
{
	const std::vector<bvhvec4> tris = CenteredCube();
	OneBLAS cubes( tris, 600, 21, 12 );
	Scene& s = cubes.scene;
	s.inst[7].transform = s.inst[3].transform;  // two instances in the same place (coincident surfaces)
	s.flat.clear();
	for (const BLASInstance& in : s.inst) AppendTransformed( tris, in.transform, s.flat );
	auto sameBox = [&]( uint64_t a, uint64_t b ) {
		const BLASInstance &x = s.inst[a], &y = s.inst[b];
		EXPECT_TRUE( x.aabbMin.x == y.aabbMin.x && x.aabbMin.y == y.aabbMin.y && x.aabbMin.z == y.aabbMin.z &&
			x.aabbMax.x == y.aabbMax.x && x.aabbMax.y == y.aabbMax.y && x.aabbMax.z == y.aabbMax.z ) << "instances " << a << " and " << b << " share a leaf";
	};
	for (const bool sweep : { false, true })
	{
		SCOPED_TRACE( sweep ? "full sweep" : "binned" );
		BVH tlas;
		tlas.useFullSweep = sweep;
		tlas.Build( s.inst.data(), 600, cubes.list, 1 );
		EXPECT_STREQ( tlas.LastError(), "" );
		EXPECT_EQ( tlas.c_int, 1.0f );
		uint64_t leaves = 0, shared = 0;
		tbt::CountLeafSharing( tlas, leaves, shared, sameBox );
		EXPECT_EQ( leaves + shared, 600u );
		EXPECT_LE( shared, 1u );  // at most instances 3 and 7 together
		if (!sweep) { EXPECT_EQ( shared, 1u ); }  // the bins cannot part equal centroids (a sweep may)
		CompareWithFlattened( tlas, s, WorldRays( s.flat, RayCount( 4000 ), 5 ) );
		// Rays at the coincident pair, with each of the two masked out in turn: the other one must
		// still be hit, so a leaf that holds both is searched past its first instance.
		const bvhvec3 c = ( s.inst[3].aabbMin + s.inst[3].aabbMax ) * 0.5f;
		const tbt::SceneBounds b = tbt::BoundsOf( s.flat.data(), s.flat.size() / 12 );
		tbt::Rng rng( 17 );
		std::vector<tbt::ORay> atPair;
		for (int k = 0; k < 400; k++)
		{
			float o[3];
			for (int a = 0; a < 3; a++) o[a] = rng.Range( (float)b.bmin[a], (float)b.bmax[a] );
			atPair.push_back( tbt::MakeORay( o[0], o[1], o[2], c.x - o[0], c.y - o[1], c.z - o[2] ) );
		}
		for (const uint32_t hidden : { 3u, 7u })
		{
			SCOPED_TRACE( "instance " + std::to_string( hidden ) + " masked out" );
			const Scene sub = SubScene( s, (uint32_t)tris.size() / 3, [&]( uint32_t i ) { return i != hidden; } );
			s.inst[hidden].mask = 2;
			CompareWithFlattened( tlas, sub, atPair, 1 );
			s.inst[hidden].mask = BLASInstance().mask;
		}
	}
#ifndef NO_DOUBLE_PRECISION_SUPPORT
	std::vector<bvhdbl3> dv( tris.size() );
	for (size_t i = 0; i < dv.size(); i++) dv[i] = bvhdbl3( tris[i].x, tris[i].y, tris[i].z );
	BVH_Double blasD;
	ASSERT_TRUE( blasD.Build( dv.data(), (uint32_t)tris.size() / 3 ) );
	BVH_Double* listD[1] = { &blasD };
	std::vector<BLASInstanceEx> instD( 600 );
	for (uint32_t i = 0; i < 600; i++) for (int k = 0; k < 16; k++) instD[i].transform[k] = s.inst[i].transform[k];
	BVH_Double tlasD;
	ASSERT_TRUE( tlasD.Build( instD.data(), 600, listD, 1 ) );
	uint64_t leavesD = 0, sharedD = 0;
	tbt::CountLeafSharing( tlasD, leavesD, sharedD, sameBox );  // the same instances and boxes as the float scene
	EXPECT_EQ( leavesD + sharedD, 600u );
	EXPECT_LE( sharedD, 1u );
	EXPECT_EQ( tlasD.c_int, 1.0f );
#endif
}

// The TLAS tests a BLAS's root bounds in object space before it traces the BLAS: that test must
// never drop a hit the BLAS would find. Surfaces on the bounds themselves (a cube's faces, a flat
// quad whose box has no height), rays along the axes (0 * inf slab distances) and rays that start
// on those planes, under transforms that are exact in float (quarter turns, power-of-two scales,
// a mirror, integer offsets): the object-space ray is then the one this test computes, and the
// TLAS hit must be bit for bit the BLAS's own, in every CPU layout.
template <class Layout> void ExpectBLASHitsThroughTLAS( const std::vector<bvhvec4>& tris, const char* name )
{
	SCOPED_TRACE( name );
	Layout blas;
	blas.Build( tris.data(), (uint32_t)tris.size() / 3 );
	BVHBase* list[1] = { &blas };
	const float turns[2][16] = { { 0, 0, 2, 3, 0, 1, 0, -2, -0.5f, 0, 0, 5, 0, 0, 0, 1 },   // quarter turn about y, scaled
		{ -1, 0, 0, -4, 0, 0, 0.5f, 1, 0, 2, 0, 0, 0, 0, 0, 1 } };                        // mirror, y and z swapped
	for (const float* m : turns)
	{
		std::vector<BLASInstance> inst( 1 );
		for (int k = 0; k < 16; k++) inst[0].transform[k] = m[k];
		BVH tlas;
		tlas.Build( inst.data(), 1, list, 1 );
		ASSERT_STREQ( tlas.LastError(), "" );
		const bvhvec3 lo = inst[0].aabbMin, hi = inst[0].aabbMax;
		tbt::Rng rng( 17 );
		size_t hits = 0;
		for (int i = 0; i < 3000; i++)
		{
			// a point on a triangle (now and then on an edge), in world space, and an origin that is
			// on the lattice of the world box's quarter planes (faces included) or straight along an axis
			const uint32_t tri = rng.Below( (uint32_t)tris.size() / 3 );
			float u = rng.Uniform(), v = rng.Uniform() * ( 1 - u );
			if (i % 5 == 0) v = 1 - u;
			const bvhvec3 p = tinybvh_transform_point( bvhvec3( tris[tri * 3] ) * ( 1 - u - v ) + bvhvec3( tris[tri * 3 + 1] ) * u +
				bvhvec3( tris[tri * 3 + 2] ) * v, inst[0].transform );
			bvhvec3 o;
			for (int a = 0; a < 3; a++) o[a] = lo[a] + ( hi[a] - lo[a] ) * 0.25f * (float)( (int)rng.Below( 9 ) - 2 );
			if (i % 2) o[rng.Below( 3 )] += rng.Below( 2 ) ? 1.5f : -1.5f;  // off the planes (the quad's box is one)
			if (i % 3 == 0)  // along an axis, from beyond the box or from one of its planes
			{
				const int a = (int)rng.Below( 3 );
				o = p, o[a] = rng.Below( 2 ) ? hi[a] + 1 : rng.Below( 2 ) ? lo[a] : lo[a] - 1;
			}
			bvhvec3 d = p - o;
			if (!( tinybvh_length( d ) > 0 )) d = bvhvec3( 0, -1, 0 );
			Ray world( o, d );
			Ray object = world;
			object.O = tinybvh_transform_point( world.O, inst[0].invTransform ), object.D = tinybvh_transform_vector( world.D, inst[0].invTransform );
			object.rD = bvhvec3( 1.0f / object.D.x, 1.0f / object.D.y, 1.0f / object.D.z );
			const bool occluded = blas.IsOccluded( object );
			blas.Intersect( object );
			EXPECT_EQ( tlas.IsOccluded( world ), occluded ) << "ray " << i;
			tlas.Intersect( world );
			EXPECT_EQ( world.hit.t, object.hit.t ) << "ray " << i;
			if (!( object.hit.t < 1e30f )) continue;
			hits++;
			EXPECT_EQ( PrimOf( world ), object.hit.prim ) << "ray " << i;
		}
		EXPECT_GT( hits, 400u ) << "too few hits for a meaningful test";
	}
}

TEST( TLAS, RootBoundsTestKeepsEveryBLASHit )
{
	const std::vector<bvhvec4> cube = CenteredCube();
	const std::vector<bvhvec4> quad = { bvhvec4( -1, 0, -1, 0 ), bvhvec4( 1, 0, -1, 0 ), bvhvec4( 1, 0, 1, 0 ),
		bvhvec4( -1, 0, -1, 0 ), bvhvec4( 1, 0, 1, 0 ), bvhvec4( -1, 0, 1, 0 ) };  // flat: a box without height
	for (const auto* tris : { &cube, &quad })
	{
		ExpectBLASHitsThroughTLAS<BVH>( *tris, "BVH" );
		ExpectBLASHitsThroughTLAS<BVH_SoA>( *tris, "BVH_SoA" );
		ExpectBLASHitsThroughTLAS<BVH4_CPU>( *tris, "BVH4_CPU" );
		ExpectBLASHitsThroughTLAS<BVH8_CPU>( *tris, "BVH8_CPU" );
	}
}

TEST( TLAS, Masks )
{
	TBT_LOAD_SCENE( bunny, "bunny_lowres" );
	OneBLAS bunnies( bunny.tris, 16, 21, 4 );
	Scene& all = bunnies.scene;
	for (uint32_t i = 0; i < 16; i++) all.inst[i].mask = ( i & 1 ) ? 0x2u : 0x1u;
	BVH tlas;
	tlas.Build( all.inst.data(), 16, bunnies.list, 1 );
	for (uint32_t rayMask : { 1u, 2u })
	{
		SCOPED_TRACE( "ray mask " + std::to_string( rayMask ) );
		const Scene sub = SubScene( all, bunny.triCount, [&]( uint32_t i ) { return ( all.inst[i].mask & rayMask ) != 0; } );
		CompareWithFlattened( tlas, sub, WorldRays( all.flat, RayCount( 6000 ), rayMask ), rayMask );
	}
	// A ray whose mask matches no instance misses everything.
	const std::vector<tbt::ORay> rays = WorldRays( all.flat, 2000, 9 );
	for (const tbt::ORay& r : rays)
	{
		Ray ray = tbt::ToRay( r );
		ray.mask = 0x4;
		tlas.Intersect( ray );
		ASSERT_EQ( ray.hit.t, 1e30f );
		ASSERT_FALSE( tlas.IsOccluded( ray ) );
	}
}

TEST( TLAS, EmptyBLASAndEmptyTLAS )
{
	TBT_LOAD_SCENE( bunny, "bunny_lowres" );
	BVH blas, empty;
	blas.Build( bunny.tris.data(), bunny.triCount );
	empty.Build( bunny.tris.data(), 0 );
	BVHBase* list[2] = { &blas, &empty };
	Scene s = MakeScene( 2, { &bunny.tris }, 3, 1 );
	s.inst.push_back( BLASInstance( 1 ) );  // the empty BLAS, identity
	BVH tlas;
	tlas.Build( s.inst.data(), 3, list, 2 );
	EXPECT_STREQ( tlas.LastError(), "" ) << "an empty BLAS is legal: it is just never hit";
	CompareWithFlattened( tlas, s, WorldRays( s.flat, RayCount( 10000 ), 4 ) );
	// no instances at all: every ray misses
	BVH none;
	none.Build( s.inst.data(), 0, list, 2 );
	Ray ray( bvhvec3( 0, 0, -5 ), bvhvec3( 0, 0, 1 ) );
	none.Intersect( ray );
	EXPECT_EQ( ray.hit.t, 1e30f );
	EXPECT_FALSE( none.IsOccluded( ray ) );
	// a TLAS rebuilt as a plain BVH is a plain BVH again
	none.Build( bunny.tris.data(), bunny.triCount );
	EXPECT_FALSE( none.isTLAS() );
}

TEST( TLAS, SingularAndBadInstancesRejected )
{
	TBT_LOAD_SCENE( bunny, "bunny_lowres" );
	OneBLAS bunnies( bunny.tris, 2, 8, 1 );
	BVH& blas = bunnies.blas;
	Scene& s = bunnies.scene;
	BLASInstance flat( 0 ), nan( 0 ), badIdx( 5 ), projective( 0 );
	flat.transform[10] = 0;  // z scale 0: singular
	nan.transform[3] = std::nanf( "" );
	projective.transform[14] = 0.5f;
	for (BLASInstance* b : { &flat, &nan, &badIdx, &projective }) s.inst.push_back( *b );
	EXPECT_FALSE( flat.Update( &blas ) );
	EXPECT_FALSE( nan.Update( &blas ) );
	EXPECT_FALSE( projective.Update( &blas ) );
	EXPECT_FALSE( badIdx.Update( nullptr ) );
	BVH tlas;
	tlas.Build( s.inst.data(), (uint32_t)s.inst.size(), bunnies.list, 1 );
	EXPECT_NE( std::string( tlas.LastError() ).find( "4 instance(s) left out (first: 2)" ), std::string::npos ) << tlas.LastError();
	CompareWithFlattened( tlas, s, WorldRays( s.flat, RayCount( 10000 ), 5 ) );  // only the two good ones
	// a NaN or an infinity in any cell, and an inverse beyond float's range (scale 1e-39: not singular
	// against its own scale, but 1 / 1e-39 overflows a float), are rejected
	for (int cell = 0; cell < 16; cell++) for (const float bad : { std::nanf( "" ), INFINITY, -INFINITY })
	{
		BLASInstance b( 0 );
		b.transform[cell] = bad;
		EXPECT_FALSE( b.Update( &blas ) ) << "cell " << cell << " = " << bad;
	}
	BLASInstance tiny( 0 );
	tiny.transform[0] = tiny.transform[5] = tiny.transform[10] = 1e-39f;
	EXPECT_FALSE( tiny.Update( &blas ) );
	tiny.transform[0] = tiny.transform[5] = tiny.transform[10] = 1e-30f;  // 1e30 fits
	EXPECT_TRUE( tiny.Update( &blas ) );
	// Update's inverse really inverts
	BLASInstance ok( 0 );
	tbt::Rng rng( 1 );
	ok.transform = RandomTransform( rng, 10 );
	ASSERT_TRUE( ok.Update( &blas ) );
	for (int r = 0; r < 4; r++) for (int c = 0; c < 4; c++)
	{
		double sum = 0;
		for (int k = 0; k < 4; k++) sum += (double)ok.transform[r * 4 + k] * ok.invTransform[k * 4 + c];
		EXPECT_NEAR( sum, r == c ? 1.0 : 0.0, 1e-5 );
	}
}

#ifndef NO_CUSTOM_GEOMETRY
TEST( TLAS, CustomGeometryMixedWithTriangles )
{
	TBT_LOAD_SCENE( bunny, "bunny_lowres" );
	tbt::Rng rng( 4 );
	std::vector<bvhvec4>& sphereList = tbx::Spheres();
	sphereList.clear();
	for (int i = 0; i < 50; i++) sphereList.push_back( bvhvec4( rng.Range( -2, 2 ), rng.Range( -2, 2 ), rng.Range( -2, 2 ), rng.Range( 0.05f, 0.3f ) ) );
	BVH spheres, tris;
	tbx::BuildSpheres( spheres );
	tris.Build( bunny.tris.data(), bunny.triCount );
	BVHBase* list[2] = { &tris, &spheres };
	BLASInstance inst[3] = { BLASInstance( 0 ), BLASInstance( 1 ), BLASInstance( 1 ) };
	inst[1].transform[3] = 5;                                  // translated
	inst[2].transform[0] = inst[2].transform[5] = inst[2].transform[10] = 2, inst[2].transform[7] = -6;  // scaled by 2
	BVH tlas;
	tlas.Build( inst, 3, list, 2 );
	ASSERT_STREQ( tlas.LastError(), "" );
	// Brute force: every sphere of both instances in world space, and the bunny.
	tbt::TriangleOracle oracle( &bunny.tris[0].x, bunny.triCount );
	size_t sphereHits = 0, bad = 0;
	const int N = 4000;
	for (int k = 0; k < N; k++)
	{
		const bvhvec3 O( rng.Range( -4, 9 ), rng.Range( -10, 4 ), -12 ), T( rng.Range( -4, 9 ), rng.Range( -10, 4 ), 0 );
		Ray ray( O, T - O );
		float best = 1e30f;
		uint32_t bestInst = ~0u, bestPrim = 0;
		for (uint32_t j = 1; j < 3; j++) for (uint32_t i = 0; i < sphereList.size(); i++)
		{
			const float sc = inst[j].transform[0];
			const bvhvec4 s = sphereList[i], world( s.x * sc + inst[j].transform[3], s.y * sc + inst[j].transform[7], s.z * sc, s.w * sc );
			Ray w = ray;
			w.hit.t = best;
			float t;
			if (tbx::SphereHit( world, w, t )) best = t, bestInst = j, bestPrim = i;
		}
		tbt::ORay o = tbt::MakeORay( O.x, O.y, O.z, ray.D.x, ray.D.y, ray.D.z, false );
		tbt::OHit th;
		oracle.Closest( &o, 1, 1e30f, &th, 1 );
		if (th.prim != tbt::kMiss && th.t < best) best = th.t, bestInst = 0, bestPrim = th.prim;
		tlas.Intersect( ray );
		if (bestInst == 1 || bestInst == 2) sphereHits++;
		if (bestInst == ~0u) { if (ray.hit.t != 1e30f) bad++; continue; }
		if (std::fabs( ray.hit.t - best ) > 1e-3f * best || InstOf( ray ) != bestInst || PrimOf( ray ) != bestPrim) bad++;
		Ray occ( O, T - O, best * 1.01f ), free_( O, T - O, best * 0.99f );
		if (!tlas.IsOccluded( occ ) || tlas.IsOccluded( free_ )) bad++;
	}
	EXPECT_GT( sphereHits, (size_t)N / 50 );
	EXPECT_LE( bad, (size_t)N / 500 );
}
#endif

TEST( TLAS, NestedTLAS )
{
	// A TLAS can be a BLAS of another TLAS: the outer instance index is reported.
	TBT_LOAD_SCENE( bunny, "bunny_lowres" );
	BVH blas;
	blas.Build( bunny.tris.data(), bunny.triCount );
	BVHBase* list[1] = { &blas };
	BLASInstance inner[2] = { BLASInstance( 0 ), BLASInstance( 0 ) };
	inner[1].transform[3] = 3;
	BVH tlas1;
	tlas1.Build( inner, 2, list, 1 );
	BVHBase* list2[1] = { &tlas1 };
	BLASInstance outer[1] = { BLASInstance( 0 ) };
	outer[0].transform[7] = 2;
	BVH tlas2;
	tlas2.Build( outer, 1, list2, 1 );
	ASSERT_STREQ( tlas2.LastError(), "" );
	Ray ray( bvhvec3( 3 + 0.0f, 2.1f, -10 ), bvhvec3( 0, 0, 1 ) ), ref( bvhvec3( 0, 0.1f, -10 ), bvhvec3( 0, 0, 1 ) );
	tlas2.Intersect( ray );
	blas.Intersect( ref );
	ASSERT_LT( ref.hit.t, 1e30f );
	EXPECT_NEAR( ray.hit.t, ref.hit.t, 1e-4f );
	EXPECT_EQ( InstOf( ray ), 0u );
	EXPECT_EQ( PrimOf( ray ), PrimOf( ref ) );
	// a copy of a TLAS is a TLAS over the same (borrowed) instances and BLASes
	const BVH copy( tlas2 );
	EXPECT_TRUE( copy.isTLAS() );
	Ray again( bvhvec3( 3 + 0.0f, 2.1f, -10 ), bvhvec3( 0, 0, 1 ) );
	copy.Intersect( again );
	EXPECT_EQ( again.hit.t, ray.hit.t );
	EXPECT_EQ( again.hit.prim, ray.hit.prim );
}

TEST( IntersectSphere, MatchesBruteForceDistance )
{
	for (const char* name : { "bunny_lowres", "teapot" })
	{
		SCOPED_TRACE( name );
		TBT_LOAD_SCENE( mesh, name );
		BVH bvh;
		bvh.Build( mesh.tris.data(), mesh.triCount );
		BVH_SoA soa;
		soa.Build( mesh.tris.data(), mesh.triCount );
		tbt::Rng rng( 12 );
		const bvhvec3 ext = mesh.bmax - mesh.bmin;
		const float diag = tinybvh_length( ext );
		size_t yes = 0, ambiguous = 0;
		const int N = 600;
		for (int k = 0; k < N; k++)
		{
			const bvhvec3 p( rng.Range( mesh.bmin.x, mesh.bmax.x ), rng.Range( mesh.bmin.y, mesh.bmax.y ), rng.Range( mesh.bmin.z, mesh.bmax.z ) );
			const float r = rng.Range( 0, 0.1f ) * diag;
			// brute force: sample-free exact distance via the same closest-point formula, written
			// here independently: project on the plane, else the nearest edge
			double best = 1e300;
			for (uint32_t i = 0; i < mesh.triCount; i++)
			{
				const bvhvec3 a = mesh.tris[i * 3], b = mesh.tris[i * 3 + 1], c = mesh.tris[i * 3 + 2];
				auto segDist2 = []( const bvhvec3& P, const bvhvec3& A, const bvhvec3& B ) {
					const bvhvec3 ab = B - A;
					const double L = tinybvh_dot( ab, ab );
					double t = L > 0 ? tinybvh_dot( P - A, ab ) / L : 0;
					t = t < 0 ? 0 : ( t > 1 ? 1 : t );
					const double dx = A.x + ab.x * t - P.x, dy = A.y + ab.y * t - P.y, dz = A.z + ab.z * t - P.z;
					return dx * dx + dy * dy + dz * dz;
				};
				double d2 = std::min( segDist2( p, a, b ), std::min( segDist2( p, b, c ), segDist2( p, c, a ) ) );
				const bvhvec3 n = tinybvh_cross( b - a, c - a );
				const double nn = tinybvh_dot( n, n );
				if (nn > 0)
				{
					const double h = tinybvh_dot( p - a, n ) / std::sqrt( nn );  // signed plane distance
					const bvhvec3 q = p - n * (float)( h / std::sqrt( nn ) );   // projection
					const bool inside = tinybvh_dot( tinybvh_cross( b - a, q - a ), n ) >= 0 && tinybvh_dot( tinybvh_cross( c - b, q - b ), n ) >= 0 &&
						tinybvh_dot( tinybvh_cross( a - c, q - c ), n ) >= 0;
					if (inside) d2 = std::min( d2, h * h );
				}
				best = std::min( best, d2 );
			}
			const double d = std::sqrt( best );
			if (std::fabs( d - r ) < 1e-4 * diag) { ambiguous++; continue; }
			const bool expect = d <= r;
			yes += expect;
			ASSERT_EQ( bvh.IntersectSphere( p, r ), expect ) << "sphere " << k << " distance " << d << " radius " << r;
			ASSERT_EQ( soa.bvh.IntersectSphere( p, r ), expect );
		}
		EXPECT_GT( yes, (size_t)N / 10 );
		EXPECT_LT( yes, (size_t)N * 9 / 10 );
		EXPECT_LT( ambiguous, (size_t)N / 20 );
	}
	BVH empty;
	EXPECT_FALSE( empty.IntersectSphere( bvhvec3( 0, 0, 0 ), 1e9f ) );
}

#ifndef NO_DOUBLE_PRECISION_SUPPORT
TEST( TLAS, DoubleTLASAtLargeOffset )
{
	// Instances of double BLASes placed 1e7 from the origin: the hits (t, instance, prim) equal those
	// of the same scene at the origin (float TLAS as the reference), where float at 1e7 has a
	// spacing of 1 unit, far coarser than the bunny (size ~0.15).
	TBT_LOAD_SCENE( bunny, "bunny_lowres" );
	std::vector<bvhdbl3> dv( bunny.tris.size() );
	for (size_t i = 0; i < dv.size(); i++) dv[i] = bvhdbl3( bunny.tris[i].x, bunny.tris[i].y, bunny.tris[i].z );
	BVH_Double blasD, emptyD;
	ASSERT_TRUE( blasD.Build( dv.data(), bunny.triCount ) );
	emptyD.Build( dv.data(), 0 );
	OneBLAS floats( bunny.tris, 9, 31, 0.6f );  // the reference, at the origin
	Scene& s = floats.scene;
	BVH_Double* listD[2] = { &blasD, &emptyD };
	const double offset = 1e7;
	std::vector<BLASInstanceEx> instD( 10 );
	for (uint32_t i = 0; i < 9; i++)
	{
		for (int k = 0; k < 16; k++) instD[i].transform[k] = s.inst[i].transform[k];
		instD[i].transform[3] += offset, instD[i].transform[7] += offset, instD[i].transform[11] -= offset;
	}
	instD[9].blasIdx = 1;  // an empty BLAS
	BVH tlasF;
	tlasF.Build( s.inst.data(), 9, floats.list, 1 );
	BVH_Double tlasD;
	ASSERT_TRUE( tlasD.Build( instD.data(), 10, listD, 2 ) );
	EXPECT_STREQ( tlasD.LastError(), "" );
	EXPECT_TRUE( tlasD.isTLAS() );
	std::string why;
	EXPECT_TRUE( tlasD.Validate( &why ) ) << why;
	{
		// Validate checks the instances' boxes: an instance moved after the build sticks out
		BLASInstanceEx saved = instD[4];
		instD[4].transform[3] += 10;
		ASSERT_TRUE( instD[4].Update( &blasD ) );
		EXPECT_FALSE( tlasD.Validate( &why ) );
		EXPECT_NE( why.find( "does not contain" ), std::string::npos ) << why;
		instD[4] = saved;
		EXPECT_TRUE( tlasD.Validate( &why ) ) << why;
	}
	const std::vector<tbt::ORay> rays = WorldRays( s.flat, RayCount( 6000 ), 2 );
	size_t hits = 0, bad = 0;
	for (const tbt::ORay& r : rays)
	{
		Ray f = tbt::ToRay( r );
		tlasF.Intersect( f );
		RayEx d( bvhdbl3( r.o[0] + offset, r.o[1] + offset, r.o[2] - offset ), bvhdbl3( r.d[0], r.d[1], r.d[2] ) );
		tlasD.Intersect( d );
		const bool fh = f.hit.t < 1e30f, dh = d.hit.t < 1e300;
		hits += fh;
		if (fh != dh) { bad++; continue; }
		if (fh && ( std::fabs( f.hit.t - d.hit.t ) > 1e-4 || d.hit.inst != InstOf( f ) || d.hit.prim != PrimOf( f ) )) bad++;
		if (fh)
		{
			RayEx o( d.O, d.D, d.hit.t * 1.001 ), n( d.O, d.D, d.hit.t * 0.999 );
			if (!tlasD.IsOccluded( o ) || tlasD.IsOccluded( n )) bad++;
		}
	}
	EXPECT_GT( hits, rays.size() / 20 );
	EXPECT_LE( bad, rays.size() / 500 );
	// singular instance rejected
	instD[0].transform[0] = instD[0].transform[1] = instD[0].transform[2] = 0;
	tlasD.Build( instD.data(), 10, listD, 2 );
	EXPECT_NE( std::string( tlasD.LastError() ).find( "1 instance(s) left out (first: 0)" ), std::string::npos ) << tlasD.LastError();
	// a NaN or an infinity in any cell is rejected in double too
	for (int cell = 0; cell < 16; cell++) for (const double bad : { std::nan( "" ), (double)INFINITY, -(double)INFINITY })
	{
		BLASInstanceEx b = instD[1];
		b.transform[cell] = bad;
		EXPECT_FALSE( b.Update( &blasD ) ) << "cell " << cell << " = " << bad;
	}
}
#endif
