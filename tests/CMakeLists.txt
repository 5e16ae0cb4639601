# tinybvh unit tests (issue item 10). One executable per concept, all on GoogleTest, every test
# labelled "unit" (the sanitizer run does `ctest -L unit` with TINYBVH_TEST_RAYS=20000).
#   tinybvh_impl   the implementation of tiny_bvh.h (default configuration), linked by the unit tests
#   tbt_oracle     the brute-force oracle; includes nothing of tiny_bvh.h, so the config tests share it
#   tbt_common     scenes, ray sets, checks against the oracle, the independent tree walk
# The test_config_* executables each compile tiny_bvh.h (header alone and implementation) with one
# set of configuration macros. macro_hygiene checks that the header leaves no unlisted macro behind.
#
# Executables (one concept each): test_math, test_memory, test_build, test_traversal (every scene,
# 200k rays each against the brute-force oracle), test_adversarial, test_threads, test_oracle (the
# yardstick itself), test_config_<name>. Run: ctest -L unit (add -j2), or any executable directly
# (gtest flags work, e.g. --gtest_filter=Adversarial.*). TINYBVH_TEST_RAYS=<n> sets the ray count
# of the ray-heavy tests.
find_package(GTest REQUIRED)
include(GoogleTest)

if(MSVC)
  set(_tbt_warnings /W4)
else()
  set(_tbt_warnings -Wall -Wextra)
endif()

add_library(tinybvh_impl STATIC tinybvh_impl.cpp)
target_link_libraries(tinybvh_impl PUBLIC tinybvh::tinybvh tinybvh_isa)
target_compile_options(tinybvh_impl PRIVATE ${_tbt_warnings})

add_library(tbt_oracle STATIC oracle.cpp shapes.cpp)
target_include_directories(tbt_oracle PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}")
target_link_libraries(tbt_oracle PUBLIC Threads::Threads)
target_compile_features(tbt_oracle PUBLIC cxx_std_17)
target_compile_options(tbt_oracle PRIVATE ${_tbt_warnings})

add_library(tbt_common STATIC test_common.cpp)
target_link_libraries(tbt_common PUBLIC tbt_oracle tbx_common tinybvh::tinybvh tinybvh_isa GTest::gtest)
target_compile_options(tbt_common PRIVATE ${_tbt_warnings})

# tbt_add_test(<name> <sources...>): a GoogleTest executable on the default configuration.
function(tbt_add_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE tbt_common tinybvh_impl GTest::gtest_main)
  target_compile_options(${name} PRIVATE ${_tbt_warnings})
  gtest_discover_tests(${name} PROPERTIES LABELS unit TIMEOUT 600 DISCOVERY_TIMEOUT 60)
endfunction()

tbt_add_test(test_traversal test_traversal.cpp)
tbt_add_test(test_build test_build.cpp)
tbt_add_test(test_adversarial test_adversarial.cpp)
tbt_add_test(test_memory test_memory.cpp)
tbt_add_test(test_threads test_threads.cpp)
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  # test_memory replaces global operator new/delete (malloc/free); GCC's pairing check misfires on that
  target_compile_options(test_memory PRIVATE -Wno-mismatched-new-delete)
endif()
tbt_add_test(test_math test_math.cpp)
tbt_add_test(test_oracle test_oracle.cpp)
tbt_add_test(test_wide test_wide.cpp)
tbt_add_test(test_builders test_builders.cpp)
# BVH_SoA, BVH_Double (RayEx) and BVH::Intersect256Rays against the plain BVH and the oracle
tbt_add_test(test_soa test_soa.cpp)
tbt_add_test(test_double test_double.cpp)
# TLAS / BLAS instancing against one flattened brute-force scene; IntersectSphere
tbt_add_test(test_tlas test_tlas.cpp)
tbt_add_test(test_packets test_packets.cpp)
# ... and their scalar fallbacks: compiled with TINYBVH_NO_SIMD (own implementation, oracle only)
add_executable(test_layouts_nosimd test_layouts_nosimd.cpp)
target_link_libraries(test_layouts_nosimd PRIVATE tinybvh::tinybvh tinybvh_isa tbt_oracle GTest::gtest_main)
target_compile_options(test_layouts_nosimd PRIVATE ${_tbt_warnings})
gtest_discover_tests(test_layouts_nosimd PROPERTIES LABELS unit TIMEOUT 300 DISCOVERY_TIMEOUT 60)
# maintenance: Refit; BVH_Verbose, Optimize, leaf operations, EPOCost; Save / Load (maint_checks.h)
tbt_add_test(test_refit test_refit.cpp)
tbt_add_test(test_optimize test_optimize.cpp)
tbt_add_test(test_serialize test_serialize.cpp)
# GPU layouts: test_gpu_layouts (CPU side, label unit); test_kernels (OpenCL, label kernels: skipped
# with a message where no OpenCL device exists; built only where OpenCL is found).
tbt_add_test(test_gpu_layouts test_gpu_layouts.cpp)
include(${PROJECT_SOURCE_DIR}/kernels/tinybvh_cl.cmake)
if(TINYBVH_HAVE_OPENCL)
  add_executable(test_kernels test_kernels.cpp)
  target_link_libraries(test_kernels PRIVATE tbt_common tinybvh_impl tinybvh_cl GTest::gtest_main)
  target_compile_options(test_kernels PRIVATE ${_tbt_warnings})
  # every test runs in its own process: the compiled program is cached in the build tree
  file(MAKE_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}/cl_cache)
  gtest_discover_tests(test_kernels PROPERTIES LABELS kernels TIMEOUT 600
                       ENVIRONMENT "TINYBVH_CL_CACHE=${CMAKE_CURRENT_BINARY_DIR}/cl_cache" DISCOVERY_TIMEOUT 60)
