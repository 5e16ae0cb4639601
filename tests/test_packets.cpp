// test_packets.cpp - BVH::Intersect256Rays against 256 single BVH::Intersect calls: camera tiles
// (in the documented order, ray (py*4+px)*16 + sy*4+sx) from outside and inside every shared scene
// must give the same hits (bit-identical; where two triangles are hit at exactly the same t the
// packet may report the other one, which the oracle must confirm); plus packets with preset tmax,
// axis-parallel and NaN rays, different origins, custom geometry and an empty tree, and rays along
// the edges of watertight grids (the prefilter's margin).
#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "test_common.h"

using tinybvh::bvhvec3;
using tinybvh::bvhvec4;
using tinybvh::BVH;
using tinybvh::Ray;

namespace
{

// Index of sample (sx, sy) of pixel (px, py) in a 256-ray packet (../shared/API.md).
uint32_t PacketIndex( uint32_t px, uint32_t py, uint32_t sx, uint32_t sy ) { return ( py * 4 + px ) * 16 + sy * 4 + sx; }

// One 16 x 16 tile of a pinhole camera (tile tx, ty of a w x h image), in packet order.
void CameraTile( const bvhvec3& eye, const bvhvec3& target, float fovDeg, int w, int h, int tx, int ty, Ray* out )
{
	const bvhvec3 f = tinybvh::tinybvh_normalize( target - eye );
	const bvhvec3 r = tinybvh::tinybvh_normalize( tinybvh::tinybvh_cross( f, bvhvec3( 0, 1, 0 ) ) ), u = tinybvh::tinybvh_cross( r, f );
	const float th = std::tan( fovDeg * 3.14159265f / 360.0f ), aspect = (float)w / (float)h;
	for (uint32_t py = 0; py < 4; py++) for (uint32_t px = 0; px < 4; px++) for (uint32_t sy = 0; sy < 4; sy++) for (uint32_t sx = 0; sx < 4; sx++)
	{
		const int x = tx * 16 + (int)( px * 4 + sx ), y = ty * 16 + (int)( py * 4 + sy );
		const float fx = ( 2 * ( (float)x + 0.5f ) / (float)w - 1 ) * th * aspect, fy = ( 1 - 2 * ( (float)y + 0.5f ) / (float)h ) * th;
		out[PacketIndex( px, py, sx, sy )] = Ray( eye, f + r * fx + u * fy );
	}
}

struct Compare
{
	size_t rays = 0, hits = 0, ties = 0, failures = 0;
	std::string first;
};

// The packet's answers against single-ray answers; a different prim is accepted only at exactly
// the same t and when the oracle confirms the packet's triangle is hit there.
void ComparePacket( const BVH& bvh, const Ray* input, const tbt::TriangleOracle* oracle, const tbt::Tolerance& tol, Compare& c )
{
	Ray packet[256], single[256];
	for (int i = 0; i < 256; i++) packet[i] = single[i] = input[i];
	bvh.Intersect256Rays( packet );
	for (int i = 0; i < 256; i++) bvh.Intersect( single[i] );
	for (int i = 0; i < 256; i++)
	{
		const Ray &p = packet[i], &s = single[i];
		c.rays++;
		c.hits += s.hit.t < input[i].hit.t;
		if (p.hit.t == s.hit.t && p.hit.prim == s.hit.prim && p.hit.u == s.hit.u && p.hit.v == s.hit.v) continue;
		if (p.hit.t == s.hit.t && p.hit.prim != s.hit.prim && oracle)
		{
			const tbt::ORay o = tbt::MakeORay( s.O.x, s.O.y, s.O.z, s.D.x, s.D.y, s.D.z, false );
			if (oracle->HitsNear( o, p.hit.prim, p.hit.t, tol.tolT, tol.eps )) { c.ties++; continue; }
		}
		if (c.failures++ == 0)
			c.first = "ray " + std::to_string( i ) + ": packet t " + std::to_string( p.hit.t ) + " prim " + std::to_string( p.hit.prim ) +
				", single t " + std::to_string( s.hit.t ) + " prim " + std::to_string( s.hit.prim );
	}
}

class PacketScene : public ::testing::TestWithParam<std::string>
{
};

TEST_P( PacketScene, CameraTilesGiveTheHitsOfSingleRays )
{
	const std::string name = GetParam();
	TBT_LOAD_SCENE( mesh, name );
	BVH bvh;
	bvh.Build( mesh.tris.data(), mesh.triCount );
	const tbt::SceneBounds b = tbt::BoundsOf( tbt::Floats( mesh.tris ), mesh.triCount );
	const tbt::TriangleOracle oracle( tbt::Floats( mesh.tris ), mesh.triCount );
	const tbt::Tolerance tol = tbt::ToleranceFor( b );
	const bvhvec3 lo( (float)b.bmin[0], (float)b.bmin[1], (float)b.bmin[2] ), hi( (float)b.bmax[0], (float)b.bmax[1], (float)b.bmax[2] );
	const bvhvec3 centre = ( lo + hi ) * 0.5f, ext = hi - lo;
	const float L = (float)b.extent;
	struct View { bvhvec3 eye, target; float fov; };
	const View views[3] = { { centre + tinybvh::tinybvh_normalize( bvhvec3( 0.55f, 0.35f, 1.0f ) ) * ( 0.7f * L ), centre, 50 },
		{ centre + bvhvec3( -0.9f * L, 0.1f * L, 0.05f * L ), centre, 30 },
		{ bvhvec3( centre.x, lo.y + 0.1f * ext.y, centre.z ), bvhvec3( centre.x, lo.y + 0.1f * ext.y, centre.z ) + bvhvec3( 1.0f, -0.05f, 0.3f ), 70 } };
	// tiles of a 256 x 192 image per view (fewer under TINYBVH_TEST_RAYS)
	const int tilesX = 16, tilesY = 12, step = tbt::TestRayCount( 200000 ) < 100000 ? 3 : 1;
	Compare c;
	Ray tile[256];
	for (const View& v : views) for (int ty = 0; ty < tilesY; ty += step) for (int tx = 0; tx < tilesX; tx += step)
	{
		CameraTile( v.eye, v.target, v.fov, tilesX * 16, tilesY * 16, tx, ty, tile );
		ComparePacket( bvh, tile, &oracle, tol, c );
	}
	EXPECT_EQ( c.failures, 0u ) << name << ": " << c.first;
	EXPECT_LT( c.ties, c.rays / 1000 + 2 ) << name;
	EXPECT_GT( c.hits, c.rays / 5 ) << name;
}

INSTANTIATE_TEST_SUITE_P( Scenes, PacketScene, ::testing::ValuesIn( tbt::SceneNames() ),
	[]( const ::testing::TestParamInfo<std::string>& p ) { return p.param; } );

TEST( PacketOrder, CornerRaysOfTheTile )
{
	// the corners of the 16 x 16 grid are rays 0, 51, 204 and 255 (API.md)
	EXPECT_EQ( PacketIndex( 0, 0, 0, 0 ), 0u );
	EXPECT_EQ( PacketIndex( 3, 0, 3, 0 ), 51u );
	EXPECT_EQ( PacketIndex( 0, 3, 0, 3 ), 204u );
	EXPECT_EQ( PacketIndex( 3, 3, 3, 3 ), 255u );
}

class PacketOdd : public ::testing::Test
{
protected:
	void SetUp() override
	{
		const tbx::Mesh* m = tbt::LoadScene( "bunny_lowres" );
		ASSERT_NE( m, nullptr );
		mesh = m;
		bvh.Build( mesh->tris.data(), mesh->triCount );
		bounds = tbt::BoundsOf( tbt::Floats( mesh->tris ), mesh->triCount );
		centre = bvhvec3( (float)( bounds.bmin[0] + bounds.bmax[0] ) * 0.5f, (float)( bounds.bmin[1] + bounds.bmax[1] ) * 0.5f,
			(float)( bounds.bmin[2] + bounds.bmax[2] ) * 0.5f );
		eye = centre + bvhvec3( 0, 0, -2.0f * (float)bounds.extent );
		CameraTile( eye, centre, 20, 64, 64, 1, 1, tile );
	}
	const tbx::Mesh* mesh = nullptr;
	BVH bvh;
	tbt::SceneBounds bounds;
	bvhvec3 centre, eye;
	Ray tile[256];
};

TEST_F( PacketOdd, PresetTmaxAxisParallelAndNaNRays )
{
	const tbt::TriangleOracle oracle( tbt::Floats( mesh->tris ), mesh->triCount );
	const tbt::Tolerance tol = tbt::ToleranceFor( bounds );
	Compare c;
	// some rays limited to half their distance, some already 'hit' very close
	Ray limited[256];
	for (int i = 0; i < 256; i++) limited[i] = Ray( tile[i].O, tile[i].D, i % 3 == 0 ? 2.0f * (float)bounds.extent : i % 3 == 1 ? 1e30f : 1e-3f );
	ComparePacket( bvh, limited, &oracle, tol, c );
	// directions with zero components (rD = inf): the interval test is off, the slab test copes
	Ray axis[256];
	for (int i = 0; i < 256; i++)
	{
		const float dx = ( i % 16 ) < 8 ? 0.0f : 1e-3f * (float)( i % 16 ), dy = ( i / 16 ) < 8 ? 0.0f : -1e-3f * (float)( i / 16 );
		axis[i] = Ray( eye, bvhvec3( dx, dy, 1 ) );
	}
	ComparePacket( bvh, axis, &oracle, tol, c );
	// a NaN direction and a zero direction in the packet: those miss, the others are traced
	Ray bad[256];
	for (int i = 0; i < 256; i++) bad[i] = tile[i];
	const float nan = std::numeric_limits<float>::quiet_NaN();
	bad[17].D = bvhvec3( nan, 0, 1 ), bad[17].rD = bvhvec3( nan, 1e30f, 1 );
	bad[200] = Ray( eye, bvhvec3( 0, 0, 0 ) );
	ComparePacket( bvh, bad, &oracle, tol, c );
	EXPECT_EQ( c.failures, 0u ) << c.first;
	Ray check[256];
	for (int i = 0; i < 256; i++) check[i] = bad[i];
	bvh.Intersect256Rays( check );
	EXPECT_EQ( check[17].hit.t, 1e30f );
	EXPECT_EQ( check[200].hit.t, 1e30f );
	EXPECT_GT( c.hits, 100u );
}

// The packet path takes its state from the context: counting allocations shows which path ran.
struct Counter { int allocations = 0; };
void* CountingMalloc( size_t size, void* user ) { ( (Counter*)user )->allocations++; return tinybvh::malloc64( size, nullptr ); }
void CountingFree( void* p, void* ) { tinybvh::free64( p, nullptr ); }

TEST_F( PacketOdd, CoherentPacketsTakeThePacketPath )
{
	Counter counter;
	bvh.context.malloc = CountingMalloc, bvh.context.free = CountingFree, bvh.context.userdata = &counter;
	Ray r[256];
	for (int i = 0; i < 256; i++) r[i] = tile[i];
	r[17] = Ray( eye, bvhvec3( 0, 0, 0 ) );  // an invalid ray does not force the single-ray path
	bvh.Intersect256Rays( r );
	EXPECT_EQ( counter.allocations, 1 );
	for (int i = 0; i < 256; i++) r[i] = Ray( tile[i].O + bvhvec3( 0, i == 5 ? 1e-3f : 0.0f, 0 ), tile[i].D );
	bvh.Intersect256Rays( r );
	EXPECT_EQ( counter.allocations, 1 ) << "different origins: single rays, no packet state";
	bvh.context = tinybvh::BVHContext();
}

TEST_F( PacketOdd, DifferentOriginsCustomGeometryAndEmptyTree )
{
	Compare c;
	Ray mixed[256];
	for (int i = 0; i < 256; i++) mixed[i] = Ray( tile[i].O + bvhvec3( 0, 0.001f * (float)( i % 7 ), 0 ), tile[i].D );
	ComparePacket( bvh, mixed, nullptr, tbt::Tolerance(), c );  // single-ray path: identical
	EXPECT_EQ( c.failures, 0u ) << c.first;
	EXPECT_EQ( c.ties, 0u );

	BVH empty;
	empty.Build( (const bvhvec4*)nullptr, 0 );
	Ray r[256];
	for (int i = 0; i < 256; i++) r[i] = tile[i];
	empty.Intersect256Rays( r );
	for (int i = 0; i < 256; i++) EXPECT_EQ( r[i].hit.t, 1e30f );

	// custom geometry: boxes of the triangles, hit as the triangles themselves via the callback
	static const tbx::Mesh* m = nullptr;
	m = mesh;
	BVH custom;
	custom.Build( []( const unsigned i, bvhvec3& lo, bvhvec3& hi ) {
		const bvhvec3 a = m->tris[i * 3], b = m->tris[i * 3 + 1], cc = m->tris[i * 3 + 2];
		lo = tinybvh::tinybvh_min( tinybvh::tinybvh_min( a, b ), cc ), hi = tinybvh::tinybvh_max( tinybvh::tinybvh_max( a, b ), cc );
	}, mesh->triCount );
	custom.customIntersect = []( Ray& ray, const unsigned i ) {
		// Moeller-Trumbore, enough for a callback
		const bvhvec3 a = m->tris[i * 3], e1 = bvhvec3( m->tris[i * 3 + 1] ) - a, e2 = bvhvec3( m->tris[i * 3 + 2] ) - a;
		const bvhvec3 p = tinybvh::tinybvh_cross( ray.D, e2 );
		const float det = tinybvh::tinybvh_dot( e1, p );
		if (std::fabs( det ) < 1e-12f) return false;
		const bvhvec3 s = ray.O - a, q = tinybvh::tinybvh_cross( s, e1 );
		const float u = tinybvh::tinybvh_dot( s, p ) / det, v = tinybvh::tinybvh_dot( ray.D, q ) / det, t = tinybvh::tinybvh_dot( e2, q ) / det;
		if (u < 0 || v < 0 || u + v > 1 || !( t > 0 && t < ray.hit.t )) return false;
		ray.hit.t = t, ray.hit.u = u, ray.hit.v = v, ray.hit.prim = i;
		return true;
	};
	Compare cc;
	ComparePacket( custom, tile, nullptr, tbt::Tolerance(), cc );
	EXPECT_EQ( cc.failures, 0u ) << cc.first;
	EXPECT_GT( cc.hits, 50u );
}

// Rays aimed at points on and beside the edges of tilted grids of triangles, small and far or large
// and near, offset from an edge by 1e-7 to 1 of half a cell: the packet's float prefilter
// (PacketRejects) sees these at the rounding limit of its edge functions. It may only skip a ray
// that the exact test rejects too, so each ray must hit (the grids are watertight and every aim
// point lies inside them) at the t of the single ray. (The prefilter without its margin failed
// this: 3 of the 276480 rays missed.)
TEST( PacketEdges, RaysAlongTheEdgesOfGrids )
{
	struct Setup { float distance, cell; };  // from the eye; the size of a grid cell
	const Setup setups[6] = { { 100.0f, 1e-3f }, { 1000.0f, 0.05f }, { 2.0f, 0.1f }, { 1.0f, 0.5f }, { 3.0f, 4.0f }, { 0.5f, 2.0f } };
	const bvhvec3 eye( 3.0f, 5.0f, 7.0f ), dir = tinybvh::tinybvh_normalize( bvhvec3( 0.3f, 0.4f, 0.866f ) );
	const bvhvec3 eu = tinybvh::tinybvh_normalize( tinybvh::tinybvh_cross( dir, bvhvec3( 0.2f, 1, 0.1f ) ) );
	const bvhvec3 ev = tinybvh::tinybvh_normalize( tinybvh::tinybvh_cross( eu, dir + bvhvec3( 0.1f, 0, 0 ) ) );  // a tilted plane
	const int cells = 18, packets = tbt::TestRayCount( 200000 ) < 100000 ? 60 : 180;
	std::mt19937 rng( 2026 );
	std::uniform_real_distribution<float> uni( 0, 1 );
	size_t rays = 0, missed = 0, differ = 0;
	for (const Setup& st : setups)
	{
		const bvhvec3 corner = eye + dir * st.distance - ( eu + ev ) * ( 0.5f * (float)cells * st.cell );
		auto vertex = [&]( float i, float j ) { return corner + eu * ( i * st.cell ) + ev * ( j * st.cell ); };
		std::vector<bvhvec4> tris;
		for (int j = 0; j < cells; j++) for (int i = 0; i < cells; i++)
		{
			const bvhvec3 a = vertex( (float)i, (float)j ), b = vertex( (float)i + 1, (float)j ), c = vertex( (float)i + 1, (float)j + 1 ), d = vertex( (float)i, (float)j + 1 );
			for (const bvhvec3& p : { a, b, c, a, c, d }) tris.push_back( bvhvec4( p, 0 ) );
		}
		BVH bvh;
		bvh.Build( tris.data(), (uint32_t)tris.size() / 3 );
		for (int k = 0; k < packets; k++)
		{
			Ray packet[256], single[256];
			for (int r = 0; r < 256; r++)
			{
				// a point on a horizontal, vertical or diagonal edge of an inner cell (a vertex at
				// times), moved off it by 10^-7 to 1 of half a cell
				const float i = 1 + (float)( rng() % ( cells - 2 ) ), j = 1 + (float)( rng() % ( cells - 2 ) );
				const uint32_t kind = rng() % 3;  // 0: along u, 1: along v, 2: the diagonal
				const float s = rng() % 4 == 0 ? (float)( rng() % 2 ) : uni( rng );
				const float off = 0.5f * std::pow( 10.0f, -7 * uni( rng ) ), du = off * ( uni( rng ) - 0.5f ), dv = off * ( uni( rng ) - 0.5f );
				const bvhvec3 aim = vertex( i + ( kind != 1 ? s : 0 ) + du, j + ( kind != 0 ? s : 0 ) + dv );
				packet[r] = single[r] = Ray( eye, aim - eye );
			}
			bvh.Intersect256Rays( packet );
			for (int r = 0; r < 256; r++)
			{
				bvh.Intersect( single[r] );
				rays++, missed += single[r].hit.t >= 1e30f || packet[r].hit.t >= 1e30f;
				differ += packet[r].hit.t != single[r].hit.t;  // (at one t, two triangles of an edge may tie)
			}
		}
	}
	EXPECT_EQ( missed, 0u ) << "of " << rays << " rays aimed inside closed grids";
	EXPECT_EQ( differ, 0u ) << "of " << rays << " rays: the packet's hit differs from the single ray's";
}

} // namespace
