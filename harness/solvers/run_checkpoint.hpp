// Checkpoints of a running `perigrain run`, on any number of ranks (the file
// format is harness/io/checkpoint.hpp; this header moves a distributed run's state
// into and out of it):
//  - gatherCheckpoint: the owned blocks of every rank gathered on rank 0 in global
//    order (node fields by gatherOwned, bond bits as per-node forward words), so
//    the file does not depend on the rank count or the layout;
//  - restoreCheckpoint: every rank reads the same file and takes its own block,
//    ghosts inside the grid included (their displacements are then what a halo
//    exchange would have brought, so the next step needs no extra exchange);
//  - the solver blob helpers: counters and small arrays as typed entries.
#pragma once
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "harness/io/checkpoint.hpp"
#include "harness/parallel/mpi_comm.hpp"
#include "harness/parallel/gather.hpp"
#include "harness/scene/scene.hpp"

namespace perigrain {

// The scene a checkpoint belongs to: the resolved scene text with solver.layout
// normalised, because a run may be continued with any layout (the state in the
// file is layout-independent). Everything else (physics, loading, output
// cadence) must match.
inline std::uint64_t checkpointSceneHash(Scene s) {
  s.solver.layout = "stencil";
  s.source = "";  // the "# Source:" comment: DIR/scene.resolved.toml when restarted
  return sceneHash(resolvedSceneToml(s));
}

// Complete on rank 0 (arrays sized nx·ny, bond bits packed as the format wants);
// on the other ranks only the header fields are set. Collective.
template <BondLayout L>
CheckpointData gatherCheckpoint(const L& layout, const NodeFields& nodes, const BondState& state, DomainComm& comm,
                                std::uint64_t scene_hash) {
  CheckpointData d = checkpointHeader(layout, scene_hash);
  d.ux = gatherOwned(comm, nodes.ux);
  d.uy = gatherOwned(comm, nodes.uy);
  d.vx = gatherOwned(comm, nodes.vx);
  d.vy = gatherOwned(comm, nodes.vy);
  d.fx = gatherOwned(comm, nodes.fx);
  d.fy = gatherOwned(comm, nodes.fy);
  d.damage = gatherOwned(comm, nodes.damage);
  const int w = forwardWordCount(layout.horizon());
  const std::vector<std::uint64_t> words = gatherOwned(comm, forwardBitWords(layout, state), w);
  if (comm.rank() != 0) return d;
  // Per-node words (bit f of word f/64 = bond (g, f)) -> bit g·F + f of the file.
  const std::size_t n = d.nodeCount(), nf = static_cast<std::size_t>(d.forward_count);
  d.bond_bits.assign(bondWordCount(n, d.forward_count), 0);
  for (std::size_t g = 0; g < n; ++g)
    for (std::size_t f = 0; f < nf; ++f)
      if ((words[g * w + f / 64] >> (f & 63)) & 1u) {
        const std::size_t b = g * nf + f;
        d.bond_bits[b >> 6] |= std::uint64_t{1} << (b & 63);
      }
  return d;
}

// This rank's block (and its ghosts inside the grid) of a checkpoint read by every rank.
template <BondLayout L>
void restoreCheckpoint(const L& layout, const CheckpointData& d, NodeFields& nodes, BondState& state) {
  importNodeFields(layout.subdomain(), d, nodes);
  importBondBits(layout, d.bond_bits, state);
}

// ------------------------------------------------------------------ solver blob

inline std::string packInt64s(const std::int64_t* v, std::size_t n) {
  std::string s(n * 8, '\0');
  for (std::size_t i = 0; i < n; ++i)
    for (int b = 0; b < 8; ++b) s[i * 8 + b] = static_cast<char>((static_cast<std::uint64_t>(v[i]) >> (8 * b)) & 0xff);
  return s;
}

inline void unpackInt64s(const std::string& s, std::int64_t* v, std::size_t n) {
  if (s.size() != n * 8) throw std::invalid_argument("packed int64 array of the wrong length");
  for (std::size_t i = 0; i < n; ++i) {
    std::uint64_t x = 0;
    for (int b = 0; b < 8; ++b) x |= static_cast<std::uint64_t>(static_cast<unsigned char>(s[i * 8 + b])) << (8 * b);
    v[i] = static_cast<std::int64_t>(x);
  }
}

// Typed access to a checkpoint's solver entries; a missing key or another type is
// a kMalformed CheckpointError naming the key (a file of this version always has them).
class SolverBlobReader {
 public:
  SolverBlobReader(const CheckpointData& d, std::string name) : d_(d), name_(std::move(name)) {}
  double real(const std::string& key) const { return get<double>(key); }
  std::int64_t integer(const std::string& key) const { return get<std::int64_t>(key); }
  const std::string& bytes(const std::string& key) const { return get<std::string>(key); }

 private:
  template <class T>
  const T& get(const std::string& key) const {
    const auto it = d_.solver.find(key);
    if (it == d_.solver.end() || !std::holds_alternative<T>(it->second))
      throw CheckpointError(name_, CheckpointProblem::kMalformed, "solver entry '" + key + "' missing or of another type");
    return std::get<T>(it->second);
  }
  const CheckpointData& d_;
  std::string name_;
};

}  // namespace perigrain
