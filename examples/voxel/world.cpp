// world.cpp - MakeScene (see world.h).
#include "world.h"

#include <cmath>
#include <fstream>

#include "paths.h"

namespace voxel
{

namespace
{

// Smooth value noise from a hashed integer lattice, summed over octaves: a stand-in for the
// template's Perlin noise that gives the same kind of rolling terrain with floating islands.
float Lattice( int x, int y, int z )
{
	uint32_t h = (uint32_t)x * 73856093u ^ (uint32_t)y * 19349663u ^ (uint32_t)z * 83492791u;
	h ^= h >> 13, h *= 0x5bd1e995u, h ^= h >> 15;
	return ( h & 0xffffff ) / (float)0xffffff * 2 - 1;
}

float ValueNoise( float x, float y, float z )
{
	const int ix = (int)std::floor( x ), iy = (int)std::floor( y ), iz = (int)std::floor( z );
	auto s = []( float t ) { return t * t * ( 3 - 2 * t ); };
	const float fx = s( x - ix ), fy = s( y - iy ), fz = s( z - iz );
	float c[2][2];
	for (int j = 0; j < 2; j++) for (int k = 0; k < 2; k++)
		c[j][k] = Lattice( ix, iy + j, iz + k ) + fx * ( Lattice( ix + 1, iy + j, iz + k ) - Lattice( ix, iy + j, iz + k ) );
	const float a = c[0][0] + fy * ( c[1][0] - c[0][0] ), b = c[0][1] + fy * ( c[1][1] - c[0][1] );
	return a + fz * ( b - a );
}

float Fractal( float x, float y, float z )
{
	float sum = 0, amp = 0.5f, f = 1;
	for (int o = 0; o < 4; o++, amp *= 0.5f, f *= 2) sum += amp * ValueNoise( x * f, y * f, z * f );
	return sum;
}

void Set( World& w, uint32_t x, uint32_t y, uint32_t z, uint32_t v ) { w.cells[x + (size_t)y * w.size + (size_t)z * w.size * w.size] = v; }

// The procedural scenes are written for 128^3 (as in the series) and scaled to the world size.
template <class F> void Fill( World& w, F&& cellAt128 )
{
	const uint32_t N = w.size;
	for (uint32_t z = 0; z < N; z++) for (uint32_t y = 0; y < N; y++) for (uint32_t x = 0; x < N; x++)
		Set( w, x, y, z, cellAt128( x * 128 / N, y * 128 / N, z * 128 / N, x * 128.0f / N, y * 128.0f / N, z * 128.0f / N ) );
}

bool IsPowerOfTwo( uint32_t n ) { return n && !( n & ( n - 1 ) ); }

} // namespace

void World::Update()
{
	const int N = (int)size, E = 1 << kBrickShift, B = ( N + E - 1 ) / E;
	filled.assign( ( cells.size() + 7 ) / 8, 0 );
	bricks.assign( (size_t)B * B * B, kMaxSkip );
	for (size_t i = 0; i < cells.size(); i++)
		if (cells[i])
		{
			const int x = (int)( i % N ), y = (int)( i / N % N ), z = (int)( i / N / N );
			filled[i >> 3] |= (uint8_t)( 1 << ( i & 7 ) ), bricks[x / E + ( y / E ) * B + ( z / E ) * (size_t)B * B] = 0;
		}
	// distance k: a brick not yet reached with a neighbour (of 26) at distance k - 1
	std::vector<uint8_t> next = bricks;
	for (int k = 1; k < kMaxSkip; k++)
	{
		bool changed = false;
		for (int z = 0; z < B; z++) for (int y = 0; y < B; y++) for (int x = 0; x < B; x++)
		{
			const size_t i = x + y * (size_t)B + z * (size_t)B * B;
			if (bricks[i] < kMaxSkip) continue;
			bool near = false;
			for (int dz = -1; dz <= 1 && !near; dz++) for (int dy = -1; dy <= 1 && !near; dy++) for (int dx = -1; dx <= 1 && !near; dx++)
			{
				const int u = x + dx, v = y + dy, w = z + dz;
				near = u >= 0 && v >= 0 && w >= 0 && u < B && v < B && w < B && bricks[u + v * (size_t)B + w * (size_t)B * B] == k - 1;
			}
			if (near) next[i] = (uint8_t)k, changed = true;
		}
		bricks = next;
		if (!changed) break;
	}
}

// The cells of a scene; MakeScene adds the masks.
static bool MakeCells( const std::string& scene, uint32_t size, World& world, std::string& error )
{
	world = World();
	if (size && ( !IsPowerOfTwo( size ) || size > 1024 ))
	{
		error = scene + ": world size " + std::to_string( size ) + " is not a power of two in 1..1024";
		return false;
	}
	const uint32_t N = size ? size : 128;
	auto make = [&]() { world.size = N, world.cells.assign( (size_t)N * N * N, 0 ); };
	if (scene == "noise")
	{
		make();
		Fill( world, []( uint32_t, uint32_t y, uint32_t, float fx, float fy, float fz ) {
			const float n = Fractal( fx * 0.03f, fy * 0.03f, fz * 0.03f ) - ( fy - 40 ) * 0.006f;
			return n > 0.09f ? Cell( 0x020101 * ( y < 127 ? y : 127 ) + 0x202020 ) : 0u;
		} );
		return true;
	}
	if (scene == "room")
	{
		make();
		Fill( world, []( uint32_t x, uint32_t y, uint32_t z, float, float, float ) {
			if (x < 2 || x > 125 || z > 125 || y < 2 || y > 125) return y == 1 ? Cell( 0x9999bb, MIRROR ) : Cell( 0xeeeeee );
			if (y > 30 && y < 50 && z > 50 && z < 70 && x > 20)
			{
				if (x < 40) return Cell( 0xff7777 );
				if (x > 55 && x < 75) return Cell( 0xaaffaa, GLASS );
				if (x > 90 && x < 110) return Cell( 0x7777ff );
			}
			return 0u;
		} );
		return true;
	}
	if (scene == "pillars" || scene == "furnace")
	{
		make();
		const bool pillars = scene == "pillars";
		Fill( world, [pillars]( uint32_t x, uint32_t y, uint32_t z, float, float, float ) {
			const bool floor = y < 10, p = pillars && z > 90 && z < 94 && ( x & 31 ) > 10 && ( x & 31 ) < 18 && y < 80;
			return floor || p ? Cell( 0xffffff ) : 0u;
		} );
		return true;
	}
	// A file: a name in ../shared/voxels ("viking" means viking.bin) or a path.
	std::string path = scene;
	if (!std::ifstream( path ).good())
	{
		const std::string shared = tbx::SharedPath( "voxels/" + scene + ( scene.find( '.' ) == std::string::npos ? ".bin" : "" ) );
		if (std::ifstream( shared ).good()) path = shared;
	}
	tbx::VoxelGrid file;
	if (!tbx::LoadVoxelFile( path, file, &error )) return false;
	if (!size || file.size == N) { world.size = file.size, world.cells = std::move( file.cells ); return true; }
	if (file.size > N)
	{
		error = path + ": a " + std::to_string( file.size ) + "^3 world does not fit a " + std::to_string( N ) + "^3 grid";
		return false;
	}
	make();
	const uint32_t M = file.size, o = ( N - M ) / 2;
	for (uint32_t z = 0; z < M; z++) for (uint32_t y = 0; y < M; y++) for (uint32_t x = 0; x < M; x++)
		Set( world, x + o, y, z + o, file.cells[x + (size_t)y * M + (size_t)z * M * M] );
	return true;
}

bool MakeScene( const std::string& scene, uint32_t size, World& world, std::string& error )
{
	const bool ok = MakeCells( scene, size, world, error );
	world.Update();
	return ok;
}

} // namespace voxel
