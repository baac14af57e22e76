# The domain decomposition and DomainComm: exact global reductions, the halo
# exchange and gathers, with a serial and an MPI implementation. The only room
# that links MPI; kernel/ and layouts/ never see <mpi.h>.
add_library(perigrain_parallel STATIC decomposition.cpp mpi_comm.cpp)
target_link_libraries(perigrain_parallel PUBLIC perigrain_kernel MPI::MPI_CXX)
