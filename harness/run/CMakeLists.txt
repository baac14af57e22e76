# One run of a scene: the driver's phases (run_driver), the outputs a run writes
# (run_outputs), how the crack met the grains (crack_pattern), the output directory's
# guard and lock (output_dir), the memory estimate and its refusal (run_memory), the
# progress ETA (progress_eta) and the SI conversion (units); the matplotlib figures (figures.py).
add_library(perigrain_run STATIC crack_pattern.cpp output_dir.cpp run_driver.cpp run_memory.cpp run_outputs.cpp units.cpp
            progress_eta.cpp)
target_link_libraries(perigrain_run PUBLIC perigrain_solvers perigrain_io
  PRIVATE nlohmann_json::nlohmann_json fmt::fmt)
perigrain_scripts(run figures.py)
