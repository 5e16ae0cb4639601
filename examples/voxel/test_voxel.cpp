// test_voxel.cpp - unit tests of the voxel renderer: the DDA against a brute-force ray/box loop, the
// loaders, the sampling (energy, white furnace, Fresnel, blue noise / stratification), reprojection,
// and thread-count independence. Small worlds and images throughout: the whole file runs in seconds.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>

#include <zlib.h>

#include "paths.h"
#include "output.h"
#include "render.h"

using namespace voxel;

namespace
{

World RandomWorld( uint32_t N, float density, uint32_t seed )
{
	World w;
	w.size = N;
	w.cells.assign( (size_t)N * N * N, 0 );
	Rng rng( seed );
	for (uint32_t& c : w.cells) if (rng.Float() < density) c = 1 + ( rng.Next() & 0xffffff );
	w.Update();
	return w;
}

// The oracle: every filled cell as a box [c / N, (c + 1) / N], slab test, nearest entry in [0, tmax].
// edge: the nearest box is entered through an edge or corner (two slabs at once): either face's normal is right.
struct BruteHit { bool hit = false; float t = 1e30f; uint32_t voxel = 0; float3 n{ 0, 0, 0 }; int ties = 0; bool edge = false; };
// grow: every box grown (or, negative, shrunk) by this much on each side.
BruteHit BruteForce( const World& w, const float3& O, const float3& D, float tmax, float grow = 0 )
{
	BruteHit best;
	const uint32_t N = w.size;
	std::vector<std::pair<float, uint32_t>> entries;
	for (uint32_t z = 0; z < N; z++) for (uint32_t y = 0; y < N; y++) for (uint32_t x = 0; x < N; x++)
	{
		const uint32_t v = w.cells[x + y * N + z * N * N];
		if (!v) continue;
		const float lo[3] = { x / (float)N - grow, y / (float)N - grow, z / (float)N - grow };
		const float hi[3] = { ( x + 1 ) / (float)N + grow, ( y + 1 ) / (float)N + grow, ( z + 1 ) / (float)N + grow };
		float tn = -1e30f, tf = 1e30f, second = -1e30f;  // second: the entry into the other slabs
		int axis = 0;
		bool miss = false;
		for (int a = 0; a < 3; a++)
		{
			if (D[a] == 0) { if (O[a] < lo[a] || O[a] >= hi[a]) miss = true; continue; }
			float t0 = ( lo[a] - O[a] ) / D[a], t1 = ( hi[a] - O[a] ) / D[a];
			if (t0 > t1) std::swap( t0, t1 );
			if (t0 > tn) second = tn, tn = t0, axis = a;
			else second = std::fmax( second, t0 );
			tf = std::fmin( tf, t1 );
		}
		if (grow > 0) tn = std::fmax( tn, 0.0f );  // a grown box around the origin: met at once
		// in front of the origin: entered at t >= 0 (an origin on a face enters the box at once)
		if (miss || tn > tf || tn < 0 || tf <= 0 || tn > tmax) continue;
		if (tn < best.t - 1e-5f) best.ties = 0;
		if (std::fabs( tn - best.t ) <= 1e-5f) best.ties++;
		if (tn < best.t)
		{
			best.hit = true, best.t = tn, best.voxel = v, best.n = float3( 0 ), best.edge = tn - second <= 1e-5f * std::fmax( 1.0f, tn );
			best.n[axis] = D[axis] > 0 ? -1.0f : 1.0f;
		}
	}
	return best;
}

float3 RandomUnit( Rng& rng )
{
	for (;;)
	{
		const float3 v( rng.Float() * 2 - 1, rng.Float() * 2 - 1, rng.Float() * 2 - 1 );
		const float l = tinybvh_length( v );
		if (l > 0.05f && l <= 1) return v / l;
	}
}

double Mean( const std::vector<float3>& img )
{
	double s = 0;
	for (const float3& c : img) s += c.x + c.y + c.z;
	return s / ( 3.0 * img.size() );
}

double Rmse( const std::vector<float3>& a, const std::vector<float3>& b )
{
	double s = 0;
	for (size_t i = 0; i < a.size(); i++) for (int c = 0; c < 3; c++) s += ( a[i][c] - b[i][c] ) * ( a[i][c] - b[i][c] );
	return std::sqrt( s / ( 3.0 * a.size() ) );
}

// Renders a scene headless: frames x spp from the scene's default camera.
std::vector<float3> Render( const World& world, const std::string& scene, Settings s, int frames, const BlueNoise* noise = nullptr,
	Lighting* lightingOverride = nullptr )
{
	s.totalSamples = s.spp * frames;
	const Lighting l = lightingOverride ? *lightingOverride : DefaultLighting( scene );
	Renderer r( world, l, s, noise );
	const tbx::Camera cam = MakeCamera( DefaultCamera( scene, world ), (float)s.width / s.height );
	for (int f = 0; f < frames; f++) r.Frame( cam );
	return r.Result();
}

} // namespace

