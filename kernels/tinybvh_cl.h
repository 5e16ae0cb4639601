// tinybvh_cl.h - a small OpenCL 1.2 host helper for the kernels beside it (kernels/*.cl): pick a
// device (headless: a GPU where one exists, else any device, e.g. PoCL on the CPU), build the
// kernel program with readable logs, upload a GPU layout of tiny_bvh.h, trace a batch of rays,
// time it with events. Header-only; include after tiny_bvh.h, link the system OpenCL ICD loader
// (CMake: find_package(OpenCL), target OpenCL::OpenCL). Not part of tiny_bvh.h, which needs no GPU.
//
//   tinybvh_cl::Device dev;
//   if (!dev.Open()) { puts( dev.error.c_str() ); return; }    // "no OpenCL device: ..." when none
//   tinybvh_cl::Program prog;
//   if (!prog.Build( dev )) { puts( prog.log.c_str() ); return; }  // log lines name file:line
//   tinybvh_cl::Scene scene;                                     // one uploaded layout
//   scene.Upload( dev, cwbvh );                                  // BVH_GPU, BVH4_GPU or BVH8_CWBVH
//   scene.Trace( dev, prog, rays, count, hits, &ms );            // or Occluded( ..., flags, &ms )
//   tlasScene.Upload( dev, tlasGpu );                            // TLAS_GPU: its four buffers
//   tlasScene.Trace( dev, prog, rays, count, instHits );         // GPUInstHit: hit + instance
//
// An application's own kernels (e.g. a path tracer's shading) can be built into the same program:
// prog.Build( dev, "", "my_kernels.cl" ) appends that file, which may call the shared traversal
// functions (tinybvh_gpu_trace_tlas, ...); prog.Kernel( "name" ) creates its kernels.
//
// Where the sources are found: the kernels folder is $TINYBVH_KERNELS if set, else the compile
// definition TINYBVH_KERNELS_DIR (our CMake sets it to the absolute path of kernels/), else
// "kernels". tiny_bvh.h is $TINYBVH_HEADER, else TINYBVH_HEADER_FILE, else <kernels>/../tiny_bvh.h.
// The program is: tinybvh_prelude.cl, the "[gpu.shared.types]" and "[gpu.shared.trav]" blocks cut
// out of tiny_bvh.h, tinybvh_kernels.cl, each after a #line directive, so the node structs are the
// header's own and compiler messages point at the right file and line.
// Device choice: $TINYBVH_CL_DEVICE, if set, is a substring of the wanted platform or device name.
// Compiled programs are cached in $TINYBVH_CL_CACHE when that is set (see Program::Build).
#pragma once

#ifndef CL_TARGET_OPENCL_VERSION
#define CL_TARGET_OPENCL_VERSION 120
#endif
#include <CL/cl.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "tiny_bvh.h"

