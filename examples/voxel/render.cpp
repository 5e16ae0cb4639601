// render.cpp - the five modes of the voxel renderer (see render.h).
#include "render.h"

#include <algorithm>
#include <cmath>

#include "parallel.h"

namespace voxel
{

namespace
{

constexpr int kTile = 16;
inline float3 Albedo( uint32_t v ) { return float3( ( v >> 16 ) & 255, ( v >> 8 ) & 255, v & 255 ) * ( 1.0f / 255 ); }
inline float MaxOf( const float3& c ) { return std::fmax( c.x, std::fmax( c.y, c.z ) ); }
inline float3 Min3( const float3& a, const float3& b ) { return tinybvh::tinybvh_min( a, b ); }
inline float3 Max3( const float3& a, const float3& b ) { return tinybvh::tinybvh_max( a, b ); }

// Calls fn( x0, x1, y, rays ) for the pixels [x0, x1) of row y of every 16x16 tile, the tiles spread
// over the threads; returns the sum of the ray counts the calls add to rays (their thread's counter).
template <class F> uint64_t ForEachTileRow( int w, int h, unsigned threads, F&& fn )
{
	const int tx = ( w + kTile - 1 ) / kTile, ty = ( h + kTile - 1 ) / kTile;
	threads = tbx::ThreadCount( threads );
	struct alignas( 64 ) Counter { uint64_t rays = 0; };
	std::vector<Counter> counters( threads );
	tbx::ParallelFor( (uint32_t)( tx * ty ), threads, [&]( uint32_t tile, unsigned t ) {
		const int x0 = ( tile % tx ) * kTile, y0 = ( tile / tx ) * kTile;
		uint64_t rays = 0;
		for (int y = y0; y < std::min( y0 + kTile, h ); y++) fn( x0, std::min( x0 + kTile, w ), y, rays );
		counters[t].rays += rays;
	} );
	uint64_t sum = 0;
	for (const Counter& c : counters) sum += c.rays;
	return sum;
}

// The same, fn( x, y, rays ) for every pixel.
template <class F> uint64_t ForEachPixel( int w, int h, unsigned threads, F&& fn )
{
	return ForEachTileRow( w, h, threads, [&fn]( int x0, int x1, int y, uint64_t& rays ) { for (int x = x0; x < x1; x++) fn( x, y, rays ); } );
}

} // namespace

bool ParseMode( const std::string& s, Mode& mode )
{
	static const char* names[] = { "normals", "whitted", "stochastic", "reproject", "pt" };
	for (int i = 0; i < 5; i++) if (s == names[i]) { mode = (Mode)i; return true; }
	return false;
}
const char* ModeName( Mode mode )
{
	static const char* names[] = { "normals", "whitted", "stochastic", "reproject", "pt" };
	return names[(int)mode];
}

Lighting DefaultLighting( const std::string& scene )
{
	Lighting l;
	// several coloured point lights (part 1): a warm key light and two coloured fills
	l.points = { { float3( 0.8f, 1.6f, 1.2f ), float3( 2.2f, 2.0f, 1.7f ) },
		{ float3( -0.4f, 1.0f, 0.4f ), float3( 0.5f, 0.6f, 1.2f ) }, { float3( 1.6f, 0.8f, -0.3f ), float3( 1.0f, 0.5f, 0.3f ) } };
	if (scene == "room")
	{
		// the room is closed but for its front: its lights hang under the ceiling
		l.points = { { float3( 0.5f, 0.9f, 0.3f ), float3( 0.35f, 0.33f, 0.3f ) }, { float3( 0.2f, 0.6f, 0.8f ), float3( 0.15f, 0.05f, 0.05f ) },
			{ float3( 0.8f, 0.6f, 0.8f ), float3( 0.05f, 0.05f, 0.15f ) } };
		l.area = { float3( 0.35f, 0.96f, 0.35f ), float3( 0.3f, 0, 0 ), float3( 0, 0, 0.3f ), float3( 8, 7.6f, 7 ) };
	}
	if (scene == "pillars") l.area = { float3( -1, 3, -1 ), float3( 1, 0, 0 ), float3( 0, 0, 1 ), float3( 12, 12, 12 ) };
	if (scene == "furnace") l.hasArea = false, l.points.clear(), l.proceduralSky = false, l.sky = float3( 1 );
	return l;
}

CameraKey DefaultCamera( const std::string& scene, const World& world )
{
	CameraKey k;
	if (scene == "room") { k.eye = float3( 0.5f, 0.45f, -0.55f ), k.target = float3( 0.5f, 0.35f, 0.6f ), k.fov = 55; return k; }
	if (scene == "pillars") { k.eye = float3( 0.5f, 0.35f, -0.3f ), k.target = float3( 0.5f, 0.2f, 0.7f ), k.fov = 55; return k; }
	if (scene == "floating256") { k.eye = float3( 1.25f, 1.0f, 1.45f ), k.target = float3( 0.5f, 0.56f, 0.5f ), k.fov = 45; return k; }
	if (scene == "viking") { k.eye = float3( 1.2f, 0.85f, 1.3f ), k.target = float3( 0.45f, 0.27f, 0.45f ), k.fov = 50; return k; }
	// frame the filled cells
	const uint32_t N = world.size;
	float3 lo( 1e30f ), hi( -1e30f );
	for (uint32_t z = 0; z < N; z++) for (uint32_t y = 0; y < N; y++) for (uint32_t x = 0; x < N; x++)
		if (world.cells[x + (size_t)y * N + (size_t)z * N * N])
			lo = Min3( lo, float3( (float)x, (float)y, (float)z ) ), hi = Max3( hi, float3( x + 1.0f, y + 1.0f, z + 1.0f ) );
	if (lo.x > hi.x) return k;
	const tbx::Camera c = tbx::FrameBounds( lo / (float)N, hi / (float)N, 1.6f, 45, float3( 0.7f, 0.55f, 0.9f ), 0.05f );
	k.eye = c.eye, k.target = c.target, k.fov = 45;
	return k;
}

Renderer::Renderer( const World& world, const Lighting& lighting, const Settings& settings, const BlueNoise* noise )
	: settings( settings ), lighting( lighting ), world( world ), blueNoise( noise ) {}

// ---- sky -----------------------------------------------------------------------------------------------
float3 Renderer::Sky( const float3& dir ) const
{
	const float3 d = tinybvh_normalize( dir );
	if (settings.mode != Mode::PT) return lighting.sky;
	if (!lighting.hdr.pixels.empty())
	{
		// equirectangular: u around the y axis, v from the zenith down
		const tbx::Image& im = lighting.hdr;
		const float u = 0.5f + std::atan2( d.x, -d.z ) / ( 2 * kPi ), v = std::acos( std::fmax( -1.0f, std::fmin( 1.0f, d.y ) ) ) / kPi;
		const int x = std::min( im.width - 1, std::max( 0, (int)( u * im.width ) ) ), y = std::min( im.height - 1, std::max( 0, (int)( v * im.height ) ) );
		const int c = im.channels;
		return float3( im.At( x, y, 0 ), im.At( x, y, c > 1 ? 1 : 0 ), im.At( x, y, c > 2 ? 2 : 0 ) ) * lighting.skyScale;
	}
	if (!lighting.proceduralSky) return lighting.sky * lighting.skyScale;
	// procedural dome: blue zenith, pale horizon, dim brown ground
	const float3 zenith( 0.25f, 0.45f, 0.95f ), horizon( 0.85f, 0.85f, 0.9f ), ground( 0.25f, 0.22f, 0.2f );
	const float3 c = d.y >= 0 ? horizon + ( zenith - horizon ) * std::sqrt( d.y ) : horizon + ( ground - horizon ) * std::fmin( 1.0f, -d.y * 4 );
	return c * lighting.skyScale;
}

// ---- direct light --------------------------------------------------------------------------------------
float3 Renderer::DirectPoints( const float3& p, const float3& n, uint64_t& rays ) const
{
	float3 sum( 0 );
	for (const PointLight& l : lighting.points)
	{
		const float3 L = l.pos - p;
		const float d2 = tinybvh_dot( L, L ), d = std::sqrt( d2 ), ndl = tinybvh_dot( n, L ) / d;
		if (ndl <= 0) continue;
		rays++;
		if (IsOccluded( world, p, L / d, d )) continue;
		sum += l.colour * ( ndl / d2 );
	}
	return sum;
}

// Irradiance from one point on the area light (part 3's soft shadows): Le cos cos' A / d^2.
float3 Renderer::DirectArea( const float3& p, const float3& n, Sampler& s, uint64_t& rays ) const
{
	if (!lighting.hasArea) return float3( 0 );
	const AreaLight& a = lighting.area;
	float u, v;
	s.Next2D( u, v );
	const float3 q = a.corner + a.u * u + a.v * v, L = q - p;
	const float3 cr = tinybvh_cross( a.u, a.v );
	const float area = tinybvh_length( cr );
	const float3 ln = cr / area;
	const float d2 = tinybvh_dot( L, L ), d = std::sqrt( d2 ), ndl = tinybvh_dot( n, L ) / d, lndl = -tinybvh_dot( ln, L ) / d;
	if (ndl <= 0 || lndl <= 0) return float3( 0 );
	rays++;
	if (IsOccluded( world, p, L / d, d )) return float3( 0 );
	return a.emission * ( ndl * lndl * area / d2 );
}

bool Renderer::HitsAreaLight( const Ray& ray, float& t ) const
{
	if (!lighting.hasArea) return false;
	const AreaLight& a = lighting.area;
	const float3 cr = tinybvh_cross( a.u, a.v );
	const float den = tinybvh_dot( ray.D, cr );
	if (den >= 0) return false;  // one-sided: seen only from below its emitting face
	t = tinybvh_dot( a.corner - ray.O, cr ) / den;
	if (!( t > 0 && t < ray.t )) return false;
	const float3 q = ray.O + ray.D * t - a.corner;
	const float uu = tinybvh_dot( a.u, a.u ), vv = tinybvh_dot( a.v, a.v ), uv = tinybvh_dot( a.u, a.v );
	const float qu = tinybvh_dot( q, a.u ), qv = tinybvh_dot( q, a.v ), det = uu * vv - uv * uv;
	const float su = ( qu * vv - qv * uv ) / det, sv = ( qv * uu - qu * uv ) / det;
	return su >= 0 && su <= 1 && sv >= 0 && sv <= 1;
}

// ---- Whitted (parts 1-2) and stochastic (parts 3-4) -----------------------------------------------------
float3 Renderer::Trace( const Ray& primary, Sampler& s, int depth, uint64_t& rays ) const
{
	Ray ray( primary.O, primary.D, primary.t );
	rays++;
	const bool hit = FindNearest( world, ray );
	return Shade( ray, hit, s, depth, rays );
}

float3 Renderer::Shade( const Ray& ray, bool hit, Sampler& s, int depth, uint64_t& rays ) const
{
	const bool stochastic = settings.mode != Mode::WHITTED;
	if (settings.mode == Mode::NORMALS) return hit ? ( ray.N + 1.0f ) * 0.5f : float3( 0 );
	float tl;
	if (stochastic && HitsAreaLight( ray, tl )) return lighting.area.emission;
	if (!hit) return Sky( ray.D );
	const float eps = 0.01f / world.size;
	const float3 D = tinybvh_normalize( ray.D ), P = ray.Hit(), N = ray.N;
	if (ray.inside)
	{
		// leaving glass: refract into air (or reflect back on total internal reflection)
		if (ray.voxel != 0) return Albedo( ray.voxel ) * 0.5f;  // glass touching another material: a dim seam
		if (depth >= settings.maxDepth) return float3( 0 );
		float3 refr( 0 );
		const float R = Fresnel( D, N, settings.ior, 1.0f, refr );
		if (!stochastic)
		{
			float3 c = Trace( Ray( P + N * eps, Reflect( D, N ) ), s, depth + 1, rays ) * R;
			if (R < 1) c += Trace( Ray( P - N * eps, refr ), s, depth + 1, rays ) * ( 1 - R );
			return c;
		}
		return s.Next1D() < R ? Trace( Ray( P + N * eps, Reflect( D, N ) ), s, depth + 1, rays ) : Trace( Ray( P - N * eps, refr ), s, depth + 1, rays );
	}
	const uint32_t v = ray.voxel, m = MaterialOf( v );
	const float3 albedo = Albedo( v );
	if (m == EMISSIVE) return albedo * settings.emissiveScale;
	if (m == MIRROR)
	{
		if (depth >= settings.maxDepth) return float3( 0 );
		return albedo * Trace( Ray( P + N * eps, Reflect( D, N ) ), s, depth + 1, rays );
	}
	if (m == GLASS)
	{
		if (depth >= settings.maxDepth) return float3( 0 );
		float3 refr( 0 );
		const float R = Fresnel( D, N, 1.0f, settings.ior, refr );
		if (!stochastic)
			return Trace( Ray( P + N * eps, Reflect( D, N ) ), s, depth + 1, rays ) * R +
				albedo * Trace( Ray( P - N * eps, refr ), s, depth + 1, rays ) * ( 1 - R );
		// part 3: one ray, reflection or refraction with the Fresnel probabilities
		if (s.Next1D() < R) return Trace( Ray( P + N * eps, Reflect( D, N ) ), s, depth + 1, rays );
		return albedo * Trace( Ray( P - N * eps, refr ), s, depth + 1, rays );
	}
	// diffuse: point lights (part 1), the area light (part 3), a little sky as ambient
	const float3 p = P + N * eps;
	float3 E = DirectPoints( p, N, rays );
	if (stochastic) E += DirectArea( p, N, s, rays );
	return albedo * ( E * ( 1 / kPi ) + lighting.sky * 0.08f );
}

// ---- path tracing (part 6 and beyond) --------------------------------------------------------------------
float3 Renderer::PathTrace( const Ray& primary, Sampler& s, uint64_t& rays ) const
{
	Ray ray( primary.O, primary.D, primary.t );
	rays++;
	const bool hit = FindNearest( world, ray );
	return PathTraceFrom( ray, hit, s, rays );
}

float3 Renderer::PathTraceFrom( Ray ray, bool hit, Sampler& s, uint64_t& rays ) const
{
	float3 L( 0 ), T( 1 );
	bool specular = true;  // the previous bounce could not have been sampled by NEE
	const float eps = 0.01f / world.size;
	for (int depth = 0; depth < settings.maxDepth; depth++)
	{
		if (depth > 0) rays++, hit = FindNearest( world, ray );  // the first ray comes traced
		float tl;
		if (HitsAreaLight( ray, tl ))
		{
			if (specular || !settings.nee) L += T * lighting.area.emission;
			break;
		}
		if (!hit) { L += T * Sky( ray.D ); break; }
		const float3 D = tinybvh_normalize( ray.D ), P = ray.Hit(), N = ray.N;
		if (ray.inside)
		{
			if (ray.voxel != 0) break;  // glass against another material: absorbed
			float3 refr( 0 );
			const float R = Fresnel( D, N, settings.ior, 1.0f, refr );
			ray = s.Next1D() < R ? Ray( P + N * eps, Reflect( D, N ) ) : Ray( P - N * eps, refr );
			specular = true;
			continue;
		}
		const uint32_t m = MaterialOf( ray.voxel );
		const float3 albedo = Albedo( ray.voxel );
		if (m == EMISSIVE) { L += T * albedo * settings.emissiveScale; break; }
		if (m == MIRROR) { T *= albedo, ray = Ray( P + N * eps, Reflect( D, N ) ), specular = true; }
		else if (m == GLASS)
		{
			float3 refr( 0 );
			const float R = Fresnel( D, N, 1.0f, settings.ior, refr );
			if (s.Next1D() < R) ray = Ray( P + N * eps, Reflect( D, N ) );
			else T *= albedo, ray = Ray( P - N * eps, refr );
			specular = true;
		}
		else
		{
			// diffuse BRDF albedo / pi; NEE to the area light, then a bounce
			const float3 p = P + N * eps;
			if (settings.nee) L += T * albedo * DirectArea( p, N, s, rays ) * ( 1 / kPi );
			float u, v;
			s.Next2D( u, v );
			float3 d;
			if (settings.cosineSampling) d = CosineHemisphere( N, u, v ), T *= albedo;  // brdf cos / pdf = albedo
			else
			{
				d = UniformHemisphere( N, u, v );
				T *= albedo * ( 2 * tinybvh_dot( d, N ) );  // (albedo / pi) cos / (1 / 2pi)
			}
			ray = Ray( p, d ), specular = false;
		}
		// Russian roulette: survive with a probability that follows the throughput
		if (settings.russianRoulette && depth >= 2)
		{
			const float q = std::fmin( 0.95f, std::fmax( 0.05f, MaxOf( T ) ) );
			if (s.Next1D() >= q) break;
			T *= 1 / q;
		}
	}
	return L;
}

// ---- one pixel sample: jittered primary ray, then the mode's shading ---------------------------------------
float3 Renderer::PrimaryDirection( const tbx::Camera::Basis& b, int x, int y, uint32_t index, Sampler& s ) const
{
	s = Sampler( settings.noise, blueNoise, settings.seed, x, y, index, (uint32_t)std::max( 1, settings.totalSamples ) );
	float jx = 0.5f, jy = 0.5f;
	if (settings.mode != Mode::WHITTED && !( settings.mode == Mode::NORMALS && settings.totalSamples <= 1 )) s.Next2D( jx, jy );
	return tbx::Camera::PixelDirection( b, x, y, settings.width, settings.height, jx, jy );
}

float3 Renderer::Sample( const tbx::Camera::Basis& b, const float3& eye, int x, int y, uint32_t index, float3* hitPoint, bool* hit, uint64_t& rays ) const
{
	Sampler s;
	const Ray ray( eye, PrimaryDirection( b, x, y, index, s ) );
	if (hitPoint)
	{
		// what the pixel centre sees: history pixels hold what their centres saw
		Ray probe( eye, tbx::Camera::PixelDirection( b, x, y, settings.width, settings.height ) );
		*hit = FindNearest( world, probe );
		*hitPoint = *hit ? probe.Hit() : eye + probe.D * 1000.0f;
		rays++;
	}
	return settings.mode == Mode::PT ? PathTrace( ray, s, rays ) : Trace( ray, s, 0, rays );
}

void Renderer::Frame( const tbx::Camera& cam )
{
	const int w = settings.width, h = settings.height;
	const size_t n = (size_t)w * h;
	if (accum.size() != n) accum.assign( n, float3( 0 ) ), result.assign( n, float3( 0 ) ), frame = 0, samples = 0;
	if (settings.mode == Mode::REPROJECT) { FrameReproject( cam ); return; }
	if (frame == 0) std::fill( accum.begin(), accum.end(), float3( 0 ) );
	const tbx::Camera::Basis b = cam.MakeBasis();
	const int spp = std::max( 1, settings.spp ), first = samples;
	raysLastFrame = ForEachTileRow( w, h, settings.threads, [&]( int x0, int x1, int y, uint64_t& rays ) {
		// the primary rays of a tile row are traced together: neighbouring rays walk the grid side by side
		Sampler samplers[kTile];
		Ray primary[kTile];
		float3 sum[kTile];
		const int n = x1 - x0;
		for (int j = 0; j < n; j++) sum[j] = float3( 0 );
		for (int i = 0; i < spp; i++)
		{
			for (int j = 0; j < n; j++)  // field by field: a whole Ray built and copied stalls on store forwarding
				primary[j].O = cam.eye, primary[j].D = PrimaryDirection( b, x0 + j, y, (uint32_t)( first + i ), samplers[j] ), primary[j].t = 1e30f;
			FindNearest( world, primary, n );
			rays += n;
			for (int j = 0; j < n; j++)
			{
				Ray& r = primary[j];
				const bool hit = r.voxel != 0 || r.inside;
				sum[j] += settings.mode == Mode::PT ? PathTraceFrom( r, hit, samplers[j], rays ) : Shade( r, hit, samplers[j], 0, rays );
			}
		}
		for (int j = 0; j < n; j++) accum[x0 + j + (size_t)y * w] += sum[j];
	} );
	primaryLastFrame = (uint64_t)n * spp;
	frame++, samples += spp;
	const float scale = 1.0f / samples;
	for (size_t i = 0; i < n; i++) result[i] = accum[i] * scale;
}

// ---- part 5: reprojection ----------------------------------------------------------------------------------
void Renderer::FrameReproject( const tbx::Camera& cam )
{
	const int w = settings.width, h = settings.height;
	const size_t n = (size_t)w * h;
	if (current.size() != n)
		current.assign( n, float3( 0 ) ), count.assign( n, 0 ), pointValid.assign( n, 0 ), history.assign( n, float3( 0 ) ), historyCount.assign( n, 0 ), frame = 0;
	const tbx::Camera::Basis b = cam.MakeBasis();
	const bool hasHistory = frame > 0;
	const int spp = std::max( 1, settings.spp );
	const uint32_t first = (uint32_t)frame * ( spp + settings.adaptiveSamples );
	const float tol = 0.25f / world.size;
	// pass 1: new samples, and where each pixel's point was in the previous frame
	std::vector<float> prevX( n ), prevY( n );
	raysLastFrame = ForEachPixel( w, h, settings.threads, [&]( int x, int y, uint64_t& rays ) {
		const size_t i = x + (size_t)y * w;
		float3 P, sum( 0 );
		bool hit;
		sum = Sample( b, cam.eye, x, y, first, &P, &hit, rays );
		for (int k = 1; k < spp; k++) sum += Sample( b, cam.eye, x, y, first + k, nullptr, nullptr, rays );
		int taken = spp;
		bool ok = false;
		float px = 0, py = 0;
		if (hasHistory && prevFrustum.Project( P, w, h, px, py ) && px >= 0 && px <= w && py >= 0 && py <= h)
		{
			// verify: the previous camera must see the same point (no disocclusion)
			Ray r( prevFrustum.eye, P - prevFrustum.eye, hit ? 1.0f + 1e-3f : 1e30f );
			rays++;
			const bool again = FindNearest( world, r );
			if (!hit) ok = !again;
			else if (again) { const float3 q = r.Hit() - P; ok = tinybvh_dot( q, q ) < tol * tol; }
		}
		if (!ok)  // adaptive sampling: more samples where there is no history to lean on
			for (int k = 0; k < settings.adaptiveSamples; k++, taken++) sum += Sample( b, cam.eye, x, y, first + spp + k, nullptr, nullptr, rays );
		// history pixel centres: bilinear between the four around (px - 0.5, py - 0.5), kept on the image
		prevX[i] = std::fmin( w - 1.0f, std::fmax( 0.0f, px - 0.5f ) ), prevY[i] = std::fmin( h - 1.0f, std::fmax( 0.0f, py - 0.5f ) );
		current[i] = sum / (float)taken, pointValid[i] = ok, count[i] = (float)taken;
	} );
	primaryLastFrame = (uint64_t)n * spp;
	// pass 2: blend with the bilinearly fetched history, clamped to the new neighbourhood's colours
	std::vector<float3> blended( n );
	std::vector<float> blendedCount( n );
	ForEachPixel( w, h, settings.threads, [&]( int x, int y, uint64_t& ) {
		const size_t i = x + (size_t)y * w;
		if (!pointValid[i]) { blended[i] = current[i], blendedCount[i] = count[i]; return; }
		const int hx = std::max( 0, std::min( w - 2, (int)prevX[i] ) ), hy = std::max( 0, std::min( h - 2, (int)prevY[i] ) );
		const float fx = prevX[i] - hx, fy = prevY[i] - hy;
		const float w0 = ( 1 - fx ) * ( 1 - fy ), w1 = fx * ( 1 - fy ), w2 = ( 1 - fx ) * fy, w3 = fx * fy;
		const size_t a = hx + (size_t)hy * w;
		float3 hist = history[a] * w0 + history[a + 1] * w1 + history[a + w] * w2 + history[a + w + 1] * w3;
		const float hn = historyCount[a] * w0 + historyCount[a + 1] * w1 + historyCount[a + w] * w2 + historyCount[a + w + 1] * w3;
		if (settings.colourClamp)
		{
			float3 lo( 1e30f ), hi( -1e30f );
			for (int dy = -1; dy <= 1; dy++) for (int dx = -1; dx <= 1; dx++)
			{
				const int sx = std::min( w - 1, std::max( 0, x + dx ) ), sy = std::min( h - 1, std::max( 0, y + dy ) );
				lo = Min3( lo, current[sx + (size_t)sy * w] ), hi = Max3( hi, current[sx + (size_t)sy * w] );
			}
			hist = Max3( lo, Min3( hi, hist ) );
		}
		// running average: history weight hn / (hn + new), at most maxHistoryWeight
		const float wh = std::fmin( settings.maxHistoryWeight, hn / ( hn + count[i] ) );
		blended[i] = hist * wh + current[i] * ( 1 - wh ), blendedCount[i] = hn + count[i];
	} );
	history.swap( blended ), historyCount.swap( blendedCount );
	// pass 3: sharpen what is shown (the history stays unsharpened)
	const float s = settings.sharpen;
	ForEachPixel( w, h, settings.threads, [&]( int x, int y, uint64_t& ) {
		const size_t i = x + (size_t)y * w;
		if (x == 0 || y == 0 || x == w - 1 || y == h - 1 || s <= 0) { result[i] = history[i]; return; }
		const float3 c = history[i] * ( 1 + 4 * s ) - ( history[i - 1] + history[i + 1] + history[i - w] + history[i + w] ) * s;
		result[i] = Max3( c, float3( 0 ) );
	} );
	prevFrustum = Frustum::Of( cam );
	frame++;
}

} // namespace voxel
