// test_memory.cpp - allocation through BVHContext: a counting allocator that checks alignment,
// double frees and foreign pointers; build / rebuild / destroy, copy and move in every form, failing
// allocators (onError, LastError, no crash, rays miss, recovery), and that building and tracing use
// nothing but the context (global operator new is counted during a single-threaded build).
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <new>
#include <set>
#include <unordered_map>
#include <unordered_set>
#include <utility>

#include "test_common.h"

using tinybvh::BVH;
using tinybvh::BVHContext;

// ---- global operator new, counted while a window is open ----------------------------------------------

namespace
{
std::atomic<bool> g_countNew( false );
std::atomic<size_t> g_newCalls( 0 );
thread_local int t_inAllocator = 0;  // the counting allocator's own bookkeeping is not counted
bool CountThis() { return g_countNew.load( std::memory_order_relaxed ) && t_inAllocator == 0; }
struct AllocatorScope
{
	AllocatorScope() { t_inAllocator++; }
	~AllocatorScope() { t_inAllocator--; }
};
} // namespace

void* operator new( std::size_t size )
{
	if (CountThis()) g_newCalls++;
	if (void* p = std::malloc( size ? size : 1 )) return p;
	throw std::bad_alloc();
}
void* operator new[]( std::size_t size )
{
	if (CountThis()) g_newCalls++;
	if (void* p = std::malloc( size ? size : 1 )) return p;
	throw std::bad_alloc();
}
void operator delete( void* p ) noexcept { std::free( p ); }
void operator delete[]( void* p ) noexcept { std::free( p ); }
void operator delete( void* p, std::size_t ) noexcept { std::free( p ); }
void operator delete[]( void* p, std::size_t ) noexcept { std::free( p ); }

namespace
{

// ---- the counting allocator ----------------------------------------------------------------------------

class CountingAllocator;
std::mutex g_registryLock;
std::set<const CountingAllocator*> g_registry;

class CountingAllocator
{
public:
	CountingAllocator() { std::lock_guard<std::mutex> g( g_registryLock ); g_registry.insert( this ); }
	~CountingAllocator() { std::lock_guard<std::mutex> g( g_registryLock ); g_registry.erase( this ); }
	CountingAllocator( const CountingAllocator& ) = delete;
	CountingAllocator& operator=( const CountingAllocator& ) = delete;

	BVHContext Context()
	{
		BVHContext c;
		c.malloc = Malloc, c.free = Free, c.onError = OnError, c.userdata = this;
		return c;
	}
	/// Allocations from now on: the first 'ok' succeed, the rest fail (-1: never fail).
	void FailAfter( long ok ) { std::lock_guard<std::mutex> g( lock ); failAfter = ok; }

	size_t Live() const { std::lock_guard<std::mutex> g( lock ); return live.size(); }
	size_t LiveBytes() const
	{
		std::lock_guard<std::mutex> g( lock );
		size_t b = 0;
		for (const auto& kv : live) b += kv.second;
		return b;
	}
	bool Owns( const void* p ) const { std::lock_guard<std::mutex> g( lock ); return live.count( const_cast<void*>( p ) ) != 0; }
	/// No leaks, no double or foreign frees, every block aligned; the reason otherwise.
	::testing::AssertionResult Clean() const
	{
		std::lock_guard<std::mutex> g( lock );
		if (!live.empty() || doubleFrees || unknownFrees || misaligned || wrongUserdata)
			return ::testing::AssertionFailure() << live.size() << " blocks leaked, " << doubleFrees << " double frees, "
												 << unknownFrees << " frees of unknown pointers, " << misaligned
												 << " misaligned blocks, " << wrongUserdata << " calls with foreign userdata";
		if (allocs != frees) return ::testing::AssertionFailure() << allocs << " allocations, " << frees << " frees";
		return ::testing::AssertionSuccess();
	}