namespace tinybvh_cl
{

inline std::string KernelDir()
{
	if (const char* e = std::getenv( "TINYBVH_KERNELS" )) if (*e) return e;
#ifdef TINYBVH_KERNELS_DIR
	return TINYBVH_KERNELS_DIR;
#else
	return "kernels";
#endif
}

inline std::string HeaderFile()
{
	if (const char* e = std::getenv( "TINYBVH_HEADER" )) if (*e) return e;
#ifdef TINYBVH_HEADER_FILE
	return TINYBVH_HEADER_FILE;
#else
	return KernelDir() + "/../tiny_bvh.h";
#endif
}

inline bool ReadFile( const std::string& path, std::string& text )
{
	FILE* f = std::fopen( path.c_str(), "rb" );
	if (!f) return false;
	char buf[65536];
	size_t n;
	text.clear();
	while (( n = std::fread( buf, 1, sizeof( buf ), f ) ) > 0) text.append( buf, n );
	std::fclose( f );
	return true;
}

inline const char* ErrorName( cl_int e )
{
	switch (e)
	{
	case CL_SUCCESS: return "CL_SUCCESS";
	case CL_DEVICE_NOT_FOUND: return "CL_DEVICE_NOT_FOUND";
	case CL_OUT_OF_RESOURCES: return "CL_OUT_OF_RESOURCES";
	case CL_OUT_OF_HOST_MEMORY: return "CL_OUT_OF_HOST_MEMORY";
	case CL_MEM_OBJECT_ALLOCATION_FAILURE: return "CL_MEM_OBJECT_ALLOCATION_FAILURE";
	case CL_BUILD_PROGRAM_FAILURE: return "CL_BUILD_PROGRAM_FAILURE";
	case CL_INVALID_VALUE: return "CL_INVALID_VALUE";
	case CL_INVALID_KERNEL_NAME: return "CL_INVALID_KERNEL_NAME";
	case CL_INVALID_KERNEL_ARGS: return "CL_INVALID_KERNEL_ARGS";
	case CL_INVALID_WORK_GROUP_SIZE: return "CL_INVALID_WORK_GROUP_SIZE";
	case CL_INVALID_BUFFER_SIZE: return "CL_INVALID_BUFFER_SIZE";
	case -1001: return "CL_PLATFORM_NOT_FOUND_KHR (no OpenCL driver installed)";
	default: return "OpenCL error";
	}
}

inline std::string Describe( const char* what, cl_int e )
{
	char msg[160];
	std::snprintf( msg, sizeof( msg ), "%s failed: %s (%d)", what, ErrorName( e ), (int)e );
	return msg;
}

/// A device with its context and an in-order, profiling command queue.
struct Device
{
	cl_platform_id platform = nullptr;
	cl_device_id device = nullptr;
	cl_context context = nullptr;
	cl_command_queue queue = nullptr;
	std::string name, platformName, error;
	bool isGPU = false;

	Device() = default;
	Device( const Device& ) = delete;
	Device& operator=( const Device& ) = delete;
	~Device() { Close(); }

	/// The first GPU of any platform, else the first device of any kind (PoCL's CPU device); with
	/// $TINYBVH_CL_DEVICE, the first whose platform or device name contains it. False, with error
	/// starting "no OpenCL device", when there is none.
	bool Open()
	{
		Close();
		cl_uint np = 0;
		cl_int e = clGetPlatformIDs( 0, nullptr, &np );
		if (e != CL_SUCCESS || np == 0) { error = "no OpenCL device: no OpenCL platform (" + std::string( ErrorName( e ) ) + ")"; return false; }
		std::vector<cl_platform_id> platforms( np );
		clGetPlatformIDs( np, platforms.data(), nullptr );
		const char* want = std::getenv( "TINYBVH_CL_DEVICE" );
		for (int pass = 0; pass < 2 && !device; pass++)  // pass 0: GPUs only
			for (cl_platform_id p : platforms)
			{
				cl_uint nd = 0;
				if (clGetDeviceIDs( p, pass == 0 ? CL_DEVICE_TYPE_GPU : CL_DEVICE_TYPE_ALL, 0, nullptr, &nd ) != CL_SUCCESS || nd == 0) continue;
				std::vector<cl_device_id> devices( nd );
				clGetDeviceIDs( p, pass == 0 ? CL_DEVICE_TYPE_GPU : CL_DEVICE_TYPE_ALL, nd, devices.data(), nullptr );
				for (cl_device_id d : devices)
				{
					const std::string pn = Info( p ), dn = Info( d );
					if (want && *want && pn.find( want ) == std::string::npos && dn.find( want ) == std::string::npos) continue;
					platform = p, device = d, platformName = pn, name = dn;
					break;
				}
				if (device) break;
			}
		if (!device) { error = want && *want ? "no OpenCL device matches TINYBVH_CL_DEVICE=" + std::string( want ) : "no OpenCL device: the platforms list none"; return false; }
		cl_device_type type = 0;
		clGetDeviceInfo( device, CL_DEVICE_TYPE, sizeof( type ), &type, nullptr );
		isGPU = ( type & CL_DEVICE_TYPE_GPU ) != 0;
		context = clCreateContext( nullptr, 1, &device, nullptr, nullptr, &e );
		if (!context) { error = Describe( "clCreateContext", e ); Close(); return false; }
		queue = clCreateCommandQueue( context, device, CL_QUEUE_PROFILING_ENABLE, &e );
		if (!queue) { error = Describe( "clCreateCommandQueue", e ); Close(); return false; }
		return true;
	}
	void Close()
	{
		if (queue) clReleaseCommandQueue( queue );
		if (context) clReleaseContext( context );
		queue = nullptr, context = nullptr, device = nullptr, platform = nullptr;
	}
	static std::string Info( cl_platform_id p )
	{
		char s[256] = {};
		clGetPlatformInfo( p, CL_PLATFORM_NAME, sizeof( s ) - 1, s, nullptr );
		return s;
	}
	static std::string Info( cl_device_id d )
	{
		char s[256] = {};
		clGetDeviceInfo( d, CL_DEVICE_NAME, sizeof( s ) - 1, s, nullptr );
		return s;
	}
};

/// The kernel program: the eight kernels trace_/occluded_ bvh_gpu, bvh4_gpu, cwbvh, tlas (and the
/// kernels of an extra source file, e.g. an application's own, found with Kernel( name )).
struct Program
{
	static const int kinds = 4;
	cl_program program = nullptr;
	cl_kernel trace[kinds] = {}, occluded[kinds] = {};  // by Scene::Kind
	std::string log;                           // build log, or why the sources could not be read
	double buildSeconds = 0;

