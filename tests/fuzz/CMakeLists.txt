# Fuzz targets. Every target is one LLVMFuzzerTestOneInput source:
#  - with PERIGRAIN_FUZZ=ON (clang, see the `fuzz` preset and ci/fuzz.sh) it is linked
#    with libFuzzer (-fsanitize=fuzzer) as tests/fuzz/<target>;
#  - in every test build it is linked with replay_main.cpp as <target>_replay, and
#    ctest replays the seed corpus and tests/fuzz/regressions/<target>/ through it
#    (under ASan/UBSan in the asan preset), so a crash once found stays fixed.
set(_fuzz_dir ${CMAKE_CURRENT_SOURCE_DIR})
set(_src ${PROJECT_SOURCE_DIR})
set(_scene_sources ${_src}/harness/scene/scene.cpp ${_src}/harness/scene/scene_schema.cpp)

# toml++ compiled from its headers into the target, so libFuzzer sees (and the
# sanitizers check) the TOML parser's code too, not only scene.cpp.
function(perigrain_fuzz_sources target kind)
  if(kind STREQUAL "scene")
    target_sources(${target} PRIVATE ${_scene_sources})
  elseif(kind STREQUAL "packing")
    target_sources(${target} PRIVATE ${_scene_sources} ${_src}/harness/sample/packing.cpp
                   ${_src}/harness/sample/sample.cpp ${_src}/harness/sample/meshing.cpp)
  endif()
  if(kind STREQUAL "checkpoint")
    target_link_libraries(${target} PRIVATE perigrain_io perigrain_layouts)
  else()
    get_target_property(_toml_inc tomlplusplus::tomlplusplus INTERFACE_INCLUDE_DIRECTORIES)
    target_include_directories(${target} PRIVATE ${_toml_inc})
    target_compile_definitions(${target} PRIVATE TOML_HEADER_ONLY=1)
    target_include_directories(${target} PRIVATE ${PROJECT_BINARY_DIR}/harness/scene/embedded)
    target_link_libraries(${target} PRIVATE perigrain_layouts fmt::fmt)
  endif()
endfunction()

set(_targets fuzz_scene scene fuzz_packing packing fuzz_checkpoint checkpoint)
while(_targets)
  list(POP_FRONT _targets name kind)
  if(PERIGRAIN_FUZZ)
    add_executable(${name} ${name}.cpp)
    perigrain_fuzz_sources(${name} ${kind})
    target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  endif()
  if(PERIGRAIN_BUILD_TESTS)
    add_executable(${name}_replay ${name}.cpp replay_main.cpp)
    perigrain_fuzz_sources(${name}_replay ${kind})
    # gcc's -fsanitize=undefined leaves out float-cast-overflow (the meshing regression).
    if(PERIGRAIN_SANITIZE AND CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
      target_compile_options(${name}_replay PRIVATE -fsanitize=float-cast-overflow)
      target_link_options(${name}_replay PRIVATE -fsanitize=float-cast-overflow)
    endif()
    add_test(NAME FuzzRegression.${name}
             COMMAND ${name}_replay ${_fuzz_dir}/corpus/${name} ${_fuzz_dir}/regressions/${name})
    set_tests_properties(FuzzRegression.${name} PROPERTIES TIMEOUT 300)
  endif()
endwhile()
# The scene target also replays the example scenes (its seed corpus).
if(PERIGRAIN_BUILD_TESTS)
  add_test(NAME FuzzRegression.fuzz_scene_examples COMMAND fuzz_scene_replay ${_src}/examples)
endif()
