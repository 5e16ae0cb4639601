// gpu_pt.cpp - a wavefront path tracer on OpenCL over a TLAS: samurai_monastry as one BLAS (a GPU
// layout, CWBVH by default, built on the CPU) and a ground square as a second (BVH_GPU), five
// instances (the scene rotated, scaled, translated) in a TLAS_GPU, and the stages generate / extend /
// shade / connect / finalize as separate kernels over compacted ray queues (gpu_pt.cl; extend is the
// library's trace_tlas kernel, connect traces the next-event shadow rays through the same TLAS).
// Diffuse materials, a sun and a sky. Writes a PNG and prints samples per second (and the rays per
// second behind them).
//
//   gpu_pt [scene.obj] [--width W] [--height H] [--spp N] [--depth N] [--blas cwbvh|bvh_gpu|bvh4_gpu] [--out file.png]
//
// Exit code: 0 on success; 1 when the scene cannot be loaded, a conversion or an OpenCL call fails
// or the PNG cannot be written; 2 on bad arguments; 77 when there is no OpenCL device (ctest: skipped).
#define TINYBVH_IMPLEMENTATION
#include "tiny_bvh.h"
#include "tinybvh_cl.h"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "camera.h"
#include "image.h"
#include "mesh.h"
#include "options.h"
#include "timer.h"

using tinybvh::bvhvec3;
using tinybvh::bvhvec4;

namespace
{

struct Options
{
	std::string scene = tbx::SharedPath( "scenes/samurai_monastry.obj" ), out = "gpu_pt.png", blas = "cwbvh";
	int width = 320, height = 240, spp = 4, depth = 3;
};

// The host side of the structs in gpu_pt.cl (plain 32-bit fields, same order).
struct PathState { float r, g, b; uint32_t pixel; };
struct InstanceShading { float inv[12]; float albedo[4]; uint32_t normalBase, pad[3]; };
struct Light { float dir[4], sun[4], sky[4]; };
static_assert( sizeof( PathState ) == 16 && sizeof( InstanceShading ) == 80 && sizeof( Light ) == 48, "gpu_pt.cl structs" );

// A placement: the mesh rotated about the vertical through its centre by yaw (radians), scaled
// uniformly, its centre moved to at.
tinybvh::bvhmat4 Placement( float yaw, float scale, const bvhvec3& centre, const bvhvec3& at )
{
	tinybvh::bvhmat4 m;
	const float c = std::cos( yaw ) * scale, s = std::sin( yaw ) * scale;
	m[0] = c, m[1] = 0, m[2] = s, m[4] = 0, m[5] = scale, m[6] = 0, m[8] = -s, m[9] = 0, m[10] = c;
	for (int r = 0; r < 3; r++) m[r * 4 + 3] = at[r] - ( m[r * 4] * centre.x + m[r * 4 + 1] * centre.y + m[r * 4 + 2] * centre.z );
	return m;
}

// Kernel launches with their arguments set in order (cl_mem handles, uint32_t, float).
struct Launcher
{
	tinybvh_cl::Device& dev;
	std::string error;
	void Set( cl_kernel k, cl_uint& n, cl_int& e, const tinybvh_cl::Buffer& b ) { e |= clSetKernelArg( k, n++, sizeof( cl_mem ), &b.mem ); }
	void Set( cl_kernel k, cl_uint& n, cl_int& e, const uint32_t v ) { const cl_uint u = v; e |= clSetKernelArg( k, n++, sizeof( cl_uint ), &u ); }
	void Set( cl_kernel k, cl_uint& n, cl_int& e, const float v ) { const cl_float f = v; e |= clSetKernelArg( k, n++, sizeof( cl_float ), &f ); }
	template <class... Args> bool Run( cl_kernel k, const char* name, uint32_t count, const Args&... args )
	{
		cl_uint n = 0;
		cl_int e = CL_SUCCESS;
		( Set( k, n, e, args ), ... );
		if (e != CL_SUCCESS) { error = tinybvh_cl::Describe( ( std::string( "clSetKernelArg " ) + name ).c_str(), e ); return false; }
		if (count == 0) return true;
		const size_t local = 64, global = ( ( count + local - 1 ) / local ) * local;
		e = clEnqueueNDRangeKernel( dev.queue, k, 1, nullptr, &global, &local, 0, nullptr, nullptr );
		if (e != CL_SUCCESS) { error = tinybvh_cl::Describe( name, e ); return false; }
		return true;
	}
};

} // namespace

