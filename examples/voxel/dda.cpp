// dda.cpp - FindNearest for many rays at once (see dda.h). With AVX2, eight rays walk the grid side
// by side, one per lane. A single ray's walk is a chain of dependent steps (fetch a distance, find the
// exit face of the empty cube around the ray, floor the new position, fetch again) whose branches
// (which axis, which kind of step) the CPU cannot predict; in lanes, every step is branch free, and
// two groups of eight lanes take turns so that one computes while the other waits for its fetches. The lanes compute exactly what detail::Walk computes, in the same order
// (incremental boundaries for single-cell steps, recomputed ones after a jump), so the results are
// bit-identical to FindNearest on each ray.
#include "dda.h"

#if defined( __AVX2__ ) && defined( __FMA__ )
#include <immintrin.h>
#define VOXEL_SIMD_WALK
#endif

namespace voxel
{

#ifdef VOXEL_SIMD_WALK
namespace
{

int Log2( int n ) { int s = 0; while (( 1 << s ) < n) s++; return s; }

inline __m256i Select( __m256i a, __m256i b, __m256i mask ) { return _mm256_blendv_epi8( a, b, mask ); }  // mask ? b : a
inline __m256 Select( __m256 a, __m256 b, __m256i mask ) { return _mm256_blendv_ps( a, b, _mm256_castsi256_ps( mask ) ); }
inline __m256i Less( __m256 a, __m256 b ) { return _mm256_castps_si256( _mm256_cmp_ps( a, b, _CMP_LT_OQ ) ); }

// One axis of the lanes: origin, direction and reciprocal direction in grid units, the direction
// sign (up: -1 in lanes where D >= 0), the cell, and the next cell boundary with its spacing.
struct Axis
{
	__m256 og, dg, rg, next, spacing;
	__m256i up, cell;
	// the boundary ahead of cell c, t = (c + up - og) * rg, as in detail::Walk
	__m256 Boundary( __m256i c ) const { return _mm256_mul_ps( _mm256_sub_ps( _mm256_cvtepi32_ps( _mm256_sub_epi32( c, up ) ), og ), rg ); }
};

// What every lane reads: the grid, its distances and its dimensions.
struct Grid
{
	explicit Grid( const World& world ) : w( world ), N( (int)world.size ), shift( Log2( N ) ), bshift( shift > S ? shift - S : 0 ) {}
	static constexpr int S = World::kBrickShift, E = 1 << S;
	const World& w;
	const int N, shift, bshift;  // bshift: B = ceil(N / E) bricks per row, a power of two
};

// Eight rays walking side by side, one per lane: Start sets them up, each Round moves every live lane
// on by one step of detail::Walk, Finish stores the hits. Rays that start in a filled cell (the glass
// case) take the scalar walk in Start.
struct Lanes
{
	Axis ax[3];
	__m256 t, tExit;
	__m256i axis, alive, hit, value;
	int n;
	alignas( 32 ) float sign[3][8];  // per axis and lane: -1 where D < 0, else 1

