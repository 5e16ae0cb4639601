# bench/: measurement programs. They validate their results before printing any figure and fail
# (non-zero exit) only when validation fails, never because of a timing.

# What a benchmark prints about how it was compiled: build type, CMAKE_CXX_FLAGS (+ the build type's
# flags) and the TINYBVH_ISA flags of tinybvh_isa.
string(TOUPPER "${CMAKE_BUILD_TYPE}" _tinybvh_bench_bt)
string(STRIP "${CMAKE_CXX_FLAGS} ${CMAKE_CXX_FLAGS_${_tinybvh_bench_bt}}" _tinybvh_bench_flags)
set(_tinybvh_bench_isa "$<JOIN:$<TARGET_PROPERTY:tinybvh_isa,INTERFACE_COMPILE_OPTIONS>, >")

# ---- tinybvh_bench: every tinybvh builder and layout against Embree 3 (see bench/README.md) ---------
find_package(embree 3 CONFIG QUIET)
if(embree_FOUND AND TARGET embree)
  add_executable(tinybvh_bench bench.cpp bench_rays.cpp bench_metrics.cpp bench_embree.cpp)
  target_link_libraries(tinybvh_bench PRIVATE
    tinybvh::tinybvh tbx_common tinybvh_isa tinybvh_shared embree Threads::Threads)
  target_compile_options(tinybvh_bench PRIVATE "$<IF:$<CXX_COMPILER_ID:MSVC>,/W4,-Wall;-Wextra>")
  target_compile_definitions(tinybvh_bench PRIVATE
    "TBX_BUILD_TYPE=\"${CMAKE_BUILD_TYPE}\""
    "TBX_CXX_FLAGS=\"${_tinybvh_bench_flags}\""
    "TBX_ISA_FLAGS=\"${_tinybvh_bench_isa}\"")
  # Quick mode: one small scene, few rays. Fails (exit 1) when any system disagrees with Embree;
  # the timings it prints mean nothing at this size and never fail the test.
  add_test(NAME bench_quick COMMAND tinybvh_bench --quick)
  # The same on a small voxel world, meshed by the bench (two triangles per exposed voxel face).
  add_test(NAME bench_quick_voxels COMMAND tinybvh_bench --quick --scene voxel:rock)
  set_tests_properties(bench_quick bench_quick_voxels PROPERTIES LABELS "bench" TIMEOUT 60)
  # ---- tinybvh_bench_tlas: TLAS build, TLAS vs baked BVH, TLAS vs Embree instancing -------------------
  add_executable(tinybvh_bench_tlas bench_tlas.cpp)
  target_link_libraries(tinybvh_bench_tlas PRIVATE tinybvh::tinybvh tbx_common tinybvh_isa tinybvh_shared embree Threads::Threads)
  target_compile_options(tinybvh_bench_tlas PRIVATE "$<IF:$<CXX_COMPILER_ID:MSVC>,/W4,-Wall;-Wextra>")
  add_test(NAME bench_tlas_quick COMMAND tinybvh_bench_tlas --quick)
  set_tests_properties(bench_tlas_quick PROPERTIES LABELS "bench" TIMEOUT 120)
  message(STATUS "tinybvh: Embree ${embree_VERSION} found, building tinybvh_bench")
else()
  message(STATUS "tinybvh: Embree 3 not found (find_package(embree 3 CONFIG)), skipping tinybvh_bench")
endif()

# ---- tinybvh_bench_optimize: what Optimize gains on Build and BuildHQ trees (no Embree needed) ------
# Built twice: with the header's bins, and with TINYBVH_TOP_BINS=8 (the classic 8-bin binned SAH at
# every level), since the binned builder's bins are a compile-time choice of the implementation.
foreach(_opt tinybvh_bench_optimize tinybvh_bench_optimize_bins8)
  add_executable(${_opt} bench_optimize.cpp)
  target_link_libraries(${_opt} PRIVATE tinybvh::tinybvh tbx_common tinybvh_isa tinybvh_shared Threads::Threads)
  target_compile_options(${_opt} PRIVATE "$<IF:$<CXX_COMPILER_ID:MSVC>,/W4,-Wall;-Wextra>")
  add_test(NAME ${_opt}_quick COMMAND ${_opt} --quick)
  set_tests_properties(${_opt}_quick PROPERTIES LABELS "bench" TIMEOUT 120)
endforeach()
target_compile_definitions(tinybvh_bench_optimize_bins8 PRIVATE TINYBVH_TOP_BINS=8)

# ---- tinybvh_bench_ab: this tiny_bvh.h against a baseline version, in one program -----------------
# Off unless TINYBVH_AB_BASELINE names a directory holding the baseline tiny_bvh.h (scripts/ab.sh
# puts one from git there). Each version is compiled once, its namespace renamed (bench_ab_variant.cpp).
set(TINYBVH_AB_BASELINE "" CACHE PATH "directory of the baseline tiny_bvh.h for tinybvh_bench_ab (empty: not built)")
if(TINYBVH_AB_BASELINE)
  if(NOT EXISTS "${TINYBVH_AB_BASELINE}/tiny_bvh.h")
    message(FATAL_ERROR "TINYBVH_AB_BASELINE: no tiny_bvh.h in ${TINYBVH_AB_BASELINE}")
  endif()
  foreach(_ab base this)
    add_library(tinybvh_ab_${_ab} OBJECT bench_ab_variant.cpp)
    target_compile_definitions(tinybvh_ab_${_ab} PRIVATE TINYBVH_AB_NS=tinybvh_ab_${_ab})
    target_link_libraries(tinybvh_ab_${_ab} PRIVATE tinybvh_isa)
  endforeach()
  target_include_directories(tinybvh_ab_base BEFORE PRIVATE "${TINYBVH_AB_BASELINE}")
  target_include_directories(tinybvh_ab_this BEFORE PRIVATE "${PROJECT_SOURCE_DIR}")
  add_executable(tinybvh_bench_ab bench_ab.cpp bench_rays.cpp $<TARGET_OBJECTS:tinybvh_ab_base> $<TARGET_OBJECTS:tinybvh_ab_this>)
  target_link_libraries(tinybvh_bench_ab PRIVATE tinybvh::tinybvh tbx_common tinybvh_isa tinybvh_shared Threads::Threads)
  target_compile_options(tinybvh_bench_ab PRIVATE "$<IF:$<CXX_COMPILER_ID:MSVC>,/W4,-Wall;-Wextra>")
endif()