int main( int argc, char** argv )
{
	Options opt;
	const char* usage = "usage: gpu_pt [scene.obj (samurai_monastry)] [--width W (320)] [--height H (240)] [--spp N (4)] [--depth N (3)]\n"
		"              [--blas cwbvh|bvh_gpu|bvh4_gpu (cwbvh)] [--out file.png (gpu_pt.png)]\n";
	const int parsed = tbx::ParseOptions( argc, argv, { { "", &opt.scene }, { "--width", &opt.width }, { "--height", &opt.height },
		{ "--spp", &opt.spp }, { "--depth", &opt.depth }, { "--blas", &opt.blas }, { "--out", &opt.out } }, usage );
	if (parsed >= 0) return parsed;
	if (opt.width < 1 || opt.width > 16384 || opt.height < 1 || opt.height > 16384 || opt.spp < 1 || opt.spp > 65536 || opt.depth < 1 || opt.depth > 16)
	{
		std::fprintf( stderr, "gpu_pt: width and height must be in [1, 16384], spp in [1, 65536], depth in [1, 16]\n%s", usage );
		return 2;
	}
	if (opt.blas != "cwbvh" && opt.blas != "bvh_gpu" && opt.blas != "bvh4_gpu") { std::fprintf( stderr, "gpu_pt: --blas cwbvh, bvh_gpu or bvh4_gpu\n%s", usage ); return 2; }
	// the scene: a BLAS in a GPU layout, built on the CPU
	tbx::Mesh mesh;
	std::string err;
	if (!tbx::LoadOBJ( opt.scene, mesh, &err )) { std::fprintf( stderr, "gpu_pt: %s\n", err.c_str() ); return 1; }
	tbx::Timer timer;
	tinybvh::BVH_GPU bvh2;
	tinybvh::BVH4_GPU bvh4;
	tinybvh::BVH8_CWBVH cwbvh;
	tinybvh::BVHBase* blas = opt.blas == "cwbvh" ? (tinybvh::BVHBase*)&cwbvh : opt.blas == "bvh4_gpu" ? (tinybvh::BVHBase*)&bvh4 : &bvh2;
	if (blas == &cwbvh) cwbvh.Build( mesh.tris.data(), mesh.triCount );
	else if (blas == &bvh4) bvh4.Build( mesh.tris.data(), mesh.triCount );
	else bvh2.Build( mesh.tris.data(), mesh.triCount );
	if (blas->LastError()[0]) { std::fprintf( stderr, "gpu_pt: building the BLAS failed: %s\n", blas->LastError() ); return 1; }
	const double buildMs = timer.Millis();

	// a second BLAS, in another layout: a ground square of two triangles just below the scene
	const bvhvec3 ext = mesh.bmax - mesh.bmin, centre = ( mesh.bmin + mesh.bmax ) * 0.5f;
	const float g = 2.5f * std::fmax( ext.x, ext.z ), gy = mesh.bmin.y - 1e-3f * ext.y;
	const bvhvec4 groundTris[6] = { bvhvec4( centre.x - g, gy, centre.z - g, 0 ), bvhvec4( centre.x - g, gy, centre.z + g, 0 ),
		bvhvec4( centre.x + g, gy, centre.z + g, 0 ), bvhvec4( centre.x - g, gy, centre.z - g, 0 ), bvhvec4( centre.x + g, gy, centre.z + g, 0 ),
		bvhvec4( centre.x + g, gy, centre.z - g, 0 ) };
	tinybvh::BVH_GPU ground;
	ground.Build( groundTris, 2 );
	tinybvh::BVHBase* blases[2] = { blas, &ground };

	// instances: the scene, a copy turned around beside it, two smaller ones in front, the ground
	const int instCount = 5;
	tinybvh::BLASInstance inst[instCount];
	inst[0].transform = Placement( 0, 1, centre, centre );
	inst[1].transform = Placement( 3.14159265f, 1, centre, centre + bvhvec3( ext.x * 1.05f, 0, 0 ) );
	inst[2].transform = Placement( 1.5707963f, 0.5f, centre, centre + bvhvec3( ext.x * 0.5f, -0.25f * ext.y, ext.z * 0.85f ) );
	inst[3].transform = Placement( -0.7f, 0.35f, centre, centre + bvhvec3( -ext.x * 0.1f, -0.325f * ext.y, ext.z * 0.8f ) );
	inst[4].blasIdx = 1;
	tinybvh::TLAS_GPU tlas;
	if (!tlas.Build( inst, instCount, blases, 2 )) { std::fprintf( stderr, "gpu_pt: the TLAS failed: %s\n", tlas.LastError() ); return 1; }

	// shading data: face normals per triangle (object space; the scene's, then the ground's), per
	// instance the normal matrix, albedo and where its BLAS's normals start
	std::vector<bvhvec4> normals( mesh.triCount + 2, bvhvec4( 0, 1, 0, 0 ) );
	for (uint32_t i = 0; i < mesh.triCount; i++)
	{
		const bvhvec3 a = mesh.tris[i * 3], b = mesh.tris[i * 3 + 1], c = mesh.tris[i * 3 + 2];
		const bvhvec3 n = tinybvh::tinybvh_cross( b - a, c - a );
		const float l = tinybvh::tinybvh_length( n );
		normals[i] = l > 0 ? bvhvec4( n * ( 1 / l ), 0 ) : bvhvec4( 0, 1, 0, 0 );
	}
	const float albedo[instCount][3] = { { 0.75f, 0.72f, 0.68f }, { 0.8f, 0.55f, 0.45f }, { 0.45f, 0.65f, 0.8f }, { 0.6f, 0.8f, 0.5f },
		{ 0.5f, 0.5f, 0.5f } };
	InstanceShading shading[instCount];
	for (int i = 0; i < instCount; i++)
	{
		std::memcpy( shading[i].inv, inst[i].invTransform.cell, sizeof( shading[i].inv ) );
		for (int c = 0; c < 3; c++) shading[i].albedo[c] = albedo[i][c];
		shading[i].albedo[3] = 0;
		shading[i].normalBase = inst[i].blasIdx == 1 ? mesh.triCount : 0, shading[i].pad[0] = shading[i].pad[1] = shading[i].pad[2] = 0;
	}
	const bvhvec3 sunDir = tinybvh::tinybvh_normalize( bvhvec3( -0.5f, 0.8f, -0.4f ) );
	const Light light = { { sunDir.x, sunDir.y, sunDir.z, 0 }, { 3.4f, 3.1f, 2.7f, 0 }, { 0.3f, 0.38f, 0.52f, 0 } };

	// the camera frames the world boxes of the instances of the scene
	std::vector<bvhvec4> corners;
	for (const tinybvh::BLASInstance& b : inst)
		for (int k = 0; k < 8 && b.blasIdx == 0; k++)
			corners.push_back( bvhvec4( k & 1 ? b.aabbMax.x : b.aabbMin.x, k & 2 ? b.aabbMax.y : b.aabbMin.y, k & 4 ? b.aabbMax.z : b.aabbMin.z, 0 ) );
	const tbx::Camera cam = tbx::FramePoints( corners.data(), corners.size(), (float)opt.width / opt.height, 45.0f, bvhvec3( 0.5f, 0.55f, 1.0f ) );
	const tbx::Camera::Basis basis = cam.MakeBasis();
	const float camData[16] = { cam.eye.x, cam.eye.y, cam.eye.z, 0, basis.forward.x, basis.forward.y, basis.forward.z, 0,
		basis.right.x, basis.right.y, basis.right.z, 0, basis.down.x, basis.down.y, basis.down.z, 0 };
	const float eps = 1e-4f * tinybvh::tinybvh_length( tlas.aabbMax - tlas.aabbMin );

	// OpenCL: the library's program plus gpu_pt.cl
	tinybvh_cl::Device dev;
	if (!dev.Open()) { std::printf( "gpu_pt: skipped: %s\n", dev.error.c_str() ); return 77; }
	tinybvh_cl::Program prog;
	if (!prog.Build( dev, "", GPU_PT_KERNEL_FILE )) { std::fprintf( stderr, "gpu_pt: building the kernels failed:\n%s\n", prog.log.c_str() ); return 1; }
	cl_kernel generate = prog.Kernel( "generate" ), shade = prog.Kernel( "shade" ), connect = prog.Kernel( "connect" ), finalize = prog.Kernel( "finalize" );
	cl_kernel extend = prog.trace[tinybvh_cl::Scene::TLAS];
	if (!generate || !shade || !connect || !finalize) { std::fprintf( stderr, "gpu_pt: %s\n", prog.log.c_str() ); return 1; }
	const uint32_t pixels = (uint32_t)( opt.width * opt.height );
	tinybvh_cl::Scene scene;  // the TLAS_GPU's four buffers
	tinybvh_cl::Buffer camBuf, normalBuf, shadingBuf, lightBuf, rays[2], paths[2], hits, shadowRays, shadowPaths, counters, accum, image;
	std::vector<float> zeros( (size_t)pixels * 4, 0.0f );
	bool ok = scene.Upload( dev, tlas ) && camBuf.Create( dev, sizeof( camData ), camData, &err ) &&
		normalBuf.Create( dev, normals.size() * sizeof( bvhvec4 ), normals.data(), &err ) &&
		shadingBuf.Create( dev, sizeof( shading ), shading, &err ) && lightBuf.Create( dev, sizeof( light ), &light, &err ) &&
		hits.Create( dev, (size_t)pixels * sizeof( tinybvh::GPUInstHit ), nullptr, &err ) &&
		shadowRays.Create( dev, (size_t)pixels * sizeof( tinybvh::GPURay ), nullptr, &err ) &&
		shadowPaths.Create( dev, (size_t)pixels * sizeof( PathState ), nullptr, &err ) && counters.Create( dev, 8, nullptr, &err ) &&
		accum.Create( dev, zeros.size() * sizeof( float ), zeros.data(), &err ) && image.Create( dev, (size_t)pixels * 4, nullptr, &err );
	for (int k = 0; k < 2 && ok; k++)
		ok = rays[k].Create( dev, (size_t)pixels * sizeof( tinybvh::GPURay ), nullptr, &err ) &&
			paths[k].Create( dev, (size_t)pixels * sizeof( PathState ), nullptr, &err );
	if (!ok) { std::fprintf( stderr, "gpu_pt: %s%s\n", scene.error.c_str(), err.c_str() ); return 1; }
	std::printf( "gpu_pt: %s, %u triangles, %s BLAS (built in %.0f ms), %d instances; %d x %d, %d spp, depth %d; %s (%s)\n",
		opt.scene.c_str(), mesh.triCount, opt.blas.c_str(), buildMs, instCount, opt.width, opt.height, opt.spp, opt.depth,
		dev.name.c_str(), dev.platformName.c_str() );

	// the waves: per sample, generate, then per bounce extend -> shade -> connect. One small untimed
	// wave (and finalize) first: OpenCL drivers (PoCL) compile each kernel at its first launch.
	Launcher run{ dev, "" };
	uint64_t extensionRays = 0, shadowCount = 0;
	auto wave = [&]( const uint32_t sample, const uint32_t count ) {
		bool fine = run.Run( generate, "generate", count, (uint32_t)opt.width, (uint32_t)opt.height, sample, camBuf, rays[0], paths[0] );
		uint32_t live = count;
		for (int depth = 0; depth < opt.depth && live > 0 && fine; depth++)
		{
			const int in = depth & 1, out = in ^ 1;
			const uint32_t zero[2] = { 0, 0 };
			uint32_t queued[2] = { 0, 0 };
			fine = clEnqueueWriteBuffer( dev.queue, counters.mem, CL_FALSE, 0, sizeof( zero ), zero, 0, nullptr, nullptr ) == CL_SUCCESS &&
				run.Run( extend, "extend (trace_tlas)", live, scene.a, scene.b, scene.c, scene.d, rays[in], hits, live ) &&
				run.Run( shade, "shade", live, rays[in], hits, paths[in], live, (uint32_t)depth, (uint32_t)opt.depth, sample, eps,
					normalBuf, shadingBuf, lightBuf, rays[out], paths[out], shadowRays, shadowPaths, counters, accum ) &&
				counters.Read( dev, queued, sizeof( queued ), &err ) &&
				run.Run( connect, "connect", queued[1], scene.a, scene.b, scene.c, scene.d, shadowRays, shadowPaths, queued[1], accum );
			extensionRays += live, shadowCount += queued[1];
			live = queued[0];
		}
		return fine;
	};
	ok = wave( (uint32_t)opt.spp, pixels < 256 ? pixels : 256 ) && run.Run( finalize, "finalize", pixels < 256 ? pixels : 256, accum, pixels, 1.0f, image ) &&
		clEnqueueWriteBuffer( dev.queue, accum.mem, CL_TRUE, 0, zeros.size() * sizeof( float ), zeros.data(), 0, nullptr, nullptr ) == CL_SUCCESS;
	extensionRays = shadowCount = 0;
	timer.Reset();
	for (int sample = 0; sample < opt.spp && ok; sample++) ok = wave( (uint32_t)sample, pixels );
	ok = ok && run.Run( finalize, "finalize", pixels, accum, pixels, 1.0f / opt.spp, image ) && clFinish( dev.queue ) == CL_SUCCESS;
	const double seconds = timer.Seconds();
	std::vector<uint8_t> rgba( (size_t)pixels * 4 );
	ok = ok && image.Read( dev, rgba.data(), rgba.size(), &err );
	clReleaseKernel( generate ), clReleaseKernel( shade ), clReleaseKernel( connect ), clReleaseKernel( finalize );
	if (!ok) { std::fprintf( stderr, "gpu_pt: %s%s\n", run.error.c_str(), err.c_str() ); return 1; }
	const double samples = (double)pixels * opt.spp;
	std::printf( "gpu_pt: %.2f s: %.3f Msamples/s (%.0f samples/s); %.2f MRays/s (%llu extension + %llu shadow rays)\n", seconds,
		samples / seconds * 1e-6, samples / seconds, ( extensionRays + shadowCount ) / seconds * 1e-6, (unsigned long long)extensionRays,
		(unsigned long long)shadowCount );
	if (!tbx::SavePNG( opt.out, opt.width, opt.height, rgba.data(), &err, 4 )) { std::fprintf( stderr, "gpu_pt: %s\n", err.c_str() ); return 1; }
	std::printf( "gpu_pt: wrote %s\n", opt.out.c_str() );
	return 0;
}
