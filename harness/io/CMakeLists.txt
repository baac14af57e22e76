# Result files (crash-safe small files, fields.h5 + fields.xmf written collectively
# with parallel HDF5), the checkpoint format, the figure scripts' subprocesses,
# SIGINT/SIGTERM handling.
add_library(perigrain_io STATIC atomic_file.cpp fields_file.cpp checkpoint.cpp process.cpp stop_signal.cpp)
target_link_libraries(perigrain_io PUBLIC perigrain_parallel fmt::fmt PRIVATE hdf5::hdf5)
