#include "harness/io/fields_file.hpp"

#include "harness/io/atomic_file.hpp"

#include <fcntl.h>
#include <fmt/format.h>
#include <hdf5.h>
#include <unistd.h>
#ifdef H5_HAVE_PARALLEL
#include <mpi.h>
#endif

#include <array>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <stdexcept>
#include <type_traits>

namespace perigrain {

static_assert(std::is_same_v<hid_t, std::int64_t>, "FieldsWriter stores hid_t as std::int64_t (HDF5 >= 1.10)");

namespace {

// errno at the last failed HDF5 call (the sec2 driver's write sets it: ENOSPC,
// EIO, EDQUOT...), for the FileError the writer throws.
thread_local int last_hdf5_errno = 0;

// An HDF5 failure of the writer as a FileError on its file (a library error
// stack is never printed: the writer turns it off). FileErrors pass unchanged.
[[noreturn]] void throwAsFileError(const std::runtime_error& e, const std::string& path) {
  if (const auto* f = dynamic_cast<const FileError*>(&e)) throw *f;
  throw FileError(std::string(e.what()) + " writing", path, last_hdf5_errno != 0 ? last_hdf5_errno : EIO);
}

// ---- HDF5 helpers -------------------------------------------------------------------

// Closes an HDF5 identifier with the matching H5?close when it leaves scope, so that an
// exception half-way through a snapshot leaks nothing and the file can still be closed.
class H5Id {
 public:
  H5Id(hid_t id, herr_t (*close)(hid_t), const std::string& what) : id_(id), close_(close) {
    if (id_ < 0) {
      last_hdf5_errno = errno;
      throw std::runtime_error("HDF5: " + what + " failed");
    }
  }
  H5Id(const H5Id&) = delete;
  H5Id& operator=(const H5Id&) = delete;
  ~H5Id() {
    if (id_ >= 0) close_(id_);
  }
  operator hid_t() const { return id_; }