	Program() = default;
	Program( const Program& ) = delete;
	Program& operator=( const Program& ) = delete;
	~Program() { Release(); }

	/// Cuts the text between the lines "// [<tag>] begin" and "// [<tag>] end" out of text, with
	/// the line number of its first line.
	static bool Block( const std::string& text, const char* tag, std::string& block, int& firstLine )
	{
		const std::string b = std::string( "// [" ) + tag + "] begin", e = std::string( "// [" ) + tag + "] end";
		const size_t s = text.find( b ), t = text.find( e );
		if (s == std::string::npos || t == std::string::npos || t < s) return false;
		const size_t start = text.find( '\n', s ) + 1;
		block = text.substr( start, t - start );
		firstLine = 1;
		for (size_t i = 0; i < start; i++) firstLine += text[i] == '\n' ? 1 : 0;
		return true;
	}

	/// The full program source, each part after a #line directive naming its file; extraFile (a
	/// path), when given, comes last: kernels of its own that call the shared traversal code.
	static bool Source( std::string& source, std::string& why, const std::string& extraFile = "" )
	{
		const std::string dir = KernelDir(), header = HeaderFile();
		std::string prelude, kernels, text, types, trav;
		int typesLine = 0, travLine = 0;
		if (!ReadFile( dir + "/tinybvh_prelude.cl", prelude ) || !ReadFile( dir + "/tinybvh_kernels.cl", kernels ))
		{
			why = "cannot read the kernels in " + dir + " (set TINYBVH_KERNELS to the kernels folder)";
			return false;
		}
		if (!ReadFile( header, text )) { why = "cannot read " + header + " (set TINYBVH_HEADER to tiny_bvh.h)"; return false; }
		if (!Block( text, "gpu.shared.types", types, typesLine ) || !Block( text, "gpu.shared.trav", trav, travLine ))
		{
			why = header + " lacks the [gpu.shared.types] / [gpu.shared.trav] blocks";
			return false;
		}
		auto line = []( int n, const std::string& file ) { return "#line " + std::to_string( n ) + " \"" + file + "\"\n"; };
		source = line( 1, dir + "/tinybvh_prelude.cl" ) + prelude + "\n" + line( typesLine, header ) + types + "\n" +
			line( travLine, header ) + trav + "\n" + line( 1, dir + "/tinybvh_kernels.cl" ) + kernels;
		if (!extraFile.empty())
		{
			std::string extra;
			if (!ReadFile( extraFile, extra )) { why = "cannot read " + extraFile; return false; }
			source += "\n" + line( 1, extraFile ) + extra;
		}
		return true;
	}

