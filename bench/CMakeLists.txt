find_package(benchmark REQUIRED)

add_executable(bench_force_kernel bench_force_kernel.cpp)
target_link_libraries(bench_force_kernel PRIVATE perigrain_layouts benchmark::benchmark)

add_executable(bench_machine bench_machine.cpp)
target_link_libraries(bench_machine PRIVATE perigrain_flags benchmark::benchmark OpenMP::OpenMP_CXX)