 private:
  hid_t id_;
  herr_t (*close_)(hid_t);
};

void check(herr_t status, const std::string& what) {
  if (status < 0) {
    last_hdf5_errno = errno;
    throw std::runtime_error("HDF5: " + what + " failed");
  }
}

// One process's contiguous share of a dataset's rows. The serial writer owns all rows.
// An MPI writer gives each rank the rows of its strip of the grid and passes a
// collective transfer list (H5Pset_dxpl_mpio(xfer, H5FD_MPIO_COLLECTIVE)): every rank
// then calls createRows with the same global shape and writeRows with its own block.
struct RowBlock {
  hsize_t first = 0, count = 0;
  // A 2D block of the grid (MPI: each rank's subdomain) is `count` runs of `run`
  // nodes, `stride` nodes apart; run == 0 means one contiguous run of `count` rows.
  hsize_t run = 0, stride = 0;
  std::size_t values() const { return run == 0 ? count : count * run; }
};

// Creates a contiguous dataset of global shape rows (cols == 0) or rows x cols.
// Contiguous (not chunked) because parallel HDF5 writes contiguous data collectively
// without the extra constraints of chunked/filtered datasets.
hid_t createRows(hid_t loc, const std::string& name, hid_t file_type, hsize_t rows, hsize_t cols) {
  std::array<hsize_t, 2> dims{rows, cols};
  H5Id space(H5Screate_simple(cols == 0 ? 1 : 2, dims.data(), nullptr), H5Sclose, "H5Screate_simple " + name);
  // No modification times in the object headers: the same run writes the same
  // bytes (a restarted run's fields.h5 is byte-identical to an uninterrupted one's).
  H5Id dcpl(H5Pcreate(H5P_DATASET_CREATE), H5Pclose, "H5Pcreate dcpl");
  check(H5Pset_obj_track_times(dcpl, 0), "H5Pset_obj_track_times");
  hid_t dset = H5Dcreate2(loc, name.c_str(), file_type, space, H5P_DEFAULT, dcpl, H5P_DEFAULT);
  if (dset < 0) {
    last_hdf5_errno = errno;
    throw std::runtime_error("HDF5: cannot create dataset " + name);
  }
  return dset;
}

// Writes rows [block.first, block.first + block.count) of `dset` from `data`
// (block.count * max(cols, 1) values of mem_type, row-major).
void writeRows(hid_t dset, hid_t mem_type, hsize_t cols, RowBlock block, const void* data, hid_t xfer,
               const std::string& name) {
  const int rank = cols == 0 ? 1 : 2;
  std::array<hsize_t, 2> start{block.first, 0}, count{block.count, cols};
  H5Id file_space(H5Dget_space(dset), H5Sclose, "H5Dget_space " + name);
  std::array<hsize_t, 2> mem_count{static_cast<hsize_t>(block.values()), cols};
  H5Id mem_space(H5Screate_simple(rank, mem_count.data(), nullptr), H5Sclose, "H5Screate_simple " + name);
  if (block.values() == 0) {
    // A rank with no rows must still take part in a collective write.
    check(H5Sselect_none(file_space), "H5Sselect_none " + name);
    check(H5Sselect_none(mem_space), "H5Sselect_none " + name);
  } else if (block.run == 0) {
    check(H5Sselect_hyperslab(file_space, H5S_SELECT_SET, start.data(), nullptr, count.data(), nullptr),
          "H5Sselect_hyperslab " + name);
  } else {
    std::array<hsize_t, 2> stride{block.stride, 1}, blk{block.run, cols == 0 ? 1 : cols}, cnt{block.count, 1};
    check(H5Sselect_hyperslab(file_space, H5S_SELECT_SET, start.data(), stride.data(), cnt.data(), blk.data()),
          "H5Sselect_hyperslab " + name);
  }
  check(H5Dwrite(dset, mem_type, mem_space, file_space, xfer, data), "H5Dwrite " + name);
}

template <class T>
void writeScalarAttribute(hid_t loc, const char* name, hid_t file_type, hid_t mem_type, T value) {
  H5Id space(H5Screate(H5S_SCALAR), H5Sclose, "H5Screate");
  H5Id attr(H5Acreate2(loc, name, file_type, space, H5P_DEFAULT, H5P_DEFAULT), H5Aclose,
            std::string("H5Acreate2 ") + name);
  check(H5Awrite(attr, mem_type, &value), std::string("H5Awrite ") + name);
}

// A variable-length UTF-8 string attribute: what h5py reads as str (a fixed-length
// one comes back as bytes) and h5dump / ParaView show as text.
void writeStringAttribute(hid_t loc, const char* name, const std::string& value) {
  H5Id type(H5Tcopy(H5T_C_S1), H5Tclose, "H5Tcopy");
  check(H5Tset_size(type, H5T_VARIABLE), "H5Tset_size");
  check(H5Tset_cset(type, H5T_CSET_UTF8), "H5Tset_cset");
  H5Id space(H5Screate(H5S_SCALAR), H5Sclose, "H5Screate");
  H5Id attr(H5Acreate2(loc, name, type, space, H5P_DEFAULT, H5P_DEFAULT), H5Aclose, std::string("H5Acreate2 ") + name);
  const char* text = value.c_str();
  check(H5Awrite(attr, type, &text), std::string("H5Awrite ") + name);
}

// What a dataset holds and in which units, as attributes of it.
void describe(hid_t dset, const std::string& units, const std::string& description) {
  writeStringAttribute(dset, "units", units);
  writeStringAttribute(dset, "description", description);
}

std::string snapshotName(std::size_t index) { return fmt::format("snapshot_{:04d}", index); }

constexpr const char* kFormat = "perigrain-fields 2";

}  // namespace

std::string phaseLegend() {
  return fmt::format("{} = matrix, {} = grain, {} = void", kPhaseMatrix, kPhaseGrain, kPhaseVoid);
}

// ---- FieldsWriter ----------------------------------------------------------------------

bool FieldsWriter::parallelSupported() {
#ifdef H5_HAVE_PARALLEL
  return true;
#else
  return false;
#endif
}

namespace {
#ifdef H5_HAVE_PARALLEL
MPI_Comm commOf(const void* c) { return *static_cast<const MPI_Comm*>(c); }
#endif
}  // namespace

namespace {

// The grid and unit attributes of the file.
void writeFileAttributes(hid_t file, int nx, int ny, double dx, const FieldUnits& units) {
  writeStringAttribute(file, "format", kFormat);
  writeScalarAttribute<std::int32_t>(file, "nx", H5T_STD_I32LE, H5T_NATIVE_INT32, nx);
  writeScalarAttribute<std::int32_t>(file, "ny", H5T_STD_I32LE, H5T_NATIVE_INT32, ny);
  writeScalarAttribute<double>(file, "dx", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, dx);
  writeStringAttribute(file, "unit_system", units.system);
  writeStringAttribute(file, "length_units", units.length);
  writeStringAttribute(file, "time_units", units.time);
  writeStringAttribute(file, "phase_legend", phaseLegend());
}

// The nodes of a block of the grid in block row-major order: positions (x, y, 0)
// at cell centres, and global indices iy*nx + ix.
struct BlockNodes {
  std::vector<double> coordinates;
  std::vector<std::int64_t> index;
};

BlockNodes blockNodes(int bx0, int by0, int bnx, int bny, int nx, double dx) {
  const std::size_t mine = static_cast<std::size_t>(bnx) * static_cast<std::size_t>(bny);
  BlockNodes nodes{std::vector<double>(mine * 3), std::vector<std::int64_t>(mine)};
  std::size_t r = 0;
  for (int ly = 0; ly < bny; ++ly)
    for (int lx = 0; lx < bnx; ++lx, ++r) {
      nodes.coordinates[3 * r] = (static_cast<double>(bx0 + lx) + 0.5) * dx;
      nodes.coordinates[3 * r + 1] = (static_cast<double>(by0 + ly) + 0.5) * dx;
      nodes.coordinates[3 * r + 2] = 0.0;
      nodes.index[r] = static_cast<std::int64_t>(by0 + ly) * nx + bx0 + lx;
    }
  return nodes;
}

}  // namespace

void FieldsWriter::setBlock(const StaticFields& fields, const FieldsBlock& b) {
  if (fields.nx <= 0 || fields.ny <= 0) throw std::invalid_argument("FieldsWriter: grid must be at least 1 x 1");
  bx0_ = comm_ ? b.x0 : 0;
  by0_ = comm_ ? b.y0 : 0;
  bnx_ = comm_ ? b.nx : fields.nx;
  bny_ = comm_ ? b.ny : fields.ny;
  if (bx0_ < 0 || by0_ < 0 || bnx_ < 0 || bny_ < 0 || bx0_ + bnx_ > nx_ || by0_ + bny_ > ny_)
    throw std::invalid_argument("FieldsWriter: block outside the grid");
  const std::size_t mine = static_cast<std::size_t>(bnx_) * static_cast<std::size_t>(bny_);
  if (fields.phase.size() != mine || fields.grain.size() != mine || fields.initial_bonds.size() != mine)
    throw std::invalid_argument(
        fmt::format("FieldsWriter: phase ({}), grain ({}) and initial_bonds ({}) must hold nx*ny = {} values",
                    fields.phase.size(), fields.grain.size(), fields.initial_bonds.size(), mine));
  first_row_ = static_cast<std::int64_t>(by0_) * nx_ + bx0_;
  row_count_ = static_cast<std::int64_t>(mine);
#ifdef H5_HAVE_PARALLEL
  if (comm_) {
    int r = 0;
    MPI_Comm_rank(commOf(comm_), &r);
    root_ = r == 0;
  }
#else
  if (comm_) throw std::logic_error("FieldsWriter: this HDF5 has no parallel support (H5_HAVE_PARALLEL)");
#endif
}

void FieldsWriter::createPartialFile() {
  std::error_code ec;
  if (root_) {
    std::filesystem::create_directories(out_dir_, ec);
    if (ec) throw std::runtime_error("cannot create directory '" + out_dir_ + "': " + ec.message());
    std::filesystem::remove(std::filesystem::path(out_dir_) / kH5Name, ec);  // a stale complete file
  }
#ifdef H5_HAVE_PARALLEL
  if (comm_) MPI_Barrier(commOf(comm_));
#endif
  const std::string partial = (std::filesystem::path(out_dir_) / kPartialName).string();
  {
    // Default library version bounds keep the superblock without "file is open" flags, so
    // a .partial left by a crashed run opens normally in h5py/ParaView. The default close
    // degree is kept too: HDF5 refuses a second open in the same process whose close degree
    // (or locking flag) differs, and every object id here is closed by H5Id anyway.
    H5Id fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose, "H5Pcreate");
#if H5_VERSION_GE(1, 10, 7)
    // HDF5 >= 1.10 holds an exclusive lock on a file open for writing, which would stop
    // ParaView/h5py from looking at the .partial while the run goes on. The writer flushes a
    // whole snapshot before the .xmf names it, so a concurrent reader sees complete data.
    check(H5Pset_file_locking(fapl, false, true), "H5Pset_file_locking");
#endif
#ifdef H5_HAVE_PARALLEL
    if (comm_) check(H5Pset_fapl_mpio(fapl, commOf(comm_), MPI_INFO_NULL), "H5Pset_fapl_mpio");
#endif
    file_id_ = H5Fcreate(partial.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl);
  }
  if (file_id_ < 0) {
    last_hdf5_errno = errno;
    throw std::runtime_error("HDF5: cannot create the file");
  }
}

