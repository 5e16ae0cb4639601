// output.cpp - PNG / EXR output (see output.h).
#include "output.h"

#include <algorithm>
#include <cmath>

#include <OpenImageIO/imageio.h>

#include "image.h"

namespace voxel
{

std::vector<uint8_t> ToRGB8( const std::vector<float3>& linear, bool gamma )
{
	std::vector<uint8_t> out( linear.size() * 3 );
	for (size_t i = 0; i < linear.size(); i++) for (int c = 0; c < 3; c++)
	{
		float v = std::fmin( 1.0f, std::fmax( 0.0f, linear[i][c] ) );  // NaN becomes 0
		if (gamma) v = std::pow( v, 1 / 2.2f );
		out[3 * i + c] = (uint8_t)( v * 255 + 0.5f );
	}
	return out;
}

bool SaveImage( const std::string& path, int w, int h, const std::vector<float3>& linear, bool gamma, std::string& error )
{
	std::string ext = path.size() >= 4 ? path.substr( path.size() - 4 ) : "";
	std::transform( ext.begin(), ext.end(), ext.begin(), []( unsigned char c ) { return (char)std::tolower( c ); } );
	if (ext != ".exr")
	{
		const std::vector<uint8_t> rgb = ToRGB8( linear, gamma );
		return tbx::SavePNG( path, w, h, rgb.data(), &error );
	}
	auto out = OIIO::ImageOutput::create( path );
	if (!out) { error = path + ": OpenImageIO cannot write EXR"; return false; }
	const OIIO::ImageSpec spec( w, h, 3, OIIO::TypeDesc::FLOAT );
	if (!out->open( path, spec ) || !out->write_image( OIIO::TypeDesc::FLOAT, linear.data() ))
	{
		error = path + ": " + out->geterror();
		return false;
	}
	out->close();
	return true;
}

} // namespace voxel
