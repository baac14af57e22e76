# harness/: everything around the kernel: scenes, samples, the driver, output,
# (later) MPI. Library + the `perigrain` binary.
add_library(perigrain_harness STATIC
  image.cpp output.cpp plot.cpp
  scene.cpp
  packing.cpp meshing.cpp pack_command.cpp
  sample.cpp run_command.cpp
  verify_elastic.cpp verify_command.cpp
  study_command.cpp
  decomposition.cpp mpi_comm.cpp scale_command.cpp
  event_solver.cpp
)
# Checkpoint format and stop signals (issue 10): no I/O library beyond POSIX, so the
# unit tests and the fuzz target build without the driver.
add_library(perigrain_reliability STATIC checkpoint.cpp stop_signal.cpp)
target_link_libraries(perigrain_reliability PUBLIC perigrain_layouts)
target_link_libraries(perigrain_harness PUBLIC perigrain_reliability perigrain_layouts tomlplusplus::tomlplusplus
  CLI11::CLI11 fmt::fmt nlohmann_json::nlohmann_json hdf5::hdf5 stb)
# MPI (issue 5): harness/ only; kernel/ and layouts/ never see <mpi.h>.
target_link_libraries(perigrain_harness PUBLIC MPI::MPI_CXX)
# Event-driven solver (issue 9): Eigen stays inside event_solver.cpp.
target_link_libraries(perigrain_harness PRIVATE Eigen3::Eigen)

add_executable(perigrain main.cpp)
target_link_libraries(perigrain PRIVATE perigrain_harness)
set_target_properties(perigrain PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
# The study command runs harness/study/figures.py from the source tree after aggregating.
set_source_files_properties(study_command.cpp PROPERTIES COMPILE_DEFINITIONS PERIGRAIN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# `perigrain scale` runs harness/scaling/plot_scaling.py from the source tree.
set_property(SOURCE scale_command.cpp APPEND PROPERTY COMPILE_DEFINITIONS PERIGRAIN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
