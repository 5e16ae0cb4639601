// world.cpp - MakeScene (see world.h).
#include "world.h"

#include <algorithm>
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
	const size_t n = cells.size();
	bricks.assign( (size_t)B * B * B, kMaxSkip );
	// cell distances: d(i) is the least r with cell i in the filled cells grown by r (a cube of radius
	// r), grown one step at a time by three separable passes of a 3-wide maximum along x, y and z
	const uint8_t cap = (uint8_t)CellCap();
	cellDistance.assign( n, cap );
	std::vector<uint8_t> grown( n ), tmp( n );
	int lo[3] = { N, N, N }, hi[3] = { 0, 0, 0 };
	for (size_t i = 0; i < n; i++)
		if (cells[i])
		{
			grown[i] = 1, cellDistance[i] = 0;
			const int c[3] = { (int)( i % N ), (int)( i / N % N ), (int)( i / N / N ) };
			bricks[c[0] / E + ( c[1] / E ) * B + ( c[2] / E ) * (size_t)B * B] = 0;
			for (int a = 0; a < 3; a++) lo[a] = std::min( lo[a], c[a] ), hi[a] = std::max( hi[a], c[a] + 1 );
		}
	for (int a = 0; a < 3; a++) blo[a] = lo[a] < hi[a] ? lo[a] : 0, bhi[a] = lo[a] < hi[a] ? hi[a] : 0;
	const size_t rowN = (size_t)N, sliceN = (size_t)N * N;
	for (int r = 1; r < cap; r++)
	{
		// along x, within each row; along y and z, whole rows at once (these loops vectorise)
		for (size_t row = 0; row < n; row += rowN)
		{
			const uint8_t* g = &grown[row];
			uint8_t* o = &tmp[row];
			o[0] = g[0] | ( N > 1 ? g[1] : 0 );
			for (int x = 1; x + 1 < N; x++) o[x] = g[x - 1] | g[x] | g[x + 1];
			if (N > 1) o[N - 1] = g[N - 2] | g[N - 1];
		}
		grown.swap( tmp );
		for (int pass = 0; pass < 2; pass++)
		{
			const size_t step = pass == 0 ? rowN : sliceN, span = pass == 0 ? sliceN : n;  // neighbours step apart within span
			for (size_t i0 = 0; i0 < n; i0 += span)
				for (size_t k = 0; k < span; k += step)
				{
					const uint8_t* g = &grown[i0 + k];
					uint8_t* o = &tmp[i0 + k];
					const uint8_t* lo = k > 0 ? g - step : g;
					const uint8_t* hi = k + step < span ? g + step : g;
					for (size_t x = 0; x < step; x++) o[x] = lo[x] | g[x] | hi[x];
				}
			grown.swap( tmp );
		}
		for (size_t i = 0; i < n; i++) cellDistance[i] = grown[i] && cellDistance[i] == cap ? (uint8_t)r : cellDistance[i];
	}
	cellDistance.resize( n + kPad, 0 );
	// brick distances: a brick not yet reached with a neighbour (of 26) at distance k - 1
	std::vector<uint8_t> next = bricks;
	for (int k = 1; k < kMaxSkip; k++)
	{
		bool changed = false;
		for (int z = 0; z < B; z++) for (int y = 0; y < B; y++) for (int x = 0; x < B; x++)
		{
			const size_t i = x + y * (size_t)B + z * (size_t)B * B;
			if (bricks[i] < kMaxSkip) continue;
			bool reached = false;
			for (int dz = -1; dz <= 1 && !reached; dz++) for (int dy = -1; dy <= 1 && !reached; dy++) for (int dx = -1; dx <= 1 && !reached; dx++)
			{
				const int u = x + dx, v = y + dy, w = z + dz;
				reached = u >= 0 && v >= 0 && w >= 0 && u < B && v < B && w < B && bricks[u + v * (size_t)B + w * (size_t)B * B] == k - 1;
			}
			if (reached) next[i] = (uint8_t)k, changed = true;
		}
		bricks = next;
		if (!changed) break;
	}
	bricks.resize( bricks.size() + kPad, 0 );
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
