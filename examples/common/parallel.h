// parallel.h - a fork/join loop over rows (or any index range) with std::thread. Header-only;
// part of tbx_common.
#pragma once

#include <atomic>
#include <cstdint>
#include <thread>
#include <vector>

namespace tbx
{

/// Number of threads to use: requested when > 0, else all hardware threads (at least 1).
inline unsigned ThreadCount( unsigned requested = 0 )
{
	if (requested > 0) return requested;
	const unsigned n = std::thread::hardware_concurrency();
	return n > 0 ? n : 1;
}

/// Calls fn( i, thread ) for every i in [0, count), each i once, on up to `threads` threads (the
/// caller is thread 0); returns when all calls are done. The threads take the next i as they
/// finish one (a shared counter), so uneven items (rows of sky and of geometry) leave no thread
/// idle. (tinybvh_bench on this 2-core VM, bunny and samurai_monastry, Embree and BVH8_CPU alike:
/// 2 threads traced at 1.38-1.72x one thread's rate when each thread took every other item, and
/// at 1.84-1.97x this way.) fn must be safe to call concurrently for different i; which thread
/// runs which i is not fixed, so per-thread state must not change the result (sums of counters).
template <class F> void ParallelFor( uint32_t count, unsigned threads, F&& fn )
{
	threads = ThreadCount( threads );
	if (threads > count) threads = count > 0 ? count : 1;
	std::atomic<uint32_t> next{ 0 };
	auto work = [&fn, &next, count]( unsigned t ) {
		for (uint32_t i; ( i = next.fetch_add( 1, std::memory_order_relaxed ) ) < count;) fn( i, t );
	};
	std::vector<std::thread> pool;
	pool.reserve( threads - 1 );
	for (unsigned t = 1; t < threads; t++) pool.emplace_back( work, t );
	work( 0 );
	for (std::thread& th : pool) th.join();
}

} // namespace tbx
