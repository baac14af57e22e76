find_package(benchmark REQUIRED)

add_executable(bench_force_kernel bench_force_kernel.cpp)
target_link_libraries(bench_force_kernel PRIVATE perigrain_layouts benchmark::benchmark)

add_executable(bench_machine bench_machine.cpp)
target_link_libraries(bench_machine PRIVATE perigrain_flags benchmark::benchmark OpenMP::OpenMP_CXX)

# Hand-placed node arrays: the L1 way-predictor conflicts behind the 350 x 350 slowdown.
add_executable(bench_node_placement bench_node_placement.cpp)
target_link_libraries(bench_node_placement PRIVATE perigrain_flags benchmark::benchmark)

# The event solver's cost per broken bond against the grid (sparse factor size, memory).
add_executable(bench_event_solver bench_event_solver.cpp)
target_link_libraries(bench_event_solver PRIVATE perigrain_solvers benchmark::benchmark)
