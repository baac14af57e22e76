// Checkpoint files: the complete mutable state of a run in GLOBAL node order, so a
// run can be continued bitwise identically, with any layout (and, once MPI is in,
// any rank count: every rank exports/imports its own block of the global arrays).
//
// What is in a checkpoint (and why):
//  - ux, uy, vx, vy: the Verlet state;
//  - fx, fy: the bond forces of the last pass. verletFirstHalf uses F(n) of the
//    previous step, so without them the first step after a restart would differ;
//  - damage n(x) (paper, Sec. 4);
//  - the bond state, layout-independent: bit (g·F + f) is the intact bit of the bond
//    owned by global node g (row-major, g = gy·nx + gx) at forward offset f in the
//    canonical order of kernel/horizon.hpp; a bond the layout does not store is 0;
//  - a solver blob: key -> double | int64 | bytes (applied strain, step, snap-back
//    counters, the history text ...), opaque to this module.
//
// File format (version 1), all integers little-endian, doubles as IEEE-754 bits:
//   0  char[8]  magic "PGCKPT\r\n"
//   8  u32      format version (kCheckpointVersion)
//  12  u32      flags (0)
//  16  u64      total file size in bytes (truncation / appended garbage)
//  24  u64      scene hash: FNV-1a 64 of the resolved scene text (sceneHash())
//  32  i32 nx, i32 ny, i32 F (forward offsets), i32 reserved (0)
//  48  f64[N] ux, uy, vx, vy, fx, fy        (N = nx·ny)
//      u16[N] damage
//      u64[ceil(N·F/64)] bond words (bit b of word w = global bond bit 64·w + b;
//                                    bits past N·F are 0)
//      u32 entry count, then per entry (keys strictly increasing):
//          u32 key length (1..256), key bytes (printable ASCII), u8 type
//          (0 double, 1 int64: 8 bytes; 2 bytes: u64 length + bytes)
//  end-8 u64    FNV-1a 64 of every preceding byte. (Any single changed byte changes
//               it: each FNV-1a step is a bijection of the running hash.)
//
// Files on disk: DIR/ckpt.bin (latest) and DIR/ckpt.prev.bin (the one before). A
// write goes to ckpt.bin.tmp, is fsynced, the current ckpt.bin is hard-linked to
// ckpt.prev.bin, then ckpt.bin.tmp is renamed over ckpt.bin and the directory is
// fsynced: at every instant ckpt.bin is a complete checkpoint (old or new).
#pragma once
#include <cstddef>
#include <cstdint>
#include <map>
#include <stdexcept>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "kernel/bond_layout.hpp"
#include "kernel/bond_state.hpp"
#include "kernel/grid.hpp"

namespace perigrain {

inline constexpr std::uint32_t kCheckpointVersion = 1;
inline constexpr const char* kCheckpointName = "ckpt.bin";
inline constexpr const char* kCheckpointPrevName = "ckpt.prev.bin";

// Every reason a checkpoint is refused. what() reads "PATH: KIND: detail".
enum class CheckpointProblem {
  kIo,             // cannot open / read / write
  kTruncated,      // shorter than its header says (or than any header)
  kTrailingData,   // longer than its header says
  kNotCheckpoint,  // wrong magic
  kVersion,        // another format version
  kChecksum,       // payload checksum mismatch
  kMalformed,      // checksum fine but the content is inconsistent
  kOtherScene,     // scene hash differs from the run's
  kOtherGrid,      // nx, ny or F differ from the run's
  kLayout,         // a bond bit the layout cannot hold (importBondBits)
};
std::string_view checkpointProblemName(CheckpointProblem p);

class CheckpointError : public std::runtime_error {
 public:
  CheckpointError(std::string path, CheckpointProblem problem, const std::string& detail);
  const std::string& path() const { return path_; }
  CheckpointProblem problem() const { return problem_; }

