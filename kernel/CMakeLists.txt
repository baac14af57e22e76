# kernel/: the physics of one bond, materials, the force-and-damage template,
# time integration. No MPI, no I/O.
add_library(perigrain_kernel STATIC
  horizon.cpp
  materials.cpp
)
target_link_libraries(perigrain_kernel PUBLIC perigrain_flags OpenMP::OpenMP_CXX)
