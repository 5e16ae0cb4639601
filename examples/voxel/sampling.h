// sampling.h - random numbers and the sampling the stochastic modes share: a counter-based RNG (so
// that a pixel's samples do not depend on which thread renders it), white / stratified / blue noise
// sample sequences (part 4), hemisphere sampling (part 6) and the Fresnel terms (part 2).
#pragma once

#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "dda.h"

namespace voxel
{

constexpr float kPi = 3.14159265358979f;

/// PCG-style hash and a small xorshift generator seeded from it.
inline uint32_t Hash( uint32_t v )
{
	v = v * 747796405u + 2891336453u;
	v = ( ( v >> ( ( v >> 28 ) + 4 ) ) ^ v ) * 277803737u;
	return ( v >> 22 ) ^ v;
}
struct Rng
{
	Rng() = default;
	explicit Rng( uint32_t seed ) : s( Hash( seed ) | 1 ) {}
	Rng( uint32_t seed, uint32_t a, uint32_t b, uint32_t c ) : s( Hash( Hash( Hash( seed ^ a ) ^ b ) + c ) | 1 ) {}
	uint32_t Next() { s ^= s << 13, s ^= s >> 17, s ^= s << 5; return s; }  // Marsaglia xorshift32
	float Float() { return ( Next() >> 8 ) * ( 1.0f / 16777216.0f ); }     // [0, 1)
	uint32_t s = 1;
};

enum class Noise { WHITE, STRATIFIED, BLUE };

/// The 64x64 blue noise texture (red and green channels) of part 4.
struct BlueNoise
{
	int w = 0, h = 0;
	std::vector<float> rg;  // w * h * 2 in [0, 1)
	bool Load( const std::string& path, std::string& error );
};

/// The sample stream of one pixel sample: Next2D() gives the next pair of numbers in [0,1)^2, from
/// white noise, from strata of the pixel's sample count, or from the blue noise texture shifted per
/// dimension and animated per sample with the golden ratio (additive recurrence).
struct Sampler
{
	Sampler() = default;
	Sampler( Noise kind, const BlueNoise* bn, uint32_t seed, uint32_t px, uint32_t py, uint32_t index, uint32_t count )
		: kind( bn || kind != Noise::BLUE ? kind : Noise::WHITE ), noise( bn ), rng( seed, px + ( py << 16 ), index, 0x9e3779b9u ),
		px( px ), py( py ), index( index ), count( count ), seed( seed ) {}
	float Next1D() { return rng.Float(); }
	void Next2D( float& u, float& v )
	{
		const uint32_t d = dim++;
		if (kind == Noise::STRATIFIED)
		{
			const uint32_t m = (uint32_t)std::sqrt( (float)count );
			if (m >= 2 && index < m * m)
			{
				// a per-pixel, per-dimension rotation of the stratum order decorrelates the dimensions
				const uint32_t cell = ( index + Hash( seed ^ ( px * 7919u + py * 104729u + d * 15485863u ) ) ) % ( m * m );
				u = ( cell % m + rng.Float() ) / m, v = ( cell / m + rng.Float() ) / m;
				return;
			}
		}
		else if (kind == Noise::BLUE)
		{
			const uint32_t hd = Hash( d * 0x68bc21ebu + seed );
			const uint32_t x = ( px + ( hd & 63 ) ) % noise->w, y = ( py + ( ( hd >> 6 ) & 63 ) ) % noise->h;
			const float* t = &noise->rg[2 * ( x + (size_t)y * noise->w )];
			constexpr float golden = 0.61803398875f;
			u = t[0] + golden * index, v = t[1] + golden * index;
			u -= std::floor( u ), v -= std::floor( v );
			u = u < 1 ? u : 0.99999994f, v = v < 1 ? v : 0.99999994f;
			return;
		}
		u = rng.Float(), v = rng.Float();
	}
	Noise kind = Noise::WHITE;
	const BlueNoise* noise = nullptr;
	Rng rng;
	uint32_t px = 0, py = 0, index = 0, count = 1, seed = 0, dim = 0;
};

/// An orthonormal basis around unit n: t, b, n.
inline void Basis( const float3& n, float3& t, float3& b )
{
	const float s = n.z >= 0 ? 1.0f : -1.0f, a = -1.0f / ( s + n.z ), c = n.x * n.y * a;
	t = float3( 1 + s * n.x * n.x * a, s * c, -s * n.x );
	b = float3( c, s + n.y * n.y * a, -n.y );
}
/// Cosine-weighted direction around n: pdf cos(theta) / pi.
inline float3 CosineHemisphere( const float3& n, float u, float v )
{
	float3 t, b;
	Basis( n, t, b );
	const float r = std::sqrt( u ), phi = 2 * kPi * v;
	return t * ( r * std::cos( phi ) ) + b * ( r * std::sin( phi ) ) + n * std::sqrt( std::fmax( 0.0f, 1 - u ) );
}
/// Uniform direction on the hemisphere around n: pdf 1 / (2 pi).
inline float3 UniformHemisphere( const float3& n, float u, float v )
{
	float3 t, b;
	Basis( n, t, b );
	const float z = u, r = std::sqrt( std::fmax( 0.0f, 1 - z * z ) ), phi = 2 * kPi * v;
	return t * ( r * std::cos( phi ) ) + b * ( r * std::sin( phi ) ) + n * z;
}

inline float3 Reflect( const float3& d, const float3& n ) { return d - n * ( 2 * tinybvh_dot( d, n ) ); }

/// Refraction of unit d at unit n (facing d) from index n1 into n2 (Snell). Returns the Schlick
/// reflectance in [0, 1]: 1 on total internal reflection (then refracted is not set).
inline float Fresnel( const float3& d, const float3& n, float n1, float n2, float3& refracted )
{
	const float eta = n1 / n2, cosi = std::fmin( 1.0f, -tinybvh_dot( d, n ) );
	const float k = 1 - eta * eta * ( 1 - cosi * cosi );
	if (k < 0) return 1.0f;  // total internal reflection
	const float cost = std::sqrt( k );
	refracted = tinybvh_normalize( d * eta + n * ( eta * cosi - cost ) );
	// Schlick's approximation, with the cosine on the thinner side
	const float r0 = ( n1 - n2 ) / ( n1 + n2 ), c = 1 - ( n1 > n2 ? cost : cosi );
	const float R = r0 * r0 + ( 1 - r0 * r0 ) * c * c * c * c * c;
	return std::fmin( 1.0f, std::fmax( 0.0f, R ) );
}

} // namespace voxel