// ---- traversal ----------------------------------------------------------------------------------------
TEST( VoxelDDA, MatchesBruteForceOnRandomGrids )
{
	int compared = 0, hits = 0;
	for (uint32_t N : { 4u, 8u, 16u, 32u })
		for (float density : { 0.002f, 0.02f, 0.2f })
		{
			const World w = RandomWorld( N, density, N * 1000 + (uint32_t)( density * 1000 ) );
			Rng rng( 7 + N );
			for (int i = 0; i < 400; i++)
			{
				// origins outside (around) the grid and inside it; axis-aligned directions too
				float3 O( rng.Float() * 3 - 1, rng.Float() * 3 - 1, rng.Float() * 3 - 1 );
				float3 D = RandomUnit( rng );
				if (i % 10 == 0) D = float3( 0 ), D[i / 10 % 3] = i % 20 ? 1.0f : -1.0f;
				if (i % 3 == 0) D = tinybvh_normalize( float3( 0.5f ) + float3( rng.Float(), rng.Float(), rng.Float() ) * 0.8f - 0.4f - O );
				const int cx = (int)std::floor( O.x * N ), cy = (int)std::floor( O.y * N ), cz = (int)std::floor( O.z * N );
				const bool inGrid = cx >= 0 && cy >= 0 && cz >= 0 && cx < (int)N && cy < (int)N && cz < (int)N;
				if (inGrid && w.cells[cx + cy * N + cz * N * N]) continue;  // starts inside a voxel: the glass case, tested below
				const float tmax = i % 7 == 0 ? rng.Float() : 1e30f;
				Ray ray( O, D, tmax );
				const bool hit = FindNearest( w, ray );
				const BruteHit ref = BruteForce( w, O, D, tmax );
				compared++;
				ASSERT_EQ( hit, ref.hit ) << "N " << N << " ray " << i;
				EXPECT_EQ( IsOccluded( w, O, D, tmax ), ref.hit ) << "N " << N << " ray " << i;
				if (!hit) continue;
				hits++;
				EXPECT_NEAR( ray.t, ref.t, 1e-4f * std::fmax( 1.0f, ref.t ) );
				if (ref.ties > 0) continue;  // an edge or corner: either neighbour is right
				EXPECT_EQ( ray.voxel, ref.voxel ) << "N " << N << " ray " << i;
				EXPECT_EQ( ray.N.x, ref.n.x );
				EXPECT_EQ( ray.N.y, ref.n.y );
				EXPECT_EQ( ray.N.z, ref.n.z );
				EXPECT_FALSE( ray.inside );
			}
		}
	EXPECT_GT( compared, 3000 );
	EXPECT_GT( hits, 500 );
}

TEST( VoxelDDA, RaysPointingAwayFindNothingBehindThem )
{
	World w = RandomWorld( 16, 1.0f, 3 );  // completely full
	// outside the cube, pointing away along each axis and diagonally
	const float3 origins[] = { float3( 1.5f, 0.5f, 0.5f ), float3( -0.5f, 0.5f, 0.5f ), float3( 0.5f, 2, 0.5f ), float3( 0.5f, 0.5f, -3 ), float3( 2, 2, 2 ) };
	for (const float3& O : origins)
	{
		const float3 away = tinybvh_normalize( O - float3( 0.5f ) );
		Ray ray( O, away );
		EXPECT_FALSE( FindNearest( w, ray ) );
		EXPECT_FALSE( IsOccluded( w, O, away, 1e30f ) );
		Ray toward( O, away * -1.0f );
		EXPECT_TRUE( FindNearest( w, toward ) );
		EXPECT_GT( toward.t, 0 );
	}
	// tmax before the cube
	EXPECT_FALSE( IsOccluded( w, float3( -1, 0.5f, 0.5f ), float3( 1, 0, 0 ), 0.9f ) );
	EXPECT_TRUE( IsOccluded( w, float3( -1, 0.5f, 0.5f ), float3( 1, 0, 0 ), 1.1f ) );
}

TEST( VoxelDDA, InsideGlassFindsTheExit )
{
	World w;
	w.size = 8, w.cells.assign( 512, 0 );
	for (int x = 2; x < 6; x++) w.cells[x + 4 * 8 + 4 * 64] = Cell( 0xffffff, GLASS );  // a glass bar along x, cells 2..5
	w.Update();
	Ray ray( float3( 2.5f / 8, 4.5f / 8, 4.5f / 8 ), float3( 1, 0, 0 ) );
	ASSERT_TRUE( FindNearest( w, ray ) );
	EXPECT_TRUE( ray.inside );
	EXPECT_EQ( ray.voxel, 0u );
	EXPECT_NEAR( ray.t, 3.5f / 8, 1e-5f );
	EXPECT_EQ( ray.N.x, -1.0f );  // the face crossed, facing the ray
}

