find_package(GTest REQUIRED)
include(GoogleTest)

# One GoogleTest binary per area; gtest_discover_tests makes every TEST a ctest entry.
function(perigrain_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE perigrain_harness hdf5::hdf5 GTest::gtest_main)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endfunction()

# Kernel and layout tests link only what they test (no I/O libraries).
function(perigrain_kernel_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE perigrain_layouts GTest::gtest_main)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endfunction()

perigrain_test(test_output test_output.cpp)
perigrain_test(test_crack_pattern test_crack_pattern.cpp)
# --- kernel & layouts ---
perigrain_kernel_test(test_horizon test_horizon.cpp)
perigrain_kernel_test(test_bond_physics test_bond_physics.cpp)
perigrain_kernel_test(test_closed_form test_closed_form.cpp)
perigrain_kernel_test(test_exact_sum test_exact_sum.cpp)
perigrain_kernel_test(test_quasi_static test_quasi_static.cpp)
perigrain_kernel_test(test_lattice_sum test_lattice_sum.cpp)
perigrain_kernel_test(test_equivalence test_equivalence.cpp)
perigrain_test(test_scene test_scene.cpp)
target_compile_definitions(test_scene PRIVATE PERIGRAIN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# solver.accuracy presets: resolution, explicit keys winning, bad names.
perigrain_test(test_accuracy_presets test_accuracy_presets.cpp)
target_compile_definitions(test_accuracy_presets PRIVATE PERIGRAIN_BIN="$<TARGET_FILE:perigrain>")
add_dependencies(test_accuracy_presets perigrain)
perigrain_test(test_packing test_packing.cpp)
perigrain_test(test_driver test_driver.cpp)
target_compile_definitions(test_driver PRIVATE PERIGRAIN_BIN="$<TARGET_FILE:perigrain>" PERIGRAIN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(test_driver perigrain)
perigrain_kernel_test(test_stencil_fast test_stencil_fast.cpp)
# Placement of the NodeFields double arrays (no L1 way-predictor conflicts).
perigrain_kernel_test(test_node_fields_layout test_node_fields_layout.cpp)
# --- reliability ---
foreach(t test_checkpoint test_stop_signal)
  add_executable(${t} ${t}.cpp)
  target_link_libraries(${t} PRIVATE perigrain_io perigrain_layouts GTest::gtest_main)
  gtest_discover_tests(${t} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endforeach()
add_subdirectory(fuzz)
# Event-driven quasi-static solver; links Eigen and CHOLMOD through the harness.
perigrain_test(test_event_solver test_event_solver.cpp)
target_compile_definitions(test_event_solver PRIVATE PERIGRAIN_BIN="$<TARGET_FILE:perigrain>")
add_dependencies(test_event_solver perigrain)
# Its sparse factor: downdates against fresh factors, the backward pass across threads.
perigrain_test(test_sparse_ldl_factor test_sparse_ldl_factor.cpp)
# Its measurements for docs/accuracy.md (event vs snap-back, iterations vs grid): slow.
add_executable(test_event_compare test_event_solver.cpp)
target_link_libraries(test_event_compare PRIVATE perigrain_harness GTest::gtest_main)
target_compile_definitions(test_event_compare PRIVATE PERIGRAIN_EVENT_COMPARE PERIGRAIN_BIN="$<TARGET_FILE:perigrain>")
gtest_discover_tests(test_event_compare DISCOVERY_TIMEOUT 60
  PROPERTIES TIMEOUT 7200 LABELS slow ENVIRONMENT "PERIGRAIN_COMPARE_SMALL=1")
foreach(t test_bad_input test_crash_safety test_faults test_memory test_study_soak)
  add_executable(${t} ${t}.cpp)
  target_link_libraries(${t} PRIVATE GTest::gtest_main nlohmann_json::nlohmann_json hdf5::hdf5)
  target_compile_definitions(${t} PRIVATE PERIGRAIN_BIN="$<TARGET_FILE:perigrain>")
  add_dependencies(${t} perigrain)
endforeach()
gtest_discover_tests(test_bad_input DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
# Full disk (tmpfs), reused and busy output directories, the output-size estimate.
gtest_discover_tests(test_faults DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
# A write fault injected at each kind of output (LD_PRELOAD of a small shim).
add_library(perigrain_fault_injection MODULE support/fault_injection.c)
target_link_libraries(perigrain_fault_injection PRIVATE ${CMAKE_DL_LIBS})
add_executable(test_injected_faults test_injected_faults.cpp)
target_link_libraries(test_injected_faults PRIVATE GTest::gtest_main nlohmann_json::nlohmann_json hdf5::hdf5)
target_compile_definitions(test_injected_faults PRIVATE PERIGRAIN_BIN="$<TARGET_FILE:perigrain>"
                           PERIGRAIN_FAULT_INJECTION="$<TARGET_FILE:perigrain_fault_injection>")
add_dependencies(test_injected_faults perigrain perigrain_fault_injection)
gtest_discover_tests(test_injected_faults DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
# The memory estimate against the measured peak resident set; the refusals.
gtest_discover_tests(test_memory DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
# A study whose runs are SIGKILLed at random, resumed to the undisturbed aggregate: slow.
target_compile_definitions(test_study_soak PRIVATE PERIGRAIN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
gtest_discover_tests(test_study_soak DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 1800 LABELS slow)
gtest_discover_tests(test_crash_safety DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 900 LABELS slow)
# --- parametric study: parser/presets fast; the smoke preset end to end (seconds) ---
perigrain_test(test_study test_study.cpp)
target_compile_definitions(test_study PRIVATE PERIGRAIN_BIN="$<TARGET_FILE:perigrain>" PERIGRAIN_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(test_study perigrain)
# --- MPI: the equivalence matrix under mpiexec -n 1..4 x OMP threads 1, 2 ---
# The root/oversubscription settings of ci/env.sh are repeated as ENVIRONMENT so that
# `ctest` alone works (as root, with more ranks than cores).
set(PERIGRAIN_MPI_ENV OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
    OMPI_MCA_rmaps_base_oversubscribe=1 OMPI_MCA_mpi_yield_when_idle=1 OMP_WAIT_POLICY=passive)
add_executable(test_mpi test_mpi.cpp)
target_link_libraries(test_mpi PRIVATE perigrain_harness GTest::gtest)
foreach(ranks 1 2 3 4)
  foreach(threads 1 2)
    add_test(NAME test_mpi_n${ranks}_t${threads}
             COMMAND ${MPIEXEC_EXECUTABLE} ${MPIEXEC_NUMPROC_FLAG} ${ranks} ${MPIEXEC_PREFLAGS}
                     $<TARGET_FILE:test_mpi> ${MPIEXEC_POSTFLAGS})
    set_tests_properties(test_mpi_n${ranks}_t${threads} PROPERTIES TIMEOUT 300 PROCESSORS ${ranks}
                         ENVIRONMENT "${PERIGRAIN_MPI_ENV};OMP_NUM_THREADS=${threads}")
  endforeach()
endforeach()
add_executable(test_mpi_driver test_mpi_driver.cpp)
target_link_libraries(test_mpi_driver PRIVATE GTest::gtest_main hdf5::hdf5 MPI::MPI_CXX)
target_compile_definitions(test_mpi_driver PRIVATE PERIGRAIN_BIN="$<TARGET_FILE:perigrain>" MPIEXEC="${MPIEXEC_EXECUTABLE}")
add_dependencies(test_mpi_driver perigrain)
gtest_discover_tests(test_mpi_driver DISCOVERY_TIMEOUT 60
                     PROPERTIES TIMEOUT 300 ENVIRONMENT "${PERIGRAIN_MPI_ENV};OMP_NUM_THREADS=1")
# Checkpoint/restart and instability end to end; one case continues a
# serial checkpoint on 2 MPI ranks.
add_executable(test_restart test_restart.cpp)
target_link_libraries(test_restart PRIVATE perigrain_harness GTest::gtest_main nlohmann_json::nlohmann_json)
target_compile_definitions(test_restart PRIVATE PERIGRAIN_BIN="$<TARGET_FILE:perigrain>" MPIEXEC="${MPIEXEC_EXECUTABLE}")
add_dependencies(test_restart perigrain)
gtest_discover_tests(test_restart DISCOVERY_TIMEOUT 60
                     PROPERTIES TIMEOUT 300 ENVIRONMENT "${PERIGRAIN_MPI_ENV};OMP_NUM_THREADS=1")
# perigrain verify: unit checks of the verification helpers, and the
# quick verification itself (fails when any check in verify.json fails).
perigrain_test(test_verify test_verify.cpp)
add_test(NAME verify_quick COMMAND $<TARGET_FILE:perigrain> verify --quick --out ${CMAKE_BINARY_DIR}/verify_quick)
set_tests_properties(verify_quick PROPERTIES TIMEOUT 600 ENVIRONMENT "OMP_NUM_THREADS=1")
# The snap-back control on the small zoo scenes: termination, true equilibria,
# kappa-sized relaxations (exit 1 if a scene fails). The full zoo and the presets
# against the event solver's reference runs: label slow.
add_test(NAME verify_quasi_static_quick
         COMMAND $<TARGET_FILE:perigrain> verify --quasi-static --quick --jobs 1 --out ${CMAKE_BINARY_DIR}/verify_quasi_static_quick)
set_tests_properties(verify_quasi_static_quick PROPERTIES TIMEOUT 600 ENVIRONMENT "OMP_NUM_THREADS=1")
add_test(NAME verify_quasi_static
         COMMAND $<TARGET_FILE:perigrain> verify --quasi-static --jobs 2 --out ${CMAKE_BINARY_DIR}/verify_quasi_static
                 --reference-dir ${CMAKE_BINARY_DIR}/verify_reference)
set_tests_properties(verify_quasi_static PROPERTIES TIMEOUT 7200 LABELS slow ENVIRONMENT "OMP_NUM_THREADS=1")
# The same with adaptive relaxation for the states held at a fixed strain.
add_test(NAME verify_quasi_static_adr
         COMMAND $<TARGET_FILE:perigrain> verify --quasi-static --jobs 2 --out ${CMAKE_BINARY_DIR}/verify_quasi_static_adr
                 --reference-dir ${CMAKE_BINARY_DIR}/verify_reference --set solver.relaxation=adr)
set_tests_properties(verify_quasi_static_adr PROPERTIES TIMEOUT 7200 LABELS slow ENVIRONMENT "OMP_NUM_THREADS=1"
                     DEPENDS verify_quasi_static)
perigrain_kernel_test(test_halo_pack test_halo_pack.cpp)
perigrain_kernel_test(test_layout_registry test_layout_registry.cpp)
# --- outputs as the field's tools read them (Python: /usr/bin/python3 with meshio,
# h5py, pandas, matplotlib from ci/install_deps.sh) ---
# Without that interpreter each test reports itself skipped (exit 77) with the reason.
set(PERIGRAIN_TEST_PYTHON /usr/bin/python3)
foreach(t fields_readers package si_units figures convergence sensitivity)
  if(EXISTS ${PERIGRAIN_TEST_PYTHON})
    add_test(NAME python_${t}
             COMMAND ${PERIGRAIN_TEST_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/python/test_${t}.py
                     $<TARGET_FILE:perigrain> ${CMAKE_CURRENT_BINARY_DIR}/python_${t})
  else()
    add_test(NAME python_${t} COMMAND sh -c "echo 'SKIPPED: no ${PERIGRAIN_TEST_PYTHON}'; exit 77")
  endif()
  set_tests_properties(python_${t} PROPERTIES TIMEOUT 300 SKIP_RETURN_CODE 77
                       ENVIRONMENT "OMP_NUM_THREADS=1;OMP_WAIT_POLICY=passive")
endforeach()
# ParaView's three XDMF readers through headless pvbatch, every step, the damage
# rendered (slow: ParaView is installed by PERIGRAIN_WITH_PARAVIEW=1 ci/install_deps.sh;
# without pvbatch the test reports itself skipped).
add_test(NAME paraview_fields
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/paraview/run_pvbatch.sh $<TARGET_FILE:perigrain>
                 ${CMAKE_CURRENT_BINARY_DIR}/paraview_fields)
set_tests_properties(paraview_fields PROPERTIES TIMEOUT 600 LABELS slow SKIP_RETURN_CODE 77
                     ENVIRONMENT "OMP_NUM_THREADS=1;OMP_WAIT_POLICY=passive")