	/// Builds the program for dev (OpenCL C 1.2). False with the build log in log. With
	/// $TINYBVH_CL_CACHE set to a folder, the compiled binary is kept there, keyed by a hash of the
	/// source, the options, the device and its driver: later processes load it instead of compiling.
	bool Build( const Device& dev, const char* extraOptions = "", const std::string& extraFile = "" )
	{
		Release();
		std::string source;
		if (!Source( source, log, extraFile )) return false;
		const std::string options = std::string( "-cl-std=CL1.2 " ) + extraOptions;
		const double t0 = Now();
		const std::string cached = CacheFile( dev, source, options );
		std::string binary;
		cl_int e = CL_INVALID_VALUE;
		fromCache = false;
		if (!cached.empty() && ReadFile( cached, binary ) && !binary.empty())
		{
			const unsigned char* bin = (const unsigned char*)binary.data();
			const size_t size = binary.size();
			cl_int status;
			program = clCreateProgramWithBinary( dev.context, 1, &dev.device, &size, &bin, &status, &e );
			if (program && e == CL_SUCCESS) e = clBuildProgram( program, 1, &dev.device, options.c_str(), nullptr, nullptr );
			if (e == CL_SUCCESS) fromCache = true;
			else if (program) clReleaseProgram( program ), program = nullptr;  // stale or foreign: compile anew
		}
		if (!fromCache)
		{
			const char* text = source.c_str();
			const size_t length = source.size();
			program = clCreateProgramWithSource( dev.context, 1, &text, &length, &e );
			if (!program) { log = Describe( "clCreateProgramWithSource", e ); return false; }
			e = clBuildProgram( program, 1, &dev.device, options.c_str(), nullptr, nullptr );
		}
		buildSeconds = Now() - t0;
		size_t n = 0;
		clGetProgramBuildInfo( program, dev.device, CL_PROGRAM_BUILD_LOG, 0, nullptr, &n );
		log.assign( n, 0 );
		if (n) clGetProgramBuildInfo( program, dev.device, CL_PROGRAM_BUILD_LOG, n, &log[0], nullptr );
		while (!log.empty() && ( log.back() == 0 || log.back() == '\n' )) log.pop_back();
		if (e != CL_SUCCESS) { log = Describe( "clBuildProgram", e ) + "\n" + log; Release(); return false; }
		const char* names[kinds] = { "bvh_gpu", "bvh4_gpu", "cwbvh", "tlas" };
		for (int k = 0; k < kinds; k++)
		{
			trace[k] = clCreateKernel( program, ( std::string( "trace_" ) + names[k] ).c_str(), &e );
			if (e == CL_SUCCESS) occluded[k] = clCreateKernel( program, ( std::string( "occluded_" ) + names[k] ).c_str(), &e );
			if (e != CL_SUCCESS) { log = Describe( "clCreateKernel", e ); Release(); return false; }
		}
		if (!fromCache && !cached.empty()) StoreBinary( cached );
		return true;
	}
	bool fromCache = false;  // the last Build loaded the binary from $TINYBVH_CL_CACHE

