// layouts/layout_registry.hpp: every registered name maps to its layout type
// (withLayout, makeLayout, the variant), an unknown name is refused with the
// list of names, and every registered layout — whatever is registered, so a new
// layout is covered by being registered — gives bit for bit the forces, n(x),
// break counts and state_checksum of the first one over a pull with breaking,
// on 1 and 2 threads.
#include <gtest/gtest.h>
#include <omp.h>

#include <cstring>
#include <set>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <variant>
#include <vector>

#include "kernel/checksum.hpp"
#include "kernel/force_kernel.hpp"
#include "kernel/time_step.hpp"
#include "layouts/layout_registry.hpp"
#include "tests/sample_builder.hpp"

namespace perigrain {
namespace {

testing::TestSample registrySample() {
  return testing::makeTestSample({.nx = 48, .ny = 36, .dx = 0.05, .m = 3.0, .disks = 6, .notch_fraction = 0.3,
                                  .grips = true, .holes = 4, .seed = 4242});
}

TEST(LayoutRegistry, EveryNameMapsToItsLayout) {
  const auto s = registrySample();
  const LayoutInputs in{s.sd, s.horizon, s.nodes, s.notch};
  std::size_t index = 0;
  std::set<std::string_view> seen;
  RegisteredLayouts::forEach([&](auto tag) {
    using L = typename decltype(tag)::type;
    ASSERT_LT(index, layoutNames().size());
    EXPECT_EQ(layoutNames()[index], L::kName);
    EXPECT_TRUE(isLayoutName(L::kName));
    EXPECT_TRUE(seen.insert(L::kName).second) << "name registered twice: " << L::kName;
    const bool same_type = withLayout(L::kName, [](auto t) { return std::is_same_v<typename decltype(t)::type, L>; });
    EXPECT_TRUE(same_type) << L::kName;
    const AnyLayout any = makeLayout(L::kName, in);
    EXPECT_EQ(any.index(), index) << L::kName;
    ASSERT_TRUE(std::holds_alternative<L>(any)) << L::kName;
    EXPECT_EQ(std::visit([](const auto& l) { return std::string_view(l.kName); }, any), L::kName);
    EXPECT_EQ(std::get<L>(any).subdomain().nx, s.sd.nx);
    ++index;
  });
  EXPECT_EQ(index, layoutNames().size());
  // The scene key table's choices and the messages' list name the same layouts.
  std::string choices, list;
  for (std::string_view name : layoutNames()) {
    choices += (choices.empty() ? "" : "|") + std::string(name);
    list += (list.empty() ? "" : ", ") + std::string(name);
  }
  EXPECT_EQ(kLayoutChoices, choices);
  EXPECT_EQ(layoutNameList(), list);
}

TEST(LayoutRegistry, UnknownNameIsRefusedWithTheNames) {
  const auto s = registrySample();
  const LayoutInputs in{s.sd, s.horizon, s.nodes, s.notch};
  EXPECT_FALSE(isLayoutName("foo"));
  EXPECT_FALSE(isLayoutName(""));
  try {
    (void)makeLayout("foo", in);
    FAIL() << "makeLayout accepted 'foo'";
  } catch (const std::invalid_argument& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("'foo'"), std::string::npos) << what;
    for (std::string_view name : layoutNames()) EXPECT_NE(what.find(name), std::string::npos) << what;
  }
  EXPECT_THROW(withLayout("Stencil", [](auto) { return 0; }), std::invalid_argument);
}

struct PullResult {
  std::vector<double> fx, fy;
  std::vector<std::uint16_t> damage;
  BreakCounts broken;
  std::uint64_t checksum = 0;
};

// The grips pulled apart from near the matrix's critical stretch (the scenario
// of test_equivalence), the layout chosen by name.
PullResult pull(std::string_view name, int threads, int steps) {
  omp_set_num_threads(threads);
  auto s = registrySample();
  const BondPhysics physics(testing::testMaterials(0.5, 2.0), s.sd.dx, s.horizon.horizon());
  const AnyLayout any = makeLayout(name, LayoutInputs{s.sd, s.horizon, s.nodes, s.notch});
  PullResult r = std::visit(
      [&](const auto& layout) {
        PullResult out;
        BondState state = makeInitialBondState(layout, s.nodes, s.notch);
        const double s0 = physics.constants(BondClass::Matrix).s0, height = s.sd.ny * s.sd.dx;
        double strain = 0.8 * s0;
        auto impose = [&] {
          for (std::size_t i = 0; i < s.nodes.size(); ++i)
            if (s.nodes.constraint[i] != kFree)
              s.nodes.uy[i] = (s.nodes.constraint[i] == kGripTop ? 0.5 : -0.5) * strain * height;
        };
        for (int ly = 0; ly < s.sd.ny; ++ly)
          for (int lx = 0; lx < s.sd.nx; ++lx)
            s.nodes.uy[s.sd.index(lx, ly)] = strain * (s.sd.positionY(ly) - 0.5 * height);
        impose();
        out.broken += computeForcesAndDamage(layout, physics, s.nodes, state, NodeBox::owned(s.sd));
        const double dt = 0.7 * criticalTimeStep(layout, physics, s.nodes, state);
        for (int n = 0; n < steps; ++n) {
          strain += 2e-3 * s0;
          impose();
          out.broken += advanceOneStep(layout, physics, s.nodes, state, {dt, 0.02 / dt});
        }
        out.checksum = stateChecksum(layout, s.nodes, state);
        return out;
      },
      any);
  omp_set_num_threads(1);
  r.fx = s.nodes.fx;
  r.fy = s.nodes.fy;
  r.damage = s.nodes.damage;
  return r;
}

template <class T>
bool bitwiseEqual(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0;
}

TEST(LayoutRegistry, AllRegisteredLayoutsGiveIdenticalForces) {
  constexpr int kSteps = 120;
  const PullResult ref = pull(layoutNames().front(), 1, kSteps);
  EXPECT_GT(ref.broken.ofClass(BondClass::Matrix), 0);
  EXPECT_GT(ref.broken.ofClass(BondClass::Interface), 0);
  for (std::string_view name : layoutNames())
    for (int threads : {1, 2}) {
      const PullResult r = pull(name, threads, kSteps);
      const std::string what = std::string(name) + " x" + std::to_string(threads);
      EXPECT_TRUE(bitwiseEqual(ref.fx, r.fx)) << what << ": fx differs";
      EXPECT_TRUE(bitwiseEqual(ref.fy, r.fy)) << what << ": fy differs";
      EXPECT_TRUE(bitwiseEqual(ref.damage, r.damage)) << what << ": n(x) differs";
      EXPECT_EQ(ref.broken.by_class_shell, r.broken.by_class_shell) << what << ": break counts differ";
      EXPECT_EQ(ref.checksum, r.checksum) << what << ": state_checksum differs";
    }
}

}  // namespace
}  // namespace perigrain
