// main.cpp - the voxel renderer's command line: headless by default (render frames, print Mrays/s,
// write PNG / EXR), or a window with --window. See --help.
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <string>

#include "output.h"
#include "paths.h"
#include "render.h"
#include "parallel.h"
#include "timer.h"
#include "window.h"

using namespace voxel;

namespace
{

void Usage()
{
	std::printf(
		"voxel - the physically based voxel renderer of the 'Ray Tracing with Voxels' series\n"
		"usage: voxel [options]\n"
		"  --scene S        noise | room | pillars | furnace | a name in ../shared/voxels (viking, floating256,\n"
		"                   vox/chr_knight.vox, ...) | a path to a .bin / .vox file     (default viking)\n"
		"  --size N         world resolution, a power of two (default: the scene's own; 128 procedural)\n"
		"  --mode M         normals | whitted | stochastic | reproject | pt                (default pt)\n"
		"  --spp N          samples per pixel per frame (default 1)\n"
		"  --frames N       frames to render and accumulate (default 16; 1 for normals / whitted)\n"
		"  --width W --height H   image size (default 640 x 400)\n"
		"  --camera C       ex,ey,ez,tx,ty,tz[,fov]; several separated by ';' form a path over the frames\n"
		"  --seed N         random seed (default 1); the image depends on it, not on the thread count\n"
		"  --threads N      render threads (default: all)\n"
		"  --depth N        recursion / path length cap (default 6)\n"
		"  --ior X          glass index of refraction (default 1.5)\n"
		"  --noise K        white | stratified | blue                                   (default blue)\n"
		"  --sampling K     cosine | uniform (pt hemisphere sampling)                   (default cosine)\n"
		"  --no-nee, --no-rr   path tracing without next-event estimation / Russian roulette\n"
		"  --sky FILE       HDR sky dome for pt (.hdr / .exr, equirectangular); default: procedural sky\n"
		"  --no-clamp       reproject without colour-clamp rejection\n"
		"  --no-skip        walk the flat grid cell by cell, without the empty-space distances (to measure them)\n"
		"  --out FILE       output image, .png (gamma 2.2) or .exr (linear)            (default voxel.png)\n"
		"  --window         open a window (needs a display); --screenshot FILE saves its last frame\n"
		"  --quiet          no progress bar\n"
		"  --help\n" );
}

// CPU time of the whole process (all threads).
double CpuSeconds()
{
	timespec ts{};
	clock_gettime( CLOCK_PROCESS_CPUTIME_ID, &ts );
	return ts.tv_sec + ts.tv_nsec * 1e-9;
}

bool ToInt( const char* s, int& v, int lo, int hi )
{
	char* end = nullptr;
	const long x = std::strtol( s, &end, 10 );
	if (!end || *end || x < lo || x > hi) return false;
	v = (int)x;
	return true;
}

} // namespace

