// One version of tiny_bvh.h for tinybvh_bench_ab, compiled once per version with TINYBVH_AB_NS set
// (the namespace the header's "tinybvh" becomes, so that two versions link into one program) and
// with that version's directory first on the include path. It exports plain C functions on raw
// pointers: the two versions share no type.
#ifndef TINYBVH_AB_NS
#error "compile with -DTINYBVH_AB_NS=<namespace>"
#endif
#define tinybvh TINYBVH_AB_NS
#define TINYBVH_IMPLEMENTATION
#include "tiny_bvh.h"
#undef tinybvh
#include "bench_ab.h"
#include <cstring>

namespace {
namespace V = TINYBVH_AB_NS;

struct Tree
{
	V::BVH bvh;
	V::BVH_SoA soa;
	V::BVH4_CPU b4;
	V::BVH8_CPU b8;
	V::BVH tlas;  // AB_LAYOUT_TLAS_BVH8: one instance, identity transform, of b8
	V::BLASInstance inst;
	V::BVHBase* blas[1] = { &b8 };
	int layout = 0;
};

template <class L> void BuildWith( L& l, int builder, const V::bvhvec4* tris, unsigned n )
{
	if (builder == AB_BUILD_HQ) l.BuildHQ( tris, n );
	else l.Build( tris, n );
}

// fresh: each ray is made (V::Ray's constructor) just before it is traced, as a renderer does, so
// that its fields are recent stores; else the rays are traced where they lie.
template <class L> double TraceWith( const L& l, AbRay* rays, size_t n, bool anyHit, bool fresh )
{
	static_assert( sizeof( V::Ray ) == sizeof( AbRay ), "AbRay mirrors Ray" );
	double sum = 0;
	auto trace = [&]( V::Ray& r ) {
		if (anyHit) sum += l.IsOccluded( r ) ? 1 : 0;
		else l.Intersect( r ), sum += r.hit.t < 1e30f ? r.hit.t : 0;
	};
	for (size_t i = 0; i < n; i++)
	{
		V::Ray& stored = *reinterpret_cast<V::Ray*>( &rays[i] );
		if (!fresh) { trace( stored ); continue; }
		V::Ray made( stored.O, stored.D, stored.hit.t );
		trace( made );
	}
	return sum;
}
} // namespace

#define AB_CAT2( a, b ) a##b
#define AB_CAT( a, b ) AB_CAT2( a, b )

extern "C" void* AB_CAT( TINYBVH_AB_NS, _build )( const float* tris, unsigned n, int layout, int builder )
{
	Tree* t = new Tree;
	t->layout = layout;
	const V::bvhvec4* v = reinterpret_cast<const V::bvhvec4*>( tris );
	if (layout == AB_LAYOUT_BVH4_CPU) BuildWith( t->b4, builder, v, n );
	else if (layout == AB_LAYOUT_BVH_SOA) BuildWith( t->soa, builder, v, n );
	else if (layout == AB_LAYOUT_BVH8_CPU || layout == AB_LAYOUT_TLAS_BVH8) BuildWith( t->b8, builder, v, n );
	else BuildWith( t->bvh, builder, v, n );
	if (layout == AB_LAYOUT_TLAS_BVH8) t->tlas.Build( &t->inst, 1, t->blas, 1 );
	return t;
}

extern "C" double AB_CAT( TINYBVH_AB_NS, _trace )( void* tree, AbRay* rays, size_t n, int anyHit, int fresh )
{
	const Tree& t = *static_cast<Tree*>( tree );
	if (t.layout == AB_LAYOUT_BVH4_CPU) return TraceWith( t.b4, rays, n, anyHit != 0, fresh != 0 );
	if (t.layout == AB_LAYOUT_BVH_SOA) return TraceWith( t.soa, rays, n, anyHit != 0, fresh != 0 );
	if (t.layout == AB_LAYOUT_BVH8_CPU) return TraceWith( t.b8, rays, n, anyHit != 0, fresh != 0 );
	if (t.layout == AB_LAYOUT_TLAS_BVH8) return TraceWith( t.tlas, rays, n, anyHit != 0, fresh != 0 );
	return TraceWith( t.bvh, rays, n, anyHit != 0, fresh != 0 );
}

extern "C" void AB_CAT( TINYBVH_AB_NS, _free )( void* tree ) { delete static_cast<Tree*>( tree ); }
