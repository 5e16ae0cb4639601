// tinybvh_bench: tinybvh against Embree 3 on the shared scenes - build time, tree quality (SAH, EPO,
// RRS) and traversal speed of every builder and layout, each validated ray by ray against Embree
// before any speed is printed. Run with --help for the flags; bench/README.md has the background.
//
// Exit codes: 0 fine, 1 validation failed (a system disagrees with Embree beyond the tolerance, or a
// tree is invalid), 2 bad usage or a scene that does not load, 3 an Embree error.
//
// Fairness, in short:
// - Every system traces the same rays (bench_rays.cpp), set up outside the timer, one ray per call
//   (rtcIntersect1 / rtcOccluded1 against BVH::Intersect / IsOccluded and their layout siblings).
// - Timings: one untimed warm-up (the validation pass), then the best of --repeat passes, the systems
//   interleaved inside every pass so that a slow moment of the machine hits them all alike.
// - Builds are rebuilds on both sides: rtcBuildBVH reuses one RTCBVH, each tinybvh builder one BVH
//   (rtcCommitScene builds a new scene each pass, as an application would).
// - Embree with TBB applies the largest thread count of all live devices: the 1-thread device is
//   released before the all-threads device is created.
// - Quality: Embree's own BVH4/BVH8 topology is not accessible, so its SAH/EPO/RRS come from
//   rtcBuildBVH (binary, our SAH costs, MEDIUM = binned SAH, HIGH = with spatial splits) converted to
//   tinybvh's node format and scored by the same code as tinybvh's trees (bench_metrics.cpp).

#define TINYBVH_IMPLEMENTATION
#include "tiny_bvh.h"

#include "bench.h"
#include "bench_embree.h"
#include "parallel.h"
#include "timer.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <dirent.h>
#include <fstream>
#include <functional>
#include <memory>
#include <string>
#include <thread>
#include <unistd.h>
#include <vector>

#ifndef TBX_BUILD_TYPE
#define TBX_BUILD_TYPE "unknown"
#endif
#ifndef TBX_CXX_FLAGS
#define TBX_CXX_FLAGS "unknown"
#endif
#ifndef TBX_ISA_FLAGS
#define TBX_ISA_FLAGS ""
#endif

using namespace bench;
using tinybvh::BVH;