	size_t allocs = 0, frees = 0, bytes = 0, failed = 0, nullFrees = 0;
	size_t doubleFrees = 0, unknownFrees = 0, misaligned = 0, wrongUserdata = 0;
	std::vector<std::string> errors;  // onError messages

private:
	static CountingAllocator* Self( void* userdata )
	{
		std::lock_guard<std::mutex> g( g_registryLock );
		return g_registry.count( (CountingAllocator*)userdata ) ? (CountingAllocator*)userdata : nullptr;
	}
	static void* Malloc( size_t size, void* userdata )
	{
		const AllocatorScope scope;
		CountingAllocator* self = Self( userdata );
		if (!self) { ADD_FAILURE() << "malloc called with foreign userdata"; return tinybvh::malloc64( size ); }
		std::lock_guard<std::mutex> g( self->lock );
		if (self->failAfter == 0) { self->failed++; return nullptr; }
		if (self->failAfter > 0) self->failAfter--;
		void* p = tinybvh::malloc64( size );  // also tests malloc64's alignment
		if (!p) { self->failed++; return nullptr; }
		if ((uintptr_t)p % 64) self->misaligned++;
		self->live[p] = size, self->freed.erase( p );
		self->allocs++, self->bytes += size;
		return p;
	}
	static void Free( void* p, void* userdata )
	{
		const AllocatorScope scope;
		CountingAllocator* self = Self( userdata );
		if (!self) { ADD_FAILURE() << "free called with foreign userdata"; return; }
		std::lock_guard<std::mutex> g( self->lock );
		if (!p) { self->nullFrees++; return; }
		auto it = self->live.find( p );
		if (it == self->live.end())
		{
			if (self->freed.count( p )) self->doubleFrees++; else self->unknownFrees++;
			return;  // never pass a bad pointer on
		}
		self->live.erase( it ), self->freed.insert( p ), self->frees++;
		tinybvh::free64( p );
	}
	static void OnError( const char* message, void* userdata )
	{
		const AllocatorScope scope;
		CountingAllocator* self = Self( userdata );
		if (!self) { ADD_FAILURE() << "onError called with foreign userdata"; return; }
		std::lock_guard<std::mutex> g( self->lock );
		self->errors.push_back( message ? message : "(null)" );
	}