void FieldsWriter::writeStaticFields(const StaticFields& fields) {
  const hid_t file = file_id_;
  const std::size_t n = static_cast<std::size_t>(fields.nx) * static_cast<std::size_t>(fields.ny);
  H5Id xfer(H5Pcreate(H5P_DATASET_XFER), H5Pclose, "H5Pcreate xfer");
#ifdef H5_HAVE_PARALLEL
  if (comm_) check(H5Pset_dxpl_mpio(xfer, H5FD_MPIO_COLLECTIVE), "H5Pset_dxpl_mpio");
#endif
  RowBlock block{static_cast<hsize_t>(first_row_), static_cast<hsize_t>(row_count_)};
  if (comm_) block = RowBlock{static_cast<hsize_t>(first_row_), static_cast<hsize_t>(bny_),
                              static_cast<hsize_t>(bnx_), static_cast<hsize_t>(nx_)};
  writeFileAttributes(file, nx_, ny_, dx_, units_);
  const BlockNodes nodes = blockNodes(bx0_, by0_, bnx_, bny_, nx_, dx_);
  H5Id coords(createRows(file, "coordinates", H5T_IEEE_F64LE, n, 3), H5Dclose, "coordinates");
  writeRows(coords, H5T_NATIVE_DOUBLE, 3, block, nodes.coordinates.data(), xfer, "coordinates");
  describe(coords, units_.length, "node positions (x, y, 0): node (ix, iy) = index iy*nx + ix at ((ix+0.5) dx, (iy+0.5) dx)");
  H5Id index(createRows(file, "node_index", H5T_STD_I64LE, n, 1), H5Dclose, "node_index");
  writeRows(index, H5T_NATIVE_INT64, 1, block, nodes.index.data(), xfer, "node_index");
  describe(index, "1", "0 .. N-1: one vertex cell per node (the XDMF Polyvertex topology)");
  H5Id phase(createRows(file, "phase", H5T_STD_U8LE, n, 0), H5Dclose, "phase");
  writeRows(phase, H5T_NATIVE_UINT8, 0, block, fields.phase.data(), xfer, "phase");
  describe(phase, "1", "material of the node: " + phaseLegend());
  writeStringAttribute(phase, "legend", phaseLegend());
  writeScalarAttribute<std::uint8_t>(phase, "matrix", H5T_STD_U8LE, H5T_NATIVE_UINT8, kPhaseMatrix);
  writeScalarAttribute<std::uint8_t>(phase, "grain", H5T_STD_U8LE, H5T_NATIVE_UINT8, kPhaseGrain);
  writeScalarAttribute<std::uint8_t>(phase, "void", H5T_STD_U8LE, H5T_NATIVE_UINT8, kPhaseVoid);
  H5Id grain(createRows(file, "grain_id", H5T_STD_I32LE, n, 0), H5Dclose, "grain_id");
  writeRows(grain, H5T_NATIVE_INT32, 0, block, fields.grain.data(), xfer, "grain_id");
  describe(grain, "1", "grain of the node (0, 1, ...); -1 for matrix and void nodes");
  H5Id bonds(createRows(file, "initial_bonds", H5T_STD_U16LE, n, 0), H5Dclose, "initial_bonds");
  writeRows(bonds, H5T_NATIVE_UINT16, 0, block, fields.initial_bonds.data(), xfer, "initial_bonds");
  describe(bonds, "bonds", "intact bonds of the node at the start (after the notch cut); the denominator of damage_fraction");
  check(H5Fflush(file, H5F_SCOPE_GLOBAL), "H5Fflush");
}