namespace
{

enum ExitCode { EXIT_OK = 0, EXIT_VALIDATION = 1, EXIT_USAGE = 2, EXIT_EMBREE = 3 };
const double NaN = std::nan( "" );

// ==== command line =================================================================================

struct Options
{
	std::vector<std::string> scenes;       // see LoadScene; default: every .obj in shared/scenes
	std::vector<std::string> builders, layouts;  // name filters; empty: all
	bool rays[RAY_KINDS] = { true, true, true, true };
	unsigned threads = 0;                  // the "all threads" runs; 0: hardware threads
	int repeat = 5;
	bool quick = false;
	std::string csv, json, md, saveRays, loadRays;
	uint32_t width = 480, height = 320;
	uint32_t rrsRays = 1u << 20;
	uint32_t epoSample = 1;
	uint32_t embreeLeaf = 32;
	std::string layoutTree = "Build";      // the builder whose tree the layouts convert from
	double maxMismatch = 0.001;
	std::string commandLine;
};

void PrintHelp( const char* argv0 )
{
	std::printf(
		"usage: %s [options]\n"
		"Benchmarks every tinybvh builder and layout against Embree %s on the same rays, after validating\n"
		"every system's hits against Embree's ray by ray.\n"
		"  --scene S [S ...]    scenes: a name under shared/scenes (teapot), a path to an .obj, or a voxel\n"
		"                       world meshed into 2 triangles per exposed face: voxel:NAME (shared/voxels/\n"
		"                       NAME.bin) or a path to a .bin/.vox. Default: every .obj in shared/scenes.\n"
		"  --builders A,B       tinybvh builders to run (default: all; see the list below)\n"
		"  --layouts A,B        tinybvh layouts to run besides the builders' BVH (default: all)\n"
		"  --rays K,K           ray sets: primary,tiled,shadow,diffuse (default: all four)\n"
		"  --threads N          threads of the multi-thread runs (default: all hardware threads)\n"
		"  --repeat N           timed passes after the warm-up; the best is reported (default 5)\n"
		"  --quick              the ctest mode: bunny_lowres unless --scene is given, 160x96 rays per view,\n"
		"                       repeat 1, 16k RRS rays, EPO on every 4th triangle\n"
		"  --width W --height H primary rays per view (multiples of 16; default 480 x 320)\n"
		"  --rrs-rays N         size of the representative ray set of the RRS metric (default 1048576)\n"
		"  --epo-sample K       EPO over every K-th triangle (default 1: all)\n"
		"  --embree-leaf N      rtcBuildBVH maxLeafSize 1..%d (default 32)\n"
		"  --layout-tree B      the builder whose tree the layouts convert from (default Build)\n"
		"  --max-mismatch F     fraction of rays per set that may disagree with Embree (default 0.001)\n"
		"  --save-rays DIR      write each scene's rays to DIR/<scene>.rays\n"
		"  --load-rays DIR      read them from there instead of generating them\n"
		"  --csv FILE --json FILE --md FILE   also write the results as CSV, JSON, markdown tables\n"
		"  --help               this text\n"
		"Builders:", argv0, RTC_VERSION_STRING, (int)RTC_BUILD_MAX_PRIMITIVES_PER_LEAF );
}

bool Selected( const std::vector<std::string>& filter, const char* name )
{
	return filter.empty() || std::find( filter.begin(), filter.end(), name ) != filter.end();
}

// ==== the systems registry =========================================================================
// A tinybvh builder is one entry of kBuilders, a layout one entry of kLayouts: adding a builder or a
// layout to the benchmark is adding one line here.

/// Traces one ray set; Prepare is untimed, Trace is timed and safe on disjoint ranges from many threads.
struct Tracer
{
	virtual ~Tracer() = default;
	virtual bool Supports( RayKind ) const { return true; }
	virtual void Prepare( const std::vector<RaySpec>& rays, bool occlusion ) = 0;
	virtual void Trace( size_t begin, size_t end, bool occlusion ) = 0;
	virtual float T( size_t i ) const = 0;           // closest hit distance, 1e30 for a miss
	virtual uint32_t Prim( size_t i ) const = 0;
	virtual bool Occluded( size_t i ) const = 0;
};

/// Any tinybvh layout with Intersect( Ray& ) and IsOccluded( const Ray& ).
template <class L> struct TinyTracer : Tracer
{
	const L& obj;
	std::vector<tinybvh::Ray> rays;
	std::vector<uint8_t> occ;
	float tmax0 = 1e30f;
	std::vector<float> tmax;
	explicit TinyTracer( const L& o ) : obj( o ) {}
	void Prepare( const std::vector<RaySpec>& s, bool occlusion ) override
	{
		rays.resize( s.size() ), tmax.resize( s.size() );
		for (size_t i = 0; i < s.size(); i++) rays[i] = tinybvh::Ray( s[i].O, s[i].D, s[i].tmax ), tmax[i] = s[i].tmax;
		if (occlusion) occ.assign( s.size(), 0 );
	}
	void Trace( size_t b, size_t e, bool occlusion ) override
	{
		if (occlusion) for (size_t i = b; i < e; i++) occ[i] = obj.IsOccluded( rays[i] );
		else for (size_t i = b; i < e; i++) obj.Intersect( rays[i] );
	}
	float T( size_t i ) const override { return rays[i].hit.t < tmax[i] ? rays[i].hit.t : 1e30f; }
	uint32_t Prim( size_t i ) const override { return rays[i].hit.prim; }
	bool Occluded( size_t i ) const override { return occ[i] != 0; }
};

/// A double-precision layout (Intersect( RayEx& ) / IsOccluded( const RayEx& )): the same rays, in double.
template <class L> struct TinyTracerEx : Tracer
{
	const L& obj;
	std::vector<tinybvh::RayEx> rays;
	std::vector<uint8_t> occ;
	std::vector<float> tmax;
	explicit TinyTracerEx( const L& o ) : obj( o ) {}
	static tinybvh::bvhdbl3 Dbl( const bvhvec3& v ) { return tinybvh::bvhdbl3( v.x, v.y, v.z ); }
	void Prepare( const std::vector<RaySpec>& s, bool occlusion ) override
	{
		rays.resize( s.size() ), tmax.resize( s.size() );
		for (size_t i = 0; i < s.size(); i++)
			rays[i] = tinybvh::RayEx( Dbl( s[i].O ), Dbl( s[i].D ), s[i].tmax >= 1e30f ? 1e300 : (double)s[i].tmax ), tmax[i] = s[i].tmax;
		if (occlusion) occ.assign( s.size(), 0 );
	}
	void Trace( size_t b, size_t e, bool occlusion ) override
	{
		if (occlusion) for (size_t i = b; i < e; i++) occ[i] = obj.IsOccluded( rays[i] );
		else for (size_t i = b; i < e; i++) obj.Intersect( rays[i] );
	}
	float T( size_t i ) const override { return rays[i].hit.t < tmax[i] ? (float)rays[i].hit.t : 1e30f; }
	uint32_t Prim( size_t i ) const override { return (uint32_t)rays[i].hit.prim; }
	bool Occluded( size_t i ) const override { return occ[i] != 0; }
};

/// Intersect256Rays on the tiled primary rays (256 rays of one origin per call). A template, so that
/// it is compiled only where a registry entry uses it.
template <class L> struct PacketTracer : TinyTracer<L>
{
	explicit PacketTracer( const L& b ) : TinyTracer<L>( b ) {}
	bool Supports( RayKind k ) const override { return k == RAYS_TILED; }
	void Trace( size_t b, size_t e, bool ) override { for (size_t i = b; i + 256 <= e; i += 256) this->obj.Intersect256Rays( &this->rays[i] ); }
};

struct EmbreeTracer : Tracer
{
	RTCScene scene;
	std::vector<RTCRayHit> rh;
	std::vector<RTCRay> r;
	explicit EmbreeTracer( RTCScene s ) : scene( s ) {}
	static void Set( const RaySpec& s, RTCRay& r )
	{
		r.org_x = s.O.x, r.org_y = s.O.y, r.org_z = s.O.z, r.tnear = 0;
		r.dir_x = s.D.x, r.dir_y = s.D.y, r.dir_z = s.D.z, r.time = 0;
		r.tfar = s.tmax, r.mask = 0xFFFFFFFFu, r.id = 0, r.flags = 0;
	}
	void Prepare( const std::vector<RaySpec>& s, bool occlusion ) override
	{
		if (occlusion) { r.resize( s.size() ); for (size_t i = 0; i < s.size(); i++) Set( s[i], r[i] ); return; }
		rh.resize( s.size() );
		for (size_t i = 0; i < s.size(); i++)
		{
			Set( s[i], rh[i].ray );
			rh[i].hit.geomID = rh[i].hit.primID = rh[i].hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
		}
	}
	void Trace( size_t b, size_t e, bool occlusion ) override
	{
		RTCIntersectContext ctx;
		rtcInitIntersectContext( &ctx );
		if (occlusion) for (size_t i = b; i < e; i++) rtcOccluded1( scene, &ctx, &r[i] );
		else for (size_t i = b; i < e; i++) rtcIntersect1( scene, &ctx, &rh[i] );
	}
	float T( size_t i ) const override { return rh[i].hit.geomID != RTC_INVALID_GEOMETRY_ID ? rh[i].ray.tfar : 1e30f; }
	uint32_t Prim( size_t i ) const override { return rh[i].hit.primID; }
	bool Occluded( size_t i ) const override { return r[i].tfar < 0; }
};

struct BuilderEntry
{
	const char* name;
	const char* what;
	void ( *build )( BVH& bvh, const tbx::Mesh& mesh );
};

const BuilderEntry kBuilders[] = {
	{ "Build", "binned SAH", []( BVH& b, const tbx::Mesh& m ) { b.Build( m.tris.data(), m.triCount ); } },
	{ "BuildQuick", "midpoint splits", []( BVH& b, const tbx::Mesh& m ) { b.BuildQuick( m.tris.data(), m.triCount ); } },
	{ "BuildAVX", "binned SAH, AVX2 binning", []( BVH& b, const tbx::Mesh& m ) { b.BuildAVX( m.tris.data(), m.triCount ); } },
	{ "BuildFullSweep", "full-sweep SAH (useFullSweep)", []( BVH& b, const tbx::Mesh& m )
		{ b.useFullSweep = true; b.Build( m.tris.data(), m.triCount ); } },
	{ "BuildHQ", "SBVH, spatial splits", []( BVH& b, const tbx::Mesh& m ) { b.BuildHQ( m.tris.data(), m.triCount ); } },
	{ "Build+Optimize", "binned SAH, then Optimize() (reinsertion)", []( BVH& b, const tbx::Mesh& m )
		{ b.Build( m.tris.data(), m.triCount ); b.Optimize(); } },
	{ "BuildHQ+Optimize", "SBVH, then Optimize() (the lowest SAH)", []( BVH& b, const tbx::Mesh& m )
		{ b.BuildHQ( m.tris.data(), m.triCount ); b.Optimize(); } },
};

/// A layout made from the tree of BVH::Build: owns the converted object and says what it costs.
struct LayoutInstance
{
	virtual ~LayoutInstance() = default;
	virtual std::unique_ptr<Tracer> MakeTracer() const = 0;
	size_t bytes = 0;
};

template <class L> struct LayoutOf : LayoutInstance
{
	L obj;
	std::unique_ptr<Tracer> MakeTracer() const override { return std::make_unique<TinyTracer<L>>( obj ); }
};

template <class L> struct PacketLayout : LayoutInstance
{
	L obj;
	std::unique_ptr<Tracer> MakeTracer() const override { return std::make_unique<PacketTracer<L>>( obj ); }
};

struct LayoutEntry
{
	const char* name;
	const char* what;
	std::unique_ptr<LayoutInstance> ( *make )( const BVH& from, std::string* error );  // the timed conversion
};

size_t BVHBytes( const BVH& b ) { return (size_t)b.usedNodes * sizeof( BVH::BVHNode ) + (size_t)b.idxCount * 4; }

// Memory a layout's traversal reads (nodes, triangles, indices; not the copy of the source BVH that
// some layouts keep for refits); 0 (shown as '-') where the bench does not know its arrays.
template <class L> size_t LayoutBytes( const L& ) { return 0; }
template <int M> size_t LayoutBytes( const tinybvh::MBVH<M>& l )
{
	return (size_t)l.usedNodes * sizeof( typename tinybvh::MBVH<M>::MBVHNode ) + (size_t)l.bvh.idxCount * 4;
}
size_t LayoutBytes( const tinybvh::BVH_SoA& l ) { return l.UsedBytes(); }
size_t LayoutBytes( const tinybvh::BVH_GPU& l )
{
	return (size_t)l.usedNodes * sizeof( tinybvh::GPUNode2 ) + (size_t)l.bvh.idxCount * sizeof( tinybvh::GPUTriangle );
}
size_t LayoutBytes( const tinybvh::BVH4_CPU& l ) { return l.UsedBytes(); }
size_t LayoutBytes( const tinybvh::BVH8_CPU& l ) { return l.UsedBytes(); }
size_t LayoutBytes( const tinybvh::BVH4_GPU& l ) { return (size_t)l.blocks * sizeof( bvhvec4 ); }
size_t LayoutBytes( const tinybvh::BVH8_CWBVH& l )
{
	return (size_t)l.usedNodes * sizeof( tinybvh::GPUNodeCW ) + (size_t)l.usedTris * sizeof( tinybvh::GPUTriangle );
}

/// The usual entry: ConvertFrom( const BVH& ). nullptr (LastError says why) when it fails.
template <class L> std::unique_ptr<LayoutInstance> Convert( const BVH& from, std::string* error )
{
	auto p = std::make_unique<LayoutOf<L>>();
	if (!p->obj.ConvertFrom( from )) { *error = p->obj.LastError(); return nullptr; }
	p->bytes = LayoutBytes( p->obj );
	return p;
}

/// A packet traversal on the tiled rays: a copy of the BVH traced with Intersect256Rays.
template <class L> std::unique_ptr<LayoutInstance> Packet( const BVH& from, std::string* )
{
	auto p = std::make_unique<PacketLayout<L>>();
	p->obj = from, p->bytes = BVHBytes( p->obj );
	return p;
}

/// BVH_Double has no ConvertFrom: it is built (binned SAH, in double) from the triangles in double.
struct DoubleLayout : LayoutInstance
{
	std::vector<tinybvh::bvhdbl3> verts;
	tinybvh::BVH_Double obj;
	std::unique_ptr<Tracer> MakeTracer() const override { return std::make_unique<TinyTracerEx<tinybvh::BVH_Double>>( obj ); }
};
std::unique_ptr<LayoutInstance> BuildDouble( const BVH& from, std::string* error )
{
	auto p = std::make_unique<DoubleLayout>();
	p->verts.resize( (size_t)from.triCount * 3 );
	for (uint32_t i = 0; i < from.triCount * 3; i++)
	{
		const uint32_t v = from.vertIdx ? from.vertIdx[i] : i;
		p->verts[i] = tinybvh::bvhdbl3( from.verts[v].x, from.verts[v].y, from.verts[v].z );
	}
	if (!p->obj.Build( p->verts.data(), from.triCount )) { *error = p->obj.LastError(); return nullptr; }
	p->bytes = (size_t)p->obj.usedNodes * sizeof( tinybvh::BVH_Double::BVHNode ) + (size_t)p->obj.idxCount * 4;
	return p;
}

// One line per layout, converted from the tree of BVH::Build (BVH_Double: built in double).
const std::vector<LayoutEntry> kLayouts = {
	{ "BVH+Intersect256Rays", "BVH::Intersect256Rays, tiled rays only", Packet<BVH> },
	{ "BVH_SoA", "binary, child boxes SoA", Convert<tinybvh::BVH_SoA> },
	{ "MBVH4", "MBVH<4> (4-wide, generic traversal)", Convert<tinybvh::MBVH<4>> },
	{ "MBVH8", "MBVH<8> (8-wide, generic traversal)", Convert<tinybvh::MBVH<8>> },
	{ "BVH4_CPU", "4-wide SSE, SoA triangle leaves", Convert<tinybvh::BVH4_CPU> },
	{ "BVH8_CPU", "8-wide AVX2, SoA triangle leaves", Convert<tinybvh::BVH8_CPU> },
	{ "BVH_GPU", "CPU mirror of the BVH2 kernel", Convert<tinybvh::BVH_GPU> },
	{ "BVH4_GPU", "CPU mirror of the BVH4 kernel", Convert<tinybvh::BVH4_GPU> },
	{ "BVH8_CWBVH", "CPU mirror of the CWBVH kernel", Convert<tinybvh::BVH8_CWBVH> },
	{ "BVH_Double", "double precision, own build (RayEx)", BuildDouble },
};

// ==== results =======================================================================================

struct SystemResult
{
	std::string name, kind, what;          // kind: embree, embree-tree, builder, layout, refit
	double buildMs[2] = { NaN, NaN };      // 1 thread, all threads (layouts: conversion time in [0])
	double nodes = NaN, bytes = NaN, sah = NaN, epo = NaN, rrs = NaN, rrsSteps = NaN, rrsTests = NaN;
	double mrays[RAY_KINDS] = { NaN, NaN, NaN, NaN }, mraysMT[RAY_KINDS] = { NaN, NaN, NaN, NaN };
	size_t rays[RAY_KINDS] = {}, mismatches[RAY_KINDS] = {}, primDiff[RAY_KINDS] = {};
	size_t hits[RAY_KINDS] = {};           // closest hits, or occluded rays (shadow)
	bool traced = false, valid = true;
	std::vector<std::string> problems;     // validation failures and examples
	// timing state
	double bestMs[64] = {};                // per ray set
};

struct SceneResult
{
	std::string label, source;
	uint32_t triCount = 0;
	float extent = 0;
	bool interior = false;
	std::vector<View> views;
	uint32_t rrsRays = 0;
	std::vector<SystemResult> systems;
	std::string mtSystem;                  // the tinybvh system timed with all threads
	bool ok = true;
};

// ==== machine =======================================================================================

std::string CpuModel()
{
	std::ifstream f( "/proc/cpuinfo" );
	std::string line;
	while (std::getline( f, line ))
		if (line.compare( 0, 10, "model name" ) == 0 && line.find( ':' ) != std::string::npos)
			return line.substr( line.find_first_not_of( " \t", line.find( ':' ) + 1 ) );
	return "unknown";
}

std::string Compiler()
{
#if defined( __clang__ )
	return std::string( "clang " ) + __clang_version__;
#elif defined( __GNUC__ )
	return std::string( "gcc " ) + __VERSION__;
#else
	return "unknown";
#endif
}

std::string IsaMacros()
{
	std::string s;
#ifdef __SSE4_2__
	s += " SSE4.2";
#endif
#ifdef __AVX2__
	s += " AVX2";
#endif
#ifdef __FMA__
	s += " FMA";
#endif
#ifdef __AVX512F__
	s += " AVX512F";
#endif
#ifdef __ARM_NEON
	s += " NEON";
#endif
	return s.empty() ? "baseline" : s.substr( 1 );
}

std::vector<std::pair<std::string, std::string>> Machine( const Options& opt, unsigned threads )
{
	char ver[32];
	std::snprintf( ver, sizeof( ver ), "%d.%d.%d", TINY_BVH_VERSION_MAJOR, TINY_BVH_VERSION_MINOR, TINY_BVH_VERSION_SUB );
	return {
		{ "date", tbx::UtcNow() }, { "tinybvh", ver }, { "embree", RTC_VERSION_STRING }, { "cpu", CpuModel() },
		{ "isa", IsaMacros() }, { "hardware_threads", std::to_string( std::thread::hardware_concurrency() ) },
		{ "threads", std::to_string( threads ) }, { "compiler", Compiler() }, { "build_type", TBX_BUILD_TYPE },
		{ "cxx_flags", TBX_CXX_FLAGS }, { "isa_flags", TBX_ISA_FLAGS }, { "load_average_at_start", tbx::LoadAverage() },
		{ "repeat", std::to_string( opt.repeat ) },
		{ "rays_per_view", std::to_string( opt.width ) + "x" + std::to_string( opt.height ) },
		{ "command", opt.commandLine } };
}

// ==== progress ======================================================================================

bool g_tty = false;
// One line per phase in a log; on a terminal also the detail lines, overwriting each other.
void Progress( const std::string& scene, const std::string& what, bool detail = false )
{
	if (detail && !g_tty) return;
	if (g_tty) std::fprintf( stderr, "\r\033[K[%s] %s", scene.c_str(), what.c_str() );
	else std::fprintf( stderr, "[%s] %s\n", scene.c_str(), what.c_str() );
	std::fflush( stderr );
}
void ProgressDone() { if (g_tty) std::fprintf( stderr, "\r\033[K" ); }

// ==== one scene =====================================================================================

// Best of `repeat` runs of work() after one untimed warm-up; setup() runs before each, untimed.
double BestMs( int repeat, const std::function<void()>& setup, const std::function<void()>& work )
{
	setup(), work();
	double best = 1e30;
	for (int i = 0; i < repeat; i++)
	{
		setup();
		tbx::Timer t;
		work();
		best = std::min( best, t.Millis() );
	}
	return best;
}

void Fail( SceneResult& res, SystemResult& s, const std::string& what )
{
	s.valid = false, res.ok = false;
	s.problems.push_back( "FAIL: " + what );
}

void TreeQuality( SystemResult& s, SceneResult& res, const TreeView& tree, const Scene& scene, const SceneRays& rays,
	const Options& opt, unsigned threads )
{
	const TreeStats st = WalkTree( tree, scene.mesh.triCount, (float)C_TRAV, (float)C_INT );
	if (!st.problem.empty()) { Fail( res, s, "tree: " + st.problem ); return; }
	s.nodes = st.nodes, s.sah = st.sah;
	s.epo = EPOCost( tree, scene.mesh, (float)C_TRAV, (float)C_INT, opt.epoSample, threads );
	const RRSCost rrs = EvaluateRRS( tree, scene.mesh, rays.rrs, (float)C_TRAV, (float)C_INT, threads );
	s.rrs = rrs.cost, s.rrsSteps = rrs.steps, s.rrsTests = rrs.tests;
}

int RunScene( const std::string& spec, const Options& opt, unsigned threads, SceneResult& res )
{
	Scene scene;
	std::string err;
	Progress( spec, "loading" );
	if (!LoadScene( spec, scene, &err )) { ProgressDone(); std::fprintf( stderr, "%s\n", err.c_str() ); return EXIT_USAGE; }
	const std::string& L = scene.label;
	res.label = L, res.source = scene.source, res.triCount = scene.mesh.triCount, res.extent = scene.extent;
	const tbx::Mesh& mesh = scene.mesh;

	// ---- rays: generated with a reference tinybvh tree, or replayed from a file
	SceneRays rays;
	{
		BVH ref;
		ref.Build( mesh.tris.data(), mesh.triCount );
		if (!opt.loadRays.empty())
		{
			Progress( L, "loading rays" );
			if (!LoadRays( opt.loadRays + "/" + L + ".rays", mesh.triCount, rays, &err ))
			{
				ProgressDone(), std::fprintf( stderr, "%s\n", err.c_str() );
				return EXIT_USAGE;
			}
		}
		else
		{
			Progress( L, "generating rays (" + std::to_string( mesh.triCount ) + " triangles)" );
			MakeRays( scene, ref, opt.width, opt.height, opt.rrsRays, rays );
		}
		if (!opt.saveRays.empty() && !SaveRays( opt.saveRays + "/" + L + ".rays", rays, &err ))
			std::fprintf( stderr, "warning: %s\n", err.c_str() );
	}
	res.interior = rays.interior, res.views = rays.views, res.rrsRays = (uint32_t)rays.rrs.size();
	std::vector<const RaySet*> sets;
	for (const RaySet& s : rays.sets) if (opt.rays[s.kind] && !s.rays.empty()) sets.push_back( &s );
	if (sets.size() > 64) sets.resize( 64 );

	// ---- the systems, in table order
	enum { E_LOW, E_MEDIUM, E_HIGH, E_TREE_MEDIUM, E_TREE_HIGH, E_COUNT };
	static const RTCBuildQuality kQuality[3] = { RTC_BUILD_QUALITY_LOW, RTC_BUILD_QUALITY_MEDIUM, RTC_BUILD_QUALITY_HIGH };
	std::vector<SystemResult>& sys = res.systems;
	sys.resize( E_COUNT );
	sys[E_LOW].name = "Embree LOW", sys[E_MEDIUM].name = "Embree MEDIUM", sys[E_HIGH].name = "Embree HIGH";
	for (int q = 0; q < 3; q++) sys[q].kind = "embree", sys[q].what = "rtcCommitScene, rtcIntersect1/rtcOccluded1";
	sys[E_TREE_MEDIUM].name = "Embree BuildBVH MEDIUM", sys[E_TREE_HIGH].name = "Embree BuildBVH HIGH";
	sys[E_TREE_MEDIUM].what = "rtcBuildBVH binary, binned SAH (quality only)";
	sys[E_TREE_HIGH].what = "rtcBuildBVH binary, spatial splits (quality only; build timed once, no warm-up)";
	sys[E_TREE_MEDIUM].kind = sys[E_TREE_HIGH].kind = "embree-tree";
	std::vector<const BuilderEntry*> builders;
	for (const BuilderEntry& b : kBuilders) if (Selected( opt.builders, b.name )) builders.push_back( &b );
	const size_t firstBuilder = sys.size();
	for (const BuilderEntry* b : builders)
	{
		SystemResult s;
		s.name = std::string( "tinybvh " ) + b->name, s.kind = "builder", s.what = b->what;
		sys.push_back( s );
	}

	// ---- builds: Embree with one thread, tinybvh, Embree with all threads
	std::vector<tinybvh::BVH::BVHNode> treeNodes[2];
	std::vector<uint32_t> treeIdx[2];
	std::vector<RTCScene> scenes( 3, nullptr );
	RTCDevice device = nullptr;
	for (int slot = 0; slot < 2; slot++)
	{
		const unsigned th = slot == 0 ? 1 : threads;
		Progress( L, "Embree builds, " + std::to_string( th ) + " thread(s)" );
		device = NewDevice( th );
		if (!device) return EXIT_EMBREE;
		EmbreeTreeBuilder tb( device );
		double best[E_COUNT];
		std::fill( best, best + E_COUNT, 1e30 );
		for (int pass = 0; pass <= opt.repeat; pass++)  // pass 0: warm-up
		{
			for (int q = 0; q < 3; q++)
			{
				RTCScene s = NewScene( device, mesh, kQuality[q] );
				const int64_t before = g_embreeBytes;
				tbx::Timer t;
				rtcCommitScene( s );
				const double ms = t.Millis();
				if (pass > 0) best[q] = std::min( best[q], ms );
				sys[q].bytes = (double)( g_embreeBytes - before );
				if (slot == 1 && pass == opt.repeat) { if (scenes[q]) rtcReleaseScene( scenes[q] ); scenes[q] = s; }
				else rtcReleaseScene( s );
			}
			// rtcBuildBVH, MEDIUM and (with spatial splits) HIGH. HIGH takes seconds on the larger scenes:
			// it runs once per device, untimed warm-up included (its time is for orientation only).
			for (int k = 0; k < 2; k++)
			{
				const bool once = k == 1, last = once ? pass == 0 : pass == opt.repeat;
				if (once && pass > 0) continue;
				tbx::Timer t;
				const bool ok = tb.Build( mesh, k == 0 ? RTC_BUILD_QUALITY_MEDIUM : RTC_BUILD_QUALITY_HIGH, opt.embreeLeaf );
				const double ms = t.Millis();
				if (pass > 0 || once) best[E_TREE_MEDIUM + k] = std::min( best[E_TREE_MEDIUM + k], ms );
				if (!ok) { Fail( res, sys[E_TREE_MEDIUM + k], "rtcBuildBVH returned no tree" ); continue; }
				if (slot == 1 && last) tb.Convert( treeNodes[k], treeIdx[k] );
			}
			if (g_embreeFailed) return EXIT_EMBREE;
		}
		for (int k = 0; k < E_COUNT; k++) sys[k].buildMs[slot] = best[k];
		if (slot == 0) { rtcReleaseDevice( device ); device = nullptr; }
		else break;
		// tinybvh between the two Embree devices (Embree's TBB threads are gone then)
		Progress( L, "tinybvh builds" );
		double tbest[2][16];
		for (auto& a : tbest) std::fill( a, a + 16, 1e30 );
		// One BVH per builder and thread count, rebuilt every pass: a rebuild reuses its buffers, as
		// Embree's rtcBuildBVH reuses its RTCBVH's (tb above) and as an engine rebuilding per frame does.
		std::vector<std::unique_ptr<BVH>> rebuilt( 2 * builders.size() );
		for (auto& r : rebuilt) r = std::make_unique<BVH>();
		for (int pass = 0; pass <= opt.repeat; pass++)
			for (size_t b = 0; b < builders.size() && b < 16; b++)
				for (int ts = 0; ts < 2; ts++)
				{
					BVH& bvh = *rebuilt[2 * b + ts];
					bvh.buildThreads = ts == 0 ? 1 : threads;
					tbx::Timer t;
					builders[b]->build( bvh, mesh );
					const double ms = t.Millis();
					if (pass > 0) tbest[ts][b] = std::min( tbest[ts][b], ms );
				}
		for (size_t b = 0; b < builders.size() && b < 16; b++)
			sys[firstBuilder + b].buildMs[0] = tbest[0][b], sys[firstBuilder + b].buildMs[1] = tbest[1][b];
	}

	// ---- the trees we keep (built with all threads), their quality
	std::vector<std::unique_ptr<BVH>> bvhs;
	for (size_t b = 0; b < builders.size(); b++)
	{
		SystemResult& s = sys[firstBuilder + b];
		Progress( L, "quality of " + s.name );
		auto bvh = std::make_unique<BVH>();
		bvh->buildThreads = threads;
		builders[b]->build( *bvh, mesh );
		std::string why;
		if (!bvh->Validate( &why )) Fail( res, s, "Validate(): " + why );
		s.bytes = (double)BVHBytes( *bvh );
		TreeQuality( s, res, ViewOf( *bvh ), scene, rays, opt, threads );
		const double sahCost = bvh->SAHCost();
		if (std::fabs( sahCost - s.sah ) > 1e-4 * s.sah)
			Fail( res, s, "SAHCost() " + std::to_string( sahCost ) + " differs from the bench's walk " + std::to_string( s.sah ) );
		// BVH::EPOCost is a second, independent implementation: a note (not a failure) if they differ
		if (opt.epoSample == 1 && !std::isnan( s.epo ))
		{
			const double lib = bvh->EPOCost();
			if (!( std::fabs( lib - s.epo ) <= 5e-3 * s.epo + 1e-6 ))  // the bench clips in float, the library in double
				s.problems.push_back( "note: BVH::EPOCost() " + std::to_string( lib ) + ", the bench's EPO " + std::to_string( s.epo ) );
		}
		bvhs.push_back( std::move( bvh ) );
	}
	for (int k = 0; k < 2; k++)
	{
		SystemResult& s = sys[E_TREE_MEDIUM + k];
		Progress( L, "quality of " + s.name );
		TreeView v;
		v.nodes = treeNodes[k].data(), v.primIdx = treeIdx[k].data();
		v.nodeSlots = (uint32_t)treeNodes[k].size(), v.idxCount = (uint32_t)treeIdx[k].size();
		if (!treeNodes[k].empty()) TreeQuality( s, res, v, scene, rays, opt, threads );
		s.bytes = (double)( treeNodes[k].size() * sizeof( BVH::BVHNode ) + treeIdx[k].size() * 4 );
	}

	// ---- layouts, converted from the tree of --layout-tree (default Build; built here if that builder
	// is not among --builders); Refit below always works on the Build tree
	auto treeOf = [&]( const std::string& name, BVH& own ) -> const BVH* {
		for (size_t b = 0; b < builders.size(); b++) if (name == builders[b]->name) return bvhs[b].get();
		for (const BuilderEntry& e : kBuilders) if (name == e.name) own.buildThreads = threads, e.build( own, mesh );
		return &own;
	};
	BVH ownBuild, ownLayoutTree;
	const BVH* buildTree = treeOf( "Build", ownBuild );
	const BVH* layoutTree = opt.layoutTree == "Build" ? buildTree : treeOf( opt.layoutTree, ownLayoutTree );
	std::vector<std::unique_ptr<LayoutInstance>> layouts;
	std::vector<size_t> layoutSys;  // system index of each entry of layouts
	for (const LayoutEntry& e : kLayouts)
	{
		if (!Selected( opt.layouts, e.name )) continue;
		Progress( L, std::string( "converting to " ) + e.name );
		std::unique_ptr<LayoutInstance> inst;
		SystemResult s;
		s.name = std::string( "tinybvh " ) + e.name, s.kind = "layout", s.what = e.what;
		std::string why;
		s.buildMs[0] = BestMs( opt.repeat, [&] { inst.reset(); }, [&] { inst = e.make( *layoutTree, &why ); } );
		if (!inst) { Fail( res, s, "conversion failed: " + why ); sys.push_back( s ); continue; }
		s.bytes = inst->bytes ? (double)inst->bytes : NaN;
		sys.push_back( s );
		layoutSys.push_back( sys.size() - 1 );
		layouts.push_back( std::move( inst ) );
	}

	// ---- Refit of the Build tree, one thread (it is one reverse pass). Unmoved vertices do the same
	// work as moved ones: every node is recomputed either way.
	{
		SystemResult s;
		s.name = "tinybvh Build+Refit", s.kind = "refit", s.what = "BVH::Refit() of the Build tree, 1 thread";
		BVH refitted = *buildTree;
		s.buildMs[0] = BestMs( 4 * opt.repeat, [] {}, [&] { refitted.Refit(); } );
		std::string why;
		if (!refitted.Refit()) Fail( res, s, std::string( "Refit(): " ) + refitted.LastError() );
		else if (!refitted.Validate( &why )) Fail( res, s, "Validate() after Refit(): " + why );
		sys.push_back( s );
	}

	// ---- tracers; Embree HIGH is the reference
	std::vector<std::pair<size_t, std::unique_ptr<Tracer>>> tracers;  // (system index, tracer)
	tracers.emplace_back( E_HIGH, std::make_unique<EmbreeTracer>( scenes[E_HIGH] ) );
	tracers.emplace_back( E_MEDIUM, std::make_unique<EmbreeTracer>( scenes[E_MEDIUM] ) );
	tracers.emplace_back( E_LOW, std::make_unique<EmbreeTracer>( scenes[E_LOW] ) );
	for (size_t b = 0; b < builders.size(); b++) tracers.emplace_back( firstBuilder + b, std::make_unique<TinyTracer<BVH>>( *bvhs[b] ) );
	for (size_t l = 0; l < layouts.size(); l++) tracers.emplace_back( layoutSys[l], layouts[l]->MakeTracer() );
	for (auto& t : tracers) sys[t.first].traced = true;

	// ---- validation (also the warm-up): every system against Embree HIGH, ray by ray
	const float tol = 2e-5f * scene.extent;
	for (size_t si = 0; si < sets.size(); si++)
	{
		const RaySet& set = *sets[si];
		const bool occ = IsOcclusion( set.kind );
		const std::string setName = rays.views[set.view].name + " " + kRayKindName[set.kind];
		Progress( L, "validating " + setName, si > 0 );
		Tracer& ref = *tracers[0].second;
		ref.Prepare( set.rays, occ ), ref.Trace( 0, set.rays.size(), occ );
		for (size_t k = 1; k < tracers.size(); k++)
		{
			Tracer& t = *tracers[k].second;
			SystemResult& s = sys[tracers[k].first];
			if (!t.Supports( set.kind )) continue;
			t.Prepare( set.rays, occ ), t.Trace( 0, set.rays.size(), occ );
			size_t bad = 0, examples = 0;
			for (size_t i = 0; i < set.rays.size(); i++)
			{
				s.hits[set.kind] += occ ? t.Occluded( i ) : t.T( i ) < 1e30f;
				bool differ;
				char line[256] = {};
				if (occ)
				{
					differ = t.Occluded( i ) != ref.Occluded( i );
					if (differ) std::snprintf( line, sizeof( line ), "%s ray %zu: %s, Embree HIGH %s", setName.c_str(), i,
						t.Occluded( i ) ? "occluded" : "free", ref.Occluded( i ) ? "occluded" : "free" );
				}
				else
				{
					const float a = t.T( i ), b = ref.T( i );
					differ = ( a < 1e30f ) != ( b < 1e30f ) || ( a < 1e30f && std::fabs( a - b ) > tol );
					if (!differ && a < 1e30f && t.Prim( i ) != ref.Prim( i )) s.primDiff[set.kind]++;
					if (differ) std::snprintf( line, sizeof( line ), "%s ray %zu: t %.7g prim %u, Embree HIGH t %.7g prim %u",
						setName.c_str(), i, a, a < 1e30f ? t.Prim( i ) : 0u, b, b < 1e30f ? ref.Prim( i ) : 0u );
				}
				if (differ) { bad++; if (examples++ < 3) s.problems.push_back( line ); }
			}
			s.rays[set.kind] += set.rays.size(), s.mismatches[set.kind] += bad;
			if (bad > opt.maxMismatch * set.rays.size())
				Fail( res, s, setName + ": " + std::to_string( bad ) + " of " + std::to_string( set.rays.size() ) + " rays disagree with Embree HIGH" );
		}
		sys[E_HIGH].rays[set.kind] += set.rays.size();
		for (size_t i = 0; i < set.rays.size(); i++) sys[E_HIGH].hits[set.kind] += occ ? ref.Occluded( i ) : ref.T( i ) < 1e30f;
	}

	// ---- single-thread timing: best of --repeat passes, systems interleaved within each pass
	for (auto& t : tracers) std::fill( sys[t.first].bestMs, sys[t.first].bestMs + 64, 1e30 );
	for (int pass = 0; pass < opt.repeat; pass++)
		for (size_t si = 0; si < sets.size(); si++)
		{
			const RaySet& set = *sets[si];
			const bool occ = IsOcclusion( set.kind );
			Progress( L, "tracing, 1 thread: pass " + std::to_string( pass + 1 ) + "/" + std::to_string( opt.repeat ) + ", " +
				rays.views[set.view].name + " " + kRayKindName[set.kind], pass + si > 0 );
			for (auto& tp : tracers)
			{
				if (!tp.second->Supports( set.kind ) || !sys[tp.first].valid) continue;
				tp.second->Prepare( set.rays, occ );
				tbx::Timer timer;
				tp.second->Trace( 0, set.rays.size(), occ );
				double& best = sys[tp.first].bestMs[si];
				best = std::min( best, timer.Millis() );
			}
		}
	auto aggregate = [&]( SystemResult& s, double* out )
	{
		for (int k = 0; k < RAY_KINDS; k++)
		{
			double raysK = 0, ms = 0;
			for (size_t si = 0; si < sets.size(); si++)
				if (sets[si]->kind == k && s.bestMs[si] < 1e30) raysK += (double)sets[si]->rays.size(), ms += s.bestMs[si];
			out[k] = ms > 0 ? raysK / ( ms * 1e3 ) : NaN;
		}
	};
	for (auto& t : tracers) if (sys[t.first].valid) aggregate( sys[t.first], sys[t.first].mrays );

	// ---- all threads: Embree HIGH and the fastest tinybvh system (geometric mean over the ray kinds)
	size_t bestTiny = 0;  // index into tracers; 0 (Embree HIGH) means none
	double bestScore = 0;
	int kinds = 0;
	for (int k = 0; k < RAY_KINDS; k++)
		for (const RaySet* set : sets) if (set->kind == k) { kinds++; break; }
	for (size_t ti = 1; ti < tracers.size(); ti++)
	{
		const SystemResult& s = sys[tracers[ti].first];
		if (s.kind == "embree" || !s.valid) continue;
		double logSum = 0;
		int n = 0;
		for (int k = 0; k < RAY_KINDS; k++) if (s.mrays[k] > 0) logSum += std::log( s.mrays[k] ), n++;
		if (n == kinds && n > 0 && std::exp( logSum / n ) > bestScore) bestScore = std::exp( logSum / n ), bestTiny = ti;
	}
	std::vector<size_t> mt = { 0 };
	if (bestTiny > 0) mt.push_back( bestTiny ), res.mtSystem = sys[tracers[bestTiny].first].name;
	for (size_t m : mt) std::fill( sys[tracers[m].first].bestMs, sys[tracers[m].first].bestMs + 64, 1e30 );
	for (int pass = 0; pass < opt.repeat; pass++)
		for (size_t si = 0; si < sets.size(); si++)
		{
			const RaySet& set = *sets[si];
			const bool occ = IsOcclusion( set.kind );
			Progress( L, "tracing, " + std::to_string( threads ) + " threads: pass " + std::to_string( pass + 1 ) + "/" +
				std::to_string( opt.repeat ) + ", " + rays.views[set.view].name + " " + kRayKindName[set.kind], pass + si > 0 );
			for (size_t m : mt)
			{
				Tracer& t = *tracers[m].second;
				if (!t.Supports( set.kind )) continue;
				t.Prepare( set.rays, occ );
				const size_t n = set.rays.size(), chunk = 4096, chunks = ( n + chunk - 1 ) / chunk;
				tbx::Timer timer;
				tbx::ParallelFor( (uint32_t)chunks, threads, [&]( uint32_t c, unsigned ) { t.Trace( c * chunk, std::min( n, ( c + 1 ) * chunk ), occ ); } );
				double& best = sys[tracers[m].first].bestMs[si];
				best = std::min( best, timer.Millis() );
			}
		}
	for (size_t m : mt) aggregate( sys[tracers[m].first], sys[tracers[m].first].mraysMT );

	tracers.clear();
	for (RTCScene s : scenes) if (s) rtcReleaseScene( s );
	rtcReleaseDevice( device );
	ProgressDone();
	return g_embreeFailed ? EXIT_EMBREE : EXIT_OK;
}

// ==== output ========================================================================================

std::string Fixed( double v, int decimals, int width )
{
	char b[64];
	if (std::isnan( v ) || v >= 1e29) std::snprintf( b, sizeof( b ), "%*s", width, "-" );
	else std::snprintf( b, sizeof( b ), "%*.*f", width, decimals, v );
	return b;
}

const SystemResult& EmbreeHigh( const SceneResult& r ) { return r.systems[2]; }
const SystemResult& EmbreeTreeHigh( const SceneResult& r ) { return r.systems[4]; }

// Speed relative to Embree HIGH: > 1 is faster. For build times ref/x, for ray rates x/ref.
double BuildRatio( double x, double ref ) { return x > 0 && ref > 0 ? ref / x : NaN; }
double RateRatio( double x, double ref ) { return x > 0 && ref > 0 ? x / ref : NaN; }

void PrintScene( const SceneResult& r, const Options& opt, unsigned threads )
{
	const SystemResult& eh = EmbreeHigh( r );
	const SystemResult& et = EmbreeTreeHigh( r );
	std::printf( "\n=== %s: %u triangles, bbox diagonal %.4g, %s scene, views:", r.label.c_str(), r.triCount, r.extent,
		r.interior ? "interior" : "exterior" );
	for (const View& v : r.views) std::printf( " %s", v.name.c_str() );
	std::printf( ", %u RRS rays; load average now %s ===\n", r.rrsRays, tbx::LoadAverage().c_str() );
	std::printf( "build: best of %d after a warm-up; x = speed relative to Embree HIGH (rtcCommitScene), > 1 faster.\n"
		"quality: SAH, EPO and RRS by the bench's own code with tinybvh's formula (C_TRAV %g, C_INT %g); x = value\n"
		"relative to Embree BuildBVH HIGH (binary, spatial splits), < 1 better. Layouts: conversion time from %s; Build+Refit: Refit() of the Build tree.\n",
		opt.repeat, (double)C_TRAV, (double)C_INT, opt.layoutTree.c_str() );
	std::printf( "%-30s %10s %6s %10s %6s %9s %10s %8s %6s %8s %6s %8s %6s\n", "system", "ms 1T", "x", ( "ms " + std::to_string( threads ) + "T" ).c_str(), "x",
		"nodes", "KiB", "SAH", "x", "EPO", "x", "RRS", "x" );
	for (const SystemResult& s : r.systems)
	{
		const bool layout = s.kind == "layout" || s.kind == "refit";  // a conversion or refit time: no ratio to a build
		std::printf( "%-30s %s %s %s %s %s %s %s %s %s %s %s %s\n", s.name.c_str(), Fixed( s.buildMs[0], 2, 10 ).c_str(),
			Fixed( layout ? NaN : BuildRatio( s.buildMs[0], eh.buildMs[0] ), 2, 6 ).c_str(), Fixed( s.buildMs[1], 2, 10 ).c_str(),
			Fixed( BuildRatio( s.buildMs[1], eh.buildMs[1] ), 2, 6 ).c_str(), Fixed( s.nodes, 0, 9 ).c_str(),
			Fixed( s.bytes / 1024, 0, 10 ).c_str(), Fixed( s.sah, 2, 8 ).c_str(), Fixed( s.sah / et.sah, 3, 6 ).c_str(),
			Fixed( s.epo, 2, 8 ).c_str(), Fixed( s.epo / et.epo, 3, 6 ).c_str(), Fixed( s.rrs, 2, 8 ).c_str(),
			Fixed( s.rrs / et.rrs, 3, 6 ).c_str() );
	}
	std::printf( "\ntraversal, 1 thread, MRays/s (best of %d; x = relative to Embree HIGH, > 1 faster); mismatches vs Embree HIGH\n", opt.repeat );
	std::printf( "%-30s", "system" );
	for (int k = 0; k < RAY_KINDS; k++) if (opt.rays[k]) std::printf( " %9s %6s", kRayKindName[k], "x" );
	std::printf( "  %9s  %s\n", "hits", "mismatches (same t, other prim)" );
	auto rateRow = [&]( const SystemResult& s, const double* v, const double* ref, const char* suffix )
	{
		std::printf( "%-30s", ( s.name + suffix ).c_str() );
		for (int k = 0; k < RAY_KINDS; k++)
			if (opt.rays[k]) std::printf( " %s %s", Fixed( v[k], 2, 9 ).c_str(), Fixed( RateRatio( v[k], ref[k] ), 2, 6 ).c_str() );
	};
	for (const SystemResult& s : r.systems)
	{
		if (!s.traced) continue;
		rateRow( s, s.mrays, eh.mrays, "" );
		size_t bad = 0, rays = 0, pd = 0, hits = 0;
		for (int k = 0; k < RAY_KINDS; k++) bad += s.mismatches[k], rays += s.rays[k], pd += s.primDiff[k], hits += s.hits[k];
		if (&s == &eh) std::printf( "  %9zu  (reference, %zu rays)\n", hits, rays );
		else std::printf( "  %9zu  %zu of %zu (%zu)%s\n", hits, bad, rays, pd, s.valid ? "" : "  INVALID" );
	}
	std::printf( "traversal, %u threads, MRays/s\n", threads );
	for (const SystemResult& s : r.systems)
		if (s.mraysMT[0] > 0 || s.mraysMT[1] > 0 || s.mraysMT[2] > 0 || s.mraysMT[3] > 0)
			rateRow( s, s.mraysMT, eh.mraysMT, "" ), std::printf( "\n" );
	bool any = false;
	for (const SystemResult& s : r.systems)
		for (const std::string& p : s.problems)
		{
			if (!any) std::printf( "disagreements and problems:\n" ), any = true;
			std::printf( "  %s: %s\n", s.name.c_str(), p.c_str() );
		}
	std::printf( "validation: %s\n", r.ok ? "passed" : "FAILED" );
}

std::string JsonString( const std::string& s )
{
	std::string o = "\"";
	for (char c : s)
	{
		if (c == '"' || c == '\\') o += '\\', o += c;
		else if ((unsigned char)c < 0x20) { char b[8]; std::snprintf( b, sizeof( b ), "\\u%04x", c ); o += b; }
		else o += c;
	}
	return o + "\"";
}

std::string JsonNum( double v )
{
	if (std::isnan( v ) || std::isinf( v ) || v >= 1e29) return "null";
	char b[64];
	std::snprintf( b, sizeof( b ), "%.6g", v );
	return b;
}

// One flat record per figure: CSV rows, and the same records in JSON.
struct Record { std::string scene, system, kind, metric; unsigned threads; double value, ratio; };

std::vector<Record> Records( const std::vector<SceneResult>& all, unsigned threads )
{
	std::vector<Record> out;
	for (const SceneResult& r : all)
	{
		const SystemResult& eh = EmbreeHigh( r );
		const SystemResult& et = EmbreeTreeHigh( r );
		for (const SystemResult& s : r.systems)
		{
			auto add = [&]( const char* metric, unsigned th, double v, double ratio )
			{
				if (!std::isnan( v ) && v < 1e29) out.push_back( { r.label, s.name, s.kind, metric, th, v, ratio } );
			};
			if (s.kind == "layout") add( "convert_ms", 1, s.buildMs[0], NaN );
			else if (s.kind == "refit") add( "refit_ms", 1, s.buildMs[0], NaN );
			else add( "build_ms", 1, s.buildMs[0], BuildRatio( s.buildMs[0], eh.buildMs[0] ) );
			add( "build_ms", threads, s.buildMs[1], BuildRatio( s.buildMs[1], eh.buildMs[1] ) );
			add( "nodes", 0, s.nodes, NaN );
			add( "bytes", 0, s.bytes, NaN );
			add( "sah", 0, s.sah, s.sah / et.sah );
			add( "epo", 0, s.epo, s.epo / et.epo );
			add( "rrs", 0, s.rrs, s.rrs / et.rrs );
			add( "rrs_steps", 0, s.rrsSteps, NaN );
			add( "rrs_tests", 0, s.rrsTests, NaN );
			for (int k = 0; k < RAY_KINDS; k++)
			{
				const std::string m = std::string( "mrays_" ) + kRayKindName[k];
				add( m.c_str(), 1, s.mrays[k], RateRatio( s.mrays[k], eh.mrays[k] ) );
				add( m.c_str(), threads, s.mraysMT[k], RateRatio( s.mraysMT[k], eh.mraysMT[k] ) );
				if (s.traced && s.rays[k] > 0)
				{
					add( ( std::string( "rays_" ) + kRayKindName[k] ).c_str(), 0, (double)s.rays[k], NaN );
					add( ( std::string( "hits_" ) + kRayKindName[k] ).c_str(), 0, (double)s.hits[k], NaN );
					add( ( std::string( "mismatches_" ) + kRayKindName[k] ).c_str(), 0, (double)s.mismatches[k], NaN );
				}
			}
		}
	}
	return out;
}

bool WriteCsv( const std::string& file, const std::vector<SceneResult>& all, const Options& opt, unsigned threads )
{
	std::FILE* f = std::fopen( file.c_str(), "w" );
	if (!f) return false;
	for (const auto& m : Machine( opt, threads )) std::fprintf( f, "# %s: %s\n", m.first.c_str(), m.second.c_str() );
	std::fprintf( f, "# ratio: speed relative to Embree HIGH (build_ms, mrays_*: > 1 faster) or value relative to "
		"Embree BuildBVH HIGH (sah, epo, rrs: < 1 better)\n" );
	std::fprintf( f, "scene,system,kind,metric,threads,value,ratio\n" );
	for (const Record& r : Records( all, threads ))
		std::fprintf( f, "%s,%s,%s,%s,%u,%.6g,%s\n", r.scene.c_str(), r.system.c_str(), r.kind.c_str(), r.metric.c_str(),
			r.threads, r.value, std::isnan( r.ratio ) ? "" : JsonNum( r.ratio ).c_str() );
	return std::fclose( f ) == 0;
}

bool WriteJson( const std::string& file, const std::vector<SceneResult>& all, const Options& opt, unsigned threads )
{
	std::FILE* f = std::fopen( file.c_str(), "w" );
	if (!f) return false;
	std::fprintf( f, "{\n  \"machine\": {" );
	bool first = true;
	for (const auto& m : Machine( opt, threads ))
		std::fprintf( f, "%s\n    %s: %s", first ? "" : ",", JsonString( m.first ).c_str(), JsonString( m.second ).c_str() ), first = false;
	std::fprintf( f, "\n  },\n  \"scenes\": [" );
	for (size_t i = 0; i < all.size(); i++)
	{
		const SceneResult& r = all[i];
		std::fprintf( f, "%s\n    { \"scene\": %s, \"source\": %s, \"triangles\": %u, \"interior\": %s, \"validation\": %s,\n"
			"      \"multithread_system\": %s,\n      \"views\": [", i ? "," : "", JsonString( r.label ).c_str(),
			JsonString( r.source ).c_str(), r.triCount, r.interior ? "true" : "false", r.ok ? "\"passed\"" : "\"FAILED\"",
			JsonString( r.mtSystem ).c_str() );
		for (size_t v = 0; v < r.views.size(); v++)
		{
			const View& w = r.views[v];
			std::fprintf( f, "%s{ \"name\": %s, \"eye\": [%s, %s, %s], \"target\": [%s, %s, %s], \"fov\": %s }", v ? ", " : "",
				JsonString( w.name ).c_str(), JsonNum( w.eye.x ).c_str(), JsonNum( w.eye.y ).c_str(), JsonNum( w.eye.z ).c_str(),
				JsonNum( w.target.x ).c_str(), JsonNum( w.target.y ).c_str(), JsonNum( w.target.z ).c_str(), JsonNum( w.fovDeg ).c_str() );
		}
		std::fprintf( f, "],\n      \"problems\": [" );
		bool fp = true;
		for (const SystemResult& s : r.systems)
			for (const std::string& p : s.problems)
				std::fprintf( f, "%s%s", fp ? "" : ", ", JsonString( s.name + ": " + p ).c_str() ), fp = false;
		std::fprintf( f, "] }" );
	}
	std::fprintf( f, "\n  ],\n  \"records\": [" );
	const std::vector<Record> rec = Records( all, threads );
	for (size_t i = 0; i < rec.size(); i++)
	{
		const Record& r = rec[i];
		std::fprintf( f, "%s\n    { \"scene\": %s, \"system\": %s, \"kind\": %s, \"metric\": %s, \"threads\": %u, \"value\": %s, \"ratio\": %s }",
			i ? "," : "", JsonString( r.scene ).c_str(), JsonString( r.system ).c_str(), JsonString( r.kind ).c_str(),
			JsonString( r.metric ).c_str(), r.threads, JsonNum( r.value ).c_str(), JsonNum( r.ratio ).c_str() );
	}
	std::fprintf( f, "\n  ]\n}\n" );
	return std::fclose( f ) == 0;
}

// A compact markdown table per scene, for the README.
bool WriteMarkdown( const std::string& file, const std::vector<SceneResult>& all, const Options& opt, unsigned threads )
{
	std::FILE* f = std::fopen( file.c_str(), "w" );
	if (!f) return false;
	const auto m = Machine( opt, threads );
	auto get = [&]( const char* k ) { for (const auto& x : m) if (x.first == k) return x.second; return std::string(); };
	std::fprintf( f, "Machine: %s (%s), %s hardware threads, %s; %s, %s %s %s. %s. Command: `%s`.\n\n", get( "cpu" ).c_str(),
		get( "isa" ).c_str(), get( "hardware_threads" ).c_str(), get( "date" ).c_str(), get( "compiler" ).c_str(),
		get( "build_type" ).c_str(), get( "cxx_flags" ).c_str(), get( "isa_flags" ).c_str(),
		( "tinybvh " + get( "tinybvh" ) + ", Embree " + get( "embree" ) ).c_str(), get( "command" ).c_str() );
	std::fprintf( f, "Build ms (x: speed relative to Embree HIGH; layouts: conversion ms from the %s tree; Build+Refit: Refit() ms of the "
		"Build tree); SAH, EPO, RRS (the bench's formulas for every tree); MRays/s on 1 thread (x: relative to Embree HIGH). Best of %d.\n",
		opt.layoutTree.c_str(), opt.repeat );
	for (const SceneResult& r : all)
	{
		const SystemResult& eh = EmbreeHigh( r );
		std::fprintf( f, "\n**%s** (%u triangles, %s)%s\n\n", r.label.c_str(), r.triCount, r.interior ? "interior" : "exterior",
			r.ok ? "" : " - VALIDATION FAILED" );
		std::fprintf( f, "| system | build ms 1T | build ms %uT | SAH | EPO | RRS |", threads );
		for (int k = 0; k < RAY_KINDS; k++) if (opt.rays[k]) std::fprintf( f, " %s |", kRayKindName[k] );
		std::fprintf( f, "\n|---|---:|---:|---:|---:|---:|" );
		for (int k = 0; k < RAY_KINDS; k++) if (opt.rays[k]) std::fprintf( f, "---:|" );
		std::fprintf( f, "\n" );
		auto cell = [&]( double v, int dec, double ratio ) -> std::string
		{
			if (std::isnan( v ) || v >= 1e29) return "-";
			std::string s = Fixed( v, dec, 0 );
			if (!std::isnan( ratio )) s += " (" + Fixed( ratio, 2, 0 ) + "x)";
			return s;
		};
		for (const SystemResult& s : r.systems)
		{
			std::fprintf( f, "| %s%s | %s | %s | %s | %s | %s |", s.name.c_str(), s.valid ? "" : " (INVALID)",
				cell( s.buildMs[0], s.kind == "refit" ? 3 : 1, s.kind == "layout" || s.kind == "refit" ? NaN : BuildRatio( s.buildMs[0], eh.buildMs[0] ) ).c_str(),
				cell( s.buildMs[1], 1, BuildRatio( s.buildMs[1], eh.buildMs[1] ) ).c_str(), cell( s.sah, 1, NaN ).c_str(),
				cell( s.epo, 1, NaN ).c_str(), cell( s.rrs, 1, NaN ).c_str() );
			for (int k = 0; k < RAY_KINDS; k++)
				if (opt.rays[k]) std::fprintf( f, " %s |", cell( s.mrays[k], 2, RateRatio( s.mrays[k], eh.mrays[k] ) ).c_str() );
			std::fprintf( f, "\n" );
		}
		for (const SystemResult& s : r.systems)
			if (s.mraysMT[0] > 0 || s.mraysMT[1] > 0 || s.mraysMT[2] > 0 || s.mraysMT[3] > 0)
			{
				std::fprintf( f, "| %s, %u threads | | | | | |", s.name.c_str(), threads );
				for (int k = 0; k < RAY_KINDS; k++)
					if (opt.rays[k]) std::fprintf( f, " %s |", cell( s.mraysMT[k], 2, RateRatio( s.mraysMT[k], eh.mraysMT[k] ) ).c_str() );
				std::fprintf( f, "\n" );
			}
	}
	return std::fclose( f ) == 0;
}

// ==== main ==========================================================================================

bool ParseArgs( int argc, char** argv, Options& opt, bool* help )
{
	*help = false;
	auto value = [&]( int& i ) -> const char*
	{
		if (i + 1 >= argc) { std::fprintf( stderr, "%s needs a value\n", argv[i] ); return nullptr; }
		return argv[++i];
	};
	auto number = [&]( int& i, double lo, double hi, double& out ) -> bool
	{
		const char* v = value( i );
		if (!v) return false;
		char* end = nullptr;
		out = std::strtod( v, &end );
		if (*end != 0 || !( out >= lo && out <= hi ))
		{
			std::fprintf( stderr, "%s: '%s' is not a number in %g..%g\n", argv[i - 1], v, lo, hi );
			return false;
		}
		return true;
	};
	bool quickScene = true, width = false, height = false, rrs = false, epo = false, repeat = false;
	for (int i = 0; i < argc; i++) opt.commandLine += ( i ? " " : "" ) + std::string( i == 0 ? "tinybvh_bench" : argv[i] );
	for (int i = 1; i < argc; i++)
	{
		const std::string a = argv[i];
		double d = 0;
		if (a == "--help" || a == "-h") { *help = true; return true; }
		else if (a == "--scene")
		{
			while (i + 1 < argc && argv[i + 1][0] != '-') opt.scenes.push_back( argv[++i] );
			quickScene = false;
		}
		else if (a == "--builders") { const char* v = value( i ); if (!v) return false; opt.builders = SplitList( v ); }
		else if (a == "--layouts") { const char* v = value( i ); if (!v) return false; opt.layouts = SplitList( v ); }
		else if (a == "--rays")
		{
			const char* v = value( i );
			if (!v) return false;
			std::fill( opt.rays, opt.rays + RAY_KINDS, false );
			for (const std::string& k : SplitList( v ))
			{
				int found = -1;
				for (int j = 0; j < RAY_KINDS; j++) if (k == kRayKindName[j]) found = j;
				if (found < 0) { std::fprintf( stderr, "--rays: unknown ray set '%s' (primary, tiled, shadow, diffuse)\n", k.c_str() ); return false; }
				opt.rays[found] = true;
			}
		}
		else if (a == "--threads") { if (!number( i, 1, 1024, d )) return false; opt.threads = (unsigned)d; }
		else if (a == "--repeat") { if (!number( i, 1, 1000, d )) return false; opt.repeat = (int)d, repeat = true; }
		else if (a == "--quick") opt.quick = true;
		else if (a == "--width") { if (!number( i, 16, 16384, d )) return false; opt.width = (uint32_t)d, width = true; }
		else if (a == "--height") { if (!number( i, 16, 16384, d )) return false; opt.height = (uint32_t)d, height = true; }
		else if (a == "--rrs-rays") { if (!number( i, 0, 1 << 26, d )) return false; opt.rrsRays = (uint32_t)d, rrs = true; }
		else if (a == "--epo-sample") { if (!number( i, 1, 1e9, d )) return false; opt.epoSample = (uint32_t)d, epo = true; }
		else if (a == "--embree-leaf") { if (!number( i, 1, RTC_BUILD_MAX_PRIMITIVES_PER_LEAF, d )) return false; opt.embreeLeaf = (uint32_t)d; }
		else if (a == "--layout-tree") { const char* v = value( i ); if (!v) return false; opt.layoutTree = v; }
		else if (a == "--max-mismatch") { if (!number( i, 0, 1, d )) return false; opt.maxMismatch = d; }
		else if (a == "--csv") { const char* v = value( i ); if (!v) return false; opt.csv = v; }
		else if (a == "--json") { const char* v = value( i ); if (!v) return false; opt.json = v; }
		else if (a == "--md") { const char* v = value( i ); if (!v) return false; opt.md = v; }
		else if (a == "--save-rays") { const char* v = value( i ); if (!v) return false; opt.saveRays = v; }
		else if (a == "--load-rays") { const char* v = value( i ); if (!v) return false; opt.loadRays = v; }
		else { std::fprintf( stderr, "unknown argument %s (see --help)\n", a.c_str() ); return false; }
	}
	if (opt.width % 16 || opt.height % 16) { std::fprintf( stderr, "--width and --height must be multiples of 16\n" ); return false; }
	if (opt.quick)
	{
		if (quickScene) opt.scenes = { "bunny_lowres" };
		if (!width) opt.width = 160;
		if (!height) opt.height = 96;
		if (!rrs) opt.rrsRays = 16384;
		if (!epo) opt.epoSample = 4;
		if (!repeat) opt.repeat = 1;
	}
	if (opt.scenes.empty())
	{
		const std::string dir = tbx::SharedPath( "scenes" );
		if (DIR* d = opendir( dir.c_str() ))
		{
			while (dirent* e = readdir( d ))
			{
				const std::string n = e->d_name;
				if (n.size() > 4 && n.compare( n.size() - 4, 4, ".obj" ) == 0) opt.scenes.push_back( n.substr( 0, n.size() - 4 ) );
			}
			closedir( d );
		}
		std::sort( opt.scenes.begin(), opt.scenes.end() );
		if (opt.scenes.empty()) { std::fprintf( stderr, "no .obj files in %s (use --scene)\n", dir.c_str() ); return false; }
	}
	for (const std::string& b : opt.builders)
	{
		bool known = false;
		for (const BuilderEntry& e : kBuilders) known = known || b == e.name;
		if (!known) { std::fprintf( stderr, "--builders: unknown builder '%s' (see --help)\n", b.c_str() ); return false; }
	}
	bool treeKnown = false;
	for (const BuilderEntry& e : kBuilders) treeKnown = treeKnown || opt.layoutTree == e.name;
	if (!treeKnown) { std::fprintf( stderr, "--layout-tree: unknown builder '%s' (see --help)\n", opt.layoutTree.c_str() ); return false; }
	for (const std::string& l : opt.layouts)
	{
		bool known = false;
		for (const LayoutEntry& e : kLayouts) known = known || l == e.name;
		if (!known) { std::fprintf( stderr, "--layouts: unknown layout '%s' (see --help)\n", l.c_str() ); return false; }
	}
	return true;
}

} // namespace

