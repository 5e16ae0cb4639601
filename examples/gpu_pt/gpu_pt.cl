// gpu_pt.cl - the wavefront path tracer's own kernels (examples/gpu_pt). Built after the library's
// program (kernels/tinybvh_prelude.cl, the shared blocks of tiny_bvh.h, kernels/tinybvh_kernels.cl),
// so it calls the TLAS traversal of tiny_bvh.h directly; the "extend" step is the library's own
// trace_tlas kernel. One sample of every pixel goes through the stages as one wave:
//   generate  camera rays (jittered in the pixel) and path states, one per pixel
//   extend    trace_tlas: the closest hit of every live path (GPUInstHit)
//   shade     misses add the sky; hits emit a shadow ray towards the sun (next-event estimation) and
//             a cosine-distributed bounce; both are appended to compacted queues (atomic counters)
//   connect   the shadow rays (any hit through the TLAS); unblocked ones add their contribution
//   finalize  accumulated radiance / samples -> tone mapped 8-bit RGBA
// Materials: one diffuse albedo per instance. Every path writes only its own pixel per wave, so the
// accumulation needs no atomics.

// A path (or a shadow ray's contribution): throughput (or radiance) and its pixel.
typedef struct PathState
{
	float r, g, b;
	uint pixel;
} PathState;

// Per instance, indexed by the instance index a hit reports: the rows of the world-to-object matrix
// (normals go to world space with its transpose), the albedo, and where the face normals of its
// BLAS start in the normal buffer (a hit's prim is the index of the triangle in its BLAS).
typedef struct InstanceShading
{
	float inv[12];
	float albedo[4];
	uint normalBase, pad[3];
} InstanceShading;

// The light: sun direction (unit, towards the sun) and irradiance, sky radiance, ray offset.
typedef struct Light
{
	float dir[4];
	float sun[4];
	float sky[4];
} Light;

static inline uint pt_hash( uint x )
{
	x ^= x >> 16, x *= 0x7feb352du, x ^= x >> 15, x *= 0x846ca68bu, x ^= x >> 16;
	return x;
}
static inline float pt_random( uint* seed )
{
	*seed = pt_hash( *seed );
	return (float)( *seed >> 8 ) * ( 1.0f / 16777216.0f );
}

// cam: eye, forward, right (half width), down (half height), 4 floats each.
__kernel void generate( const uint width, const uint height, const uint sample, __global const float* cam, __global GPURay* rays,
	__global PathState* paths )
{
	const uint i = (uint)get_global_id( 0 );
	if (i >= width * height) return;
	uint seed = pt_hash( i * 9781u + sample * 6271u + 17u );
	const float sx = ( (float)( i % width ) + pt_random( &seed ) ) / (float)width * 2 - 1;
	const float sy = ( (float)( i / width ) + pt_random( &seed ) ) / (float)height * 2 - 1;
	float d[3];
	for (int a = 0; a < 3; a++) d[a] = cam[4 + a] + cam[8 + a] * sx + cam[12 + a] * sy;
	const float len = sqrt( d[0] * d[0] + d[1] * d[1] + d[2] * d[2] );
	GPURay r = { cam[0], cam[1], cam[2], 1e30f, d[0] / len, d[1] / len, d[2] / len, 0xffffffffu };
	rays[i] = r;
	PathState p = { 1, 1, 1, i };
	paths[i] = p;
}

