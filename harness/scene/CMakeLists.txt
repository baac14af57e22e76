# Scene files: the key table (scene_schema), TOML -> Scene with --set overrides and
# strict validation, the resolved scene, the accuracy presets. The default scene is
# examples/default.toml, embedded at configure time.
add_library(perigrain_scene STATIC scene.cpp scene_schema.cpp)
target_link_libraries(perigrain_scene PUBLIC perigrain_flags PRIVATE perigrain_layouts tomlplusplus::tomlplusplus fmt::fmt)
perigrain_embed_text(perigrain_scene default_scene_text kDefaultSceneText ${PROJECT_SOURCE_DIR}/examples/default.toml)
