# Environment for running PeriGrain's tests and MPI jobs on this kind of machine
# (sourced by ci/test.sh). Open MPI refuses root unless told, and more ranks
# than cores needs oversubscription.
export OMPI_ALLOW_RUN_AS_ROOT=1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
export OMPI_MCA_rmaps_base_oversubscribe=1
# Ranks waiting in MPI yield the core instead of spinning (more ranks than cores).
export OMPI_MCA_mpi_yield_when_idle=1
# Threads that wait must not spin on a 2-core machine shared by test processes.
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-passive}
