// maint_checks.h - what test_refit, test_optimize and test_serialize share: the tree checked against
// the brute-force oracle on the vertices as they are now, and a smooth vertex animation.
#pragma once

#include <cmath>
#include <vector>

#include "test_common.h"

namespace tbt
{

/// Closest and any-hit answers of 'bvh' against brute force over 'tris' (3 bvhvec4 per triangle;
/// for an indexed tree pass the flattened triangles): no failures allowed.
template <class Layout> ::testing::AssertionResult MatchesOracle( const Layout& bvh, const std::vector<tinybvh::bvhvec4>& tris,
	uint32_t rayCount, uint64_t seed )
{
	const uint32_t n = (uint32_t)( tris.size() / 3 );
	const SceneBounds bounds = BoundsOf( Floats( tris ), n );
	const std::vector<ORay> rays = MakeSceneRays( Floats( tris ), n, bounds, TestRayCount( rayCount ), seed );
	const TriangleOracle oracle( Floats( tris ), n );
	std::vector<OHit> expected( rays.size() );
	oracle.Closest( rays.data(), rays.size(), 1e30f, expected.data() );
	const std::vector<float> occT = OcclusionDistances( expected, bounds.extent, seed + 1 );
	CheckReport closest, occlusion;
	CheckClosest( oracle, rays, 1e30f, expected, TraceClosest( bvh, rays ), ToleranceFor( bounds ), closest );
	CheckOccluded( oracle, rays, occT, expected, TraceOccluded( bvh, rays, occT ), ToleranceFor( bounds ), occlusion );
	if (closest.failures || occlusion.failures)
		return ::testing::AssertionFailure() << "closest: " << closest.Summary() << "\nany hit: " << occlusion.Summary();
	return ::testing::AssertionSuccess();
}

/// A smooth, non-rigid deformation (a travelling wave plus a twist) of 'amount' x the extent; the same
/// function for shared vertices, so indexed and flat meshes move alike.
inline tinybvh::bvhvec4 Animate( const tinybvh::bvhvec4& v, float phase, float amount, float extent )
{
	const float a = amount * extent, k = 6.2831853f / extent;
	const float c = std::cos( 0.3f * phase * v.y * k ), s = std::sin( 0.3f * phase * v.y * k );
	const float x = c * v.x - s * v.z, z = s * v.x + c * v.z;
	return tinybvh::bvhvec4( x + a * std::sin( k * v.y + phase ), v.y + a * std::cos( k * v.z + 2 * phase ), z + a * std::sin( k * v.x - phase ), v.w );
}

inline float ExtentOf( const std::vector<tinybvh::bvhvec4>& v )
{
	const SceneBounds b = BoundsOf( Floats( v ), v.size() / 3 );
	return (float)b.extent;
}

} // namespace tbt