int main( int argc, char** argv )
{
	Options opt;
	bool help = false;
	if (!ParseArgs( argc, argv, opt, &help )) return EXIT_USAGE;
	if (help)
	{
		PrintHelp( argv[0] );
		for (const BuilderEntry& b : kBuilders) std::printf( " %s", b.name );
		std::printf( "\nLayouts:" );
		for (const LayoutEntry& l : kLayouts) std::printf( " %s", l.name );
		std::printf( "\nExit codes: 0 fine, 1 validation failed, 2 bad usage or unreadable scene, 3 Embree error.\n" );
		return EXIT_OK;
	}
	g_tty = isatty( 2 ) != 0;
	const unsigned threads = opt.threads ? opt.threads : tbx::ThreadCount();
	std::printf( "tinybvh_bench: tinybvh vs Embree, every figure validated first\n" );
	for (const auto& m : Machine( opt, threads )) std::printf( "  %-22s %s\n", m.first.c_str(), m.second.c_str() );
	std::fflush( stdout );

	std::vector<SceneResult> all;
	int rc = EXIT_OK;
	for (const std::string& spec : opt.scenes)
	{
		SceneResult res;
		const int r = RunScene( spec, opt, threads, res );
		if (r == EXIT_USAGE || r == EXIT_EMBREE) return r;
		PrintScene( res, opt, threads );
		std::fflush( stdout );
		if (!res.ok) rc = EXIT_VALIDATION;
		all.push_back( std::move( res ) );
		// rewritten after every scene: a long run that is stopped keeps what it has measured
		bool written = true;
		if (!opt.csv.empty()) written = WriteCsv( opt.csv, all, opt, threads ) && written;
		if (!opt.json.empty()) written = WriteJson( opt.json, all, opt, threads ) && written;
		if (!opt.md.empty()) written = WriteMarkdown( opt.md, all, opt, threads ) && written;
		if (!written) std::fprintf( stderr, "could not write one of the output files\n" );
	}
	std::printf( "\n%s\n", rc == EXIT_OK ? "all systems agree with Embree" : "VALIDATION FAILED (see above)" );
	return rc;
}
