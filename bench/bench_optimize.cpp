// bench_optimize.cpp - tinybvh_bench_optimize: what BVH::Optimize (reinsertion + treelets, then
// CombineLeafs) gains on a Build and on a BuildHQ tree: SAH before and after, the change, and the
// time Optimize takes (one thread). Each optimised tree is validated first: Validate(), an SAH no
// higher than it was given, and the same closest hits as the tree it started from on random rays
// through the scene; the program exits 1 when one of these fails (see bench/README.md).
//
// The binned builder's bins are a compile-time choice of the implementation file (BVHBINS,
// TINYBVH_TOP_BINS), so CMake builds this file twice: tinybvh_bench_optimize with the header's
// defaults (8 bins, 32 in nodes of more than 64 primitives) and tinybvh_bench_optimize_bins8 with
// TINYBVH_TOP_BINS=8, the classic binned SAH BVH of 8 bins at every level.
#define TINYBVH_IMPLEMENTATION
#include "tiny_bvh.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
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
	std::vector<std::string> scenes = { "samurai_monastry", "bunny" };
	int runs = 3;
	uint32_t iterations = 25;  // BVH::Optimize's default
	bool extreme = false;
	uint32_t rays = 16384;     // validation rays per tree
};

const char* kUsage =
	"usage: tinybvh_bench_optimize [options]\n"
	"BVH::Optimize on a Build and a BuildHQ tree: SAH before and after, the change, the time (1 thread),\n"
	"after validating each optimised tree (Validate, SAH not raised, same hits as before on random rays).\n"
	"  --scene S [S ...]  scene names under shared/scenes or .obj paths (default samurai_monastry bunny)\n"
	"  --runs N           timed Optimize runs per tree; median and best reported (default 3)\n"
	"  --iterations N     Optimize's rounds (default 25, the API default)\n"
	"  --extreme          Optimize( iterations, true )\n"
	"  --rays N           validation rays per tree (default 16384)\n"
	"  --quick            the ctest mode: bunny_lowres, 1 run, 4096 rays\n"
	"Exit codes: 0 fine, 1 validation failed, 2 bad usage or unreadable scene.\n";

bool ParseArgs( int argc, char** argv, Options& o )
{
	bool sceneGiven = false;
	for (int i = 1; i < argc; i++)
	{
		const std::string a = argv[i];
		const bool more = i + 1 < argc;
		if (a == "--help") { std::printf( "%s", kUsage ); std::exit( 0 ); }
		else if (a == "--quick") { if (!sceneGiven) o.scenes = { "bunny_lowres" }; o.runs = 1, o.rays = 4096; }
		else if (a == "--scene" && more)
		{
			if (!sceneGiven) o.scenes.clear();
			sceneGiven = true;
			while (i + 1 < argc && argv[i + 1][0] != '-') o.scenes.push_back( argv[++i] );
		}
		else if (a == "--runs" && more) o.runs = std::atoi( argv[++i] );
		else if (a == "--iterations" && more) o.iterations = (uint32_t)std::atoi( argv[++i] );
		else if (a == "--extreme") o.extreme = true;
		else if (a == "--rays" && more) o.rays = (uint32_t)std::atoi( argv[++i] );
		else return false;
	}
	return o.runs > 0 && o.iterations > 0 && o.rays > 0 && !o.scenes.empty();
}

struct Rng
{
	uint64_t s;
	float U() { s = s * 6364136223846793005ull + 1442695040888963407ull; return ( s >> 40 ) / 16777216.0f; }
};

// Rays from a sphere around the scene towards random points of its box: every part of the tree is
// reached, inside and outside.
std::vector<Ray> ValidationRays( const tbx::Mesh& mesh, uint32_t count )
{
	const bvhvec3 centre = ( mesh.bmin + mesh.bmax ) * 0.5f, ext = mesh.bmax - mesh.bmin;
	const float radius = tinybvh_length( ext );
	Rng r{ 11 };
	std::vector<Ray> rays;
	rays.reserve( count );
	while (rays.size() < count)
	{
		const bvhvec3 d( r.U() * 2 - 1, r.U() * 2 - 1, r.U() * 2 - 1 );
		const float len = tinybvh_length( d );
		if (len < 0.01f || len > 1) continue;
		const bvhvec3 from = centre + d * ( radius / len );
		const bvhvec3 to = mesh.bmin + bvhvec3( r.U() * ext.x, r.U() * ext.y, r.U() * ext.z );
		rays.push_back( Ray( from, tinybvh_normalize( to - from ) ) );
	}
	return rays;
}