int main( int argc, char** argv )
{
	Settings settings;
	std::string scene = "viking", out = "voxel.png", camera, skyFile, screenshot;
	int size = 0, frames = -1;
	bool window = false, quiet = false, noSkip = false;
	for (int i = 1; i < argc; i++)
	{
		const std::string a = argv[i];
		const char* v = i + 1 < argc ? argv[i + 1] : nullptr;
		auto bad = [&]() { std::fprintf( stderr, "voxel: bad or missing value for %s (see --help)\n", a.c_str() ); return 2; };
		auto takesValue = [&]() { return a == "--scene" || a == "--size" || a == "--mode" || a == "--spp" || a == "--frames" || a == "--width" ||
			a == "--height" || a == "--camera" || a == "--seed" || a == "--threads" || a == "--depth" || a == "--ior" || a == "--noise" ||
			a == "--sampling" || a == "--sky" || a == "--out" || a == "--screenshot"; };
		if (a == "--help" || a == "-h") { Usage(); return 0; }
		if (a == "--window") { window = true; continue; }
		if (a == "--quiet") { quiet = true; continue; }
		if (a == "--no-nee") { settings.nee = false; continue; }
		if (a == "--no-rr") { settings.russianRoulette = false; continue; }
		if (a == "--no-clamp") { settings.colourClamp = false; continue; }
		if (a == "--no-skip") { noSkip = true; continue; }
		if (!takesValue()) { std::fprintf( stderr, "voxel: unknown option %s (see --help)\n", a.c_str() ); return 2; }
		if (!v) return bad();
		i++;
		int n = 0;
		if (a == "--scene") scene = v;
		else if (a == "--out") out = v;
		else if (a == "--camera") camera = v;
		else if (a == "--sky") skyFile = v;
		else if (a == "--screenshot") screenshot = v;
		else if (a == "--size") { if (!ToInt( v, size, 1, 1024 )) return bad(); }
		else if (a == "--mode") { if (!ParseMode( v, settings.mode )) return bad(); }
		else if (a == "--spp") { if (!ToInt( v, settings.spp, 1, 65536 )) return bad(); }
		else if (a == "--frames") { if (!ToInt( v, frames, 1, 1000000 )) return bad(); }
		else if (a == "--width") { if (!ToInt( v, settings.width, 1, 16384 )) return bad(); }
		else if (a == "--height") { if (!ToInt( v, settings.height, 1, 16384 )) return bad(); }
		else if (a == "--seed") { if (!ToInt( v, n, 0, 0x7fffffff )) return bad(); settings.seed = (uint32_t)n; }
		else if (a == "--threads") { if (!ToInt( v, n, 1, 1024 )) return bad(); settings.threads = (unsigned)n; }
		else if (a == "--depth") { if (!ToInt( v, settings.maxDepth, 1, 1024 )) return bad(); }
		else if (a == "--ior") { settings.ior = std::strtof( v, nullptr ); if (!( settings.ior >= 1 && settings.ior < 10 )) return bad(); }
		else if (a == "--noise")
		{
			const std::string k = v;
			if (k == "white") settings.noise = Noise::WHITE;
			else if (k == "stratified") settings.noise = Noise::STRATIFIED;
			else if (k == "blue") settings.noise = Noise::BLUE;
			else return bad();
		}
		else if (a == "--sampling")
		{
			const std::string k = v;
			if (k != "cosine" && k != "uniform") return bad();
			settings.cosineSampling = k == "cosine";
		}
	}
	if (frames < 0) frames = settings.mode == Mode::NORMALS || settings.mode == Mode::WHITTED ? 1 : 16;
	settings.totalSamples = settings.spp * frames;

	// the world, its lights and camera
	World world;
	std::string error;
	tbx::Timer load;
	if (!MakeScene( scene, (uint32_t)size, world, error )) { std::fprintf( stderr, "voxel: %s\n", error.c_str() ); return 1; }
	world.skipEmpty = !noSkip;
	const std::string sceneName = scene.find( '/' ) == std::string::npos ? scene : "";
	Lighting lighting = DefaultLighting( sceneName );
	if (!skyFile.empty())
	{
		if (!tbx::LoadImage( skyFile, lighting.hdr, &error )) { std::fprintf( stderr, "voxel: %s\n", error.c_str() ); return 1; }
	}
	std::vector<CameraKey> path;
	if (camera.empty()) path.push_back( DefaultCamera( sceneName, world ) );
	else if (!ParseCameraPath( camera, path )) { std::fprintf( stderr, "voxel: bad --camera '%s' (ex,ey,ez,tx,ty,tz[,fov][;...])\n", camera.c_str() ); return 2; }
	BlueNoise blue;
	const BlueNoise* noise = nullptr;
	if (settings.mode != Mode::NORMALS && settings.mode != Mode::WHITTED && settings.noise == Noise::BLUE)
	{
		if (!blue.Load( tbx::SharedPath( "voxels/LDR_RG01_0.png" ), error )) { std::fprintf( stderr, "voxel: %s\n", error.c_str() ); return 1; }
		noise = &blue;
	}
	std::printf( "voxel: %s, %u^3 voxels (%.0f ms), mode %s, %d x %d, %d spp x %d frames, %u threads\n", scene.c_str(), world.size,
		load.Millis(), ModeName( settings.mode ), settings.width, settings.height, settings.spp, frames, tbx::ThreadCount( settings.threads ) );

	if (window)
	{
		const int rc = RunWindow( world, lighting, settings, noise, path[0], screenshot.empty() ? 0 : frames, screenshot, error );
		if (rc) std::fprintf( stderr, "voxel: %s\n", error.c_str() );
		return rc;
	}

	// headless: render the frames (along the camera path), with a progress bar
	Renderer renderer( world, lighting, settings, noise );
	const float aspect = (float)settings.width / settings.height;
	uint64_t rays = 0, primary = 0;
	double seconds = 0, cpuSeconds = 0;
	for (int f = 0; f < frames; f++)
	{
		const tbx::Camera cam = MakeCamera( CameraAt( path, frames > 1 ? f / (float)( frames - 1 ) : 0 ), aspect );
		if (path.size() > 1 && settings.mode != Mode::REPROJECT) renderer.Reset();  // a moving camera restarts plain accumulation
		tbx::Timer t;
		const double cpu0 = CpuSeconds();
		renderer.Frame( cam );
		seconds += t.Seconds(), cpuSeconds += CpuSeconds() - cpu0;
		rays += renderer.RaysLastFrame(), primary += renderer.PrimaryRaysLastFrame();
		if (!quiet)
		{
			const int done = ( f + 1 ) * 40 / frames;
			std::fprintf( stderr, "\r[%.*s%*s] %3d%%  %6.1f Mrays/s", done, "########################################", 40 - done, "",
				( f + 1 ) * 100 / frames, rays / seconds * 1e-6 );
			if (f + 1 == frames) std::fprintf( stderr, "\n" );
		}
	}
	// per CPU-second as well: on a busy machine the wall clock also counts the time others had the cores
	std::printf( "voxel: %.3f s, %.1f Mrays/s (all rays: %llu), primary rays %.1f M/s; per CPU-second: %.1f Mrays, %.1f M primary\n",
		seconds, rays / seconds * 1e-6, (unsigned long long)rays, primary / seconds * 1e-6, rays / cpuSeconds * 1e-6, primary / cpuSeconds * 1e-6 );
	if (!SaveImage( out, settings.width, settings.height, renderer.Result(), settings.mode != Mode::NORMALS, error ))
	{
		std::fprintf( stderr, "voxel: %s\n", error.c_str() );
		return 1;
	}
	std::printf( "voxel: wrote %s\n", out.c_str() );
	return 0;
}