namespace
{
// Ray count: TINYBVH_TEST_RAYS (the sanitizer run sets it) when lower than the test's own.
int TestRays( int fallback )
{
	const char* env = std::getenv( "TINYBVH_TEST_RAYS" );
	const int n = env ? std::atoi( env ) : 0;
	return n > 0 && n < fallback ? n : fallback;
}

// Adversarial rays for a grid of size N: origins outside, inside empty and inside filled cells, on
// cell faces, edges and corners; axis-parallel directions (both signs, -0 too), directions with one
// or two zero components, rays grazing cell edges and through lattice corners, short tmax, and a few
// NaN / zero directions.
std::vector<Ray> AdversarialRays( const World& w, int count, uint32_t seed )
{
	const uint32_t N = w.size;
	Rng rng( seed );
	std::vector<Ray> rays;
	auto lattice = [&]( float scale ) { return std::floor( rng.Float() * ( N + 1 ) * scale ) / N; };  // a cell boundary
	for (int i = 0; i < count; i++)
	{
		float3 O( rng.Float() * 3 - 1, rng.Float() * 3 - 1, rng.Float() * 3 - 1 ), D = RandomUnit( rng );
		const int kind = i % 12;
		if (kind == 1) D = float3( 0 ), D[i / 12 % 3] = i / 36 % 2 ? 1.0f : -1.0f;  // axis-parallel
		if (kind == 2) D[i / 12 % 3] = i / 36 % 2 ? 0.0f : -0.0f;                   // one zero component
		if (kind == 3)
		{
			// along a cell edge: two coordinates on boundaries, moving along the third
			const int a = i / 12 % 3;
			O[( a + 1 ) % 3] = lattice( 1 ), O[( a + 2 ) % 3] = lattice( 1 ), D = float3( 0 ), D[a] = rng.Float() < 0.5f ? 1.0f : -1.0f;
		}
		if (kind == 4)
		{
			// in a face plane, at an angle: grazes the faces of a layer of cells
			const int a = i / 12 % 3;
			O[a] = lattice( 1 ), D[a] = 0;
		}
		if (kind == 5)
		{
			// through a lattice corner, from outside or from inside
			const float3 c( lattice( 1 ), lattice( 1 ), lattice( 1 ) );
			D = tinybvh_normalize( c - O );
		}
		if (kind == 6 || kind == 7)
		{
			// from inside the grid (a filled cell: the glass case), with the origin on a face or in a cell
			O = float3( rng.Float(), rng.Float(), rng.Float() );
			if (kind == 7) O.x = lattice( 0.999f );
		}
		if (kind == 8) D = tinybvh_normalize( float3( 0.5f ) + float3( rng.Float(), rng.Float(), rng.Float() ) * 0.8f - 0.4f - O );  // at the grid
		float tmax = i % 5 == 0 ? rng.Float() * 2 : 1e30f;
		if (i % 97 == 0) D = float3( 0 );
		if (i % 89 == 0) D.y = std::nanf( "" );
		if (i % 83 == 0) tmax = 0;
		rays.push_back( Ray( O, D, tmax ) );
	}
	return rays;
}

bool SameFloat( float a, float b ) { return std::memcmp( &a, &b, 4 ) == 0 || ( std::isnan( a ) && std::isnan( b ) ); }

// The batch FindNearest against FindNearest ray by ray: bit-identical results, for batch sizes that
// leave lanes idle. Returns the number of hits.
int ExpectBatchMatchesSingle( const World& w, const std::vector<Ray>& rays, const char* what )
{
	std::vector<Ray> batch = rays;
	for (size_t i = 0; i < batch.size(); i++) batch[i].voxel = 0xdeadbeef, batch[i].inside = true;  // must be reset
	int hits = 0;
	for (size_t first = 0, size = 1; first < rays.size(); first += size, size = size % 37 + 5)
	{
		const int n = (int)std::min( size, rays.size() - first );
		FindNearest( w, batch.data() + first, n );
		for (int i = (int)first; i < (int)first + n; i++)
		{
			Ray one = rays[i];
			const bool hit = FindNearest( w, one );
			const Ray& b = batch[i];
			EXPECT_EQ( hit, b.voxel != 0 || b.inside ) << what << " ray " << i;
			if (hit != ( b.voxel != 0 || b.inside )) return hits;
			if (!hit) { EXPECT_EQ( b.voxel, 0u ) << what << " ray " << i; continue; }
			hits++;
			EXPECT_TRUE( SameFloat( one.t, b.t ) ) << what << " ray " << i << ": " << one.t << " vs " << b.t;
			EXPECT_EQ( one.voxel, b.voxel ) << what << " ray " << i;
			EXPECT_EQ( one.inside, b.inside ) << what << " ray " << i;
			for (int a = 0; a < 3; a++) EXPECT_TRUE( SameFloat( one.N[a], b.N[a] ) ) << what << " ray " << i;
		}
	}
	return hits;
}
} // namespace

