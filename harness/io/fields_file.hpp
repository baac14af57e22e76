// The node fields of a run (phase, grain id, damage n(x), displacement) as HDF5 +
// an XDMF index for ParaView: one writer (serial or collective under MPI) and one
// reader.
//
// Crash safety: the HDF5 file grows snapshot by snapshot, so it lives as
// fields.h5.partial until finish() renames it, and the .xmf index only ever names
// snapshots that have already been flushed to disk (the small files of a run are
// written atomically, harness/io/atomic_file.hpp).
#pragma once
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "kernel/materials.hpp"

namespace perigrain {

// The units the fields are written in: lengths (coordinates, dx, displacement) and
// times in the scene's units, as HDF5 attributes and XDMF <Information> (the values
// themselves are converted by the caller; a reader gets them as written).
struct FieldUnits {
  std::string system = "nondimensional";          // "nondimensional" | "SI"
  std::string length = "D";                       // mean grain diameters, or "m"
  std::string time = "D*sqrt(rho_m/E_m)";         // the solver's time unit, or "s"
};

// Global node arrays are row-major, index = iy * nx + ix, node (ix, iy) at
// ((ix + 0.5) dx, (iy + 0.5) dx); y grows upward.
struct StaticFields {
  int nx = 0, ny = 0;
  double dx = 0;                              // in units.length
  std::vector<std::uint8_t> phase;            // kPhaseMatrix 0, kPhaseGrain 1, kPhaseVoid 255
  std::vector<std::int32_t> grain;            // grain index, -1 matrix (and void)
  std::vector<std::uint16_t> initial_bonds;   // intact bonds of the node at the start (notch cut)
  FieldUnits units;
};

// "0 = matrix, 1 = grain, 255 = void": the phase codes, as fields.h5 and fields.xmf state them.
std::string phaseLegend();

// This process's block of the global grid for a parallel (MPI) writer: owned nodes
// [x0, x0 + nx) x [y0, y0 + ny); `mpi_comm` points at the MPI_Comm of the ranks that
// write together (every rank of it constructs the writer and calls every method).
// The default (mpi_comm == nullptr) is the serial writer of the whole grid.
struct FieldsBlock {
  int x0 = 0, y0 = 0, nx = -1, ny = -1;
  const void* mpi_comm = nullptr;
};

// Layout of out_dir/fields.h5 (all datasets contiguous, first dimension = node index;
// every dataset has string attributes `units` and `description`):
//   /                attributes format ("perigrain-fields 2"), nx, ny (int32), dx (double),
//                    unit_system, length_units, time_units, phase_legend
//   /coordinates     N x 3 float64, (x, y, 0)
//   /node_index      N x 1 int64, 0 .. N-1: the XDMF Polyvertex connectivity
//   /phase           N uint8 (attributes legend, matrix, grain, void: the codes)
//   /grain_id        N int32
//   /initial_bonds   N uint16
//   /snapshot_NNNN   (NNNN = 0000, 0001, ... in writing order) attributes step (int64),
//                    time, strain (double), time_units; datasets damage (N uint16: n(x),
//                    broken bonds), damage_fraction (N float32: n(x) / initial_bonds, 0
//                    where a node has none) and displacement (N x 3 float64, z = 0)
// out_dir/fields.xmf (XDMF 3, in the XDMF 2 vocabulary that ParaView's three XDMF
// readers and meshio share): a temporal collection with one grid per snapshot, a
// Polyvertex topology (one vertex cell per node) over the XYZ coordinates.
//
// Every dataset is created with its global shape and then written as a hyperslab of
// rows (this process's block, today all rows), so that an MPI version only has to give
// each rank its block of rows and make the transfers collective.
// One snapshot read back from a fields.h5 (or fields.h5.partial) file: what
// writeSnapshot wrote (damage_fraction is derived, and not read back). Used by
// `perigrain run --restart` to carry the snapshots of the interrupted run into
// the new file.
struct FieldsSnapshot {
  std::int64_t step = 0;
  double time = 0, strain = 0;
  std::vector<std::uint16_t> damage;  // N
  std::vector<double> ux, uy;         // N each
};

// Reads a fields.h5 (or fields.h5.partial) as FieldsWriter wrote it. A file that
// cannot be opened or read (one left by a killed writer may be damaged) is an
// answer, nullopt or false, never an exception or an HDF5 error stack.
class FieldsReader {
 public:
  static std::optional<FieldsReader> open(const std::string& path);
  FieldsReader(FieldsReader&& other) noexcept;
  FieldsReader(const FieldsReader&) = delete;
  FieldsReader& operator=(const FieldsReader&) = delete;
  FieldsReader& operator=(FieldsReader&&) = delete;
  ~FieldsReader();

