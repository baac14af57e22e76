// The opt-in fast mode (kernel/fast_bond_physics.hpp, bondResponse<Fast>,
// computeForcesAndDamage<KernelPrecision::Fast>):
//  - one bond against a closed form computed in long double: the error of s and
//    fm stays at rounding level, amplified by 1/s only;
//  - deterministic like exact mode: bitwise identical across the three layouts
//    and 1, 2, 3 threads, with breaking on a heterogeneous sample;
//  - its accuracy against exact mode on that sample: largest relative force
//    error of one pass, and, over a 300-step pull with breaking, the broken-bond
//    set difference (printed; docs/performance.md quotes them).
#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <cstdio>
#include <cstring>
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

}  // namespace
}  // namespace perigrain
