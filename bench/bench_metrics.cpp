// bench_metrics.cpp - tree quality figures computed by the benchmark itself, on the node format both
// tinybvh's trees and Embree's converted rtcBuildBVH trees share: SAH (tinybvh's SAHCost formula),
// EPO (Aila, Karras, Laine 2013) and the RRS cost (Bittner and Havran; ../shared/seeds/
// bvh-quality-beyond-sbvh.txt). Independent of tinybvh's internals, so it doubles as a cross-check.
#include "bench.h"
#include "parallel.h"

#include <algorithm>
#include <cmath>

namespace bench
{

using tinybvh::BVH;

namespace
{

double HalfArea( const bvhvec3& lo, const bvhvec3& hi )
{
	const double x = (double)hi.x - lo.x, y = (double)hi.y - lo.y, z = (double)hi.z - lo.z;
	if (!( x >= 0 && y >= 0 && z >= 0 )) return 0;
	return x * y + y * z + z * x;
}

bool Overlap( const bvhvec3& alo, const bvhvec3& ahi, const bvhvec3& blo, const bvhvec3& bhi )
{
	return alo.x <= bhi.x && blo.x <= ahi.x && alo.y <= bhi.y && blo.y <= ahi.y && alo.z <= bhi.z && blo.z <= ahi.z;
}

bool Contains( const bvhvec3& lo, const bvhvec3& hi, const bvhvec3& plo, const bvhvec3& phi )
{
	return lo.x <= plo.x && lo.y <= plo.y && lo.z <= plo.z && phi.x <= hi.x && phi.y <= hi.y && phi.z <= hi.z;
}

void Triangle( const tbx::Mesh& mesh, uint32_t prim, bvhvec3 v[3] )
{
	for (int k = 0; k < 3; k++) v[k] = bvhvec3( mesh.tris[3 * (size_t)prim + k] );
}

// Sums f( i ) over [0, count) in fixed chunks, chunk results added in order: the same double whatever
// the thread count.
template <class T = double, class F> T DeterministicSum( uint32_t count, unsigned threads, F&& f )
{
	const uint32_t chunk = 2048, chunks = ( count + chunk - 1 ) / chunk;
	std::vector<T> part( chunks, T() );
	tbx::ParallelFor( chunks, threads, [&]( uint32_t c, unsigned )
	{
		T s = T();
		for (uint32_t i = c * chunk; i < std::min( count, ( c + 1 ) * chunk ); i++) s += f( i );
		part[c] = s;
	} );
	T sum = T();
	for (const T& p : part) sum += p;
	return sum;
}

struct Sum2
{
	double a = 0, b = 0;
	Sum2& operator+=( const Sum2& o ) { a += o.a, b += o.b; return *this; }
};

} // namespace

TreeView ViewOf( const BVH& bvh )
{
	TreeView v;
	v.nodes = bvh.bvhNode, v.primIdx = bvh.primIdx, v.nodeSlots = bvh.usedNodes, v.idxCount = bvh.idxCount;
	return v;
}

// ==== SAH and structure =============================================================================

TreeStats WalkTree( const TreeView& tree, uint32_t primCount, float cTrav, float cInt )
{
	TreeStats s;
	if (tree.nodes == nullptr || tree.nodeSlots == 0) { s.problem = "no nodes"; return s; }
	const double rootArea = HalfArea( tree.nodes[0].aabbMin, tree.nodes[0].aabbMax );
	std::vector<uint8_t> seen( primCount, 0 );
	struct Entry { uint32_t node, depth; };
	std::vector<Entry> stack = { { 0, 0 } };
	while (!stack.empty())
	{
		const Entry e = stack.back();
		stack.pop_back();
		const BVH::BVHNode& n = tree.nodes[e.node];
		const double p = rootArea > 0 ? HalfArea( n.aabbMin, n.aabbMax ) / rootArea : 1.0;
		s.maxDepth = std::max( s.maxDepth, e.depth );
		if (++s.nodes > 2 * tree.nodeSlots) { s.problem = "cycle in the tree"; return s; }
		if (n.isLeaf())
		{
			s.sah += cInt * p * n.triCount;
			s.leaves++, s.refs += n.triCount, s.maxLeaf = std::max( s.maxLeaf, n.triCount );
			if ((uint64_t)n.leftFirst + n.triCount > tree.idxCount) { s.problem = "leaf beyond primIdx"; return s; }
			for (uint32_t i = 0; i < n.triCount; i++)
			{
				const uint32_t prim = tree.primIdx[n.leftFirst + i];
				if (prim >= primCount) { s.problem = "primitive index " + std::to_string( prim ) + " out of range"; return s; }
				seen[prim] = 1;
			}
		}
		else
		{
			s.sah += cTrav * p;
			s.interior++;
			if ((uint64_t)n.leftFirst + 1 >= tree.nodeSlots) { s.problem = "child index beyond the node array"; return s; }
			stack.push_back( { n.leftFirst, e.depth + 1 } ), stack.push_back( { n.leftFirst + 1, e.depth + 1 } );
		}
	}
	const size_t missing = std::count( seen.begin(), seen.end(), 0 );
	if (missing > 0 && primCount > 0) s.problem = std::to_string( missing ) + " primitives not in the tree";
	return s;
}

// ==== EPO ===========================================================================================

int ClipTriangleToBox( const bvhvec3 tri[3], const bvhvec3& lo, const bvhvec3& hi, bvhvec3* out )
{
	bvhvec3 buf[2][9];
	int n = 3;
	for (int k = 0; k < 3; k++) buf[0][k] = tri[k];
	int cur = 0;
	for (int plane = 0; plane < 6 && n > 0; plane++)
	{
		const int axis = plane >> 1;
		const bool upper = plane & 1;
		const float bound = upper ? hi[axis] : lo[axis];
		const bvhvec3* in = buf[cur];
		bvhvec3* o = buf[cur ^ 1];
		int m = 0;
		for (int i = 0; i < n; i++)
		{
			const bvhvec3 &a = in[i], &b = in[( i + 1 ) % n];
			const float da = upper ? bound - a[axis] : a[axis] - bound, db = upper ? bound - b[axis] : b[axis] - bound;
			if (da >= 0) o[m++] = a;
			if (( da >= 0 ) != ( db >= 0 ))
			{
				const float t = da / ( da - db );
				bvhvec3 x = a + ( b - a ) * t;
				x[axis] = bound;  // exactly on the plane
				if (m < 9) o[m++] = x;
			}
		}
		n = m, cur ^= 1;
	}
	for (int i = 0; i < n; i++) out[i] = buf[cur][i];
	return n;
}

double PolygonArea( const bvhvec3* p, int n )
{
	double x = 0, y = 0, z = 0;  // half the sum of cross products of a fan (convex polygon)
	for (int i = 1; i + 1 < n; i++)
	{
		const double ax = (double)p[i].x - p[0].x, ay = (double)p[i].y - p[0].y, az = (double)p[i].z - p[0].z;
		const double bx = (double)p[i + 1].x - p[0].x, by = (double)p[i + 1].y - p[0].y, bz = (double)p[i + 1].z - p[0].z;
		x += ay * bz - az * by, y += az * bx - ax * bz, z += ax * by - ay * bx;
	}
	return 0.5 * std::sqrt( x * x + y * y + z * z );
}

double EPOCost( const TreeView& tree, const tbx::Mesh& mesh, float cTrav, float cInt, uint32_t sampleStep, unsigned threads )
{
	if (tree.nodes == nullptr || mesh.triCount == 0) return 0;
	sampleStep = std::max( 1u, sampleStep );
	// The nodes whose subtree holds triangle t: every leaf that references it and their ancestors.
	std::vector<uint32_t> parent( tree.nodeSlots, ~0u ), leafCount( mesh.triCount + 1, 0 ), leafOf;
	std::vector<uint32_t> stack = { 0 };
	while (!stack.empty())
	{
		const uint32_t ni = stack.back();
		stack.pop_back();
		const BVH::BVHNode& n = tree.nodes[ni];
		if (n.isLeaf()) for (uint32_t i = 0; i < n.triCount; i++) leafCount[tree.primIdx[n.leftFirst + i] + 1]++;
		else parent[n.leftFirst] = parent[n.leftFirst + 1] = ni, stack.push_back( n.leftFirst ), stack.push_back( n.leftFirst + 1 );
	}
	for (uint32_t i = 0; i < mesh.triCount; i++) leafCount[i + 1] += leafCount[i];  // now: offsets
	leafOf.resize( leafCount[mesh.triCount] );
	{
		std::vector<uint32_t> fill( leafCount.begin(), leafCount.end() - 1 );
		stack = { 0 };
		while (!stack.empty())
		{
			const uint32_t ni = stack.back();
			stack.pop_back();
			const BVH::BVHNode& n = tree.nodes[ni];
			if (n.isLeaf()) for (uint32_t i = 0; i < n.triCount; i++) leafOf[fill[tree.primIdx[n.leftFirst + i]]++] = ni;
			else stack.push_back( n.leftFirst ), stack.push_back( n.leftFirst + 1 );
		}
	}
	const uint32_t samples = ( mesh.triCount + sampleStep - 1 ) / sampleStep;
	auto triArea = [&]( uint32_t s ) { bvhvec3 v[3]; Triangle( mesh, s * sampleStep, v ); return PolygonArea( v, 3 ); };
	const double totalArea = DeterministicSum( samples, threads, triArea );
	if (!( totalArea > 0 )) return 0;
	const double overlap = DeterministicSum( samples, threads, [&]( uint32_t s ) -> double
	{
		const uint32_t t = s * sampleStep;
		bvhvec3 v[3], clip[9];
		Triangle( mesh, t, v );
		const double area = PolygonArea( v, 3 );
		if (!( area > 0 )) return 0.0;
		const bvhvec3 lo = tinybvh::tinybvh_min( tinybvh::tinybvh_min( v[0], v[1] ), v[2] );
		const bvhvec3 hi = tinybvh::tinybvh_max( tinybvh::tinybvh_max( v[0], v[1] ), v[2] );
		// the nodes holding t: one root path, or (spatial splits) the union of the paths of all its
		// references, sorted for the lookups below
		thread_local std::vector<uint32_t> own;
		own.clear();
		for (uint32_t k = leafCount[t]; k < leafCount[t + 1]; k++)
			for (uint32_t ni = leafOf[k]; ni != ~0u; ni = parent[ni]) own.push_back( ni );
		std::sort( own.begin(), own.end() );
		own.erase( std::unique( own.begin(), own.end() ), own.end() );
		double sum = 0;
		uint32_t st[2 * TINYBVH_MAX_DEPTH + 8], sp = 0;
		st[sp++] = 0;
		while (sp > 0)
		{
			const uint32_t ni = st[--sp];
			const BVH::BVHNode& n = tree.nodes[ni];
			if (!Overlap( n.aabbMin, n.aabbMax, lo, hi )) continue;
			if (!std::binary_search( own.begin(), own.end(), ni ))
			{
				const double inside = Contains( n.aabbMin, n.aabbMax, lo, hi ) ? area :
					PolygonArea( clip, ClipTriangleToBox( v, n.aabbMin, n.aabbMax, clip ) );
				sum += ( n.isLeaf() ? (double)cInt * n.triCount : (double)cTrav ) * inside;
			}
			if (!n.isLeaf() && sp + 2 <= sizeof( st ) / sizeof( st[0] )) st[sp++] = n.leftFirst, st[sp++] = n.leftFirst + 1;
		}
		return sum;
	} );
	return overlap / totalArea;
}

// ==== RRS ===========================================================================================

RRSCost EvaluateRRS( const TreeView& tree, const tbx::Mesh& mesh, const std::vector<RaySpec>& rays, float cTrav,
	float cInt, unsigned threads )
{
	RRSCost c;
	if (tree.nodes == nullptr || rays.empty()) return c;
	struct Count { uint32_t steps = 0, tests = 0; };
	auto trace = [&]( const RaySpec& r ) -> Count
	{
		Count k;
		const bvhvec3 rD( 1 / r.D.x, 1 / r.D.y, 1 / r.D.z );
		float tHit = r.tmax;
		auto box = [&]( const BVH::BVHNode& n ) -> float  // entry distance, 1e30 for a miss
		{
			const float tx1 = ( n.aabbMin.x - r.O.x ) * rD.x, tx2 = ( n.aabbMax.x - r.O.x ) * rD.x;
			const float ty1 = ( n.aabbMin.y - r.O.y ) * rD.y, ty2 = ( n.aabbMax.y - r.O.y ) * rD.y;
			const float tz1 = ( n.aabbMin.z - r.O.z ) * rD.z, tz2 = ( n.aabbMax.z - r.O.z ) * rD.z;
			const float tmin = std::fmax( std::fmax( std::fmin( tx1, tx2 ), std::fmin( ty1, ty2 ) ), std::fmax( std::fmin( tz1, tz2 ), 0.0f ) );
			const float tmax = std::fmin( std::fmin( std::fmax( tx1, tx2 ), std::fmax( ty1, ty2 ) ), std::fmax( tz1, tz2 ) );
			return tmin <= tmax && tmin < tHit ? tmin : 1e30f;
		};
		struct Entry { uint32_t node; float t; };
		Entry st[2 * TINYBVH_MAX_DEPTH + 8];
		uint32_t sp = 0;
		const float t0 = box( tree.nodes[0] );
		if (t0 < 1e30f) st[sp++] = { 0, t0 };
		while (sp > 0)
		{
			const Entry e = st[--sp];
			if (e.t >= tHit) continue;
			const BVH::BVHNode& n = tree.nodes[e.node];
			if (n.isLeaf())
			{
				for (uint32_t i = 0; i < n.triCount; i++)
				{
					k.tests++;
					bvhvec3 v[3];
					Triangle( mesh, tree.primIdx[n.leftFirst + i], v );  // Moeller-Trumbore
					const bvhvec3 e1 = v[1] - v[0], e2 = v[2] - v[0], p = tinybvh::tinybvh_cross( r.D, e2 );
					const float det = tinybvh::tinybvh_dot( e1, p );
					if (std::fabs( det ) < 1e-12f) continue;
					const float inv = 1 / det;
					const bvhvec3 s = r.O - v[0], q = tinybvh::tinybvh_cross( s, e1 );
					const float u = tinybvh::tinybvh_dot( s, p ) * inv, w = tinybvh::tinybvh_dot( r.D, q ) * inv;
					const float t = tinybvh::tinybvh_dot( e2, q ) * inv;
					if (u >= 0 && w >= 0 && u + w <= 1 && t > 0 && t < tHit) tHit = t;
				}
				continue;
			}
			k.steps++;
			const uint32_t a = n.leftFirst, b = n.leftFirst + 1;
			float ta = box( tree.nodes[a] ), tb = box( tree.nodes[b] );
			if (ta < 1e30f && tb < 1e30f)
			{
				if (ta <= tb) st[sp++] = { b, tb }, st[sp++] = { a, ta };  // nearest on top
				else st[sp++] = { a, ta }, st[sp++] = { b, tb };
			}
			else if (ta < 1e30f) st[sp++] = { a, ta };
			else if (tb < 1e30f) st[sp++] = { b, tb };
			if (sp + 2 > sizeof( st ) / sizeof( st[0] )) break;  // deeper than any builder makes
		}
		return k;
	};
	const uint32_t n = (uint32_t)rays.size();
	const Sum2 sum = DeterministicSum<Sum2>( n, threads, [&]( uint32_t i )
	{
		const Count k = trace( rays[i] );
		return Sum2{ (double)k.steps, (double)k.tests };
	} );
	c.steps = sum.a / n, c.tests = sum.b / n;
	c.cost = cTrav * c.steps + cInt * c.tests;
	return c;
}

} // namespace bench
