// output.h - writing the renderer's linear RGB result: PNG (8-bit, gamma 2.2) or EXR (linear half/float).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "dda.h"

namespace voxel
{

/// 8-bit RGB of linear colours: clamped to [0, 1], gamma-corrected (1 / 2.2) unless gamma is false.
std::vector<uint8_t> ToRGB8( const std::vector<float3>& linear, bool gamma );
/// Writes w x h linear colours: ".exr" (any case) as linear float EXR, anything else as PNG.
/// False with "<path>: <reason>" in error.
bool SaveImage( const std::string& path, int w, int h, const std::vector<float3>& linear, bool gamma, std::string& error );

} // namespace voxel
