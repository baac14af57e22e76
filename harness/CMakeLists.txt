# harness/: everything around the kernel: scenes, samples, the driver, output,
# (later) MPI. Library + the `perigrain` binary.
add_library(perigrain_harness STATIC
  image.cpp output.cpp plot.cpp
  scene.cpp
  packing.cpp meshing.cpp pack_command.cpp
  sample.cpp run_command.cpp
)
target_link_libraries(perigrain_harness PUBLIC perigrain_layouts tomlplusplus::tomlplusplus
  CLI11::CLI11 fmt::fmt nlohmann_json::nlohmann_json hdf5::hdf5 stb)

add_executable(perigrain main.cpp)
target_link_libraries(perigrain PRIVATE perigrain_harness)
set_target_properties(perigrain PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
