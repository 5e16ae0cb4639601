// tinybvh_bench_ab: two versions of tiny_bvh.h in one program, timed on the same rays in
// alternating chunks, so that the load changes of a shared machine hit both alike (runs of two
// separate programs on these VMs differ by 10-20% from minute to minute; an A/A run, the same
// header twice, gave 0.98-1.00). scripts/ab.sh builds it with a baseline from git; see
// bench/README.md. Reports the speedup of this tree's header over the baseline per scene, layout and
// ray kind.
#define TINYBVH_IMPLEMENTATION
#include "tiny_bvh.h"
#include "bench.h"
#include "bench_ab.h"
#include "timer.h"
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

using namespace tinybvh;
using namespace bench;

namespace {

const char* kUsage =
	"usage: tinybvh_bench_ab [options]\n"
	"Times this tree's tiny_bvh.h against a baseline version linked into the same program: the same\n"
	"rays (the bench's), in alternating chunks; single thread.\n"
	"  --scene S [S ...]   scenes as tinybvh_bench takes them (default: bunny samurai_monastry)\n"
	"  --layouts A,B       BVH, BVH_SoA, BVH4_CPU, BVH8_CPU, TLAS_BVH8 (a TLAS over one identity instance of a\n"
	"                      BVH8_CPU: the instancing path) (default: BVH8_CPU,BVH4_CPU)\n"
	"  --fresh             make each ray (Ray's constructor) just before tracing it, as a renderer does\n"
	"  --builder B         Build or BuildHQ, the tree of every layout (default BuildHQ)\n"
	"  --rays K,K          primary, tiled, shadow, diffuse (default primary,shadow,diffuse)\n"
	"  --passes N          passes over the rays; the median pass is reported (default 5)\n"
	"  --chunk N           rays per chunk (default 2048)\n"
	"  --width W --height H  primary rays per view (multiples of 16; default 480 x 320)\n"
	"speedup = baseline time / this time (> 1: this header is faster); [min .. max] over the passes.\n"
	"Exit codes: 0 fine, 1 the two versions' results differ, 2 bad usage or unreadable scene.\n";

struct Options
{
	std::vector<std::string> scenes{ "bunny", "samurai_monastry" };
	std::vector<std::string> layouts{ "BVH8_CPU", "BVH4_CPU" };
	std::string builder = "BuildHQ";
	std::vector<std::string> kinds{ "primary", "shadow", "diffuse" };
	int passes = 5;
	size_t chunk = 2048;
	uint32_t width = 480, height = 320;
	bool fresh = false;
};

bool ParseArgs( int argc, char** argv, Options& o )
{
	for (int i = 1; i < argc; i++)
	{
		const std::string a = argv[i];
		const bool more = i + 1 < argc;
		if (a == "--help") { std::printf( "%s", kUsage ); std::exit( 0 ); }
		else if (a == "--scene" && more)
		{
			o.scenes.clear();
			while (i + 1 < argc && argv[i + 1][0] != '-') o.scenes.push_back( argv[++i] );
			if (o.scenes.empty()) return false;
		}
		else if (a == "--layouts" && more) o.layouts = SplitList( argv[++i] );
		else if (a == "--builder" && more) o.builder = argv[++i];
		else if (a == "--fresh") o.fresh = true;
		else if (a == "--rays" && more) o.kinds = SplitList( argv[++i] );
		else if (a == "--passes" && more) o.passes = std::atoi( argv[++i] );
		else if (a == "--chunk" && more) o.chunk = (size_t)std::atol( argv[++i] );
		else if (a == "--width" && more) o.width = (uint32_t)std::atoi( argv[++i] );
		else if (a == "--height" && more) o.height = (uint32_t)std::atoi( argv[++i] );
		else return false;
	}
	for (const std::string& l : o.layouts) if (l != "BVH" && l != "BVH_SoA" && l != "BVH4_CPU" && l != "BVH8_CPU" && l != "TLAS_BVH8") return false;
	for (const std::string& k : o.kinds) if (k != "primary" && k != "tiled" && k != "shadow" && k != "diffuse") return false;
	return ( o.builder == "Build" || o.builder == "BuildHQ" ) && o.passes > 0 && o.chunk > 0 && o.width > 0 && o.height > 0 &&
		o.width % 16 == 0 && o.height % 16 == 0 && !o.layouts.empty() && !o.kinds.empty();
}

} // namespace