	// The cache file for this source, options and device ("" without $TINYBVH_CL_CACHE).
	static std::string CacheFile( const Device& dev, const std::string& source, const std::string& options )
	{
		const char* dir = std::getenv( "TINYBVH_CL_CACHE" );
		if (!dir || !*dir) return "";
		char version[256] = {};
		clGetDeviceInfo( dev.device, CL_DRIVER_VERSION, sizeof( version ) - 1, version, nullptr );
		const std::string key = source + "\n" + options + "\n" + dev.platformName + "\n" + dev.name + "\n" + version;
		uint64_t h = 14695981039346656037ull;
		for (unsigned char ch : key) h = ( h ^ ch ) * 1099511628211ull;
		char name[64];
		std::snprintf( name, sizeof( name ), "/tinybvh_%016llx.clbin", (unsigned long long)h );
		return std::string( dir ) + name;
	}
	// Writes the program binary to a temporary name, then renames it: concurrent processes never
	// read a half-written file.
	void StoreBinary( const std::string& file ) const
	{
		size_t size = 0;
		if (clGetProgramInfo( program, CL_PROGRAM_BINARY_SIZES, sizeof( size ), &size, nullptr ) != CL_SUCCESS || size == 0) return;
		std::string binary( size, 0 );
		unsigned char* ptr = (unsigned char*)&binary[0];
		if (clGetProgramInfo( program, CL_PROGRAM_BINARIES, sizeof( ptr ), &ptr, nullptr ) != CL_SUCCESS) return;
		const std::string tmp = file + ".tmp" + std::to_string( (unsigned long long)std::chrono::steady_clock::now().time_since_epoch().count() );
		FILE* f = std::fopen( tmp.c_str(), "wb" );
		if (!f) return;
		const bool ok = std::fwrite( binary.data(), 1, size, f ) == size;
		if (std::fclose( f ) == 0 && ok) std::rename( tmp.c_str(), file.c_str() );
		else std::remove( tmp.c_str() );
	}
	/// A kernel of the program by name (the caller releases it); nullptr, with log, if there is none.
	cl_kernel Kernel( const char* name )
	{
		cl_int e;
		cl_kernel k = program ? clCreateKernel( program, name, &e ) : nullptr;
		if (!k) log = std::string( "no kernel " ) + name + " in the program";
		return k;
	}
	void Release()
	{
		for (int k = 0; k < kinds; k++)
		{
			if (trace[k]) clReleaseKernel( trace[k] );
			if (occluded[k]) clReleaseKernel( occluded[k] );
			trace[k] = occluded[k] = nullptr;
		}
		if (program) clReleaseProgram( program );
		program = nullptr;
	}
	static double Now();
};

/// A device buffer.
struct Buffer
{
	cl_mem mem = nullptr;
	size_t bytes = 0;
	Buffer() = default;
	Buffer( const Buffer& ) = delete;
	Buffer& operator=( const Buffer& ) = delete;
	~Buffer() { Release(); }
	/// (Re)allocates bytes (at least 16) and copies data there when given. False with *why.
	bool Create( const Device& dev, size_t size, const void* data, std::string* why )
	{
		Release();
		cl_int e;
		bytes = size < 16 ? 16 : size;
		mem = clCreateBuffer( dev.context, CL_MEM_READ_WRITE, bytes, nullptr, &e );
		if (!mem) { if (why) *why = Describe( "clCreateBuffer", e ); return false; }
		if (data && size)
		{
			e = clEnqueueWriteBuffer( dev.queue, mem, CL_TRUE, 0, size, data, 0, nullptr, nullptr );
			if (e != CL_SUCCESS) { if (why) *why = Describe( "clEnqueueWriteBuffer", e ); Release(); return false; }
		}
		return true;
	}
	bool Read( const Device& dev, void* out, size_t size, std::string* why ) const
	{
		const cl_int e = clEnqueueReadBuffer( dev.queue, mem, CL_TRUE, 0, size, out, 0, nullptr, nullptr );
		if (e != CL_SUCCESS && why) *why = Describe( "clEnqueueReadBuffer", e );
		return e == CL_SUCCESS;
	}
	void Release()
	{
		if (mem) clReleaseMemObject( mem );
		mem = nullptr, bytes = 0;
	}
};

inline double Program::Now()
{
	return std::chrono::duration<double>( std::chrono::steady_clock::now().time_since_epoch() ).count();
}

/// One GPU layout on the device, ready to trace: a BLAS layout or a TLAS_GPU.
struct Scene
{
	enum Kind { BVH_GPU = 0, BVH4_GPU = 1, CWBVH = 2, TLAS = 3 };
	Kind kind = BVH_GPU;
	Buffer a, b, c, d;     // the layout's buffers, the kernel's first arguments (see Upload)
	Buffer rays, results;  // the last batch
	std::string error;