  int nx() const { return nx_; }
  int ny() const { return ny_; }
  double dx() const { return dx_; }
  int snapshotCount() const { return snapshots_; }  // snapshot_0000, _0001, ... present in a row
  // Phase, grain id and initial bonds of the whole grid (row-major), and the units.
  bool staticFields(StaticFields& out) const;
  // Snapshot `index` (0-based, < snapshotCount()).
  bool snapshot(int index, FieldsSnapshot& out) const;

 private:
  FieldsReader() = default;
  std::int64_t file_id_ = -1;  // hid_t
  int nx_ = 0, ny_ = 0;
  double dx_ = 0;
  int snapshots_ = 0;
};

// Snapshot `index` of `path` on an nx x ny grid, through FieldsReader: false if the
// file cannot be read, lacks that snapshot or holds another grid.
bool readFieldsSnapshot(const std::string& path, int index, int nx, int ny, FieldsSnapshot& out);

class FieldsWriter {
 public:
  // Creates out_dir (if needed) and out_dir/fields.h5.partial with the static datasets,
  // and writes an .xmf with no snapshots yet. A fields.h5 left in out_dir
  // by an earlier run is deleted, so the directory never pairs a complete-looking file
  // with another run's index. Throws std::invalid_argument on inconsistent sizes and
  // std::runtime_error on I/O errors.
  //
  // With a FieldsBlock that names a communicator, the file is opened with the MPI-IO
  // driver (parallel HDF5), every dataset is written collectively, each rank writing
  // its block as a strided hyperslab; fields.phase / grain and the snapshot spans then
  // hold the block's nx·ny values in block row-major order. Rank 0 alone deletes,
  // renames and writes the .xmf. Needs HDF5 built with H5_HAVE_PARALLEL
  // (parallelSupported()); std::logic_error otherwise.
  FieldsWriter(const std::string& out_dir, const StaticFields& fields, const FieldsBlock& block = {});
  static bool parallelSupported();
  FieldsWriter(const FieldsWriter&) = delete;
  FieldsWriter& operator=(const FieldsWriter&) = delete;
  ~FieldsWriter();  // closes the file WITHOUT renaming if finish() was not called

  // Appends group /snapshot_NNNN, flushes (H5Fflush + fsync), then atomically rewrites
  // fields.xmf to list the snapshots written so far (pointing at fields.h5.partial).
  // All spans hold N = nx * ny global node values (MPI: the block's), in the units of
  // StaticFields::units; damage_fraction is computed here from damage and initial_bonds.
  void writeSnapshot(std::int64_t step, double time, double strain, std::span<const std::uint16_t> damage,
                     std::span<const double> ux, std::span<const double> uy);

  // Closes the file, renames fields.h5.partial -> fields.h5 and rewrites fields.xmf to
  // point at fields.h5. Calling it again does nothing; writeSnapshot afterwards throws.
  void finish();

  int snapshotCount() const { return static_cast<int>(snapshots_.size()); }

  // File names inside out_dir.
  static constexpr const char* kH5Name = "fields.h5";
  static constexpr const char* kPartialName = "fields.h5.partial";
  static constexpr const char* kXmfName = "fields.xmf";

 private:
  struct SnapshotInfo {
    std::int64_t step;
    double time, strain;
  };
  void writeXmf(const std::string& h5_name) const;
  void closeFile() noexcept;
  // Constructor steps: this process's block and MPI rank, the .partial file
  // created (collectively), the static fields written into it.
  void setBlock(const StaticFields& fields, const FieldsBlock& b);
  void createPartialFile();
  void writeStaticFields(const StaticFields& fields);

  std::string out_dir_;
  int nx_ = 0, ny_ = 0;
  double dx_ = 0;
  FieldUnits units_;
  std::vector<std::uint16_t> initial_bonds_;  // this process's rows
  std::int64_t file_id_ = -1;  // hid_t (a 64-bit integer since HDF5 1.10); -1 = closed
  // Rows of every dataset this process writes: [first_row_, first_row_ + row_count_).
  // Serial: all N rows. The spans passed to writeSnapshot hold exactly these rows.
  std::int64_t first_row_ = 0, row_count_ = 0;
  std::vector<SnapshotInfo> snapshots_;
  bool finished_ = false;
  // The block written by this process (the whole grid when serial) and the MPI state.
  int bx0_ = 0, by0_ = 0, bnx_ = 0, bny_ = 0;
  const void* comm_ = nullptr;
  bool root_ = true;
};

}  // namespace perigrain
