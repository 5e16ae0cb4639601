// render.h - the voxel renderer: five modes that follow the voxel series.
//   normals     colour-coded normals of the primary hit (the template; primary-ray speed)
//   whitted     parts 1-2: point lights with shadow rays, mirror and glass by recursion
//   stochastic  parts 3-4: sub-pixel AA, area light soft shadows, Fresnel-chosen reflect / refract,
//               stratified or blue noise samples; frames accumulate while the camera stands still
//   reproject   part 5: running average over a moving camera through reprojection
//   pt          part 6 and beyond: path tracing with sky light, NEE, emissive voxels, Russian roulette
// Frames are rendered in 16x16 tiles on all threads; every pixel sample has its own RNG stream, so an
// image does not depend on the thread count.
#pragma once

#include <atomic>
#include <string>
#include <vector>

#include "image.h"
#include "sampling.h"
#include "view.h"

namespace voxel
{

enum class Mode { NORMALS, WHITTED, STOCHASTIC, REPROJECT, PT };
bool ParseMode( const std::string& s, Mode& mode );
const char* ModeName( Mode mode );

struct PointLight { float3 pos, colour; };       // colour = intensity; falls off with 1/d^2
struct AreaLight { float3 corner, u, v, emission; };  // corner + a u + b v (a, b in [0,1]); emits towards u x v

/// The lights and the sky of a scene.
struct Lighting
{
	std::vector<PointLight> points;
	AreaLight area{ float3( 0.2f, 1.6f, 0.2f ), float3( 0.6f, 0, 0 ), float3( 0, 0, 0.6f ), float3( 6.0f, 5.6f, 5.0f ) };
	bool hasArea = true;
	float3 sky{ 0.4f, 0.5f, 1.0f };  // Whitted / stochastic background
	bool proceduralSky = true;       // pt: gradient sky dome (else the constant sky colour, or hdr)
	tbx::Image hdr;                  // pt: equirectangular sky dome when loaded
	float skyScale = 1;
};
/// Point lights, area light, camera for a scene name of MakeScene.
Lighting DefaultLighting( const std::string& scene );
CameraKey DefaultCamera( const std::string& scene, const World& world );

struct Settings
{
	Mode mode = Mode::PT;
	int width = 640, height = 400;
	int spp = 1;                  // samples per pixel per frame
	int totalSamples = 1;         // spp * frames: the sample count stratification divides
	uint32_t seed = 1;
	unsigned threads = 0;         // 0: all hardware threads
	int maxDepth = 6;             // recursion cap (Whitted, stochastic) / path length cap (pt)
	float ior = 1.5f;             // glass index of refraction
	Noise noise = Noise::BLUE;    // stochastic, reproject, pt
	bool cosineSampling = true;   // pt: cosine-weighted (else uniform) hemisphere sampling
	bool nee = true;              // pt: next-event estimation to the area light
	bool russianRoulette = true;  // pt
	float emissiveScale = 4;      // emissive voxels (material 3) radiate colour * this
	// reprojection (part 5)
	float maxHistoryWeight = 0.9f;// at most this much of a pixel comes from its history
	bool colourClamp = true;      // reject history outside the new 3x3 neighbourhood colours
	int adaptiveSamples = 3;      // extra samples where reprojection failed
	float sharpen = 0.15f;        // 3x3 sharpening strength on the displayed image
};

class Renderer
{
public:
	Renderer( const World& world, const Lighting& lighting, const Settings& settings, const BlueNoise* noise );
	/// Renders one frame of settings.spp samples per pixel from cam and folds it into the result.
	/// Accumulating modes average frames until Reset() (or, in reproject mode, follow the camera).
	void Frame( const tbx::Camera& cam );
	void Reset() { frame = 0, samples = 0; }
	const std::vector<float3>& Result() const { return result; }  // linear RGB, w * h
	uint64_t RaysLastFrame() const { return raysLastFrame; }
	uint64_t PrimaryRaysLastFrame() const { return primaryLastFrame; }
	int FrameIndex() const { return frame; }
	Settings settings;
	Lighting lighting;

	// Shading (public for the tests): the radiance along a ray, drawing its random numbers from s and
	// adding the rays it traces to rays. Trace: normals / Whitted / stochastic; PathTrace: pt.
	float3 Trace( const Ray& primary, Sampler& s, int depth, uint64_t& rays ) const;
	float3 PathTrace( const Ray& primary, Sampler& s, uint64_t& rays ) const;
	float3 Sky( const float3& d ) const;
private:
	// The same, for a ray that FindNearest has already traced (hit: what it returned).
	float3 Shade( const Ray& ray, bool hit, Sampler& s, int depth, uint64_t& rays ) const;
	float3 PathTraceFrom( Ray ray, bool hit, Sampler& s, uint64_t& rays ) const;
	// The direction of a pixel sample's primary ray, jittered as the mode wants; s becomes the sampler
	// that goes on along its path.
	float3 PrimaryDirection( const tbx::Camera::Basis& b, int x, int y, uint32_t index, Sampler& s ) const;
	float3 Sample( const tbx::Camera::Basis& b, const float3& eye, int x, int y, uint32_t index, float3* hitPoint, bool* hit, uint64_t& rays ) const;
	float3 DirectArea( const float3& p, const float3& n, Sampler& s, uint64_t& rays ) const;
	float3 DirectPoints( const float3& p, const float3& n, uint64_t& rays ) const;
	bool HitsAreaLight( const Ray& ray, float& t ) const;
	void FrameReproject( const tbx::Camera& cam );
	const World& world;
	const BlueNoise* blueNoise;
	std::vector<float3> accum, result;             // plain accumulation: sum of samples, shown average
	std::vector<float3> history, current;          // reprojection: last blended frame, this frame's samples
	std::vector<float> historyCount, count;        // samples behind each history / current pixel
	std::vector<uint8_t> pointValid;               // reprojection found the pixel in the previous frame
	Frustum prevFrustum{};
	int frame = 0, samples = 0;
	uint64_t raysLastFrame = 0, primaryLastFrame = 0;
};

} // namespace voxel
