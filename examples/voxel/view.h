// view.h - the camera of the voxel renderer (tbx::Camera), camera paths, and the reprojection of
// part 5: a world point is found in the previous frame through the previous camera's frustum planes.
#pragma once

#include <string>
#include <vector>

#include "camera.h"
#include "dda.h"

namespace voxel
{

/// One camera placement: eye, target, vertical field of view in degrees.
struct CameraKey { float3 eye{ 1.4f, 0.9f, 1.6f }, target{ 0.5f, 0.3f, 0.5f }; float fov = 50; };

/// Parses "ex,ey,ez,tx,ty,tz[,fov]" keys separated by ';' (a path when more than one). False on a
/// malformed string.
bool ParseCameraPath( const std::string& s, std::vector<CameraKey>& path );
/// The camera at f in [0, 1] along a path (linear between keys).
CameraKey CameraAt( const std::vector<CameraKey>& path, float f );
inline tbx::Camera MakeCamera( const CameraKey& k, float aspect )
{
	tbx::Camera c;
	c.eye = k.eye, c.target = k.target, c.fovY = k.fov, c.aspect = aspect;
	return c;
}

/// The four side planes of a camera's view frustum (left, right, top, bottom), normals pointing
/// inwards: dot(n, p) - d is the distance of p from the plane, positive inside.
struct Frustum
{
	tinybvh::bvhvec4 plane[4];
	float3 eye;
	static Frustum Of( const tbx::Camera& cam );
	float Distance( int i, const float3& p ) const { return tinybvh_dot( float3( plane[i] ), p ) - plane[i].w; }
	/// Where p was seen in a w x h image of this camera (continuous pixel coordinates; pixel x spans
	/// [x, x + 1)), as in part 5: x = w dLeft / (dLeft + dRight). False when p is behind the eye.
	bool Project( const float3& p, int w, int h, float& x, float& y ) const
	{
		const float dl = Distance( 0, p ), dr = Distance( 1, p ), dt = Distance( 2, p ), db = Distance( 3, p );
		if (!( dl + dr > 0 ) || !( dt + db > 0 )) return false;
		x = w * dl / ( dl + dr ), y = h * dt / ( dt + db );
		return true;
	}
};

} // namespace voxel