FieldsWriter::FieldsWriter(const std::string& out_dir, const StaticFields& fields, const FieldsBlock& b) try
    : out_dir_(out_dir), nx_(fields.nx), ny_(fields.ny), dx_(fields.dx), units_(fields.units),
      initial_bonds_(fields.initial_bonds), comm_(b.mpi_comm) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // failures are reported as FileError, once
  last_hdf5_errno = 0;
  setBlock(fields, b);
  createPartialFile();
  try {
    writeStaticFields(fields);
    if (root_) writeXmf(kPartialName);
  } catch (...) {
    closeFile();
    throw;
  }
} catch (const std::runtime_error& e) {
  throwAsFileError(e, (std::filesystem::path(out_dir) / kPartialName).string());
}

FieldsWriter::~FieldsWriter() { closeFile(); }

void FieldsWriter::closeFile() noexcept {
  if (file_id_ >= 0) H5Fclose(file_id_);
  file_id_ = -1;
}

void FieldsWriter::writeSnapshot(std::int64_t step, double time, double strain,
                                 std::span<const std::uint16_t> damage, std::span<const double> ux,
                                 std::span<const double> uy) try {
  if (finished_ || file_id_ < 0) throw std::logic_error("FieldsWriter::writeSnapshot after finish()");
  const auto rows = static_cast<std::size_t>(row_count_);
  if (damage.size() != rows || ux.size() != rows || uy.size() != rows)
    throw std::invalid_argument(fmt::format("FieldsWriter::writeSnapshot: damage ({}), ux ({}), uy ({}) must hold {} values",
                                            damage.size(), ux.size(), uy.size(), rows));
  const hsize_t n = static_cast<hsize_t>(nx_) * static_cast<hsize_t>(ny_);
  RowBlock block{static_cast<hsize_t>(first_row_), static_cast<hsize_t>(row_count_)};
  if (comm_) block = RowBlock{static_cast<hsize_t>(first_row_), static_cast<hsize_t>(bny_),
                              static_cast<hsize_t>(bnx_), static_cast<hsize_t>(nx_)};
  const std::string name = snapshotName(snapshots_.size());
  H5Id xfer(H5Pcreate(H5P_DATASET_XFER), H5Pclose, "H5Pcreate xfer");
#ifdef H5_HAVE_PARALLEL
  if (comm_) check(H5Pset_dxpl_mpio(xfer, H5FD_MPIO_COLLECTIVE), "H5Pset_dxpl_mpio");
#endif

  std::vector<double> displacement(rows * 3);
  std::vector<float> fraction(rows);
  for (std::size_t r = 0; r < rows; ++r) {
    displacement[3 * r] = ux[r];
    displacement[3 * r + 1] = uy[r];
    displacement[3 * r + 2] = 0.0;
    const std::uint16_t bonds = initial_bonds_[r];
    fraction[r] = bonds > 0 ? static_cast<float>(static_cast<double>(damage[r]) / bonds) : 0.0f;
  }
  {
    H5Id gcpl(H5Pcreate(H5P_GROUP_CREATE), H5Pclose, "H5Pcreate gcpl");
    check(H5Pset_obj_track_times(gcpl, 0), "H5Pset_obj_track_times");
    H5Id group(H5Gcreate2(file_id_, name.c_str(), H5P_DEFAULT, gcpl, H5P_DEFAULT), H5Gclose, "H5Gcreate2 " + name);
    writeScalarAttribute<std::int64_t>(group, "step", H5T_STD_I64LE, H5T_NATIVE_INT64, step);
    writeScalarAttribute<double>(group, "time", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, time);
    writeScalarAttribute<double>(group, "strain", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, strain);
    writeStringAttribute(group, "time_units", units_.time);
    H5Id dmg(createRows(group, "damage", H5T_STD_U16LE, n, 0), H5Dclose, name + "/damage");
    writeRows(dmg, H5T_NATIVE_UINT16, 0, block, damage.data(), xfer, name + "/damage");
    describe(dmg, "bonds", "n(x): bonds of the node broken since the start (paper, Sec. 4)");
    H5Id frac(createRows(group, "damage_fraction", H5T_IEEE_F32LE, n, 0), H5Dclose, name + "/damage_fraction");
    writeRows(frac, H5T_NATIVE_FLOAT, 0, block, fraction.data(), xfer, name + "/damage_fraction");
    describe(frac, "1", "broken / initial bonds of the node, 0..1 (0 where initial_bonds = 0)");
    H5Id disp(createRows(group, "displacement", H5T_IEEE_F64LE, n, 3), H5Dclose, name + "/displacement");
    writeRows(disp, H5T_NATIVE_DOUBLE, 3, block, displacement.data(), xfer, name + "/displacement");
    describe(disp, units_.length, "node displacement (ux, uy, 0)");
  }
  // H5Fflush hands everything (data and metadata) to the OS, which is what makes the file
  // readable after a killed process; the fsync also survives a power loss. Only then may
  // the index name the snapshot. (With MPI-IO, H5Fflush is collective and syncs the file.)
  check(H5Fflush(file_id_, H5F_SCOPE_GLOBAL), "H5Fflush");
  {
    H5Id fapl(H5Fget_access_plist(file_id_), H5Pclose, "H5Fget_access_plist");
    if (H5Pget_driver(fapl) == H5FD_SEC2) {  // an MPI-IO file would need MPI_File_sync instead
      void* handle = nullptr;
      if (H5Fget_vfd_handle(file_id_, fapl, &handle) >= 0 && handle != nullptr) ::fsync(*static_cast<int*>(handle));
    }
  }
  snapshots_.push_back({step, time, strain});
  if (root_) writeXmf(kPartialName);
} catch (const std::runtime_error& e) {
  throwAsFileError(e, (std::filesystem::path(out_dir_) / kPartialName).string());
}

