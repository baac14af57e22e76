find_package(GTest REQUIRED)
include(GoogleTest)

# One GoogleTest binary per area; gtest_discover_tests makes every TEST a ctest entry.
function(perigrain_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE perigrain_harness GTest::gtest_main)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endfunction()

# --- kernel & layouts ---
# --- scene (test_scene.cpp) ---
# --- packing (test_packing.cpp) ---
