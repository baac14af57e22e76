# layouts/: where bonds live, how they are traversed, each layout's
# evaluate-once sweep, and the registry of layouts by name. No MPI, no I/O.
add_library(perigrain_layouts STATIC
  csr_layout.cpp
  layout_registry.cpp
  sweep_plan.cpp
)
target_link_libraries(perigrain_layouts PUBLIC perigrain_kernel)