endif()

# ---- configurations: one executable each; NAME|MACRO,MACRO=VALUE,... ---------------------------------
set(_tbt_configs
  "default|"
  "no_simd|TINYBVH_NO_SIMD"
  "no_double|NO_DOUBLE_PRECISION_SUPPORT"
  "no_indexed|NO_INDEXED_GEOMETRY"
  "no_custom|NO_CUSTOM_GEOMETRY"
  "inst_idx_10|INST_IDX_BITS=10"
  "custom_vec|TINYBVH_USE_CUSTOM_VECTOR_TYPES"
  "custom_vec_no_double|TINYBVH_USE_CUSTOM_VECTOR_TYPES,NO_DOUBLE_PRECISION_SUPPORT"
  "all_off|TINYBVH_NO_SIMD,NO_DOUBLE_PRECISION_SUPPORT,NO_INDEXED_GEOMETRY,NO_CUSTOM_GEOMETRY,INST_IDX_BITS=16"
  "costs_bins|BVHBINS=64,HQBVHBINS=16,C_INT=2,C_TRAV=3")
# TINYBVH_TEST_CONFIGS: the names to build (default: all). Each compiles the whole implementation, so
# the sanitizer run of scripts/test.sh keeps only the scalar ones (the Release run builds them all).
set(TINYBVH_TEST_CONFIGS "all" CACHE STRING "Configuration tests to build: all, or a list of names (default;no_simd;...)")
set(_tbt_known "")
foreach(_entry IN LISTS _tbt_configs)
  string(REGEX REPLACE "\\|.*" "" _name "${_entry}")
  list(APPEND _tbt_known ${_name})
endforeach()
if(NOT TINYBVH_TEST_CONFIGS STREQUAL "all")
  foreach(_name IN LISTS TINYBVH_TEST_CONFIGS)
    if(NOT _name IN_LIST _tbt_known)
      message(FATAL_ERROR "TINYBVH_TEST_CONFIGS: unknown configuration '${_name}' (known: ${_tbt_known})")
    endif()
  endforeach()
endif()
foreach(_entry IN LISTS _tbt_configs)
  string(REPLACE "|" ";" _parts "${_entry}")
  list(GET _parts 0 _name)
  if(NOT TINYBVH_TEST_CONFIGS STREQUAL "all" AND NOT _name IN_LIST TINYBVH_TEST_CONFIGS)
    continue()
  endif()
  list(LENGTH _parts _n)
  set(_defs "")
  if(_n GREATER 1)
    list(GET _parts 1 _defs)
    string(REPLACE "," ";" _defs "${_defs}")
  endif()
  set(_target test_config_${_name})
  add_executable(${_target} config/test_config.cpp config/header_alone.cpp)
  target_include_directories(${_target} PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}/config")
  target_compile_definitions(${_target} PRIVATE ${_defs})
  target_link_libraries(${_target} PRIVATE tinybvh::tinybvh tinybvh_isa tbt_oracle GTest::gtest_main)
  target_compile_options(${_target} PRIVATE ${_tbt_warnings})
  gtest_discover_tests(${_target} TEST_PREFIX "${_name}." PROPERTIES LABELS unit TIMEOUT 300 DISCOVERY_TIMEOUT 60)
endforeach()

# ---- macro hygiene (GCC / Clang: needs -E -dD) ------------------------------------------------------
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  add_test(NAME macro_hygiene
           COMMAND ${CMAKE_COMMAND} -DCXX=${CMAKE_CXX_COMPILER} -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
                   -DWORK=${CMAKE_CURRENT_BINARY_DIR}/macro_hygiene -P ${CMAKE_CURRENT_SOURCE_DIR}/macro_hygiene.cmake)
  set_tests_properties(macro_hygiene PROPERTIES LABELS unit TIMEOUT 120)
endif()
