# FindCHOLMOD: SuiteSparse CHOLMOD (Debian: libsuitesparse-dev), which ships
# neither a CMake package nor a pkg-config file before SuiteSparse 7.
#
# Result: the IMPORTED target CHOLMOD::CHOLMOD (headers + libcholmod, which
# brings AMD, COLAMD, METIS and BLAS/LAPACK as its own dependencies) and
# CHOLMOD_VERSION (from cholmod_core.h, or cholmod.h in SuiteSparse 7+).
include(FindPackageHandleStandardArgs)

find_path(CHOLMOD_INCLUDE_DIR NAMES cholmod.h PATH_SUFFIXES suitesparse)
find_library(CHOLMOD_LIBRARY NAMES cholmod)
find_library(CHOLMOD_CONFIG_LIBRARY NAMES suitesparseconfig)

if(CHOLMOD_INCLUDE_DIR)
  foreach(header cholmod_core.h cholmod.h)
    if(EXISTS "${CHOLMOD_INCLUDE_DIR}/${header}" AND NOT CHOLMOD_VERSION)
      file(STRINGS "${CHOLMOD_INCLUDE_DIR}/${header}" version_lines
           REGEX "^#define CHOLMOD_(MAIN|SUB|SUBSUB)_VERSION[ \t]+[0-9]+")
      foreach(part MAIN SUB SUBSUB)
        string(REGEX REPLACE ".*#define CHOLMOD_${part}_VERSION[ \t]+([0-9]+).*" "\\1" v_${part} "${version_lines}")
      endforeach()
      if(v_MAIN MATCHES "^[0-9]+$")
        set(CHOLMOD_VERSION "${v_MAIN}.${v_SUB}.${v_SUBSUB}")
      endif()
    endif()
  endforeach()
endif()

find_package_handle_standard_args(CHOLMOD
  REQUIRED_VARS CHOLMOD_LIBRARY CHOLMOD_CONFIG_LIBRARY CHOLMOD_INCLUDE_DIR
  VERSION_VAR CHOLMOD_VERSION)

if(CHOLMOD_FOUND AND NOT TARGET CHOLMOD::CHOLMOD)
  add_library(CHOLMOD::SuiteSparseConfig UNKNOWN IMPORTED)
  set_target_properties(CHOLMOD::SuiteSparseConfig PROPERTIES IMPORTED_LOCATION "${CHOLMOD_CONFIG_LIBRARY}")
  add_library(CHOLMOD::CHOLMOD UNKNOWN IMPORTED)
  set_target_properties(CHOLMOD::CHOLMOD PROPERTIES
    IMPORTED_LOCATION "${CHOLMOD_LIBRARY}"
    INTERFACE_INCLUDE_DIRECTORIES "${CHOLMOD_INCLUDE_DIR}"
    INTERFACE_LINK_LIBRARIES CHOLMOD::SuiteSparseConfig)
endif()
mark_as_advanced(CHOLMOD_INCLUDE_DIR CHOLMOD_LIBRARY CHOLMOD_CONFIG_LIBRARY)
