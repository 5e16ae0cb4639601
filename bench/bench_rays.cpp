// bench_rays.cpp - the scenes and the rays of tinybvh_bench, generated deterministically so every
// system traces exactly the same rays (and anyone can replay them from a file):
// - scenes: OBJ files, or voxel worlds meshed into two triangles per exposed voxel face;
// - views: one outside looking at the centre, two inside (free space surrounded by geometry) or, for
//   objects without an inside, two close-ups;
// - per view: primary rays (scan-line order and 16 x 16 blocks of 4 x 4-pixel tiles, the order of
//   BVH::Intersect256Rays), shadow rays from the primary hits to a point light (tmax = distance),
//   diffuse rays (cosine-weighted about the normal, offset from the hit);
// - the representative ray set (RRS) of ../shared/seeds/bvh-quality-beyond-sbvh.txt.
#include "bench.h"
#include "camera.h"
#include "parallel.h"
#include "voxelfile.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>

namespace bench
{

using tinybvh::tinybvh_cross;
using tinybvh::tinybvh_dot;
using tinybvh::tinybvh_length;
using tinybvh::tinybvh_normalize;

const char* const kRayKindName[RAY_KINDS] = { "primary", "tiled", "shadow", "diffuse" };

std::vector<std::string> SplitList( const std::string& s )
{
	std::vector<std::string> out;
	size_t a = 0;
	while (a <= s.size())
	{
		const size_t b = std::min( s.find( ',', a ), s.size() );
		if (b > a) out.push_back( s.substr( a, b - a ) );
		a = b + 1;
	}
	return out;
}

// ==== scenes ========================================================================================

namespace
{

bool EndsWith( const std::string& s, const char* suffix )
{
	const size_t n = std::strlen( suffix );
	return s.size() >= n && s.compare( s.size() - n, n, suffix ) == 0;
}

std::string BaseName( const std::string& path )
{
	std::string s = path.substr( path.find_last_of( '/' ) == std::string::npos ? 0 : path.find_last_of( '/' ) + 1 );
	const size_t dot = s.find_last_of( '.' );
	return dot == std::string::npos ? s : s.substr( 0, dot );
}

} // namespace

uint32_t MeshVoxels( const std::vector<uint32_t>& cells, uint32_t size, tbx::Mesh& out, uint32_t subdiv )
{
	subdiv = std::max( 1u, subdiv );
	const float K = (float)subdiv;
	out = tbx::Mesh();
	const size_t N = size;
	auto filled = [&]( int64_t x, int64_t y, int64_t z )
	{
		if (x < 0 || y < 0 || z < 0 || x >= (int64_t)N || y >= (int64_t)N || z >= (int64_t)N) return false;
		return cells[x + y * N + z * N * N] != 0;
	};
	for (size_t z = 0; z < N; z++) for (size_t y = 0; y < N; y++) for (size_t x = 0; x < N; x++)
	{
		if (!cells[x + y * N + z * N * N]) continue;
		const int64_t c[3] = { (int64_t)x, (int64_t)y, (int64_t)z };
		for (int face = 0; face < 6; face++)
		{
			const int a = face >> 1, u = ( a + 1 ) % 3, v = ( a + 2 ) % 3;
			const int s = face & 1 ? 1 : -1;
			int64_t n[3] = { c[0], c[1], c[2] };
			n[a] += s;
			if (filled( n[0], n[1], n[2] )) continue;
			// corners p0 .. p3 of each (sub)face; (p1 - p0) x (p3 - p0) = e_u x e_v = +e_a
			float base[3] = { c[0] * K, c[1] * K, c[2] * K };
			if (s > 0) base[a] += K;
			for (uint32_t j = 0; j < subdiv; j++) for (uint32_t i = 0; i < subdiv; i++)
			{
				bvhvec4 p[4];
				for (int k = 0; k < 4; k++)
				{
					float q[3] = { base[0], base[1], base[2] };
					q[u] += (float)i + ( k == 1 || k == 2 ), q[v] += (float)j + ( k == 2 || k == 3 );
					p[k] = bvhvec4( q[0], q[1], q[2], 0 );
				}
				const uint32_t first = (uint32_t)out.positions.size();
				for (int k = 0; k < 4; k++) out.positions.push_back( p[k] );
				static const int kPos[6] = { 0, 1, 2, 0, 2, 3 }, kNeg[6] = { 0, 2, 1, 0, 3, 2 };  // outward winding
				const int* order = s > 0 ? kPos : kNeg;
				for (int k = 0; k < 6; k++) out.indices.push_back( first + order[k] ), out.tris.push_back( p[order[k]] );
			}
		}
	}
	out.triCount = (uint32_t)( out.indices.size() / 3 );
	for (const bvhvec4& p : out.positions)
		out.bmin = tinybvh::tinybvh_min( out.bmin, bvhvec3( p ) ), out.bmax = tinybvh::tinybvh_max( out.bmax, bvhvec3( p ) );
	return out.triCount;
}

bool LoadScene( const std::string& spec, Scene& out, std::string* error )
{
	out = Scene();
	const bool voxelName = spec.compare( 0, 6, "voxel:" ) == 0;
	const bool voxelFile = voxelName || EndsWith( spec, ".bin" ) || EndsWith( spec, ".vox" );
	std::string path;
	uint32_t subdiv = 1;
	if (voxelName)
	{
		std::string name = spec.substr( 6 );
		const size_t colon = name.find( ':' );
		if (colon != std::string::npos)
		{
			subdiv = (uint32_t)std::strtoul( name.c_str() + colon + 1, nullptr, 10 );
			name.resize( colon );
			if (subdiv < 1 || subdiv > 8) { *error = spec + ": the subdivision after ':' must be 1..8"; return false; }
		}
		path = tbx::SharedPath( "voxels/" + name + ".bin" );
	}
	else if (spec.find( '/' ) != std::string::npos || EndsWith( spec, ".obj" ) || voxelFile) path = spec;
	else path = tbx::SharedPath( "scenes/" + spec + ".obj" );
	out.source = path;
	if (voxelFile)
	{
		tbx::VoxelGrid grid;
		if (!tbx::LoadVoxelFile( path, grid, error )) return false;
		if (MeshVoxels( grid.cells, grid.size, out.mesh, subdiv ) == 0) { *error = path + ": no filled voxels"; return false; }
		out.mesh.path = path;
		out.label = BaseName( path ) + "_voxels" + ( subdiv > 1 ? "_x" + std::to_string( subdiv ) : std::string() );
	}
	else
	{
		if (!tbx::LoadOBJ( path, out.mesh, error )) return false;
		out.label = BaseName( path );
		// The loader fills the indexed form when the file has shared vertices; make sure both exist.
		if (out.mesh.indices.size() != 3 * (size_t)out.mesh.triCount)
		{
			out.mesh.positions = out.mesh.tris, out.mesh.indices.clear();
			for (uint32_t i = 0; i < 3 * out.mesh.triCount; i++) out.mesh.indices.push_back( i );
		}
	}
	out.extent = tinybvh_length( out.mesh.bmax - out.mesh.bmin );
	return true;
}

// ==== rays ==========================================================================================

namespace
{

// A small counter-based generator: the same numbers for a given (stream, index) on every machine.
struct Rng
{
	uint64_t state;
	explicit Rng( uint64_t seed ) : state( seed * 0x9E3779B97F4A7C15ull + 0x632BE59BD9B4E019ull ) { Next(); }
	uint32_t Next()
	{
		state = state * 6364136223846793005ull + 1442695040888963407ull;  // PCG32 (O'Neill 2014)
		const uint32_t x = (uint32_t)( ( ( state >> 18 ) ^ state ) >> 27 ), r = (uint32_t)( state >> 59 );
		return ( x >> r ) | ( x << ( ( 32 - r ) & 31 ) );
	}
	float Float() { return ( Next() >> 8 ) * ( 1.0f / 16777216.0f ); }  // [0, 1)
};

bvhvec3 UniformSphere( Rng& rng )
{
	const float z = 1 - 2 * rng.Float(), phi = 6.2831853f * rng.Float(), r = std::sqrt( std::max( 0.0f, 1 - z * z ) );
	return bvhvec3( r * std::cos( phi ), r * std::sin( phi ), z );
}

void Basis( const bvhvec3& n, bvhvec3& t, bvhvec3& b )
{
	t = tinybvh_normalize( tinybvh_cross( std::fabs( n.x ) > 0.9f ? bvhvec3( 0, 1, 0 ) : bvhvec3( 1, 0, 0 ), n ) );
	b = tinybvh_cross( n, t );
}

bvhvec3 CosineHemisphere( const bvhvec3& n, Rng& rng )
{
	const float r1 = rng.Float(), r2 = rng.Float(), r = std::sqrt( r1 ), phi = 6.2831853f * r2;
	bvhvec3 t, b;
	Basis( n, t, b );
	return tinybvh_normalize( t * ( r * std::cos( phi ) ) + b * ( r * std::sin( phi ) ) + n * std::sqrt( std::max( 0.0f, 1 - r1 ) ) );
}

bvhvec3 UniformHemisphere( const bvhvec3& n, Rng& rng )
{
	bvhvec3 d = UniformSphere( rng );
	return tinybvh_dot( d, n ) < 0 ? d * -1.0f : d;
}

struct Hit { float t = 1e30f; uint32_t prim = 0; };

Hit Trace( const tinybvh::BVH& bvh, const bvhvec3& O, const bvhvec3& D, float tmax = 1e30f )
{
	tinybvh::Ray r( O, D, tmax );
	bvh.Intersect( r );
	Hit h;
	if (r.hit.t < tmax) h.t = r.hit.t, h.prim = r.hit.prim;
	return h;
}

// Geometric normal of prim, turned to face against D.
bvhvec3 FacingNormal( const tbx::Mesh& mesh, uint32_t prim, const bvhvec3& D )
{
	const bvhvec4* v = &mesh.tris[3 * (size_t)prim];
	bvhvec3 n = tinybvh_cross( bvhvec3( v[1] ) - bvhvec3( v[0] ), bvhvec3( v[2] ) - bvhvec3( v[0] ) );
	const float len = tinybvh_length( n );
	if (!( len > 0 )) return D * -1.0f;
	n = n * ( 1 / len );
	return tinybvh_dot( n, D ) > 0 ? n * -1.0f : n;
}

// What a point of the 8x8x8 probe grid sees.
struct Probe
{
	bvhvec3 p;
	float enclosure = 0;     // fraction of 26 directions that hit geometry
	float meanDist = 0, minDist = 1e30f;
	bool solid = false;      // inside a closed object (odd crossing count on most test rays)
	bvhvec3 lookDir;         // the near-horizontal direction with the most free space
};

Probe ProbePoint( const tinybvh::BVH& bvh, const bvhvec3& p, float L )
{
	Probe pr;
	pr.p = p;
	int hits = 0;
	float sum = 0, bestFree = -1;
	for (int dz = -1; dz <= 1; dz++) for (int dy = -1; dy <= 1; dy++) for (int dx = -1; dx <= 1; dx++)
	{
		if (!dx && !dy && !dz) continue;
		const bvhvec3 d = tinybvh_normalize( bvhvec3( (float)dx, (float)dy, (float)dz ) );
		const Hit h = Trace( bvh, p, d );
		const float free = h.t < 1e30f ? h.t : 4 * L;
		if (h.t < 1e30f) hits++, sum += h.t, pr.minDist = std::min( pr.minDist, h.t );
		if (std::fabs( d.y ) < 0.5f && free > bestFree) bestFree = free, pr.lookDir = d;
	}
	pr.enclosure = hits / 26.0f;
	pr.meanDist = hits ? sum / hits : 0;
	// parity along three skew directions (axis-aligned ones would graze voxel faces)
	const bvhvec3 dirs[3] = { tinybvh_normalize( bvhvec3( 0.71f, 0.13f, 0.29f ) ), tinybvh_normalize( bvhvec3( -0.23f, 0.81f, 0.37f ) ),
		tinybvh_normalize( bvhvec3( 0.31f, -0.27f, -0.89f ) ) };
	int odd = 0;
	for (const bvhvec3& d : dirs)
	{
		bvhvec3 o = p;
		int crossings = 0;
		for (int k = 0; k < 64; k++)
		{
			const Hit h = Trace( bvh, o, d );
			if (h.t >= 1e30f) break;
			crossings++;
			o = o + d * ( h.t + 1e-4f * L );
		}
		odd += crossings & 1;
	}
	pr.solid = odd >= 2;
	return pr;
}

} // namespace

void MakeRays( const Scene& scene, const tinybvh::BVH& ref, uint32_t width, uint32_t height, uint32_t rrsCount, SceneRays& out )
{
	out = SceneRays();
	out.width = width, out.height = height, out.triCount = scene.mesh.triCount;
	const tbx::Mesh& mesh = scene.mesh;
	const float L = scene.extent;
	const bvhvec3 ext = mesh.bmax - mesh.bmin, centre = ( mesh.bmin + mesh.bmax ) * 0.5f;
	const float eps = 1e-4f * L, aspect = (float)width / height;
	const unsigned threads = tbx::ThreadCount();

	// ---- probe grid: free space inside the scene
	std::vector<Probe> probes( 512 );
	tbx::ParallelFor( 512, threads, [&]( uint32_t i, unsigned )
	{
		const bvhvec3 f( ( ( i & 7 ) + 0.5f ) / 8, ( ( ( i >> 3 ) & 7 ) + 0.5f ) / 8, ( ( i >> 6 ) + 0.5f ) / 8 );
		probes[i] = ProbePoint( ref, mesh.bmin + bvhvec3( ext.x * f.x, ext.y * f.y, ext.z * f.z ), L );
	} );
	if (std::getenv( "TBX_BENCH_PROBES" ))
		for (const Probe& p : probes)
			std::fprintf( stderr, "probe %8.3f %8.3f %8.3f enclosure %.2f mean %.3g min %.3g solid %d\n", p.p.x, p.p.y, p.p.z,
				p.enclosure, p.meanDist, p.minDist, (int)p.solid );
	// inside: mostly surrounded by geometry, not in a solid, not touching anything; best first: enclosed
	// and roomy (enclosure x mean free distance). The scene counts as an interior (RRS spawners on the
	// grid) when most free probes are enclosed like that.
	std::vector<uint32_t> inside;
	uint32_t freeProbes = 0;
	for (uint32_t i = 0; i < 512; i++)
	{
		freeProbes += !probes[i].solid;
		if (!probes[i].solid && probes[i].enclosure >= 0.6f && probes[i].minDist >= 0.002f * L) inside.push_back( i );
	}
	auto score = [&]( uint32_t i ) { return probes[i].enclosure * probes[i].meanDist; };
	std::stable_sort( inside.begin(), inside.end(), [&]( uint32_t a, uint32_t b ) { return score( a ) > score( b ); } );
	out.interior = inside.size() >= 2 && 2 * inside.size() >= freeProbes;

	// ---- views
	const bvhvec3 up( 0, 1, 0 ), lightAbove = centre + bvhvec3( 0.3f, 1.0f, 0.2f ) * L;
	{
		tbx::Camera cam = tbx::FrameBounds( mesh.bmin, mesh.bmax, aspect, 45.0f, bvhvec3( 0.6f, 0.5f, 1.0f ), 0.05f );
		out.views.push_back( { "outside", cam.eye, centre, up, 45.0f, lightAbove } );
	}
	if (inside.size() >= 2)
	{
		std::vector<uint32_t> pick = { inside[0] };
		for (uint32_t c : inside)
			if (pick.size() < 2 && tinybvh_length( probes[c].p - probes[pick[0]].p ) >= 0.25f * L) pick.push_back( c );
		if (pick.size() < 2) pick.push_back( inside[1] );
		for (size_t k = 0; k < 2; k++)
		{
			const Probe& pr = probes[pick[k]];
			// the light: above and beside the eye, halfway to whatever is there
			const bvhvec3 ld = tinybvh_normalize( bvhvec3( 0.3f, 1.0f, 0.2f ) );
			const Hit h = Trace( ref, pr.p, ld );
			const float d = std::min( 0.25f * L, 0.5f * std::min( h.t, 4 * L ) );
			out.views.push_back( { "inside" + std::to_string( k + 1 ), pr.p, pr.p + pr.lookDir, up, 70.0f, pr.p + ld * d } );
		}
	}
	else
	{
		const bvhvec3 from[2] = { bvhvec3( -0.8f, 0.3f, 0.6f ), bvhvec3( 0.3f, 0.7f, -0.9f ) };
		for (int k = 0; k < 2; k++)
		{
			tbx::Camera cam = tbx::FrameBounds( mesh.bmin, mesh.bmax, aspect, 45.0f, from[k], 0.05f );
			const bvhvec3 eye = cam.target + ( cam.eye - cam.target ) * 0.45f;  // a close-up
			out.views.push_back( { "near" + std::to_string( k + 1 ), eye, cam.target, up, 45.0f, lightAbove } );
		}
	}

	// ---- per view: primary (scan line, tiled), shadow, diffuse
	for (uint32_t vi = 0; vi < (uint32_t)out.views.size(); vi++)
	{
		const View& v = out.views[vi];
		tbx::Camera cam;
		cam.eye = v.eye, cam.target = v.target, cam.up = v.up, cam.fovY = v.fovDeg, cam.aspect = aspect;
		const tbx::Camera::Basis basis = cam.MakeBasis();
		RaySet primary, tiled, shadow, diffuse;
		primary.kind = RAYS_PRIMARY, tiled.kind = RAYS_TILED, shadow.kind = RAYS_SHADOW, diffuse.kind = RAYS_DIFFUSE;
		primary.view = tiled.view = shadow.view = diffuse.view = vi;
		primary.rays.resize( (size_t)width * height );
		for (uint32_t y = 0; y < height; y++) for (uint32_t x = 0; x < width; x++)
			primary.rays[(size_t)y * width + x] = { v.eye, 1e30f, tbx::Camera::PixelDirection( basis, x, y, width, height ), 0 };
		// tiled: 16 x 16 blocks, inside a block 4 x 4 tiles of 4 x 4 pixels (Intersect256Rays order)
		for (uint32_t by = 0; by < height / 16; by++) for (uint32_t bx = 0; bx < width / 16; bx++)
			for (uint32_t i = 0; i < 256; i++)
			{
				const uint32_t px = bx * 16 + ( ( i >> 4 ) & 3 ) * 4 + ( i & 3 ), py = by * 16 + ( i >> 6 ) * 4 + ( ( i >> 2 ) & 3 );
				tiled.rays.push_back( primary.rays[(size_t)py * width + px] );
			}
		std::vector<Hit> hits( primary.rays.size() );
		tbx::ParallelFor( height, threads, [&]( uint32_t y, unsigned )
		{
			for (uint32_t x = 0; x < width; x++)
			{
				const RaySpec& r = primary.rays[(size_t)y * width + x];
				hits[(size_t)y * width + x] = Trace( ref, r.O, r.D );
			}
		} );
		for (size_t i = 0; i < hits.size(); i++)
		{
			if (hits[i].t >= 1e30f) continue;
			const RaySpec& r = primary.rays[i];
			const bvhvec3 n = FacingNormal( mesh, hits[i].prim, r.D ), O = r.O + r.D * hits[i].t + n * eps;
			const bvhvec3 toLight = v.light - O;
			const float dist = tinybvh_length( toLight );
			if (dist > eps) shadow.rays.push_back( { O, dist, toLight * ( 1 / dist ), 0 } );
			Rng rng( ( (uint64_t)vi << 32 ) + i );
			diffuse.rays.push_back( { O, 1e30f, CosineHemisphere( n, rng ), 0 } );
		}
		out.sets.push_back( std::move( primary ) ), out.sets.push_back( std::move( tiled ) );
		out.sets.push_back( std::move( shadow ) ), out.sets.push_back( std::move( diffuse ) );
	}

	// ---- representative ray set: paths from spawners (a grid inside, or a sphere around the scene),
	// segments sorted into four equal buckets: primary (empty space to surface), short secondary
	// (surface to surface, at most 5% of the largest scene dimension), long secondary, sky (surface to
	// nothing). Paths run in parallel batches, each from its own seed, merged in order: the same set
	// for every thread count.
	if (rrsCount == 0) return;
	std::vector<bvhvec3> spawners;
	for (const Probe& p : probes) if (!p.solid && p.minDist >= 0.005f * L) spawners.push_back( p.p );
	const bool grid = out.interior && !spawners.empty();
	const float maxDim = std::max( { ext.x, ext.y, ext.z } ), shortLen = 0.05f * maxDim, radius = 0.55f * L;
	const uint32_t cap = ( rrsCount + 3 ) / 4;
	std::vector<RaySpec> bucket[4];
	const uint32_t batch = 16384, maxPaths = std::max( 4 * rrsCount, 65536u );
	struct Segment { RaySpec ray; uint8_t kind; };
	for (uint32_t first = 0; first < maxPaths; first += batch)
	{
		if (bucket[0].size() >= cap && bucket[1].size() >= cap && bucket[2].size() >= cap && bucket[3].size() >= cap) break;
		std::vector<std::vector<Segment>> seg( batch );
		tbx::ParallelFor( batch, threads, [&]( uint32_t k, unsigned )
		{
			const uint32_t path = first + k;
			Rng rng( 0xA5A5A5A500000000ull + path );
			bvhvec3 O, D;
			if (grid) O = spawners[path % spawners.size()], D = UniformSphere( rng );
			else
			{
				O = centre + UniformSphere( rng ) * radius;
				const bvhvec3 aim = mesh.bmin + bvhvec3( ext.x * rng.Float(), ext.y * rng.Float(), ext.z * rng.Float() );
				D = tinybvh_normalize( aim - O );
			}
			Hit h = Trace( ref, O, D );
			if (h.t >= 1e30f) return;  // never touched the scene: in no bucket
			seg[k].push_back( { { O, 1e30f, D, 0 }, 0 } );
			for (int bounce = 0; bounce < 10; bounce++)
			{
				const bvhvec3 n = FacingNormal( mesh, h.prim, D );
				O = O + D * h.t + n * eps, D = UniformHemisphere( n, rng );
				h = Trace( ref, O, D );
				if (h.t >= 1e30f) { seg[k].push_back( { { O, 1e30f, D, 0 }, 3 } ); return; }
				seg[k].push_back( { { O, 1e30f, D, 0 }, (uint8_t)( h.t <= shortLen ? 1 : 2 ) } );
			}
		} );
		for (const std::vector<Segment>& s : seg)
			for (const Segment& x : s) if (bucket[x.kind].size() < cap) bucket[x.kind].push_back( x.ray );
	}
	for (int b = 0; b < 4; b++)
	{
		out.rrsBucket[b] = (uint32_t)bucket[b].size();
		out.rrs.insert( out.rrs.end(), bucket[b].begin(), bucket[b].end() );
	}
}

// ==== ray files =====================================================================================
// Little-endian binary: "TBXRAYS1", width, height, triCount, interior, views (name, eye, target, up,
// fov, light), sets (kind, view, count, rays), RRS (4 bucket sizes, rays). RaySpec is 32 bytes.

namespace
{

struct Writer
{
	std::FILE* f;
	bool ok = true;
	void Bytes( const void* p, size_t n ) { ok = ok && std::fwrite( p, 1, n, f ) == n; }
	void U32( uint32_t v ) { Bytes( &v, 4 ); }
	void Vec( const bvhvec3& v ) { Bytes( &v, sizeof( v ) ); }
};

struct Reader
{
	std::FILE* f;
	bool ok = true;
	void Bytes( void* p, size_t n ) { ok = ok && std::fread( p, 1, n, f ) == n; }
	uint32_t U32() { uint32_t v = 0; Bytes( &v, 4 ); return v; }
	bvhvec3 Vec() { bvhvec3 v( 0 ); Bytes( &v, sizeof( v ) ); return v; }
};

static_assert( sizeof( RaySpec ) == 32, "RaySpec is written as 32 raw bytes" );

} // namespace

bool SaveRays( const std::string& path, const SceneRays& r, std::string* error )
{
	Writer w{ std::fopen( path.c_str(), "wb" ) };
	if (!w.f) { *error = path + ": cannot open for writing"; return false; }
	w.Bytes( "TBXRAYS1", 8 );
	w.U32( r.width ), w.U32( r.height ), w.U32( r.triCount ), w.U32( r.interior ), w.U32( (uint32_t)r.views.size() );
	for (const View& v : r.views)
	{
		w.U32( (uint32_t)v.name.size() ), w.Bytes( v.name.data(), v.name.size() );
		w.Vec( v.eye ), w.Vec( v.target ), w.Vec( v.up ), w.Bytes( &v.fovDeg, 4 ), w.Vec( v.light );
	}
	w.U32( (uint32_t)r.sets.size() );
	for (const RaySet& s : r.sets)
	{
		w.U32( s.kind ), w.U32( s.view ), w.U32( (uint32_t)s.rays.size() );
		w.Bytes( s.rays.data(), s.rays.size() * sizeof( RaySpec ) );
	}
	for (int b = 0; b < 4; b++) w.U32( r.rrsBucket[b] );
	w.U32( (uint32_t)r.rrs.size() ), w.Bytes( r.rrs.data(), r.rrs.size() * sizeof( RaySpec ) );
	const bool closed = std::fclose( w.f ) == 0;
	if (!w.ok || !closed) { *error = path + ": write failed"; return false; }
	return true;
}

bool LoadRays( const std::string& path, uint32_t expectTris, SceneRays& r, std::string* error )
{
	r = SceneRays();
	Reader rd{ std::fopen( path.c_str(), "rb" ) };
	if (!rd.f) { *error = path + ": cannot open"; return false; }
	char magic[8] = {};
	rd.Bytes( magic, 8 );
	bool ok = rd.ok && std::memcmp( magic, "TBXRAYS1", 8 ) == 0;
	if (ok)
	{
		r.width = rd.U32(), r.height = rd.U32(), r.triCount = rd.U32(), r.interior = rd.U32() != 0;
		const uint32_t views = rd.U32();
		ok = rd.ok && views < 64;
		for (uint32_t i = 0; ok && i < views; i++)
		{
			View v;
			const uint32_t len = rd.U32();
			if (!rd.ok || len > 256) { ok = false; break; }
			v.name.resize( len ), rd.Bytes( &v.name[0], len );
			v.eye = rd.Vec(), v.target = rd.Vec(), v.up = rd.Vec(), rd.Bytes( &v.fovDeg, 4 ), v.light = rd.Vec();
			r.views.push_back( v );
		}
		const uint32_t sets = ok ? rd.U32() : 0;
		ok = ok && rd.ok && sets < 4096;
		for (uint32_t i = 0; ok && i < sets; i++)
		{
			RaySet s;
			const uint32_t kind = rd.U32();
			s.view = rd.U32();
			const uint32_t n = rd.U32();
			if (!rd.ok || kind >= RAY_KINDS || s.view >= r.views.size() || n > ( 1u << 28 )) { ok = false; break; }
			s.kind = (RayKind)kind;
			s.rays.resize( n ), rd.Bytes( s.rays.data(), n * sizeof( RaySpec ) );
			r.sets.push_back( std::move( s ) );
		}
		for (int b = 0; ok && b < 4; b++) r.rrsBucket[b] = rd.U32();
		const uint32_t n = ok ? rd.U32() : 0;
		ok = ok && rd.ok && n <= ( 1u << 28 );
		if (ok) r.rrs.resize( n ), rd.Bytes( r.rrs.data(), n * sizeof( RaySpec ) );
		ok = ok && rd.ok;
	}
	std::fclose( rd.f );
	if (!ok) { *error = path + ": not a tinybvh_bench ray file, or truncated"; r = SceneRays(); return false; }
	if (r.triCount != expectTris)
	{
		*error = path + ": made for a scene of " + std::to_string( r.triCount ) + " triangles, this one has " + std::to_string( expectTris );
		r = SceneRays();
		return false;
	}
	return true;
}

} // namespace bench
