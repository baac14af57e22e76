cmake_minimum_required(VERSION 3.25)
project(PeriGrain VERSION 0.1.0 LANGUAGES CXX C)

option(PERIGRAIN_BUILD_TESTS "Build the GoogleTest suite" ON)
option(PERIGRAIN_BUILD_BENCH "Build the Google Benchmark micro-benchmarks" ON)
option(PERIGRAIN_NATIVE "Tune for the build machine (-march=native)" ON)
option(PERIGRAIN_SANITIZE "Build with AddressSanitizer + UBSan" OFF)
option(PERIGRAIN_SANITIZE_THREAD "Build with ThreadSanitizer (clang; OpenMP checked by libomp's archer tool)" OFF)
option(PERIGRAIN_FUZZ "Build the libFuzzer targets in tests/fuzz (clang; ASan + UBSan)" OFF)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(MPI REQUIRED COMPONENTS CXX)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
# SuiteSparse CHOLMOD (cmake/FindCHOLMOD.cmake): the event solver's sparse factor.
list(APPEND CMAKE_MODULE_PATH "${PROJECT_SOURCE_DIR}/cmake")
find_package(CHOLMOD 3 REQUIRED)
find_package(tomlplusplus REQUIRED)
find_package(CLI11 REQUIRED)
find_package(fmt REQUIRED)
find_package(nlohmann_json REQUIRED)
# Parallel HDF5 (Debian: libhdf5-openmpi-dev) so that MPI runs write one fields.h5
# collectively; a serial run is the 1-process case of the same library.
set(HDF5_PREFER_PARALLEL TRUE)
find_package(HDF5 REQUIRED COMPONENTS C)
if(NOT HDF5_IS_PARALLEL)
  message(WARNING "HDF5 without parallel support: MPI runs gather fields.h5 on rank 0")
else()
  # Parallel hdf5.h includes mpi.h: every user of hdf5::hdf5 needs MPI's headers.
  set_property(TARGET hdf5::hdf5 APPEND PROPERTY INTERFACE_LINK_LIBRARIES MPI::MPI_CXX)
endif()

# Arithmetic is defined by the source: no fast-math, no FMA contraction behind our
# back (every fused multiply-add is written with std::fma), so every layout, thread
# count and compiler flag set computes the same bits. -fno-math-errno lets gcc
# vectorise std::sqrt without changing its (correctly rounded) result.
add_library(perigrain_flags INTERFACE)
target_compile_options(perigrain_flags INTERFACE
  -ffp-contract=off -fno-math-errno -Wall -Wextra -Wno-unknown-pragmas
  $<$<BOOL:${PERIGRAIN_NATIVE}>:-march=native -mprefer-vector-width=256>)
target_include_directories(perigrain_flags INTERFACE ${PROJECT_SOURCE_DIR})
if(PERIGRAIN_SANITIZE)
  target_compile_options(perigrain_flags INTERFACE -fsanitize=address,undefined -fno-omit-frame-pointer)
  target_link_options(perigrain_flags INTERFACE -fsanitize=address,undefined)
endif()
if(PERIGRAIN_SANITIZE_THREAD)
  target_compile_options(perigrain_flags INTERFACE -fsanitize=thread -fno-omit-frame-pointer)
  target_link_options(perigrain_flags INTERFACE -fsanitize=thread)
endif()
if(PERIGRAIN_FUZZ)
  target_compile_options(perigrain_flags INTERFACE -fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  target_link_options(perigrain_flags INTERFACE -fsanitize=address,undefined)
endif()

add_subdirectory(kernel)
add_subdirectory(layouts)
add_subdirectory(harness)
add_subdirectory(python)
# The example scenes and studies, beside the scripts.
install(DIRECTORY examples/ DESTINATION share/perigrain/examples)

if(PERIGRAIN_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
elseif(PERIGRAIN_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
if(PERIGRAIN_BUILD_BENCH)
  add_subdirectory(bench)
endif()
