#include "harness/parallel/mpi_comm.hpp"

#include <mpi.h>

#include <chrono>
#include <cstdlib>
#include <stdexcept>

#include "kernel/halo_pack.hpp"

namespace perigrain {

namespace {

bool g_initialised_here = false;

bool launchedByMpi() {
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_SIZE", "PMI_RANK", "MPI_LOCALNRANKS"})
    if (std::getenv(v) != nullptr) return true;
  return false;
}

// The halo of one neighbour (dx, dy in {-1, 0, 1}): the owned strip sent to it and
// the ghost strip filled from it (kernel/halo_pack.hpp: haloBoxes, and the
// buffer format of packHalo / unpackHalo).
struct HaloLink {
  int peer = MPI_PROC_NULL;
  int send_tag = 0, recv_tag = 0;
  NodeBox send, recv;
  std::vector<double> send_buf, recv_buf;
};

int directionIndex(int dx, int dy) { return (dy + 1) * 3 + (dx + 1); }

class MpiComm final : public DomainComm {
 public:
  MpiComm(int nx, int ny, int ghost, double dx) {
    MPI_Comm_size(MPI_COMM_WORLD, &size_);
    // The longer side of the grid gets the larger rank count (shorter halos); on a
    // tie (a square grid) the cuts run between ROWS: the boundary strips are then
    // whole rows, which the stencil sweeps row by row at full speed, and each halo
    // block is contiguous. Cuts between columns made 3-wide, 700-tall strips that
    // cost 1.0 ms of a 10.7 ms step at 700 x 700 on 2 ranks (perigrain scale).
    int dims[2] = {0, 0};
    MPI_Dims_create(size_, 2, dims);  // dims[0] >= dims[1]
    int px = dims[0], py = dims[1];
    if (ny >= nx) std::swap(px, py);
    decomposition_ = makeDecomposition(nx, ny, ghost, dx, px, py);
    int cart_dims[2] = {px, py}, periods[2] = {0, 0};
    MPI_Cart_create(MPI_COMM_WORLD, 2, cart_dims, periods, /*reorder=*/0, &cart_);
    MPI_Comm_rank(cart_, &rank_);
    // Parallel HDF5 gets a plain (non-Cartesian) duplicate of the world: Open MPI
    // 4.1's OMPIO corrupts collective HDF5 writes through a Cartesian communicator
    // at 3 ranks (open-mpi/ompi#12718; reproduced here: a block of /phase read back
    // as zeros in 1 of 5 runs). reorder = 0 above, so ranks are the same in both.
    MPI_Comm_dup(MPI_COMM_WORLD, &io_comm_);
    int coords[2];
    MPI_Cart_coords(cart_, rank_, 2, coords);
    if (decomposition_.coordsOf(rank_) != std::array<int, 2>{coords[0], coords[1]})
      throw std::logic_error("MPI_Cart_create numbered the ranks unlike Decomposition::rankOf");
    const Subdomain sd = decomposition_.subdomain(rank_);
    for (int ddy = -1; ddy <= 1; ++ddy)
      for (int ddx = -1; ddx <= 1; ++ddx) {
        if (ddx == 0 && ddy == 0) continue;
        const int cx = coords[0] + ddx, cy = coords[1] + ddy;
        if (cx < 0 || cx >= px || cy < 0 || cy >= py) continue;
        HaloLink l;
        l.peer = decomposition_.rankOf(cx, cy);
        l.send_tag = directionIndex(ddx, ddy);    // "sent towards (ddx, ddy)"
        l.recv_tag = directionIndex(-ddx, -ddy);  // the peer sends towards us
        const HaloBoxes boxes = haloBoxes(sd, ddx, ddy);
        l.send = boxes.send;
        l.recv = boxes.recv;
        l.send_buf.resize(haloDoubles(l.send));
        l.recv_buf.resize(haloDoubles(l.recv));
        halo_bytes_ += l.send_buf.size() * sizeof(double);
        links_.push_back(std::move(l));
      }
    requests_.reserve(2 * links_.size());
  }
  ~MpiComm() override {
    if (cart_ != MPI_COMM_NULL) MPI_Comm_free(&cart_);
    if (io_comm_ != MPI_COMM_NULL) MPI_Comm_free(&io_comm_);
  }

  int rank() const override { return rank_; }
  int size() const override { return size_; }
  void sumInt64(std::int64_t* v, std::size_t n) override {
    MPI_Allreduce(MPI_IN_PLACE, v, static_cast<int>(n), MPI_INT64_T, MPI_SUM, cart_);
  }
  double maxDouble(double v) override {
    MPI_Allreduce(MPI_IN_PLACE, &v, 1, MPI_DOUBLE, MPI_MAX, cart_);
    return v;
  }
  double minDouble(double v) override {
    MPI_Allreduce(MPI_IN_PLACE, &v, 1, MPI_DOUBLE, MPI_MIN, cart_);
    return v;
  }
  std::int64_t minInt64(std::int64_t v) override {
    MPI_Allreduce(MPI_IN_PLACE, &v, 1, MPI_INT64_T, MPI_MIN, cart_);
    return v;
  }
  std::int64_t maxInt64(std::int64_t v) override {
    MPI_Allreduce(MPI_IN_PLACE, &v, 1, MPI_INT64_T, MPI_MAX, cart_);
    return v;
  }
  bool anyTrue(bool v) override {
    int x = v ? 1 : 0;
    MPI_Allreduce(MPI_IN_PLACE, &x, 1, MPI_INT, MPI_LOR, cart_);
    return x != 0;
  }
  void broadcast(void* data, std::size_t bytes) override {
    MPI_Bcast(data, static_cast<int>(bytes), MPI_BYTE, 0, cart_);
  }
  void gatherBytes(const void* data, std::size_t bytes, std::vector<unsigned char>& all,
                   std::vector<std::size_t>& sizes) override {
    int mine = static_cast<int>(bytes);
    std::vector<int> counts(size_), displs(size_);
    MPI_Gather(&mine, 1, MPI_INT, counts.data(), 1, MPI_INT, 0, cart_);
    long total = 0;
    if (rank_ == 0)
      for (int r = 0; r < size_; ++r) {
        displs[r] = static_cast<int>(total);
        total += counts[r];
      }
    if (total > 2147483647L) throw std::runtime_error("gatherBytes: more than 2 GiB on rank 0");
    all.resize(rank_ == 0 ? static_cast<std::size_t>(total) : 0);
    MPI_Gatherv(data, mine, MPI_BYTE, all.data(), counts.data(), displs.data(), MPI_BYTE, 0, cart_);
    sizes.assign(counts.begin(), counts.end());
  }
  void barrier() override { MPI_Barrier(cart_); }

