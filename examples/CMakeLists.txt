# Examples: one concept each (examples/<name>/), sharing examples/common (tbx_common, defined from the
# root CMakeLists so that tests and benchmarks can use it too). Every example is also a ctest
# (label "examples") whose exit code says whether it worked.

set(_tbx_example_warnings "$<IF:$<CXX_COMPILER_ID:MSVC>,/W4,-Wall;-Wextra>")

# minimal: the manual's first steps - a few triangles, one ray. Needs nothing but the header.
add_executable(minimal minimal/minimal.cpp)
target_link_libraries(minimal PRIVATE tinybvh::tinybvh tinybvh_isa)
target_compile_options(minimal PRIVATE ${_tbx_example_warnings})
add_test(NAME example_minimal COMMAND minimal)

# renderer: OBJ scene -> BVH -> primary + shadow rays on all threads -> PNG, with build ms and MRays/s.
add_executable(renderer renderer/renderer.cpp)
target_link_libraries(renderer PRIVATE tbx_common)
target_compile_options(renderer PRIVATE ${_tbx_example_warnings})
add_test(NAME example_renderer
         COMMAND renderer --width 160 --height 120 --repeat 1 --out ${CMAKE_CURRENT_BINARY_DIR}/renderer_test.png)
# A missing scene must fail with a message that names the file and the reason.
add_test(NAME example_renderer_missing_scene
         COMMAND ${CMAKE_COMMAND} "-DEXPECT_REGEX=no_such_scene\\.obj: cannot open file"
                 -P ${PROJECT_SOURCE_DIR}/cmake/expect_failure.cmake --
                 $<TARGET_FILE:renderer> ${CMAKE_CURRENT_BINARY_DIR}/no_such_scene.obj --width 8 --height 8
                 --out ${CMAKE_CURRENT_BINARY_DIR}/never_written.png)

set_tests_properties(example_minimal example_renderer example_renderer_missing_scene PROPERTIES
  LABELS "examples" TIMEOUT 120)

# Instancing ([tlas]): anim (static BuildHQ scene + animated bunny instances, TLAS every frame, one
# refitted BLAS), custom (custom-geometry spheres and triangles under one TLAS), collide
# (IntersectSphere), anim_double (the anim scene at 1e7 from the origin in double precision).
# Headless: each test writes its PNG(s) into the build folder.
foreach(_ex anim custom collide anim_double)
  add_executable(${_ex} ${_ex}/${_ex}.cpp)
  target_link_libraries(${_ex} PRIVATE tbx_common)
  target_compile_options(${_ex} PRIVATE ${_tbx_example_warnings})
endforeach()
# anim --window 1: the animation in a GLFW window (Debian: libglfw3-dev, libgl-dev); headless without.
find_package(glfw3 3.3 QUIET)
find_package(OpenGL QUIET)
if(glfw3_FOUND AND OpenGL_FOUND)
  target_link_libraries(anim PRIVATE glfw OpenGL::GL)
  target_compile_definitions(anim PRIVATE ANIM_WITH_GLFW)
endif()
add_test(NAME example_anim COMMAND anim --frames 2 --width 160 --height 100 --out ${CMAKE_CURRENT_BINARY_DIR}/anim_test)
add_test(NAME example_custom COMMAND custom --width 160 --height 120 --out ${CMAKE_CURRENT_BINARY_DIR}/custom_test.png)
add_test(NAME example_collide COMMAND collide --steps 100 --width 200 --height 100 --out ${CMAKE_CURRENT_BINARY_DIR}/collide_test.png)
add_test(NAME example_anim_double COMMAND anim_double --frames 2 --width 160 --height 100 --out ${CMAKE_CURRENT_BINARY_DIR}/anim_double_test)
set_tests_properties(example_anim example_custom example_collide example_anim_double PROPERTIES LABELS "examples" TIMEOUT 300)
# A bad command line: the reason and the usage, exit code 2 (expect_failure.cmake checks both).
foreach(_ex anim anim_double custom collide)
  add_test(NAME example_${_ex}_bad_option
           COMMAND ${CMAKE_COMMAND} "-DEXPECT_REGEX=unknown option --no-such-option.*usage: ${_ex}"
                   -P ${PROJECT_SOURCE_DIR}/cmake/expect_failure.cmake -- $<TARGET_FILE:${_ex}> --no-such-option)
  set_tests_properties(example_${_ex}_bad_option PROPERTIES LABELS "examples" TIMEOUT 60)
endforeach()

# voxel: the voxel renderer of the voxel series (parts 1-6), headless and in a window; see voxel/.
add_subdirectory(voxel)

