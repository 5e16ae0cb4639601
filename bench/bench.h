// bench.h - what the parts of tinybvh_bench share: scenes, ray sets, tree views and the quality
// metrics (SAH, EPO, RRS). The program itself (systems registry, timing, output) is bench.cpp; Embree
// is behind bench_embree.h. Everything here is the benchmark's own code, independent of the library
// internals: it reads a tree only through the public BVHNode array and primIdx.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "mesh.h"
#include "tiny_bvh.h"

namespace bench
{

using tinybvh::bvhvec3;
using tinybvh::bvhvec4;

// ==== command lines ==================================================================================

/// "a,b,,c" -> { "a", "b", "c" }: the comma lists of the bench programs' options.
std::vector<std::string> SplitList( const std::string& s );

// ==== scenes =========================================================================================

/// A mesh to benchmark, from an OBJ file or meshed from a voxel world.
struct Scene
{
	std::string label;      // short name for tables: file name without extension
	std::string source;     // the file it came from
	tbx::Mesh mesh;         // tris (flat) and positions + indices (indexed) both filled
	float extent = 0;       // length of the bounding box diagonal
};

/// spec: a path to an .obj, a name under shared/scenes ("teapot"), or a voxel world: a path to a
/// .bin / .vox file or "voxel:NAME" for shared/voxels/NAME.bin, meshed by MeshVoxels;
/// "voxel:NAME:K" splits every exposed face into K x K quads (the same surface, K^2 times the triangles).
bool LoadScene( const std::string& spec, Scene& out, std::string* error );

/// The surface of a voxel grid: two triangles per voxel face whose neighbour is empty (or outside the
/// grid), in units of 1 / subdiv cells (the grid spans 0..size * subdiv on each axis, y up), outward
/// winding; subdiv > 1 splits each face into subdiv x subdiv quads. Fills both the flat and the
/// indexed form of the mesh (4 vertices per quad). Returns the triangle count.
uint32_t MeshVoxels( const std::vector<uint32_t>& cells, uint32_t size, tbx::Mesh& out, uint32_t subdiv = 1 );

// ==== rays ===========================================================================================

/// One ray as every system receives it: D has unit length, tmax is the far end (1e30: unbounded).
struct RaySpec
{
	bvhvec3 O; float tmax;
	bvhvec3 D; uint32_t pad;
};

enum RayKind { RAYS_PRIMARY = 0, RAYS_TILED, RAYS_SHADOW, RAYS_DIFFUSE, RAY_KINDS };
extern const char* const kRayKindName[RAY_KINDS];  // "primary", "tiled", "shadow", "diffuse"
inline bool IsOcclusion( RayKind k ) { return k == RAYS_SHADOW; }

struct View
{
	std::string name;       // "outside", "inside1", "near1", ...
	bvhvec3 eye, target, up;
	float fovDeg = 60;
	bvhvec3 light;          // the point light of this view's shadow rays
};

struct RaySet
{
	RayKind kind = RAYS_PRIMARY;
	uint32_t view = 0;
	std::vector<RaySpec> rays;
};

/// Everything a scene is traced with, generated once and identical for every system; it can be
/// saved and loaded (SaveRays / LoadRays) so anyone can replay exactly these rays.
struct SceneRays
{
	uint32_t width = 0, height = 0;
	uint32_t triCount = 0;          // of the scene they were made for (LoadRays checks it)
	std::vector<View> views;
	std::vector<RaySet> sets;       // per view: primary, tiled, shadow, diffuse
	std::vector<RaySpec> rrs;       // the representative ray set of the RRS metric
	uint32_t rrsBucket[4] = {};     // rays per bucket: primary, short secondary, long secondary, sky
	bool interior = false;          // RRS spawners on a grid inside (true) or on a sphere around (false)
};

/// Generates the views and ray sets (see bench_rays.cpp for how). width and height must be multiples
/// of 16 (the tiled order groups 16 x 16 pixels as Intersect256Rays expects). ref: a BVH over the
/// mesh, used to find hits for the secondary rays and free space for the views (any correct BVH
/// gives the same rays up to ties). rrsCount: size of the RRS (0: none).
void MakeRays( const Scene& scene, const tinybvh::BVH& ref, uint32_t width, uint32_t height, uint32_t rrsCount,
	SceneRays& out );
bool SaveRays( const std::string& path, const SceneRays& rays, std::string* error );
/// False (with a reason) when the file is unreadable, corrupt, or made for a scene with another
/// triangle count than expectTris.
bool LoadRays( const std::string& path, uint32_t expectTris, SceneRays& rays, std::string* error );

// ==== trees and their quality ========================================================================

/// A binary tree in tinybvh's node format: root at 0, interior nodes have triCount 0 and children
/// at leftFirst and leftFirst + 1; leaves reference primIdx[leftFirst .. + triCount). Used for
/// tinybvh's trees and for Embree's rtcBuildBVH trees converted to the same format, so that one
/// formula scores both.
struct TreeView
{
	const tinybvh::BVH::BVHNode* nodes = nullptr;
	const uint32_t* primIdx = nullptr;
	uint32_t nodeSlots = 0;          // size of the nodes array
	uint32_t idxCount = 0;           // size of the primIdx array
};
TreeView ViewOf( const tinybvh::BVH& bvh );

struct TreeStats
{
	double sah = 0;                  // tinybvh's SAHCost formula, summed in double
	uint32_t nodes = 0, interior = 0, leaves = 0, refs = 0, maxLeaf = 0, maxDepth = 0;
	std::string problem;             // empty when the tree is well formed
};
/// Walks the tree; checks that every primitive < primCount is referenced at least once and that
/// references are in range (duplicates are allowed: spatial splits make them).
TreeStats WalkTree( const TreeView& tree, uint32_t primCount, float cTrav, float cInt );

/// End-Point Overlap (Aila, Karras, Laine: "On Quality Metrics of Bounding Volume Hierarchies",
/// HPG 2013): sum over nodes n of C(n) * (area of the scene's triangles inside n's box that are not
/// in n's subtree) / total triangle area; C = cTrav for interior nodes, cInt * count for leaves.
/// sampleStep > 1 evaluates every sampleStep-th triangle (an unbiased estimate, for quick runs).
double EPOCost( const TreeView& tree, const tbx::Mesh& mesh, float cTrav, float cInt, uint32_t sampleStep,
	unsigned threads );

/// Representative-ray-set cost (Bittner and Havran; the RRS of ../shared/seeds/bvh-quality-beyond-
/// sbvh.txt): average interior nodes visited and triangles tested per ray of a closest-hit traversal
/// (nearest child first), and cTrav * steps + cInt * tests.
struct RRSCost { double steps = 0, tests = 0, cost = 0; };
RRSCost EvaluateRRS( const TreeView& tree, const tbx::Mesh& mesh, const std::vector<RaySpec>& rays, float cTrav,
	float cInt, unsigned threads );

/// Sutherland-Hodgman: the part of the triangle inside the box, as a convex polygon into out (room
/// for 9 vertices); returns its vertex count (0 when nothing is inside).
int ClipTriangleToBox( const bvhvec3 tri[3], const bvhvec3& lo, const bvhvec3& hi, bvhvec3* out );
double PolygonArea( const bvhvec3* p, int n );

} // namespace bench
