# `perigrain scale`: strong and weak scaling of the force kernel under mpiexec.
add_library(perigrain_scale STATIC scale_command.cpp)
target_link_libraries(perigrain_scale PUBLIC perigrain_parallel perigrain_io perigrain_layouts CLI11::CLI11
  PRIVATE nlohmann_json::nlohmann_json fmt::fmt)
# It runs harness/scale/plot_scaling.py from the source tree.
set_source_files_properties(scale_command.cpp PROPERTIES COMPILE_DEFINITIONS PERIGRAIN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
