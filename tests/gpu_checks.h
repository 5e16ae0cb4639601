// gpu_checks.h - what test_gpu_layouts.cpp and test_kernels.cpp share: the three GPU layouts of one
// triangle soup, and a ray set with the binary BVH's answers, which both check against (where a
// layout disagrees with the BVH, CheckClosest / CheckOccluded settle the ray with the brute-force
// oracle in double precision).
#pragma once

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

} // namespace tbt