// Rays whose closest hit differs between the two trees: hit or miss, or t (beyond a shared edge's
// rounding), or the triangle at a different t.
size_t Mismatches( const BVH& a, const BVH& b, const std::vector<Ray>& rays, float tolerance )
{
	size_t bad = 0;
	for (const Ray& ray : rays)
	{
		Ray ra = ray, rb = ray;
		a.Intersect( ra ), b.Intersect( rb );
		const bool ha = ra.hit.t < 1e30f, hb = rb.hit.t < 1e30f;
		if (ha != hb || ( ha && ra.hit.prim != rb.hit.prim && std::fabs( ra.hit.t - rb.hit.t ) > tolerance )) bad++;
	}
	return bad;
}

} // namespace

int main( int argc, char** argv )
{
	Options opt;
	if (!ParseArgs( argc, argv, opt )) { std::fprintf( stderr, "%s", kUsage ); return 2; }
	std::printf( "tinybvh_bench_optimize: %s, tinybvh %d.%d.%d, load average %s\n", tbx::UtcNow().c_str(), TINY_BVH_VERSION_MAJOR,
		TINY_BVH_VERSION_MINOR, TINY_BVH_VERSION_SUB, tbx::LoadAverage().c_str() );
	std::printf( "binned builder (Build): BVHBINS %d, TINYBVH_TOP_BINS %d in nodes of more than %d primitives%s\n", BVHBINS,
		TINYBVH_TOP_BINS, TINYBVH_TOP_BINS_ABOVE, TINYBVH_TOP_BINS == BVHBINS ? " (so the same bins at every level)" : "" );
	std::printf( "Optimize( %u, %s ), C_TRAV %.0f, C_INT %.0f; time: 1 thread, median and best of %d\n\n", opt.iterations,
		opt.extreme ? "true" : "false", (double)C_TRAV, (double)C_INT, opt.runs );
	std::printf( "%-20s %-8s %9s %9s %8s %10s %10s %9s %9s  %s\n", "scene", "start", "SAH", "optimised", "change", "median ms",
		"best ms", "nodes", "after", "validation" );
	bool ok = true;
	for (const std::string& name : opt.scenes)
	{
		const std::string path = name.find( '/' ) != std::string::npos || name.find( ".obj" ) != std::string::npos
			? name : tbx::SharedPath( "scenes/" + name + ".obj" );
		tbx::Mesh mesh;
		std::string error;
		if (!tbx::LoadOBJ( path, mesh, &error )) { std::fprintf( stderr, "tinybvh_bench_optimize: %s\n", error.c_str() ); return 2; }
		const std::vector<Ray> rays = ValidationRays( mesh, opt.rays );
		const float tolerance = 2e-5f * tinybvh_length( mesh.bmax - mesh.bmin );
		const std::string label = name.substr( name.find_last_of( '/' ) + 1 );
		for (const bool hq : { false, true })
		{
			BVH start;
			if (hq) start.BuildHQ( mesh.tris.data(), mesh.triCount ); else start.Build( mesh.tris.data(), mesh.triCount );
			if (start.LastError()[0]) { std::fprintf( stderr, "tinybvh_bench_optimize: %s: %s\n", path.c_str(), start.LastError() ); return 2; }
			const float before = start.SAHCost();
			std::vector<double> ms;
			BVH optimised;
			std::string why;
			for (int run = 0; run < opt.runs && why.empty(); run++)
			{
				optimised = start;  // every run optimises the same tree
				const tbx::Timer timer;
				const bool done = optimised.Optimize( opt.iterations, opt.extreme );
				ms.push_back( timer.Millis() );
				if (!done) why = std::string( "Optimize failed: " ) + optimised.LastError();
			}
			std::sort( ms.begin(), ms.end() );
			const float after = optimised.SAHCost();
			if (why.empty() && !optimised.Validate( &why )) why = "invalid tree: " + why;
			if (why.empty() && !( after <= before )) why = "the SAH went up";
			size_t bad = 0;
			if (why.empty() && ( bad = Mismatches( start, optimised, rays, tolerance ) ) > 0) why = std::to_string( bad ) + " rays hit otherwise";
			ok = ok && why.empty();
			std::printf( "%-20s %-8s %9.3f %9.3f %+7.2f%% %10.1f %10.1f %9u %9u  %s\n", label.c_str(), hq ? "BuildHQ" : "Build", before,
				after, ( after / before - 1 ) * 100, ms[ms.size() / 2], ms[0], start.usedNodes, optimised.usedNodes,
				why.empty() ? ( "passed (" + std::to_string( rays.size() ) + " rays)" ).c_str() : why.c_str() );
			std::fflush( stdout );
		}
	}
	std::printf( "validation: %s\n", ok ? "passed" : "FAILED" );
	return ok ? 0 : 1;
}
