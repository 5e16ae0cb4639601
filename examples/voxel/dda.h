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

// The grid walk shared by FindNearest and IsOccluded. Returns true at the first cell that stops the
// walk: a filled cell, or (when the walk starts inside a filled cell) the first cell that differs from
// it. Fills t, the cell value and the stepped axis (3 = the ray started in that cell).
// All per-axis state lives in scalars (x, y, z) so that it stays in registers.
struct WalkResult { float t; uint32_t value; int axis; float sign[3]; bool inside; };
inline bool Walk( const World& w, const float3& O, const float3& D, float tmax, WalkResult& r )
{
	const int N = (int)w.size;
	if (N == 0) return false;
	const float fN = (float)N;
	if (w.bhi[0] == 0) return false;  // nothing filled
	// clip to the box of the filled cells (nothing lies beyond it); a zero direction component never
	// crosses its slabs
	float rD[3], tEntry = 0, tExit = tmax;
	int entryAxis = 3, exitAxis = 3;
	for (int a = 0; a < 3; a++)
	{
		r.sign[a] = D[a] < 0 ? -1.0f : 1.0f;
		const float lo = w.blo[a] / fN, hi = w.bhi[a] / fN;
		if (D[a] == 0)
		{
			if (O[a] < lo || O[a] >= hi) return false;
			rD[a] = 1e30f;  // boundaries ahead of the origin are never reached
			continue;
		}
		rD[a] = 1.0f / D[a];
		const float t0 = ( ( D[a] > 0 ? lo : hi ) - O[a] ) * rD[a], t1 = ( ( D[a] > 0 ? hi : lo ) - O[a] ) * rD[a];
		if (t0 > tEntry) tEntry = t0, entryAxis = a;
		if (t1 < tExit) tExit = t1, exitAxis = a;
	}
	if (!( tEntry <= tExit )) return false;  // misses the cube, points away from it, or it lies beyond tmax
	// grid units: cell k spans [k, k + 1); boundary k is crossed at t = (k - og) * rg
	const float invN = 1.0f / fN;  // exact: N is a power of two
	const float ogx = O.x * fN, ogy = O.y * fN, ogz = O.z * fN, rgx = rD[0] * invN, rgy = rD[1] * invN, rgz = rD[2] * invN;
	const float dgx = D.x * fN, dgy = D.y * fN, dgz = D.z * fN;
	const int sx = D.x < 0 ? -1 : 1, sy = D.y < 0 ? -1 : 1, sz = D.z < 0 ? -1 : 1;
	const int ux = sx > 0, uy = sy > 0, uz = sz > 0;  // the boundary ahead of cell k is k + u
	auto clampCell = [N]( int v, int lo, int hi ) { return v < lo ? lo : v > hi ? hi : v; };
	int x = clampCell( (int)std::floor( ogx + dgx * tEntry ), w.blo[0], w.bhi[0] - 1 );
	int y = clampCell( (int)std::floor( ogy + dgy * tEntry ), w.blo[1], w.bhi[1] - 1 );
	int z = clampCell( (int)std::floor( ogz + dgz * tEntry ), w.blo[2], w.bhi[2] - 1 );
	if (entryAxis == 0) x = ux ? w.blo[0] : w.bhi[0] - 1;
	if (entryAxis == 1) y = uy ? w.blo[1] : w.bhi[1] - 1;
	if (entryAxis == 2) z = uz ? w.blo[2] : w.bhi[2] - 1;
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
	float t = tEntry;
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
		if (!inside)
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

/// Nearest hit along ray within (0, ray.t]: sets t, voxel, N, inside. A ray whose origin lies outside
/// the grid finds only cells in front of it. Returns whether something was hit.
inline bool FindNearest( const World& w, Ray& ray )
{
	detail::WalkResult r;
	if (!detail::Walk( w, ray.O, ray.D, ray.t, r )) return false;
	ray.t = r.t, ray.voxel = r.value, ray.inside = r.inside;
	ray.N = float3( 0 );
	if (r.axis < 3) ray.N[r.axis] = -r.sign[r.axis];
	else ray.N = tinybvh_normalize( ray.D ) * -1.0f;  // hit at the origin: no face was crossed
	if (r.inside && r.value == 0 && r.axis < 3) ray.N[r.axis] = -r.sign[r.axis];
	return true;
}

/// True when a filled cell lies on the ray before tmax (origin in an empty cell: shadow rays).
inline bool IsOccluded( const World& w, const float3& O, const float3& D, float tmax )
{
	detail::WalkResult r;
	return detail::Walk( w, O, D, tmax, r ) && !r.inside && r.t < tmax;
}

} // namespace voxel