void FieldsWriter::finish() try {
  if (finished_) return;
  if (file_id_ < 0) throw std::logic_error("FieldsWriter::finish: file is not open");
  const hid_t file = file_id_;
  file_id_ = -1;
  check(H5Fclose(file), "H5Fclose");  // collective under MPI: every rank's data is in the file after it
  const std::filesystem::path dir(out_dir_);
  const std::string partial = (dir / kPartialName).string(), complete = (dir / kH5Name).string();
  if (root_) {
    // H5Fclose does not fsync: do it so the renamed file is complete on disk.
    if (int fd = ::open(partial.c_str(), O_RDONLY | O_CLOEXEC); fd >= 0) {
      ::fsync(fd);
      ::close(fd);
    }
  }
  finished_ = true;
  if (root_) {
    // The XDMF names fields.h5.partial until it is rewritten: give the file its final
    // name as a second hard link first, rewrite the XDMF (atomically), and only then
    // drop the .partial name, so the XDMF never names a file that does not exist
    // (the SIGKILL test's reported window). Without hard links: a plain rename.
    std::error_code ec;
    std::filesystem::remove(complete, ec);  // a previous run's file: no XDMF names it now
    if (::link(partial.c_str(), complete.c_str()) == 0) {
      fsyncDirectoryOf(complete);
      writeXmf(kH5Name);
      std::filesystem::remove(partial, ec);
      fsyncDirectoryOf(complete);
    } else {
      renameDurably(partial, complete);
      writeXmf(kH5Name);
    }
  }
#ifdef H5_HAVE_PARALLEL
  if (comm_) MPI_Barrier(commOf(comm_));  // nobody reads fields.h5 before rank 0 renamed it
#endif
} catch (const std::runtime_error& e) {
  throwAsFileError(e, (std::filesystem::path(out_dir_) / kPartialName).string());
}

