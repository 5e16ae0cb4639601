// tinybvh_prelude.cl - the OpenCL C side of what the shared blocks of tiny_bvh.h expect
// ([gpu.shared.types] and [gpu.shared.trav]; their C++ side is in tiny_bvh.h, [trav.gpu]).
// kernels/tinybvh_cl.h builds every program as: this file, the two blocks cut out of tiny_bvh.h,
// then tinybvh_kernels.cl, each preceded by a #line directive so that build logs name the real
// file and line. OpenCL C 1.2 only: no 2.0 features, no extensions.

// The watertight triangle test needs a*b - c*d without fused multiply-adds (see [trav.gpu]).
#pragma OPENCL FP_CONTRACT OFF

typedef uint uint32_t;
#define TINYBVH_ALIGNED( x ) __attribute__( ( aligned( x ) ) )
#define TINYBVH_GPU_GLOBAL __global

static inline float tbvh_fmin( const float a, const float b ) { return fmin( a, b ); }  // drops a NaN operand
static inline float tbvh_fmax( const float a, const float b ) { return fmax( a, b ); }
static inline float tbvh_fabs( const float a ) { return fabs( a ); }
static inline int tbvh_isfinite( const float a ) { return isfinite( a ) ? 1 : 0; }
static inline uint tbvh_as_uint( const float f ) { return as_uint( f ); }
static inline float tbvh_as_float( const uint u ) { return as_float( u ); }
static inline uint tbvh_popc( const uint x ) { return popcount( x ); }
static inline uint tbvh_msb( const uint x ) { return 31 - clz( x ); }  // x != 0
static inline float tbvh_edge( const float a, const float b, const float c, const float d ) { return a * b - c * d; }
