// sampling.cpp - loading the blue noise texture (see sampling.h).
#include "sampling.h"

#include "image.h"

namespace voxel
{

bool BlueNoise::Load( const std::string& path, std::string& error )
{
	tbx::Image8 im;
	if (!tbx::LoadImage( path, im, &error )) return false;
	if (im.channels < 2) { error = path + ": blue noise needs two channels (red, green), found " + std::to_string( im.channels ); return false; }
	w = im.width, h = im.height;
	rg.resize( (size_t)w * h * 2 );
	// texel values as the centres of 256 bins, so that the animated samples stay in [0, 1)
	for (int y = 0; y < h; y++) for (int x = 0; x < w; x++)
		rg[2 * ( x + (size_t)y * w )] = ( im.At( x, y, 0 ) + 0.5f ) / 256, rg[2 * ( x + (size_t)y * w ) + 1] = ( im.At( x, y, 1 ) + 0.5f ) / 256;
	return true;
}

} // namespace voxel
