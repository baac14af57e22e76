// The opt-in fast mode (kernel/fast_bond_physics.hpp, bondResponse<Fast>,
// computeForcesAndDamage<KernelPrecision::Fast>):
//  - one bond against a closed form computed in long double: the error of s and
//    fm stays at rounding level, amplified by 1/s only;
//  - deterministic like exact mode: bitwise identical across the three layouts
//    and 1, 2, 3 threads, with breaking on a heterogeneous sample;
//  - its accuracy against exact mode on that sample: largest relative force
//    error of one pass, and, over a 300-step pull with breaking, the broken-bond
//    set difference (printed; docs/performance.md quotes them);
//  - through the driver (`perigrain run --set solver.precision=fast`): a full
//    failure bitwise identical across the three layouts and 1, 2 threads, on the
//    Fast path (its checksum differs from exact mode's), with d and the peak
//    stress within the measured tolerance of exact mode.
#include <gtest/gtest.h>
#include <omp.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "kernel/bond_physics.hpp"
#include "kernel/force_kernel.hpp"
#include "kernel/integrator.hpp"
#include "layouts/csr_layout.hpp"
#include "layouts/grid_stencil_layout.hpp"
#include "layouts/horizon_mask_layout.hpp"
#include "tests/sample_builder.hpp"
#include "support/run_process.hpp"

