// collide.cpp - a sphere rolling over a mesh, kept on the surface with BVH::IntersectSphere: each
// step moves it forward, then finds the lowest height at which it no longer touches the mesh
// (bisection on IntersectSphere between a centre on the surface and one high above), so it rides over the bumps of a procedural terrain. Checks that it
// touches but never penetrates, and writes a side view with the path (headless, one PNG).
//   collide [--steps N] [--width W] [--height H] [--out file.png]
#define TINYBVH_IMPLEMENTATION
#include "tiny_bvh.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "camera.h"
#include "image.h"
#include "options.h"
#include "parallel.h"
#include "timer.h"

using namespace tinybvh;

static float Height( float x, float z ) { return 0.3f * std::sin( 1.7f * x ) * std::cos( 1.3f * z ) + 0.15f * std::sin( 4.1f * x + 1 ); }

int main( int argc, char** argv )
{
	int steps = 200, W = 400, H = 200;
	std::string out = "collide.png";
	const char* usage = "usage: collide [--steps N (200)] [--width W (400)] [--height H (200)] [--out file.png (collide.png)]\n";
	const int parsed = tbx::ParseOptions( argc, argv, { { "--steps", &steps }, { "--width", &W }, { "--height", &H }, { "--out", &out } }, usage );
	if (parsed >= 0) return parsed;
	if (steps < 1 || W < 1 || H < 1) { fprintf( stderr, "collide: steps, width and height must be positive\n%s", usage ); return 2; }
	// Terrain: an N x N grid over [-5, 5]^2, two triangles per cell.
	const int N = 128;
	std::vector<bvhvec4> tris;
	auto P = [&]( int i, int j ) { const float x = -5 + 10.0f * i / N, z = -5 + 10.0f * j / N; return bvhvec4( x, Height( x, z ), z, 0 ); };
	for (int j = 0; j < N; j++) for (int i = 0; i < N; i++)
	{
		tris.push_back( P( i, j ) ), tris.push_back( P( i + 1, j ) ), tris.push_back( P( i + 1, j + 1 ) );
		tris.push_back( P( i, j ) ), tris.push_back( P( i + 1, j + 1 ) ), tris.push_back( P( i, j + 1 ) );
	}
	BVH bvh;
	bvh.Build( tris.data(), (uint32_t)tris.size() / 3 );
	const float r = 0.25f;
	std::vector<bvhvec3> path;
	int bad = 0;
	tbx::Timer timer;
	uint64_t queries = 0;
	for (int s = 0; s < steps; s++)
	{
		const float x = -4 + 8.0f * s / ( steps - 1 > 0 ? steps - 1 : 1 ), z = 0.3f;
		// the sphere rests at the lowest y where it does not touch: bisect between touching and free
		float lo = Height( x, z ), hi = 2;  // lo: touches (centre on the surface), hi: free
		for (int k = 0; k < 30; k++)
		{
			const float mid = 0.5f * ( lo + hi );
			( bvh.IntersectSphere( bvhvec3( x, mid, z ), r ) ? lo : hi ) = mid;
			queries++;
		}
		const bvhvec3 c( x, hi, z );
		// touching within 1% of the radius, never penetrating
		if (!bvh.IntersectSphere( c, r * 1.01f ) || bvh.IntersectSphere( c, r * 0.99f )) bad++;
		queries += 2;
		path.push_back( c );
	}
	const double ms = timer.Millis();
	// Side view: terrain by ray tracing, the sphere's path as circles (analytic, no BVH).
	tbx::Camera cam;
	cam.eye = bvhvec3( 0, 0.5f, -9 ), cam.target = bvhvec3( 0, 0, 0 ), cam.aspect = (float)W / H, cam.fovY = 35;
	const tbx::Camera::Basis basis = cam.MakeBasis();
	std::vector<uint8_t> pixels( (size_t)W * H * 3 );
	tbx::ParallelFor( H, 0, [&]( uint32_t y, unsigned ) {
		for (int x = 0; x < W; x++)
		{
			Ray ray( cam.eye, tbx::Camera::PixelDirection( basis, x, (int)y, W, H ) );
			bvh.Intersect( ray );
			bvhvec3 c( 0.8f, 0.85f, 0.9f );
			if (ray.hit.t < 1e30f) c = bvhvec3( 0.3f, 0.5f, 0.3f ) * ( 0.5f + 0.5f * std::fmin( 1.0f, 6 / ray.hit.t ) );
			for (size_t k = 0; k < path.size(); k += 10)  // every 10th position
			{
				const bvhvec3 oc = ray.O - path[k];
				const float b = tinybvh_dot( oc, ray.D ), disc = b * b - ( tinybvh_dot( oc, oc ) - r * r );
				if (disc >= 0 && -b - std::sqrt( disc ) < ray.hit.t) c = bvhvec3( 0.9f, 0.2f + 0.6f * k / path.size(), 0.1f );
			}
			uint8_t* px = &pixels[( (size_t)y * W + x ) * 3];
			px[0] = (uint8_t)( c.x * 255 ), px[1] = (uint8_t)( c.y * 255 ), px[2] = (uint8_t)( c.z * 255 );
		}
	} );
	std::string error;
	if (!tbx::SavePNG( out, W, H, pixels.data(), &error )) { fprintf( stderr, "%s\n", error.c_str() ); return 1; }
	printf( "%d steps over %zu triangles: %llu IntersectSphere queries in %.1f ms (%.2f us each); %d steps off the surface -> %s\n",
		steps, tris.size() / 3, (unsigned long long)queries, ms, 1000 * ms / (double)queries, bad, out.c_str() );
	return bad == 0 ? 0 : 1;
}
