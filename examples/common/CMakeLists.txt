# tbx_common: what examples, tests and benchmarks share - OBJ loading (mesh.h), voxel worlds
# (voxelfile.h), PNG output and image input (image.h), the shared-data path (paths.h), and the
# header-only camera.h, timer.h, parallel.h, options.h (command lines of the small examples), hits.h,
# spheres.h (spheres as custom geometry).
# It includes tiny_bvh.h WITHOUT the implementation: every executable compiles TINYBVH_IMPLEMENTATION
# in exactly one .cpp file of its own. Include as "common/mesh.h" or "mesh.h" (both folders are public).
#
# The imported dependency targets are made GLOBAL: tbx_common is static, so the executables that link
# it (in examples/, tests/, bench/) link these too and must be able to see them.
find_package(tinyobjloader CONFIG REQUIRED)  # Debian: libtinyobjloader-dev
set_target_properties(tinyobjloader::tinyobjloader PROPERTIES IMPORTED_GLOBAL TRUE)

# OpenImageIO (Debian: libopenimageio-dev). Debian 12's OpenImageIOConfig.cmake refuses to load
# without the command-line tools of the separate openimageio-tools package (which pulls in Qt), so
# pkg-config comes first; the CMake package is the fallback where OpenImageIO is installed in full.
find_package(PkgConfig QUIET)
if(PKG_CONFIG_FOUND)
  pkg_check_modules(TBX_OIIO QUIET IMPORTED_TARGET GLOBAL OpenImageIO)
endif()
if(TARGET PkgConfig::TBX_OIIO)
  set(TBX_OIIO_TARGET PkgConfig::TBX_OIIO)
  message(STATUS "tbx_common: OpenImageIO ${TBX_OIIO_VERSION} (pkg-config)")
else()
  find_package(OpenImageIO CONFIG REQUIRED)
  set_target_properties(OpenImageIO::OpenImageIO PROPERTIES IMPORTED_GLOBAL TRUE)
  set(TBX_OIIO_TARGET OpenImageIO::OpenImageIO)
  message(STATUS "tbx_common: OpenImageIO ${OpenImageIO_VERSION} (CMake package)")
endif()

find_package(ZLIB REQUIRED)  # voxelfile.cpp: the gzip voxel worlds (Debian: zlib1g-dev)
set_target_properties(ZLIB::ZLIB PROPERTIES IMPORTED_GLOBAL TRUE)
add_library(tbx_common STATIC mesh.cpp image.cpp paths.cpp voxelfile.cpp)
target_include_directories(tbx_common PUBLIC
  "${CMAKE_CURRENT_SOURCE_DIR}"
  "${CMAKE_CURRENT_SOURCE_DIR}/..")
target_link_libraries(tbx_common
  PUBLIC tinybvh::tinybvh tinybvh_shared tinybvh_isa Threads::Threads
  PRIVATE tinyobjloader::tinyobjloader ${TBX_OIIO_TARGET} ZLIB::ZLIB)
target_compile_options(tbx_common PRIVATE "$<IF:$<CXX_COMPILER_ID:MSVC>,/W4,-Wall;-Wextra>")
