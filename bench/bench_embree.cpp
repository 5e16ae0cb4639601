// bench_embree.cpp - see bench_embree.h.
#include "bench_embree.h"

#include <algorithm>
#include <cstdio>
#include <string>

namespace bench
{

std::atomic<int64_t> g_embreeBytes{ 0 };
std::atomic<bool> g_embreeFailed{ false };

namespace
{

void OnError( void*, RTCError code, const char* message )
{
	std::fprintf( stderr, "embree error %d: %s\n", (int)code, message ? message : "" );
	g_embreeFailed = true;
}

bool OnMemory( void*, ssize_t bytes, bool )
{
	g_embreeBytes += (int64_t)bytes;
	return true;
}

// ---- the node tree rtcBuildBVH writes through its callbacks
struct Node
{
	bool leaf;
	uint32_t count;        // interior: children (2); leaf: primitives, stored right after the struct
	RTCBounds bounds[2];   // interior: the children's boxes; leaf: [0] = its own box
	Node* child[2];
	uint32_t* Prims() { return (uint32_t*)( this + 1 ); }
	const uint32_t* Prims() const { return (const uint32_t*)( this + 1 ); }
};

void* CreateNode( RTCThreadLocalAllocator alloc, unsigned int childCount, void* )
{
	Node* n = (Node*)rtcThreadLocalAlloc( alloc, sizeof( Node ), 16 );
	n->leaf = false, n->count = childCount, n->child[0] = n->child[1] = nullptr;
	return n;
}

void SetChildren( void* node, void** children, unsigned int childCount, void* )
{
	for (unsigned int i = 0; i < childCount && i < 2; i++) ( (Node*)node )->child[i] = (Node*)children[i];
}

void SetBounds( void* node, const RTCBounds** bounds, unsigned int childCount, void* )
{
	for (unsigned int i = 0; i < childCount && i < 2; i++) ( (Node*)node )->bounds[i] = *bounds[i];
}

void* CreateLeaf( RTCThreadLocalAllocator alloc, const RTCBuildPrimitive* prims, size_t count, void* )
{
	Node* n = (Node*)rtcThreadLocalAlloc( alloc, sizeof( Node ) + sizeof( uint32_t ) * count, 16 );
	n->leaf = true, n->count = (uint32_t)count;
	RTCBounds& b = n->bounds[0];
	b.lower_x = b.lower_y = b.lower_z = 1e30f, b.upper_x = b.upper_y = b.upper_z = -1e30f;
	for (size_t i = 0; i < count; i++)
	{
		const RTCBuildPrimitive& p = prims[i];
		b.lower_x = std::min( b.lower_x, p.lower_x ), b.upper_x = std::max( b.upper_x, p.upper_x );
		b.lower_y = std::min( b.lower_y, p.lower_y ), b.upper_y = std::max( b.upper_y, p.upper_y );
		b.lower_z = std::min( b.lower_z, p.lower_z ), b.upper_z = std::max( b.upper_z, p.upper_z );
		n->Prims()[i] = p.primID;
	}
	return n;
}

bvhvec3 Lo( const RTCBounds& b ) { return bvhvec3( b.lower_x, b.lower_y, b.lower_z ); }
bvhvec3 Hi( const RTCBounds& b ) { return bvhvec3( b.upper_x, b.upper_y, b.upper_z ); }

// Spatial split of one primitive reference: the triangle clipped to each side of the plane, within
// the reference's current box.
void SplitPrimitive( const RTCBuildPrimitive* p, unsigned int dim, float pos, RTCBounds* left, RTCBounds* right, void* user )
{
	const tbx::Mesh& mesh = *(const tbx::Mesh*)user;
	bvhvec3 tri[3], poly[9];
	for (int k = 0; k < 3; k++) tri[k] = bvhvec3( mesh.tris[3 * (size_t)p->primID + k] );
	const bvhvec3 lo( p->lower_x, p->lower_y, p->lower_z ), hi( p->upper_x, p->upper_y, p->upper_z );
	for (int side = 0; side < 2; side++)
	{
		bvhvec3 slo = lo, shi = hi;
		if (side == 0) shi[dim] = std::min( shi[dim], pos ); else slo[dim] = std::max( slo[dim], pos );
		const int n = ClipTriangleToBox( tri, slo, shi, poly );
		bvhvec3 blo = slo, bhi = shi;  // nothing left (rounding): the side's box, flat at the plane
		if (n > 0)
		{
			blo = bvhvec3( 1e30f ), bhi = bvhvec3( -1e30f );
			for (int i = 0; i < n; i++) blo = tinybvh::tinybvh_min( blo, poly[i] ), bhi = tinybvh::tinybvh_max( bhi, poly[i] );
			blo = tinybvh::tinybvh_max( blo, slo ), bhi = tinybvh::tinybvh_min( bhi, shi );
		}
		else blo[dim] = bhi[dim] = pos;
		RTCBounds& b = side == 0 ? *left : *right;
		b.lower_x = blo.x, b.lower_y = blo.y, b.lower_z = blo.z, b.upper_x = bhi.x, b.upper_y = bhi.y, b.upper_z = bhi.z;
		b.align0 = b.align1 = 0;
	}
}

} // namespace

RTCDevice NewDevice( unsigned threads )
{
	const std::string config = threads > 0 ? "threads=" + std::to_string( threads ) : "";
	RTCDevice d = rtcNewDevice( config.empty() ? nullptr : config.c_str() );
	if (d == nullptr)
	{
		std::fprintf( stderr, "rtcNewDevice(\"%s\") failed: error %d\n", config.c_str(), (int)rtcGetDeviceError( nullptr ) );
		g_embreeFailed = true;
		return nullptr;
	}
	rtcSetDeviceErrorFunction( d, OnError, nullptr );
	rtcSetDeviceMemoryMonitorFunction( d, OnMemory, nullptr );
	return d;
}

RTCScene NewScene( RTCDevice device, const tbx::Mesh& mesh, RTCBuildQuality quality )
{
	RTCScene scene = rtcNewScene( device );
	rtcSetSceneFlags( scene, RTC_SCENE_FLAG_NONE );  // not robust, not compact, not dynamic: Embree's fastest
	rtcSetSceneBuildQuality( scene, quality );
	RTCGeometry g = rtcNewGeometry( device, RTC_GEOMETRY_TYPE_TRIANGLE );
	rtcSetSharedGeometryBuffer( g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, mesh.positions.data(), 0,
		sizeof( bvhvec4 ), mesh.positions.size() );
	rtcSetSharedGeometryBuffer( g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, mesh.indices.data(), 0,
		3 * sizeof( uint32_t ), mesh.triCount );
	rtcSetGeometryBuildQuality( g, quality );
	rtcCommitGeometry( g );
	rtcAttachGeometry( scene, g );
	rtcReleaseGeometry( g );
	return scene;
}

EmbreeTreeBuilder::EmbreeTreeBuilder( RTCDevice device ) { bvh = rtcNewBVH( device ); }
EmbreeTreeBuilder::~EmbreeTreeBuilder() { if (bvh) rtcReleaseBVH( bvh ); }

bool EmbreeTreeBuilder::Build( const tbx::Mesh& mesh, RTCBuildQuality quality, uint32_t maxLeaf )
{
	const bool split = quality == RTC_BUILD_QUALITY_HIGH;
	prims.resize( split ? 2 * (size_t)mesh.triCount : mesh.triCount );
	const bvhvec4* t = mesh.tris.data();
	for (uint32_t i = 0; i < mesh.triCount; i++, t += 3)
	{
		RTCBuildPrimitive& p = prims[i];
		p.lower_x = std::min( { t[0].x, t[1].x, t[2].x } ), p.upper_x = std::max( { t[0].x, t[1].x, t[2].x } );
		p.lower_y = std::min( { t[0].y, t[1].y, t[2].y } ), p.upper_y = std::max( { t[0].y, t[1].y, t[2].y } );
		p.lower_z = std::min( { t[0].z, t[1].z, t[2].z } ), p.upper_z = std::max( { t[0].z, t[1].z, t[2].z } );
		p.geomID = 0, p.primID = i;
	}
	RTCBuildArguments a = rtcDefaultBuildArguments();
	a.buildQuality = quality;
	a.maxBranchingFactor = 2;            // binary, like tinybvh's canonical BVH
	a.maxDepth = TINYBVH_MAX_DEPTH;
	a.sahBlockSize = 1;                  // cost per primitive, not per block of primitives
	a.minLeafSize = 1;
	a.maxLeafSize = maxLeaf;
	a.traversalCost = (float)C_TRAV;
	a.intersectionCost = (float)C_INT;
	a.bvh = bvh;
	a.primitives = prims.data();
	a.primitiveCount = mesh.triCount;
	a.primitiveArrayCapacity = prims.size();
	a.createNode = CreateNode;
	a.setNodeChildren = SetChildren;
	a.setNodeBounds = SetBounds;
	a.createLeaf = CreateLeaf;
	a.splitPrimitive = split ? SplitPrimitive : nullptr;
	a.userPtr = (void*)&mesh;
	root = rtcBuildBVH( &a );
	return root != nullptr;
}

void EmbreeTreeBuilder::Convert( std::vector<tinybvh::BVH::BVHNode>& nodes, std::vector<uint32_t>& primIdx ) const
{
	nodes.assign( 2, tinybvh::BVH::BVHNode() ), primIdx.clear();
	const Node* r = (const Node*)root;
	if (r == nullptr) return;
	auto place = [&]( const Node* n, bvhvec3 lo, bvhvec3 hi, uint32_t slot, auto&& self ) -> void
	{
		tinybvh::BVH::BVHNode& out = nodes[slot];
		out.aabbMin = lo, out.aabbMax = hi;
		if (n->leaf)
		{
			out.leftFirst = (uint32_t)primIdx.size(), out.triCount = n->count;
			for (uint32_t i = 0; i < n->count; i++) primIdx.push_back( n->Prims()[i] );
			return;
		}
		const uint32_t pair = (uint32_t)nodes.size();
		nodes[slot].leftFirst = pair, nodes[slot].triCount = 0;
		nodes.resize( pair + 2 );  // (invalidates out)
		for (int c = 0; c < 2; c++) self( n->child[c], Lo( n->bounds[c] ), Hi( n->bounds[c] ), pair + c, self );
	};
	bvhvec3 lo = Lo( r->bounds[0] ), hi = Hi( r->bounds[0] );
	if (!r->leaf) lo = tinybvh::tinybvh_min( lo, Lo( r->bounds[1] ) ), hi = tinybvh::tinybvh_max( hi, Hi( r->bounds[1] ) );
	place( r, lo, hi, 0, place );
}

} // namespace bench
