# layouts/: where bonds live and how they are traversed. No MPI, no I/O.
add_library(perigrain_layouts STATIC
  csr_layout.cpp
)
target_link_libraries(perigrain_layouts PUBLIC perigrain_kernel)