	// detail::Enter in the lanes, op for op (ties and zero directions alike)
	bool Start( const Grid& g, Ray* rays, int count )
	{
		alignas( 32 ) float o[3][8], d[3][8], tmax[8];
		n = count;
		for (int k = 0; k < 8; k++)
		{
			const bool used = k < n;
			for (int a = 0; a < 3; a++) o[a][k] = used ? rays[k].O[a] : 0, d[a][k] = used ? rays[k].D[a] : 1;
			tmax[k] = used ? rays[k].t : -1;  // an idle lane misses the box
			if (used) rays[k].voxel = 0, rays[k].inside = false;
		}
		const World& w = g.w;
		hit = _mm256_setzero_si256();
		if (g.N == 0 || w.bhi[0] == 0) return false;  // no grid, or nothing filled
		const float fN = (float)g.N, invN = 1.0f / fN;
		const __m256 zero = _mm256_setzero_ps(), absMask = _mm256_castsi256_ps( _mm256_set1_epi32( 0x7fffffff ) );
		__m256 tEntry = zero, tEnd = _mm256_load_ps( tmax );
		__m256i entryAxis = _mm256_set1_epi32( 3 );
		__m256 O[3], D[3];
		for (int a = 0; a < 3; a++) O[a] = _mm256_load_ps( o[a] ), D[a] = _mm256_load_ps( d[a] );
		const __m256 sum = _mm256_add_ps( _mm256_add_ps( _mm256_add_ps( _mm256_add_ps( _mm256_add_ps( O[0], O[1] ), O[2] ), D[0] ), D[1] ), D[2] );
		__m256i miss = _mm256_castps_si256( _mm256_cmp_ps( sum, sum, _CMP_UNORD_Q ) );  // no ray: a NaN, or no direction
		miss = _mm256_or_si256( miss, _mm256_castps_si256( _mm256_and_ps( _mm256_cmp_ps( D[0], zero, _CMP_EQ_OQ ),
			_mm256_and_ps( _mm256_cmp_ps( D[1], zero, _CMP_EQ_OQ ), _mm256_cmp_ps( D[2], zero, _CMP_EQ_OQ ) ) ) ) );
		for (int a = 0; a < 3; a++)
		{
			const __m256 lo = _mm256_set1_ps( w.blo[a] / fN ), hi = _mm256_set1_ps( w.bhi[a] / fN );
			const __m256i flat = _mm256_castps_si256( _mm256_cmp_ps( D[a], zero, _CMP_EQ_OQ ) ), pos = Less( zero, D[a] );
			const __m256i negative = Less( D[a], zero );
			const __m256i away = _mm256_or_si256( Less( O[a], lo ), _mm256_castps_si256( _mm256_cmp_ps( O[a], hi, _CMP_GE_OQ ) ) );
			miss = _mm256_or_si256( miss, _mm256_and_si256( flat, away ) );
			const __m256 rD = Select( _mm256_div_ps( _mm256_set1_ps( 1.0f ), D[a] ), _mm256_set1_ps( 1e30f ), flat );
			const __m256 t0 = _mm256_mul_ps( _mm256_sub_ps( Select( hi, lo, pos ), O[a] ), rD ), t1 = _mm256_mul_ps( _mm256_sub_ps( Select( lo, hi, pos ), O[a] ), rD );
			const __m256i later = _mm256_andnot_si256( flat, Less( tEntry, t0 ) ), sooner = _mm256_andnot_si256( flat, Less( t1, tEnd ) );
			tEntry = Select( tEntry, t0, later ), entryAxis = Select( entryAxis, _mm256_set1_epi32( a ), later );
			tEnd = Select( tEnd, t1, sooner );
			Axis& A = ax[a];
			A.og = _mm256_mul_ps( O[a], _mm256_set1_ps( fN ) ), A.dg = _mm256_mul_ps( D[a], _mm256_set1_ps( fN ) ), A.rg = _mm256_mul_ps( rD, _mm256_set1_ps( invN ) );
			A.up = _mm256_xor_si256( negative, _mm256_set1_epi32( -1 ) );
			A.spacing = _mm256_and_ps( A.rg, absMask );
			_mm256_store_ps( sign[a], Select( _mm256_set1_ps( 1.0f ), _mm256_set1_ps( -1.0f ), negative ) );
		}
		alive = _mm256_andnot_si256( miss, _mm256_castps_si256( _mm256_cmp_ps( tEntry, tEnd, _CMP_LE_OQ ) ) );
		for (int a = 0; a < 3; a++)
		{
			const __m256i onFarFace = _mm256_andnot_si256( ax[a].up, _mm256_castps_si256( _mm256_cmp_ps( ax[a].og, _mm256_set1_ps( (float)w.bhi[a] ), _CMP_GE_OQ ) ) );
			entryAxis = Select( entryAxis, _mm256_set1_epi32( a ), _mm256_and_si256( onFarFace, _mm256_cmpeq_epi32( entryAxis, _mm256_set1_epi32( 3 ) ) ) );
		}
		// the start cell, kept in the box; on the entry face's axis, the box's first layer
		__m256i ci = _mm256_setzero_si256();
		for (int a = 0; a < 3; a++)
		{
			Axis& A = ax[a];
			const __m256i blo = _mm256_set1_epi32( w.blo[a] ), bhi = _mm256_set1_epi32( w.bhi[a] - 1 );
			const __m256i at = _mm256_cvttps_epi32( _mm256_floor_ps( _mm256_fmadd_ps( A.dg, tEntry, A.og ) ) );
			const __m256i c = Select( _mm256_min_epi32( _mm256_max_epi32( at, blo ), bhi ), Select( bhi, blo, A.up ), _mm256_cmpeq_epi32( entryAxis, _mm256_set1_epi32( a ) ) );
			A.cell = _mm256_and_si256( c, alive );  // an idle lane sits in cell 0
			A.next = A.Boundary( A.cell );
			ci = _mm256_or_si256( ci, _mm256_sll_epi32( A.cell, _mm_cvtsi32_si128( a * g.shift ) ) );
		}
		t = tEntry, tExit = tEnd, axis = entryAxis, value = _mm256_setzero_si256();
		// a ray that starts in a filled cell (inside glass) takes the scalar walk
		const __m256i inBox = _mm256_and_si256( alive, _mm256_cmpeq_epi32( entryAxis, _mm256_set1_epi32( 3 ) ) );
		const __m256i start = _mm256_mask_i32gather_epi32( _mm256_setzero_si256(), (const int*)w.cells.data(), ci, inBox, 4 );
		const __m256i inside = _mm256_andnot_si256( _mm256_cmpeq_epi32( start, _mm256_setzero_si256() ), inBox );
		if (!_mm256_testz_si256( inside, inside ))
		{
			const int mask = _mm256_movemask_ps( _mm256_castsi256_ps( inside ) );
			for (int k = 0; k < n; k++) if (mask >> k & 1) FindNearest( w, rays[k] );
			alive = _mm256_andnot_si256( inside, alive );
		}
		return !_mm256_testz_si256( alive, alive );
	}