TEST( VoxelDDA, BatchMatchesSingleRaysOnRandomGrids )
{
	int hits = 0, noRay = 0;
	for (uint32_t N : { 1u, 4u, 8u, 16u, 32u, 64u })
		for (float density : { 0.0f, 0.002f, 0.05f, 0.5f })
			for (bool skip : { true, false })
			{
				World w = RandomWorld( N, density, N * 31 + (uint32_t)( density * 1000 ) );
				w.skipEmpty = skip;
				const std::vector<Ray> rays = AdversarialRays( w, TestRays( 3000 ), N + 5 );
				const std::string what = "N " + std::to_string( N ) + " density " + std::to_string( density ) + ( skip ? "" : " flat" );
				if (density == 0) { std::vector<Ray> b = rays; FindNearest( w, b.data(), (int)b.size() ); for (const Ray& r : b) EXPECT_EQ( r.voxel, 0u ); continue; }
				hits += ExpectBatchMatchesSingle( w, rays, what.c_str() );
				// no direction, or a NaN: no ray, no hit (walking it would not end)
				for (const Ray& r : rays)
					if (( r.D.x == 0 && r.D.y == 0 && r.D.z == 0 ) || std::isnan( r.D.y ))
					{
						Ray one = r, batch = r;
						EXPECT_FALSE( FindNearest( w, one ) );
						FindNearest( w, &batch, 1 );
						EXPECT_EQ( batch.voxel, 0u );
						noRay++;
					}
			}
	EXPECT_GT( hits, 10000 );
	EXPECT_GT( noRay, 500 );
}

TEST( VoxelDDA, BatchMatchesSingleRaysOnViking )
{
	World w;
	std::string error;
	ASSERT_TRUE( MakeScene( "viking", 0, w, error ) ) << error;
	// the primary rays of the default camera, in tile rows as the renderer traces them, and adversarial rays
	const int W = 160, H = 100;
	const tbx::Camera cam = MakeCamera( DefaultCamera( "viking", w ), (float)W / H );
	const tbx::Camera::Basis b = cam.MakeBasis();
	std::vector<Ray> primary;
	for (int y = 0; y < H; y++) for (int x = 0; x < W; x++) primary.push_back( Ray( cam.eye, tbx::Camera::PixelDirection( b, x, y, W, H ) ) );
	EXPECT_GT( ExpectBatchMatchesSingle( w, primary, "viking primary" ), W * H / 4 );
	EXPECT_GT( ExpectBatchMatchesSingle( w, AdversarialRays( w, TestRays( 20000 ), 99 ), "viking adversarial" ), 1000 );
	w.skipEmpty = false;
	EXPECT_GT( ExpectBatchMatchesSingle( w, primary, "viking primary flat" ), W * H / 4 );
}

TEST( VoxelDDA, FlatAndSkippingWalksAgreeWithBruteForce )
{
	// the plain cell-by-cell walk (skipEmpty false) and the skipping walk, single and batched, against
	// the brute-force loop over every voxel, on the adversarial rays that start in empty space. Rays
	// through lattice corners and along faces touch cells without entering them, and a walk may count
	// such a touch or not: a hit on the boxes shrunk by a hair must be found, a hit found must be on
	// the boxes grown by a hair, and where both agree the voxel and normal must be the oracle's.
	int compared = 0, exact = 0;
	for (uint32_t N : { 8u, 16u })
		for (float density : { 0.01f, 0.1f })
		{
			World w = RandomWorld( N, density, N + (uint32_t)( density * 100 ) );
			const std::vector<Ray> rays = AdversarialRays( w, TestRays( 1500 ), N * 3 );
			const float hair = 1e-4f / N;
			for (bool skip : { true, false })
			{
				w.skipEmpty = skip;
				std::vector<Ray> batch = rays;
				FindNearest( w, batch.data(), (int)batch.size() );
				for (size_t i = 0; i < rays.size(); i++)
				{
					const Ray& r = rays[i];
					if (!( std::isfinite( r.D.y ) ) || ( r.D.x == 0 && r.D.y == 0 && r.D.z == 0 )) continue;
					const int cx = (int)std::floor( r.O.x * N ), cy = (int)std::floor( r.O.y * N ), cz = (int)std::floor( r.O.z * N );
					if (cx >= 0 && cy >= 0 && cz >= 0 && cx < (int)N && cy < (int)N && cz < (int)N && w.cells[cx + cy * N + cz * N * N]) continue;
					Ray one = r;
					const bool hit = FindNearest( w, one );
					const BruteHit solid = BruteForce( w, r.O, r.D, r.t, -hair ), loose = BruteForce( w, r.O, r.D, r.t, hair );
					char ray[160];  // exact (hex) floats, to replay a failure
					std::snprintf( ray, sizeof( ray ), " O %a %a %a D %a %a %a tmax %a", r.O.x, r.O.y, r.O.z, r.D.x, r.D.y, r.D.z, r.t );
					const std::string what = "N " + std::to_string( N ) + " ray " + std::to_string( i ) + ( skip ? "" : " flat" ) + ray;
					compared++;
					ASSERT_EQ( batch[i].voxel, one.voxel ) << what;
					if (solid.hit) { ASSERT_TRUE( hit ) << what; EXPECT_LE( one.t, solid.t + 1e-3f ) << what; }
					if (!hit) continue;
					ASSERT_TRUE( loose.hit ) << what;
					EXPECT_GE( one.t, loose.t - 1e-3f ) << what;
					const BruteHit ref = BruteForce( w, r.O, r.D, r.t );
					if (!solid.hit || solid.voxel != loose.voxel || ref.ties > 0) continue;  // a touch first, or an edge: either answer
					exact++;
					EXPECT_NEAR( one.t, ref.t, 1e-4f * std::fmax( 1.0f, ref.t ) ) << what;
					EXPECT_EQ( one.voxel, ref.voxel ) << what;
					if (ref.edge) continue;
					EXPECT_EQ( one.N.x, ref.n.x ) << what;
					EXPECT_EQ( one.N.y, ref.n.y ) << what;
					EXPECT_EQ( one.N.z, ref.n.z ) << what;
				}
			}
		}
	EXPECT_GT( compared, 2000 );
	EXPECT_GT( exact, compared / 20 );
}

