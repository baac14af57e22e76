# harness/: everything around the kernel, one library per room, from the ground up:
#   io        result files (fields.h5/.xmf, atomic writes), checkpoints, figures, stop signals
#   parallel  the domain decomposition and DomainComm (serial or MPI: the one room that links MPI)
#   scene     scene files: schema, parsing, --set, the resolved scene, accuracy presets
#   sample    packings, meshing, the notched tensile sample
#   solvers   run types and grips shared by both solvers, snapback/ and event/
#   verify    `perigrain verify`: physics and numerics checks
#   study     `perigrain study`: parametric studies
#   scale     `perigrain scale`: strong and weak scaling runs
#   run       one run of a scene: the driver's phases and the outputs
#   app       the `perigrain` binary: main and the command lines of run and pack
# Scripts shipped with the binary: copied to <build>/share/perigrain/<room>/ and
# installed to <prefix>/share/perigrain/<room>/, where installedScript()
# (harness/io/process.hpp) finds them relative to the binary.
function(perigrain_scripts room)
  foreach(f ${ARGN})
    configure_file(${f} ${PROJECT_BINARY_DIR}/share/perigrain/${room}/${f} COPYONLY)
  endforeach()
  install(PROGRAMS ${ARGN} DESTINATION share/perigrain/${room})
endfunction()

# Text files compiled into a library as they are at configure time (the default
# scene, the study presets): <build>/<room>/embedded/<header>.hpp defines
# `inline constexpr std::string_view <name>`; editing the file reconfigures.
function(perigrain_embed_text target header name file)
  file(READ ${file} text)
  set(out ${CMAKE_CURRENT_BINARY_DIR}/embedded/${header}.hpp)
  file(WRITE ${out}.new "// Generated at configure time from ${file}; do not edit.\n#pragma once\n"
       "#include <string_view>\nnamespace perigrain {\n"
       "inline constexpr std::string_view ${name} = R\"pg_embed(${text})pg_embed\";\n}\n")
  file(COPY_FILE ${out}.new ${out} ONLY_IF_DIFFERENT)
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${file})
  target_include_directories(${target} PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/embedded)
endfunction()

add_subdirectory(parallel)
add_subdirectory(io)
add_subdirectory(scene)
add_subdirectory(sample)
add_subdirectory(solvers)
add_subdirectory(verify)
add_subdirectory(study)
add_subdirectory(scale)
add_subdirectory(run)
add_subdirectory(app)

# Every room, for the tests that drive the whole harness.
add_library(perigrain_harness INTERFACE)
target_link_libraries(perigrain_harness INTERFACE perigrain_app perigrain_verify perigrain_study perigrain_scale)
