// gpu_minimal.cpp - tracing on an OpenCL device: build a BVH on the CPU, convert it to the three GPU
// layouts, upload each, trace one batch of rays, print a few hits, and check every hit against the
// CPU reference of the layout. Exit code 0: all agree; 1: a mismatch or an OpenCL failure; 77: no
// OpenCL device (ctest reports the test as skipped).
#define TINYBVH_IMPLEMENTATION
#include "tiny_bvh.h"
#include "tinybvh_cl.h"

#include <cmath>
#include <cstdio>
#include <vector>

using tinybvh::bvhvec3;
using tinybvh::bvhvec4;

// A wavy 64 x 64 terrain of 8192 triangles in x, z in [-1, 1].
static std::vector<bvhvec4> Terrain()
{
	const int n = 64;
	auto h = []( float x, float z ) { return 0.1f * std::sin( 7 * x ) * std::cos( 5 * z ); };
	std::vector<bvhvec4> v;
	for (int j = 0; j < n; j++) for (int i = 0; i < n; i++)
	{
		const float x0 = -1 + 2.0f * i / n, x1 = -1 + 2.0f * ( i + 1 ) / n, z0 = -1 + 2.0f * j / n, z1 = -1 + 2.0f * ( j + 1 ) / n;
		const bvhvec4 a( x0, h( x0, z0 ), z0, 0 ), b( x1, h( x1, z0 ), z0, 0 ), c( x1, h( x1, z1 ), z1, 0 ), d( x0, h( x0, z1 ), z1, 0 );
		v.push_back( a ), v.push_back( b ), v.push_back( c ), v.push_back( a ), v.push_back( c ), v.push_back( d );
	}
	return v;
}

// Traces the batch with one uploaded layout; compares with the layout's CPU Intersect.
template <class Layout> static bool Run( const char* name, const Layout& layout, tinybvh_cl::Device& dev,
	const tinybvh_cl::Program& prog, const std::vector<tinybvh::Ray>& rays )
{
	std::vector<tinybvh::GPURay> in( rays.size() );
	for (size_t i = 0; i < rays.size(); i++) in[i] = tinybvh_cl::ToGPURay( rays[i] );
	std::vector<tinybvh::GPUHit> hits( rays.size() );
	tinybvh_cl::Scene scene;
	double ms = 0;
	if (!scene.Upload( dev, layout ) || !scene.Trace( dev, prog, in.data(), (uint32_t)in.size(), hits.data(), &ms ))
	{
		std::fprintf( stderr, "gpu_minimal: %s: %s\n", name, scene.error.c_str() );
		return false;
	}
	size_t hitCount = 0, mismatches = 0;
	for (size_t i = 0; i < rays.size(); i++)
	{
		tinybvh::Ray cpu = rays[i];
		layout.Intersect( cpu );
		const bool gpuHit = hits[i].prim != 0xffffffffu, cpuHit = cpu.hit.t < rays[i].hit.t;
		hitCount += gpuHit ? 1 : 0;
		// a different triangle at the same distance is a ray through a shared edge: both are right
		if (gpuHit != cpuHit || ( gpuHit && std::fabs( hits[i].t - cpu.hit.t ) > 1e-4f * cpu.hit.t ))
		{
			if (mismatches++ < 3) std::fprintf( stderr, "  ray %zu: GPU %s t = %g prim %u, CPU %s t = %g prim %u\n", i, gpuHit ? "hit" : "miss",
				hits[i].t, hits[i].prim, cpuHit ? "hit" : "miss", cpu.hit.t, cpu.hit.prim );
		}
	}
	const tinybvh::GPUHit& c = hits[rays.size() / 2 + 128];  // the centre of the image
	std::printf( "%-10s %zu rays, %zu hits, kernel %.3f ms; centre ray: triangle %d at t = %.4f; %zu differ from the CPU\n", name,
		rays.size(), hitCount, ms, c.prim == 0xffffffffu ? -1 : (int)c.prim, c.t, mismatches );
	return mismatches == 0;
}

int main()
{
	const std::vector<bvhvec4> tris = Terrain();
	const uint32_t triCount = (uint32_t)tris.size() / 3;

	// Build on the CPU; each GPU layout converts from the binary BVH.
	tinybvh::BVH bvh;
	bvh.Build( tris.data(), triCount );
	tinybvh::BVH_GPU bvh2;
	tinybvh::BVH4_GPU bvh4;
	tinybvh::BVH8_CWBVH cwbvh;
	if (!bvh2.ConvertFrom( bvh ) || !bvh4.ConvertFrom( bvh ) || !cwbvh.ConvertFrom( bvh ))
	{
		std::fprintf( stderr, "gpu_minimal: conversion failed: %s%s%s\n", bvh2.LastError(), bvh4.LastError(), cwbvh.LastError() );
		return 1;
	}

	// A camera above the terrain looking down at it: 256 x 256 rays.
	std::vector<tinybvh::Ray> rays;
	for (int y = 0; y < 256; y++) for (int x = 0; x < 256; x++)
		rays.emplace_back( bvhvec3( 0, 1.5f, -2.5f ), bvhvec3( ( x - 128 ) / 128.0f, ( y - 128 ) / 128.0f - 0.6f, 1.0f ) );

	tinybvh_cl::Device dev;
	if (!dev.Open())
	{
		std::printf( "gpu_minimal: skipped: %s\n", dev.error.c_str() );
		return 77;
	}
	std::printf( "gpu_minimal: %u triangles on %s (%s)\n", triCount, dev.name.c_str(), dev.platformName.c_str() );
	tinybvh_cl::Program prog;
	if (!prog.Build( dev ))
	{
		std::fprintf( stderr, "gpu_minimal: building the kernels failed:\n%s\n", prog.log.c_str() );
		return 1;
	}
	bool ok = Run( "BVH_GPU", bvh2, dev, prog, rays );
	ok = Run( "BVH4_GPU", bvh4, dev, prog, rays ) && ok;
	ok = Run( "CWBVH", cwbvh, dev, prog, rays ) && ok;
	if (!ok) std::fprintf( stderr, "gpu_minimal: FAILED (GPU and CPU answers differ)\n" );
	return ok ? 0 : 1;
}
