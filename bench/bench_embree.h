// bench_embree.h - Embree 3 for tinybvh_bench: devices that count their memory, scenes committed at
// a chosen build quality, and Embree's generic builder rtcBuildBVH writing a binary tree in
// tinybvh's node format so that its SAH, EPO and RRS are computed with exactly our formulas.
#pragma once

#include "bench.h"

#include <embree3/rtcore.h>
#include <embree3/rtcore_builder.h>

#include <atomic>

namespace bench
{

/// Bytes Embree holds on all devices made by NewDevice (its memory monitor callback).
extern std::atomic<int64_t> g_embreeBytes;
/// Set by the error callback of every device made by NewDevice.
extern std::atomic<bool> g_embreeFailed;

/// threads 0: Embree's default (all hardware threads), else "threads=N". Embree with TBB applies
/// the largest thread count of all live devices: release one device before making the next.
RTCDevice NewDevice( unsigned threads );

/// The mesh as one indexed triangle geometry (buffers shared with the mesh), quality set, not committed.
RTCScene NewScene( RTCDevice device, const tbx::Mesh& mesh, RTCBuildQuality quality );

/// rtcBuildBVH with a binary tree (maxBranchingFactor 2), our SAH costs and leaves of up to maxLeaf
/// primitives. quality MEDIUM: binned SAH; HIGH: binned SAH with spatial splits (the triangle is
/// clipped against the split boxes, primitive array twice the triangle count).
class EmbreeTreeBuilder
{
public:
	explicit EmbreeTreeBuilder( RTCDevice device );
	~EmbreeTreeBuilder();
	/// Builds (the timed part: filling the primitive array and rtcBuildBVH); false on failure.
	bool Build( const tbx::Mesh& mesh, RTCBuildQuality quality, uint32_t maxLeaf );
	/// The last tree in tinybvh's format: root 0, node 1 unused, children side by side.
	void Convert( std::vector<tinybvh::BVH::BVHNode>& nodes, std::vector<uint32_t>& primIdx ) const;
private:
	RTCBVH bvh = nullptr;
	void* root = nullptr;
	std::vector<RTCBuildPrimitive> prims;
};

} // namespace bench
