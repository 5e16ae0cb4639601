// anim.cpp - the manual's racing-game story in miniature: one static scene BLAS (samurai_monastry,
// BuildHQ once), bunny instances on a grid with animated transforms, the TLAS rebuilt every frame,
// shadow rays through the TLAS, and one instance whose own bunny is deformed and refitted every frame.
// Headless: writes <out>_<frame>.png for --frames frames (default 3) and prints per-frame timings.
// --window 1 (builds with GLFW only) shows the animation in a window instead, until it is closed.
//   anim [--frames N] [--width W] [--height H] [--grid G] [--out prefix] [--scene file.obj] [--window 1]
#define TINYBVH_IMPLEMENTATION
#include "tiny_bvh.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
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

#ifdef ANIM_WITH_GLFW
#define GLFW_INCLUDE_NONE
#include <GLFW/glfw3.h>
#include <GL/gl.h>
#endif

using namespace tinybvh;

static bvhmat4 Pose( float angle, float scale, const bvhvec3& pos )  // rotation about y, uniform scale
{
	bvhmat4 m;
	const float c = std::cos( angle ) * scale, s = std::sin( angle ) * scale;
	m[0] = c, m[2] = s, m[5] = scale, m[8] = -s, m[10] = c;
	m[3] = pos.x, m[7] = pos.y, m[11] = pos.z;
	return m;
}

