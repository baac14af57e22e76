# `perigrain scale`: strong and weak scaling of the force kernel under mpiexec.
add_library(perigrain_scale STATIC scale_command.cpp)
target_link_libraries(perigrain_scale PUBLIC perigrain_parallel perigrain_io perigrain_layouts CLI11::CLI11
  PRIVATE nlohmann_json::nlohmann_json fmt::fmt)
perigrain_scripts(scale plot_scaling.py)
