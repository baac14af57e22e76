# The `perigrain` binary: main (subcommands run, pack, scale, verify, study) and the
# run and pack commands; pack's matplotlib picture (packing_figure.py).
add_library(perigrain_app STATIC run_command.cpp pack_command.cpp)
target_link_libraries(perigrain_app PUBLIC perigrain_run perigrain_sample CLI11::CLI11
  PRIVATE nlohmann_json::nlohmann_json fmt::fmt)

add_executable(perigrain main.cpp)
target_compile_definitions(perigrain PRIVATE PERIGRAIN_VERSION="${PROJECT_VERSION}")
target_link_libraries(perigrain PRIVATE perigrain_app perigrain_verify perigrain_study perigrain_scale)
set_target_properties(perigrain PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
install(TARGETS perigrain RUNTIME DESTINATION bin)
perigrain_scripts(pack packing_figure.py)
