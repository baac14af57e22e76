// DomainComm: everything the solver needs to know about the other subdomains,
// behind one interface with a serial and an MPI implementation, so that the
// kernel and the solver never include <mpi.h>:
//  - exact global sums (ExactSum digits and integer counts are summed as int64
//    arrays: the result does not depend on the rank count or the reduction tree),
//  - min / max / logical or,
//  - the halo exchange of the displacements (start / finish, non-blocking),
//  - gathers of owned blocks to rank 0 in global row-major order, broadcasts.
// Every call is collective: all ranks make the same calls in the same order
// (the snap-back decisions are computed from reduced values, so they agree).
#pragma once
#include <array>
#include <cstdint>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "harness/parallel/decomposition.hpp"
#include "kernel/bond_layout.hpp"
#include "kernel/exact_sum.hpp"
#include "kernel/grid.hpp"

namespace perigrain {

class DomainComm {
 public:
  virtual ~DomainComm() = default;
  virtual int rank() const = 0;
  virtual int size() const = 0;
  const Decomposition& decomposition() const { return decomposition_; }
  Subdomain subdomain() const { return decomposition_.subdomain(rank()); }
  std::array<bool, 4> hasNeighbour() const { return decomposition_.hasNeighbour(rank()); }

  virtual void sumInt64(std::int64_t* values, std::size_t n) = 0;  // in place, all ranks get the sum
  virtual double maxDouble(double v) = 0;
  virtual double minDouble(double v) = 0;
  virtual std::int64_t minInt64(std::int64_t v) = 0;
  virtual std::int64_t maxInt64(std::int64_t v) = 0;
  virtual bool anyTrue(bool v) = 0;
  virtual void broadcast(void* data, std::size_t bytes) = 0;  // from rank 0
  // Rank 0 receives every rank's bytes, concatenated in rank order (`sizes` per rank).
  virtual void gatherBytes(const void* data, std::size_t bytes, std::vector<unsigned char>& all,
                           std::vector<std::size_t>& sizes) = 0;
  virtual void barrier() = 0;
  // Halo of ux, uy: start posts the receives and sends the owned edge strips,
  // finish waits and unpacks into the ghosts. No-op without neighbours.
  virtual void startHalo(NodeFields& nodes) = 0;
  virtual void finishHalo(NodeFields& nodes) = 0;
  virtual std::size_t haloBytesPerStep() const { return 0; }  // sent by this rank
  // The MPI communicator (an MPI_Comm*) for parallel HDF5, or nullptr when serial.
  virtual const void* nativeComm() const { return nullptr; }

 protected:
  Decomposition decomposition_;
};

// One rank holding the whole grid.
class SerialComm final : public DomainComm {
 public:
  SerialComm(int nx, int ny, int ghost, double dx) { decomposition_ = makeDecomposition(nx, ny, ghost, dx, 1, 1); }
  int rank() const override { return 0; }
  int size() const override { return 1; }
  void sumInt64(std::int64_t*, std::size_t) override {}
  double maxDouble(double v) override { return v; }
  double minDouble(double v) override { return v; }
  std::int64_t minInt64(std::int64_t v) override { return v; }
  std::int64_t maxInt64(std::int64_t v) override { return v; }
  bool anyTrue(bool v) override { return v; }
  void broadcast(void*, std::size_t) override {}
  void gatherBytes(const void* data, std::size_t bytes, std::vector<unsigned char>& all,
                   std::vector<std::size_t>& sizes) override {
    all.assign(static_cast<const unsigned char*>(data), static_cast<const unsigned char*>(data) + bytes);
    sizes = {bytes};
  }
  void barrier() override {}
  void startHalo(NodeFields&) override {}
  void finishHalo(NodeFields&) override {}
};

// MPI state of the process. MPI is initialised only when the process was started
// by an MPI launcher (mpiexec sets OMPI_COMM_WORLD_SIZE / PMIX_RANK / PMI_SIZE):
// a plain `perigrain run` stays a serial program with no MPI start-up cost.
class MpiSession {
 public:
  MpiSession(int* argc, char*** argv);
  ~MpiSession();
  MpiSession(const MpiSession&) = delete;
  MpiSession& operator=(const MpiSession&) = delete;
};
bool mpiActive();
int worldRank();  // 0 without MPI
int worldSize();  // 1 without MPI
// Ranks of the world that share this rank's host (its memory); 1 without MPI.
// Collective over the world.
int worldRanksOnThisHost();
[[noreturn]] void abortAllRanks(int code);  // MPI_Abort when active, std::exit otherwise

// The communicator for an nx x ny grid: MPI (2D Cartesian, MPI_Dims_create) when
// more than one rank runs, serial otherwise. Throws std::invalid_argument if the
// grid is too small for the rank count.
std::unique_ptr<DomainComm> makeDomainComm(int nx, int ny, int ghost, double dx);

// Measured point-to-point latency (s, half round trip of 8 bytes) and bandwidth
// (bytes/s, from 1 MiB messages) between ranks 0 and 1; {0, 0} with one rank.
struct PingPong {
  double latency = 0, bandwidth = 0;
};
PingPong measurePingPong(int repetitions);

// ---- helpers over any DomainComm ----------------------------------------------------

inline void sumExact(DomainComm& c, ExactSum& s) {
  if (c.size() == 1) return;
  s.normalize();  // digits in [0, 2^32): a sum over ranks cannot overflow int64
  c.sumInt64(s.digits().data(), s.digits().size());
}

inline std::int64_t sumInt64(DomainComm& c, std::int64_t v) {
  c.sumInt64(&v, 1);
  return v;
}

// Owned values of a padded field, gathered on rank 0 in global row-major order
// (index gy·nx_global + gx); empty on the other ranks.
template <class T>
std::vector<T> gatherOwned(DomainComm& c, const std::vector<T>& padded, int values_per_node = 1) {
  const Subdomain sd = c.subdomain();
  const int w = values_per_node;
  std::vector<T> mine;
  mine.reserve(sd.ownedCount() * w);
  for (int ly = 0; ly < sd.ny; ++ly)
    for (int lx = 0; lx < sd.nx; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      for (int q = 0; q < w; ++q) mine.push_back(padded[i * w + q]);
    }
  std::vector<unsigned char> all;
  std::vector<std::size_t> sizes;
  c.gatherBytes(mine.data(), mine.size() * sizeof(T), all, sizes);
  std::vector<T> out;
  if (c.rank() != 0) return out;
  const Decomposition& d = c.decomposition();
  out.resize(static_cast<std::size_t>(d.nx_global) * d.ny_global * w);
  std::size_t offset = 0;
  for (int r = 0; r < c.size(); ++r) {
    const Subdomain s = d.subdomain(r);
    for (int ly = 0; ly < s.ny; ++ly) {
      const std::size_t dst = (static_cast<std::size_t>(s.y0 + ly) * d.nx_global + s.x0) * w;
      std::memcpy(out.data() + dst, all.data() + offset, sizeof(T) * s.nx * w);
      offset += sizeof(T) * s.nx * w;
    }
  }
  return out;
}

// The halo as the kernel's step template wants it (kernel/time_step.hpp).
struct CommHalo {
  DomainComm& comm;
  NodeFields& nodes;
  void start() { comm.startHalo(nodes); }
  void finish() { comm.finishHalo(nodes); }
};

}  // namespace perigrain
