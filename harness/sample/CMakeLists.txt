# Disk packings (`perigrain pack`), meshing onto the grid, the notched tensile sample.
add_library(perigrain_sample STATIC packing.cpp meshing.cpp sample.cpp)
target_link_libraries(perigrain_sample PUBLIC perigrain_scene perigrain_kernel PRIVATE perigrain_io fmt::fmt)
