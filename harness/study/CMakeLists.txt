# `perigrain study`: parametric studies run as `perigrain run` subprocesses, resumable,
# aggregated, with figures.
add_library(perigrain_study STATIC study_command.cpp)
target_link_libraries(perigrain_study PUBLIC perigrain_scene perigrain_io CLI11::CLI11
  PRIVATE nlohmann_json::nlohmann_json fmt::fmt)
perigrain_scripts(study figures.py convergence.py sensitivity.py)
# The presets are examples/studies/<name>.toml, embedded at configure time.
foreach(preset smoke quick medium paper convergence)
  perigrain_embed_text(perigrain_study study_preset_${preset} kPreset_${preset}
                       ${PROJECT_SOURCE_DIR}/examples/studies/${preset}.toml)
endforeach()