// XDMF 3 written by hand, in the XDMF 2 vocabulary (TopologyType, GeometryType,
// NumberType + Precision) so that ParaView's classic "XDMF Reader", its Xdmf3Reader S/T
// and meshio's TimeSeriesReader all read it: one uniform grid per snapshot, a
// Polyvertex topology over /node_index (meshio needs a connectivity DataItem; a
// structured 2DSMesh over N-long datasets made the classic reader take one row), the
// XYZ geometry from /coordinates, node-centred attributes shaped as stored (N, or N x 3
// for the displacement), gathered in a temporal collection with the time as <Time>;
// step and strain go into <Information> elements, the units and the phase legend into
// <Information> of the domain. Paths in the DataItems are relative to the .xmf, which
// sits next to the .h5.
void FieldsWriter::writeXmf(const std::string& h5_name) const {
  const long long n = static_cast<long long>(nx_) * ny_;
  std::string xml;
  auto out = std::back_inserter(xml);
  fmt::format_to(out,
                 "<?xml version=\"1.0\" ?>\n"
                 "<!DOCTYPE Xdmf SYSTEM \"Xdmf.dtd\" []>\n"
                 "<Xdmf Version=\"3.0\">\n"
                 "  <Domain>\n"
                 "    <Information Name=\"unit_system\" Value=\"{}\"/>\n"
                 "    <Information Name=\"length_units\" Value=\"{}\"/>\n"
                 "    <Information Name=\"time_units\" Value=\"{}\"/>\n"
                 "    <Information Name=\"phase_legend\" Value=\"{}\"/>\n"
                 "    <Grid Name=\"fields\" GridType=\"Collection\" CollectionType=\"Temporal\">\n",
                 units_.system, units_.length, units_.time, phaseLegend());
  auto item = [&](const std::string& dims, const char* type, int precision, const std::string& path) {
    fmt::format_to(out,
                   "          <DataItem Dimensions=\"{}\" NumberType=\"{}\" Precision=\"{}\" Format=\"HDF\">{}:{}</DataItem>\n",
                   dims, type, precision, h5_name, path);
  };
  auto attribute = [&](const char* name, const char* kind, const std::string& dims, const char* type, int precision,
                       const std::string& path) {
    fmt::format_to(out, "        <Attribute Name=\"{}\" AttributeType=\"{}\" Center=\"Node\">\n", name, kind);
    item(dims, type, precision, path);
    fmt::format_to(out, "        </Attribute>\n");
  };
  const std::string scalar_dims = fmt::format("{}", n), vector_dims = fmt::format("{} 3", n),
                    index_dims = fmt::format("{} 1", n);
  for (std::size_t i = 0; i < snapshots_.size(); ++i) {
    const SnapshotInfo& s = snapshots_[i];
    const std::string name = snapshotName(i);
    // {} prints the shortest decimal that reads back as the same double.
    fmt::format_to(out, "      <Grid Name=\"{}\" GridType=\"Uniform\">\n", name);
    fmt::format_to(out, "        <Time Value=\"{}\"/>\n", s.time);
    fmt::format_to(out, "        <Information Name=\"step\" Value=\"{}\"/>\n", s.step);
    fmt::format_to(out, "        <Information Name=\"strain\" Value=\"{}\"/>\n", s.strain);
    fmt::format_to(out, "        <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"{}\" NodesPerElement=\"1\">\n", n);
    item(index_dims, "Int", 8, "/node_index");
    fmt::format_to(out, "        </Topology>\n");
    fmt::format_to(out, "        <Geometry GeometryType=\"XYZ\">\n");
    item(vector_dims, "Float", 8, "/coordinates");
    fmt::format_to(out, "        </Geometry>\n");
    attribute("phase", "Scalar", scalar_dims, "UChar", 1, "/phase");
    attribute("grain_id", "Scalar", scalar_dims, "Int", 4, "/grain_id");
    attribute("initial_bonds", "Scalar", scalar_dims, "UInt", 2, "/initial_bonds");
    attribute("damage", "Scalar", scalar_dims, "UInt", 2, "/" + name + "/damage");
    attribute("damage_fraction", "Scalar", scalar_dims, "Float", 4, "/" + name + "/damage_fraction");
    attribute("displacement", "Vector", vector_dims, "Float", 8, "/" + name + "/displacement");
    fmt::format_to(out, "      </Grid>\n");
  }
  fmt::format_to(out, "    </Grid>\n  </Domain>\n</Xdmf>\n");
  writeFileAtomic((std::filesystem::path(out_dir_) / kXmfName).string(), xml);
}

