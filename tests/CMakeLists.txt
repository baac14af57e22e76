find_package(GTest REQUIRED)
include(GoogleTest)

# One GoogleTest binary per area; gtest_discover_tests makes every TEST a ctest entry.
function(perigrain_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE perigrain_harness GTest::gtest_main)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endfunction()

# Kernel and layout tests link only what they test (no I/O libraries).
function(perigrain_kernel_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE perigrain_layouts GTest::gtest_main)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endfunction()

perigrain_test(test_output test_output.cpp)
# --- kernel & layouts ---
perigrain_kernel_test(test_horizon test_horizon.cpp)
perigrain_kernel_test(test_bond_physics test_bond_physics.cpp)
perigrain_kernel_test(test_closed_form test_closed_form.cpp)
perigrain_kernel_test(test_lattice_sum test_lattice_sum.cpp)
perigrain_kernel_test(test_equivalence test_equivalence.cpp)
perigrain_test(test_scene test_scene.cpp)
target_compile_definitions(test_scene PRIVATE PERIGRAIN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
perigrain_test(test_packing test_packing.cpp)
perigrain_test(test_driver test_driver.cpp)
target_compile_definitions(test_driver PRIVATE PERIGRAIN_BIN="$<TARGET_FILE:perigrain>" PERIGRAIN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(test_driver perigrain)
perigrain_kernel_test(test_stencil_fast test_stencil_fast.cpp)
