# harness/: everything around the kernel: scenes, samples, the driver, output,
# (later) MPI. Library + the `perigrain` binary.
add_library(perigrain_harness STATIC
  image.cpp
  # --- packing & meshing (packing.cpp, meshing.cpp) ---
)
target_link_libraries(perigrain_harness PUBLIC perigrain_layouts tomlplusplus::tomlplusplus
  CLI11::CLI11 fmt::fmt nlohmann_json::nlohmann_json hdf5::hdf5 stb)
