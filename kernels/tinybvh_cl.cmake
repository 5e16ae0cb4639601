# tinybvh_cl.cmake - defines the INTERFACE target tinybvh_cl (the OpenCL host helper
# kernels/tinybvh_cl.h) when the system OpenCL ICD loader and headers are found (Debian:
# ocl-icd-opencl-dev, opencl-headers; PoCL: pocl-opencl-icd). Sets TINYBVH_HAVE_OPENCL. Included by
# examples/ and tests/; the absolute paths of kernels/ and tiny_bvh.h are compiled in (run-time
# overrides: TINYBVH_KERNELS, TINYBVH_HEADER).
if(NOT TARGET tinybvh_cl)
  find_package(OpenCL QUIET)
  if(OpenCL_FOUND)
    add_library(tinybvh_cl INTERFACE)
    target_include_directories(tinybvh_cl INTERFACE "${PROJECT_SOURCE_DIR}/kernels")
    target_compile_definitions(tinybvh_cl INTERFACE
      "TINYBVH_KERNELS_DIR=\"${PROJECT_SOURCE_DIR}/kernels\""
      "TINYBVH_HEADER_FILE=\"${PROJECT_SOURCE_DIR}/tiny_bvh.h\"")
    target_link_libraries(tinybvh_cl INTERFACE tinybvh::tinybvh OpenCL::OpenCL)
    set(TINYBVH_HAVE_OPENCL ON)
  else()
    message(STATUS "tinybvh: OpenCL not found; the kernel tests and gpu_minimal are not built")
    set(TINYBVH_HAVE_OPENCL OFF)
  endif()
else()
  set(TINYBVH_HAVE_OPENCL ON)
endif()
