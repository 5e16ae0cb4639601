// world.h - the voxel world of the voxel renderer: a dense N^3 grid over the unit cube (y up), and
// the scenes it can hold: the shared worlds and MagicaVoxel files (through tbx::LoadVoxelFile) and
// the procedural scenes of the voxel series.
#pragma once

#include <cstdint>
#include <string>

#include "voxelfile.h"

namespace voxel
{

// A cell is 0 (empty) or 0xMMRRGGBB: colour RRGGBB, material MM.
enum Material : uint32_t { DIFFUSE = 0, MIRROR = 1, GLASS = 2, EMISSIVE = 3 };
inline uint32_t MaterialOf( uint32_t cell ) { return cell >> 24; }
inline uint32_t Cell( uint32_t rgb, uint32_t material = DIFFUSE ) { return ( rgb & 0xffffff ) | ( material << 24 ); }

/// The grid (size N, a power of two; cells[x + y*N + z*N*N]) with what the DDA needs to cross empty
/// space quickly, "proximity clouds" (Cohen & Sheffer 1994) at two scales: per cell, the Chebyshev
/// distance to the nearest filled cell (0: filled; capped), and the same per 8^3 brick in bricks. It is
/// still one flat grid of cells: the distances only let a ray jump over cells known to be empty.
struct World : tbx::VoxelGrid
{
	// Both distance arrays carry kPad bytes past their last entry, so that the SIMD walk can fetch
	// 32 bits at any entry's address (a gather) and keep its low byte.
	std::vector<uint8_t> cellDistance;  // per cell, same order; at most CellCap()
	std::vector<uint8_t> bricks;        // per brick (bx + by*B + bz*B*B, B = ceil(N / 8)); at most kMaxSkip
	static constexpr size_t kPad = 3;
	bool skipEmpty = true;  // false: the plain cell-by-cell DDA, the distances unused (to measure what they gain)
	int blo[3] = { 0, 0, 0 }, bhi[3] = { 0, 0, 0 };  // box of the filled cells [blo, bhi), in cells; empty: all 0
	static constexpr int kMaxSkip = 16;
	static constexpr int kBrickShift = 3;  // bricks of 8^3 cells (4^3 measured no faster on viking)
	/// Cell distances are capped lower in large worlds, where computing them costs more.
	int CellCap() const { return size <= 128 ? 8 : size <= 256 ? 6 : 4; }
	/// Rebuilds the distances from cells; call after changing cells.
	void Update();
};

/// Fills world with a scene: "noise" (the series' template world: fractal noise, orange gradient),
/// "room" (part 2: a room with a red, a glass green and a blue cube, mirror floor), "pillars" (part 4:
/// a floor and four pillars), "furnace" (a white floor slab, for the white furnace test), a file name in
/// ../shared/voxels such as "viking" or "vox/chr_knight.vox", or a path to a .bin / .vox file.
/// size: world resolution (a power of two, 0 = the scene's own: 128 for procedural scenes); a file world
/// smaller than size is placed in the middle of the floor of the larger one. False with "<file>: <reason>"
/// in error when the scene cannot be made (unknown name, bad file, size not a power of two).
bool MakeScene( const std::string& scene, uint32_t size, World& world, std::string& error );

} // namespace voxel
