// test_gpu_layouts.cpp - the GPU layouts on the CPU: BVH_GPU, BVH4_GPU and BVH8_CWBVH converted from
// the binary BVH, checked for structure (every triangle once, quantised boxes containing what is
// below them, CWBVH leaves of at most 3), and their CPU reference traversal (the code the kernels
// run, [trav.gpu]) against BVH::Intersect / IsOccluded on every scene; disagreements are settled by
// the brute-force oracle in double precision. Adversarial: empty and one-triangle scenes, NaN and
// zero-direction rays, axis-aligned rays along box faces, a very deep tree, custom geometry
// (refused), indexed input, and CWBVH Save / Load with stale and corrupt files.
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <set>

#include "gpu_checks.h"
#include "shapes.h"

namespace
{

using tinybvh::bvhvec3;
using tinybvh::bvhvec4;

// ---- structure --------------------------------------------------------------------------------

struct Box
{
	double lo[3] = { 1e300, 1e300, 1e300 }, hi[3] = { -1e300, -1e300, -1e300 };
	void Grow( const float* p ) { for (int a = 0; a < 3; a++) lo[a] = std::min( lo[a], (double)p[a] ), hi[a] = std::max( hi[a], (double)p[a] ); }
	void Grow( const Box& b ) { for (int a = 0; a < 3; a++) lo[a] = std::min( lo[a], b.lo[a] ), hi[a] = std::max( hi[a], b.hi[a] ); }
	bool Contains( const Box& b ) const
	{
		for (int a = 0; a < 3; a++) if (b.lo[a] <= b.hi[a] && ( b.lo[a] < lo[a] || b.hi[a] > hi[a] )) return false;
		return true;
	}
};

void GrowTriangle( Box& b, const tinybvh::GPUTriangle& t ) { b.Grow( &t.v0x ), b.Grow( &t.v1x ), b.Grow( &t.v2x ); }

// The quantised box of child slot i on axis planes (exactly as the kernels compute them).
Box Dequantised( float px, float py, float pz, uint32_t e, const uint32_t* lo, const uint32_t* hi, uint32_t wordStride, uint32_t i )
{
	const float p[3] = { px, py, pz };
	Box b;
	for (int a = 0; a < 3; a++)
	{
		const uint32_t eb = ( e >> ( 8 * a ) ) & 255, sb = eb << 23;
		float s;
		std::memcpy( &s, &sb, 4 );
		const uint32_t ql = ( lo[a * wordStride + i / 4] >> ( 8 * ( i & 3 ) ) ) & 255, qh = ( hi[a * wordStride + i / 4] >> ( 8 * ( i & 3 ) ) ) & 255;
		b.lo[a] = p[a] + (float)ql * s, b.hi[a] = p[a] + (float)qh * s;
	}
	return b;
}

// Every primitive in the tree exactly once among the triangles, with its own vertices.
::testing::AssertionResult TrianglesOnce( const tinybvh::BVH& bvh, const tinybvh::GPUTriangle* tris, uint32_t count )
{
	if (count != bvh.idxCount) return ::testing::AssertionFailure() << count << " triangles, idxCount " << bvh.idxCount;
	std::vector<uint8_t> seen( bvh.triCount, 0 );
	for (uint32_t i = 0; i < count; i++)
	{
		const uint32_t p = tris[i].prim;
		if (p >= bvh.triCount || seen[p]++) return ::testing::AssertionFailure() << "triangle " << i << " has prim " << p << " (out of range or twice)";
		for (uint32_t k = 0; k < 3; k++)
		{
			const size_t vi = bvh.vertIdx ? bvh.vertIdx[p * 3 + k] : (size_t)p * 3 + k;
			const float* v = &( &tris[i].v0x )[4 * k];
			float w[3];  // the slice's x, y, z without a bvhvec4 reference (it may be only 4-byte aligned)
			memcpy( w, bvh.verts.data + (size_t)bvh.verts.stride * vi, 12 );
			if (v[0] != w[0] || v[1] != w[1] || v[2] != w[2])
				return ::testing::AssertionFailure() << "triangle " << i << " vertex " << k << " differs from prim " << p;
		}
	}
	return ::testing::AssertionSuccess();
}

// BVH_GPU: the bounds of everything below node; every child box contains its subtree.
bool CheckBVH2( const tinybvh::BVH_GPU& g, uint32_t node, uint32_t depth, Box& out, std::string& why )
{
	if (node >= g.usedNodes || depth > tinybvh::GPU_STACK_BVH2) { why = "bad node index or too deep"; return false; }
	const tinybvh::GPUNode2& n = g.bvhNode[node];
	for (int side = 0; side < 2; side++)
	{
		const float* bmin = side ? &n.rminx : &n.lminx;
		Box box, below;
		box.Grow( bmin ), box.hi[0] = bmin[4], box.hi[1] = bmin[5], box.hi[2] = bmin[6];
		const uint32_t ref = side ? n.right : n.left, count = side ? n.rightCount : n.leftCount;
		if (bmin[0] > bmin[4]) continue;  // empty
		if (count > 0)
		{
			if (ref + count > g.idxCount) { why = "leaf beyond the triangles"; return false; }
			for (uint32_t i = 0; i < count; i++) GrowTriangle( below, g.tris[ref + i] );
			if (!g.tris[ref + count - 1].last) { why = "leaf without last flag"; return false; }
		}
		else if (ref <= node || !CheckBVH2( g, ref, depth + 1, below, why )) { if (why.empty()) why = "child index not after its parent"; return false; }
		if (!box.Contains( below )) { why = "a child box does not contain its subtree"; return false; }
		out.Grow( below );
	}
	return true;
}

bool CheckBVH4( const tinybvh::BVH4_GPU& g, uint32_t at, uint32_t depth, Box& out, uint32_t& tris, std::string& why )
{
	if (at + 4 > g.blocks || 3 * depth > tinybvh::GPU_STACK_BVH4) { why = "bad block offset or too deep"; return false; }
	const tinybvh::GPUNode4& n = *(const tinybvh::GPUNode4*)( g.bvh4Data + at );
	for (uint32_t i = 0; i < 4; i++)
	{
		const uint32_t c = n.child[i];
		if (c == 0) continue;
		Box below;
		if (c & 0x80000000u)
		{
			const tinybvh::GPUTriangle* t = (const tinybvh::GPUTriangle*)( g.bvh4Data + ( c & 0x7fffffffu ) );
			for (uint32_t k = 0;; k++)
			{
				if (( c & 0x7fffffffu ) + 3 * ( k + 1 ) > g.blocks) { why = "leaf beyond the data"; return false; }
				GrowTriangle( below, t[k] ), tris++;
				if (t[k].last) break;
			}
		}
		else if (c <= at || !CheckBVH4( g, c, depth + 1, below, tris, why )) { if (why.empty()) why = "child not after its parent"; return false; }
		if (!Dequantised( n.px, n.py, n.pz, n.e, n.qlo, n.qhi, 1, i ).Contains( below )) { why = "a quantised box loses part of its subtree"; return false; }
		out.Grow( below );
	}
	return true;
}

bool CheckCWBVH( const tinybvh::BVH8_CWBVH& g, uint32_t node, uint32_t depth, Box& out, std::vector<uint8_t>& triSeen, std::string& why )
{
	if (node >= g.usedNodes || depth > tinybvh::GPU_STACK_CWBVH) { why = "bad node index or too deep"; return false; }
	const tinybvh::GPUNodeCW& n = g.bvh8Node[node];
	const uint32_t imask = n.eimask >> 24;
	uint32_t inner = 0;
	for (uint32_t s = 0; s < 8; s++)
	{
		const uint32_t meta = ( n.meta[s >> 2] >> ( 8 * ( s & 3 ) ) ) & 255;
		if (meta == 0) { if (imask & ( 1u << s )) { why = "imask bit on an empty slot"; return false; } continue; }
		Box below;
		if (imask & ( 1u << s ))
		{
			if (meta != ( 32u | ( 24 + s ) )) { why = "interior meta byte"; return false; }
			const uint32_t child = n.childBase + inner++;
			if (child <= node || !CheckCWBVH( g, child, depth + 1, below, triSeen, why )) { if (why.empty()) why = "child not after its parent"; return false; }
		}
		else
		{
			const uint32_t bits = meta >> 5, first = meta & 31;
			const uint32_t count = bits == 1 ? 1 : bits == 3 ? 2 : bits == 7 ? 3 : 0;
			if (count == 0 || count > (uint32_t)tinybvh::GPU_CWBVH_MAX_LEAF || first + count > 24) { why = "leaf meta byte"; return false; }
			for (uint32_t k = 0; k < count; k++)
			{
				const uint32_t t = n.triBase + first + k;
				if (t >= g.usedTris || triSeen[t]++) { why = "leaf triangle out of range or shared"; return false; }
				GrowTriangle( below, g.bvh8Tris[t] );
			}
		}
		if (!Dequantised( n.px, n.py, n.pz, n.eimask, n.q, n.q + 6, 2, s ).Contains( below )) { why = "a quantised box loses part of its subtree"; return false; }
		out.Grow( below );
	}
	return true;
}

::testing::AssertionResult ValidGPU( const tinybvh::BVH_GPU& g )
{
	if (!g.bvhNode) return ::testing::AssertionFailure() << "no nodes: " << g.LastError();
	auto once = TrianglesOnce( g.bvh, g.tris, g.idxCount );
	if (!once) return once;
	Box all;
	std::string why;
	if (!CheckBVH2( g, 0, 1, all, why )) return ::testing::AssertionFailure() << "BVH_GPU: " << why;
	return ::testing::AssertionSuccess();
}

::testing::AssertionResult ValidGPU( const tinybvh::BVH4_GPU& g )
{
	if (!g.bvh4Data) return ::testing::AssertionFailure() << "no data: " << g.LastError();
	Box all;
	std::string why;
	uint32_t tris = 0;
	if (!CheckBVH4( g, 0, 1, all, tris, why )) return ::testing::AssertionFailure() << "BVH4_GPU: " << why;
	if (tris != g.idxCount) return ::testing::AssertionFailure() << "BVH4_GPU: " << tris << " triangles reached, idxCount " << g.idxCount;
	if (g.blocks != 4 * ( ( g.blocks - 3 * tris ) / 4 ) + 3 * tris) return ::testing::AssertionFailure() << "BVH4_GPU: block count";
	return ::testing::AssertionSuccess();
}

::testing::AssertionResult ValidGPU( const tinybvh::BVH8_CWBVH& g )
{
	if (!g.bvh8Node) return ::testing::AssertionFailure() << "no nodes: " << g.LastError();
	if (g.bvh.bvhNode)
	{
		auto once = TrianglesOnce( g.bvh, g.bvh8Tris, g.usedTris );
		if (!once) return once;
	}
	Box all;
	std::string why;
	std::vector<uint8_t> seen( g.usedTris, 0 );
	if (!CheckCWBVH( g, 0, 1, all, seen, why )) return ::testing::AssertionFailure() << "CWBVH: " << why;
	for (uint32_t i = 0; i < g.usedTris; i++) if (!seen[i]) return ::testing::AssertionFailure() << "CWBVH: triangle " << i << " unreachable";
	return ::testing::AssertionSuccess();
}

// ---- traversal against the BVH ----------------------------------------------------------------

// The CPU reference of each layout against the BVH on the ray set.
void CheckAll( const std::string& scene, const tbt::GPULayouts& l, const tbt::GPURaySet& set )
{
	l.ForEach( [&]( const char* name, const auto& layout ) {
		set.Check( scene + " " + name + " (CPU reference)", tbt::TraceClosest( layout, set.rays ), tbt::TraceOccluded( layout, set.rays, set.occT ) );
	} );
}

class GPULayoutScenes : public ::testing::TestWithParam<std::string>
{
};

TEST_P( GPULayoutScenes, StructureAndCPUReferenceMatchBVH )
{
	const std::string name = GetParam();
	TBT_LOAD_SCENE( mesh, name );
	tbt::GPULayouts l;
	ASSERT_TRUE( l.Make( mesh.tris ) );
	EXPECT_TRUE( ValidGPU( l.g2 ) ) << name;
	EXPECT_TRUE( ValidGPU( l.g4 ) ) << name;
	EXPECT_TRUE( ValidGPU( l.g8 ) ) << name;
	const tbt::GPURaySet set( l, tbt::MakeSceneRays( l.Verts(), l.TriCount(), l.Bounds(), tbt::TestRayCount( 50000 ), 4321 ), 77 );
	CheckAll( name, l, set );
}

INSTANTIATE_TEST_SUITE_P( Scenes, GPULayoutScenes, ::testing::ValuesIn( tbt::SceneNames() ),
	[]( const ::testing::TestParamInfo<std::string>& info ) { return info.param; } );

// ---- adversarial ------------------------------------------------------------------------------

// All three layouts of one triangle soup, each checked for structure.
struct Layouts : tbt::GPULayouts
{
	::testing::AssertionResult Make( const std::vector<bvhvec4>& triangles )
	{
		auto made = tbt::GPULayouts::Make( triangles );
		if (!made) return made;
		auto a = ValidGPU( g2 );
		if (!a) return a;
		auto b = ValidGPU( g4 );
		if (!b) return b;
		return ValidGPU( g8 );
	}
};

std::vector<bvhvec4> Flatten( const tbt::Shape& s )
{
	const std::vector<float> f = s.Flat4();
	std::vector<bvhvec4> v;
	for (size_t i = 0; i + 4 <= f.size(); i += 4) v.push_back( bvhvec4( f[i], f[i + 1], f[i + 2], 0 ) );
	return v;
}

TEST( GPULayouts, EmptyAndSingleTriangle )
{
	Layouts empty;
	ASSERT_TRUE( empty.Make( {} ) );
	tinybvh::Ray r( bvhvec3( 0, 0, -1 ), bvhvec3( 0, 0, 1 ) );
	EXPECT_EQ( empty.g2.Intersect( r ), 0 );
	empty.g4.Intersect( r ), empty.g8.Intersect( r );
	EXPECT_EQ( r.hit.t, 1e30f );
	EXPECT_FALSE( empty.g2.IsOccluded( r ) || empty.g4.IsOccluded( r ) || empty.g8.IsOccluded( r ) );

	Layouts one;
	ASSERT_TRUE( one.Make( { bvhvec4( -1, -1, 0, 0 ), bvhvec4( 1, -1, 0, 0 ), bvhvec4( 0, 1, 0, 0 ) } ) );
	for (int k = 0; k < 3; k++)
	{
		tinybvh::Ray ray( bvhvec3( 0, 0, -1 ), bvhvec3( 0, 0, 1 ) );
		if (k == 0) one.g2.Intersect( ray );
		if (k == 1) one.g4.Intersect( ray );
		if (k == 2) one.g8.Intersect( ray );
		EXPECT_NEAR( ray.hit.t, 1.0f, 1e-6f ) << k;
		EXPECT_EQ( ray.hit.prim, 0u ) << k;
	}
}

TEST( GPULayouts, BadRaysMissAndAxisAlignedRaysHit )
{
	// A cube of 8 x 8 x 8 boxes: rays along the axes that run exactly in box faces.
	Layouts l;
	ASSERT_TRUE( l.Make( Flatten( tbt::GridCube( 8 ) ) ) );
	const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
	std::vector<tinybvh::Ray> bad;
	bad.emplace_back( bvhvec3( nan, 0, 0 ), bvhvec3( 0, 0, 1 ) );
	bad.emplace_back( bvhvec3( 0, 0, -5 ), bvhvec3( nan, 0, 1 ) );
	bad.emplace_back( bvhvec3( 0, inf, -5 ), bvhvec3( 0, 0, 1 ) );
	bad.emplace_back( bvhvec3( 0, 0, -5 ), bvhvec3( 0, 0, 0 ) );  // zero direction: NaN after normalising
	for (tinybvh::Ray& r : bad)
	{
		tinybvh::Ray a = r, b = r, c = r;
		l.g2.Intersect( a ), l.g4.Intersect( b ), l.g8.Intersect( c );
		EXPECT_EQ( a.hit.t, 1e30f );
		EXPECT_EQ( b.hit.t, 1e30f );
		EXPECT_EQ( c.hit.t, 1e30f );
		EXPECT_FALSE( l.g2.IsOccluded( r ) || l.g4.IsOccluded( r ) || l.g8.IsOccluded( r ) );
	}
	// axis-aligned rays on a grid that includes the cube's face and cell planes: same as the BVH
	const tbt::SceneBounds b = l.Bounds();
	std::vector<tbt::ORay> rays;
	for (int axis = 0; axis < 3; axis++) for (int i = 0; i <= 16; i++) for (int j = 0; j <= 16; j++) for (int sgn = -1; sgn <= 1; sgn += 2)
	{
		float o[3], d[3] = { 0, 0, 0 };
		const int u = ( axis + 1 ) % 3, v = ( axis + 2 ) % 3;
		o[axis] = (float)( sgn < 0 ? b.bmax[axis] + 1 : b.bmin[axis] - 1 );
		o[u] = (float)( b.bmin[u] + ( b.bmax[u] - b.bmin[u] ) * i / 16 ), o[v] = (float)( b.bmin[v] + ( b.bmax[v] - b.bmin[v] ) * j / 16 );
		d[axis] = (float)sgn;
		rays.push_back( tbt::MakeORay( o[0], o[1], o[2], d[0], d[1], d[2] ) );
	}
	CheckAll( "gridcube", l, tbt::GPURaySet( l, rays, 5 ) );
}

TEST( GPULayouts, DeepTree )
{
	Layouts l;
	ASSERT_TRUE( l.Make( tbt::DeepSoup() ) );
	const tbt::TreeWalk walk = tbt::WalkTree( l.bvh );
	EXPECT_GT( walk.maxDepth, 30u );
	const std::vector<tbt::ORay> rays = tbt::DeepSoupRays( l, 6000 );
	CheckAll( "deep", l, tbt::GPURaySet( l, rays, 5 ) );
	// the aimed rays hit in every layout, down to triangles of 2^-40 (below ~2^-60 the float edge
	// functions of the GPU triangle test underflow: a documented limit of the GPU layouts)
	for (uint32_t i = 0; i < 40; i++)
	{
		const tinybvh::Ray r = tbt::ToRay( rays[rays.size() - l.bvh.triCount + i] );
		tinybvh::Ray a = r, b2 = r, c = r;
		l.g2.Intersect( a ), l.g4.Intersect( b2 ), l.g8.Intersect( c );
		EXPECT_TRUE( a.hit.prim == i && b2.hit.prim == i && c.hit.prim == i && a.hit.t < 1e30f ) << "triangle " << i;
	}
	std::printf( "[ deep     ] binary depth %u\n", walk.maxDepth );
}

#ifndef NO_CUSTOM_GEOMETRY
void UnitBox( const unsigned i, bvhvec3& bmin, bvhvec3& bmax ) { bmin = bvhvec3( (float)i ), bmax = bvhvec3( (float)i + 1 ); }
TEST( GPULayouts, CustomGeometryIsRefused )
{
	tinybvh::BVH bvh;
	bvh.Build( UnitBox, 10 );
	tinybvh::BVH_GPU g2;
	tinybvh::BVH4_GPU g4;
	tinybvh::BVH8_CWBVH g8;
	EXPECT_FALSE( g2.ConvertFrom( bvh ) );
	EXPECT_FALSE( g4.ConvertFrom( bvh ) );
	EXPECT_FALSE( g8.ConvertFrom( bvh ) );
	EXPECT_NE( std::string( g8.LastError() ).find( "custom geometry" ), std::string::npos ) << g8.LastError();
	tinybvh::Ray r( bvhvec3( -1, 0.5f, 0.5f ), bvhvec3( 1, 0, 0 ) );
	g2.Intersect( r ), g4.Intersect( r ), g8.Intersect( r );
	EXPECT_EQ( r.hit.t, 1e30f );
}
#endif

// A malformed source tree (a cycle, children or leaves out of range, overlapping leaves) is
// refused, rays then miss, and a good tree converts again.
TEST( GPULayouts, MalformedSourceIsRefused )
{
	tinybvh::BVH_GPU g2;
	tinybvh::BVH4_GPU g4;
	tinybvh::BVH8_CWBVH g8;
	{
		SCOPED_TRACE( "BVH_GPU" );
		tbt::ExpectMalformedSourcesRefused( g2, [&]( const tinybvh::BVH& b ) { return g2.ConvertFrom( b ); } );
	}
	{
		SCOPED_TRACE( "BVH4_GPU" );
		tbt::ExpectMalformedSourcesRefused( g4, [&]( const tinybvh::BVH& b ) { return g4.ConvertFrom( b ); } );
	}
	{
		SCOPED_TRACE( "BVH8_CWBVH" );
		tbt::ExpectMalformedSourcesRefused( g8, [&]( const tinybvh::BVH& b ) { return g8.ConvertFrom( b ); } );
	}
}

TEST( GPULayouts, IndexedInputAndBuildForwards )
{
	const tbt::Shape s = tbt::Icosphere( 3 );
	const std::vector<float> p4 = s.Pos4();
	std::vector<bvhvec4> pos;
	for (size_t i = 0; i + 4 <= p4.size(); i += 4) pos.push_back( bvhvec4( p4[i], p4[i + 1], p4[i + 2], 0 ) );
	const std::vector<bvhvec4> verts = Flatten( s );
	tinybvh::BVH8_CWBVH g8;
	g8.Build( pos.data(), s.idx.data(), s.TriCount() );
	ASSERT_TRUE( ValidGPU( g8 ) );
	tinybvh::BVH4_GPU g4;
	g4.Build( verts.data(), (uint32_t)( verts.size() / 3 ) );
	ASSERT_TRUE( ValidGPU( g4 ) );
	tinybvh::BVH_GPU g2;
	g2.Build( tinybvh::bvhvec4slice( verts.data(), (uint32_t)verts.size() ) );
	ASSERT_TRUE( ValidGPU( g2 ) );
	// a ray from the centre hits the sphere once, in all three
	tinybvh::Ray a( bvhvec3( 0.01f, 0.02f, 0.03f ), bvhvec3( 0.3f, 0.5f, 0.7f ) ), b = a, c = a;
	g2.Intersect( a ), g4.Intersect( b ), g8.Intersect( c );
	EXPECT_LT( a.hit.t, 1e30f );
	EXPECT_NEAR( a.hit.t, b.hit.t, 1e-5f );
	EXPECT_NEAR( a.hit.t, c.hit.t, 1e-5f );
}

TEST( GPULayouts, CWBVHSaveLoad )
{
	TBT_LOAD_SCENE( mesh, "legocar" );
	tinybvh::BVH8_CWBVH g8;
	g8.Build( mesh.tris.data(), mesh.triCount );
	ASSERT_TRUE( ValidGPU( g8 ) );
	const std::string file = ::testing::TempDir() + "tinybvh_cwbvh_test.bin";
	ASSERT_TRUE( g8.Save( file.c_str() ) ) << g8.LastError();
	tinybvh::BVH8_CWBVH loaded;
	ASSERT_TRUE( loaded.Load( file.c_str(), mesh.tris.data(), mesh.triCount ) ) << loaded.LastError();
	ASSERT_TRUE( ValidGPU( loaded ) );
	const tbt::SceneBounds bounds = tbt::BoundsOf( tbt::Floats( mesh.tris ), mesh.triCount );
	const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( tbt::Floats( mesh.tris ), mesh.triCount, bounds, 5000, 3 );
	std::string why;
	EXPECT_TRUE( tbt::IdenticalHits( tbt::TraceClosest( g8, rays ), tbt::TraceClosest( loaded, rays ), &why ) ) << why;

	// stale: other vertices
	std::vector<bvhvec4> moved = mesh.tris;
	moved[5].x += 0.5f;
	tinybvh::BVH8_CWBVH stale;
	EXPECT_FALSE( stale.Load( file.c_str(), moved.data(), mesh.triCount ) );
	EXPECT_NE( std::string( stale.LastError() ).find( "other vertices" ), std::string::npos ) << stale.LastError();
	// missing, truncated, corrupt
	EXPECT_FALSE( stale.Load( ( file + ".missing" ).c_str(), mesh.tris.data(), mesh.triCount ) );
	std::string bytes;
	{
		std::ifstream in( file, std::ios::binary );
		bytes.assign( std::istreambuf_iterator<char>( in ), std::istreambuf_iterator<char>() );
	}
	{
		std::ofstream out( file, std::ios::binary );
		out.write( bytes.data(), (std::streamsize)( bytes.size() / 2 ) );
	}
	EXPECT_FALSE( stale.Load( file.c_str(), mesh.tris.data(), mesh.triCount ) );
	EXPECT_NE( std::string( stale.LastError() ).find( "truncated" ), std::string::npos ) << stale.LastError();
	// corrupt: the root's childBase, the first triangle's prim, the node count, a vertex coordinate
	// of the first triangle (structurally fine: only the checksum after the triangles catches it)
	const size_t headerBytes = 8 + 6 * 4 + 6 * 4 + 8, usedNodesAt = 8 + 4 * 4, firstTriAt = headerBytes + g8.usedNodes * 80 + 12;
	ASSERT_EQ( bytes.size(), headerBytes + g8.usedNodes * 80 + (size_t)g8.usedTris * sizeof( tinybvh::GPUTriangle ) + 8 );
	const size_t offsets[4] = { headerBytes + 16, firstTriAt, usedNodesAt, firstTriAt - 12 };
	const uint32_t values[4] = { 0xfffffff0u, 0xfffffff0u, 0x7fffffffu, 0x3f800001u };
	const char* expected[4] = { "corrupt", "corrupt", "truncated", "checksum" };
	for (int k = 0; k < 4; k++)
	{
		std::string corrupt = bytes;
		std::memcpy( &corrupt[offsets[k]], &values[k], 4 );
		{
			std::ofstream out( file, std::ios::binary );
			out.write( corrupt.data(), (std::streamsize)corrupt.size() );
		}
		EXPECT_FALSE( stale.Load( file.c_str(), mesh.tris.data(), mesh.triCount ) ) << k;
		EXPECT_NE( std::string( stale.LastError() ).find( expected[k] ), std::string::npos ) << k << ": " << stale.LastError();
	}
	tinybvh::Ray r( bvhvec3( 0, 0, 0 ), bvhvec3( 0, 0, 1 ) );
	stale.Intersect( r );  // an empty layout after a failed load: misses
	EXPECT_EQ( r.hit.t, 1e30f );
	std::remove( file.c_str() );
}

// ---- GPU TLAS ---------------------------------------------------------------------------------

// TLAS_GPU's CPU reference (the kernels' code) against the CPU TLAS: 40 instances of teapot and
// bunny_lowres, each in all three GPU layouts, rotated, scaled (some mirrored) and translated; the
// same answers from ConvertFrom and from Build; ray masks that leave out part of the instances.
TEST( GPUTLAS, CPUReferenceMatchesCPUTLAS )
{
	TBT_LOAD_SCENE( teapot, "teapot" );
	TBT_LOAD_SCENE( bunny, "bunny_lowres" );
	tbt::GPUTLASScene s;
	ASSERT_TRUE( s.Make( teapot.tris, bunny.tris, 40, 2024 ) );
	EXPECT_EQ( s.gpu.instCount, 40u );
	EXPECT_EQ( s.gpu.blasCount, 6u );
	const tbt::SceneBounds b = s.Bounds();
	const std::vector<tbt::ORay> rays = s.Rays( tbt::TestRayCount( 50000 ), 99 );
	const std::vector<tbt::TLASHit> want = tbt::TraceTLAS( s.cpu, rays );
	const std::vector<float> occT = tbt::TLASOcclusionDistances( want, b.extent, 5 );
	const std::vector<uint8_t> wantOcc = tbt::OccludedTLAS( s.cpu, rays, occT );
	tbt::CompareTLAS( "TLAS_GPU (ConvertFrom)", want, tbt::TraceTLAS( s.gpu, rays ), wantOcc, tbt::OccludedTLAS( s.gpu, rays, occT ), b );
	tbt::CompareTLAS( "TLAS_GPU (Build)", want, tbt::TraceTLAS( s.gpuBuilt, rays ), wantOcc, tbt::OccludedTLAS( s.gpuBuilt, rays, occT ), b );
	// masks: instances with mask bit (i % 3) only, rays with two of the three bits
	for (size_t i = 0; i < s.inst.size(); i++) s.inst[i].mask = 1u << ( i % 3 );
	s.cpu.Build( s.inst.data(), (uint32_t)s.inst.size(), s.cpuBlas, 6 );
	ASSERT_TRUE( s.gpu.ConvertFrom( s.cpu ) ) << s.gpu.LastError();
	const std::vector<tbt::TLASHit> masked = tbt::TraceTLAS( s.cpu, rays, 5 );
	tbt::CompareTLAS( "TLAS_GPU (mask 5)", masked, tbt::TraceTLAS( s.gpu, rays, 5 ), tbt::OccludedTLAS( s.cpu, rays, occT, 5 ),
		tbt::OccludedTLAS( s.gpu, rays, occT, 5 ), b );
	size_t masked1 = 0;
	for (const tbt::TLASHit& h : masked) masked1 += h.hit && h.inst % 3 == 1;
	EXPECT_EQ( masked1, 0u ) << "hits on instances the mask leaves out";
}

// 2000 instances of two small meshes (parts of teapot and bunny_lowres): a deeper TLAS, leaves of
// several instances (the TLAS builder makes one per instance; CombineLeafs then merges them where the
// SAH at c_int 1 gains), rays through many overlapping instance boxes.
TEST( GPUTLAS, ManyInstances )
{
	TBT_LOAD_SCENE( teapot, "teapot" );
	TBT_LOAD_SCENE( bunny, "bunny_lowres" );
	const std::vector<bvhvec4> a( teapot.tris.begin(), teapot.tris.begin() + 3 * 200 ), b( bunny.tris.begin(), bunny.tris.begin() + 3 * 150 );
	tbt::GPUTLASScene s;
	ASSERT_TRUE( s.Make( a, b, 2000, 77 ) );
	ASSERT_TRUE( s.cpu.CombineLeafs() ) << s.cpu.LastError();
	ASSERT_TRUE( s.gpu.ConvertFrom( s.cpu ) ) << s.gpu.LastError();
	uint32_t multi = 0;
	for (uint32_t i = 0; i < s.cpu.usedNodes; i++) multi += s.cpu.bvhNode[i].triCount > 1;
	EXPECT_GT( multi, 0u ) << "expected TLAS leaves of more than one instance";
	const tbt::SceneBounds bounds = s.Bounds();
	const std::vector<tbt::ORay> rays = s.Rays( tbt::TestRayCount( 20000 ), 3 );
	const std::vector<tbt::TLASHit> want = tbt::TraceTLAS( s.cpu, rays );
	const std::vector<float> occT = tbt::TLASOcclusionDistances( want, bounds.extent, 9 );
	tbt::CompareTLAS( "TLAS_GPU (2000 instances)", want, tbt::TraceTLAS( s.gpu, rays ), tbt::OccludedTLAS( s.cpu, rays, occT ),
		tbt::OccludedTLAS( s.gpu, rays, occT ), bounds );
}

// Rays that must miss (NaN / inf / zero direction), an empty TLAS, an empty BLAS, and the errors:
// a BLAS in a CPU layout, a blasIdx beyond the BLAS list, a source that is no TLAS.
TEST( GPUTLAS, BadRaysEmptyAndErrors )
{
	TBT_LOAD_SCENE( teapot, "teapot" );
	tbt::GPUTLASScene s;
	ASSERT_TRUE( s.Make( teapot.tris, teapot.tris, 6, 7 ) );
	const bvhvec3 c = ( s.cpu.aabbMin + s.cpu.aabbMax ) * 0.5f;
	const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
	const bvhvec3 origins[4] = { bvhvec3( nan, c.y, c.z ), bvhvec3( c.x, inf, c.z ), c, c };
	const bvhvec3 dirs[4] = { bvhvec3( 0, 0, 1 ), bvhvec3( 0, 0, 1 ), bvhvec3( nan, 0, 1 ), bvhvec3( 0, 0, 0 ) };
	for (int k = 0; k < 4; k++)
	{
		tinybvh::Ray r( origins[k], dirs[k] );
		r.D = dirs[k], r.O = origins[k];  // unnormalised, as given
		EXPECT_EQ( s.gpu.Intersect( r ), 0 ) << k;
		EXPECT_EQ( r.hit.t, 1e30f ) << k;
		EXPECT_FALSE( s.gpu.IsOccluded( r ) ) << k;
	}
	// empty TLAS; a TLAS over an empty BLAS
	tinybvh::BVH none, emptyTlas;
	none.Build( teapot.tris.data(), 0 );
	tinybvh::BVH_GPU emptyBlas;
	ASSERT_TRUE( emptyBlas.ConvertFrom( none ) );
	tinybvh::BVHBase* cpuList[1] = { &none };
	const tinybvh::BVHBase* gpuList[1] = { &emptyBlas };
	tinybvh::BLASInstance one( 0 );
	emptyTlas.Build( &one, 0, cpuList, 1 );
	tinybvh::TLAS_GPU g;
	ASSERT_TRUE( g.SetBLASes( gpuList, 1 ) && g.ConvertFrom( emptyTlas ) ) << g.LastError();
	tinybvh::Ray r( c, bvhvec3( 0, 0, 1 ) );
	EXPECT_EQ( g.Intersect( r ), 0 );
	EXPECT_FALSE( g.IsOccluded( r ) );
	tinybvh::BVH overEmpty;
	overEmpty.Build( &one, 1, cpuList, 1 );
	ASSERT_TRUE( g.ConvertFrom( overEmpty ) ) << g.LastError();
	g.Intersect( r );
	EXPECT_EQ( r.hit.t, 1e30f );
	// errors
	const tinybvh::BVHBase* cpuLayout[1] = { &s.mesh[0].bvh };
	EXPECT_FALSE( g.SetBLASes( cpuLayout, 1 ) );
	EXPECT_NE( std::string( g.LastError() ).find( "not a converted" ), std::string::npos ) << g.LastError();
	ASSERT_TRUE( g.SetBLASes( s.gpuBlas, 2 ) );
	EXPECT_FALSE( g.ConvertFrom( s.cpu ) );  // instances use BLASes 0..5
	EXPECT_NE( std::string( g.LastError() ).find( "blasIdx" ), std::string::npos ) << g.LastError();
	EXPECT_FALSE( g.ConvertFrom( s.mesh[0].bvh ) );
	EXPECT_NE( std::string( g.LastError() ).find( "not a TLAS" ), std::string::npos ) << g.LastError();
	g.Intersect( r );  // after a failed conversion: every ray misses
	EXPECT_EQ( r.hit.t, 1e30f );
}

} // namespace
