// test_kernels.cpp - the OpenCL kernels (kernels/*.cl through kernels/tinybvh_cl.h) on whatever
// device tinybvh_cl::Device picks (PoCL on this machine): for each layout, closest hit and
// occlusion of TINYBVH_TEST_RAYS (default 100k) rays per shared scene against BVH::Intersect /
// IsOccluded (disagreements settled by the brute-force oracle in double), plus the kernels against
// the layout's CPU reference; NaN / inf / zero-direction rays miss; a deep tree; an empty scene.
// The TLAS kernels against the CPU TLAS (40 instances over six BLASes in all three layouts, masks,
// leaves shared by two instances) and against the TLAS_GPU CPU reference; bad rays and an empty TLAS.
// Every test is skipped, with the reason, when no OpenCL device exists. The program is built once
// per process (PoCL also caches the compiled binary across processes).
// Throughput figures: TINYBVH_GPU_BENCH=1 runs Kernels.Throughput (primary / shadow / diffuse rays,
// per layout and through a one-instance TLAS, best of 5 interleaved runs by profiling events;
// TINYBVH_GPU_BENCH_SCENE picks the scene, samurai_monastry by default).
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <utility>

#include "gpu_checks.h"
#include "tinybvh_cl.h"

namespace
{

using tinybvh::bvhvec3;
using tinybvh::bvhvec4;

struct CL
{
	tinybvh_cl::Device dev;
	tinybvh_cl::Program prog;
	bool ok = false;
	std::string why;
};

CL& Shared()
{
	static CL* cl = [] {
		CL* c = new CL;
		if (!c->dev.Open()) c->why = c->dev.error;
		else if (!c->prog.Build( c->dev )) c->why = "building the kernels failed:\n" + c->prog.log;
		else
		{
			c->ok = true;
			std::printf( "[ opencl   ] %s (%s); program built in %.2f s\n", c->dev.name.c_str(), c->dev.platformName.c_str(), c->prog.buildSeconds );
		}
		return c;
	}();
	return *cl;
}

// No device: skip with the reason. A device whose build fails: a failure, with the log.
#define TBT_NEED_OPENCL()                                                          \
	do {                                                                           \
		if (!Shared().dev.device) GTEST_SKIP() << "no OpenCL device: " << Shared().why; \
		ASSERT_TRUE( Shared().ok ) << Shared().why;                                \
	} while (0)

std::vector<tinybvh::GPURay> ToGPU( const std::vector<tbt::ORay>& rays, const std::vector<float>* tmax = nullptr )
{
	std::vector<tinybvh::GPURay> out( rays.size() );
	for (size_t i = 0; i < rays.size(); i++) out[i] = tinybvh_cl::ToGPURay( tbt::ToRay( rays[i], tmax ? ( *tmax )[i] : 1e30f ) );
	return out;
}

std::vector<tbt::LibHit> AsLibHits( const std::vector<tinybvh::GPUHit>& h, float tmax = 1e30f )
{
	std::vector<tbt::LibHit> out( h.size() );
	for (size_t i = 0; i < h.size(); i++)
	{
		out[i].hit = h[i].prim != 0xffffffffu && h[i].t < tmax;
		out[i].t = h[i].t, out[i].u = h[i].u, out[i].v = h[i].v, out[i].prim = h[i].prim;
	}
	return out;
}

// The kernels of one layout on the ray set: checked against the BVH (through the oracle) and compared
// with the layout's CPU reference (the same code: differences can only come from the device
// compiler's float arithmetic; they are counted and must stay rare).
template <class Layout> void CheckKernels( const std::string& what, const Layout& layout, const tbt::GPURaySet& set )
{
	CL& cl = Shared();
	tinybvh_cl::Scene gpu;
	ASSERT_TRUE( gpu.Upload( cl.dev, layout ) ) << gpu.error;
	const std::vector<tinybvh::GPURay> in = ToGPU( set.rays ), inOcc = ToGPU( set.rays, &set.occT );
	std::vector<tinybvh::GPUHit> hits( in.size() );
	std::vector<uint32_t> flags( in.size() );
	double msClosest = 0, msOcc = 0;
	ASSERT_TRUE( gpu.Trace( cl.dev, cl.prog, in.data(), (uint32_t)in.size(), hits.data(), &msClosest ) ) << gpu.error;
	ASSERT_TRUE( gpu.Occluded( cl.dev, cl.prog, inOcc.data(), (uint32_t)inOcc.size(), flags.data(), &msOcc ) ) << gpu.error;
	const std::vector<tbt::LibHit> got = AsLibHits( hits );
	std::vector<uint8_t> occ( flags.size() );
	for (size_t i = 0; i < flags.size(); i++) occ[i] = flags[i] ? 1 : 0;
	set.Check( what + " (kernel)", got, occ );

	// against the CPU reference of the same layout
	const std::vector<tbt::LibHit> cpu = tbt::TraceClosest( layout, set.rays );
	const std::vector<uint8_t> cpuOcc = tbt::TraceOccluded( layout, set.rays, set.occT );
	size_t differ = 0, occDiffer = 0;
	for (size_t i = 0; i < in.size(); i++)
	{
		differ += cpu[i].hit != got[i].hit || ( got[i].hit && ( cpu[i].prim != got[i].prim || std::fabs( cpu[i].t - got[i].t ) > set.tol.tolT ) );
		occDiffer += cpuOcc[i] != occ[i];
	}
	EXPECT_LE( differ, in.size() / 1000 ) << what << ": kernel and CPU reference differ too often";
	EXPECT_LE( occDiffer, in.size() / 1000 ) << what << ": kernel and CPU reference differ too often";
	std::printf( "[ kernel   ] %s: closest %.1f ms, occluded %.1f ms; vs CPU reference: %zu / %zu rays differ\n", what.c_str(),
		msClosest, msOcc, differ, occDiffer );
}

void CheckAllKernels( const std::string& scene, const tbt::GPULayouts& l, const tbt::GPURaySet& set )
{
	l.ForEach( [&]( const char* name, const auto& layout ) { CheckKernels( scene + " " + name, layout, set ); } );
}

class KernelScenes : public ::testing::TestWithParam<std::string>
{
};

TEST_P( KernelScenes, KernelsMatchBVH )
{
	TBT_NEED_OPENCL();
	const std::string name = GetParam();
	TBT_LOAD_SCENE( mesh, name );
	tbt::GPULayouts l;
	ASSERT_TRUE( l.Make( mesh.tris ) );
	const tbt::GPURaySet set( l, tbt::MakeSceneRays( l.Verts(), l.TriCount(), l.Bounds(), tbt::TestRayCount( 100000 ), 2468 ), 13 );
	CheckAllKernels( name, l, set );
}

INSTANTIATE_TEST_SUITE_P( Scenes, KernelScenes, ::testing::ValuesIn( tbt::SceneNames() ),
	[]( const ::testing::TestParamInfo<std::string>& info ) { return info.param; } );

// Rays that must miss, straight into the kernels (GPURay is not normalised: a zero direction
// arrives as zero), on a scene where every sane ray from the origin would hit.
TEST( Kernels, BadRaysMissAndEmptySceneMisses )
{
	TBT_NEED_OPENCL();
	CL& cl = Shared();
	TBT_LOAD_SCENE( mesh, "bunny_lowres" );
	tbt::GPULayouts l;
	ASSERT_TRUE( l.Make( mesh.tris ) );
	const tinybvh::BVH& bvh = l.bvh;
	const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
	const bvhvec3 c = ( bvh.aabbMin + bvh.aabbMax ) * 0.5f;
	const float bad[][6] = { { nan, c.y, c.z, 0, 0, 1 }, { c.x, c.y, c.z, nan, 0, 1 }, { c.x, inf, c.z, 0, 0, 1 }, { c.x, c.y, c.z, 0, 0, 0 },
		{ c.x, c.y, c.z, -inf, 0, 0 }, { c.x, c.y, c.z, nan, nan, nan }, { -inf, -inf, -inf, 1, 1, 1 } };
	std::vector<tinybvh::GPURay> rays;
	for (const auto& b : bad) rays.push_back( tinybvh::GPURay{ b[0], b[1], b[2], 1e30f, b[3], b[4], b[5], 0 } );
	auto checkMiss = [&]( const char* what, tinybvh_cl::Scene& s ) {
		std::vector<tinybvh::GPUHit> hits( rays.size() );
		std::vector<uint32_t> occ( rays.size() );
		ASSERT_TRUE( s.Trace( cl.dev, cl.prog, rays.data(), (uint32_t)rays.size(), hits.data() ) ) << s.error;
		ASSERT_TRUE( s.Occluded( cl.dev, cl.prog, rays.data(), (uint32_t)rays.size(), occ.data() ) ) << s.error;
		for (size_t i = 0; i < rays.size(); i++)
		{
			EXPECT_EQ( hits[i].prim, 0xffffffffu ) << what << " ray " << i;
			EXPECT_EQ( hits[i].t, 1e30f ) << what << " ray " << i;
			EXPECT_EQ( occ[i], 0u ) << what << " ray " << i;
		}
	};
	tinybvh_cl::Scene s2, s4, s8;
	ASSERT_TRUE( s2.Upload( cl.dev, l.g2 ) && s4.Upload( cl.dev, l.g4 ) && s8.Upload( cl.dev, l.g8 ) );
	checkMiss( "BVH_GPU", s2 ), checkMiss( "BVH4_GPU", s4 ), checkMiss( "CWBVH", s8 );

	// the empty scene: every ray misses, none of the kernels reads out of bounds
	tinybvh::BVH none;
	none.Build( mesh.tris.data(), 0 );
	tinybvh::BVH_GPU e2;
	tinybvh::BVH4_GPU e4;
	tinybvh::BVH8_CWBVH e8;
	ASSERT_TRUE( e2.ConvertFrom( none ) && e4.ConvertFrom( none ) && e8.ConvertFrom( none ) );
	rays.push_back( tinybvh::GPURay{ c.x, c.y, c.z, 1e30f, 0, 0, 1, 0 } );
	tinybvh_cl::Scene t2, t4, t8;
	ASSERT_TRUE( t2.Upload( cl.dev, e2 ) && t4.Upload( cl.dev, e4 ) && t8.Upload( cl.dev, e8 ) );
	checkMiss( "empty BVH_GPU", t2 ), checkMiss( "empty BVH4_GPU", t4 ), checkMiss( "empty CWBVH", t8 );
}

// A tree as deep as the builder makes them (triangles halving in size), traced to its deepest
// leaves: the kernels' fixed stacks hold.
// A tree as deep as the builder makes them, traced to its deepest leaves: the fixed stacks hold.
TEST( Kernels, DeepTree )
{
	TBT_NEED_OPENCL();
	tbt::GPULayouts l;
	ASSERT_TRUE( l.Make( tbt::DeepSoup() ) );
	CheckAllKernels( "deep", l, tbt::GPURaySet( l, tbt::DeepSoupRays( l, 4000 ), 5 ) );
}

// Build errors name the file and line they are in: a kernel source with an error, and the #line
// map of the shared blocks back into tiny_bvh.h.
TEST( Kernels, BuildLogNamesFileAndLine )
{
	TBT_NEED_OPENCL();
	CL& cl = Shared();
	const std::string dir = ::testing::TempDir() + "tinybvh_bad_kernels";
	ASSERT_EQ( std::system( ( "mkdir -p '" + dir + "'" ).c_str() ), 0 );
	const std::string src = tinybvh_cl::KernelDir();
	std::string prelude, kernels;
	ASSERT_TRUE( tinybvh_cl::ReadFile( src + "/tinybvh_prelude.cl", prelude ) && tinybvh_cl::ReadFile( src + "/tinybvh_kernels.cl", kernels ) );
	const size_t at = kernels.find( "hits[i] = hit;" );
	ASSERT_NE( at, std::string::npos );
	kernels.replace( at, 14, "hits[i] = oops;" );
	size_t line = 1;
	for (size_t i = 0; i < at; i++) line += kernels[i] == '\n';
	{
		std::ofstream( dir + "/tinybvh_prelude.cl" ) << prelude;
		std::ofstream( dir + "/tinybvh_kernels.cl" ) << kernels;
	}
	const std::string header = tinybvh_cl::HeaderFile();
	setenv( "TINYBVH_KERNELS", dir.c_str(), 1 ), setenv( "TINYBVH_HEADER", header.c_str(), 1 );
	tinybvh_cl::Program bad;
	EXPECT_FALSE( bad.Build( cl.dev ) );
	const std::string where = "tinybvh_kernels.cl:" + std::to_string( line );
	EXPECT_NE( bad.log.find( where ), std::string::npos ) << "expected '" << where << "' in:\n" << bad.log;
	EXPECT_NE( bad.log.find( "oops" ), std::string::npos ) << bad.log;
	setenv( "TINYBVH_KERNELS", ( dir + "/missing" ).c_str(), 1 );
	EXPECT_FALSE( bad.Build( cl.dev ) );
	EXPECT_NE( bad.log.find( "cannot read the kernels" ), std::string::npos ) << bad.log;
	unsetenv( "TINYBVH_KERNELS" ), unsetenv( "TINYBVH_HEADER" );

	// the #line of each shared block points at its first line in tiny_bvh.h
	std::string source, why, text;
	ASSERT_TRUE( tinybvh_cl::Program::Source( source, why ) ) << why;
	ASSERT_TRUE( tinybvh_cl::ReadFile( header, text ) );
	std::vector<std::string> lines( 1 );
	for (char ch : text) if (ch == '\n') lines.emplace_back(); else lines.back() += ch;
	int checked = 0;
	for (size_t p = source.find( "#line " ); p != std::string::npos; p = source.find( "#line ", p + 1 ))
	{
		const size_t eol = source.find( '\n', p );
		const std::string directive = source.substr( p, eol - p );
		if (directive.find( "tiny_bvh.h" ) == std::string::npos) continue;
		const int n = std::atoi( directive.c_str() + 6 );
		const std::string next = source.substr( eol + 1, source.find( '\n', eol + 1 ) - eol - 1 );
		ASSERT_GT( n, 0 );
		EXPECT_EQ( lines[(size_t)n - 1], next ) << directive;
		checked++;
	}
	EXPECT_EQ( checked, 2 );
}

// $TINYBVH_CL_DEVICE picks a device by a part of its name, and says so when none matches.
TEST( Kernels, DeviceChoiceByName )
{
	TBT_NEED_OPENCL();
	const std::string name = Shared().dev.name;
	setenv( "TINYBVH_CL_DEVICE", "no-such-opencl-device", 1 );
	tinybvh_cl::Device none;
	EXPECT_FALSE( none.Open() );
	EXPECT_NE( none.error.find( "no OpenCL device matches" ), std::string::npos ) << none.error;
	setenv( "TINYBVH_CL_DEVICE", name.substr( 0, std::min<size_t>( name.size(), 6 ) ).c_str(), 1 );
	tinybvh_cl::Device picked;
	EXPECT_TRUE( picked.Open() ) << picked.error;
	EXPECT_EQ( picked.name.substr( 0, 6 ), name.substr( 0, 6 ) );
	unsetenv( "TINYBVH_CL_DEVICE" );
}

// $TINYBVH_CL_CACHE: the second build loads the binary the first stored, and its kernels work.
TEST( Kernels, ProgramBinaryCache )
{
	TBT_NEED_OPENCL();
	CL& cl = Shared();
	const std::string dir = ::testing::TempDir() + "tinybvh_cl_cache_test";
	ASSERT_EQ( std::system( ( "rm -rf '" + dir + "' && mkdir -p '" + dir + "'" ).c_str() ), 0 );
	const char* before = std::getenv( "TINYBVH_CL_CACHE" );
	const std::string saved = before ? before : "";
	setenv( "TINYBVH_CL_CACHE", dir.c_str(), 1 );
	tinybvh_cl::Program first, second;
	ASSERT_TRUE( first.Build( cl.dev ) ) << first.log;
	EXPECT_FALSE( first.fromCache );
	ASSERT_TRUE( second.Build( cl.dev ) ) << second.log;
	EXPECT_TRUE( second.fromCache );
	if (before) setenv( "TINYBVH_CL_CACHE", saved.c_str(), 1 );
	else unsetenv( "TINYBVH_CL_CACHE" );
	TBT_LOAD_SCENE( mesh, "teapot" );
	tinybvh::BVH8_CWBVH g8;
	g8.Build( mesh.tris.data(), mesh.triCount );
	const tbt::SceneBounds bounds = tbt::BoundsOf( tbt::Floats( mesh.tris ), mesh.triCount );
	const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( tbt::Floats( mesh.tris ), mesh.triCount, bounds, 2000, 8 );
	const std::vector<tinybvh::GPURay> in = ToGPU( rays );
	std::vector<tinybvh::GPUHit> hits( in.size() );
	tinybvh_cl::Scene s;
	ASSERT_TRUE( s.Upload( cl.dev, g8 ) && s.Trace( cl.dev, second, in.data(), (uint32_t)in.size(), hits.data() ) ) << s.error;
	const std::vector<tbt::LibHit> cpu = tbt::TraceClosest( g8, rays ), gpu = AsLibHits( hits );
	size_t same = 0;
	for (size_t i = 0; i < rays.size(); i++) same += cpu[i].hit == gpu[i].hit && ( !cpu[i].hit || cpu[i].prim == gpu[i].prim );
	EXPECT_GE( same, rays.size() - 2 );
	std::system( ( "rm -rf '" + dir + "'" ).c_str() );
}

// ---- throughput (only with TINYBVH_GPU_BENCH=1; no assertions on speed) ------------------------

struct Rng
{
	uint64_t s;
	float Next() { s ^= s << 13, s ^= s >> 7, s ^= s << 17; return (float)( ( s >> 40 ) & 0xffffff ) / 16777216.0f; }
};

// The bench rays on a scene: primary rays of a pinhole camera looking at the centre of the bounds from
// the one of 8 candidate viewpoints (around the centre, at two heights) that sees the most geometry;
// shadow rays from their hits to a point light above the centre, diffuse rays into the cosine
// hemisphere there.
struct BenchRays
{
	std::vector<tinybvh::Ray> primary, shadow, diffuse;
};
BenchRays MakeBenchRays( const tbx::Mesh& mesh, const tinybvh::BVH& bvh )
{
	BenchRays out;
	std::vector<tinybvh::Ray>&primary = out.primary, &shadow = out.shadow, &diffuse = out.diffuse;
	const bvhvec3 lo = bvh.aabbMin, hi = bvh.aabbMax, c = ( lo + hi ) * 0.5f, ext = hi - lo;
	auto camera = [&]( const bvhvec3& eye, int W, int H ) {
		const bvhvec3 fwd = tinybvh::tinybvh_normalize( c - eye ), right = tinybvh::tinybvh_normalize( tinybvh::tinybvh_cross( fwd, bvhvec3( 0, 1, 0 ) ) );
		const bvhvec3 up = tinybvh::tinybvh_cross( right, fwd );
		std::vector<tinybvh::Ray> rays;
		for (int y = 0; y < H; y++) for (int x = 0; x < W; x++)
			rays.emplace_back( eye, fwd + right * ( ( x + 0.5f ) / W * 2 - 1 ) * 1.2f + up * ( 1 - ( y + 0.5f ) / H * 2 ) * 0.8f );
		size_t hits = 0;
		for (tinybvh::Ray& r : rays) bvh.Intersect( r ), hits += r.hit.t < 1e30f;
		return std::make_pair( hits, rays );
	};
	bvhvec3 eye = c;
	size_t most = 0;
	for (int k = 0; k < 8; k++)
	{
		const float dx = ( k & 1 ) ? 0.3f : -0.3f, dz = ( k & 2 ) ? 0.3f : -0.3f, dy = ( k & 4 ) ? 0.2f : 0.05f;
		const bvhvec3 e = c + bvhvec3( dx * ext.x, dy * ext.y, dz * ext.z );
		const size_t h = camera( e, 48, 32 ).first;
		if (h > most) most = h, eye = e;
	}
	primary = camera( eye, 384, 256 ).second;
	const bvhvec3 light = c + bvhvec3( 0.1f * ext.x, 0.45f * ext.y, 0.05f * ext.z );
	Rng rng{ 0x9e3779b97f4a7c15ull };
	for (const tinybvh::Ray& r : primary)
	{
		if (!( r.hit.t < 1e30f )) continue;
		const bvhvec4* t = &mesh.tris[r.hit.prim * 3];
		bvhvec3 n = tinybvh::tinybvh_normalize( tinybvh::tinybvh_cross( bvhvec3( t[1] ) - bvhvec3( t[0] ), bvhvec3( t[2] ) - bvhvec3( t[0] ) ) );
		if (tinybvh::tinybvh_dot( n, r.D ) > 0) n = n * -1.0f;
		const bvhvec3 P = r.O + r.D * r.hit.t + n * ( 1e-4f * tinybvh::tinybvh_length( ext ) );
		const bvhvec3 L = light - P;
		shadow.emplace_back( P, L, tinybvh::tinybvh_length( L ) * 0.999f );
		const float r1 = rng.Next(), r2 = rng.Next(), phi = 6.2831853f * r1, sr = std::sqrt( r2 );
		const bvhvec3 a = std::fabs( n.x ) > 0.9f ? bvhvec3( 0, 1, 0 ) : bvhvec3( 1, 0, 0 );
		const bvhvec3 tu = tinybvh::tinybvh_normalize( tinybvh::tinybvh_cross( n, a ) ), tv = tinybvh::tinybvh_cross( n, tu );
		diffuse.emplace_back( P, tu * ( std::cos( phi ) * sr ) + tv * ( std::sin( phi ) * sr ) + n * std::sqrt( 1 - r2 ) );
	}
	for (tinybvh::Ray& r : primary) r.hit = tinybvh::Intersection(), r.hit.t = 1e30f;
	return out;
}

bool BenchOn()
{
	const char* on = std::getenv( "TINYBVH_GPU_BENCH" );
	return on && *on && *on != '0';
}
std::string BenchScene()
{
	const char* sceneEnv = std::getenv( "TINYBVH_GPU_BENCH_SCENE" );
	return sceneEnv && *sceneEnv ? sceneEnv : "samurai_monastry";
}

// Best-of-5 kernel times (after a warm-up round) of several uploaded layouts taking turns on the same
// rays, so that load from other processes affects them alike; MRays/s per scene.
std::vector<double> BestMRays( CL& cl, tinybvh_cl::Scene* scenes, int count, const std::vector<tinybvh::Ray>& rays, bool occlusion )
{
	std::vector<tinybvh::GPURay> in;
	for (const tinybvh::Ray& r : rays) in.push_back( tinybvh_cl::ToGPURay( r ) );
	std::vector<double> best( count, 1e30 ), mrays( count, 0 );
	for (int k = 0; k < count; k++)
		if (!scenes[k].Prepare( cl.dev, in.data(), (uint32_t)in.size(), scenes[k].HitSize() )) { ADD_FAILURE() << scenes[k].error; return mrays; }
	for (int round = 0; round < 6; round++) for (int k = 0; k < count; k++)
	{
		double ms = 0;
		const int kind = scenes[k].kind;
		if (!scenes[k].Launch( cl.dev, occlusion ? cl.prog.occluded[kind] : cl.prog.trace[kind], (uint32_t)in.size(), &ms )) { ADD_FAILURE() << scenes[k].error; return mrays; }
		if (round > 0 && ms < best[k]) best[k] = ms;
	}
	for (int k = 0; k < count; k++) mrays[k] = in.size() / ( best[k] * 1e-3 ) * 1e-6;
	return mrays;
}

TEST( Kernels, Throughput )
{
	if (!BenchOn()) GTEST_SKIP() << "set TINYBVH_GPU_BENCH=1 to measure MRays/s";
	TBT_NEED_OPENCL();
	CL& cl = Shared();
	const std::string name = BenchScene();
	TBT_LOAD_SCENE( mesh, name );
	tbt::GPULayouts l;
	ASSERT_TRUE( l.Make( mesh.tris ) );
	const BenchRays bench = MakeBenchRays( mesh, l.bvh );
	const std::vector<tinybvh::Ray>&primary = bench.primary, &shadow = bench.shadow, &diffuse = bench.diffuse;

	struct Set { const char* name; const std::vector<tinybvh::Ray>* rays; bool occlusion; } sets[3] = {
		{ "primary", &primary, false }, { "shadow", &shadow, true }, { "diffuse", &diffuse, false } };
	std::printf( "[ bench    ] %s, %u triangles, device %s\n", name.c_str(), mesh.triCount, cl.dev.name.c_str() );
	std::printf( "[ bench    ] %-8s %8s %12s %12s %12s   (MRays/s: best of 5 interleaved runs, profiling events)\n", "rays", "count", "BVH_GPU", "BVH4_GPU", "CWBVH" );
	tinybvh_cl::Scene s[3];
	ASSERT_TRUE( s[0].Upload( cl.dev, l.g2 ) && s[1].Upload( cl.dev, l.g4 ) && s[2].Upload( cl.dev, l.g8 ) );
	for (const Set& set : sets)
	{
		const std::vector<double> mrays = BestMRays( cl, s, 3, *set.rays, set.occlusion );
		std::printf( "[ bench    ] %-8s %8zu %12.2f %12.2f %12.2f\n", set.name, set.rays->size(), mrays[0], mrays[1], mrays[2] );
	}

	// the TLAS kernel against the BLAS kernel on the same geometry: one identity instance of the
	// scene over a BVH_GPU and over a CWBVH BLAS
	tinybvh::BLASInstance inst[2] = { tinybvh::BLASInstance( 0 ), tinybvh::BLASInstance( 0 ) };
	tinybvh::BVHBase* blas2[1] = { &l.g2 };
	tinybvh::BVHBase* blas8[1] = { &l.g8 };
	tinybvh::TLAS_GPU t2, t8;
	ASSERT_TRUE( t2.Build( &inst[0], 1, blas2, 1 ) && t8.Build( &inst[1], 1, blas8, 1 ) ) << t2.LastError() << t8.LastError();
	tinybvh_cl::Scene st[4];
	ASSERT_TRUE( st[0].Upload( cl.dev, l.g2 ) && st[1].Upload( cl.dev, t2 ) && st[2].Upload( cl.dev, l.g8 ) && st[3].Upload( cl.dev, t8 ) );
	std::printf( "[ bench    ] %-8s %8s %12s %12s %12s %12s   (TLAS: one identity instance)\n", "rays", "count", "BVH_GPU", "TLAS>BVH_GPU",
		"CWBVH", "TLAS>CWBVH" );
	for (const Set& set : sets)
	{
		const std::vector<double> m = BestMRays( cl, st, 4, *set.rays, set.occlusion );
		std::printf( "[ bench    ] %-8s %8zu %12.2f %12.2f %12.2f %12.2f\n", set.name, set.rays->size(), m[0], m[1], m[2], m[3] );
	}
}

// ---- GPU TLAS ---------------------------------------------------------------------------------

// The TLAS kernels (trace_tlas / occluded_tlas) against the CPU TLAS: 40 instances of teapot and
// bunny_lowres (six BLASes: both meshes in all three GPU layouts), rotated, scaled (some mirrored)
// and translated; all instances, then a ray mask that leaves a third of them out, then leaves shared
// by two instances (every fourth instance's transform given to the next, with the same mesh in
// another layout: equal boxes no split can tell apart), one of each pair masked out, so a leaf must be
// searched past its first instance and to its last; and against the TLAS_GPU CPU reference (the same
// code: differences only from the device compiler's arithmetic).
TEST( Kernels, TLASMatchesCPUTLAS )
{
	TBT_NEED_OPENCL();
	CL& cl = Shared();
	TBT_LOAD_SCENE( teapot, "teapot" );
	TBT_LOAD_SCENE( bunny, "bunny_lowres" );
	tbt::GPUTLASScene s;
	ASSERT_TRUE( s.Make( teapot.tris, bunny.tris, 40, 2024 ) );
	const tbt::SceneBounds b = s.Bounds();
	const std::vector<tbt::ORay> rays = s.Rays( tbt::TestRayCount( 100000 ), 31 );
	for (const int pass : { 0, 1, 2 })
	{
		const uint32_t mask = pass == 1 ? 5u : pass == 2 ? 0xFFFEu : 0xFFFFu;
		if (pass > 0)
		{
			for (size_t i = 0; i < s.inst.size(); i++) s.inst[i].mask = pass == 1 ? 1u << ( i % 3 ) : 0xFFFFu;
			if (pass == 2)
				for (size_t i = 0; i + 1 < s.inst.size(); i += 4)
				{
					const uint32_t mesh = s.inst[i].blasIdx / 3;
					s.inst[i + 1].blasIdx = mesh * 3 + ( s.inst[i].blasIdx + 1 ) % 3;
					s.inst[i + 1].transform = s.inst[i].transform;
					s.inst[i + ( i / 4 ) % 2].mask = 1;  // the ray mask skips the first of one pair, the second of the next
				}
			s.cpu.Build( s.inst.data(), (uint32_t)s.inst.size(), s.cpuBlas, 6 );
			ASSERT_TRUE( s.gpu.ConvertFrom( s.cpu ) ) << s.gpu.LastError();
		}
		if (pass == 2)  // the pass tests what it claims: some leaf holds more than one instance
		{
			uint64_t leaves = 0, shared = 0;
			tbt::CountLeafSharing( s.cpu, leaves, shared, []( uint64_t, uint64_t ) {} );
			ASSERT_GT( shared, 0u ) << "no TLAS leaf holds two instances";
			std::printf( "[ gpu tlas ] %llu instances share a TLAS leaf with an earlier one (%llu leaves)\n",
				(unsigned long long)shared, (unsigned long long)leaves );
		}
		const std::vector<tbt::TLASHit> want = tbt::TraceTLAS( s.cpu, rays, mask ), ref = tbt::TraceTLAS( s.gpu, rays, mask );
		const std::vector<float> occT = tbt::TLASOcclusionDistances( want, b.extent, 17 );
		const std::vector<uint8_t> wantOcc = tbt::OccludedTLAS( s.cpu, rays, occT, mask ), refOcc = tbt::OccludedTLAS( s.gpu, rays, occT, mask );
		std::vector<tinybvh::GPURay> in = ToGPU( rays ), inOcc = ToGPU( rays, &occT );
		for (size_t i = 0; i < in.size(); i++) in[i].mask = inOcc[i].mask = mask;
		tinybvh_cl::Scene g;
		ASSERT_TRUE( g.Upload( cl.dev, s.gpu ) ) << g.error;
		std::vector<tinybvh::GPUInstHit> hits( in.size() );
		std::vector<uint32_t> flags( in.size() );
		double msClosest = 0, msOcc = 0;
		ASSERT_TRUE( g.Trace( cl.dev, cl.prog, in.data(), (uint32_t)in.size(), hits.data(), &msClosest ) ) << g.error;
		ASSERT_TRUE( g.Occluded( cl.dev, cl.prog, inOcc.data(), (uint32_t)inOcc.size(), flags.data(), &msOcc ) ) << g.error;
		std::vector<tbt::TLASHit> got( in.size() );
		std::vector<uint8_t> gotOcc( in.size() );
		size_t refDiffer = 0;
		for (size_t i = 0; i < in.size(); i++)
		{
			const tinybvh::GPUInstHit& h = hits[i];
			if (h.hit.prim != 0xffffffffu) got[i].hit = true, got[i].t = h.hit.t, got[i].prim = h.hit.prim, got[i].inst = h.inst;
			gotOcc[i] = flags[i] ? 1 : 0;
			refDiffer += got[i].hit != ref[i].hit || ( got[i].hit && ( got[i].inst != ref[i].inst || got[i].prim != ref[i].prim ) ) || gotOcc[i] != refOcc[i];
		}
		const std::string what = "TLAS kernel (mask " + std::to_string( mask ) + ( pass == 2 ? ", shared leaves)" : ")" );
		tbt::CompareTLAS( what, want, got, wantOcc, gotOcc, b );
		EXPECT_LE( refDiffer, in.size() / 1000 ) << what << ": kernel and CPU reference differ too often";
		std::printf( "[ kernel   ] %s: closest %.1f ms, occluded %.1f ms; vs CPU reference: %zu rays differ\n", what.c_str(), msClosest, msOcc, refDiffer );
	}
}

// Rays that must miss through the TLAS kernels; an empty TLAS.
TEST( Kernels, TLASBadRaysAndEmpty )
{
	TBT_NEED_OPENCL();
	CL& cl = Shared();
	TBT_LOAD_SCENE( teapot, "teapot" );
	tbt::GPUTLASScene s;
	ASSERT_TRUE( s.Make( teapot.tris, teapot.tris, 6, 7 ) );
	const bvhvec3 c = ( s.cpu.aabbMin + s.cpu.aabbMax ) * 0.5f;
	const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
	const float bad[][6] = { { nan, c.y, c.z, 0, 0, 1 }, { c.x, c.y, c.z, nan, 0, 1 }, { c.x, inf, c.z, 0, 0, 1 }, { c.x, c.y, c.z, 0, 0, 0 },
		{ c.x, c.y, c.z, -inf, 0, 0 } };
	std::vector<tinybvh::GPURay> rays;
	for (const auto& r : bad) rays.push_back( tinybvh::GPURay{ r[0], r[1], r[2], 1e30f, r[3], r[4], r[5], 0xffffffffu } );
	auto checkMiss = [&]( const char* what, const tinybvh::TLAS_GPU& tlas ) {
		tinybvh_cl::Scene g;
		ASSERT_TRUE( g.Upload( cl.dev, tlas ) ) << g.error;
		std::vector<tinybvh::GPUInstHit> hits( rays.size() );
		std::vector<uint32_t> occ( rays.size() );
		ASSERT_TRUE( g.Trace( cl.dev, cl.prog, rays.data(), (uint32_t)rays.size(), hits.data() ) ) << g.error;
		ASSERT_TRUE( g.Occluded( cl.dev, cl.prog, rays.data(), (uint32_t)rays.size(), occ.data() ) ) << g.error;
		for (size_t i = 0; i < rays.size(); i++)
		{
			EXPECT_EQ( hits[i].hit.prim, 0xffffffffu ) << what << " ray " << i;
			EXPECT_EQ( hits[i].inst, 0xffffffffu ) << what << " ray " << i;
			EXPECT_EQ( hits[i].hit.t, 1e30f ) << what << " ray " << i;
			EXPECT_EQ( occ[i], 0u ) << what << " ray " << i;
		}
	};
	checkMiss( "TLAS", s.gpu );
	tinybvh::BVH emptyTlas;
	tinybvh::BLASInstance none( 0 );
	emptyTlas.Build( &none, 0, s.cpuBlas, 6 );
	tinybvh::TLAS_GPU empty;
	ASSERT_TRUE( empty.SetBLASes( s.gpuBlas, 6 ) && empty.ConvertFrom( emptyTlas ) ) << empty.LastError();
	rays.push_back( tinybvh::GPURay{ c.x, c.y, c.z, 1e30f, 0, 0, 1, 0xffffffffu } );
	checkMiss( "empty TLAS", empty );
}

} // namespace
