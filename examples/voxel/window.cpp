// window.cpp - the interactive voxel renderer (see window.h). Without GLFW in the build (no
// VOXEL_WITH_GLFW), RunWindow reports that and returns 1.
#include "window.h"

#include <cmath>
#include <cstdio>

#include "output.h"
#include "timer.h"

#ifdef VOXEL_WITH_GLFW
#define GLFW_INCLUDE_NONE
#include <GLFW/glfw3.h>
#include <GL/gl.h>
#endif

namespace voxel
{

#ifndef VOXEL_WITH_GLFW
int RunWindow( const World&, const Lighting&, Settings, const BlueNoise*, CameraKey, int, const std::string&, std::string& error )
{
	error = "this build has no window support (GLFW was not found)";
	return 1;
}
#else

namespace
{

// Camera as eye + yaw / pitch, so that mouse and keys can turn it.
struct FreeCamera
{
	float3 eye;
	float yaw, pitch, fov;
	explicit FreeCamera( const CameraKey& k ) : eye( k.eye ), fov( k.fov )
	{
		const float3 d = tinybvh_normalize( k.target - k.eye );
		yaw = std::atan2( d.x, d.z ), pitch = std::asin( std::fmax( -1.0f, std::fmin( 1.0f, d.y ) ) );
	}
	float3 Forward() const { return float3( std::sin( yaw ) * std::cos( pitch ), std::sin( pitch ), std::cos( yaw ) * std::cos( pitch ) ); }
	CameraKey Key() const { CameraKey k; k.eye = eye, k.target = eye + Forward(), k.fov = fov; return k; }
};

} // namespace

int RunWindow( const World& world, const Lighting& lighting, Settings settings, const BlueNoise* noise, CameraKey camera,
	int maxFrames, const std::string& screenshot, std::string& error )
{
	if (!glfwInit()) { error = "cannot open a window (no display? set DISPLAY or run headless)"; return 1; }
	const int w = settings.width, h = settings.height;
	glfwWindowHint( GLFW_RESIZABLE, GLFW_FALSE );
	GLFWwindow* win = glfwCreateWindow( w, h, "voxel", nullptr, nullptr );
	if (!win) { glfwTerminate(); error = "cannot create a window with OpenGL"; return 1; }
	glfwMakeContextCurrent( win );
	glfwSwapInterval( 0 );
	settings.totalSamples = 1 << 20;  // open-ended accumulation: stratification spreads over 2^20 samples
	Renderer renderer( world, lighting, settings, noise );
	FreeCamera cam( camera );
	std::vector<uint8_t> rgb;
	double lastX = 0, lastY = 0, mrays = 0;
	bool dragging = false;
	int frames = 0;
	tbx::Timer clock, titleClock;
	uint64_t titleRays = 0;
	bool keyWas[512] = {};
	auto pressed = [&]( int key ) {  // one press, not held
		const bool down = glfwGetKey( win, key ) == GLFW_PRESS, was = keyWas[key];
		keyWas[key] = down;
		return down && !was;
	};
	while (!glfwWindowShouldClose( win ))
	{
		glfwPollEvents();
		// input: move, turn, settings
		const float dt = (float)std::fmin( 0.1, clock.Seconds() ), speed = 0.5f * dt;
		clock.Reset();
		bool moved = false, changed = false;
		const float3 f = cam.Forward(), r = tinybvh_normalize( tinybvh_cross( f, float3( 0, 1, 0 ) ) );
		auto held = [&]( int key ) { return glfwGetKey( win, key ) == GLFW_PRESS; };
		if (held( GLFW_KEY_W )) cam.eye += f * speed, moved = true;
		if (held( GLFW_KEY_S )) cam.eye -= f * speed, moved = true;
		if (held( GLFW_KEY_D )) cam.eye += r * speed, moved = true;
		if (held( GLFW_KEY_A )) cam.eye -= r * speed, moved = true;
		if (held( GLFW_KEY_R )) cam.eye.y += speed, moved = true;
		if (held( GLFW_KEY_F )) cam.eye.y -= speed, moved = true;
		if (held( GLFW_KEY_LEFT )) cam.yaw += dt, moved = true;
		if (held( GLFW_KEY_RIGHT )) cam.yaw -= dt, moved = true;
		if (held( GLFW_KEY_UP )) cam.pitch = std::fmin( 1.5f, cam.pitch + dt ), moved = true;
		if (held( GLFW_KEY_DOWN )) cam.pitch = std::fmax( -1.5f, cam.pitch - dt ), moved = true;
		double mx, my;
		glfwGetCursorPos( win, &mx, &my );
		if (glfwGetMouseButton( win, GLFW_MOUSE_BUTTON_LEFT ) == GLFW_PRESS)
		{
			if (dragging && ( mx != lastX || my != lastY ))
			{
				cam.yaw -= (float)( mx - lastX ) * 0.005f, cam.pitch = std::fmax( -1.5f, std::fmin( 1.5f, cam.pitch - (float)( my - lastY ) * 0.005f ) );
				moved = true;
			}
			dragging = true;
		}
		else dragging = false;
		lastX = mx, lastY = my;
		for (int m = 0; m < 5; m++) if (pressed( GLFW_KEY_1 + m )) renderer.settings.mode = (Mode)m, changed = true;
		if (pressed( GLFW_KEY_N )) renderer.settings.noise = (Noise)( ( (int)renderer.settings.noise + 1 ) % 3 ), changed = true;
		if (pressed( GLFW_KEY_LEFT_BRACKET )) renderer.settings.ior = std::fmax( 1.0f, renderer.settings.ior - 0.05f ), changed = true;
		if (pressed( GLFW_KEY_RIGHT_BRACKET )) renderer.settings.ior += 0.05f, changed = true;
		if (pressed( GLFW_KEY_MINUS )) renderer.lighting.area.emission *= 0.8f, changed = true;
		if (pressed( GLFW_KEY_EQUAL )) renderer.lighting.area.emission *= 1.25f, changed = true;
		if (pressed( GLFW_KEY_C )) renderer.settings.colourClamp = !renderer.settings.colourClamp, changed = true;
		if (pressed( GLFW_KEY_P )) renderer.settings.cosineSampling = !renderer.settings.cosineSampling, changed = true;
		if (pressed( GLFW_KEY_ESCAPE )) glfwSetWindowShouldClose( win, 1 );
		// accumulate while still; a move restarts (reproject mode follows the camera instead)
		if (changed || ( moved && renderer.settings.mode != Mode::REPROJECT )) renderer.Reset();
		renderer.Frame( MakeCamera( cam.Key(), (float)w / h ) );
		titleRays += renderer.RaysLastFrame();
		rgb = ToRGB8( renderer.Result(), renderer.settings.mode != Mode::NORMALS );
		// show: glDrawPixels wants the bottom row first
		std::vector<uint8_t> upright( rgb.size() );
		for (int y = 0; y < h; y++) std::copy( &rgb[(size_t)( h - 1 - y ) * w * 3], &rgb[(size_t)( h - y ) * w * 3], &upright[(size_t)y * w * 3] );
		glViewport( 0, 0, w, h );
		glPixelStorei( GL_UNPACK_ALIGNMENT, 1 );
		glRasterPos2f( -1, -1 );
		glDrawPixels( w, h, GL_RGB, GL_UNSIGNED_BYTE, upright.data() );
		const bool last = maxFrames > 0 && frames + 1 >= maxFrames;
		if (last && !screenshot.empty())
		{
			// what the window shows, read back from the framebuffer before it is presented
			glReadBuffer( GL_BACK );
			std::vector<uint8_t> shot( (size_t)w * h * 3 ), flipped( shot.size() );
			glPixelStorei( GL_PACK_ALIGNMENT, 1 );
			glReadPixels( 0, 0, w, h, GL_RGB, GL_UNSIGNED_BYTE, shot.data() );
			for (int y = 0; y < h; y++) std::copy( &shot[(size_t)( h - 1 - y ) * w * 3], &shot[(size_t)( h - y ) * w * 3], &flipped[(size_t)y * w * 3] );
			if (!tbx::SavePNG( screenshot, w, h, flipped.data(), &error )) { glfwDestroyWindow( win ); glfwTerminate(); return 1; }
			std::printf( "voxel: window screenshot %s (%d frames, %.1f Mrays/s)\n", screenshot.c_str(), frames + 1, mrays );
		}
		glfwSwapBuffers( win );
		frames++;
		if (titleClock.Seconds() > 0.5)
		{
			mrays = titleRays / titleClock.Seconds() * 1e-6, titleRays = 0, titleClock.Reset();
			char title[160];
			std::snprintf( title, sizeof( title ), "voxel - %s - %.1f Mrays/s - ior %.2f - %s noise", ModeName( renderer.settings.mode ), mrays,
				renderer.settings.ior, renderer.settings.noise == Noise::BLUE ? "blue" : renderer.settings.noise == Noise::STRATIFIED ? "stratified" : "white" );
			glfwSetWindowTitle( win, title );
		}
		if (maxFrames > 0 && frames >= maxFrames) break;
	}
	glfwDestroyWindow( win );
	glfwTerminate();
	return 0;
}
#endif

} // namespace voxel
