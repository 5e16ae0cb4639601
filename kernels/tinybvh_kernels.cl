// tinybvh_kernels.cl - batch entry points for the GPU layouts of tiny_bvh.h: one work item per ray
// of a GPURay buffer. trace_<layout> writes the closest hit (GPUHit; a miss keeps t = tmax and
// prim = 0xFFFFFFFF), occluded_<layout> writes 1 where anything is hit before tmax, else 0; the
// TLAS_GPU pair (trace_tlas / occluded_tlas) at the end writes GPUInstHit (the hit and its instance).
// The traversals themselves are the shared [gpu.shared.trav] block of tiny_bvh.h (closest and
// any hit share one body; the CPU reference Intersect of each layout runs the same code).
// Rays with a NaN/inf component or a zero direction miss.

// Starts the query of ray i: the hit record at "no hit yet", and whether the ray can hit at all.
static inline int tinybvh_start( __global const GPURay* rays, const uint i, GPUQuery* q, GPUHit* hit )
{
	const GPURay r = rays[i];
	hit->t = r.tmax, hit->u = 0, hit->v = 0, hit->prim = 0xffffffffu;
	return tinybvh_gpu_setup( r.ox, r.oy, r.oz, r.dx, r.dy, r.dz, q );
}

// The two kernels of a layout; CALL( q, anyHit, hit ) runs its traversal on the layout arguments.
#define TINYBVH_KERNEL_PAIR( name, CALL, ... )                                                                   \
	__kernel void trace_##name( __VA_ARGS__, __global const GPURay* rays, __global GPUHit* hits, const uint count ) \
	{                                                                                                             \
		const uint i = (uint)get_global_id( 0 );                                                                 \
		if (i >= count) return;                                                                                   \
		GPUQuery q;                                                                                               \
		GPUHit hit;                                                                                               \
		if (tinybvh_start( rays, i, &q, &hit )) CALL( &q, 0, &hit );                                              \
		hits[i] = hit;                                                                                            \
	}                                                                                                             \
	__kernel void occluded_##name( __VA_ARGS__, __global const GPURay* rays, __global uint* occluded, const uint count ) \
	{                                                                                                             \
		const uint i = (uint)get_global_id( 0 );                                                                 \
		if (i >= count) return;                                                                                   \
		GPUQuery q;                                                                                               \
		GPUHit hit;                                                                                               \
		if (tinybvh_start( rays, i, &q, &hit )) CALL( &q, 1, &hit );                                              \
		occluded[i] = hit.prim != 0xffffffffu ? 1u : 0u;                                                          \
	}

#define TINYBVH_CALL_BVH2( q, any, hit ) tinybvh_gpu_trace_bvh2( nodes, tris, q, any, hit )
#define TINYBVH_CALL_BVH4( q, any, hit ) tinybvh_gpu_trace_bvh4( data, q, any, hit )
#define TINYBVH_CALL_CWBVH( q, any, hit ) tinybvh_gpu_trace_cwbvh( nodes, tris, q, any, hit )

// BVH_GPU: nodes (GPUNode2), triangles in leaf order.
TINYBVH_KERNEL_PAIR( bvh_gpu, TINYBVH_CALL_BVH2, __global const GPUNode2* nodes, __global const GPUTriangle* tris )
// BVH4_GPU: one buffer of 16-byte blocks (nodes and their triangles).
TINYBVH_KERNEL_PAIR( bvh4_gpu, TINYBVH_CALL_BVH4, __global const float* data )
// BVH8_CWBVH: nodes (GPUNodeCW), triangles.
TINYBVH_KERNEL_PAIR( cwbvh, TINYBVH_CALL_CWBVH, __global const GPUNodeCW* nodes, __global const GPUTriangle* tris )

// TLAS_GPU: the TLAS nodes, the instances in leaf order, the GPUBLAS table and the shared block
// buffer of every BLAS's nodes and triangles. trace_tlas writes GPUInstHit (the hit and its
// instance); occluded_tlas 1 / 0 per ray. GPURay::mask selects instances (BLASInstance::mask).
#define TINYBVH_TLAS_ARGS __global const GPUNode2* tlasNodes, __global const GPUInstance* instances, \
	__global const GPUBLAS* blases, __global const float* blasData, __global const GPURay* rays

// Ray i through the TLAS: *inst the instance hit (0xFFFFFFFF: none).
static inline void tinybvh_tlas_query( TINYBVH_TLAS_ARGS, const uint i, const int anyHit, GPUHit* hit, uint* inst )
{
	GPUQuery q;
	const float o[3] = { rays[i].ox, rays[i].oy, rays[i].oz }, d[3] = { rays[i].dx, rays[i].dy, rays[i].dz };
	*inst = 0xffffffffu;
	if (tinybvh_start( rays, i, &q, hit ))
		tinybvh_gpu_trace_tlas( tlasNodes, instances, blases, blasData, o, d, rays[i].mask, &q, anyHit, hit, inst );
}
__kernel void trace_tlas( TINYBVH_TLAS_ARGS, __global GPUInstHit* hits, const uint count )
{
	const uint i = (uint)get_global_id( 0 );
	if (i >= count) return;
	GPUInstHit h;
	h.pad[0] = h.pad[1] = h.pad[2] = 0;
	tinybvh_tlas_query( tlasNodes, instances, blases, blasData, rays, i, 0, &h.hit, &h.inst );
	hits[i] = h;
}
__kernel void occluded_tlas( TINYBVH_TLAS_ARGS, __global uint* occluded, const uint count )
{
	const uint i = (uint)get_global_id( 0 );
	if (i >= count) return;
	GPUHit hit;
	uint inst;
	tinybvh_tlas_query( tlasNodes, instances, blases, blasData, rays, i, 1, &hit, &inst );
	occluded[i] = inst != 0xffffffffu ? 1u : 0u;
}