	mutable std::mutex lock;
	std::unordered_map<void*, size_t> live;
	std::unordered_set<void*> freed;
	long failAfter = -1;
};

// ---- helpers -------------------------------------------------------------------------------------------

struct Scene
{
	const tbx::Mesh* mesh;
	std::vector<tbt::ORay> rays;
};

Scene Rays( const tbx::Mesh& m, size_t count, uint64_t seed )
{
	return { &m, tbt::MakeSceneRays( tbt::Floats( m.tris ), m.triCount, tbt::BoundsOf( tbt::Floats( m.tris ), m.triCount ), count, seed ) };
}

size_t HitCount( const std::vector<tbt::LibHit>& h )
{
	size_t n = 0;
	for (const tbt::LibHit& x : h) n += x.hit;
	return n;
}

// ---- tests ---------------------------------------------------------------------------------------------

TEST( Memory, BuildRebuildDestroyLeaveNothing )
{
	TBT_LOAD_SCENE( teapot, "teapot" );
	TBT_LOAD_SCENE( lego, "legocar" );
	CountingAllocator a;
	{
		BVH bvh( a.Context() );
		EXPECT_EQ( a.allocs, 0u ) << "constructing a BVH allocates nothing";
		bvh.Build( teapot.tris.data(), teapot.triCount );
		ASSERT_TRUE( tbt::ValidBVH( bvh ) );
		EXPECT_TRUE( a.Owns( bvh.bvhNode ) && a.Owns( bvh.primIdx ) ) << "buffers come from the context";
		const size_t liveAfterFirst = a.Live(), bytesAfterFirst = a.LiveBytes();
		const void* nodes = bvh.bvhNode;
		const void* idx = bvh.primIdx;
		// rebuild, same size: the buffers are reused; from this second build on the BVH also keeps
		// its build scratch (2 node slots per primitive), so a third build allocates nothing
		bvh.Build( teapot.tris.data(), teapot.triCount );
		ASSERT_TRUE( tbt::ValidBVH( bvh ) );
		EXPECT_EQ( a.Live(), liveAfterFirst + 1 );
		EXPECT_EQ( a.LiveBytes(), bytesAfterFirst + 2 * (size_t)teapot.triCount * sizeof( BVH::BVHNode ) );
		EXPECT_EQ( (const void*)bvh.bvhNode, nodes ) << "rebuilding at the same size reallocated the nodes";
		EXPECT_EQ( (const void*)bvh.primIdx, idx ) << "rebuilding at the same size reallocated primIdx";
		const size_t allocsAfterSecond = a.allocs, liveAfterSecond = a.Live();
		bvh.Build( teapot.tris.data(), teapot.triCount );
		EXPECT_EQ( a.allocs, allocsAfterSecond ) << "a third build at the same size allocated";
		EXPECT_EQ( a.Live(), liveAfterSecond );
		ASSERT_TRUE( tbt::ValidBVH( bvh ) );  // (Validate allocates its own scratch)
		// grow, shrink, other forms, empty
		bvh.Build( lego.tris.data(), lego.triCount );
		ASSERT_TRUE( tbt::ValidBVH( bvh ) );
		bvh.Build( teapot.tris.data(), teapot.triCount );
		ASSERT_TRUE( tbt::ValidBVH( bvh ) );
		bvh.Build( lego.positions.data(), lego.indices.data(), lego.triCount );
		ASSERT_TRUE( tbt::ValidBVH( bvh ) );
		bvh.BuildQuick( teapot.tris.data(), teapot.triCount );
		ASSERT_TRUE( tbt::ValidBVH( bvh ) );
		bvh.Build( teapot.tris.data(), 0 );
		ASSERT_TRUE( tbt::ValidBVH( bvh ) );
		EXPECT_TRUE( a.errors.empty() ) << "onError called without a failure: " << a.errors.front();
		EXPECT_STREQ( bvh.LastError(), "" );
	}
	EXPECT_TRUE( a.Clean() );
	EXPECT_GT( a.allocs, 0u );
	// the threaded build path (over 20k primitives) allocates through the context too
	TBT_LOAD_SCENE( bunny, "bunny" );
	{
		BVH bvh( a.Context() );
		bvh.Build( bunny.tris.data(), bunny.triCount );
		ASSERT_TRUE( tbt::ValidBVH( bvh ) );
		EXPECT_TRUE( a.Owns( bvh.bvhNode ) );
	}
	EXPECT_TRUE( a.Clean() );
}

TEST( Memory, CopiesAreDeepAndIndependent )
{
	TBT_LOAD_SCENE( lego, "legocar" );
	TBT_LOAD_SCENE( teapot, "teapot" );
	const Scene s = Rays( lego, 5000, 1 );
	CountingAllocator a, b;
	std::vector<tbt::LibHit> want;
	BVH* copy = nullptr;
	{
		BVH src( a.Context() );
		src.Build( lego.tris.data(), lego.triCount );
		ASSERT_TRUE( tbt::ValidBVH( src ) );
		want = tbt::TraceClosest( src, s.rays );
		ASSERT_GT( HitCount( want ), 0u );
		const size_t before = a.allocs;
		copy = new BVH( src );  // copy-construct
		EXPECT_GT( a.allocs, before ) << "the copy allocates through the source's context";
		EXPECT_EQ( copy->context.userdata, (void*)&a );
		EXPECT_NE( copy->bvhNode, src.bvhNode ) << "a copy must not share nodes";
		EXPECT_NE( copy->primIdx, src.primIdx );
		ASSERT_TRUE( tbt::ValidBVH( *copy ) );
		std::string why;
		EXPECT_TRUE( tbt::IdenticalHits( want, tbt::TraceClosest( *copy, s.rays ), &why ) ) << why;
		// rebuilding the source on other geometry leaves the copy as it was
		src.Build( teapot.tris.data(), teapot.triCount );
		EXPECT_TRUE( tbt::IdenticalHits( want, tbt::TraceClosest( *copy, s.rays ), &why ) ) << "after the source was rebuilt: " << why;

		// copy-assign over a BVH that owns buffers from another allocator
		BVH other( b.Context() );
		other.Build( teapot.tris.data(), teapot.triCount );
		ASSERT_GT( b.Live(), 0u );
		other = *copy;
		EXPECT_EQ( b.Live(), 0u ) << "copy-assign must free the old buffers through their own context";
		EXPECT_EQ( other.context.userdata, (void*)&a ) << "documented: the copy's context is the source's";
		ASSERT_TRUE( tbt::ValidBVH( other ) );
		EXPECT_TRUE( tbt::IdenticalHits( want, tbt::TraceClosest( other, s.rays ), &why ) ) << why;
		// self-assignment
		BVH& alias = other;
		other = alias;
		ASSERT_TRUE( tbt::ValidBVH( other ) );
		EXPECT_TRUE( tbt::IdenticalHits( want, tbt::TraceClosest( other, s.rays ), &why ) ) << "after self-assignment: " << why;
		// copy of an empty BVH, and assigning an empty one
		BVH empty( a.Context() );
		BVH emptyCopy( empty );
		EXPECT_EQ( HitCount( tbt::TraceClosest( emptyCopy, s.rays ) ), 0u );
		other = empty;
		EXPECT_EQ( HitCount( tbt::TraceClosest( other, s.rays ) ), 0u );
		other.Build( lego.tris.data(), lego.triCount );
		ASSERT_TRUE( tbt::ValidBVH( other ) );
	}
	// the source is gone: the copy still works
	ASSERT_TRUE( tbt::ValidBVH( *copy ) );
	std::string why;
	EXPECT_TRUE( tbt::IdenticalHits( want, tbt::TraceClosest( *copy, s.rays ), &why ) ) << "after the source died: " << why;
	delete copy;
	EXPECT_TRUE( a.Clean() );
	EXPECT_TRUE( b.Clean() );
}

TEST( Memory, MovesTransferAndLeaveTheSourceUsable )
{
	TBT_LOAD_SCENE( lego, "legocar" );
	TBT_LOAD_SCENE( teapot, "teapot" );
	const Scene s = Rays( lego, 5000, 2 );
	const Scene st = Rays( teapot, 3000, 3 );
	CountingAllocator a, b;
	{
		BVH src( a.Context() );
		src.Build( lego.tris.data(), lego.triCount );
		const std::vector<tbt::LibHit> want = tbt::TraceClosest( src, s.rays );
		const void* nodes = src.bvhNode;
		const size_t allocs = a.allocs;
		// move-construct: the buffers change hands, nothing is allocated
		BVH moved( std::move( src ) );
		EXPECT_EQ( a.allocs, allocs ) << "a move allocates nothing";
		EXPECT_EQ( (const void*)moved.bvhNode, nodes );
		ASSERT_TRUE( tbt::ValidBVH( moved ) );
		std::string why;
		EXPECT_TRUE( tbt::IdenticalHits( want, tbt::TraceClosest( moved, s.rays ), &why ) ) << why;
		// the moved-from BVH is empty but usable
		EXPECT_EQ( HitCount( tbt::TraceClosest( src, s.rays ) ), 0u ) << "a moved-from BVH must miss";  // NOLINT(bugprone-use-after-move)
		EXPECT_FALSE( src.IsOccluded( tbt::ToRay( s.rays[0] ) ) );
		EXPECT_TRUE( src.Validate() );
		src.Build( teapot.tris.data(), teapot.triCount );
		ASSERT_TRUE( tbt::ValidBVH( src ) );
		const std::vector<tbt::LibHit> teapotHits = tbt::TraceClosest( src, st.rays );
		EXPECT_GT( HitCount( teapotHits ), 0u );

		// move-assign over a BVH with buffers from another allocator
		BVH dst( b.Context() );
		dst.Build( teapot.tris.data(), teapot.triCount );
		ASSERT_GT( b.Live(), 0u );
		dst = std::move( moved );
		EXPECT_EQ( b.Live(), 0u ) << "move-assign must free the old buffers through their own context";
		ASSERT_TRUE( tbt::ValidBVH( dst ) );
		EXPECT_TRUE( tbt::IdenticalHits( want, tbt::TraceClosest( dst, s.rays ), &why ) ) << why;
		EXPECT_EQ( HitCount( tbt::TraceClosest( moved, s.rays ) ), 0u );  // NOLINT(bugprone-use-after-move)
		moved.Build( lego.tris.data(), lego.triCount );
		ASSERT_TRUE( tbt::ValidBVH( moved ) );
		EXPECT_TRUE( tbt::IdenticalHits( want, tbt::TraceClosest( moved, s.rays ), &why ) ) << "rebuilt after move: " << why;
		// self-move-assignment keeps a valid object
		BVH& alias = dst;
		dst = std::move( alias );
		dst.Build( teapot.tris.data(), teapot.triCount );
		ASSERT_TRUE( tbt::ValidBVH( dst ) );
		EXPECT_TRUE( tbt::IdenticalHits( teapotHits, tbt::TraceClosest( dst, st.rays ), &why ) ) << why;
		// moving an empty BVH
		BVH e1( b.Context() ), e2( std::move( e1 ) );
		e1 = std::move( e2 );
		EXPECT_EQ( HitCount( tbt::TraceClosest( e1, s.rays ) ), 0u );
	}
	EXPECT_TRUE( a.Clean() );
	EXPECT_TRUE( b.Clean() );
}

TEST( Memory, FailingAllocatorIsReportedAndRecovers )
{
	TBT_LOAD_SCENE( teapot, "teapot" );
	TBT_LOAD_SCENE( bunny, "bunny" );
	const Scene s = Rays( teapot, 2000, 4 );
	CountingAllocator a;
	// fail at the first, second, ... allocation of a build
	for (long ok = 0; ok < 12; ok++)
	{
		{
			BVH bvh( a.Context() );
			a.errors.clear();
			a.FailAfter( ok );
			const size_t failedBefore = a.failed;
			bvh.Build( teapot.tris.data(), teapot.triCount );
			a.FailAfter( -1 );
			const bool failed = a.failed > failedBefore;
			if (failed)
			{
				EXPECT_STRNE( bvh.LastError(), "" ) << "allocation " << ok << " failed: LastError() must say so";
				ASSERT_GE( a.errors.size(), 1u ) << "allocation " << ok << " failed: onError must be called";
				EXPECT_EQ( a.errors.back(), std::string( bvh.LastError() ) );
				EXPECT_EQ( HitCount( tbt::TraceClosest( bvh, s.rays ) ), 0u ) << "after a failed build rays miss";
				EXPECT_FALSE( bvh.IsOccluded( tbt::ToRay( s.rays[0] ) ) );
				EXPECT_TRUE( bvh.Validate() );
			}
			else
			{
				ASSERT_TRUE( tbt::ValidBVH( bvh ) ) << "allocation " << ok;
				EXPECT_STREQ( bvh.LastError(), "" );
			}
			// recovery: a later build with memory available succeeds and clears the error
			bvh.Build( teapot.tris.data(), teapot.triCount );
			ASSERT_TRUE( tbt::ValidBVH( bvh ) ) << "rebuild after failure at " << ok;
			EXPECT_STREQ( bvh.LastError(), "" ) << "a successful build clears LastError()";
			EXPECT_GT( HitCount( tbt::TraceClosest( bvh, s.rays ) ), 0u );
			// and a failing rebuild of a built BVH
			a.FailAfter( ok );
			bvh.Build( bunny.tris.data(), bunny.triCount );  // threaded path, needs bigger buffers
			a.FailAfter( -1 );
			EXPECT_TRUE( bvh.Validate() );
			if (bvh.idxCount == 0) { EXPECT_STRNE( bvh.LastError(), "" ); }
		}
		EXPECT_TRUE( a.Clean() ) << "after failing at allocation " << ok;
	}
	// an allocator that never succeeds; copies of a BVH whose allocator now fails
	{
		BVH bvh( a.Context() );
		a.FailAfter( 0 );
		bvh.Build( bunny.tris.data(), bunny.triCount );
		EXPECT_STRNE( bvh.LastError(), "" );
		a.FailAfter( -1 );
		bvh.Build( teapot.tris.data(), teapot.triCount );
		ASSERT_TRUE( tbt::ValidBVH( bvh ) );
		a.FailAfter( 0 );
		BVH copy( bvh );
		a.FailAfter( -1 );
		EXPECT_STRNE( copy.LastError(), "" ) << "a copy that could not allocate must say so";
		EXPECT_EQ( HitCount( tbt::TraceClosest( copy, s.rays ) ), 0u ) << "a copy that could not allocate must miss";
		copy.Build( teapot.tris.data(), teapot.triCount );
		ASSERT_TRUE( tbt::ValidBVH( copy ) );
	}
	EXPECT_TRUE( a.Clean() );
}

// The CPU wide layouts: a conversion that cannot allocate (the MBVH, its collapse tables, the nodes
// or the leaf blocks) is reported and leaves a layout whose rays miss, also where it held a tree
// before; the next conversion with memory recovers.
template <class Layout> void WideConversionFailures( const char* name )
{
	TBT_LOAD_SCENE( teapot, "teapot" );
	const Scene s = Rays( teapot, 2000, 4 );
	CountingAllocator a;
	{
		Layout wide( a.Context() );
		wide.bvh.Build( teapot.tris.data(), teapot.triCount );
		ASSERT_TRUE( wide.ConvertFrom( wide.bvh ) );
		const size_t hits = HitCount( tbt::TraceClosest( wide, s.rays ) );
		ASSERT_GT( hits, 0u );
		bool sawFailure = false;
		for (long ok = 0; ok < 8; ok++)
		{
			a.errors.clear();
			a.FailAfter( ok );
			const size_t failedBefore = a.failed;
			const bool converted = wide.ConvertFrom( wide.bvh );
			a.FailAfter( -1 );
			if (a.failed > failedBefore)
			{
				sawFailure = true;
				EXPECT_FALSE( converted ) << name << ": allocation " << ok;
				EXPECT_STRNE( wide.LastError(), "" ) << name << ": allocation " << ok;
				EXPECT_EQ( HitCount( tbt::TraceClosest( wide, s.rays ) ), 0u ) << name << ": after a failed conversion rays miss";
				EXPECT_FALSE( wide.IsOccluded( tbt::ToRay( s.rays[0] ) ) ) << name;
			}
			else EXPECT_TRUE( converted ) << name << ": allocation " << ok;
			ASSERT_TRUE( wide.ConvertFrom( wide.bvh ) ) << name << ": recovery after " << ok;
			EXPECT_EQ( HitCount( tbt::TraceClosest( wide, s.rays ) ), hits ) << name << ": recovery after " << ok;
		}
		EXPECT_TRUE( sawFailure ) << name << ": no allocation was failed";
	}
	EXPECT_TRUE( a.Clean() ) << name;
}

TEST( Memory, WideConversionFailureIsReportedAndRaysMiss )
{
	WideConversionFailures<tinybvh::BVH8_CPU>( "BVH8_CPU" );
	WideConversionFailures<tinybvh::BVH4_CPU>( "BVH4_CPU" );
}

// A TLAS traverses a second copy of its nodes (pairs) when it could allocate one; when not, it
// traverses its BVH nodes, reports nothing (the pairs are optional) and finds the same hits.
TEST( Memory, TLASWithoutItsPairsTracesTheSame )
{
	TBT_LOAD_SCENE( bunny, "bunny_lowres" );
	BVH blas;
	blas.Build( bunny.tris.data(), bunny.triCount );
	tinybvh::BVHBase* list[1] = { &blas };
	const float step = 1.2f * tinybvh::tinybvh_length( bunny.bmax - bunny.bmin );
	std::vector<tinybvh::BLASInstance> inst( 25 );
	std::vector<float> flat;  // the instances' triangles, for the rays
	for (uint32_t i = 0; i < 25; i++)
	{
		inst[i].transform[3] = step * ( i % 5 ), inst[i].transform[11] = step * ( i / 5 );
		for (const tinybvh::bvhvec4& v : bunny.tris) flat.insert( flat.end(), { v.x + inst[i].transform[3], v.y, v.z + inst[i].transform[11], 0 } );
	}
	const size_t tris = flat.size() / 12;
	const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( flat.data(), tris, tbt::BoundsOf( flat.data(), tris ), 4000, 17 );
	BVH reference;
	reference.Build( inst.data(), 25, list, 1 );
	const std::vector<tbt::LibHit> expected = tbt::TraceClosest( reference, rays );
	ASSERT_GT( HitCount( expected ), rays.size() / 20 );
	CountingAllocator a;
	size_t buildAllocs = 0;
	{
		BVH tlas( a.Context() );
		tlas.Build( inst.data(), 25, list, 1 );
		buildAllocs = a.allocs;
	}
	ASSERT_GT( buildAllocs, 1u );
	BVH tlas( a.Context() );
	a.FailAfter( (long)buildAllocs - 1 );  // the last one: the pairs
	tlas.Build( inst.data(), 25, list, 1 );
	a.FailAfter( -1 );
	EXPECT_EQ( a.failed, 1u );
	EXPECT_STREQ( tlas.LastError(), "" ) << "a TLAS without its pairs is still whole";
	const std::vector<tbt::LibHit> got = tbt::TraceClosest( tlas, rays );
	size_t differ = 0;
	for (size_t i = 0; i < rays.size(); i++)
		differ += got[i].hit != expected[i].hit || ( got[i].hit && got[i].t != expected[i].t );  // (the same t: a shared edge may give either triangle)
	EXPECT_EQ( differ, 0u );
	for (size_t i = 0; i < rays.size(); i += 7)
		EXPECT_EQ( tlas.IsOccluded( tbt::ToRay( rays[i] ) ), reference.IsOccluded( tbt::ToRay( rays[i] ) ) ) << "ray " << i;
}

TEST( Memory, NothingButTheContextAllocates )
{
	TBT_LOAD_SCENE( lego, "legocar" );
	const Scene s = Rays( lego, 2000, 5 );
	CountingAllocator a;
	BVH bvh( a.Context() );
	bvh.buildThreads = 1;
	g_newCalls = 0, g_countNew = true;
	bvh.Build( lego.tris.data(), lego.triCount );
	bvh.BuildQuick( lego.tris.data(), lego.triCount );
	bvh.Build( lego.positions.data(), lego.indices.data(), lego.triCount );
	g_countNew = false;
	EXPECT_EQ( g_newCalls.load(), 0u ) << "a single-threaded build called global operator new";
	// tracing allocates nothing at all
	const size_t allocs = a.allocs;
	g_newCalls = 0, g_countNew = true;
	size_t hits = 0;
	for (const tbt::ORay& r : s.rays)
	{
		tinybvh::Ray ray = tbt::ToRay( r );
		bvh.Intersect( ray );
		hits += ray.hit.t < 1e30f;
		hits += bvh.IsOccluded( tbt::ToRay( r, 1.0f ) ) ? 0 : 0;
	}
	g_countNew = false;
	EXPECT_EQ( g_newCalls.load(), 0u ) << "tracing called operator new";
	EXPECT_EQ( a.allocs, allocs ) << "tracing allocated through the context";
	EXPECT_GT( hits, 0u );
}

TEST( Memory, Malloc64IsAligned )
{
	for (size_t size : { (size_t)1, (size_t)7, (size_t)63, (size_t)64, (size_t)65, (size_t)1000, (size_t)1 << 20 })
	{
		void* p = tinybvh::malloc64( size );
		ASSERT_NE( p, nullptr ) << size;
		EXPECT_EQ( (uintptr_t)p % 64, 0u ) << size;
		std::memset( p, 0xab, size );  // the whole block is usable (ASan checks this)
		tinybvh::free64( p );
	}
	tinybvh::free64( nullptr );  // documented: ignored
}

} // namespace