	/// The layout's buffers in kernel argument order.
	int BufferCount() const { return kind == BVH4_GPU ? 1 : kind == TLAS ? 4 : 2; }
	const Buffer& Arg( int i ) const { return i == 0 ? a : i == 1 ? b : i == 2 ? c : d; }

	bool Upload( const Device& dev, const tinybvh::BVH_GPU& bvh )
	{
		kind = BVH_GPU;
		return a.Create( dev, (size_t)bvh.usedNodes * sizeof( tinybvh::GPUNode2 ), bvh.bvhNode, &error ) &&
			b.Create( dev, (size_t)bvh.idxCount * sizeof( tinybvh::GPUTriangle ), bvh.tris, &error );
	}
	bool Upload( const Device& dev, const tinybvh::BVH4_GPU& bvh )
	{
		kind = BVH4_GPU;
		b.Release();
		return a.Create( dev, (size_t)bvh.blocks * 16, bvh.bvh4Data, &error );
	}
	bool Upload( const Device& dev, const tinybvh::BVH8_CWBVH& bvh )
	{
		kind = CWBVH;
		return a.Create( dev, (size_t)bvh.usedNodes * sizeof( tinybvh::GPUNodeCW ), bvh.bvh8Node, &error ) &&
			b.Create( dev, (size_t)bvh.usedTris * sizeof( tinybvh::GPUTriangle ), bvh.bvh8Tris, &error );
	}
	/// TLAS_GPU: its four buffers as they are (TLAS nodes, instances, GPUBLAS table, BLAS blocks).
	/// UploadTLAS alone refreshes the first two after a per-frame ConvertFrom (same BLASes).
	bool Upload( const Device& dev, const tinybvh::TLAS_GPU& tlas )
	{
		return UploadTLAS( dev, tlas ) && c.Create( dev, (size_t)tlas.blasCount * sizeof( tinybvh::GPUBLAS ), tlas.blas, &error ) &&
			d.Create( dev, (size_t)tlas.blasBlocks * 16, tlas.blasData, &error );
	}
	bool UploadTLAS( const Device& dev, const tinybvh::TLAS_GPU& tlas )
	{
		kind = TLAS;
		return a.Create( dev, (size_t)tlas.usedNodes * sizeof( tinybvh::GPUNode2 ), tlas.tlasNode, &error ) &&
			b.Create( dev, (size_t)tlas.instCount * sizeof( tinybvh::GPUInstance ), tlas.instances, &error );
	}

