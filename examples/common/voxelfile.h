// voxelfile.h - voxel worlds from files: the gzip .bin worlds of ../shared/voxels and MagicaVoxel
// .vox models, both into one dense power-of-two grid. Part of tbx_common (examples/common).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace tbx
{

/// A dense cubic voxel world of size^3 cells over the unit cube, y up.
struct VoxelGrid
{
	uint32_t size = 0;            // cells per axis, a power of two (0 = empty grid)
	std::vector<uint32_t> cells;  // x + y*N + z*N*N, 0 = empty, 0x00RRGGBB colour + material id in the top 8 bits
};

/// Loads a voxel world into grid, chosen by content: a file starting with "VOX " is MagicaVoxel
/// (z-up models turned y-up, colours from the palette, several models side by side along x), anything
/// else is a gzip .bin world (three little-endian int32 sizes in a 12- or 16-byte header, told apart by
/// the decompressed length, then x*y*z uint32 cells). The world is the smallest power of two that
/// holds the model (at most 1024); a smaller model sits centred in x and z on the floor (y = 0).
/// False with "<path>: <reason>" in *error on a missing, corrupt or truncated file; grid is then empty.
bool LoadVoxelFile( const std::string& path, VoxelGrid& grid, std::string* error = nullptr );

} // namespace tbx
