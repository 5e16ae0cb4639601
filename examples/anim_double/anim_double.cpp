// anim_double.cpp - the anim scene (samurai_monastry + animated bunny instances, TLAS rebuilt every
// frame) placed 1e7 units from the origin and traced in double precision: BVH_Double BLASes under a
// double TLAS (BLASInstanceEx), RayEx rays. At 1e7 a float has a spacing of 1 unit, coarser than the
// scene's detail, so the same scene traced in float there falls apart; in double it renders as at
// the origin. Each frame is checked: per pixel, the instance hit in double at 1e7 must match the one
// hit by a float TLAS of the same scene at the origin (>= 98% of pixels); the float TLAS at 1e7 is
// traced too and its agreement printed, to show what double buys. Headless: <out>_<frame>.png.
//   anim_double [--frames N] [--width W] [--height H] [--grid G] [--out prefix] [--offset D]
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
#include "timer.h"

using namespace tinybvh;

// Rotation about y with uniform scale, translation t (double); the float copy for the reference.
static void Pose( float angle, double scale, const bvhdbl3& t, double* m )
{
	const double c = std::cos( angle ) * scale, s = std::sin( angle ) * scale;
	const double cells[16] = { c, 0, s, t.x, 0, scale, 0, t.y, -s, 0, c, t.z, 0, 0, 0, 1 };
	for (int i = 0; i < 16; i++) m[i] = cells[i];
}

