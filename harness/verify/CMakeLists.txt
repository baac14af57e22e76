# `perigrain verify`: elasticity, fracture energy, LEFM, composites, stability,
# snap-back and accuracy-against-cost checks; the event solver's reference runs.
add_library(perigrain_verify STATIC verify_command.cpp verify_elastic.cpp crack_path.cpp driver_run.cpp quasi_static.cpp
  reference.cpp pareto.cpp lefm_lattice.cpp)
target_link_libraries(perigrain_verify PUBLIC perigrain_sample perigrain_io perigrain_layouts CLI11::CLI11
  PRIVATE perigrain_solvers nlohmann_json::nlohmann_json fmt::fmt)
perigrain_scripts(verify checks_table.py pareto_table.py figures.py event_envelopes.py)
