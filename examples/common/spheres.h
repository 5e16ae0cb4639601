// spheres.h - analytic spheres as custom geometry: the callbacks of BVH::Build( getAABB, count )
// and of customIntersect / customIsOccluded over one list of spheres. Header-only, part of
// tbx_common; used by the custom example and by the tests of custom geometry under a TLAS and in
// the wide layouts.
#pragma once

#include <cmath>
#include <cstdint>
#include <vector>

#include "tiny_bvh.h"

namespace tbx
{

/// The spheres the callbacks below read (centre xyz, radius w; in the object space of their BVH).
/// The callbacks are plain functions (no user pointer), hence one list per process.
inline std::vector<tinybvh::bvhvec4>& Spheres()
{
	static std::vector<tinybvh::bvhvec4> list;
	return list;
}

/// Nearest t in (1e-5, ray.hit.t) where the ray meets sphere s (1e-5: a shadow ray leaving the
/// surface does not hit its own sphere). D need not be unit length: under a TLAS the object-space
/// ray is not renormalised, so t stays the world distance.
inline bool SphereHit( const tinybvh::bvhvec4& s, const tinybvh::Ray& ray, float& t )
{
	using namespace tinybvh;
	const bvhvec3 oc = ray.O - bvhvec3( s );
	const float a = tinybvh_dot( ray.D, ray.D ), b = tinybvh_dot( oc, ray.D ), c = tinybvh_dot( oc, oc ) - s.w * s.w;
	const float disc = b * b - a * c;
	if (disc < 0) return false;
	const float q = std::sqrt( disc ), t0 = ( -b - q ) / a, t1 = ( -b + q ) / a;
	t = t0 > 1e-5f ? t0 : t1;
	return t > 1e-5f && t < ray.hit.t;
}

inline void SphereAABB( const unsigned i, tinybvh::bvhvec3& bmin, tinybvh::bvhvec3& bmax )
{
	const tinybvh::bvhvec4& s = Spheres()[i];
	bmin = tinybvh::bvhvec3( s.x - s.w, s.y - s.w, s.z - s.w ), bmax = tinybvh::bvhvec3( s.x + s.w, s.y + s.w, s.z + s.w );
}
/// Closest hit: t, prim = the sphere's index, u = v = 0.
inline bool SphereIntersect( tinybvh::Ray& ray, const unsigned i )
{
	float t;
	if (!SphereHit( Spheres()[i], ray, t )) return false;
	ray.hit.t = t, ray.hit.u = ray.hit.v = 0, ray.hit.prim = i;
	return true;
}
inline bool SphereOccluded( const tinybvh::Ray& ray, const unsigned i )
{
	float t;
	return SphereHit( Spheres()[i], ray, t );
}

/// bvh over every sphere of Spheres(), with the intersect / occlusion callbacks set.
inline void BuildSpheres( tinybvh::BVH& bvh )
{
	bvh.Build( SphereAABB, (uint32_t)Spheres().size() );
	bvh.customIntersect = SphereIntersect, bvh.customIsOccluded = SphereOccluded;
}

} // namespace tbx