// ---- loaders -----------------------------------------------------------------------------------------------
namespace
{
std::string TempPath( const std::string& name ) { return ::testing::TempDir() + "voxel_test_" + name; }
void WriteGz( const std::string& path, const std::vector<uint8_t>& bytes, size_t keep = ~size_t( 0 ) )
{
	gzFile f = gzopen( path.c_str(), "wb" );
	gzwrite( f, bytes.data(), (unsigned)bytes.size() );
	gzclose( f );
	if (keep != ~size_t( 0 ))
	{
		std::ifstream in( path, std::ios::binary );
		std::vector<char> all( ( std::istreambuf_iterator<char>( in ) ), std::istreambuf_iterator<char>() );
		std::ofstream( path, std::ios::binary ).write( all.data(), (std::streamsize)std::min( keep, all.size() ) );
	}
}
std::vector<uint8_t> BinBytes( uint32_t sx, uint32_t sy, uint32_t sz, int header, const std::vector<uint32_t>& cells )
{
	std::vector<uint8_t> b( header, 0 );
	const uint32_t dims[3] = { sx, sy, sz };
	for (int i = 0; i < 3; i++) for (int k = 0; k < 4; k++) b[4 * i + k] = (uint8_t)( dims[i] >> ( 8 * k ) );
	for (uint32_t c : cells) for (int k = 0; k < 4; k++) b.push_back( (uint8_t)( c >> ( 8 * k ) ) );
	return b;
}
} // namespace

TEST( VoxelLoader, TwelveAndSixteenByteHeaders )
{
	std::vector<uint32_t> cells( 3 * 2 * 5 );
	for (size_t i = 0; i < cells.size(); i++) cells[i] = (uint32_t)( i * 7919 + 1 ) & 0x01ffffff;
	for (int header : { 12, 16 })
	{
		const std::string path = TempPath( "h" + std::to_string( header ) + ".bin" );
		WriteGz( path, BinBytes( 3, 2, 5, header, cells ) );
		tbx::VoxelGrid g;
		std::string error;
		ASSERT_TRUE( tbx::LoadVoxelFile( path, g, &error ) ) << error;
		ASSERT_EQ( g.size, 8u );  // 5 -> the next power of two
		// placed centred in x and z, on the floor
		const uint32_t ox = ( 8 - 3 ) / 2, oz = ( 8 - 5 ) / 2;
		size_t filled = 0;
		for (uint32_t c : g.cells) filled += c != 0;
		EXPECT_EQ( filled, cells.size() );
		for (uint32_t z = 0; z < 5; z++) for (uint32_t y = 0; y < 2; y++) for (uint32_t x = 0; x < 3; x++)
			EXPECT_EQ( g.cells[( x + ox ) + y * 8 + ( z + oz ) * 64], cells[x + y * 3 + z * 6] );
	}
}

TEST( VoxelLoader, CorruptAndTruncatedFilesFailWithReasons )
{
	std::vector<uint32_t> cells( 4 * 4 * 4, 0x00ff00 );
	const std::vector<uint8_t> good = BinBytes( 4, 4, 4, 12, cells );
	struct Case { std::string name; std::vector<uint8_t> bytes; size_t keep; const char* reason; };
	std::vector<uint8_t> shortPayload( good.begin(), good.end() - 8 ), badDims = good;
	badDims[0] = 0xff, badDims[1] = 0xff, badDims[2] = 0xff, badDims[3] = 0x7f;
	const Case cases[] = {
		{ "short_payload.bin", shortPayload, ~size_t( 0 ), "matches neither a 12- nor a 16-byte header" },
		{ "bad_dims.bin", badDims, ~size_t( 0 ), "bad grid size" },
		{ "tiny.bin", std::vector<uint8_t>( good.begin(), good.begin() + 6 ), ~size_t( 0 ), "too short" },
		{ "truncated_gzip.bin", good, 30, "truncated" },
	};
	for (const Case& c : cases)
	{
		const std::string path = TempPath( c.name );
		WriteGz( path, c.bytes, c.keep );
		tbx::VoxelGrid g;
		std::string error;
		EXPECT_FALSE( tbx::LoadVoxelFile( path, g, &error ) ) << c.name;
		EXPECT_EQ( g.size, 0u );
		EXPECT_TRUE( g.cells.empty() );
		EXPECT_EQ( error.rfind( path + ": ", 0 ), 0u ) << error;
		EXPECT_NE( error.find( c.reason ), std::string::npos ) << error;
	}
	tbx::VoxelGrid g;
	std::string error;
	EXPECT_FALSE( tbx::LoadVoxelFile( TempPath( "does_not_exist.bin" ), g, &error ) );
	EXPECT_NE( error.find( "cannot open file" ), std::string::npos ) << error;
	// a MagicaVoxel file cut in half
	std::ifstream in( tbx::SharedPath( "voxels/vox/chr_knight.vox" ), std::ios::binary );
	std::vector<char> vox( ( std::istreambuf_iterator<char>( in ) ), std::istreambuf_iterator<char>() );
	ASSERT_GT( vox.size(), 100u );
	const std::string half = TempPath( "half.vox" );
	std::ofstream( half, std::ios::binary ).write( vox.data(), (std::streamsize)vox.size() / 2 );
	EXPECT_FALSE( tbx::LoadVoxelFile( half, g, &error ) );
	EXPECT_EQ( error.rfind( half + ": ", 0 ), 0u ) << error;
	EXPECT_TRUE( g.cells.empty() );
}

