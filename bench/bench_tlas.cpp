// bench_tlas.cpp - tinybvh_bench_tlas: TLAS build times, TLAS traversal against the same triangles
// baked into one BVH, and tinybvh's TLAS (over BLASes in every CPU layout) against Embree's instancing
// on the same rays. Every traversal system is validated against Embree ray by ray before any figure
// is printed; the program exits 1 when one disagrees (see bench/README.md).
#define TINYBVH_IMPLEMENTATION
#include "tiny_bvh.h"

#include <embree3/rtcore.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "mesh.h"
#include "paths.h"
#include "timer.h"

using namespace tinybvh;

namespace
{

struct Options
{
	std::string scene = "bunny_lowres";
	int grid = 8;                                   // grid x grid instances are traced
	std::vector<uint32_t> buildCounts = { 1000, 100000 };
	unsigned threads = 2;                           // TLAS build threads
	int width = 640, height = 400, repeat = 5;
	double maxMismatch = 0.001;
};

const char* kUsage =
	"usage: tinybvh_bench_tlas [options]\n"
	"TLAS build times, TLAS vs the same triangles baked into one BVH, and tinybvh's TLAS (BLASes in each\n"
	"CPU layout) vs Embree's instancing, single thread, same rays, validated against Embree first.\n"
	"  --scene S          the instanced mesh: a name under shared/scenes or a path (default bunny_lowres)\n"
	"  --grid G           G x G instances, randomly rotated, on a grid seen from above (default 8)\n"
	"  --build N,N        instance counts of the TLAS build timing (default 1000,100000)\n"
	"  --threads N        TLAS build threads (default 2)\n"
	"  --width W --height H   primary rays (default 640 x 400)\n"
	"  --repeat N         timed passes, best reported (default 5)\n"
	"  --quick            the ctest mode: grid 4, 160 x 100 rays, builds of 1000 and 10000, repeat 1\n"
	"  --max-mismatch F   fraction of rays that may disagree with Embree (default 0.001)\n"
	"Exit codes: 0 fine, 1 validation failed, 2 bad usage or unreadable scene, 3 Embree error.\n";

// Thread CPU time: time the thread was descheduled on a shared machine does not count.
double CpuSeconds()
{
	timespec t;
	clock_gettime( CLOCK_THREAD_CPUTIME_ID, &t );
	return t.tv_sec + t.tv_nsec * 1e-9;
}
double WallSeconds() { return std::chrono::duration<double>( std::chrono::steady_clock::now().time_since_epoch() ).count(); }

bool ParseArgs( int argc, char** argv, Options& o )
{
	for (int i = 1; i < argc; i++)
	{
		const std::string a = argv[i];
		const bool more = i + 1 < argc;
		if (a == "--help") { std::printf( "%s", kUsage ); std::exit( 0 ); }
		else if (a == "--quick") o.grid = 4, o.width = 160, o.height = 100, o.buildCounts = { 1000, 10000 }, o.repeat = 1;
		else if (a == "--scene" && more) o.scene = argv[++i];
		else if (a == "--grid" && more) o.grid = std::atoi( argv[++i] );
		else if (a == "--threads" && more) o.threads = (unsigned)std::atoi( argv[++i] );
		else if (a == "--width" && more) o.width = std::atoi( argv[++i] );
		else if (a == "--height" && more) o.height = std::atoi( argv[++i] );
		else if (a == "--repeat" && more) o.repeat = std::atoi( argv[++i] );
		else if (a == "--max-mismatch" && more) o.maxMismatch = std::atof( argv[++i] );
		else if (a == "--build" && more)
		{
			o.buildCounts.clear();
			for (const char* p = argv[++i]; *p;)
			{
				char* end;
				const long n = std::strtol( p, &end, 10 );
				if (end == p || n <= 0) return false;
				o.buildCounts.push_back( (uint32_t)n );
				p = *end == ',' ? end + 1 : end;
			}
		}
		else return false;
	}
	return o.grid > 0 && o.grid <= 64 && o.width > 0 && o.height > 0 && o.repeat > 0 && o.threads > 0 && !o.buildCounts.empty();
}

// A deterministic pose: rotation about y, then a translation.
struct Rng
{
	uint64_t s;
	float U() { s = s * 6364136223846793005ull + 1442695040888963407ull; return ( s >> 40 ) / 16777216.0f; }
};
bvhmat4 Pose( Rng& r, bvhvec3 at )
{
	bvhmat4 m;
	const float a = r.U() * 6.2831853f, c = std::cos( a ), s = std::sin( a );
	m[0] = c, m[2] = s, m[8] = -s, m[10] = c;
	m[3] = at.x, m[7] = at.y, m[11] = at.z;
	return m;
}

// One traced system: a name, a trace call over the rays, and its hits for validation.
struct System
{
	std::string name;
	std::function<void( std::vector<Ray>& )> trace;
	double best = 1e30;
	size_t hits = 0, mismatches = 0;
};

} // namespace

