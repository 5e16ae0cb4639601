// dda.h - ray traversal of the voxel grid with the 3D-DDA of Amanatides & Woo, "A Fast Voxel
// Traversal Algorithm for Ray Tracing" (Eurographics 1987): clip the ray to the unit cube, then step
// from cell to cell along the axis whose next cell boundary is nearest.
#pragma once

#include <cmath>
#include <cstdint>

#include "tiny_bvh.h"
#include "world.h"

namespace voxel
{

using float3 = tinybvh::bvhvec3;
using tinybvh::tinybvh_dot;
using tinybvh::tinybvh_normalize;
using tinybvh::tinybvh_length;
using tinybvh::tinybvh_cross;

/// A ray in world space (the grid spans the unit cube) and what FindNearest found along it.
struct Ray
{
	Ray() = default;
	Ray( const float3& o, const float3& d, float tmax = 1e30f ) : O( o ), D( d ), t( tmax ) {}
	float3 O, D;
	float t = 1e30f;     // in: search up to here; out: distance of the hit (D need not be unit)
	uint32_t voxel = 0;  // the cell value hit; 0: nothing (or, with inside, the ray left the glass into air)
	float3 N{ 0, 0, 0 }; // unit normal of the face crossed, facing the ray (-sign(D) on the stepped axis)
	bool inside = false; // the ray started in a solid cell and stopped where that material ends
	float3 Hit() const { return O + D * t; }
};

namespace detail
{

// A ray clipped to the box of the filled cells (nothing lies beyond it), in grid units: cell k spans
// [k, k + 1), boundary k is crossed at t = (k - og) * rg. The start of every walk, scalar or SIMD.
struct Entry
{
	float og[3], dg[3], rg[3];  // origin, direction and reciprocal direction in grid units
	float sign[3];              // -1 where D < 0, else 1
	int up[3];                  // 1 where D >= 0: the boundary ahead of cell k is k + up
	int cell[3];                // the cell the walk starts in
	float tEntry, tExit;
	int entryAxis, exitAxis;    // the axis of the entry / exit face; 3: the ray starts / ends inside the box
};
// False when the ray misses the box, points away from it, or the box lies beyond tmax. A zero
// direction component never crosses its slabs; a ray with no direction (all components zero) or a
// NaN in its origin or direction is no ray and finds nothing (walking it would not end).
inline bool Enter( const World& w, const float3& O, const float3& D, float tmax, Entry& e )
{
	const int N = (int)w.size;
	if (N == 0 || w.bhi[0] == 0) return false;  // no grid, or nothing filled
	const float sum = O.x + O.y + O.z + D.x + D.y + D.z;
	if (sum != sum || ( D.x == 0 && D.y == 0 && D.z == 0 )) return false;
	const float fN = (float)N, invN = 1.0f / fN;  // exact: N is a power of two
	e.tEntry = 0, e.tExit = tmax, e.entryAxis = 3, e.exitAxis = 3;
	for (int a = 0; a < 3; a++)
	{
		e.sign[a] = D[a] < 0 ? -1.0f : 1.0f, e.up[a] = D[a] < 0 ? 0 : 1;
		const float lo = w.blo[a] / fN, hi = w.bhi[a] / fN;
		float rD = 1e30f;  // D[a] == 0: boundaries ahead of the origin are never reached
		if (D[a] == 0) { if (O[a] < lo || O[a] >= hi) return false; }
		else
		{
			rD = 1.0f / D[a];
			const float t0 = ( ( D[a] > 0 ? lo : hi ) - O[a] ) * rD, t1 = ( ( D[a] > 0 ? hi : lo ) - O[a] ) * rD;
			if (t0 > e.tEntry) e.tEntry = t0, e.entryAxis = a;
			if (t1 < e.tExit) e.tExit = t1, e.exitAxis = a;
		}
		e.og[a] = O[a] * fN, e.dg[a] = D[a] * fN, e.rg[a] = rD * invN;
	}
	if (!( e.tEntry <= e.tExit )) return false;
	// an origin on the far face of the box, moving in, belongs to the cell beyond it: it enters at t = 0
	for (int a = 0; a < 3 && e.entryAxis == 3; a++) if (D[a] < 0 && e.og[a] >= w.bhi[a]) e.entryAxis = a;
	for (int a = 0; a < 3; a++)
	{
		const int c = (int)std::floor( e.og[a] + e.dg[a] * e.tEntry );
		e.cell[a] = a == e.entryAxis ? ( e.up[a] ? w.blo[a] : w.bhi[a] - 1 ) : c < w.blo[a] ? w.blo[a] : c > w.bhi[a] - 1 ? w.bhi[a] - 1 : c;
	}
	return true;
}

// The grid walk shared by FindNearest and IsOccluded. Returns true at the first cell that stops the
// walk: a filled cell, or (when the walk starts inside a filled cell) the first cell that differs from
// it. Fills t, the cell value and the stepped axis (3 = the ray started in that cell).
// All per-axis state lives in scalars (x, y, z) so that it stays in registers.
struct WalkResult { float t; uint32_t value; int axis; float sign[3]; bool inside; };
inline bool Walk( const World& w, const float3& O, const float3& D, float tmax, WalkResult& r )
{
	Entry e;
	if (!Enter( w, O, D, tmax, e )) return false;
	const int N = (int)w.size;
	for (int a = 0; a < 3; a++) r.sign[a] = e.sign[a];
	const float tExit = e.tExit;
	const int entryAxis = e.entryAxis, exitAxis = e.exitAxis;
	const float ogx = e.og[0], ogy = e.og[1], ogz = e.og[2], rgx = e.rg[0], rgy = e.rg[1], rgz = e.rg[2];
	const float dgx = e.dg[0], dgy = e.dg[1], dgz = e.dg[2];
	const int ux = e.up[0], uy = e.up[1], uz = e.up[2];
	const int sx = 2 * ux - 1, sy = 2 * uy - 1, sz = 2 * uz - 1;
	auto clampCell = []( int v, int lo, int hi ) { return v < lo ? lo : v > hi ? hi : v; };
	int x = e.cell[0], y = e.cell[1], z = e.cell[2];
	float tx = ( x + ux - ogx ) * rgx, ty = ( y + uy - ogy ) * rgy, tz = ( z + uz - ogz ) * rgz;
	const float dx = std::fabs( rgx ), dy = std::fabs( rgy ), dz = std::fabs( rgz );
	const int64_t NN = (int64_t)N * N, stepX = sx, stepY = sy * (int64_t)N, stepZ = sz * NN;
	const uint32_t* cells = w.cells.data();
	const uint8_t* near = w.cellDistance.data();
	const uint8_t* bricks = w.bricks.data();
	constexpr int S = World::kBrickShift, E = 1 << S;  // brick edge E cells
	const int B = ( N + E - 1 ) / E;
	int64_t idx = x + y * (int64_t)N + z * NN;
	// the walk starts in a filled cell: a ray inside glass looks for the end of the glass
	const uint32_t start = entryAxis == 3 ? cells[idx] : 0;
	const bool inside = start != 0;
	r.inside = inside;
	float t = e.tEntry;
	int axis = entryAxis;
	// Crosses the empty cube of cells [l, l + size)^3 that holds the ray: on to the cell beyond its exit
	// face (across the face, where the ray is, kept inside the cube). False when the ray ends first.
	auto crossCube = [&]( int lx, int ly, int lz, int size ) {
		const float fx = ( lx + size * ux - ogx ) * rgx, fy = ( ly + size * uy - ogy ) * rgy, fz = ( lz + size * uz - ogz ) * rgz;
		axis = fx < fy ? ( fx < fz ? 0 : 2 ) : ( fy < fz ? 1 : 2 );
		t = axis == 0 ? fx : axis == 1 ? fy : fz;
		if (t > tExit) return false;
		x = axis == 0 ? ( ux ? lx + size : lx - 1 ) : clampCell( (int)std::floor( ogx + dgx * t ), lx, lx + size - 1 );
		y = axis == 1 ? ( uy ? ly + size : ly - 1 ) : clampCell( (int)std::floor( ogy + dgy * t ), ly, ly + size - 1 );
		z = axis == 2 ? ( uz ? lz + size : lz - 1 ) : clampCell( (int)std::floor( ogz + dgz * t ), lz, lz + size - 1 );
		if (( x | y | z ) & ~( N - 1 )) return false;
		tx = ( x + ux - ogx ) * rgx, ty = ( y + uy - ogy ) * rgy, tz = ( z + uz - ogz ) * rgz;
		idx = x + y * (int64_t)N + z * NN;
		return true;
	};
	for (;;)
	{
		// empty space, "proximity clouds" (Cohen & Sheffer 1994): with the nearest filled brick (cell) at
		// Chebyshev distance d, the (2d - 1)^3 bricks (cells) around this one are empty: one step crosses them
		if (!inside && w.skipEmpty)
		{
			const int db = bricks[( x >> S ) + ( y >> S ) * B + ( z >> S ) * B * B];
			if (db)
			{
				if (!crossCube( ( x & -E ) - E * ( db - 1 ), ( y & -E ) - E * ( db - 1 ), ( z & -E ) - E * ( db - 1 ), E * ( 2 * db - 1 ) )) break;
				continue;
			}
			const int dc = near[idx];
			if (dc > 1)
			{
				if (!crossCube( x - ( dc - 1 ), y - ( dc - 1 ), z - ( dc - 1 ), 2 * dc - 1 )) break;
				continue;
			}
		}
		// a filled cell (distance 0), or any cell inside glass
		if (inside || !near[idx])
		{
			const uint32_t v = cells[idx];
			if (v != start) { r.t = t, r.value = v, r.axis = axis; return true; }
		}
		// step along the axis with the nearest boundary
		if (tx < ty && tx < tz) t = tx, x += sx, idx += stepX, tx += dx, axis = 0;
		else if (ty < tz) t = ty, y += sy, idx += stepY, ty += dy, axis = 1;
		else t = tz, z += sz, idx += stepZ, tz += dz, axis = 2;
		if (( x | y | z ) & ~( N - 1 )) break;  // N is a power of two: catches < 0 and >= N at once
		if (t > tExit) break;
	}
	if (inside && exitAxis < 3) { r.t = tExit, r.value = 0, r.axis = exitAxis; return true; }  // glass ends at the edge of the world's filled box
	return false;
}

} // namespace detail

namespace detail
{
// A walk's result as a hit on the ray.
inline void StoreHit( const WalkResult& r, Ray& ray )
{
	ray.t = r.t, ray.voxel = r.value, ray.inside = r.inside;
	ray.N = float3( 0 );
	if (r.axis < 3) ray.N[r.axis] = -r.sign[r.axis];
	else ray.N = tinybvh_normalize( ray.D ) * -1.0f;  // hit at the origin: no face was crossed
}
} // namespace detail

/// Nearest hit along ray within (0, ray.t]: sets t, voxel, N, inside. A ray whose origin lies outside
/// the grid finds only cells in front of it. Returns whether something was hit.
inline bool FindNearest( const World& w, Ray& ray )
{
	detail::WalkResult r;
	if (!detail::Walk( w, ray.O, ray.D, ray.t, r )) return false;
	detail::StoreHit( r, ray );
	return true;
}

/// FindNearest for rays[0 .. count) at once, with the same results; a ray that hits nothing gets
/// voxel 0 and inside false (so a ray hit something when voxel != 0 || inside). Rays that take
/// similar paths (neighbouring primary rays) go fastest: with AVX2, eight rays walk side by side.
void FindNearest( const World& w, Ray* rays, int count );

/// True when a filled cell lies on the ray before tmax (origin in an empty cell: shadow rays).
inline bool IsOccluded( const World& w, const float3& O, const float3& D, float tmax )
{
	detail::WalkResult r;
	return detail::Walk( w, O, D, tmax, r ) && !r.inside && r.t < tmax;
}

} // namespace voxel
