// MPI domain decomposition: the distributed run must be bitwise the serial run.
// Run by ctest under `mpiexec -n R` for R = 1..4, OMP_NUM_THREADS = 1, 2 (see
// tests/CMakeLists.txt); also runs without mpiexec (one rank). Only rank 0 prints;
// every test's failures on any rank are gathered to rank 0 and reported there
// (MpiTest::TearDown), and the exit code is reduced over ranks.
#include <gtest/gtest.h>
#include <mpi.h>
#include <omp.h>

#include <algorithm>
#include <bit>
#include <string>
#include <vector>

#include "harness/parallel/decomposition.hpp"
#include "harness/parallel/mpi_comm.hpp"
#include "harness/parallel/gather.hpp"
#include "kernel/checksum.hpp"
#include "kernel/force_kernel.hpp"
#include "kernel/time_step.hpp"
#include "layouts/csr_layout.hpp"
#include "layouts/grid_stencil_layout.hpp"
#include "layouts/horizon_mask_layout.hpp"
#include "tests/sample_builder.hpp"

namespace perigrain {
namespace {

// ---- failure reduction over ranks ------------------------------------------------------

std::string g_messages;  // this rank's failure messages in the current test

class FailureCollector : public ::testing::EmptyTestEventListener {
  void OnTestStart(const ::testing::TestInfo&) override { g_messages.clear(); }
  void OnTestPartResult(const ::testing::TestPartResult& r) override {
    if (r.failed())
      g_messages += std::string(r.file_name() ? r.file_name() : "?") + ":" + std::to_string(r.line_number()) + ": " +
                    r.summary() + "\n";
  }
};

class MpiTest : public ::testing::Test {
 protected:
  void TearDown() override {
    if (worldSize() == 1) return;
    const int rank = worldRank(), size = worldSize();
    int mine = static_cast<int>(g_messages.size());
    std::vector<int> counts(size), displs(size);
    MPI_Gather(&mine, 1, MPI_INT, counts.data(), 1, MPI_INT, 0, MPI_COMM_WORLD);
    int total = 0;
    for (int r = 0; r < size; ++r) displs[r] = (total += counts[r]) - counts[r];
    std::string all(rank == 0 ? total : 0, '\0');
    MPI_Gatherv(g_messages.data(), mine, MPI_CHAR, all.data(), counts.data(), displs.data(), MPI_CHAR, 0,
                MPI_COMM_WORLD);
    if (rank != 0) return;
    for (int r = 1; r < size; ++r)
      if (counts[r] > 0) ADD_FAILURE() << "rank " << r << " of " << size << " failed:\n" << all.substr(displs[r], counts[r]);
  }
};

// ---- the scenario -------------------------------------------------------------------------

testing::TestSampleOptions sampleOptions() {
  return {.nx = 48, .ny = 48, .dx = 0.05, .m = 3.0, .disks = 7, .notch_fraction = 0.3, .grips = true, .holes = 5,
          .seed = 2025};
}

template <class Layout>
Layout makeLayoutFor(const Subdomain& sd, const HorizonStencil& h, const NodeFields& nodes, const Notch& notch) {
  return Layout(LayoutInputs{sd, h, nodes, notch});
}

struct PullResult {
  std::uint64_t checksum = 0;
  BreakCounts broken;
  std::vector<std::int64_t> breaks_per_step;
  std::vector<double> reaction;  // exact sum of the top grip's fy after each step
  std::int64_t straddling_checked = 0, straddling_broken = 0, straddling_mismatch = 0;
};

// Pull the grips apart at a constant rate from a pre-strain near the matrix's
// critical stretch, so that bonds of every class break (test_equivalence's scenario).
struct Scenario {
  testing::TestSample s = testing::makeTestSample(sampleOptions());
  BondPhysics physics{testing::testMaterials(0.5, 2.0), s.sd.dx, s.horizon.horizon()};
  double s0 = physics.constants(BondClass::Matrix).s0;
  double height = s.sd.ny * s.sd.dx;
  void prestrain(const Subdomain& sd, NodeFields& n, double strain) const {
    for (int ly = 0; ly < sd.ny; ++ly)
      for (int lx = 0; lx < sd.nx; ++lx) n.uy[sd.index(lx, ly)] = strain * (sd.positionY(ly) - 0.5 * height);
  }
  void impose(const Subdomain& sd, NodeFields& n, double strain) const {
    for (int ly = 0; ly < sd.ny; ++ly)
      for (int lx = 0; lx < sd.nx; ++lx) {
        const std::size_t i = sd.index(lx, ly);
        if (n.constraint[i] == kFree) continue;
        n.ux[i] = 0.0;
        n.uy[i] = (n.constraint[i] == kGripTop ? 0.5 : -0.5) * strain * height;
      }
  }
  static ExactSum reaction(const Subdomain& sd, const NodeFields& n) {
    ExactSum f;
    for (int ly = 0; ly < sd.ny; ++ly)
      for (int lx = 0; lx < sd.nx; ++lx)
        if (n.constraint[sd.index(lx, ly)] == kGripTop) f.add(n.fy[sd.index(lx, ly)]);
    return f;
  }
};

constexpr int kSteps = 300;

// The reference: the plain serial kernel (advanceOneStep over the whole grid).
template <class Layout>
PullResult serialReference() {
  Scenario sc;
  auto& s = sc.s;
  Layout layout = makeLayoutFor<Layout>(s.sd, s.horizon, s.nodes, s.notch);
  BondState state = makeInitialBondState(layout, s.nodes, s.notch);
  double strain = 0.8 * sc.s0;
  sc.prestrain(s.sd, s.nodes, strain);
  sc.impose(s.sd, s.nodes, strain);
  PullResult r;
  r.broken += computeForcesAndDamage(layout, sc.physics, s.nodes, state, NodeBox::owned(s.sd));
  const double dt = 0.7 * criticalTimeStep(layout, sc.physics, s.nodes, state);
  for (int n = 0; n < kSteps; ++n) {
    strain += 2e-3 * sc.s0;
    sc.impose(s.sd, s.nodes, strain);
    const BreakCounts c = advanceOneStep(layout, sc.physics, s.nodes, state, {dt, 0.02 / dt});
    r.broken += c;
    r.breaks_per_step.push_back(c.total());
    r.reaction.push_back(Scenario::reaction(s.sd, s.nodes).value());
  }
  r.checksum = stateChecksum(layout, s.nodes, state);
  return r;
}

// The same pull, distributed over `comm`: each rank its subdomain, halo overlapped
// with the interior bonds, every global quantity reduced through DomainComm.
template <class Layout>
PullResult distributedRun(DomainComm& comm) {
  Scenario sc;
  const Subdomain sd = comm.subdomain();
  NodeFields nodes = extractSubdomain(sc.s.nodes, sc.s.sd, sd);
  Layout layout = makeLayoutFor<Layout>(sd, sc.s.horizon, nodes, sc.s.notch);
  BondState state = makeInitialBondState(layout, nodes, sc.s.notch);
  const OverlapBoxes boxes = overlapBoxes(sd, comm.hasNeighbour());
  CommHalo halo{comm, nodes};
  auto reduce = [&](BreakCounts c) {
    for (auto& row : c.by_class_shell) comm.sumInt64(row.data(), row.size());
    return c;
  };
  double strain = 0.8 * sc.s0;
  sc.prestrain(sd, nodes, strain);
  sc.impose(sd, nodes, strain);
  PullResult r;
  r.broken += reduce(overlappedForcePass(layout, sc.physics, nodes, state, boxes, halo));
  const double dt = 0.7 * comm.minDouble(criticalTimeStep(layout, sc.physics, nodes, state));
  for (int n = 0; n < kSteps; ++n) {
    strain += 2e-3 * sc.s0;
    sc.impose(sd, nodes, strain);
    const BreakCounts c =
        reduce(advanceOneStepOverlapped(layout, sc.physics, nodes, state, {dt, 0.02 / dt}, boxes, halo));
    r.broken += c;
    r.breaks_per_step.push_back(c.total());
    ExactSum f = Scenario::reaction(sd, nodes);
    sumExact(comm, f);
    r.reaction.push_back(f.value());
  }
  r.checksum = globalStateChecksum(layout, nodes, state, comm);

  // Straddling bonds: the owner's rank holds the bond's state; every other rank
  // that has the bond (owner a ghost there, partner owned) must hold the same bit.
  const HorizonStencil& h = sc.s.horizon;
  const int w = forwardWordCount(h);
  std::vector<std::uint64_t> global = gatherOwned(comm, forwardBitWords(layout, state), w);
  global.resize(static_cast<std::size_t>(sd.nx_global) * sd.ny_global * w);
  comm.broadcast(global.data(), global.size() * sizeof(std::uint64_t));
  std::array<std::int64_t, 3> tally{0, 0, 0};
  for (int ly = -sd.ghost; ly < sd.ny + sd.ghost; ++ly)
    for (int lx = -sd.ghost; lx < sd.nx + sd.ghost; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      if (sd.isOwned(i) || !sd.insideGlobal(lx, ly)) continue;
      for (int f = 0; f < h.forwardCount(); ++f) {
        const int k = h.canonicalOfForward(f);
        const Offset& o = h.offset(k);
        const int jx = lx + o.ox, jy = ly + o.oy;
        if (jx < 0 || jx >= sd.nx || jy < 0 || jy >= sd.ny) continue;  // partner not owned here
        if (!bondExists(sd, h, nodes, sc.s.notch, i, k)) continue;
        const std::size_t g = sd.globalIndex(i);
        const bool owner_bit = (global[g * w + f / 64] >> (f & 63)) & 1;
        const std::size_t slot = layout.slotOf(i, f);
        const bool copy_bit = slot != kNoSlot && state.intact(slot);
        ++tally[0];
        tally[1] += !owner_bit;
        tally[2] += owner_bit != copy_bit;
      }
    }
  comm.sumInt64(tally.data(), tally.size());
  r.straddling_checked = tally[0];
  r.straddling_broken = tally[1];
  r.straddling_mismatch = tally[2];
  return r;
}

std::unique_ptr<DomainComm> worldComm() {
  const auto o = sampleOptions();
  return makeDomainComm(o.nx, o.ny, HorizonStencil(o.m, o.dx).ghostWidth(), o.dx);
}

template <class Layout>
void expectDistributedEqualsSerial() {
  const PullResult ref = serialReference<Layout>();
  auto comm = worldComm();
  const PullResult got = distributedRun<Layout>(*comm);
  // The scenario must exercise breaking (or the comparison proves little).
  ASSERT_GT(ref.broken.total(), 500);
  for (int c = 0; c < kBondClassCount; ++c)
    EXPECT_GT(ref.broken.ofClass(static_cast<BondClass>(c)), 0) << "class " << c;
  EXPECT_EQ(got.checksum, ref.checksum) << comm->size() << " ranks, " << omp_get_max_threads() << " threads";
  EXPECT_EQ(got.breaks_per_step, ref.breaks_per_step);
  for (int c = 0; c < kBondClassCount; ++c)
    EXPECT_EQ(got.broken.by_class_shell[c], ref.broken.by_class_shell[c]) << "class " << c;
  ASSERT_EQ(got.reaction.size(), ref.reaction.size());
  for (std::size_t n = 0; n < ref.reaction.size(); ++n)
    ASSERT_EQ(std::bit_cast<std::uint64_t>(got.reaction[n]), std::bit_cast<std::uint64_t>(ref.reaction[n]))
        << "reaction after step " << n + 1;
  EXPECT_EQ(got.straddling_mismatch, 0) << "bonds broken on one side of a rank boundary only";
  if (comm->size() > 1) {
    EXPECT_GT(got.straddling_checked, 0);
    EXPECT_GT(got.straddling_broken, 0) << "no straddling bond broke: the one-sided-break check proved nothing";
  }
}

// ---- tests ------------------------------------------------------------------------------

using DecompositionTest = MpiTest;

TEST_F(DecompositionTest, BlocksTileTheGridAndRanksRoundTrip) {
  for (int px = 1; px <= 4; ++px)
    for (int py = 1; py <= 4; ++py) {
      const Decomposition d = makeDecomposition(47, 31, 3, 0.1, px, py);
      std::vector<int> hits(47 * 31, 0);
      for (int r = 0; r < d.ranks(); ++r) {
        const auto [cx, cy] = d.coordsOf(r);
        EXPECT_EQ(d.rankOf(cx, cy), r);
        const Subdomain sd = d.subdomain(r);
        EXPECT_GE(sd.nx, 3);
        EXPECT_GE(sd.ny, 3);
        for (int ly = 0; ly < sd.ny; ++ly)
          for (int lx = 0; lx < sd.nx; ++lx) ++hits[(sd.y0 + ly) * 47 + sd.x0 + lx];
        const auto nb = d.hasNeighbour(r);
        EXPECT_EQ(nb[0], sd.x0 > 0);
        EXPECT_EQ(nb[1], sd.x0 + sd.nx < 47);
        EXPECT_EQ(nb[2], sd.y0 > 0);
        EXPECT_EQ(nb[3], sd.y0 + sd.ny < 31);
      }
      EXPECT_TRUE(std::all_of(hits.begin(), hits.end(), [](int h) { return h == 1; })) << px << " x " << py;
    }
  EXPECT_THROW(makeDecomposition(10, 40, 3, 0.1, 4, 1), std::invalid_argument);  // 2-wide blocks < ghost 3
}

TEST_F(DecompositionTest, OverlapBoxesTileTheOwnedBox) {
  const Subdomain sd{100, 100, 10, 20, 30, 25, 3, 0.1};
  for (int mask = 0; mask < 16; ++mask) {
    const std::array<bool, 4> nb{bool(mask & 1), bool(mask & 2), bool(mask & 4), bool(mask & 8)};
    const OverlapBoxes b = overlapBoxes(sd, nb);
    std::vector<int> hits(sd.ownedCount(), 0);
    auto mark = [&](const NodeBox& x) {
      for (int ly = x.ly0; ly < x.ly1; ++ly)
        for (int lx = x.lx0; lx < x.lx1; ++lx) ++hits[ly * sd.nx + lx];
    };
    mark(b.interior);
    for (const NodeBox& x : b.boundary) mark(x);
    EXPECT_TRUE(std::all_of(hits.begin(), hits.end(), [](int h) { return h == 1; })) << mask;
    // The interior never reads a ghost of a side with a neighbour.
    if (nb[0]) {
      EXPECT_GE(b.interior.lx0, sd.ghost);
    }
    if (nb[3]) {
      EXPECT_LE(b.interior.ly1, sd.ny - sd.ghost);
    }
  }
}

// Cutting one step into interior + boundary boxes (breaks applied after all boxes)
// is bitwise one pass over the owned box, for every layout, without MPI.
template <class Layout>
void expectSplitEqualsWhole() {
  const PullResult ref = serialReference<Layout>();
  Scenario sc;
  auto& s = sc.s;
  Layout layout = makeLayoutFor<Layout>(s.sd, s.horizon, s.nodes, s.notch);
  BondState state = makeInitialBondState(layout, s.nodes, s.notch);
  const OverlapBoxes boxes = overlapBoxes(s.sd, {true, true, true, true});  // as if surrounded by ranks
  ASSERT_EQ(boxes.boundary.size(), 4u);
  NoHalo halo;
  double strain = 0.8 * sc.s0;
  sc.prestrain(s.sd, s.nodes, strain);
  sc.impose(s.sd, s.nodes, strain);
  BreakCounts total = overlappedForcePass(layout, sc.physics, s.nodes, state, boxes, halo);
  const double dt = 0.7 * criticalTimeStep(layout, sc.physics, s.nodes, state);
  std::vector<std::int64_t> per_step;
  for (int n = 0; n < kSteps; ++n) {
    strain += 2e-3 * sc.s0;
    sc.impose(s.sd, s.nodes, strain);
    const BreakCounts c = advanceOneStepOverlapped(layout, sc.physics, s.nodes, state, {dt, 0.02 / dt}, boxes, halo);
    total += c;
    per_step.push_back(c.total());
  }
  EXPECT_EQ(stateChecksum(layout, s.nodes, state), ref.checksum);
  EXPECT_EQ(per_step, ref.breaks_per_step);
  EXPECT_EQ(total.total(), ref.broken.total());
}

using OverlapTest = MpiTest;
TEST_F(OverlapTest, SplitBoxesMatchOnePassStencil) { expectSplitEqualsWhole<GridStencilLayout>(); }
TEST_F(OverlapTest, SplitBoxesMatchOnePassMask) { expectSplitEqualsWhole<HorizonMaskLayout>(); }
TEST_F(OverlapTest, SplitBoxesMatchOnePassCsr) { expectSplitEqualsWhole<CsrLayout>(); }

using DistributedTest = MpiTest;
TEST_F(DistributedTest, PullMatchesSerialBitwiseStencil) { expectDistributedEqualsSerial<GridStencilLayout>(); }
TEST_F(DistributedTest, PullMatchesSerialBitwiseMask) { expectDistributedEqualsSerial<HorizonMaskLayout>(); }
TEST_F(DistributedTest, PullMatchesSerialBitwiseCsr) { expectDistributedEqualsSerial<CsrLayout>(); }

TEST_F(DistributedTest, ReductionsAreExactAndRankIndependent) {
  auto comm = worldComm();
  const int r = comm->rank(), n = comm->size();
  // Values whose float sum depends on the order: 1e16, then many 1.0, then -1e16.
  ExactSum s;
  if (r == 0) s.add(1e16);
  for (int q = 0; q < 1000; ++q)
    if (q % n == r) s.add(1.0);
  if (r == n - 1) s.add(-1e16);
  sumExact(*comm, s);
  EXPECT_EQ(s.value(), 1000.0);
  EXPECT_EQ(comm->maxDouble(static_cast<double>(r)), static_cast<double>(n - 1));
  EXPECT_EQ(comm->minInt64(r + 5), 5);
  EXPECT_EQ(comm->anyTrue(r == n - 1), true);
  EXPECT_EQ(comm->anyTrue(false), false);
  EXPECT_EQ(sumInt64(*comm, r + 1), static_cast<std::int64_t>(n) * (n + 1) / 2);
}

}  // namespace
}  // namespace perigrain

int main(int argc, char** argv) {
  const perigrain::MpiSession mpi(&argc, &argv);
  ::testing::InitGoogleTest(&argc, argv);
  auto& listeners = ::testing::UnitTest::GetInstance()->listeners();
  listeners.Append(new perigrain::FailureCollector);
  if (perigrain::worldRank() != 0) delete listeners.Release(listeners.default_result_printer());
  int failed = RUN_ALL_TESTS() != 0 ? 1 : 0;
  if (perigrain::worldSize() > 1) MPI_Allreduce(MPI_IN_PLACE, &failed, 1, MPI_INT, MPI_MAX, MPI_COMM_WORLD);
  return failed;
}
