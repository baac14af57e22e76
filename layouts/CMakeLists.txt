# layouts/: where bonds live, how they are traversed, and each layout's
# evaluate-once sweep. No MPI, no I/O.
add_library(perigrain_layouts STATIC
  csr_layout.cpp
  sweep_plan.cpp
)
target_link_libraries(perigrain_layouts PUBLIC perigrain_kernel)