	// One step of every live lane; false when no lane is live any more.
	bool Round( const Grid& g )
	{
		constexpr int S = Grid::S, E = Grid::E;
		const __m256i zero = _mm256_setzero_si256(), one = _mm256_set1_epi32( 1 ), lowByte = _mm256_set1_epi32( 0xff );
		const __m256i outside = _mm256_set1_epi32( ~( g.N - 1 ) ), skip = _mm256_set1_epi32( g.w.skipEmpty ? -1 : 0 );
		const __m128i ys = _mm_cvtsi32_si128( g.shift ), zs = _mm_cvtsi32_si128( 2 * g.shift );
		const __m128i bys = _mm_cvtsi32_si128( g.bshift ), bzs = _mm_cvtsi32_si128( 2 * g.bshift );
		// the distances at the lanes' cells (a lane's cell is always inside the grid; the arrays carry
		// kPad bytes past their end, so 32-bit fetches stay inside)
		const __m256i x = ax[0].cell, y = ax[1].cell, z = ax[2].cell;
		const __m256i ci = _mm256_or_si256( x, _mm256_or_si256( _mm256_sll_epi32( y, ys ), _mm256_sll_epi32( z, zs ) ) );
		const __m256i bi = _mm256_or_si256( _mm256_srli_epi32( x, S ),
			_mm256_or_si256( _mm256_sll_epi32( _mm256_srli_epi32( y, S ), bys ), _mm256_sll_epi32( _mm256_srli_epi32( z, S ), bzs ) ) );
		const __m256i db = _mm256_and_si256( _mm256_and_si256( _mm256_i32gather_epi32( (const int*)g.w.bricks.data(), bi, 1 ), lowByte ), skip );
		__m256i dc = _mm256_and_si256( _mm256_i32gather_epi32( (const int*)g.w.cellDistance.data(), ci, 1 ), lowByte );
		dc = Select( _mm256_min_epi32( dc, one ), dc, skip );  // without skipping: 0 filled, 1 empty
		// a filled cell ends the lane with a hit: fetch its value now, while the other lanes walk on
		const __m256i filled = _mm256_and_si256( alive, _mm256_cmpeq_epi32( dc, zero ) );
		value = _mm256_mask_i32gather_epi32( value, (const int*)g.w.cells.data(), ci, filled, 4 );
		hit = _mm256_or_si256( hit, filled );
		// the empty cube around the cell: [l, l + size)^3, of bricks (db > 0) or cells (dc > 1; size 1
		// for dc == 1: the plain DDA step)
		const __m256i brick = _mm256_cmpgt_epi32( db, zero ), step = _mm256_andnot_si256( brick, _mm256_cmpeq_epi32( dc, one ) );
		const __m256i half = Select( _mm256_sub_epi32( dc, one ), _mm256_slli_epi32( _mm256_sub_epi32( db, one ), S ), brick );
		const __m256i size = Select( _mm256_sub_epi32( _mm256_add_epi32( dc, dc ), one ), _mm256_slli_epi32( _mm256_sub_epi32( _mm256_add_epi32( db, db ), one ), S ), brick );
		const __m256i align = Select( _mm256_set1_epi32( -1 ), _mm256_set1_epi32( -E ), brick );
		__m256i lo[3];
		__m256 f[3];
		for (int a = 0; a < 3; a++)
		{
			lo[a] = _mm256_sub_epi32( _mm256_and_si256( ax[a].cell, align ), half );
			// exit plane l + size where D >= 0, else l; a single step keeps its incremental boundary
			const __m256i plane = _mm256_add_epi32( lo[a], _mm256_and_si256( size, ax[a].up ) );
			f[a] = Select( _mm256_mul_ps( _mm256_sub_ps( _mm256_cvtepi32_ps( plane ), ax[a].og ), ax[a].rg ), ax[a].next, step );
		}
		// the nearest exit face, ties as in the scalar walk: x before z, y before z, x before y
		const __m256i xy = Less( f[0], f[1] ), xz = Less( f[0], f[2] ), yz = Less( f[1], f[2] );
		const __m256i sx = _mm256_and_si256( xy, xz ), sy = _mm256_andnot_si256( xy, yz );
		const __m256i sel[3] = { sx, sy, _mm256_andnot_si256( _mm256_or_si256( sx, sy ), _mm256_set1_epi32( -1 ) ) };
		const __m256 tn = Select( Select( f[2], f[1], sy ), f[0], sx );
		const __m256i an = _mm256_or_si256( _mm256_and_si256( sy, one ), _mm256_and_si256( sel[2], _mm256_set1_epi32( 2 ) ) );
		// the cell beyond the exit face: across it on the exit axis, where the ray is (kept in the cube) on the others
		__m256i nc[3], any = zero;
		for (int a = 0; a < 3; a++)
		{
			const __m256i across = _mm256_add_epi32( _mm256_sub_epi32( lo[a], one ), _mm256_and_si256( _mm256_add_epi32( size, one ), ax[a].up ) );
			const __m256i at = _mm256_cvttps_epi32( _mm256_floor_ps( _mm256_fmadd_ps( ax[a].dg, tn, ax[a].og ) ) );
			const __m256i kept = _mm256_min_epi32( _mm256_max_epi32( at, lo[a] ), _mm256_sub_epi32( _mm256_add_epi32( lo[a], size ), one ) );
			nc[a] = Select( kept, across, sel[a] );
			any = _mm256_or_si256( any, nc[a] );
		}
		// leaving the box (t past tExit) or the grid ends the lane with a miss
		const __m256i inGrid = _mm256_cmpeq_epi32( _mm256_and_si256( any, outside ), zero );
		const __m256i within = _mm256_castps_si256( _mm256_cmp_ps( tn, tExit, _CMP_NGT_UQ ) );
		alive = _mm256_andnot_si256( filled, _mm256_and_si256( alive, _mm256_and_si256( inGrid, within ) ) );
		if (_mm256_testz_si256( alive, alive )) return false;
		t = Select( t, tn, alive ), axis = Select( axis, an, alive );
		for (int a = 0; a < 3; a++)
		{
			// next boundary: one cell on after a step (on its axis), recomputed after a jump
			const __m256 stepped = Select( ax[a].next, _mm256_add_ps( ax[a].next, ax[a].spacing ), sel[a] );
			ax[a].next = Select( ax[a].next, Select( ax[a].Boundary( nc[a] ), stepped, step ), alive );
			ax[a].cell = Select( ax[a].cell, nc[a], alive );
		}
		return true;
	}

