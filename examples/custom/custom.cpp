// custom.cpp - custom geometry as a BLAS: a BVH over analytic spheres (the manual's AABB callback
// plus intersect / occlusion callbacks, in common/spheres.h) placed under one TLAS with triangle
// meshes (the teapot), with shadow rays. The sphere test takes object-space rays whose direction is
// not unit length, because a TLAS does not renormalise (t stays in world units). Headless: writes
// one PNG.
//   custom [--width W] [--height H] [--out file.png]
#define TINYBVH_IMPLEMENTATION
#include "tiny_bvh.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "camera.h"
#include "hits.h"
#include "image.h"
#include "mesh.h"
#include "options.h"
#include "parallel.h"
#include "paths.h"
#include "spheres.h"

using namespace tinybvh;

int main( int argc, char** argv )
{
	int W = 320, H = 240;
	std::string out = "custom.png";
	const char* usage = "usage: custom [--width W (320)] [--height H (240)] [--out file.png (custom.png)]\n";
	const int parsed = tbx::ParseOptions( argc, argv, { { "--width", &W }, { "--height", &H }, { "--out", &out } }, usage );
	if (parsed >= 0) return parsed;
	if (W < 1 || H < 1) { fprintf( stderr, "custom: width and height must be positive\n%s", usage ); return 2; }
	tbx::Mesh teapot;
	std::string error;
	if (!tbx::LoadOBJ( tbx::SharedPath( "scenes/teapot.obj" ), teapot, &error )) { fprintf( stderr, "%s\n", error.c_str() ); return 1; }
	const bvhvec3 ext = teapot.bmax - teapot.bmin;
	const float size = std::fmax( ext.x, std::fmax( ext.y, ext.z ) );
	// A ring of spheres around the teapot, and a floor of spheres.
	std::vector<bvhvec4>& spheres = tbx::Spheres();
	for (int i = 0; i < 24; i++)
	{
		const float a = i * 6.2831853f / 24;
		spheres.push_back( bvhvec4( std::cos( a ) * size, ( i % 3 ) * 0.2f * size, std::sin( a ) * size, 0.12f * size ) );
	}
	for (int z = -6; z <= 6; z++) for (int x = -6; x <= 6; x++) spheres.push_back( bvhvec4( x * 0.25f * size, -10.0f * size, z * 0.25f * size, 9.9f * size ) );
	BVH sphereBVH, teapotBVH;
	tbx::BuildSpheres( sphereBVH );
	teapotBVH.Build( teapot.tris.data(), teapot.triCount );
	BVHBase* blas[2] = { &teapotBVH, &sphereBVH };
	BLASInstance inst[3] = { BLASInstance( 1 ), BLASInstance( 0 ), BLASInstance( 0 ) };
	const bvhvec3 tc = ( teapot.bmin + teapot.bmax ) * 0.5f;
	inst[1].transform[3] = -tc.x, inst[1].transform[7] = -teapot.bmin.y, inst[1].transform[11] = -tc.z;
	// the second teapot: mirrored in x, half size, on the ring
	inst[2].transform[0] = -0.5f, inst[2].transform[5] = 0.5f, inst[2].transform[10] = 0.5f;
	inst[2].transform[3] = 0.5f * size, inst[2].transform[7] = 0.2f * size, inst[2].transform[11] = -0.5f * size;
	BVH tlas;
	tlas.Build( inst, 3, blas, 2 );
	if (tlas.LastError()[0]) { fprintf( stderr, "TLAS: %s\n", tlas.LastError() ); return 1; }
	tbx::Camera cam;
	cam.eye = bvhvec3( 0.9f * size, 1.1f * size, -2.2f * size ), cam.target = bvhvec3( 0, 0.2f * size, 0 ), cam.aspect = (float)W / H;
	const tbx::Camera::Basis basis = cam.MakeBasis();
	const bvhvec3 light = tinybvh_normalize( bvhvec3( -0.5f, 1, -0.4f ) );
	std::vector<uint8_t> pixels( (size_t)W * H * 3 );
	size_t sphereHits = 0, teapotHits = 0;
	std::vector<uint32_t> kinds( (size_t)W * H, 0 );
	tbx::ParallelFor( H, 0, [&]( uint32_t y, unsigned ) {
		for (int x = 0; x < W; x++)
		{
			Ray ray( cam.eye, tbx::Camera::PixelDirection( basis, x, (int)y, W, H ) );
			tlas.Intersect( ray );
			bvhvec3 c( 0.55f, 0.65f, 0.85f );
			if (ray.hit.t < 1e30f)
			{
				const uint32_t ii = tbx::HitInstance( ray.hit ), prim = tbx::HitPrimitive( ray.hit );
				const BLASInstance& in = inst[ii];
				const bvhvec3 P = ray.O + ray.D * ray.hit.t;
				const float* m = in.invTransform.cell;
				const bvhvec3 Po( m[0] * P.x + m[1] * P.y + m[2] * P.z + m[3], m[4] * P.x + m[5] * P.y + m[6] * P.z + m[7], m[8] * P.x + m[9] * P.y + m[10] * P.z + m[11] );
				bvhvec3 n0;
				if (in.blasIdx == 1) n0 = Po - bvhvec3( spheres[prim] );  // sphere: radial normal
				else
				{
					const bvhvec4* t = &teapot.tris[prim * 3];
					n0 = tinybvh_cross( bvhvec3( t[1] ) - bvhvec3( t[0] ), bvhvec3( t[2] ) - bvhvec3( t[0] ) );
				}
				bvhvec3 n = tinybvh_normalize( bvhvec3( m[0] * n0.x + m[4] * n0.y + m[8] * n0.z, m[1] * n0.x + m[5] * n0.y + m[9] * n0.z,
					m[2] * n0.x + m[6] * n0.y + m[10] * n0.z ) );
				if (tinybvh_dot( n, ray.D ) > 0) n = n * -1.0f;
				const bool shadow = tlas.IsOccluded( Ray( P + n * ( 1e-4f * size ), light ) );
				const float d = shadow ? 0 : std::fmax( 0.0f, tinybvh_dot( n, light ) );
				const bvhvec3 albedo = in.blasIdx == 1 ? ( spheres[prim].w > size ? bvhvec3( 0.7f, 0.7f, 0.6f ) : bvhvec3( 0.9f, 0.3f, 0.2f ) ) : bvhvec3( 0.3f, 0.6f, 0.9f );
				c = albedo * ( 0.15f + 0.85f * d );
				kinds[(size_t)y * W + x] = 1 + in.blasIdx;
			}
			uint8_t* px = &pixels[( (size_t)y * W + x ) * 3];
			px[0] = (uint8_t)( std::fmin( c.x, 1.0f ) * 255 ), px[1] = (uint8_t)( std::fmin( c.y, 1.0f ) * 255 ), px[2] = (uint8_t)( std::fmin( c.z, 1.0f ) * 255 );
		}
	} );
	for (uint32_t k : kinds) sphereHits += k == 2, teapotHits += k == 1;
	if (!tbx::SavePNG( out, W, H, pixels.data(), &error )) { fprintf( stderr, "%s\n", error.c_str() ); return 1; }
	printf( "%zu spheres (custom geometry) + 2 teapot instances under one TLAS: %zu sphere pixels, %zu teapot pixels -> %s\n",
		spheres.size(), sphereHits, teapotHits, out.c_str() );
	return sphereHits > 0 && teapotHits > 0 ? 0 : 1;  // both kinds must be visible
}