TEST( VoxelLoader, SharedWorldsAndVox )
{
	tbx::VoxelGrid g;
	std::string error;
	ASSERT_TRUE( tbx::LoadVoxelFile( tbx::SharedPath( "voxels/viking.bin" ), g, &error ) ) << error;
	ASSERT_EQ( g.size, 128u );
	size_t water = 0;
	for (uint32_t y = 19; y <= 23; y++) for (uint32_t z = 0; z < 128; z++) for (uint32_t x = 0; x < 128; x++)
		water += g.cells[x + y * 128 + z * 128 * 128] >> 24 == MIRROR;
	EXPECT_GT( water, 1000u );  // the water is material 1
	ASSERT_TRUE( tbx::LoadVoxelFile( tbx::SharedPath( "voxels/corvette.bin" ), g, &error ) ) << error;  // 237 x 50 x 38, 12-byte header
	EXPECT_EQ( g.size, 256u );
	for (const char* vox : { "voxels/vox/chr_knight.vox", "voxels/vox/cars.vox", "voxels/vox/cat_v150.vox" })
	{
		ASSERT_TRUE( tbx::LoadVoxelFile( tbx::SharedPath( vox ), g, &error ) ) << error;
		size_t filled = 0;
		for (uint32_t c : g.cells) filled += c != 0;
		EXPECT_GT( filled, 100u ) << vox;
		// y is up: the lowest layer holds voxels (the models stand on the floor)
		size_t bottom = 0;
		for (uint32_t i = 0; i < g.size * g.size; i++) bottom += g.cells[i % g.size + ( i / g.size ) * g.size * g.size] != 0;
		EXPECT_GT( bottom, 0u ) << vox;
	}
}

// ---- sampling ---------------------------------------------------------------------------------------------
TEST( VoxelSampling, FresnelWeightsAndTotalInternalReflection )
{
	Rng rng( 11 );
	for (int i = 0; i < 20000; i++)
	{
		const float3 n = RandomUnit( rng );
		float3 d = RandomUnit( rng );
		if (tinybvh_dot( d, n ) > 0) d = d * -1.0f;
		const float n1 = 1 + rng.Float(), n2 = 1 + rng.Float();
		float3 refr( 0 );
		const float R = Fresnel( d, n, n1, n2, refr );
		ASSERT_GE( R, 0.0f );
		ASSERT_LE( R, 1.0f );
		const float cosi = -tinybvh_dot( d, n ), sini = std::sqrt( std::fmax( 0.0f, 1 - cosi * cosi ) );
		if (n1 * sini > n2 * 1.0001f) { EXPECT_EQ( R, 1.0f ); continue; }  // total internal reflection
		if (n1 * sini > n2 * 0.9999f) continue;
		// Snell: n1 sin(i) = n2 sin(t), and the refracted ray goes through the surface
		const float cost = -tinybvh_dot( refr, n ), sint = std::sqrt( std::fmax( 0.0f, 1 - cost * cost ) );
		EXPECT_NEAR( n1 * sini, n2 * sint, 2e-3f );
		EXPECT_GT( cost, 0 );
	}
	float3 r( 0 );
	EXPECT_EQ( Fresnel( tinybvh_normalize( float3( 1, -0.2f, 0 ) ), float3( 0, 1, 0 ), 1.5f, 1.0f, r ), 1.0f );  // grazing from glass
	EXPECT_NEAR( Fresnel( float3( 0, -1, 0 ), float3( 0, 1, 0 ), 1.0f, 1.5f, r ), 0.04f, 1e-4f );             // head-on: r0
}