	void Finish( Ray* rays ) const
	{
		alignas( 32 ) float tHit[8];
		alignas( 32 ) int axisHit[8], hitLane[8], valueHit[8];
		_mm256_store_ps( tHit, t );
		_mm256_store_si256( (__m256i*)axisHit, axis ), _mm256_store_si256( (__m256i*)hitLane, hit ), _mm256_store_si256( (__m256i*)valueHit, value );
		for (int k = 0; k < n; k++)
		{
			if (!hitLane[k]) continue;
			detail::WalkResult r{ tHit[k], (uint32_t)valueHit[k], axisHit[k], { sign[0][k], sign[1][k], sign[2][k] }, false };
			detail::StoreHit( r, rays[k] );
		}
	}
};

} // namespace
#endif

void FindNearest( const World& w, Ray* rays, int count )
{
#ifdef VOXEL_SIMD_WALK
	// two groups of eight at a time: while one group waits for its fetches, the other computes
	const Grid g( w );
	Lanes a, b;
	for (int i = 0; i < count; i += 16)
	{
		const int na = count - i < 8 ? count - i : 8, nb = count - i - 8 < 0 ? 0 : count - i - 8 < 8 ? count - i - 8 : 8;
		bool ra = a.Start( g, rays + i, na ), rb = nb > 0 && b.Start( g, rays + i + 8, nb );
		while (ra || rb)
		{
			if (ra) ra = a.Round( g );
			if (rb) rb = b.Round( g );
		}
		a.Finish( rays + i );
		if (nb > 0) b.Finish( rays + i + 8 );
	}
#else
	for (int i = 0; i < count; i++)
	{
		rays[i].voxel = 0, rays[i].inside = false;
		FindNearest( w, rays[i] );
	}
#endif
}

} // namespace voxel