int main( int argc, char** argv )
{
	Options opt;
	if (!ParseArgs( argc, argv, opt )) { std::fprintf( stderr, "%s", kUsage ); return 2; }
	std::printf( "tinybvh_bench_ab: this tiny_bvh.h (%d.%d.%d) against the baseline, %s trees, %d passes, chunks of %zu rays%s\n",
		TINY_BVH_VERSION_MAJOR, TINY_BVH_VERSION_MINOR, TINY_BVH_VERSION_SUB, opt.builder.c_str(), opt.passes, opt.chunk,
		opt.fresh ? ", each ray made just before it is traced" : "" );
	std::printf( "%-20s %-9s %-8s %9s %10s %10s %9s  %s\n", "scene", "layout", "rays", "count", "base MR/s", "this MR/s", "speedup", "[min .. max]" );
	bool differ = false;
	for (const std::string& spec : opt.scenes)
	{
		Scene scene;
		std::string error;
		if (!LoadScene( spec, scene, &error )) { std::fprintf( stderr, "tinybvh_bench_ab: %s\n", error.c_str() ); return 2; }
		BVH ref;
		ref.Build( scene.mesh.tris.data(), scene.mesh.triCount );
		SceneRays sr;
		MakeRays( scene, ref, opt.width, opt.height, 0, sr );
		const float* tris = &scene.mesh.tris[0].x;
		const int builder = opt.builder == "BuildHQ" ? AB_BUILD_HQ : AB_BUILD;
		for (const std::string& layoutName : opt.layouts)
		{
			const int layout = layoutName == "BVH8_CPU" ? AB_LAYOUT_BVH8_CPU : layoutName == "BVH4_CPU" ? AB_LAYOUT_BVH4_CPU
				: layoutName == "TLAS_BVH8" ? AB_LAYOUT_TLAS_BVH8 : layoutName == "BVH_SoA" ? AB_LAYOUT_BVH_SOA : AB_LAYOUT_BVH;
			void* base = tinybvh_ab_base_build( tris, scene.mesh.triCount, layout, builder );
			void* self = tinybvh_ab_this_build( tris, scene.mesh.triCount, layout, builder );
			for (const std::string& kindName : opt.kinds)
			{
				std::vector<AbRay> rays;
				bool anyHit = false;
				for (const RaySet& set : sr.sets) if (kindName == kRayKindName[set.kind])
				{
					anyHit = IsOcclusion( set.kind );
					for (const RaySpec& s : set.rays)
					{
						const Ray r( s.O, s.D, s.tmax );
						AbRay a;
						std::memcpy( &a, &r, sizeof( a ) );
						rays.push_back( a );
					}
				}
				if (rays.empty()) continue;
				std::vector<AbRay> work( opt.chunk );
				std::vector<double> speedups;
				double tBase = 0, tThis = 0, sumBase = 0, sumThis = 0;
				for (int pass = 0; pass < opt.passes; pass++)
				{
					double pBase = 0, pThis = 0;
					for (size_t s = 0, c = 0; s < rays.size(); s += opt.chunk, c++)
					{
						const size_t n = std::min( opt.chunk, rays.size() - s );
						for (int turn = 0; turn < 2; turn++)
						{
							const bool isBase = ( ( c + pass + turn ) & 1 ) == 0;  // who goes first alternates
							std::copy( rays.begin() + s, rays.begin() + s + n, work.begin() );
							const tbx::Timer timer;
							const double sum = isBase ? tinybvh_ab_base_trace( base, work.data(), n, anyHit, opt.fresh ) : tinybvh_ab_this_trace( self, work.data(), n, anyHit, opt.fresh );
							const double dt = timer.Seconds();
							( isBase ? pBase : pThis ) += dt;
							if (pass == 0) ( isBase ? sumBase : sumThis ) += sum;
						}
					}
					tBase += pBase, tThis += pThis;
					speedups.push_back( pBase / pThis );
				}
				std::sort( speedups.begin(), speedups.end() );
				// The versions may round t differently in the last bits; hits and misses must agree.
				const bool same = std::fabs( sumBase - sumThis ) <= 1e-5 * std::max( 1.0, std::fabs( sumBase ) );
				differ |= !same;
				const double mr = (double)rays.size() * opt.passes * 1e-6;
				std::printf( "%-20s %-9s %-8s %9zu %10.2f %10.2f %9.4f  [%.4f .. %.4f]%s\n", scene.label.c_str(), layoutName.c_str(), kindName.c_str(),
					rays.size(), mr / tBase, mr / tThis, speedups[speedups.size() / 2], speedups.front(), speedups.back(), same ? "" : "  RESULTS DIFFER" );
				std::fflush( stdout );
			}
			tinybvh_ab_base_free( base ), tinybvh_ab_this_free( self );
		}
	}
	return differ ? 1 : 0;
}