namespace perigrain {
namespace {

TEST(FastMode, OneBondAgainstLongDoubleClosedForm) {
  std::mt19937_64 rng(17);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  double worst_s = 0.0, worst_fm = 0.0;
  for (int n = 0; n < 20000; ++n) {
    const int ox = static_cast<int>(rng() % 7) - 3, oy = static_cast<int>(rng() % 4);
    if (ox == 0 && oy == 0) continue;
    const double dx = 0.013, k = 3.7;
    const double xx = ox * dx, xy = oy * dx;
    const double len0 = std::sqrt(std::fma(xx, xx, xy * xy)), inv_len0 = 1.0 / len0;
    const double strain = 1e-3 * (1.0 + u(rng));  // s in (0, 2e-3): the brittle regime
    const double yx = xx * (1.0 + strain) + 1e-6 * dx * u(rng), yy = xy * (1.0 + strain) + 1e-6 * dx * u(rng);
    const BondResponse b = bondResponse<KernelPrecision::Fast>(yx, yy, len0, inv_len0, k);
    const long double r = std::sqrt(static_cast<long double>(yx) * yx + static_cast<long double>(yy) * yy);
    const long double s = (r - len0) / static_cast<long double>(len0);
    const long double fm = k * s / r;
    worst_s = std::max(worst_s, static_cast<double>(std::fabs((b.s - s) / s) * std::fabs(s)));
    worst_fm = std::max(worst_fm, static_cast<double>(std::fabs((b.fm - fm) / fm) * std::fabs(s)));
  }
  std::printf("fast mode, one bond: max |ds/s|·s = %.3g, max |dfm/fm|·s = %.3g\n", worst_s, worst_fm);
  // Relative error times s: a few ulp of r, i.e. the error of r/|xi|.
  EXPECT_LT(worst_s, 1e-15);
  EXPECT_LT(worst_fm, 1e-15);
}

struct Pulled {
  testing::TestSample s;
  BondPhysics physics;
};

Pulled makePulled(std::uint64_t seed) {
  auto s = testing::makeTestSample({.nx = 64, .ny = 48, .dx = 0.05, .m = 3.0, .disks = 9, .notch_fraction = 0.3,
                                    .grips = true, .holes = 5, .seed = seed});
  BondPhysics physics(testing::testMaterials(0.5, 2.0), s.sd.dx, s.horizon.horizon());
  // A stretch near the matrix s0 plus noise: bonds of every class break in one pass.
  std::mt19937_64 rng(seed + 1);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double s0 = physics.constants(BondClass::Matrix).s0;
  for (int ly = 0; ly < s.sd.ny; ++ly)
    for (int lx = 0; lx < s.sd.nx; ++lx) {
      const std::size_t i = s.sd.index(lx, ly);
      s.nodes.ux[i] = 0.2 * s0 * s.sd.positionX(lx) + 0.6 * s0 * s.sd.dx * u(rng);
      s.nodes.uy[i] = 0.8 * s0 * s.sd.positionY(ly) + 0.6 * s0 * s.sd.dx * u(rng);
    }
  return {std::move(s), std::move(physics)};
}

template <class L>
L build(const testing::TestSample& s) {
  return L(LayoutInputs{s.sd, s.horizon, s.nodes, s.notch});
}

struct PassResult {
  std::vector<double> fx, fy;
  std::vector<std::uint16_t> damage;
  std::vector<std::uint8_t> intact;  // per (owned node, f)
  BreakCounts counts;
};

template <KernelPrecision P, class L>
PassResult onePass(const Pulled& p, int threads) {
  NodeFields nodes = p.s.nodes;
  const L layout = build<L>(p.s);
  BondState state = makeInitialBondState(layout, nodes, p.s.notch);
  omp_set_num_threads(threads);
  PassResult r;
  r.counts = computeForcesAndDamage<P>(layout, p.physics, nodes, state, NodeBox::owned(p.s.sd));
  omp_set_num_threads(1);
  const Subdomain& sd = p.s.sd;
  for (int ly = 0; ly < sd.ny; ++ly)
    for (int lx = 0; lx < sd.nx; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      r.fx.push_back(nodes.fx[i]);
      r.fy.push_back(nodes.fy[i]);
      r.damage.push_back(nodes.damage[i]);
      for (int f = 0; f < p.s.horizon.forwardCount(); ++f) {
        const std::size_t slot = layout.slotOf(i, f);
        r.intact.push_back(slot != kNoSlot && state.intact(slot));
      }
    }
  return r;
}

template <class T>
bool same(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0;
}

TEST(FastMode, BitwiseIdenticalAcrossLayoutsAndThreads) {
  const Pulled p = makePulled(31);
  const PassResult ref = onePass<KernelPrecision::Fast, GridStencilLayout>(p, 1);
  for (BondClass c : {BondClass::Matrix, BondClass::Grain, BondClass::Interface})
    EXPECT_GT(ref.counts.ofClass(c), 0) << bondClassName(c);
  auto check = [&](const PassResult& r, const char* what) {
    EXPECT_TRUE(same(ref.fx, r.fx)) << what;
    EXPECT_TRUE(same(ref.fy, r.fy)) << what;
    EXPECT_TRUE(same(ref.damage, r.damage)) << what;
    EXPECT_EQ(ref.intact, r.intact) << what;
    EXPECT_EQ(ref.counts.by_class_shell, r.counts.by_class_shell) << what;
  };
  check(onePass<KernelPrecision::Fast, GridStencilLayout>(p, 2), "stencil x2");
  check(onePass<KernelPrecision::Fast, GridStencilLayout>(p, 3), "stencil x3");
  check(onePass<KernelPrecision::Fast, HorizonMaskLayout>(p, 1), "mask x1");
  check(onePass<KernelPrecision::Fast, HorizonMaskLayout>(p, 2), "mask x2");
  check(onePass<KernelPrecision::Fast, CsrLayout>(p, 1), "csr x1");
  check(onePass<KernelPrecision::Fast, CsrLayout>(p, 2), "csr x2");
}

TEST(FastMode, OnePassAccuracyAgainstExact) {
  const Pulled p = makePulled(47);
  const PassResult exact = onePass<KernelPrecision::Exact, GridStencilLayout>(p, 1);
  const PassResult fast = onePass<KernelPrecision::Fast, GridStencilLayout>(p, 1);
  double fmax = 0.0, err = 0.0;
  for (std::size_t i = 0; i < exact.fx.size(); ++i) fmax = std::max(fmax, std::hypot(exact.fx[i], exact.fy[i]));
  for (std::size_t i = 0; i < exact.fx.size(); ++i)
    err = std::max(err, std::hypot(fast.fx[i] - exact.fx[i], fast.fy[i] - exact.fy[i]) / fmax);
  std::size_t diff = 0, broken = 0;
  for (std::size_t b = 0; b < exact.intact.size(); ++b) diff += exact.intact[b] != fast.intact[b];
  broken = static_cast<std::size_t>(exact.counts.total());
  std::printf("fast vs exact, one pass: max |dF| / max |F| = %.3g; broken-bond set difference %zu of %zu broken\n",
              err, diff, broken);
  EXPECT_GT(broken, 100u);
  EXPECT_LT(err, 1e-11);
  EXPECT_LE(diff, broken / 1000 + 1);
}

// 300 steps of a grip pull with breaking (tests/test_equivalence.cpp's loading),
// in each precision: how far apart do the broken-bond sets drift?
template <KernelPrecision P>
std::vector<std::uint8_t> pullRun(std::int64_t& broken_total, double& max_uy) {
  auto s = testing::makeTestSample({.nx = 64, .ny = 48, .dx = 0.05, .m = 3.0, .disks = 9, .notch_fraction = 0.3,
                                    .grips = true, .holes = 5, .seed = 2024});
  BondPhysics physics(testing::testMaterials(0.5, 2.0), s.sd.dx, s.horizon.horizon());
  GridStencilLayout layout(LayoutInputs{s.sd, s.horizon, s.nodes, s.notch});
  BondState state = makeInitialBondState(layout, s.nodes, s.notch);
  const double s0 = physics.constants(BondClass::Matrix).s0, height = s.sd.ny * s.sd.dx;
  double strain = 0.8 * s0;
  auto impose = [&] {
    for (int ly = 0; ly < s.sd.ny; ++ly)
      for (int lx = 0; lx < s.sd.nx; ++lx) {
        const std::size_t i = s.sd.index(lx, ly);
        if (s.nodes.constraint[i] == kFree) continue;
        s.nodes.ux[i] = 0.0;
        s.nodes.uy[i] = (s.nodes.constraint[i] == kGripTop ? 0.5 : -0.5) * strain * height;
      }
  };
  for (int ly = 0; ly < s.sd.ny; ++ly)
    for (int lx = 0; lx < s.sd.nx; ++lx) s.nodes.uy[s.sd.index(lx, ly)] = strain * (s.sd.positionY(ly) - 0.5 * height);
  impose();
  const NodeBox owned = NodeBox::owned(s.sd);
  broken_total = computeForcesAndDamage<P>(layout, physics, s.nodes, state, owned).total();
  const VerletParameters vp{0.7 * criticalTimeStep(layout, physics, s.nodes, state), 0.0};
  const VerletParameters p{vp.dt, 0.02 / vp.dt};
  for (int n = 0; n < 300; ++n) {
    strain += 2e-3 * s0;
    impose();
    verletFirstHalf(s.nodes, physics, s.sd, owned, p);
    broken_total += computeForcesAndDamage<P>(layout, physics, s.nodes, state, owned).total();
    verletSecondHalf(s.nodes, physics, s.sd, owned, p);
  }
  std::vector<std::uint8_t> intact;
  max_uy = 0.0;
  for (int ly = 0; ly < s.sd.ny; ++ly)
    for (int lx = 0; lx < s.sd.nx; ++lx) {
      max_uy = std::max(max_uy, std::fabs(s.nodes.uy[s.sd.index(lx, ly)]));
      for (int f = 0; f < s.horizon.forwardCount(); ++f) {
        const std::size_t slot = layout.slotOf(s.sd.index(lx, ly), f);
        intact.push_back(slot != kNoSlot && state.intact(slot));
      }
    }
  return intact;
}

TEST(FastMode, PullRunBrokenSetAgainstExact) {
  std::int64_t be = 0, bf = 0;
  double ue = 0, uf = 0;
  const auto exact = pullRun<KernelPrecision::Exact>(be, ue);
  const auto fast = pullRun<KernelPrecision::Fast>(bf, uf);
  std::size_t diff = 0;
  for (std::size_t b = 0; b < exact.size(); ++b) diff += exact[b] != fast[b];
  std::printf("fast vs exact, 300-step pull: broken %lld (exact) vs %lld (fast), set difference %zu\n",
              static_cast<long long>(be), static_cast<long long>(bf), diff);
  EXPECT_GT(be, 100);
  EXPECT_LE(diff, static_cast<std::size_t>(be) / 100 + 1);
}

#ifdef PERIGRAIN_BIN
// ---- through the driver: solver.precision = "fast" in `perigrain run`
namespace fs = std::filesystem;

// A 3 x 3 D cut of the default scene (36 x 36 nodes) at solver.accuracy = "fast",
// run to full failure: ~1 s per run on one core.
const std::vector<std::string> kDriverScene = {"--set", "sample.width=3",          "--set", "sample.height=3",
                                               "--set", "sample.nodes_per_diameter=12", "--set", "solver.accuracy=fast",
                                               "--set", "output.snapshots=0"};

using perigrain_test::readFile;
using perigrain_test::summaryValue;

struct DriverRun {
  int exit_code = -1;
  std::string history, summary, log;
  double number(const std::string& key) const { return std::stod(summaryValue(summary, key)); }
};

DriverRun driverRun(const fs::path& base, const std::string& precision, const std::string& layout, int threads) {
  const std::string name = precision + "_" + layout + "_t" + std::to_string(threads);
  std::vector<std::string> args = {"run"};
  args.insert(args.end(), kDriverScene.begin(), kDriverScene.end());
  args.insert(args.end(), {"--set", "solver.precision=" + precision, "--layout", layout, "--quiet", "--out", name});
  const perigrain_test::ProcResult p =
      perigrain_test::runPerigrain(args, base, base / "capture", {{"OMP_NUM_THREADS", std::to_string(threads)}});
  DriverRun r;
  r.exit_code = p.exit_code;
  r.history = readFile(base / name / "history.csv");
  r.summary = readFile(base / name / "summary.json");
  r.log = p.describe();
  return r;
}

class FastModeDriver : public ::testing::Test {
 protected:
  void SetUp() override {
    base_ = fs::temp_directory_path() /
            ("perigrain_fast_mode_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) +
             "_" + std::to_string(::getpid()));
    fs::remove_all(base_);
    fs::create_directories(base_);
  }
  void TearDown() override { fs::remove_all(base_); }
  fs::path base_;
};

TEST_F(FastModeDriver, FullFailureBitwiseAcrossLayoutsAndThreads) {
  const DriverRun ref = driverRun(base_, "fast", "stencil", 1);
  ASSERT_EQ(ref.exit_code, 0) << ref.log;
  EXPECT_EQ(summaryValue(ref.summary, "precision"), "\"fast\"");
  EXPECT_EQ(summaryValue(ref.summary, "full_failure"), "true");
  EXPECT_GT(ref.number("broken_bonds_total"), 500);
  EXPECT_GT(ref.history.size(), 1000u);
  const std::vector<std::pair<std::string, int>> others = {
      {"stencil", 2}, {"mask", 1}, {"mask", 2}, {"csr", 1}, {"csr", 2}};
  for (const auto& [layout, threads] : others) {
    const DriverRun r = driverRun(base_, "fast", layout, threads);
    const std::string what = layout + " x" + std::to_string(threads);
    ASSERT_EQ(r.exit_code, 0) << what << "\n" << r.log;
    EXPECT_EQ(summaryValue(r.summary, "precision"), "\"fast\"") << what;
    EXPECT_EQ(r.history, ref.history) << "history.csv differs: " << what;
    EXPECT_EQ(summaryValue(r.summary, "state_checksum"), summaryValue(ref.summary, "state_checksum")) << what;
  }
}

// Fast against exact mode on the same full failure. Measured on this scene with
// sample.grains.seed = 1..7 (docs/performance.md, "Fast mode"): the same steps and
// broken-bond counts, d identical, peak stress within 9.8e-12 relative (on the
// 8 x 8 D default scene and at 24 nodes/D: 3.0e-12 and 4.1e-12, the damage field
// identical at every snapshot). The tolerances leave room without hiding a real
// change: 1e-9 on the peak (100x the largest measured), 2e-3 on d (a few bonds breaking differently: one bond moves
// d by at most 2/N_tot ~ 7e-4 here).
TEST_F(FastModeDriver, FullFailureAgainstExactMode) {
  const DriverRun exact = driverRun(base_, "exact", "stencil", 2);
  const DriverRun fast = driverRun(base_, "fast", "stencil", 2);
  ASSERT_EQ(exact.exit_code, 0) << exact.log;
  ASSERT_EQ(fast.exit_code, 0) << fast.log;
  EXPECT_EQ(summaryValue(exact.summary, "precision"), "\"exact\"");
  EXPECT_EQ(summaryValue(fast.summary, "precision"), "\"fast\"");
  // The Fast path ran: fast arithmetic is deterministic but not bitwise exact
  // arithmetic, so over a full run its state differs in the last bits. Equal
  // checksums would mean solver.precision reached no force pass.
  EXPECT_NE(summaryValue(fast.summary, "state_checksum"), summaryValue(exact.summary, "state_checksum"));
  const double pe = exact.number("peak_stress_over_sigma_m"), pf = fast.number("peak_stress_over_sigma_m");
  const double de = exact.number("grain_damage_d"), df = fast.number("grain_damage_d");
  std::printf("driver, fast vs exact: peak %.17g vs %.17g (rel %.3g), d %.6f vs %.6f, steps %s vs %s, "
              "broken %s vs %s\n",
              pf, pe, pf / pe - 1, df, de, summaryValue(fast.summary, "steps").c_str(),
              summaryValue(exact.summary, "steps").c_str(), summaryValue(fast.summary, "broken_bonds_total").c_str(),
              summaryValue(exact.summary, "broken_bonds_total").c_str());
  EXPECT_EQ(summaryValue(fast.summary, "full_failure"), "true");
  EXPECT_LE(std::abs(pf / pe - 1), 1e-9);
  EXPECT_LE(std::abs(df - de), 2e-3);
}
#endif  // PERIGRAIN_BIN

}  // namespace
}  // namespace perigrain