# gpu_minimal: CPU build -> GPU layouts -> OpenCL device -> one batch of rays, checked against the CPU
# reference of each layout. Needs OpenCL (kernels/tinybvh_cl.cmake); exit 77 (skipped) without a device.
include(${PROJECT_SOURCE_DIR}/kernels/tinybvh_cl.cmake)
if(TINYBVH_HAVE_OPENCL)
  add_executable(gpu_minimal gpu_minimal/gpu_minimal.cpp)
  target_link_libraries(gpu_minimal PRIVATE tinybvh_cl tinybvh_isa)
  target_compile_options(gpu_minimal PRIVATE ${_tbx_example_warnings})
  add_test(NAME example_gpu_minimal COMMAND gpu_minimal)
  set_tests_properties(example_gpu_minimal PROPERTIES LABELS "examples;kernels" SKIP_RETURN_CODE 77 TIMEOUT 300)
  # Without any OpenCL driver (the ICD loader pointed at an empty vendor list) the example says so
  # and exits 77 rather than crashing.
  add_test(NAME example_gpu_minimal_no_device
           COMMAND ${CMAKE_COMMAND} -E env OCL_ICD_VENDORS=${CMAKE_CURRENT_BINARY_DIR}/no_opencl_vendors
                   ${CMAKE_COMMAND} "-DEXPECT_REGEX=skipped: no OpenCL device"
                   -P ${PROJECT_SOURCE_DIR}/cmake/expect_failure.cmake -- $<TARGET_FILE:gpu_minimal>)
  set_tests_properties(example_gpu_minimal_no_device PROPERTIES LABELS "examples;kernels" TIMEOUT 60)

  # gpu_pt: wavefront path tracer (generate / extend / shade / connect / finalize) over a TLAS_GPU of
  # samurai_monastry instances; the test renders 64 x 48 at 1 spp and checks the PNG.
  add_executable(gpu_pt gpu_pt/gpu_pt.cpp)
  target_link_libraries(gpu_pt PRIVATE tinybvh_cl tbx_common)
  target_compile_definitions(gpu_pt PRIVATE "GPU_PT_KERNEL_FILE=\"${CMAKE_CURRENT_SOURCE_DIR}/gpu_pt/gpu_pt.cl\"")
  target_compile_options(gpu_pt PRIVATE ${_tbx_example_warnings})
  add_test(NAME example_gpu_pt
           COMMAND ${CMAKE_COMMAND} -DGPU_PT=$<TARGET_FILE:gpu_pt> -DPNG=${CMAKE_CURRENT_BINARY_DIR}/gpu_pt_test.png
                   -P ${CMAKE_CURRENT_SOURCE_DIR}/gpu_pt/expect_png.cmake)
  set_tests_properties(example_gpu_pt PROPERTIES LABELS "examples;kernels" SKIP_REGULAR_EXPRESSION "skipped: no OpenCL device" TIMEOUT 300)
  add_test(NAME example_gpu_pt_missing_scene
           COMMAND ${CMAKE_COMMAND} "-DEXPECT_REGEX=no_such_scene\\.obj: cannot open file"
                   -P ${PROJECT_SOURCE_DIR}/cmake/expect_failure.cmake --
                   $<TARGET_FILE:gpu_pt> ${CMAKE_CURRENT_BINARY_DIR}/no_such_scene.obj --width 8 --height 8)
  add_test(NAME example_gpu_pt_no_device
           COMMAND ${CMAKE_COMMAND} -E env OCL_ICD_VENDORS=${CMAKE_CURRENT_BINARY_DIR}/no_opencl_vendors
                   ${CMAKE_COMMAND} "-DEXPECT_REGEX=skipped: no OpenCL device"
                   -P ${PROJECT_SOURCE_DIR}/cmake/expect_failure.cmake -- $<TARGET_FILE:gpu_pt> --width 8 --height 8
                   --out ${CMAKE_CURRENT_BINARY_DIR}/never_written.png)
  # A bad command line: the reason and the usage, exit code 2 (before any OpenCL device is looked for).
  add_test(NAME example_gpu_pt_bad_option
           COMMAND ${CMAKE_COMMAND} "-DEXPECT_REGEX=unknown option --no-such-option.*usage: gpu_pt"
                   -P ${PROJECT_SOURCE_DIR}/cmake/expect_failure.cmake -- $<TARGET_FILE:gpu_pt> --no-such-option)
  set_tests_properties(example_gpu_pt_missing_scene example_gpu_pt_no_device example_gpu_pt_bad_option PROPERTIES
    LABELS "examples;kernels" TIMEOUT 120)
endif()
