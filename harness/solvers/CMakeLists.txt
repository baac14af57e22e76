# The two solvers of a run: the snap-back control (snapback/, templates over the
# layout) and the event-driven exact reference (event/), with the run types and
# grips they share.
add_library(perigrain_solvers STATIC
  event/event_solver.cpp event/event_memory.cpp event/sparse_ldl_factor.cpp
  snapback/regime_warnings.cpp)
# Eigen stays inside event/event_solver.cpp, CHOLMOD inside event/sparse_ldl_factor.cpp.
target_link_libraries(perigrain_solvers PUBLIC perigrain_sample perigrain_parallel perigrain_io perigrain_layouts
  PRIVATE Eigen3::Eigen CHOLMOD::CHOLMOD fmt::fmt)