 private:
  std::string path_;
  CheckpointProblem problem_;
};

using SolverValue = std::variant<double, std::int64_t, std::string>;

struct CheckpointData {
  std::uint64_t scene_hash = 0;
  int nx = 0, ny = 0, forward_count = 0;
  std::vector<double> ux, uy, vx, vy, fx, fy;  // N = nx·ny each, global row-major
  std::vector<std::uint16_t> damage;           // N
  std::vector<std::uint64_t> bond_bits;        // ceil(N·F / 64) words
  std::map<std::string, SolverValue> solver;   // ordered: serialisation is canonical

  std::size_t nodeCount() const { return static_cast<std::size_t>(nx) * static_cast<std::size_t>(ny); }
  bool operator==(const CheckpointData&) const = default;  // doubles compared by value; see sameBits
};

// Bitwise equality (doubles compared as bit patterns: -0.0 != 0.0, NaN == same NaN).
bool sameBits(const CheckpointData& a, const CheckpointData& b);

// FNV-1a 64 of the resolved scene text (resolvedSceneToml): a checkpoint is only
// accepted by a run of the same resolved scene.
std::uint64_t sceneHash(std::string_view resolved_scene_text);

// What the reading run expects; a mismatch is kOtherScene / kOtherGrid.
struct CheckpointExpect {
  std::uint64_t scene_hash = 0;
  int nx = 0, ny = 0, forward_count = 0;
};

// Bytes of the file. Throws std::invalid_argument if the arrays do not match nx, ny, F
// or a solver key is not 1..256 printable ASCII characters.
std::string serializeCheckpoint(const CheckpointData& data);
// Validates everything (size, magic, version, checksum, structure); `name` is the
// file name used in errors. Throws CheckpointError; never reads out of bounds.
CheckpointData parseCheckpoint(std::string_view bytes, const std::string& name);
// parseCheckpoint + the scene/grid expectations.
CheckpointData parseCheckpoint(std::string_view bytes, const std::string& name, const CheckpointExpect& expect);

// Writes `path` crash-safely (path.tmp, fsync, rename, fsync of the directory).
void writeCheckpointFile(const std::string& path, const CheckpointData& data);
CheckpointData readCheckpointFile(const std::string& path, const CheckpointExpect& expect);

// DIR/ckpt.bin with the previous one kept as DIR/ckpt.prev.bin (see the header).
void writeCheckpoint(const std::string& dir, const CheckpointData& data);
// The newest valid checkpoint of DIR: ckpt.bin, or ckpt.prev.bin if ckpt.bin is
// missing. A present but invalid ckpt.bin is an error (it is never written
// incompletely, so it means damage or another scene), not silently skipped.
// Returns false if neither file exists (a run killed before its first checkpoint).
bool readLatestCheckpoint(const std::string& dir, const CheckpointExpect& expect, CheckpointData& out);

// ------------------------------------------------------------------ layout conversion

inline std::size_t bondWordCount(std::size_t nodes, int forward_count) {
  return (nodes * static_cast<std::size_t>(forward_count) + 63) / 64;
}

// Writes the intact bits of the bonds owned by the layout's OWNED nodes into `bits`
// (global numbering; `bits` sized bondWordCount(nx_global·ny_global, F)). Other
// nodes' bits are left as they are, so ranks can fill one array block by block.
template <BondLayout L>
void exportBondBitsInto(const L& layout, const BondState& state, std::vector<std::uint64_t>& bits) {
  const Subdomain& sd = layout.subdomain();
  const std::size_t nf = static_cast<std::size_t>(layout.horizon().forwardCount());
  for (int ly = 0; ly < sd.ny; ++ly)
    for (int lx = 0; lx < sd.nx; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      const std::size_t g = sd.globalIndex(i);
      for (std::size_t f = 0; f < nf; ++f) {
        const std::size_t slot = layout.slotOf(i, static_cast<int>(f));
        const std::size_t b = g * nf + f;
        const std::uint64_t mask = std::uint64_t{1} << (b & 63);
        if (slot != kNoSlot && state.intact(slot))
          bits[b >> 6] |= mask;
        else
          bits[b >> 6] &= ~mask;
      }
    }
}

// The whole grid's bond bits of a single-subdomain layout.
template <BondLayout L>
std::vector<std::uint64_t> exportBondBits(const L& layout, const BondState& state) {
  const Subdomain& sd = layout.subdomain();
  std::vector<std::uint64_t> bits(
      bondWordCount(static_cast<std::size_t>(sd.nx_global) * sd.ny_global, layout.horizon().forwardCount()), 0);
  exportBondBitsInto(layout, state, bits);
  return bits;
}

// Rebuilds `state` (resized to layout.slotCount(), every slot broken) from global
// bits: for every node of the padded subdomain that lies inside the global grid,
// owned or ghost (the backward bonds of owned nodes are owned by ghosts on a rank
// boundary), each set bit makes its slot intact. A set bit for a bond the layout
// does not store (kNoSlot) throws CheckpointError(kLayout) naming the node.
template <BondLayout L>
void importBondBits(const L& layout, const std::vector<std::uint64_t>& bits, BondState& state) {
  const Subdomain& sd = layout.subdomain();
  const std::size_t nf = static_cast<std::size_t>(layout.horizon().forwardCount());
  const std::size_t need = bondWordCount(static_cast<std::size_t>(sd.nx_global) * sd.ny_global, static_cast<int>(nf));
  if (bits.size() != need)
    throw CheckpointError("<bond bits>", CheckpointProblem::kLayout,
                          "bond bits hold " + std::to_string(bits.size()) + " words, the grid needs " +
                              std::to_string(need));
  state = BondState(layout.slotCount());
  for (int ly = -sd.ghost; ly < sd.ny + sd.ghost; ++ly)
    for (int lx = -sd.ghost; lx < sd.nx + sd.ghost; ++lx) {
      if (!sd.insideGlobal(lx, ly)) continue;
      const std::size_t i = sd.index(lx, ly);
      const std::size_t g = sd.globalIndex(i);
      for (std::size_t f = 0; f < nf; ++f) {
        const std::size_t b = g * nf + f;
        if (!((bits[b >> 6] >> (b & 63)) & 1u)) continue;
        const std::size_t slot = layout.slotOf(i, static_cast<int>(f));
        if (slot == kNoSlot)
          throw CheckpointError("<bond bits>", CheckpointProblem::kLayout,
                                "an intact bond at global node " + std::to_string(g) + " (" +
                                    std::to_string(sd.x0 + lx) + ", " + std::to_string(sd.y0 + ly) +
                                    "), forward offset " + std::to_string(f) + " that the layout '" +
                                    std::string(L::kName) + "' does not have");
        state.setIntact(slot);
      }
    }
}

// Node fields of the OWNED nodes <-> the global arrays of `data` (sized by nx, ny).
void exportNodeFieldsInto(const Subdomain& sd, const NodeFields& nodes, CheckpointData& data);
// Sets ux..fy and damage of the owned nodes (and of ghost nodes inside the global
// grid, so a serial run needs no halo exchange after a restart).
void importNodeFields(const Subdomain& sd, const CheckpointData& data, NodeFields& nodes);

// The header fields of a checkpoint of `layout`'s whole grid.
template <BondLayout L>
CheckpointData checkpointHeader(const L& layout, std::uint64_t scene_hash) {
  CheckpointData d;
  d.scene_hash = scene_hash;
  d.nx = layout.subdomain().nx_global;
  d.ny = layout.subdomain().ny_global;
  d.forward_count = layout.horizon().forwardCount();
  return d;
}

// A whole-grid checkpoint of a single-subdomain layout (fields + bond bits; the
// solver blob is left empty for the caller).
template <BondLayout L>
CheckpointData makeCheckpoint(const L& layout, const NodeFields& nodes, const BondState& state,
                              std::uint64_t scene_hash) {
  CheckpointData d = checkpointHeader(layout, scene_hash);
  exportNodeFieldsInto(layout.subdomain(), nodes, d);
  d.bond_bits = exportBondBits(layout, state);
  return d;
}

}  // namespace perigrain
