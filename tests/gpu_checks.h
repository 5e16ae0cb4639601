// gpu_checks.h - what test_gpu_layouts.cpp and test_kernels.cpp share: the three GPU layouts of one
// triangle soup, and a ray set with the binary BVH's answers, which both check against (where a
// layout disagrees with the BVH, CheckClosest / CheckOccluded settle the ray with the brute-force
// oracle in double precision).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <utility>
#include <vector>

#include "test_common.h"

namespace tbt
{

/// A triangle soup (copied: the BVH borrows it), its BVH, and BVH_GPU, BVH4_GPU, BVH8_CWBVH converted
/// from that BVH.
struct GPULayouts
{
	std::vector<tinybvh::bvhvec4> tris;
	tinybvh::BVH bvh;
	tinybvh::BVH_GPU g2;
	tinybvh::BVH4_GPU g4;
	tinybvh::BVH8_CWBVH g8;
	::testing::AssertionResult Make( const std::vector<tinybvh::bvhvec4>& triangles )
	{
		tris = triangles;
		bvh.Build( tris.data(), TriCount() );
		if (!g2.ConvertFrom( bvh ) || !g4.ConvertFrom( bvh ) || !g8.ConvertFrom( bvh ))
			return ::testing::AssertionFailure() << "convert: " << g2.LastError() << g4.LastError() << g8.LastError();
		return ::testing::AssertionSuccess();
	}
	uint32_t TriCount() const { return (uint32_t)( tris.size() / 3 ); }
	const float* Verts() const { return (const float*)tris.data(); }
	SceneBounds Bounds() const { return BoundsOf( Verts(), TriCount() ); }
	/// f( name, layout ) for each of the three.
	template <class F> void ForEach( F&& f ) const { f( "BVH_GPU", g2 ), f( "BVH4_GPU", g4 ), f( "CWBVH", g8 ); }
};

/// Rays with the BVH's closest hits and occlusion query distances derived from them.
struct GPURaySet
{
	std::vector<ORay> rays;
	std::vector<OHit> bvhHits;
	std::vector<float> occT;
	Tolerance tol;
	TriangleOracle oracle;
	GPURaySet( const GPULayouts& l, std::vector<ORay> rayList, uint64_t seed )
		: rays( std::move( rayList ) ), oracle( l.Verts(), l.TriCount() )
	{
		const SceneBounds b = l.Bounds();
		tol = ToleranceFor( b );
		const std::vector<LibHit> h = TraceClosest( l.bvh, rays );
		bvhHits.resize( h.size() );
		for (size_t i = 0; i < h.size(); i++) bvhHits[i].t = h[i].t, bvhHits[i].prim = h[i].hit ? h[i].prim : kMiss;
		occT = OcclusionDistances( bvhHits, b.extent, seed );
	}
	/// Closest hits and occlusion answers of a layout checked against the BVH; prints the summary.
	void Check( const std::string& what, const std::vector<LibHit>& closestHits, const std::vector<uint8_t>& occluded ) const
	{
		CheckReport closest, occlusion;
		CheckClosest( oracle, rays, 1e30f, bvhHits, closestHits, tol, closest );
		CheckOccluded( oracle, rays, occT, bvhHits, occluded, tol, occlusion );
		EXPECT_EQ( closest.failures, 0u ) << what << " closest: " << closest.Summary();
		EXPECT_EQ( occlusion.failures, 0u ) << what << " occlusion: " << occlusion.Summary();
		std::printf( "[ gpu      ] %s closest: %s\n[ gpu      ] %s occlusion: %s\n", what.c_str(), closest.Summary().c_str(),
			what.c_str(), occlusion.Summary().c_str() );
	}
};

// Triangles halving in size towards a corner (120 of them, one per level): the builder's depth
// limit is reached, so the GPU layouts' fixed traversal stacks are exercised to the full.
inline std::vector<tinybvh::bvhvec4> DeepSoup()
{
	std::vector<tinybvh::bvhvec4> v;
	float s = 1;
	for (int i = 0; i < 120; i++, s *= 0.5f)
	{
		v.push_back( tinybvh::bvhvec4( s, 0, 0, 0 ) ), v.push_back( tinybvh::bvhvec4( s * 1.5f, 0, 0, 0 ) );
		v.push_back( tinybvh::bvhvec4( s, s * 0.5f, s * 0.25f, 0 ) );
	}
	return v;
}
/// count scene rays, then one ray straight at each triangle (in order), down to the deepest leaves.
inline std::vector<ORay> DeepSoupRays( const GPULayouts& l, size_t count )
{
	std::vector<ORay> rays = MakeSceneRays( l.Verts(), l.TriCount(), l.Bounds(), count, 11 );
	for (uint32_t i = 0; i < l.TriCount(); i++)
	{
		const tinybvh::bvhvec4* t = &l.tris[i * 3];
		const float cx = ( t[0].x + t[1].x + t[2].x ) / 3, cy = ( t[0].y + t[1].y + t[2].y ) / 3, cz = ( t[0].z + t[1].z + t[2].z ) / 3;
		const float size = t[1].x - t[0].x;
		rays.push_back( MakeORay( cx, cy + 0.001f * size, cz - size, 0, -0.001f, 1 ) );
	}
	return rays;
}

// ---- GPU TLAS ---------------------------------------------------------------------------------

/// A TLAS scene: two meshes, each in the three GPU layouts (six BLASes: BLAS k is mesh k / 3 in layout
/// k % 3), instances placed with random rotations, scales (one axis mirrored now and then) and
/// translations; cpu: the CPU TLAS over the meshes' BVHs, gpu: the TLAS_GPU over the GPU layouts
/// (ConvertFrom( cpu )), gpuBuilt: the same through TLAS_GPU::Build. flat: the world triangles (for
/// making rays only).
struct GPUTLASScene
{
	GPULayouts mesh[2];
	std::vector<tinybvh::BLASInstance> inst;
	tinybvh::BVHBase* cpuBlas[6] = {};
	tinybvh::BVHBase* gpuBlas[6] = {};
	tinybvh::BVH cpu;
	tinybvh::TLAS_GPU gpu, gpuBuilt;
	std::vector<float> flat;
	::testing::AssertionResult Make( const std::vector<tinybvh::bvhvec4>& a, const std::vector<tinybvh::bvhvec4>& b, uint32_t count, uint64_t seed )
	{
		for (int m = 0; m < 2; m++)
		{
			auto made = mesh[m].Make( m ? b : a );
			if (!made) return made;
			for (int k = 0; k < 3; k++) cpuBlas[m * 3 + k] = &mesh[m].bvh;
			gpuBlas[m * 3] = &mesh[m].g2, gpuBlas[m * 3 + 1] = &mesh[m].g4, gpuBlas[m * 3 + 2] = &mesh[m].g8;
		}
		const SceneBounds b0 = mesh[0].Bounds(), b1 = mesh[1].Bounds();
		const float size = (float)std::max( b0.extent, b1.extent ), spread = size * std::cbrt( (float)count ) * 0.6f;
		Rng rng( seed );
		inst.clear(), flat.clear();
		for (uint32_t i = 0; i < count; i++)
		{
			tinybvh::BLASInstance bi( i % 6 );
			// rotation about y, then x (yaw, pitch), per-axis scale in [0.5, 1.5], sometimes mirrored
			const float yaw = rng.Range( 0, 6.2831853f ), pitch = rng.Range( -1.2f, 1.2f );
			const float cy = std::cos( yaw ), sy = std::sin( yaw ), cp = std::cos( pitch ), sp = std::sin( pitch );
			const float R[9] = { cy, 0, sy, sy * sp, cp, -cy * sp, -sy * cp, sp, cy * cp };
			float S[3] = { rng.Range( 0.5f, 1.5f ), rng.Range( 0.5f, 1.5f ), rng.Range( 0.5f, 1.5f ) };
			if (rng.Below( 4 ) == 0) S[rng.Below( 3 )] *= -1;
			for (int r = 0; r < 3; r++)
			{
				for (int c = 0; c < 3; c++) bi.transform[r * 4 + c] = R[r * 3 + c] * S[c];
				bi.transform[r * 4 + 3] = rng.Range( -spread, spread );
			}
			inst.push_back( bi );
			for (const tinybvh::bvhvec4& v : mesh[( i % 6 ) / 3].tris)
			{
				for (int r = 0; r < 3; r++)
					flat.push_back( (float)( (double)bi.transform[r * 4] * v.x + (double)bi.transform[r * 4 + 1] * v.y +
						(double)bi.transform[r * 4 + 2] * v.z + bi.transform[r * 4 + 3] ) );
				flat.push_back( 0 );
			}
		}
		cpu.Build( inst.data(), count, cpuBlas, 6 );
		if (cpu.LastError()[0]) return ::testing::AssertionFailure() << "CPU TLAS: " << cpu.LastError();
		if (!gpu.SetBLASes( gpuBlas, 6 ) || !gpu.ConvertFrom( cpu )) return ::testing::AssertionFailure() << "TLAS_GPU: " << gpu.LastError();
		std::vector<tinybvh::BLASInstance> copy = inst;  // TLAS_GPU::Build keeps (borrows) its instances
		builtInst.swap( copy );
		if (!gpuBuilt.Build( builtInst.data(), count, gpuBlas, 6 )) return ::testing::AssertionFailure() << "TLAS_GPU::Build: " << gpuBuilt.LastError();
		return ::testing::AssertionSuccess();
	}
	SceneBounds Bounds() const { return BoundsOf( flat.data(), flat.size() / 12 ); }
	std::vector<ORay> Rays( size_t count, uint64_t seed ) const { return MakeSceneRays( flat.data(), flat.size() / 12, Bounds(), count, seed ); }
	std::vector<tinybvh::BLASInstance> builtInst;
};

/// One ray's answer through a TLAS: hit, t, prim (the BLAS's), inst.
struct TLASHit
{
	bool hit = false;
	float t = 0;
	uint32_t prim = kMiss, inst = kMiss;
};
inline uint32_t InstOfHit( const tinybvh::Ray& r )
{
#if INST_IDX_BITS == 32
	return r.hit.inst;
#else
	return r.hit.prim >> ( 32 - INST_IDX_BITS );
#endif
}
inline uint32_t PrimOfHit( const tinybvh::Ray& r )
{
#if INST_IDX_BITS == 32
	return r.hit.prim;
#else
	return r.hit.prim & ( ( 1u << ( 32 - INST_IDX_BITS ) ) - 1 );
#endif
}
/// Closest hits of a TLAS (BVH or TLAS_GPU) with ray mask 'mask'.
template <class TLAS> std::vector<TLASHit> TraceTLAS( const TLAS& tlas, const std::vector<ORay>& rays, uint32_t mask = 0xFFFF )
{
	std::vector<TLASHit> out( rays.size() );
	for (size_t i = 0; i < rays.size(); i++)
	{
		tinybvh::Ray r = ToRay( rays[i] );
		r.mask = mask;
		tlas.Intersect( r );
		if (r.hit.t < 1e30f) out[i].hit = true, out[i].t = r.hit.t, out[i].prim = PrimOfHit( r ), out[i].inst = InstOfHit( r );
	}
	return out;
}
template <class TLAS> std::vector<uint8_t> OccludedTLAS( const TLAS& tlas, const std::vector<ORay>& rays, const std::vector<float>& tmax,
	uint32_t mask = 0xFFFF )
{
	std::vector<uint8_t> out( rays.size() );
	for (size_t i = 0; i < rays.size(); i++)
	{
		tinybvh::Ray r = ToRay( rays[i], tmax[i] );
		r.mask = mask;
		out[i] = tlas.IsOccluded( r ) ? 1 : 0;
	}
	return out;
}
/// Occlusion query distances around the closest hits (a random factor in [0.5, 1.5]).
inline std::vector<float> TLASOcclusionDistances( const std::vector<TLASHit>& closest, double extent, uint64_t seed )
{
	std::vector<OHit> h( closest.size() );
	for (size_t i = 0; i < h.size(); i++) h[i].t = closest[i].t, h[i].prim = closest[i].hit ? closest[i].prim : kMiss;
	return OcclusionDistances( h, extent, seed );
}

/// Answers of a GPU TLAS against those of the CPU TLAS: the same hit or miss, t within tol, the same
/// instance and prim unless t agrees to 1e-6 x extent (shared edges, coincident surfaces); the same
/// occlusion. The float triangle test of the GPU layouts differs from the BVH's double test only on
/// rays that graze a silhouette edge: at most 1 in 1000 rays may differ.
inline void CompareTLAS( const std::string& what, const std::vector<TLASHit>& want, const std::vector<TLASHit>& got,
	const std::vector<uint8_t>& wantOcc, const std::vector<uint8_t>& gotOcc, const SceneBounds& b )
{
	const double tol = ToleranceFor( b ).tolT, same = 1e-6 * b.extent;
	size_t differ = 0, instDiffer = 0, occDiffer = 0, hits = 0;
	std::string first;
	for (size_t i = 0; i < want.size(); i++)
	{
		const TLASHit &w = want[i], &g = got[i];
		hits += w.hit;
		bool ok = w.hit == g.hit && ( !w.hit || std::fabs( (double)w.t - g.t ) <= tol );
		if (ok && w.hit && ( w.prim != g.prim || w.inst != g.inst )) ok = std::fabs( (double)w.t - g.t ) <= same, instDiffer++;
		if (!ok && differ++ == 0)
			first = "ray " + std::to_string( i ) + ": CPU " + ( w.hit ? "t " + std::to_string( w.t ) + " prim " + std::to_string( w.prim ) +
				" inst " + std::to_string( w.inst ) : std::string( "miss" ) ) + ", GPU " + ( g.hit ? "t " + std::to_string( g.t ) +
				" prim " + std::to_string( g.prim ) + " inst " + std::to_string( g.inst ) : std::string( "miss" ) );
		occDiffer += wantOcc[i] != gotOcc[i];
	}
	EXPECT_GT( hits, want.size() / 10 ) << what << ": too few hits for a meaningful test";
	EXPECT_LE( differ, want.size() / 1000 ) << what << ": " << differ << " of " << want.size() << " rays differ; first: " << first;
	EXPECT_LE( occDiffer, want.size() / 1000 ) << what << ": " << occDiffer << " occlusion answers differ";
	std::printf( "[ gpu tlas ] %s: %zu rays, %zu hits; %zu differ (%zu other prim/instance at the same t), %zu occlusion answers differ\n",
		what.c_str(), want.size(), hits, differ, instDiffer, occDiffer );
}

} // namespace tbt