int main( int argc, char** argv )
{
	int frames = 2, W = 320, H = 200, grid = 4;
	double offset = 1e7;
	std::string out = "anim_double";
	const char* usage = "usage: anim_double [--frames N (2)] [--width W (320)] [--height H (200)] [--grid G (4)]\n"
		"                   [--out PREFIX (anim_double)] [--offset D: distance of the scene from the origin (1e7)]\n";
	const int parsed = tbx::ParseOptions( argc, argv, { { "--frames", &frames }, { "--width", &W }, { "--height", &H },
		{ "--grid", &grid }, { "--out", &out }, { "--offset", &offset } }, usage );
	if (parsed >= 0) return parsed;
	if (frames < 1 || W < 1 || H < 1 || grid < 1) { fprintf( stderr, "anim_double: frames, width, height and grid must be positive\n%s", usage ); return 2; }
	tbx::Mesh world, bunny;
	std::string error;
	if (!tbx::LoadOBJ( tbx::SharedPath( "scenes/samurai_monastry.obj" ), world, &error ) ||
		!tbx::LoadOBJ( tbx::SharedPath( "scenes/bunny_lowres.obj" ), bunny, &error ))
	{
		fprintf( stderr, "%s\n", error.c_str() );
		return 1;
	}
	auto toDouble = []( const tbx::Mesh& m ) {
		std::vector<bvhdbl3> d( m.tris.size() );
		for (size_t i = 0; i < d.size(); i++) d[i] = bvhdbl3( m.tris[i].x, m.tris[i].y, m.tris[i].z );
		return d;
	};
	const std::vector<bvhdbl3> worldD = toDouble( world ), bunnyD = toDouble( bunny );
	BVH_Double worldBVH, bunnyBVH;  // double BLASes (object space: near their own origin)
	worldBVH.Build( worldD.data(), world.triCount );
	bunnyBVH.Build( bunnyD.data(), bunny.triCount );
	BVH_Double* blasD[2] = { &worldBVH, &bunnyBVH };
	BVH worldF, bunnyF;  // float BLASes for the comparison renders
	worldF.Build( world.tris.data(), world.triCount );
	bunnyF.Build( bunny.tris.data(), bunny.triCount );
	BVHBase* blasF[2] = { &worldF, &bunnyF };
	const uint32_t instCount = 1 + grid * grid;
	std::vector<BLASInstanceEx> instD( instCount );
	std::vector<BLASInstance> instF0( instCount ), instF1( instCount );  // float: at the origin, at the offset
	for (uint32_t i = 1; i < instCount; i++) instD[i].blasIdx = instF0[i].blasIdx = instF1[i].blasIdx = 1;
	const bvhvec3 wext = world.bmax - world.bmin, bext = bunny.bmax - bunny.bmin;
	const double bunnyScale = 0.06 * std::fmax( wext.x, wext.z ) / std::fmax( bext.x, std::fmax( bext.y, bext.z ) );
	const bvhdbl3 shift( offset, offset, offset );
	tbx::Camera cam = tbx::FrameBounds( world.bmin, world.bmax, (float)W / H );
	const tbx::Camera::Basis basis = cam.MakeBasis();
	const bvhvec3 light = tinybvh_normalize( bvhvec3( 0.4f, 1.0f, 0.3f ) );
	std::vector<uint8_t> pixels( (size_t)W * H * 3 );
	std::vector<uint32_t> refInst( (size_t)W * H ), dblInst( (size_t)W * H ), fltInst( (size_t)W * H );
	BVH_Double tlasD;
	BVH tlasF0, tlasF1;
	bool ok = true;
	for (int f = 0; f < frames; f++)
	{
		const float time = f * 0.25f;
		for (uint32_t i = 0; i < instCount; i++)
		{
			double m[16];
			if (i == 0) Pose( 0, 1, bvhdbl3( 0, 0, 0 ), m );
			else
			{
				const int gx = ( i - 1 ) % grid, gz = ( i - 1 ) / grid;
				const bvhdbl3 pos( world.bmin.x + wext.x * ( gx + 0.5 ) / grid - ( bunny.bmin.x + bunny.bmax.x ) * 0.5 * bunnyScale,
					world.bmin.y + wext.y * ( 0.15 + 0.05 * std::sin( time + i ) ), world.bmin.z + wext.z * ( gz + 0.5 ) / grid );
				Pose( time + i, bunnyScale, pos, m );
			}
			for (int k = 0; k < 16; k++) instD[i].transform[k] = m[k], instF0[i].transform[k] = instF1[i].transform[k] = (float)m[k];
			instD[i].transform[3] += shift.x, instD[i].transform[7] += shift.y, instD[i].transform[11] += shift.z;
			instF1[i].transform[3] = (float)instD[i].transform[3], instF1[i].transform[7] = (float)instD[i].transform[7], instF1[i].transform[11] = (float)instD[i].transform[11];
		}
		tbx::Timer ft;
		tlasD.Build( instD.data(), instCount, blasD, 2 );
		const double tlasMs = ft.Millis();
		tlasF0.Build( instF0.data(), instCount, blasF, 2 );
		tlasF1.Build( instF1.data(), instCount, blasF, 2 );
		if (tlasD.LastError()[0] || tlasF0.LastError()[0]) { fprintf( stderr, "TLAS: %s %s\n", tlasD.LastError(), tlasF0.LastError() ); return 1; }
		ft.Reset();
		tbx::ParallelFor( H, 0, [&]( uint32_t y, unsigned ) {
			for (int x = 0; x < W; x++)
			{
				const bvhvec3 d = tbx::Camera::PixelDirection( basis, x, (int)y, W, H );
				const size_t p = (size_t)y * W + x;
				RayEx ray( bvhdbl3( cam.eye.x + shift.x, cam.eye.y + shift.y, cam.eye.z + shift.z ), bvhdbl3( d.x, d.y, d.z ) );
				tlasD.Intersect( ray );
				Ray r0( cam.eye, d ), r1( bvhvec3( (float)( cam.eye.x + shift.x ), (float)( cam.eye.y + shift.y ), (float)( cam.eye.z + shift.z ) ), d );
				tlasF0.Intersect( r0 );
				tlasF1.Intersect( r1 );
				refInst[p] = r0.hit.t < 1e30f ? tbx::HitInstance( r0.hit ) : ~0u, fltInst[p] = r1.hit.t < 1e30f ? tbx::HitInstance( r1.hit ) : ~0u;
				dblInst[p] = ray.hit.t < 1e300 ? (uint32_t)ray.hit.inst : ~0u;
				bvhvec3 c( 0.6f, 0.7f, 0.9f );
				if (ray.hit.t < 1e300)
				{
					const BLASInstanceEx& in = instD[ray.hit.inst];
					const bvhdbl3* t = in.blasIdx == 0 ? &worldD[ray.hit.prim * 3] : &bunnyD[ray.hit.prim * 3];
					const bvhdbl3 n0 = tinybvh_cross( t[1] - t[0], t[2] - t[0] );
					const double* m = in.invTransform;
					bvhdbl3 n = tinybvh_normalize( bvhdbl3( m[0] * n0.x + m[4] * n0.y + m[8] * n0.z, m[1] * n0.x + m[5] * n0.y + m[9] * n0.z,
						m[2] * n0.x + m[6] * n0.y + m[10] * n0.z ) );
					if (tinybvh_dot( n, ray.D ) > 0) n = n * -1.0;
					const bvhdbl3 P = ray.O + ray.D * ray.hit.t + n * ( 1e-4 * tinybvh_length( wext ) );
					const bool shadow = tlasD.IsOccluded( RayEx( P, bvhdbl3( light.x, light.y, light.z ) ) );
					const float diff = shadow ? 0 : (float)std::fmax( 0.0, tinybvh_dot( n, bvhdbl3( light.x, light.y, light.z ) ) );
					const uint32_t ii = (uint32_t)ray.hit.inst;
					const bvhvec3 albedo = ii == 0 ? bvhvec3( 0.8f, 0.75f, 0.7f ) : bvhvec3( 0.3f + 0.7f * ( ( ii * 37 ) % 5 ) / 4.0f, 0.5f, 0.9f - 0.15f * ( ii % 5 ) );
					c = albedo * ( 0.2f + 0.8f * diff );
				}
				uint8_t* px = &pixels[p * 3];
				px[0] = (uint8_t)( std::fmin( c.x, 1.0f ) * 255 ), px[1] = (uint8_t)( std::fmin( c.y, 1.0f ) * 255 ), px[2] = (uint8_t)( std::fmin( c.z, 1.0f ) * 255 );
			}
		} );
		const double renderMs = ft.Millis();
		size_t agreeD = 0, agreeF = 0;
		for (size_t p = 0; p < refInst.size(); p++) agreeD += dblInst[p] == refInst[p], agreeF += fltInst[p] == refInst[p];
		const double fracD = (double)agreeD / refInst.size(), fracF = (double)agreeF / refInst.size();
		char name[512];
		snprintf( name, sizeof( name ), "%s_%03d.png", out.c_str(), f );
		if (!tbx::SavePNG( name, W, H, pixels.data(), &error )) { fprintf( stderr, "%s\n", error.c_str() ); return 1; }
		printf( "frame %d at offset %.0e: double TLAS build %.3f ms, render %.1f ms; pixels matching the origin render: double %.2f%%, float %.2f%% -> %s\n",
			f, offset, tlasMs, renderMs, 100 * fracD, 100 * fracF, name );
		ok = ok && fracD >= 0.98;
	}
	return ok ? 0 : 1;
}
