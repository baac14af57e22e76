# Scene files: TOML -> Scene with --set overrides, strict validation, the resolved scene.
add_library(perigrain_scene STATIC scene.cpp)
target_link_libraries(perigrain_scene PUBLIC perigrain_flags PRIVATE tomlplusplus::tomlplusplus fmt::fmt)
