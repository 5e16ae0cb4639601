// view.cpp - camera paths and the frustum planes (see view.h).
#include "view.h"

#include <cstdio>
#include <sstream>

namespace voxel
{

bool ParseCameraPath( const std::string& s, std::vector<CameraKey>& path )
{
	path.clear();
	std::stringstream keys( s );
	std::string key;
	while (std::getline( keys, key, ';' ))
	{
		float v[7] = { 0, 0, 0, 0, 0, 0, 50 };
		char extra = 0;
		const int n = std::sscanf( key.c_str(), "%f,%f,%f,%f,%f,%f,%f%c", v, v + 1, v + 2, v + 3, v + 4, v + 5, v + 6, &extra );
		if (n != 6 && n != 7) return false;
		if (!( v[6] > 0 && v[6] < 180 )) return false;
		CameraKey k;
		k.eye = float3( v[0], v[1], v[2] ), k.target = float3( v[3], v[4], v[5] ), k.fov = v[6];
		path.push_back( k );
	}
	return !path.empty();
}

CameraKey CameraAt( const std::vector<CameraKey>& path, float f )
{
	if (path.size() < 2) return path.empty() ? CameraKey() : path[0];
	f = f < 0 ? 0 : f > 1 ? 1 : f;
	const float p = f * ( path.size() - 1 );
	const size_t i = p >= path.size() - 1 ? path.size() - 2 : (size_t)p;
	const float a = p - i;
	CameraKey k;
	k.eye = path[i].eye + ( path[i + 1].eye - path[i].eye ) * a;
	k.target = path[i].target + ( path[i + 1].target - path[i].target ) * a;
	k.fov = path[i].fov + ( path[i + 1].fov - path[i].fov ) * a;
	return k;
}

Frustum Frustum::Of( const tbx::Camera& cam )
{
	// corners of the image plane at distance 1; each side plane holds the eye and two corners
	const tbx::Camera::Basis b = cam.MakeBasis();
	const float3 tl = b.forward - b.right - b.down, tr = b.forward + b.right - b.down;
	const float3 bl = b.forward - b.right + b.down, br = b.forward + b.right + b.down;
	Frustum f;
	f.eye = cam.eye;
	auto plane = [&]( const float3& a, const float3& c ) {  // through eye, eye + a, eye + c
		const float3 n = tinybvh_normalize( tinybvh_cross( a, c ) );
		return tinybvh::bvhvec4( n, tinybvh_dot( n, cam.eye ) );
	};
	f.plane[0] = plane( bl, tl );  // left: normal towards +right
	f.plane[1] = plane( tr, br );  // right
	f.plane[2] = plane( tl, tr );  // top: normal towards +down
	f.plane[3] = plane( br, bl );  // bottom
	// orient every normal into the frustum (the view direction is inside)
	for (int i = 0; i < 4; i++)
		if (f.Distance( i, cam.eye + b.forward ) < 0) f.plane[i] = tinybvh::bvhvec4( float3( f.plane[i] ) * -1.0f, -f.plane[i].w );
	return f;
}

} // namespace voxel