	/// Closest hits of count rays into hits. *ms: kernel time from its profiling event.
	bool Trace( const Device& dev, const Program& prog, const tinybvh::GPURay* in, uint32_t count, tinybvh::GPUHit* hits, double* ms = nullptr )
	{
		if (kind == TLAS) { error = "a TLAS traces into GPUInstHit"; return false; }
		return Run( dev, prog.trace[kind], in, count, hits, sizeof( tinybvh::GPUHit ), ms );
	}
	/// TLAS: closest hits with their instance.
	bool Trace( const Device& dev, const Program& prog, const tinybvh::GPURay* in, uint32_t count, tinybvh::GPUInstHit* hits, double* ms = nullptr )
	{
		if (kind != TLAS) { error = "only a TLAS traces into GPUInstHit"; return false; }
		return Run( dev, prog.trace[kind], in, count, hits, sizeof( tinybvh::GPUInstHit ), ms );
	}
	/// The size of one closest-hit result of this kind (for Prepare).
	size_t HitSize() const { return kind == TLAS ? sizeof( tinybvh::GPUInstHit ) : sizeof( tinybvh::GPUHit ); }
	/// 1 per ray where something is hit before tmax, else 0.
	bool Occluded( const Device& dev, const Program& prog, const tinybvh::GPURay* in, uint32_t count, uint32_t* flags, double* ms = nullptr )
	{
		return Run( dev, prog.occluded[kind], in, count, flags, sizeof( uint32_t ), ms );
	}
	/// Uploads the rays once; Launch then runs the kernel again on them (for timing). *ms: event time.
	bool Prepare( const Device& dev, const tinybvh::GPURay* in, uint32_t count, size_t resultSize )
	{
		if (rays.bytes < (size_t)count * sizeof( tinybvh::GPURay ) || !rays.mem)
		{
			if (!rays.Create( dev, (size_t)count * sizeof( tinybvh::GPURay ), nullptr, &error )) return false;
		}
		if (results.bytes < (size_t)count * resultSize || !results.mem)
		{
			if (!results.Create( dev, (size_t)count * resultSize, nullptr, &error )) return false;
		}
		const cl_int e = clEnqueueWriteBuffer( dev.queue, rays.mem, CL_TRUE, 0, (size_t)count * sizeof( tinybvh::GPURay ), in, 0, nullptr, nullptr );
		if (e != CL_SUCCESS) { error = Describe( "clEnqueueWriteBuffer", e ); return false; }
		return true;
	}
	bool Launch( const Device& dev, cl_kernel kernel, uint32_t count, double* ms )
	{
		cl_uint arg = 0;
		cl_int e = CL_SUCCESS;
		for (int i = 0; i < BufferCount(); i++) e |= clSetKernelArg( kernel, arg++, sizeof( cl_mem ), &Arg( i ).mem );
		e |= clSetKernelArg( kernel, arg++, sizeof( cl_mem ), &rays.mem );
		e |= clSetKernelArg( kernel, arg++, sizeof( cl_mem ), &results.mem );
		const cl_uint n = count;
		e |= clSetKernelArg( kernel, arg++, sizeof( cl_uint ), &n );
		if (e != CL_SUCCESS) { error = Describe( "clSetKernelArg", e ); return false; }
		if (count == 0) { if (ms) *ms = 0; return true; }
		const size_t local = 64, global = ( ( count + local - 1 ) / local ) * local;
		cl_event done = nullptr;
		e = clEnqueueNDRangeKernel( dev.queue, kernel, 1, nullptr, &global, &local, 0, nullptr, &done );
		if (e != CL_SUCCESS) { error = Describe( "clEnqueueNDRangeKernel", e ); return false; }
		e = clWaitForEvents( 1, &done );
		cl_ulong t0 = 0, t1 = 0;
		clGetEventProfilingInfo( done, CL_PROFILING_COMMAND_START, sizeof( t0 ), &t0, nullptr );
		clGetEventProfilingInfo( done, CL_PROFILING_COMMAND_END, sizeof( t1 ), &t1, nullptr );
		clReleaseEvent( done );
		if (e != CL_SUCCESS) { error = Describe( "kernel execution", e ); return false; }
		if (ms) *ms = (double)( t1 - t0 ) * 1e-6;
		return true;
	}

private:
	bool Run( const Device& dev, cl_kernel kernel, const tinybvh::GPURay* in, uint32_t count, void* out, size_t resultSize, double* ms )
	{
		if (!kernel) { error = "the program has no kernel for this layout (not built?)"; return false; }
		if (!Prepare( dev, in, count, resultSize ) || !Launch( dev, kernel, count, ms )) return false;
		return count == 0 || results.Read( dev, out, (size_t)count * resultSize, &error );
	}
};

/// A GPURay from a tinybvh::Ray (origin, direction as normalised by the Ray, tmax = ray.hit.t).
inline tinybvh::GPURay ToGPURay( const tinybvh::Ray& r )
{
	tinybvh::GPURay g;
	g.ox = r.O.x, g.oy = r.O.y, g.oz = r.O.z, g.tmax = r.hit.t;
	g.dx = r.D.x, g.dy = r.D.y, g.dz = r.D.z, g.mask = r.mask;
	return g;
}

} // namespace tinybvh_cl
