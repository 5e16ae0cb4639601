// test_serialize.cpp - BVH::Save / Load: round trips (plain and indexed) give the same tree and the
// same hits; Load refuses (false, a reason, an empty and usable BVH) missing, truncated, corrupt,
// foreign-version, foreign-layout and mismatching files, including thousands of fuzzed ones.
#include <algorithm>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#ifdef _WIN32
#include <process.h>
#define TBT_PID _getpid()
#else
#include <unistd.h>
#define TBT_PID getpid()
#endif

#include "maint_checks.h"

using tinybvh::bvhvec3;
using tinybvh::bvhvec4;
using tinybvh::BVH;

namespace
{

// Per process and test: ctest runs every test as its own process, several at a time.
std::string TempPath( const std::string& name )
{
	const ::testing::TestInfo* test = ::testing::UnitTest::GetInstance()->current_test_info();
	const std::string tag = std::to_string( (long)TBT_PID ) + "_" + ( test ? test->name() : "x" );
	std::string file = "tinybvh_test_serialize_" + tag + "_" + name;
	for (char& c : file) if (c == '/') c = '_';
	return ( std::filesystem::temp_directory_path() / file ).string();
}

std::vector<uint8_t> ReadBytes( const std::string& path )
{
	std::ifstream f( path, std::ios::binary );
	return std::vector<uint8_t>( std::istreambuf_iterator<char>( f ), std::istreambuf_iterator<char>() );
}

void WriteBytes( const std::string& path, const std::vector<uint8_t>& bytes, size_t count )
{
	std::ofstream f( path, std::ios::binary | std::ios::trunc );
	f.write( (const char*)bytes.data(), (std::streamsize)count );
}

// The checksum of the documented format, written independently: FNV-style over 32-bit words, then
// the tail bytes, then the length.
uint64_t FormatChecksum( const uint8_t* p, size_t bytes )
{
	uint64_t h = 0xcbf29ce484222325ull;
	for (size_t i = 0; i + 4 <= bytes; i += 4) h = ( h ^ ( (uint32_t)p[i] | (uint32_t)p[i + 1] << 8 | (uint32_t)p[i + 2] << 16 | (uint32_t)p[i + 3] << 24 ) ) * 0x100000001b3ull;
	uint32_t tail = 0;
	for (size_t i = bytes & ~(size_t)3, k = 0; i < bytes; i++, k++) tail |= (uint32_t)p[i] << ( 8 * k );
	h = ( h ^ tail ) * 0x100000001b3ull;
	return ( h ^ (uint64_t)bytes ) * 0x100000001b3ull;
}
void ResealHeader( std::vector<uint8_t>& b )
{
	const uint64_t sum = FormatChecksum( b.data(), 88 );
	memcpy( b.data() + 88, &sum, 8 );
}

// An object that failed to load: empty (every ray misses), usable (it builds and traces).
::testing::AssertionResult EmptyAndUsable( BVH& bvh, const std::vector<bvhvec4>& tris )
{
	if (bvh.idxCount != 0 || bvh.triCount != 0) return ::testing::AssertionFailure() << "not empty: " << bvh.idxCount << " refs";
	tinybvh::Ray ray( bvhvec3( 0, 0, -100 ), bvhvec3( 0, 0, 1 ) );
	bvh.Intersect( ray );
	if (ray.hit.t != 1e30f || bvh.IsOccluded( ray )) return ::testing::AssertionFailure() << "an empty tree hit something";
	bvh.Build( tris.data(), (uint32_t)( tris.size() / 3 ) );
	std::string why;
	if (!bvh.Validate( &why ) || bvh.idxCount == 0) return ::testing::AssertionFailure() << "cannot build afterwards: " << why;
	return ::testing::AssertionSuccess();
}

class SceneSerialize : public ::testing::TestWithParam<std::string>
{
};

TEST_P( SceneSerialize, RoundTripGivesTheSameTreeAndHits )
{
	TBT_LOAD_SCENE( mesh, GetParam() );
	const uint32_t n = mesh.triCount;
	const std::string path = TempPath( GetParam() + ".bvh" );
	for (int indexed = 0; indexed < 2; indexed++)
	{
		BVH bvh;
		if (indexed) bvh.Build( mesh.positions.data(), mesh.indices.data(), n );
		else bvh.Build( mesh.tris.data(), n );
		if (GetParam() == "legocar") { ASSERT_TRUE( bvh.Optimize() ); }  // an optimised tree saves like any other
		ASSERT_TRUE( bvh.Save( path.c_str() ) ) << bvh.LastError();
		BVH loaded;
		loaded.buildThreads = 1;
		const bool ok = indexed ? loaded.Load( path.c_str(), mesh.positions.data(), mesh.indices.data(), n ) : loaded.Load( path.c_str(), mesh.tris.data(), n );
		ASSERT_TRUE( ok ) << loaded.LastError();
		EXPECT_STREQ( loaded.LastError(), "" );
		EXPECT_EQ( loaded.buildThreads, 1u ) << "Load must keep the object's settings";
		ASSERT_TRUE( tbt::ValidBVH( loaded ) );
		ASSERT_TRUE( tbt::SameTree( loaded, bvh ) );
		EXPECT_EQ( loaded.SAHCost(), bvh.SAHCost() );
		const tbt::SceneBounds bounds = tbt::BoundsOf( tbt::Floats( mesh.tris ), n );
		const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( tbt::Floats( mesh.tris ), n, bounds, tbt::TestRayCount( 20000 ), 21 );
		std::string why;
		EXPECT_TRUE( tbt::IdenticalHits( tbt::TraceClosest( bvh, rays ), tbt::TraceClosest( loaded, rays ), &why ) ) << why;
		EXPECT_TRUE( tbt::MatchesOracle( loaded, mesh.tris, 5000, 22 ) );
		EXPECT_TRUE( loaded.Refit() ) << loaded.LastError();  // a loaded tree is packed like a build
		// the other form of input is refused
		BVH other;
		EXPECT_FALSE( indexed ? other.Load( path.c_str(), mesh.tris.data(), n ) : other.Load( path.c_str(), mesh.positions.data(), mesh.indices.data(), n ) );
		EXPECT_NE( std::string( other.LastError() ).find( "indexed" ), std::string::npos ) << other.LastError();
	}
	std::remove( path.c_str() );
}

INSTANTIATE_TEST_SUITE_P( Scenes, SceneSerialize, ::testing::Values( "teapot", "bunny_lowres", "legocar", "samurai_monastry" ) );

// The same tree gives the same file, byte for byte, whatever the object held before: the unused
// node slot 1 is zeroed, not left with what an earlier build (or BuildAVX's records) put there.
TEST( SerializeBytes, SameTreeSameFile )
{
	TBT_LOAD_SCENE( mesh, "bunny_lowres" );
	TBT_LOAD_SCENE( other, "teapot" );
	const std::string pathA = TempPath( "a.bvh" ), pathB = TempPath( "b.bvh" );
	for (int avx = 0; avx < 2; avx++)
	{
		BVH fresh, reused;
		reused.buildThreads = fresh.buildThreads = 1;
		if (avx) reused.BuildAVX( other.tris.data(), other.triCount ), reused.BuildAVX( mesh.tris.data(), mesh.triCount );
		else reused.Build( other.tris.data(), other.triCount ), reused.Build( mesh.tris.data(), mesh.triCount );
		if (avx) fresh.BuildAVX( mesh.tris.data(), mesh.triCount ); else fresh.Build( mesh.tris.data(), mesh.triCount );
		ASSERT_GT( fresh.usedNodes, 2u );
		ASSERT_TRUE( fresh.Save( pathA.c_str() ) ) << fresh.LastError();
		ASSERT_TRUE( reused.Save( pathB.c_str() ) ) << reused.LastError();
		const std::vector<uint8_t> a = ReadBytes( pathA ), b = ReadBytes( pathB );
		ASSERT_FALSE( a.empty() );
		EXPECT_TRUE( a == b ) << ( avx ? "BuildAVX" : "Build" ) << ": the files differ";
		const uint8_t* slot1 = (const uint8_t*)( fresh.bvhNode + 1 );
		EXPECT_TRUE( std::all_of( slot1, slot1 + sizeof( BVH::BVHNode ), []( uint8_t c ) { return c == 0; } ) );
	}
	std::remove( pathA.c_str() ), std::remove( pathB.c_str() );
}

TEST( SerializeHQ, SpatialSplitTreeRoundTrip )
{
	TBT_LOAD_SCENE( mesh, "legocar" );
	const std::string path = TempPath( "hq.bvh" );
	BVH hq;
	hq.BuildHQ( mesh.tris.data(), mesh.triCount );
	ASSERT_GT( hq.idxCount, mesh.triCount );  // some triangles in several leaves
	ASSERT_TRUE( hq.Save( path.c_str() ) ) << hq.LastError();
	BVH loaded;
	ASSERT_TRUE( loaded.Load( path.c_str(), mesh.tris.data(), mesh.triCount ) ) << loaded.LastError();
	std::remove( path.c_str() );
	EXPECT_FALSE( loaded.refittable );
	EXPECT_EQ( loaded.idxCount, hq.idxCount );
	EXPECT_EQ( loaded.SAHCost(), hq.SAHCost() );
	std::string why;
	EXPECT_TRUE( loaded.Validate( &why ) ) << why;
	const tbt::SceneBounds bounds = tbt::BoundsOf( tbt::Floats( mesh.tris ), mesh.triCount );
	const std::vector<tbt::ORay> rays = tbt::MakeSceneRays( tbt::Floats( mesh.tris ), mesh.triCount, bounds, tbt::TestRayCount( 10000 ), 23 );
	EXPECT_TRUE( tbt::IdenticalHits( tbt::TraceClosest( hq, rays ), tbt::TraceClosest( loaded, rays ), &why ) ) << why;
}

class Serialize : public ::testing::Test
{
protected:
	void SetUp() override
	{
		const tbx::Mesh* m = tbt::LoadScene( "teapot" );
		ASSERT_NE( m, nullptr );
		tris = m->tris;
		n = m->triCount;
		path = TempPath( "teapot.bvh" ), bad = TempPath( "bad.bvh" );
		BVH bvh;
		bvh.Build( tris.data(), n );
		ASSERT_TRUE( bvh.Save( path.c_str() ) );
		bytes = ReadBytes( path );
		ASSERT_GT( bytes.size(), 96u );
	}
	void TearDown() override { std::remove( path.c_str() ), std::remove( bad.c_str() ); }
	// Loads the given bytes: must fail with a reason containing 'why' (if given) and leave the BVH empty and usable.
	void ExpectRefused( const std::vector<uint8_t>& b, const char* why, const char* what )
	{
		WriteBytes( bad, b, b.size() );
		BVH bvh;
		bvh.Build( tris.data(), n );  // a tree that a failed Load must drop
		EXPECT_FALSE( bvh.Load( bad.c_str(), tris.data(), n ) ) << what;
		EXPECT_STRNE( bvh.LastError(), "" ) << what;
		if (why) { EXPECT_NE( std::string( bvh.LastError() ).find( why ), std::string::npos ) << what << ": " << bvh.LastError(); }
		EXPECT_TRUE( EmptyAndUsable( bvh, tris ) ) << what;
	}
	std::vector<bvhvec4> tris;
	uint32_t n = 0;
	std::string path, bad;
	std::vector<uint8_t> bytes;
};

TEST_F( Serialize, DocumentedLayout )
{
	EXPECT_EQ( memcmp( bytes.data(), "tinybvh", 8 ), 0 );
	uint32_t w[8];
	memcpy( w, bytes.data() + 8, 32 );
	EXPECT_EQ( w[0], 0x01020304u );
	EXPECT_EQ( w[1], (uint32_t)TINYBVH_FILE_VERSION );
	EXPECT_EQ( w[2], (uint32_t)BVH::LAYOUT_BVH );
	EXPECT_EQ( w[5], 2u );  // blocks
	EXPECT_EQ( w[6], n );
	uint64_t sum;
	memcpy( &sum, bytes.data() + 88, 8 );
	EXPECT_EQ( sum, FormatChecksum( bytes.data(), 88 ) );
	BVH bvh;
	bvh.Build( tris.data(), n );
	EXPECT_EQ( bytes.size(), 96 + ( 16 + (size_t)bvh.usedNodes * 32 + 8 ) + ( 16 + (size_t)bvh.idxCount * 4 + 8 ) );
	EXPECT_EQ( memcmp( bytes.data() + 96, "NODE", 4 ), 0 );
	const size_t pidx = 96 + 16 + (size_t)bvh.usedNodes * 32 + 8;
	EXPECT_EQ( memcmp( bytes.data() + pidx, "PIDX", 4 ), 0 );
	memcpy( &sum, bytes.data() + pidx + 16 + bvh.idxCount * 4, 8 );
	EXPECT_EQ( sum, FormatChecksum( bytes.data() + pidx + 16, bvh.idxCount * 4 ) );
}

TEST_F( Serialize, RefusesForeignAndMismatchingFiles )
{
	BVH bvh;
	EXPECT_FALSE( bvh.Load( TempPath( "does_not_exist.bvh" ).c_str(), tris.data(), n ) );
	EXPECT_NE( std::string( bvh.LastError() ).find( "cannot open" ), std::string::npos );
	EXPECT_TRUE( EmptyAndUsable( bvh, tris ) );
	BVH nul;
	EXPECT_FALSE( nul.Load( nullptr, tris.data(), n ) );

	std::vector<uint8_t> b = bytes;
	b[0] = 'T';
	ExpectRefused( b, "not a tinybvh file", "magic" );
	b = bytes, std::swap( b[8], b[11] ), ResealHeader( b );
	ExpectRefused( b, "byte order", "byte order" );
	b = bytes, b[12] = (uint8_t)( TINYBVH_FILE_VERSION + 1 ), ResealHeader( b );
	ExpectRefused( b, "format version", "another format version" );
	b = bytes, b[16] = (uint8_t)BVH::LAYOUT_CWBVH, ResealHeader( b );
	ExpectRefused( b, "another layout", "another layout" );
	b = bytes, b[20] |= 2, ResealHeader( b );
	ExpectRefused( b, "custom", "custom geometry flag" );
	b = bytes, b[36] = 0xff, b[37] = 0xff, b[38] = 0xff, b[39] = 0x7f, ResealHeader( b );
	ExpectRefused( b, "impossible", "absurd idxCount" );
	b = bytes, b.push_back( 0 );
	ExpectRefused( b, "trailing", "trailing byte" );
	// other vertices, other counts
	std::vector<bvhvec4> moved = tris;
	moved[100].y += 1e-3f;
	BVH m;
	EXPECT_FALSE( m.Load( path.c_str(), moved.data(), n ) );
	EXPECT_NE( std::string( m.LastError() ).find( "vertices differ" ), std::string::npos ) << m.LastError();
	EXPECT_TRUE( EmptyAndUsable( m, tris ) );
	BVH c;
	EXPECT_FALSE( c.Load( path.c_str(), tris.data(), n - 1 ) );
	EXPECT_NE( std::string( c.LastError() ).find( "count" ), std::string::npos ) << c.LastError();
	// a consistent file (all checksums right) whose tree is wrong: caught by the tree check
	BVH built;
	built.Build( tris.data(), n );
	b = bytes;
	const size_t node2 = 96 + 16 + 2 * 32;  // node 2, the root's left child: shrink its box
	float minX;
	memcpy( &minX, b.data() + node2, 4 ), minX += 0.25f * ( built.aabbMax.x - built.aabbMin.x ), memcpy( b.data() + node2, &minX, 4 );
	const uint64_t sum = FormatChecksum( b.data() + 96 + 16, (size_t)built.usedNodes * 32 );
	memcpy( b.data() + 96 + 16 + (size_t)built.usedNodes * 32, &sum, 8 );
	ExpectRefused( b, "invalid", "resealed corrupt tree" );
}

TEST_F( Serialize, FuzzedFilesAreRefused )
{
	// every truncation length up to the header and beyond, thousands of single bit flips, random bursts
	tbt::Rng rng( 2024 );
	BVH bvh;
	std::vector<size_t> cuts;
	for (size_t i = 0; i < 200; i++) cuts.push_back( i );
	for (int i = 0; i < 800; i++) cuts.push_back( rng.Below( (uint32_t)bytes.size() ) );
	size_t refused = 0, tried = 0;
	for (size_t cut : cuts)
	{
		WriteBytes( bad, bytes, cut );
		tried++, refused += bvh.Load( bad.c_str(), tris.data(), n ) ? 0 : 1;
		ASSERT_EQ( bvh.idxCount, 0u ) << "a truncated file left a tree, cut at " << cut;
	}
	const uint32_t flips = tbt::TestRayCount( 3000 ) < 3000 ? 1000 : 3000;
	for (uint32_t i = 0; i < flips; i++)
	{
		std::vector<uint8_t> b = bytes;
		const uint32_t bit = i < 96 * 8 ? i : rng.Below( (uint32_t)b.size() * 8 );  // every header bit, then anywhere
		b[bit / 8] ^= (uint8_t)( 1u << ( bit % 8 ) );
		WriteBytes( bad, b, b.size() );
		const bool loaded = bvh.Load( bad.c_str(), tris.data(), n );
		tried++, refused += loaded ? 0 : 1;
		// every byte is under a checksum (the header's or its block's) or decides how much is read
		ASSERT_FALSE( loaded ) << "bit " << bit << " flipped and still loaded";
		ASSERT_EQ( bvh.idxCount, 0u );
	}
	for (int i = 0; i < 500; i++)
	{
		std::vector<uint8_t> b = bytes;
		const uint32_t at = rng.Below( (uint32_t)b.size() ), len = 1 + rng.Below( 64 );
		for (uint32_t k = at; k < at + len && k < b.size(); k++) b[k] = (uint8_t)rng.Next();
		WriteBytes( bad, b, b.size() );
		const bool loaded = bvh.Load( bad.c_str(), tris.data(), n );
		tried++, refused += loaded ? 0 : 1;
		if (loaded) { ASSERT_TRUE( tbt::ValidBVH( bvh ) ); }
	}
	EXPECT_GE( refused + 2, tried - 2 ) << refused << " of " << tried << " refused";
	EXPECT_TRUE( EmptyAndUsable( bvh, tris ) );
	// and the intact file still loads into the same object
	EXPECT_TRUE( bvh.Load( path.c_str(), tris.data(), n ) ) << bvh.LastError();
}

TEST_F( Serialize, SaveRefusals )
{
	BVH none;
	EXPECT_FALSE( none.Save( bad.c_str() ) );
	EXPECT_STRNE( none.LastError(), "" );
	BVH bvh;
	bvh.Build( tris.data(), n );
	EXPECT_FALSE( bvh.Save( "/nonexistent_dir_tinybvh/x.bvh" ) );
	EXPECT_NE( std::string( bvh.LastError() ).find( "cannot write" ), std::string::npos );
	EXPECT_FALSE( bvh.Save( nullptr ) );
	// an empty tree saves and loads
	BVH empty;
	empty.Build( tris.data(), 0 );
	ASSERT_TRUE( empty.Save( bad.c_str() ) ) << empty.LastError();
	BVH back;
	EXPECT_TRUE( back.Load( bad.c_str(), tris.data(), 0 ) ) << back.LastError();
	EXPECT_EQ( back.idxCount, 0u );
}

} // namespace
