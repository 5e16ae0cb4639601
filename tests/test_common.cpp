// test_common.cpp - see test_common.h.
#include "test_common.h"
#include "shapes.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <sstream>

namespace tbt
{

// ---- scenes ------------------------------------------------------------------------------------------

const std::vector<std::string>& SceneNames()
{
	static const std::vector<std::string> names = { "teapot", "bunny_lowres", "legocar", "dragon_lowres", "bunny",
		"samurai_monastry" };
	return names;
}

const tbx::Mesh* LoadScene( const std::string& name, std::string* error )
{
	static std::mutex lock;
	static std::map<std::string, std::unique_ptr<tbx::Mesh>> cache;
	std::lock_guard<std::mutex> guard( lock );
	auto it = cache.find( name );
	if (it != cache.end()) return it->second.get();
	auto mesh = std::make_unique<tbx::Mesh>();
	std::string err;
	if (!tbx::LoadOBJ( tbx::SharedPath( "scenes/" + name + ".obj" ), *mesh, &err ))
	{
		if (error) *error = err;
		return nullptr;
	}
	if (mesh->tris.size() != (size_t)mesh->triCount * 3 || mesh->indices.size() != (size_t)mesh->triCount * 3)
	{
		if (error) *error = "loader returned inconsistent sizes";
		return nullptr;
	}
	return ( cache[name] = std::move( mesh ) ).get();
}

// ---- bounds, tolerances, rays ------------------------------------------------------------------------

SceneBounds BoundsOf( const float* verts, size_t triCount, size_t vertexStride )
{
	SceneBounds b;
	for (size_t i = 0; i < triCount * 3; i++)
	{
		const float* v = verts + i * vertexStride;
		if (!std::isfinite( v[0] ) || !std::isfinite( v[1] ) || !std::isfinite( v[2] )) continue;
		for (int a = 0; a < 3; a++)
		{
			b.bmin[a] = std::min( b.bmin[a], (double)v[a] ), b.bmax[a] = std::max( b.bmax[a], (double)v[a] );
			b.maxAbs = std::max( b.maxAbs, (double)std::fabs( v[a] ) );
		}
	}
	if (b.bmin[0] > b.bmax[0]) return b;
	const double dx = b.bmax[0] - b.bmin[0], dy = b.bmax[1] - b.bmin[1], dz = b.bmax[2] - b.bmin[2];
	b.extent = std::sqrt( dx * dx + dy * dy + dz * dz );
	return b;
}

Tolerance ToleranceFor( const SceneBounds& b )
{
	Tolerance t;
	t.tolT = 1e-4 * b.extent;
	t.eps = 1e-5 * std::max( b.extent, b.maxAbs );
	return t;
}

std::vector<ORay> MakeSceneRays( const float* verts, size_t triCount, const SceneBounds& b, size_t count,
	uint64_t seed, size_t vertexStride )
{
	Rng rng( seed );
	std::vector<ORay> rays;
	rays.reserve( count );
	const double c[3] = { ( b.bmin[0] + b.bmax[0] ) * 0.5, ( b.bmin[1] + b.bmax[1] ) * 0.5, ( b.bmin[2] + b.bmax[2] ) * 0.5 };
	const double ext = b.extent;
	const size_t camera = count / 3, inside = count / 3, surface = count - camera - inside;

	// camera rays: four eyes on a circle around the centre, slightly above, looking at the centre;
	// the view cone just covers the bounding sphere
	for (size_t i = 0; i < camera; i++)
	{
		const int view = (int)( i * 4 / std::max<size_t>( camera, 1 ) );
		const double a = 0.785398 + 1.570796 * view;
		double fwd[3] = { -std::cos( a ), -0.45, -std::sin( a ) };
		const double fl = std::sqrt( fwd[0] * fwd[0] + fwd[1] * fwd[1] + fwd[2] * fwd[2] );
		for (double& f : fwd) f /= fl;
		const double eye[3] = { c[0] - fwd[0] * ext, c[1] - fwd[1] * ext, c[2] - fwd[2] * ext };
		double right[3] = { -fwd[2], 0, fwd[0] };  // fwd x up, up = y
		const double rl = std::sqrt( right[0] * right[0] + right[2] * right[2] );
		right[0] /= rl, right[2] /= rl;
		const double up[3] = { right[1] * fwd[2] - right[2] * fwd[1], right[2] * fwd[0] - right[0] * fwd[2],
			right[0] * fwd[1] - right[1] * fwd[0] };
		const double sx = rng.Range( -0.6f, 0.6f ), sy = rng.Range( -0.6f, 0.6f );
		ORay r;
		for (int k = 0; k < 3; k++) r.o[k] = (float)eye[k], r.d[k] = (float)( fwd[k] + sx * right[k] + sy * up[k] );
		Normalize( r.d );
		rays.push_back( r );
	}
	// random rays inside the bounds
	for (size_t i = 0; i < inside; i++)
	{
		ORay r;
		for (int k = 0; k < 3; k++) r.o[k] = (float)( b.bmin[k] + ( b.bmax[k] - b.bmin[k] ) * rng.Uniform() );
		RandomUnit( rng, r.d );
		rays.push_back( r );
	}
	// rays leaving surface points
	for (size_t i = 0; i < surface; i++)
	{
		double p[3] = { 0, 0, 0 }, n[3] = { 0, 0, 1 }, nl = 0;
		for (int attempt = 0; attempt < 64; attempt++)
		{
			const size_t t = rng.Below( (uint32_t)triCount );
			const float* v0 = verts + ( t * 3 + 0 ) * vertexStride;
			const float* v1 = verts + ( t * 3 + 1 ) * vertexStride;
			const float* v2 = verts + ( t * 3 + 2 ) * vertexStride;
			double e1[3], e2[3];
			for (int k = 0; k < 3; k++) e1[k] = (double)v1[k] - v0[k], e2[k] = (double)v2[k] - v0[k];
			n[0] = e1[1] * e2[2] - e1[2] * e2[1], n[1] = e1[2] * e2[0] - e1[0] * e2[2], n[2] = e1[0] * e2[1] - e1[1] * e2[0];
			nl = std::sqrt( n[0] * n[0] + n[1] * n[1] + n[2] * n[2] );
			if (!( nl > 0 ) || !std::isfinite( nl )) continue;
			double r1 = rng.Uniform(), r2 = rng.Uniform();
			if (r1 + r2 > 1) r1 = 1 - r1, r2 = 1 - r2;
			for (int k = 0; k < 3; k++) p[k] = v0[k] + r1 * e1[k] + r2 * e2[k];
			break;
		}
		if (!( nl > 0 )) { rays.push_back( rays.empty() ? ORay{ { 0, 0, 0 }, { 0, 0, 1 } } : rays.back() ); continue; }
		const double side = ( rng.Next() & 1 ) ? 1.0 : -1.0;
		for (double& k : n) k = k / nl * side;
		ORay r;
		RandomUnit( rng, r.d );
		if (r.d[0] * n[0] + r.d[1] * n[1] + r.d[2] * n[2] < 0) r.d[0] = -r.d[0], r.d[1] = -r.d[1], r.d[2] = -r.d[2];
		for (int k = 0; k < 3; k++) r.o[k] = (float)( p[k] + n[k] * 1e-4 * ext );
		rays.push_back( r );
	}
	return rays;
}

std::vector<float> OcclusionDistances( const std::vector<OHit>& closest, double extent, uint64_t seed )
{
	Rng rng( seed );
	std::vector<float> d( closest.size() );
	for (size_t i = 0; i < closest.size(); i++)
	{
		const float f = rng.Range( 0.5f, 1.5f );
		d[i] = closest[i].prim != kMiss ? closest[i].t * f : (float)( extent * 2 * rng.Uniform() );
		if (!( d[i] > 0 )) d[i] = (float)( extent * 1e-3 );
	}
	return d;
}

// ---- checking against the oracle ------------------------------------------------------------------

namespace
{

std::string RayText( const ORay& r )
{
	char buf[256];
	std::snprintf( buf, sizeof( buf ), "O=(%.9g, %.9g, %.9g) D=(%.9g, %.9g, %.9g)", r.o[0], r.o[1], r.o[2], r.d[0],
		r.d[1], r.d[2] );
	return buf;
}

std::string HitText( bool hit, double t, uint32_t prim )
{
	if (!hit) return "miss";
	char buf[96];
	std::snprintf( buf, sizeof( buf ), "t=%.9g prim=%u", t, prim );
	return buf;
}

std::string ExactText( const OExact& e )
{
	return "strict{" + HitText( e.tStrict < 1e299, e.tStrict, e.primStrict ) + "} loose{" +
		HitText( e.tLoose < 1e299, e.tLoose, e.primLoose ) + "}";
}

// Disputes resolved in double precision per check call; beyond this the library is clearly off.
size_t DisputeBudget( size_t rays ) { return 500 + rays / 100; }

// The library's barycentrics must reproduce its hit point: v0 + u e1 + v e2 == O + t D.
bool BarycentricsAgree( const TriangleOracle& oracle, const ORay& r, const LibHit& h, double tol )
{
	if (h.prim >= oracle.Count()) return false;
	const double* p = oracle.Tri( h.prim );
	double d2 = 0;
	for (int k = 0; k < 3; k++)
	{
		const double a = p[k] + h.u * ( p[3 + k] - p[k] ) + h.v * ( p[6 + k] - p[k] );
		const double b = (double)r.o[k] + (double)h.t * r.d[k];
		d2 += ( a - b ) * ( a - b );
	}
	return std::isfinite( h.u ) && std::isfinite( h.v ) && std::sqrt( d2 ) <= tol;
}

} // namespace

void CheckReport::Fail( const std::string& line )
{
	failures++;
	if (failures <= 8) details += "  " + line + "\n";
}

std::string CheckReport::Summary() const
{
	std::ostringstream s;
	s << rays << " rays, " << libHits << " library hits, " << oracleHits << " oracle hits, " << primDiffs
	  << " equal-t prim differences, " << disputes << " disputes settled in double, " << failures << " failures";
	if (failures) s << ":\n" << details;
	return s.str();
}

bool CheckOneExact( const TriangleOracle& oracle, const ORay& ray, float tmax, const LibHit& got, const Tolerance& tol,
	std::string* why )
{
	const OExact ex = oracle.Exact( ray, tmax, tol.tolT, tol.eps );
	bool ok;
	if (!got.hit) ok = !( ex.tStrict < 1e299 );
	else
		ok = got.t > 0 && got.t < tmax && got.t >= ex.tLoose - tol.tolT && got.t <= ex.tStrict + tol.tolT &&
			oracle.HitsNear( ray, got.prim, got.t, tol.tolT, tol.eps ) &&
			BarycentricsAgree( oracle, ray, got, 2 * tol.tolT + 2 * tol.eps );
	if (!ok && why)
		*why = RayText( ray ) + " tmax=" + std::to_string( tmax ) + ": library " + HitText( got.hit, got.t, got.prim ) +
			" (u=" + std::to_string( got.u ) + " v=" + std::to_string( got.v ) + "), exact " + ExactText( ex );
	return ok;
}

void CheckClosest( const TriangleOracle& oracle, const std::vector<ORay>& rays, float tmax,
	const std::vector<OHit>& expected, const std::vector<LibHit>& got, const Tolerance& tol, CheckReport& report )
{
	const size_t budget = DisputeBudget( rays.size() );
	size_t settled = 0;
	for (size_t i = 0; i < rays.size(); i++)
	{
		report.rays++;
		const OHit& o = expected[i];
		const LibHit& l = got[i];
		const bool oh = o.prim != kMiss;
		report.libHits += l.hit, report.oracleHits += oh;
		if (l.hit && ( !( l.t > 0 ) || !( l.t < tmax ) || l.prim >= oracle.Count() ))
		{
			report.Fail( "ray " + std::to_string( i ) + " " + RayText( rays[i] ) + ": library reports an impossible hit " +
				HitText( true, l.t, l.prim ) );
			continue;
		}
		if (!oh && !l.hit) continue;
		if (oh && l.hit && std::fabs( (double)o.t - l.t ) <= tol.tolT)
		{
			if (l.prim != o.prim)
			{
				report.primDiffs++;
				if (!oracle.HitsNear( rays[i], l.prim, l.t, tol.tolT, tol.eps ))
				{
					report.Fail( "ray " + std::to_string( i ) + " " + RayText( rays[i] ) + ": library " +
						HitText( true, l.t, l.prim ) + " but that prim is not hit there; oracle " + HitText( true, o.t, o.prim ) );
					continue;
				}
			}
			if (!BarycentricsAgree( oracle, rays[i], l, 2 * tol.tolT + 2 * tol.eps ))
				report.Fail( "ray " + std::to_string( i ) + " " + RayText( rays[i] ) + ": library " + HitText( true, l.t, l.prim ) +
					" has barycentrics u=" + std::to_string( l.u ) + " v=" + std::to_string( l.v ) +
					" that do not reproduce the hit point" );
			continue;
		}
		// disputed: settle in double precision
		report.disputes++;
		if (++settled > budget)
		{
			report.Fail( "ray " + std::to_string( i ) + " " + RayText( rays[i] ) + ": more than " + std::to_string( budget ) +
				" disputes; library " + HitText( l.hit, l.t, l.prim ) + ", oracle " + HitText( oh, o.t, o.prim ) );
			continue;
		}
		std::string why;
		if (!CheckOneExact( oracle, rays[i], tmax, l, tol, &why ))
			report.Fail( "ray " + std::to_string( i ) + " " + why + "; float oracle " + HitText( oh, o.t, o.prim ) );
	}
}

void CheckOccluded( const TriangleOracle& oracle, const std::vector<ORay>& rays, const std::vector<float>& occT,
	const std::vector<OHit>& closest, const std::vector<uint8_t>& got, const Tolerance& tol, CheckReport& report )
{
	const size_t budget = DisputeBudget( rays.size() );
	size_t settled = 0;
	for (size_t i = 0; i < rays.size(); i++)
	{
		report.rays++;
		const bool expect = closest[i].prim != kMiss && closest[i].t < occT[i];
		report.oracleHits += expect, report.libHits += got[i];
		if (expect == ( got[i] != 0 )) continue;
		report.disputes++;
		const std::string head = "ray " + std::to_string( i ) + " " + RayText( rays[i] ) + " occlusion distance " +
			std::to_string( occT[i] ) + ": library says " + ( got[i] ? "occluded" : "not occluded" );
		if (++settled > budget) { report.Fail( head + " (dispute budget exhausted)" ); continue; }
		const OExact ex = oracle.Exact( rays[i], occT[i], tol.tolT, tol.eps );
		const bool mustBlock = ex.tStrict < 1e299, mayBlock = ex.tLoose < 1e299;
		if (got[i] ? !mayBlock : mustBlock) report.Fail( head + ", exact " + ExactText( ex ) );
	}
}

bool IdenticalHits( const std::vector<LibHit>& a, const std::vector<LibHit>& b, std::string* why )
{
	if (a.size() != b.size())
	{
		if (why) *why = "different ray counts";
		return false;
	}
	for (size_t i = 0; i < a.size(); i++)
	{
		const LibHit &x = a[i], &y = b[i];
		if (x.hit == y.hit && ( !x.hit || ( x.prim == y.prim && x.t == y.t && x.u == y.u && x.v == y.v ) )) continue;
		if (why)
		{
			char buf[256];
			std::snprintf( buf, sizeof( buf ), "ray %zu: (%s t=%.9g prim=%u u=%.9g v=%.9g) vs (%s t=%.9g prim=%u u=%.9g v=%.9g)",
				i, x.hit ? "hit" : "miss", x.t, x.prim, x.u, x.v, y.hit ? "hit" : "miss", y.t, y.prim, y.u, y.v );
			*why = buf;
		}
		return false;
	}
	return true;
}

// ---- the tree ------------------------------------------------------------------------------------------

namespace
{

double HalfArea( const tinybvh::BVH::BVHNode& n )
{
	const double x = (double)n.aabbMax.x - n.aabbMin.x, y = (double)n.aabbMax.y - n.aabbMin.y,
		z = (double)n.aabbMax.z - n.aabbMin.z;
	return x * y + y * z + z * x;
}

bool Inside( const tinybvh::BVH::BVHNode& c, const tinybvh::BVH::BVHNode& p )
{
	return c.aabbMin.x >= p.aabbMin.x && c.aabbMin.y >= p.aabbMin.y && c.aabbMin.z >= p.aabbMin.z &&
		c.aabbMax.x <= p.aabbMax.x && c.aabbMax.y <= p.aabbMax.y && c.aabbMax.z <= p.aabbMax.z;
}

std::string NodeText( const tinybvh::BVH::BVHNode& n )
{
	char buf[200];
	std::snprintf( buf, sizeof( buf ), "[(%g %g %g)-(%g %g %g) leftFirst=%u triCount=%u]", n.aabbMin.x, n.aabbMin.y,
		n.aabbMin.z, n.aabbMax.x, n.aabbMax.y, n.aabbMax.z, n.leftFirst, n.triCount );
	return buf;
}

} // namespace

TreeWalk WalkTree( const tinybvh::BVH& bvh, bool checkTriangles )
{
	TreeWalk w;
	w.refs.assign( bvh.triCount, 0 );
	const auto fail = [&]( const std::string& e ) {
		if (w.ok) w.ok = false, w.error = e;
	};
	if (bvh.bvhNode == nullptr || bvh.usedNodes == 0)
	{
		if (bvh.idxCount != 0) fail( "no nodes but idxCount > 0" );
		return w;
	}
	w.subtreePrims.assign( bvh.usedNodes, 0 );
	const tinybvh::BVH::BVHNode& root = bvh.bvhNode[0];
	if (bvh.idxCount == 0)
	{
		// the documented empty tree: a root that is counted as a node but holds nothing
		w.nodes = 1;
		if (root.triCount != 0) fail( "empty tree whose root claims " + std::to_string( root.triCount ) + " prims" );
		return w;
	}
	const double rootArea = HalfArea( root );
	std::vector<uint8_t> seen( bvh.usedNodes, 0 );
	struct Item { uint32_t node, depth; };
	std::vector<Item> stack = { { 0, 0 } };
	std::vector<uint32_t> order;  // pre-order, to sum subtree prims afterwards
	while (!stack.empty() && w.ok)
	{
		const Item it = stack.back();
		stack.pop_back();
		if (it.node >= bvh.usedNodes) { fail( "node index " + std::to_string( it.node ) + " >= usedNodes" ); break; }
		if (it.node == 1) { fail( "node 1 is referenced (documented as unused)" ); break; }
		if (seen[it.node]) { fail( "node " + std::to_string( it.node ) + " reached twice" ); break; }
		seen[it.node] = 1;
		order.push_back( it.node );
		w.nodes++;
		w.maxDepth = std::max( w.maxDepth, it.depth );
		const tinybvh::BVH::BVHNode& n = bvh.bvhNode[it.node];
		const double area = rootArea > 0 ? HalfArea( n ) / rootArea : 1.0;
		if (n.isLeaf())
		{
			w.leaves++;
			w.sah += bvh.c_int * n.triCount * area;
			if ((uint64_t)n.leftFirst + n.triCount > bvh.idxCount)
			{
				fail( "leaf " + std::to_string( it.node ) + " " + NodeText( n ) + " runs past idxCount " + std::to_string( bvh.idxCount ) );
				break;
			}
			for (uint32_t j = n.leftFirst; j < n.leftFirst + n.triCount; j++)
			{
				const uint32_t p = bvh.primIdx[j];
				if (p >= bvh.triCount) { fail( "primIdx[" + std::to_string( j ) + "] = " + std::to_string( p ) + " >= triCount" ); break; }
				w.refs[p]++, w.prims++;
				if (!checkTriangles || !bvh.verts) continue;
				for (int c = 0; c < 3; c++)
				{
					const uint32_t vi = bvh.vertIdx ? bvh.vertIdx[p * 3 + c] : p * 3 + c;
					float f[3];  // (a packed slice is only 4-byte aligned: no bvhvec4 reference)
					memcpy( f, bvh.verts.data + (size_t)bvh.verts.stride * vi, 12 );
					const tinybvh::bvhvec3 v( f[0], f[1], f[2] );
					if (v.x < n.aabbMin.x || v.y < n.aabbMin.y || v.z < n.aabbMin.z || v.x > n.aabbMax.x ||
						v.y > n.aabbMax.y || v.z > n.aabbMax.z)
						fail( "leaf " + std::to_string( it.node ) + " " + NodeText( n ) + " does not contain vertex " +
							std::to_string( c ) + " of prim " + std::to_string( p ) );
				}
			}
			w.subtreePrims[it.node] = n.triCount;
		}
		else
		{
			w.interior++;
			w.sah += bvh.c_trav * area;
			const uint32_t l = n.leftFirst;
			if ((uint64_t)l + 1 >= bvh.usedNodes || l < 2)
			{
				fail( "interior node " + std::to_string( it.node ) + " " + NodeText( n ) + " has children outside [2, usedNodes)" );
				break;
			}
			for (uint32_t c = l; c <= l + 1; c++)
				if (!Inside( bvh.bvhNode[c], n ))
					fail( "child " + std::to_string( c ) + " " + NodeText( bvh.bvhNode[c] ) + " is not inside its parent " +
						std::to_string( it.node ) + " " + NodeText( n ) );
			stack.push_back( { l + 1, it.depth + 1 } );
			stack.push_back( { l, it.depth + 1 } );
		}
	}
	for (size_t k = order.size(); k-- > 0;)
	{
		const tinybvh::BVH::BVHNode& n = bvh.bvhNode[order[k]];
		if (!n.isLeaf()) w.subtreePrims[order[k]] = w.subtreePrims[n.leftFirst] + w.subtreePrims[n.leftFirst + 1];
	}
	return w;
}

::testing::AssertionResult SameTree( const tinybvh::BVH& a, const tinybvh::BVH& b )
{
	if (a.usedNodes != b.usedNodes || a.idxCount != b.idxCount || a.triCount != b.triCount)
		return ::testing::AssertionFailure() << "usedNodes " << a.usedNodes << " vs " << b.usedNodes << ", idxCount "
											 << a.idxCount << " vs " << b.idxCount << ", triCount " << a.triCount << " vs " << b.triCount;
	for (uint32_t i = 0; i < a.usedNodes; i++)
		if (i != 1 && std::memcmp( &a.bvhNode[i], &b.bvhNode[i], sizeof( tinybvh::BVH::BVHNode ) ) != 0)
			return ::testing::AssertionFailure() << "first difference at node " << i;
	for (uint32_t i = 0; i < a.idxCount; i++)
		if (a.primIdx[i] != b.primIdx[i]) return ::testing::AssertionFailure() << "primIdx differs first at " << i;
	return ::testing::AssertionSuccess();
}

::testing::AssertionResult ValidBVH( const tinybvh::BVH& bvh, const std::vector<uint8_t>* inTree, bool checkTriangles )
{
	std::string why;
	if (!bvh.Validate( &why )) return ::testing::AssertionFailure() << "Validate() failed: " << why;
	const TreeWalk w = WalkTree( bvh, checkTriangles );
	if (!w.ok) return ::testing::AssertionFailure() << "tree walk: " << w.error;
	if (w.maxDepth > TINYBVH_MAX_DEPTH)
		return ::testing::AssertionFailure() << "depth " << w.maxDepth << " > TINYBVH_MAX_DEPTH " << TINYBVH_MAX_DEPTH;
	if (bvh.NodeCount() != (int32_t)w.nodes)
		return ::testing::AssertionFailure() << "NodeCount() " << bvh.NodeCount() << ", walk " << w.nodes;
	if (bvh.LeafCount() != (int32_t)w.leaves)
		return ::testing::AssertionFailure() << "LeafCount() " << bvh.LeafCount() << ", walk " << w.leaves;
	if (bvh.PrimCount( 0 ) != (int32_t)bvh.idxCount || w.prims != bvh.idxCount)
		return ::testing::AssertionFailure() << "PrimCount(0) " << bvh.PrimCount( 0 ) << ", idxCount " << bvh.idxCount
											 << ", walk " << w.prims;
	for (uint32_t p = 0; p < bvh.triCount; p++)
	{
		const uint32_t want = ( inTree == nullptr || ( *inTree )[p] ) ? 1 : 0;
		if (w.refs[p] != want)
			return ::testing::AssertionFailure() << "prim " << p << " referenced " << w.refs[p] << " times, expected " << want;
	}
	return ::testing::AssertionSuccess();
}

int ThreadCount()
{
	std::error_code ec;
	int n = 0;
	for (std::filesystem::directory_iterator it( "/proc/self/task", ec ), end; !ec && it != end; it.increment( ec )) n++;
	return ec ? -1 : n;
}

const tinybvh::BVH& MalformedTestSource( tinybvh::Ray& ray )
{
	static const std::vector<float> verts = GridCube( 8 ).Flat4();
	static const tinybvh::BVH good = [] {
		tinybvh::BVH b;
		b.Build( (const tinybvh::bvhvec4*)verts.data(), (uint32_t)( verts.size() / 12 ) );
		return b;
	}();
	ray = tinybvh::Ray( tinybvh::bvhvec3( 0.5f, 0.5f, -2 ), tinybvh::bvhvec3( 0, 0, 1 ) );
	return good;
}

// ---- a layout against the plain BVH ----------------------------------------------------------------

std::string LayoutDiff::Summary() const
{
	char s[200];
	snprintf( s, sizeof( s ), "%zu rays: %zu hit/miss, %zu |dt| > tol, %zu occlusion differ (%zu other prim at the same t)", rays,
		hitMiss, tDiff, occDiff, primDiff );
	return s + ( first.empty() ? std::string() : "; first: " + first );
}

LayoutDiff CompareLayout( const std::vector<ORay>& rays, const std::vector<LibHit>& ref, const std::vector<uint8_t>& refOcc,
	const std::vector<LibHit>& got, const std::vector<uint8_t>& occ, double tolT )
{
	LayoutDiff d;
	d.rays = rays.size();
	for (size_t i = 0; i < rays.size(); i++)
	{
		const LibHit &a = ref[i], &b = got[i];
		bool bad = false;
		if (a.hit != b.hit) d.hitMiss++, bad = true;
		else if (a.hit && std::fabs( (double)a.t - b.t ) > tolT) d.tDiff++, bad = true;
		else if (a.hit && a.prim != b.prim) d.primDiff++;
		if (occ[i] != refOcc[i]) d.occDiff++, bad = true;
		if (bad && d.first.empty())
		{
			char s[240];
			const ORay& r = rays[i];
			snprintf( s, sizeof( s ), "ray %zu O (%.9g %.9g %.9g) D (%.9g %.9g %.9g): BVH %d t %.9g prim %u occ %d, layout %d t %.9g prim %u occ %d",
				i, r.o[0], r.o[1], r.o[2], r.d[0], r.d[1], r.d[2], a.hit, a.t, a.prim, refOcc[i], b.hit, b.t, b.prim, occ[i] );
			d.first = s;
		}
	}
	return d;
}

} // namespace tbt
