// voxelfile.cpp - LoadVoxelFile (see voxelfile.h).
#include "voxelfile.h"

#include <cerrno>
#include <cstdio>
#include <cstring>

#include <zlib.h>

namespace tbx
{

namespace
{

constexpr uint32_t kMaxWorld = 1024;  // 4 GiB of cells; anything larger is taken for a corrupt header

uint32_t ReadU32( const uint8_t* p ) { return p[0] | ( p[1] << 8 ) | ( p[2] << 16 ) | ( (uint32_t)p[3] << 24 ); }

uint32_t WorldSize( uint32_t sx, uint32_t sy, uint32_t sz )
{
	uint32_t m = sx > sy ? sx : sy, n = 1;
	m = m > sz ? m : sz;
	while (n < m) n *= 2;
	return n;
}

// Model cells (x + y*sx + z*sx*sy) into the middle of an N^3 world, standing on y = 0.
void Place( VoxelGrid& grid, uint32_t sx, uint32_t sy, uint32_t sz, const uint32_t* model )
{
	const uint32_t N = grid.size, ox = ( N - sx ) / 2, oz = ( N - sz ) / 2;
	for (uint32_t z = 0; z < sz; z++) for (uint32_t y = 0; y < sy; y++) for (uint32_t x = 0; x < sx; x++)
		grid.cells[( x + ox ) + (size_t)y * N + (size_t)( z + oz ) * N * N] = model[x + (size_t)y * sx + (size_t)z * sx * sy];
}

bool Fail( const std::string& path, const std::string& reason, VoxelGrid& grid, std::string* error )
{
	grid = VoxelGrid();
	if (error) *error = path + ": " + reason;
	return false;
}

// The whole file, decompressed by zlib (which passes plain files through unchanged).
bool ReadGzip( const std::string& path, std::vector<uint8_t>& data, std::string& reason )
{
	gzFile f = gzopen( path.c_str(), "rb" );
	if (!f) { reason = std::string( "cannot open file (" ) + std::strerror( errno ) + ")"; return false; }
	const size_t limit = 16 + 4ull * kMaxWorld * kMaxWorld * kMaxWorld;
	std::vector<uint8_t> chunk( 1 << 20 );
	for (;;)
	{
		const int n = gzread( f, chunk.data(), (unsigned)chunk.size() );
		if (n < 0)
		{
			int code = 0;
			const char* msg = gzerror( f, &code );
			reason = std::string( "corrupt gzip stream (" ) + ( msg ? msg : "?" ) + ")";
			gzclose( f );
			return false;
		}
		if (n == 0) break;
		data.insert( data.end(), chunk.begin(), chunk.begin() + n );
		if (data.size() > limit) { gzclose( f ); reason = "decompresses to more than a 1024^3 world"; return false; }
	}
	// gzclose reports a stream that ended before its trailer (a truncated download) as Z_BUF_ERROR.
	const int rc = gzclose( f );
	if (rc == Z_BUF_ERROR) { reason = "truncated gzip stream"; return false; }
	if (rc != Z_OK) { reason = "corrupt gzip stream"; return false; }
	return true;
}

bool LoadBin( const std::string& path, VoxelGrid& grid, std::string* error )
{
	std::vector<uint8_t> data;
	std::string reason;
	if (!ReadGzip( path, data, reason )) return Fail( path, reason, grid, error );
	if (data.size() < 12) return Fail( path, "too short for a voxel header (" + std::to_string( data.size() ) + " bytes)", grid, error );
	const uint32_t sx = ReadU32( &data[0] ), sy = ReadU32( &data[4] ), sz = ReadU32( &data[8] );
	if (sx == 0 || sy == 0 || sz == 0 || sx > kMaxWorld || sy > kMaxWorld || sz > kMaxWorld)
		return Fail( path, "bad grid size " + std::to_string( (int32_t)sx ) + " x " + std::to_string( (int32_t)sy ) +
			" x " + std::to_string( (int32_t)sz ) + " in the header (1..1024 each)", grid, error );
	// The header is 12 bytes in some files and 16 (padded) in others: the length says which.
	const size_t payload = 4ull * sx * sy * sz;
	size_t header = 0;
	if (data.size() == 12 + payload) header = 12;
	else if (data.size() == 16 + payload) header = 16;
	else return Fail( path, "decompressed length " + std::to_string( data.size() ) + " matches neither a 12- nor a 16-byte header for " +
		std::to_string( sx ) + " x " + std::to_string( sy ) + " x " + std::to_string( sz ) + " voxels (truncated?)", grid, error );
	std::vector<uint32_t> model( (size_t)sx * sy * sz );
	for (size_t i = 0; i < model.size(); i++) model[i] = ReadU32( &data[header + 4 * i] );
	grid.size = WorldSize( sx, sy, sz );
	grid.cells.assign( (size_t)grid.size * grid.size * grid.size, 0 );
	Place( grid, sx, sy, sz, model.data() );
	return true;
}

// MagicaVoxel's default palette, for files without an RGBA chunk: a 6x6x6 colour cube (blue
// fastest, from 0xff down to 0x00, black left out), then ramps of red, green, blue and grey.
void DefaultPalette( uint32_t palette[256] )
{
	static const uint8_t cube[6] = { 0xff, 0xcc, 0x99, 0x66, 0x33, 0x00 };
	static const uint8_t ramp[10] = { 0xee, 0xdd, 0xbb, 0xaa, 0x88, 0x77, 0x55, 0x44, 0x22, 0x11 };
	int i = 0;
	for (int r = 0; r < 6; r++) for (int g = 0; g < 6; g++) for (int b = 0; b < 6; b++)
		if (r < 5 || g < 5 || b < 5) palette[i++] = ( cube[r] << 16 ) | ( cube[g] << 8 ) | cube[b];
	for (int c = 0; c < 4; c++) for (int k = 0; k < 10; k++)
		palette[i++] = c == 0 ? ramp[k] << 16 : c == 1 ? ramp[k] << 8 : c == 2 ? ramp[k] : ramp[k] * 0x010101u;
	palette[255] = 0;
}

// MagicaVoxel .vox: "VOX " version, then a MAIN chunk whose children are SIZE (x, y, z) + XYZI
// (count, then x y z colour-index bytes) per model, and an optional RGBA palette. Each chunk: id,
// content bytes, children bytes. Colour index i (1..255) is palette entry i - 1.
bool LoadVox( const std::string& path, const std::vector<uint8_t>& d, VoxelGrid& grid, std::string* error )
{
	struct Model { uint32_t sx, sy, sz; std::vector<uint8_t> xyzi; };
	std::vector<Model> models;
	uint32_t palette[256];
	DefaultPalette( palette );
	if (d.size() < 20 || std::memcmp( &d[8], "MAIN", 4 ) != 0) return Fail( path, "no MAIN chunk after the VOX header", grid, error );
	size_t p = 20 + ReadU32( &d[12] );  // children of MAIN follow its content
	const size_t end = d.size();
	while (p + 12 <= end)
	{
		const uint32_t content = ReadU32( &d[p + 4] ), children = ReadU32( &d[p + 8] );
		const size_t body = p + 12;
		if (content > end - body || children > end - body - content)
			return Fail( path, "chunk '" + std::string( (const char*)&d[p], 4 ) + "' runs past the end of the file (truncated?)", grid, error );
		if (std::memcmp( &d[p], "SIZE", 4 ) == 0)
		{
			if (content < 12) return Fail( path, "short SIZE chunk", grid, error );
			models.push_back( { ReadU32( &d[body] ), ReadU32( &d[body + 4] ), ReadU32( &d[body + 8] ), {} } );
			if (models.back().sx > 256 || models.back().sy > 256 || models.back().sz > 256)
				return Fail( path, "model larger than 256 voxels on a side", grid, error );
		}
		else if (std::memcmp( &d[p], "XYZI", 4 ) == 0)
		{
			if (models.empty() || !models.back().xyzi.empty()) return Fail( path, "XYZI chunk without its SIZE chunk", grid, error );
			const uint32_t count = content >= 4 ? ReadU32( &d[body] ) : 0;
			if (content < 4 || count > ( content - 4 ) / 4) return Fail( path, "XYZI chunk shorter than its voxel count", grid, error );
			models.back().xyzi.assign( d.begin() + body + 4, d.begin() + body + 4 + 4 * (size_t)count );
		}
		else if (std::memcmp( &d[p], "RGBA", 4 ) == 0)
		{
			if (content < 1024) return Fail( path, "short RGBA chunk", grid, error );
			for (int i = 0; i < 256; i++) palette[i] = ( d[body + 4 * i] << 16 ) | ( d[body + 4 * i + 1] << 8 ) | d[body + 4 * i + 2];
		}
		p = body + content + children;
	}
	if (p != end) return Fail( path, "file ends inside a chunk header (truncated?)", grid, error );
	if (models.empty()) return Fail( path, "no models (SIZE/XYZI chunks)", grid, error );
	// Models side by side along x with a one-voxel gap; z-up (x, y, z) becomes y-up (x, z, Y-1-y),
	// which keeps the handedness.
	uint32_t wx = 0, wy = 0, wz = 0;
	for (const Model& m : models) wx += m.sx + ( wx ? 1 : 0 ), wy = m.sz > wy ? m.sz : wy, wz = m.sy > wz ? m.sy : wz;
	if (wx > kMaxWorld) return Fail( path, "models too wide for a 1024^3 world", grid, error );
	std::vector<uint32_t> world( (size_t)wx * wy * wz, 0 );
	uint32_t x0 = 0;
	for (const Model& m : models)
	{
		for (size_t i = 0; i + 3 < m.xyzi.size(); i += 4)
		{
			const uint32_t x = m.xyzi[i], y = m.xyzi[i + 1], z = m.xyzi[i + 2], c = m.xyzi[i + 3];
			if (x >= m.sx || y >= m.sy || z >= m.sz || c == 0) continue;  // outside its model: ignored
			const uint32_t colour = palette[c - 1];
			world[( x0 + x ) + (size_t)z * wx + (size_t)( wz - 1 - y ) * wx * wy] = colour ? colour : 0x010101;  // black stays solid
		}
		x0 += m.sx + 1;
	}
	grid.size = WorldSize( wx, wy, wz );
	grid.cells.assign( (size_t)grid.size * grid.size * grid.size, 0 );
	Place( grid, wx, wy, wz, world.data() );
	return true;
}

} // namespace

bool LoadVoxelFile( const std::string& path, VoxelGrid& grid, std::string* error )
{
	grid = VoxelGrid();
	FILE* f = std::fopen( path.c_str(), "rb" );
	if (!f) return Fail( path, std::string( "cannot open file (" ) + std::strerror( errno ) + ")", grid, error );
	char magic[4] = {};
	const size_t got = std::fread( magic, 1, 4, f );
	if (got == 4 && std::memcmp( magic, "VOX ", 4 ) == 0)
	{
		std::vector<uint8_t> data;
		std::fseek( f, 0, SEEK_END );
		const long n = std::ftell( f );
		std::fseek( f, 0, SEEK_SET );
		if (n > 0) data.resize( (size_t)n );
		const bool ok = n > 0 && std::fread( data.data(), 1, data.size(), f ) == data.size();
		std::fclose( f );
		if (!ok) return Fail( path, "read error", grid, error );
		return LoadVox( path, data, grid, error );
	}
	std::fclose( f );
	if (got == 0) return Fail( path, "empty file", grid, error );
	return LoadBin( path, grid, error );
}

} // namespace tbx
