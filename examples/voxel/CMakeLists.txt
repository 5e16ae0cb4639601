# voxel: the physically based voxel renderer of the "Ray Tracing with Voxels" series (parts 1-6).
# voxel_core holds the renderer (world, DDA, sampling, camera / reprojection, modes, output) so that the
# command line (main.cpp, window.cpp) and the tests (test_voxel.cpp) share it.
add_library(voxel_core STATIC world.cpp dda.cpp view.cpp sampling.cpp render.cpp output.cpp tinybvh_impl.cpp)
target_include_directories(voxel_core PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}")
if(TARGET PkgConfig::TBX_OIIO)
  set(_voxel_oiio PkgConfig::TBX_OIIO)
else()
  set(_voxel_oiio OpenImageIO::OpenImageIO)
endif()
target_link_libraries(voxel_core PUBLIC tbx_common PRIVATE ${_voxel_oiio})
target_compile_options(voxel_core PRIVATE ${_tbx_example_warnings})

add_executable(voxel main.cpp window.cpp)
target_link_libraries(voxel PRIVATE voxel_core)
target_compile_options(voxel PRIVATE ${_tbx_example_warnings})
# The window needs GLFW and OpenGL (Debian: libglfw3-dev, libgl-dev); without them voxel is headless only.
find_package(glfw3 3.3 QUIET)
set(OpenGL_GL_PREFERENCE GLVND)
find_package(OpenGL QUIET)
if(glfw3_FOUND AND OpenGL_FOUND)
  target_link_libraries(voxel PRIVATE glfw OpenGL::GL)
  target_compile_definitions(voxel PRIVATE VOXEL_WITH_GLFW)
else()
  message(STATUS "voxel: GLFW / OpenGL not found, the voxel renderer is built without its window")
endif()

# ctests: every mode renders headless at a small size; a broken file fails with its name and reason.
foreach(_mode normals whitted stochastic reproject pt)
  add_test(NAME example_voxel_${_mode}
           COMMAND voxel --scene viking --mode ${_mode} --width 80 --height 50 --frames 2 --quiet
                   --out ${CMAKE_CURRENT_BINARY_DIR}/voxel_${_mode}.png)
  set_tests_properties(example_voxel_${_mode} PROPERTIES LABELS "examples" TIMEOUT 60)
endforeach()
add_test(NAME example_voxel_missing_file
         COMMAND ${CMAKE_COMMAND} "-DEXPECT_REGEX=no_such_world\\.bin: cannot open file"
                 -P ${PROJECT_SOURCE_DIR}/cmake/expect_failure.cmake --
                 $<TARGET_FILE:voxel> --scene ${CMAKE_CURRENT_BINARY_DIR}/no_such_world.bin --width 8 --height 8
                 --out ${CMAKE_CURRENT_BINARY_DIR}/never_written.png)
set_tests_properties(example_voxel_missing_file PROPERTIES LABELS "examples" TIMEOUT 60)

# The window, under a virtual X server where xvfb-run exists (Debian: xvfb, xauth, libgl1-mesa-dri):
# a few frames, then the framebuffer is saved as a PNG.
find_program(VOXEL_XVFB_RUN xvfb-run)
if(VOXEL_XVFB_RUN AND glfw3_FOUND AND OpenGL_FOUND)
  add_test(NAME example_voxel_window
           COMMAND ${VOXEL_XVFB_RUN} -a -s "-screen 0 1024x768x24" $<TARGET_FILE:voxel> --window --scene room --mode whitted
                   --width 160 --height 100 --frames 3 --screenshot ${CMAKE_CURRENT_BINARY_DIR}/voxel_window.png)
  set_tests_properties(example_voxel_window PROPERTIES LABELS "examples" TIMEOUT 60)
endif()

# unit tests of the renderer (GoogleTest, when available)
find_package(GTest QUIET)
if(GTest_FOUND)
  add_executable(test_voxel test_voxel.cpp)
  target_link_libraries(test_voxel PRIVATE voxel_core ZLIB::ZLIB GTest::gtest_main)
  target_compile_options(test_voxel PRIVATE ${_tbx_example_warnings})
  add_test(NAME test_voxel COMMAND test_voxel)
  set_tests_properties(test_voxel PROPERTIES LABELS "unit" TIMEOUT 120)
endif()