int main( int argc, char** argv )
{
	Options opt;
	if (!ParseArgs( argc, argv, opt )) { std::fprintf( stderr, "%s", kUsage ); return 2; }
	const std::string path = opt.scene.find( '/' ) != std::string::npos || opt.scene.find( ".obj" ) != std::string::npos
		? opt.scene : tbx::SharedPath( "scenes/" + opt.scene + ".obj" );
	tbx::Mesh mesh;
	std::string error;
	if (!tbx::LoadOBJ( path, mesh, &error )) { std::fprintf( stderr, "tinybvh_bench_tlas: %s\n", error.c_str() ); return 2; }
	const uint32_t triCount = mesh.triCount;
	const bvhvec3 ext = mesh.bmax - mesh.bmin;
	const float size = std::max( ext.x, std::max( ext.y, ext.z ) );
	std::printf( "tinybvh_bench_tlas: %s, tinybvh %d.%d.%d, Embree %d.%d.%d, load average %s\n", tbx::UtcNow().c_str(), TINY_BVH_VERSION_MAJOR,
		TINY_BVH_VERSION_MINOR, TINY_BVH_VERSION_SUB, RTC_VERSION_MAJOR, RTC_VERSION_MINOR, RTC_VERSION_PATCH, tbx::LoadAverage().c_str() );
	std::printf( "instanced mesh: %s, %u triangles\n\n", path.c_str(), triCount );

	// ---- 1. TLAS build: n instances of one BLAS at random positions in a square, opt.threads threads.
	BVH blas;
	blas.Build( mesh.tris.data(), triCount );
	BVHBase* blasList[1] = { &blas };
	std::printf( "TLAS build, %u thread(s), random poses (median and best of the runs):\n", opt.threads );
	for (uint32_t n : opt.buildCounts)
	{
		Rng r{ 1 };
		std::vector<BLASInstance> inst( n );
		const float spread = size * std::sqrt( (float)n ) * 2;
		for (BLASInstance& in : inst) in.transform = Pose( r, bvhvec3( r.U() - 0.5f, ( r.U() - 0.5f ) * 0.2f, r.U() - 0.5f ) * spread );
		BVH tlas;
		tlas.buildThreads = opt.threads;
		std::vector<double> ms;
		const int runs = n > 10000 ? 15 : 100;
		for (int k = 0; k < runs; k++)
		{
			const double t0 = WallSeconds();
			tlas.Build( inst.data(), n, blasList, 1 );
			ms.push_back( ( WallSeconds() - t0 ) * 1e3 );
		}
		std::string why;
		if (!tlas.Validate( &why )) { std::fprintf( stderr, "TLAS over %u instances is invalid: %s\n", n, why.c_str() ); return 1; }
		std::sort( ms.begin(), ms.end() );
		std::printf( "  %7u instances: median %8.3f ms, best %8.3f ms (%d runs)\n", n, ms[ms.size() / 2], ms[0], runs );
	}

	// ---- 2. The traced scene: grid x grid instances, each rotated at random, seen from above.
	const int G = opt.grid;
	const uint32_t n = (uint32_t)( G * G );
	std::vector<BLASInstance> inst( n );
	Rng r{ 7 };
	for (int z = 0, k = 0; z < G; z++) for (int x = 0; x < G; x++, k++)
		inst[k].transform = Pose( r, bvhvec3( ( x - G / 2 ) * size * 1.3f, 0, ( z - G / 2 ) * size * 1.3f ) );
	std::vector<Ray> rays;
	rays.reserve( (size_t)opt.width * opt.height );
	const bvhvec3 eye( 0, size * G * 0.5f, -size * G * 0.9f ), fw = tinybvh_normalize( -eye );
	const bvhvec3 rt = tinybvh_normalize( tinybvh_cross( bvhvec3( 0, 1, 0 ), fw ) ), up = tinybvh_cross( fw, rt );
	for (int y = 0; y < opt.height; y++) for (int x = 0; x < opt.width; x++)
		rays.push_back( Ray( eye, tinybvh_normalize( fw + rt * ( ( x + 0.5f ) / opt.width - 0.5f ) * 1.2f + up * ( 0.5f - ( y + 0.5f ) / opt.height ) * 0.75f ) ) );

	// Embree: the mesh in one scene (HIGH), instanced n times in a top scene; rtcIntersect1, 1 thread.
	RTCDevice dev = rtcNewDevice( "threads=1" );
	if (!dev) { std::fprintf( stderr, "tinybvh_bench_tlas: rtcNewDevice failed\n" ); return 3; }
	RTCScene meshScene = rtcNewScene( dev ), top = rtcNewScene( dev );
	RTCGeometry g = rtcNewGeometry( dev, RTC_GEOMETRY_TYPE_TRIANGLE );
	std::vector<uint32_t> idx( 3 * (size_t)triCount );
	for (size_t i = 0; i < idx.size(); i++) idx[i] = (uint32_t)i;
	rtcSetSharedGeometryBuffer( g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, mesh.tris.data(), 0, 16, mesh.tris.size() );
	rtcSetSharedGeometryBuffer( g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, idx.data(), 0, 12, triCount );
	rtcSetGeometryBuildQuality( g, RTC_BUILD_QUALITY_HIGH );
	rtcCommitGeometry( g ), rtcAttachGeometry( meshScene, g ), rtcReleaseGeometry( g );
	rtcSetSceneBuildQuality( meshScene, RTC_BUILD_QUALITY_HIGH );
	rtcCommitScene( meshScene );
	for (uint32_t i = 0; i < n; i++)
	{
		RTCGeometry ig = rtcNewGeometry( dev, RTC_GEOMETRY_TYPE_INSTANCE );
		rtcSetGeometryInstancedScene( ig, meshScene );
		rtcSetGeometryTransform( ig, 0, RTC_FORMAT_FLOAT3X4_ROW_MAJOR, inst[i].transform.cell );  // rows 0..2 of our row-major 4x4
		rtcCommitGeometry( ig ), rtcAttachGeometry( top, ig ), rtcReleaseGeometry( ig );  // geometry i = instance i
	}
	rtcSetSceneBuildQuality( top, RTC_BUILD_QUALITY_HIGH );
	rtcCommitScene( top );
	if (rtcGetDeviceError( dev ) != RTC_ERROR_NONE) { std::fprintf( stderr, "tinybvh_bench_tlas: Embree error\n" ); return 3; }
	std::vector<RTCRayHit> eh( rays.size() );
	auto embreeTrace = [&]( std::vector<Ray>& rr ) {
		for (size_t i = 0; i < rr.size(); i++)
		{
			RTCRayHit& h = eh[i];
			const Ray& ray = rr[i];
			h.ray.org_x = ray.O.x, h.ray.org_y = ray.O.y, h.ray.org_z = ray.O.z, h.ray.tnear = 0;
			h.ray.dir_x = ray.D.x, h.ray.dir_y = ray.D.y, h.ray.dir_z = ray.D.z, h.ray.time = 0;
			h.ray.tfar = ray.hit.t, h.ray.mask = ~0u, h.ray.id = 0, h.ray.flags = 0;
			h.hit.geomID = h.hit.primID = h.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
		}
		RTCIntersectContext ctx;
		rtcInitIntersectContext( &ctx );
		const double t0 = CpuSeconds();
		for (RTCRayHit& h : eh) rtcIntersect1( top, &ctx, &h );
		return CpuSeconds() - t0;
	};

	// tinybvh: TLASes over BLASes in each CPU layout, and the baked BVH.
	BVH_SoA soa;
	BVH4_CPU b4;
	BVH8_CPU b8;
	soa.Build( mesh.tris.data(), triCount ), b4.Build( mesh.tris.data(), triCount ), b8.Build( mesh.tris.data(), triCount );
	struct TLASOver { const char* layout; BVHBase* list[1]; BVH tlas; };  // a TLAS keeps a pointer to its BLAS list
	std::vector<std::unique_ptr<TLASOver>> tlases;
	for (auto [name, b] : { std::pair<const char*, BVHBase*>{ "BVH", &blas }, { "BVH_SoA", &soa }, { "BVH4_CPU", &b4 }, { "BVH8_CPU", &b8 } })
	{
		tlases.emplace_back( new TLASOver{ name, { b }, BVH() } );
		tlases.back()->tlas.Build( inst.data(), n, tlases.back()->list, 1 );
		if (tlases.back()->tlas.LastError()[0])
		{
			std::fprintf( stderr, "tinybvh_bench_tlas: TLAS over %s failed: %s\n", name, tlases.back()->tlas.LastError() );
			return 1;
		}
	}
	std::vector<bvhvec4> baked;
	baked.reserve( mesh.tris.size() * n );
	for (const BLASInstance& in : inst) for (const bvhvec4& v : mesh.tris) baked.push_back( bvhvec4( tinybvh_transform_point( bvhvec3( v ), in.transform ), 0 ) );
	BVH flat;
	flat.Build( baked.data(), (uint32_t)( baked.size() / 3 ) );

	std::vector<System> systems;
	systems.push_back( { "Embree instanced (HIGH)", nullptr } );
	for (auto& t : tlases)
	{
		const BVH* tl = &t->tlas;
		systems.push_back( { std::string( "tinybvh TLAS, " ) + t->layout + " BLASes", [tl]( std::vector<Ray>& rr ) { for (Ray& ray : rr) tl->Intersect( ray ); } } );
	}
	systems.push_back( { "tinybvh BVH, all baked in one", [&flat]( std::vector<Ray>& rr ) { for (Ray& ray : rr) flat.Intersect( ray ); } } );

	// Passes: every system once per pass, interleaved (load changes hit all alike); best of the passes.
	// Pass 0 also validates: same hit or miss as Embree, same instance and primitive or, for a
	// different one, the same distance (a shared edge or coplanar triangles).
	std::vector<RTCRayHit> reference;
	for (int pass = 0; pass < opt.repeat + 1; pass++) for (size_t s = 0; s < systems.size(); s++)
	{
		std::vector<Ray> rr = rays;
		double sec;
		if (s == 0) sec = embreeTrace( rr );
		else
		{
			const double t0 = CpuSeconds();
			systems[s].trace( rr );
			sec = CpuSeconds() - t0;
		}
		if (pass > 0 || opt.repeat == 1) systems[s].best = std::min( systems[s].best, sec );
		if (pass > 0) continue;
		if (s == 0) { reference = eh; for (const RTCRayHit& h : eh) systems[0].hits += h.hit.geomID != RTC_INVALID_GEOMETRY_ID; continue; }
		const bool baked1 = s + 1 == systems.size();  // the baked BVH has no instances: prim = inst * triCount + prim
		for (size_t i = 0; i < rr.size(); i++)
		{
			const RTCRayHit& e = reference[i];
			const bool ehit = e.hit.geomID != RTC_INVALID_GEOMETRY_ID, thit = rr[i].hit.t < 1e30f;
			systems[s].hits += thit;
			if (ehit != thit) { systems[s].mismatches++; continue; }
			if (!ehit) continue;
			const uint32_t inst = baked1 ? rr[i].hit.prim / triCount : rr[i].hit.inst, prim = baked1 ? rr[i].hit.prim % triCount : rr[i].hit.prim;
			const bool same = inst == e.hit.instID[0] && prim == e.hit.primID;
			if (!same && std::fabs( rr[i].hit.t - e.ray.tfar ) > 1e-4f * size * G) systems[s].mismatches++;
		}
	}
	std::printf( "\ntraversal, 1 thread: %u instances (%d x %d, random rotations) of %u triangles, %d x %d primary rays from\n"
		"above; MRays/s best of %d (thread CPU time); x = relative to Embree, > 1 faster\n", n, G, G, triCount, opt.width, opt.height, opt.repeat );
	std::printf( "%-34s %9s %7s %8s  %s\n", "system", "MRays/s", "x", "hits", "mismatches vs Embree" );
	bool ok = true;
	for (const System& s : systems)
	{
		const bool bad = (double)s.mismatches > opt.maxMismatch * rays.size();
		ok = ok && !bad;
		std::printf( "%-34s %9.2f %7.2f %8zu  %s\n", s.name.c_str(), rays.size() / s.best * 1e-6, systems[0].best / s.best, s.hits,
			&s == &systems[0] ? "(reference)" : ( std::to_string( s.mismatches ) + ( bad ? " TOO MANY" : "" ) ).c_str() );
	}
	std::printf( "TLAS traversal overhead (TLAS over BVH BLASes vs the baked BVH): %+.1f%%\n", ( systems[1].best / systems.back().best - 1 ) * 100 );
	rtcReleaseScene( top ), rtcReleaseScene( meshScene ), rtcReleaseDevice( dev );
	if (!ok) { std::printf( "validation: FAILED\n" ); return 1; }
	std::printf( "validation: passed\n" );
	return 0;
}