// ---- FieldsReader ----------------------------------------------------------------------

namespace {

// HDF5 prints its error stack for a missing group or a damaged file; for a reader
// that is an answer (nullopt / false), not an error.
class QuietHdf5Errors {
 public:
  QuietHdf5Errors() {
    H5Eget_auto2(H5E_DEFAULT, &func_, &data_);
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  }
  ~QuietHdf5Errors() { H5Eset_auto2(H5E_DEFAULT, func_, data_); }

 private:
  H5E_auto2_t func_ = nullptr;
  void* data_ = nullptr;
};

template <class T>
void readAttribute(hid_t loc, const char* key, hid_t type, T& value) {
  H5Id attr(H5Aopen(loc, key, H5P_DEFAULT), H5Aclose, std::string("H5Aopen ") + key);
  check(H5Aread(attr, type, &value), std::string("H5Aread ") + key);
}

std::string readStringAttribute(hid_t loc, const char* key) {
  H5Id attr(H5Aopen(loc, key, H5P_DEFAULT), H5Aclose, std::string("H5Aopen ") + key);
  H5Id type(H5Aget_type(attr), H5Tclose, "H5Aget_type");
  if (H5Tget_class(type) != H5T_STRING || H5Tis_variable_str(type) <= 0)
    throw std::runtime_error(std::string("HDF5: ") + key + " is not a variable-length string");
  char* text = nullptr;
  check(H5Aread(attr, type, &text), std::string("H5Aread ") + key);
  std::string value = text ? text : "";
  H5free_memory(text);
  return value;
}

// Reads dataset `key` of `loc`, which must hold n rows (of `cols` values, 0 = a vector).
void readRows(hid_t loc, const std::string& key, hid_t type, hsize_t n, hsize_t cols, void* data) {
  H5Id dset(H5Dopen2(loc, key.c_str(), H5P_DEFAULT), H5Dclose, "H5Dopen2 " + key);
  H5Id space(H5Dget_space(dset), H5Sclose, "H5Dget_space");
  std::array<hsize_t, 2> dims{0, 0};
  const int rank = H5Sget_simple_extent_dims(space, dims.data(), nullptr);
  if (rank != (cols == 0 ? 1 : 2) || dims[0] != n || (cols != 0 && dims[1] != cols))
    throw std::runtime_error("HDF5: " + key + " has another shape");
  check(H5Dread(dset, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data), "H5Dread " + key);
}

}  // namespace