TEST( VoxelSampling, UniformAndCosineSamplingAgreeOnEnergy )
{
	World w;
	std::string error;
	ASSERT_TRUE( MakeScene( "pillars", 32, w, error ) ) << error;
	Settings s;
	s.mode = Mode::PT, s.width = 48, s.height = 30, s.spp = 64, s.noise = Noise::WHITE, s.maxDepth = 8;
	const std::vector<float3> cosine = Render( w, "pillars", s, 1 );
	s.cosineSampling = false, s.seed = 2;
	const std::vector<float3> uniform = Render( w, "pillars", s, 1 );
	const double a = Mean( cosine ), b = Mean( uniform );
	// per-pixel estimates of 64 samples; the mean over 1440 pixels has a relative error well under 1%
	std::printf( "mean image energy: cosine %.4f, uniform %.4f\n", a, b );
	EXPECT_GT( a, 0.1 );
	EXPECT_NEAR( a, b, 0.02 * a ) << "cosine " << a << " uniform " << b;
}

TEST( VoxelSampling, WhiteFurnaceConvergesToOne )
{
	World w;
	std::string error;
	// white floor and pillars (albedo exactly 1) under a white sky: paths bounce between them, and
	// Russian roulette must keep the estimate at 1
	ASSERT_TRUE( MakeScene( "pillars", 32, w, error ) ) << error;
	Lighting furnace = DefaultLighting( "furnace" );
	Settings s;
	s.mode = Mode::PT, s.width = 40, s.height = 25, s.spp = 64, s.noise = Noise::WHITE, s.maxDepth = 1000;
	const std::vector<float3> img = Render( w, "pillars", s, 1, nullptr, &furnace );
	std::printf( "white furnace mean: %.5f\n", Mean( img ) );
	EXPECT_NEAR( Mean( img ), 1.0, 0.01 );
	for (const float3& c : img) ASSERT_TRUE( std::isfinite( c.x ) && c.x >= 0 );
}

TEST( VoxelSampling, HdrSkyDomeAndEmissiveVoxels )
{
	// a constant 0.5 sky dome from an EXR file lights the white furnace to 0.5
	const std::string sky = TempPath( "sky.exr" );
	std::string error;
	ASSERT_TRUE( SaveImage( sky, 16, 8, std::vector<float3>( 16 * 8, float3( 0.5f ) ), false, error ) ) << error;
	World w;
	ASSERT_TRUE( MakeScene( "pillars", 32, w, error ) ) << error;
	Lighting l = DefaultLighting( "furnace" );
	ASSERT_TRUE( tbx::LoadImage( sky, l.hdr, &error ) ) << error;
	Settings s;
	s.mode = Mode::PT, s.width = 40, s.height = 25, s.spp = 16, s.noise = Noise::WHITE, s.maxDepth = 1000;
	EXPECT_NEAR( Mean( Render( w, "pillars", s, 1, nullptr, &l ) ), 0.5, 0.01 );
	// a wall of emissive voxels seen head-on radiates its colour times the emissive scale
	World e;
	e.size = 8, e.cells.assign( 512, 0 );
	for (int y = 0; y < 8; y++) for (int x = 0; x < 8; x++) e.cells[x + y * 8 + 7 * 64] = Cell( 0x408000, EMISSIVE );
	e.Update();
	Renderer r( e, l, s, nullptr );
	Sampler sm( Noise::WHITE, nullptr, 1, 0, 0, 0, 1 );
	uint64_t rays = 0;
	const float3 c = r.PathTrace( Ray( float3( 0.5f, 0.5f, -1 ), float3( 0, 0, 1 ) ), sm, rays );
	EXPECT_NEAR( c.x, 0x40 / 255.0f * s.emissiveScale, 1e-5f );
	EXPECT_NEAR( c.y, 0x80 / 255.0f * s.emissiveScale, 1e-5f );
	EXPECT_EQ( c.z, 0.0f );
}

TEST( VoxelSampling, BlueNoiseAndStratificationBeatWhiteNoise )
{
	World w;
	std::string error;
	ASSERT_TRUE( MakeScene( "pillars", 64, w, error ) ) << error;
	BlueNoise blue;
	ASSERT_TRUE( blue.Load( tbx::SharedPath( "voxels/LDR_RG01_0.png" ), error ) ) << error;
	Settings s;
	s.mode = Mode::STOCHASTIC, s.width = 64, s.height = 40, s.spp = 512, s.noise = Noise::WHITE, s.seed = 99;
	Lighting l = DefaultLighting( "pillars" );
	l.points.clear();  // the area light alone: soft shadows are where the noise shows
	const std::vector<float3> ref = Render( w, "pillars", s, 1, nullptr, &l );
	s.spp = 4;
	double rmse[3];
	for (int k = 0; k < 3; k++)
	{
		// averaged over seeds: one seed's RMSE is itself noisy
		rmse[k] = 0;
		for (uint32_t seed = 1; seed <= 4; seed++)
		{
			s.noise = (Noise)k, s.seed = seed;
			rmse[k] += Rmse( Render( w, "pillars", s, 1, &blue, &l ), ref ) / 4;
		}
	}
	std::printf( "RMSE at 4 spp: white %.4f, stratified %.4f, blue %.4f\n", rmse[0], rmse[1], rmse[2] );
	EXPECT_LT( rmse[(int)Noise::STRATIFIED], rmse[(int)Noise::WHITE] ) << "white " << rmse[0] << " stratified " << rmse[1];
	EXPECT_LT( rmse[(int)Noise::BLUE], rmse[(int)Noise::WHITE] ) << "white " << rmse[0] << " blue " << rmse[2];
}