__kernel void shade( __global const GPURay* rays, __global const GPUInstHit* hits, __global const PathState* paths, const uint count,
	const uint depth, const uint maxDepth, const uint sample, const float eps, __global const float* normals,
	__global const InstanceShading* shading, __global const Light* light, __global GPURay* nextRays, __global PathState* nextPaths,
	__global GPURay* shadowRays, __global PathState* shadowPaths, __global uint* counters, __global float* accum )
{
	const uint i = (uint)get_global_id( 0 );
	if (i >= count) return;
	const GPURay r = rays[i];
	const GPUInstHit h = hits[i];
	const PathState p = paths[i];
	__global float* acc = accum + 4 * (size_t)p.pixel;
	if (h.hit.prim == 0xffffffffu)  // escaped: the sky
	{
		acc[0] += p.r * light->sky[0], acc[1] += p.g * light->sky[1], acc[2] += p.b * light->sky[2];
		return;
	}
	// the geometric normal in world space, facing the ray
	__global const InstanceShading* s = shading + h.inst;
	__global const float* no = normals + 4 * ( (size_t)s->normalBase + h.hit.prim );
	float n[3];
	for (int a = 0; a < 3; a++) n[a] = s->inv[a] * no[0] + s->inv[4 + a] * no[1] + s->inv[8 + a] * no[2];
	float len = sqrt( n[0] * n[0] + n[1] * n[1] + n[2] * n[2] );
	if (n[0] * r.dx + n[1] * r.dy + n[2] * r.dz > 0) len = -len;
	for (int a = 0; a < 3; a++) n[a] /= len;
	const float P[3] = { r.ox + r.dx * h.hit.t + n[0] * eps, r.oy + r.dy * h.hit.t + n[1] * eps, r.oz + r.dz * h.hit.t + n[2] * eps };
	const float ar = p.r * s->albedo[0], ag = p.g * s->albedo[1], ab = p.b * s->albedo[2];
	// connect: a shadow ray towards the sun (Lambert: albedo / pi * E * cos)
	const float cosL = n[0] * light->dir[0] + n[1] * light->dir[1] + n[2] * light->dir[2];
	if (cosL > 0)
	{
		const uint k = atomic_inc( &counters[1] );
		const float f = cosL * 0.31830989f;
		GPURay sr = { P[0], P[1], P[2], 1e30f, light->dir[0], light->dir[1], light->dir[2], 0xffffffffu };
		PathState sp = { ar * light->sun[0] * f, ag * light->sun[1] * f, ab * light->sun[2] * f, p.pixel };
		shadowRays[k] = sr, shadowPaths[k] = sp;
	}
	if (depth + 1 >= maxDepth) return;
	// extend: a cosine-distributed bounce (its pdf cancels cos / pi: the throughput takes the albedo)
	uint seed = pt_hash( p.pixel * 26699u + sample * 7919u + depth * 104729u + 3u );
	const float r1 = pt_random( &seed ), r2 = pt_random( &seed ), phi = 6.2831853f * r1, sr2 = sqrt( r2 );
	float t[3] = { 1, 0, 0 };
	if (fabs( n[0] ) > 0.9f) t[0] = 0, t[1] = 1;
	float u[3] = { n[1] * t[2] - n[2] * t[1], n[2] * t[0] - n[0] * t[2], n[0] * t[1] - n[1] * t[0] };
	const float ul = sqrt( u[0] * u[0] + u[1] * u[1] + u[2] * u[2] );
	for (int a = 0; a < 3; a++) u[a] /= ul;
	const float v[3] = { n[1] * u[2] - n[2] * u[1], n[2] * u[0] - n[0] * u[2], n[0] * u[1] - n[1] * u[0] };
	const float cu = cos( phi ) * sr2, cv = sin( phi ) * sr2, cn = sqrt( 1 - r2 );
	const uint k = atomic_inc( &counters[0] );
	GPURay nr = { P[0], P[1], P[2], 1e30f, u[0] * cu + v[0] * cv + n[0] * cn, u[1] * cu + v[1] * cv + n[1] * cn,
		u[2] * cu + v[2] * cv + n[2] * cn, 0xffffffffu };
	PathState np = { ar, ag, ab, p.pixel };
	nextRays[k] = nr, nextPaths[k] = np;
}

__kernel void connect( __global const GPUNode2* tlasNodes, __global const GPUInstance* instances, __global const GPUBLAS* blases,
	__global const float* blasData, __global const GPURay* shadowRays, __global const PathState* shadowPaths, const uint count,
	__global float* accum )
{
	const uint i = (uint)get_global_id( 0 );
	if (i >= count) return;
	const GPURay r = shadowRays[i];
	const float o[3] = { r.ox, r.oy, r.oz }, d[3] = { r.dx, r.dy, r.dz };
	GPUQuery q;
	GPUHit hit = { r.tmax, 0, 0, 0xffffffffu };
	uint inst = 0xffffffffu;
	if (tinybvh_gpu_setup( r.ox, r.oy, r.oz, r.dx, r.dy, r.dz, &q ))
		tinybvh_gpu_trace_tlas( tlasNodes, instances, blases, blasData, o, d, r.mask, &q, 1, &hit, &inst );
	if (inst != 0xffffffffu) return;  // blocked
	const PathState p = shadowPaths[i];
	__global float* acc = accum + 4 * (size_t)p.pixel;
	acc[0] += p.r, acc[1] += p.g, acc[2] += p.b;
}

// Radiance / samples, exposure, Reinhard tone mapping, gamma 2.2, into RGBA8.
__kernel void finalize( __global const float* accum, const uint count, const float scale, __global uchar* pixels )
{
	const uint i = (uint)get_global_id( 0 );
	if (i >= count) return;
	for (int c = 0; c < 3; c++)
	{
		const float x = accum[4 * (size_t)i + c] * scale, m = x / ( 1 + x );
		pixels[4 * (size_t)i + c] = (uchar)( 255.0f * pow( clamp( m, 0.0f, 1.0f ), 1 / 2.2f ) + 0.5f );
	}
	pixels[4 * (size_t)i + 3] = 255;
}
