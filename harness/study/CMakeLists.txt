# `perigrain study`: parametric studies run as `perigrain run` subprocesses, resumable,
# aggregated, with figures.
add_library(perigrain_study STATIC study_command.cpp)
target_link_libraries(perigrain_study PUBLIC perigrain_scene perigrain_io CLI11::CLI11
  PRIVATE nlohmann_json::nlohmann_json fmt::fmt hdf5::hdf5)
# It runs harness/study/figures.py from the source tree after aggregating.
set_source_files_properties(study_command.cpp PROPERTIES COMPILE_DEFINITIONS PERIGRAIN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