  void startHalo(NodeFields& n) override {
    const Subdomain sd = subdomain();
    requests_.clear();
    for (HaloLink& l : links_) {
      requests_.emplace_back();
      MPI_Irecv(l.recv_buf.data(), static_cast<int>(l.recv_buf.size()), MPI_DOUBLE, l.peer, l.recv_tag, cart_,
                &requests_.back());
    }
    for (HaloLink& l : links_) {
      packHalo(sd, n, l.send, l.send_buf.data());
      requests_.emplace_back();
      MPI_Isend(l.send_buf.data(), static_cast<int>(l.send_buf.size()), MPI_DOUBLE, l.peer, l.send_tag, cart_,
                &requests_.back());
    }
  }
  void finishHalo(NodeFields& n) override {
    MPI_Waitall(static_cast<int>(requests_.size()), requests_.data(), MPI_STATUSES_IGNORE);
    requests_.clear();
    const Subdomain sd = subdomain();
    for (const HaloLink& l : links_) unpackHalo(sd, n, l.recv, l.recv_buf.data());
  }
  std::size_t haloBytesPerStep() const override { return halo_bytes_; }
  const void* nativeComm() const override { return &io_comm_; }

 private:
  int rank_ = 0, size_ = 1;
  MPI_Comm cart_ = MPI_COMM_NULL, io_comm_ = MPI_COMM_NULL;
  std::vector<HaloLink> links_;
  std::vector<MPI_Request> requests_;
  std::size_t halo_bytes_ = 0;
};

}  // namespace

MpiSession::MpiSession(int* argc, char*** argv) {
  if (!launchedByMpi()) return;
  int provided = 0;
  // OpenMP threads compute; only the main thread calls MPI.
  MPI_Init_thread(argc, argv, MPI_THREAD_FUNNELED, &provided);
  g_initialised_here = true;
}

MpiSession::~MpiSession() {
  int finalized = 0;
  if (g_initialised_here && (MPI_Finalized(&finalized), !finalized)) MPI_Finalize();
}

bool mpiActive() {
  int init = 0, fin = 0;
  MPI_Initialized(&init);
  MPI_Finalized(&fin);
  return init && !fin;
}

int worldRank() {
  if (!mpiActive()) return 0;
  int r = 0;
  MPI_Comm_rank(MPI_COMM_WORLD, &r);
  return r;
}

int worldSize() {
  if (!mpiActive()) return 1;
  int s = 1;
  MPI_Comm_size(MPI_COMM_WORLD, &s);
  return s;
}

int worldRanksOnThisHost() {
  if (worldSize() <= 1) return 1;
  MPI_Comm host = MPI_COMM_NULL;
  MPI_Comm_split_type(MPI_COMM_WORLD, MPI_COMM_TYPE_SHARED, 0, MPI_INFO_NULL, &host);
  int s = 1;
  MPI_Comm_size(host, &s);
  MPI_Comm_free(&host);
  return s;
}

void abortAllRanks(int code) {
  if (mpiActive() && worldSize() > 1) MPI_Abort(MPI_COMM_WORLD, code);
  std::exit(code);
}

std::unique_ptr<DomainComm> makeDomainComm(int nx, int ny, int ghost, double dx) {
  if (worldSize() > 1) return std::make_unique<MpiComm>(nx, ny, ghost, dx);
  return std::make_unique<SerialComm>(nx, ny, ghost, dx);
}

PingPong measurePingPong(int repetitions) {
  PingPong p;
  if (worldSize() < 2) return p;
  const int rank = worldRank();
  auto run = [&](std::size_t bytes) {
    std::vector<unsigned char> buf(bytes);
    MPI_Barrier(MPI_COMM_WORLD);
    const auto t0 = std::chrono::steady_clock::now();
    for (int i = 0; i < repetitions; ++i) {
      if (rank == 0) {
        MPI_Send(buf.data(), static_cast<int>(bytes), MPI_BYTE, 1, 7, MPI_COMM_WORLD);
        MPI_Recv(buf.data(), static_cast<int>(bytes), MPI_BYTE, 1, 7, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
      } else if (rank == 1) {
        MPI_Recv(buf.data(), static_cast<int>(bytes), MPI_BYTE, 0, 7, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
        MPI_Send(buf.data(), static_cast<int>(bytes), MPI_BYTE, 0, 7, MPI_COMM_WORLD);
      }
    }
    double t = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / (2.0 * repetitions);
    MPI_Bcast(&t, 1, MPI_DOUBLE, 0, MPI_COMM_WORLD);
    return t;
  };
  p.latency = run(8);
  const std::size_t big = 1 << 20;
  const double t_big = run(big);
  p.bandwidth = static_cast<double>(big) / std::max(1e-12, t_big - p.latency);
  return p;
}

}  // namespace perigrain