// ---- reprojection ------------------------------------------------------------------------------------------
TEST( VoxelReprojection, StaticCameraReturnsTheSamePixel )
{
	CameraKey k;
	const int w = 64, h = 40;
	const tbx::Camera cam = MakeCamera( k, (float)w / h );
	const Frustum f = Frustum::Of( cam );
	const tbx::Camera::Basis b = cam.MakeBasis();
	for (int y = 0; y < h; y += 3) for (int x = 0; x < w; x += 3)
	{
		const float3 P = cam.eye + tbx::Camera::PixelDirection( b, x, y, w, h ) * ( 0.3f + 0.01f * ( x + y ) );
		float px, py;
		ASSERT_TRUE( f.Project( P, w, h, px, py ) );
		EXPECT_NEAR( px, x + 0.5f, 2e-3f );
		EXPECT_NEAR( py, y + 0.5f, 2e-3f );
	}
}

TEST( VoxelReprojection, MovingCameraMatchesAnalyticProjection )
{
	std::vector<CameraKey> path;
	ASSERT_TRUE( ParseCameraPath( "1.4,0.9,1.6,0.5,0.3,0.5,50;0.2,0.7,1.8,0.5,0.4,0.5,40", path ) );
	const int w = 80, h = 50;
	Rng rng( 5 );
	for (int step = 0; step <= 4; step++)
	{
		const tbx::Camera cam = MakeCamera( CameraAt( path, step / 4.0f ), (float)w / h );
		const Frustum f = Frustum::Of( cam );
		// analytic pinhole projection through the camera basis
		const tbx::Camera::Basis b = cam.MakeBasis();
		const float3 right = tinybvh_normalize( b.right ), down = tinybvh_normalize( b.down );
		const float tanH = tinybvh_length( b.right ), tanV = tinybvh_length( b.down );
		for (int i = 0; i < 200; i++)
		{
			const float3 P( rng.Float(), rng.Float(), rng.Float() );
			const float3 d = P - cam.eye;
			const float z = tinybvh_dot( d, b.forward );
			if (z <= 0.05f) continue;
			const float ax = ( tinybvh_dot( d, right ) / ( z * tanH ) + 1 ) * 0.5f * w, ay = ( tinybvh_dot( d, down ) / ( z * tanV ) + 1 ) * 0.5f * h;
			float px, py;
			ASSERT_TRUE( f.Project( P, w, h, px, py ) );
			EXPECT_NEAR( px, ax, 2e-3f * w );
			EXPECT_NEAR( py, ay, 2e-3f * h );
		}
	}
}

TEST( VoxelReprojection, StaticCameraConvergesLikeAccumulation )
{
	World w;
	std::string error;
	ASSERT_TRUE( MakeScene( "room", 32, w, error ) ) << error;
	Settings s;
	s.mode = Mode::REPROJECT, s.width = 48, s.height = 30, s.noise = Noise::WHITE, s.colourClamp = false, s.sharpen = 0;
	s.maxHistoryWeight = 1.0f, s.adaptiveSamples = 0;
	const std::vector<float3> reprojected = Render( w, "room", s, 16 );
	s.mode = Mode::STOCHASTIC;
	const std::vector<float3> accumulated = Render( w, "room", s, 16 );
	// a static camera reprojects every pixel onto itself: the running average is the plain average
	EXPECT_LT( Rmse( reprojected, accumulated ), 0.02 );
}

// ---- determinism -------------------------------------------------------------------------------------------
TEST( VoxelRenderer, SameSeedSameImageWithOneAndTwoThreads )
{
	World w;
	std::string error;
	ASSERT_TRUE( MakeScene( "room", 64, w, error ) ) << error;
	BlueNoise blue;
	ASSERT_TRUE( blue.Load( tbx::SharedPath( "voxels/LDR_RG01_0.png" ), error ) ) << error;
	for (Mode mode : { Mode::WHITTED, Mode::STOCHASTIC, Mode::REPROJECT, Mode::PT })
	{
		Settings s;
		s.mode = mode, s.width = 50, s.height = 34, s.spp = 2, s.threads = 1;
		const std::vector<float3> one = Render( w, "room", s, 2, &blue );
		s.threads = 2;
		const std::vector<float3> two = Render( w, "room", s, 2, &blue );
		ASSERT_EQ( one.size(), two.size() );
		EXPECT_EQ( std::memcmp( one.data(), two.data(), one.size() * sizeof( float3 ) ), 0 ) << ModeName( mode );
		s.seed = 77;
		const std::vector<float3> other = Render( w, "room", s, 2, &blue );
		if (mode != Mode::WHITTED)
		{
			EXPECT_NE( std::memcmp( one.data(), other.data(), one.size() * sizeof( float3 ) ), 0 ) << ModeName( mode );
		}
	}
}