int main( int argc, char** argv )
{
	int frames = 3, W = 320, H = 200, grid = 4, window = 0;
	std::string out = "anim", scene = tbx::SharedPath( "scenes/samurai_monastry.obj" ), bunnyPath = tbx::SharedPath( "scenes/bunny_lowres.obj" );
	const char* usage = "usage: anim [--frames N (3)] [--width W (320)] [--height H (200)] [--grid G: G x G bunnies (4)]\n"
		"            [--out PREFIX: PREFIX_000.png ... (anim)] [--scene file.obj (samurai_monastry)] [--window 0|1]\n";
	const int parsed = tbx::ParseOptions( argc, argv, { { "--frames", &frames }, { "--width", &W }, { "--height", &H },
		{ "--grid", &grid }, { "--out", &out }, { "--scene", &scene }, { "--window", &window } }, usage );
	if (parsed >= 0) return parsed;
	if (frames < 1 || W < 1 || H < 1 || grid < 1) { fprintf( stderr, "anim: frames, width, height and grid must be positive\n%s", usage ); return 2; }
	tbx::Mesh world, bunny;
	std::string error;
	if (!tbx::LoadOBJ( scene, world, &error ) || !tbx::LoadOBJ( bunnyPath, bunny, &error )) { fprintf( stderr, "%s\n", error.c_str() ); return 1; }

	// BLAS 0: the static scene, top quality, built once. BLAS 1: the bunny, shared by the grid.
	// BLAS 2: a private bunny copy that is deformed and refitted every frame.
	tbx::Timer t;
	BVH sceneBVH, bunnyBVH, wobblyBVH;
	sceneBVH.BuildHQ( world.tris.data(), world.triCount );
	const double hqMs = t.Millis();
	bunnyBVH.Build( bunny.tris.data(), bunny.triCount );
	std::vector<bvhvec4> wobbly = bunny.tris;
	wobblyBVH.Build( wobbly.data(), bunny.triCount );
	BVHBase* blas[3] = { &sceneBVH, &bunnyBVH, &wobblyBVH };
	const tbx::Mesh* meshOf[3] = { &world, &bunny, nullptr };
	const bvhvec3 wext = world.bmax - world.bmin, bext = bunny.bmax - bunny.bmin;
	const float bunnyScale = 0.06f * std::fmax( wext.x, wext.z ) / std::fmax( bext.x, std::fmax( bext.y, bext.z ) );
	const uint32_t instCount = 1 + grid * grid + 1;
	std::vector<BLASInstance> inst( instCount );
	inst[0] = BLASInstance( 0 );
	for (uint32_t i = 1; i < instCount; i++) inst[i] = BLASInstance( i + 1 == instCount ? 2 : 1 );
	printf( "scene %u triangles (BuildHQ %.1f ms), bunny %u triangles, %u instances\n", world.triCount, hqMs, bunny.triCount, instCount );

	const bvhvec3 centre = ( world.bmin + world.bmax ) * 0.5f;
	const bvhvec3 light = tinybvh_normalize( bvhvec3( 0.4f, 1.0f, 0.3f ) );
	tbx::Camera cam = tbx::FrameBounds( world.bmin, world.bmax, (float)W / H );
	const tbx::Camera::Basis basis = cam.MakeBasis();
	std::vector<uint8_t> pixels( (size_t)W * H * 3 );
	BVH tlas;
	bool ok = true;
#ifdef ANIM_WITH_GLFW
	GLFWwindow* win = nullptr;
	if (window)
	{
		if (!glfwInit() || !( win = glfwCreateWindow( W, H, "tinybvh anim: TLAS rebuilt every frame", nullptr, nullptr ) ))
		{
			fprintf( stderr, "cannot open a window (no display?); run without --window for PNG output\n" );
			return 1;
		}
		glfwMakeContextCurrent( win );
	}
#else
	if (window) { fprintf( stderr, "this build has no window support (GLFW was not found)\n" ); return 1; }
#endif
	for (int f = 0; window || f < frames; f++)
	{
		const float time = f * 0.25f;
		// Animate: the grid bunnies spin and bob; the last one is deformed (per-vertex wave) and refitted.
		for (int gz = 0, k = 1; gz < grid; gz++) for (int gx = 0; gx < grid; gx++, k++)
		{
			const bvhvec3 pos( world.bmin.x + wext.x * ( gx + 0.5f ) / grid, world.bmin.y + wext.y * ( 0.15f + 0.05f * std::sin( time + k ) ),
				world.bmin.z + wext.z * ( gz + 0.5f ) / grid );
			inst[k].transform = Pose( time + k, bunnyScale, pos - ( bunny.bmin + bunny.bmax ) * ( 0.5f * bunnyScale ) );
		}
		for (size_t v = 0; v < wobbly.size(); v++)
		{
			const bvhvec4& p = bunny.tris[v];
			wobbly[v] = bvhvec4( p.x * ( 1 + 0.15f * std::sin( 8 * p.y / bext.y + 3 * time ) ), p.y, p.z, 0 );
		}
		tbx::Timer ft;
		const bool refitted = wobblyBVH.Refit();
		const double refitMs = ft.Millis();
		inst[instCount - 1].transform = Pose( -time, bunnyScale * 2, centre );
		ft.Reset();
		tlas.Build( inst.data(), instCount, blas, 3 );
		const double tlasMs = ft.Millis();
		if (tlas.LastError()[0]) { fprintf( stderr, "TLAS: %s\n", tlas.LastError() ); return 1; }
		ft.Reset();
		tbx::ParallelFor( H, 0, [&]( uint32_t y, unsigned ) {
			for (int x = 0; x < W; x++)
			{
				Ray ray( cam.eye, tbx::Camera::PixelDirection( basis, x, (int)y, W, H ) );
				tlas.Intersect( ray );
				bvhvec3 c( 0.6f, 0.7f, 0.9f );  // sky
				if (ray.hit.t < 1e30f)
				{
					const uint32_t ii = tbx::HitInstance( ray.hit ), prim = tbx::HitPrimitive( ray.hit );
					const BLASInstance& in = inst[ii];
					const bvhvec4* tri = meshOf[in.blasIdx] ? &meshOf[in.blasIdx]->tris[prim * 3] : &wobbly[prim * 3];
					const bvhvec3 n0 = tinybvh_cross( bvhvec3( tri[1] ) - bvhvec3( tri[0] ), bvhvec3( tri[2] ) - bvhvec3( tri[0] ) );
					// world normal: inverse transpose, i.e. the columns of invTransform
					const float* m = in.invTransform.cell;
					bvhvec3 n = tinybvh_normalize( bvhvec3( m[0] * n0.x + m[4] * n0.y + m[8] * n0.z, m[1] * n0.x + m[5] * n0.y + m[9] * n0.z,
						m[2] * n0.x + m[6] * n0.y + m[10] * n0.z ) );
					if (tinybvh_dot( n, ray.D ) > 0) n = n * -1.0f;
					const bvhvec3 P = ray.O + ray.D * ray.hit.t + n * ( 1e-4f * tinybvh_length( wext ) );
					const bool shadow = tlas.IsOccluded( Ray( P, light, 1e30f ) );
					const float diff = shadow ? 0 : std::fmax( 0.0f, tinybvh_dot( n, light ) );
					const bvhvec3 albedo = ii == 0 ? bvhvec3( 0.8f, 0.75f, 0.7f ) : bvhvec3( 0.3f + 0.7f * ( ( ii * 37 ) % 5 ) / 4.0f, 0.5f, 0.9f - 0.15f * ( ii % 5 ) );
					c = albedo * ( 0.2f + 0.8f * diff );
				}
				uint8_t* px = &pixels[( (size_t)y * W + x ) * 3];
				px[0] = (uint8_t)( std::fmin( c.x, 1.0f ) * 255 ), px[1] = (uint8_t)( std::fmin( c.y, 1.0f ) * 255 ), px[2] = (uint8_t)( std::fmin( c.z, 1.0f ) * 255 );
			}
		} );
		const double renderMs = ft.Millis();
#ifdef ANIM_WITH_GLFW
		if (win)  // show (glDrawPixels wants the bottom row first) and go on until the window closes
		{
			glPixelZoom( 1, -1 ), glRasterPos2f( -1, 1 );
			glDrawPixels( W, H, GL_RGB, GL_UNSIGNED_BYTE, pixels.data() );
			glfwSwapBuffers( win ), glfwPollEvents();
			if (glfwWindowShouldClose( win )) break;
			continue;
		}
#endif
		char name[512];
		snprintf( name, sizeof( name ), "%s_%03d.png", out.c_str(), f );
		if (!tbx::SavePNG( name, W, H, pixels.data(), &error )) { fprintf( stderr, "%s\n", error.c_str() ); return 1; }
		printf( "frame %d: refit %.2f ms%s, TLAS build %.3f ms, render %.1f ms (%.2f MRays/s incl. shadows) -> %s\n", f, refitMs,
			refitted ? "" : " (FAILED)", tlasMs, renderMs, 2.0 * W * H / ( renderMs * 1000 ), name );
		ok = ok && refitted;
	}
#ifdef ANIM_WITH_GLFW
	if (win) glfwDestroyWindow( win ), glfwTerminate();
#endif
	return ok ? 0 : 1;
}