std::optional<FieldsReader> FieldsReader::open(const std::string& path) {
  const QuietHdf5Errors quiet;
  const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (file < 0) return std::nullopt;
  FieldsReader r;
  r.file_id_ = file;
  try {
    readAttribute(file, "nx", H5T_NATIVE_INT32, r.nx_);
    readAttribute(file, "ny", H5T_NATIVE_INT32, r.ny_);
    readAttribute(file, "dx", H5T_NATIVE_DOUBLE, r.dx_);
  } catch (const std::exception&) {
    return std::nullopt;
  }
  if (r.nx_ <= 0 || r.ny_ <= 0) return std::nullopt;
  while (H5Lexists(file, snapshotName(static_cast<std::size_t>(r.snapshots_)).c_str(), H5P_DEFAULT) > 0)
    ++r.snapshots_;
  return r;
}

FieldsReader::FieldsReader(FieldsReader&& o) noexcept
    : file_id_(o.file_id_), nx_(o.nx_), ny_(o.ny_), dx_(o.dx_), snapshots_(o.snapshots_) {
  o.file_id_ = -1;
}

FieldsReader::~FieldsReader() {
  if (file_id_ >= 0) H5Fclose(file_id_);
}

bool FieldsReader::staticFields(StaticFields& out) const {
  const QuietHdf5Errors quiet;
  try {
    const hsize_t n = static_cast<hsize_t>(nx_) * static_cast<hsize_t>(ny_);
    out.nx = nx_;
    out.ny = ny_;
    out.dx = dx_;
    out.phase.assign(n, 0);
    out.grain.assign(n, 0);
    out.initial_bonds.assign(n, 0);
    readRows(file_id_, "phase", H5T_NATIVE_UINT8, n, 0, out.phase.data());
    readRows(file_id_, "grain_id", H5T_NATIVE_INT32, n, 0, out.grain.data());
    readRows(file_id_, "initial_bonds", H5T_NATIVE_UINT16, n, 0, out.initial_bonds.data());
    out.units.system = readStringAttribute(file_id_, "unit_system");
    out.units.length = readStringAttribute(file_id_, "length_units");
    out.units.time = readStringAttribute(file_id_, "time_units");
    return true;
  } catch (const std::exception&) {
    return false;
  }
}

bool FieldsReader::snapshot(int index, FieldsSnapshot& out) const {
  const QuietHdf5Errors quiet;
  try {
    if (index < 0 || index >= snapshots_) return false;
    const std::string name = snapshotName(static_cast<std::size_t>(index));
    H5Id group(H5Gopen2(file_id_, name.c_str(), H5P_DEFAULT), H5Gclose, "H5Gopen2 " + name);
    readAttribute(group, "step", H5T_NATIVE_INT64, out.step);
    readAttribute(group, "time", H5T_NATIVE_DOUBLE, out.time);
    readAttribute(group, "strain", H5T_NATIVE_DOUBLE, out.strain);
    const hsize_t n = static_cast<hsize_t>(nx_) * static_cast<hsize_t>(ny_);
    out.damage.assign(n, 0);
    readRows(group, "damage", H5T_NATIVE_UINT16, n, 0, out.damage.data());
    std::vector<double> displacement(n * 3);
    readRows(group, "displacement", H5T_NATIVE_DOUBLE, n, 3, displacement.data());
    out.ux.resize(n);
    out.uy.resize(n);
    for (hsize_t r = 0; r < n; ++r) {
      out.ux[r] = displacement[3 * r];
      out.uy[r] = displacement[3 * r + 1];
    }
    return true;
  } catch (const std::exception&) {
    return false;
  }
}

bool readFieldsSnapshot(const std::string& path, int index, int nx, int ny, FieldsSnapshot& out) {
  const std::optional<FieldsReader> r = FieldsReader::open(path);
  return r && r->nx() == nx && r->ny() == ny && r->snapshot(index, out);
}

}  // namespace perigrain
