// The event-driven quasi-static solver (harness/solvers/event/event_solver.hpp): the linear
// bond operator against finite differences of the kernel forces and against the
// assembled matrix, CG residuals, the static modulus of a homogeneous plate
// against the exact lattice sum, a closed-form break sequence, bitwise
// independence of layouts and threads, and the driver end to end.
#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <variant>
#include <vector>

#include "harness/solvers/event/event_memory.hpp"
#include "harness/solvers/event/event_solver.hpp"
#include "harness/sample/sample.hpp"
#include "harness/scene/scene.hpp"
#include "kernel/checksum.hpp"
#include "kernel/linear_bond_operator.hpp"
#include "kernel/lattice.hpp"
#include "layouts/csr_layout.hpp"
#include "layouts/grid_stencil_layout.hpp"
#include "layouts/horizon_mask_layout.hpp"
#include "tests/sample_builder.hpp"
#include "tests/support/run_process.hpp"

namespace perigrain {
namespace {

class NullObserver final : public RunObserver {};

// A real (small) sample from the default scene with overrides.
struct Built {
  Scene scene;
  Sample sample;
  DerivedConstants dc;
  BondPhysics physics;
  explicit Built(const std::vector<std::string>& sets)
      : scene(defaultScene(sets)), sample(buildSample(scene)), dc(deriveConstants(scene, sample)),
        physics(sample.materials, dc.dx, dc.horizon) {}
};

const std::vector<std::string> kSmall = {"sample.width=3", "sample.height=3", "sample.nodes_per_diameter=8",
                                         "sample.notch_length=0.6"};

#ifndef PERIGRAIN_EVENT_COMPARE
// The tangent operator is the derivative of the kernel forces at u = 0:
// F_kernel(eps·u)/eps -> F_lin(u), with an O(eps) remainder (second order in strain).
TEST(LinearBondOperator, MatchesFiniteDifferenceOfKernelForces) {
  testing::TestSampleOptions o{.nx = 24, .ny = 20, .dx = 0.1, .m = 3.0, .disks = 3, .notch_fraction = 0.3};
  auto s = testing::makeTestSample(o);
  const BondPhysics physics(testing::testMaterials(0.5, 3.0), o.dx, o.m * o.dx);
  GridStencilLayout layout(LayoutInputs{s.sd, s.horizon, s.nodes, s.notch});
  BondState state = makeInitialBondState(layout, s.nodes, s.notch);
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<double> ux(s.sd.paddedSize(), 0.0), uy(ux), fx(ux), fy(ux);
  for (int ly = 0; ly < s.sd.ny; ++ly)
    for (int lx = 0; lx < s.sd.nx; ++lx) {
      ux[s.sd.index(lx, ly)] = o.dx * u(rng);
      uy[s.sd.index(lx, ly)] = o.dx * u(rng);
    }
  linearBondForces(layout, physics, s.nodes, state, ux.data(), uy.data(), fx.data(), fy.data(), NodeBox::owned(s.sd));
  double fmax = 0;
  for (double v : fx) fmax = std::max(fmax, std::abs(v));
  double err_prev = 0;
  for (double eps : {1e-4, 1e-5}) {
    NodeFields n = s.nodes;
    for (std::size_t i = 0; i < n.size(); ++i) {
      n.ux[i] = eps * ux[i];
      n.uy[i] = eps * uy[i];
    }
    BondState st = state;
    computeForcesAndDamage(layout, physics, n, st, NodeBox::owned(s.sd));
    double err = 0;
    for (int ly = 0; ly < s.sd.ny; ++ly)
      for (int lx = 0; lx < s.sd.nx; ++lx) {
        const std::size_t i = s.sd.index(lx, ly);
        err = std::max({err, std::abs(n.fx[i] / eps - fx[i]), std::abs(n.fy[i] / eps - fy[i])});
      }
    EXPECT_LT(err, 20 * eps * fmax) << "eps = " << eps;  // first-order remainder
    if (err_prev > 0) {
      EXPECT_LT(err, 0.2 * err_prev);  // and it shrinks with eps
    }
    err_prev = err;
  }
}

// Matrix-free (layout traversal) and assembled (Eigen) operators agree.
TEST(LinearBondOperator, MatrixFreeMatchesAssembled) {
  Built b(kSmall);
  GridStencilLayout layout(LayoutInputs{b.sample.sd, b.sample.horizon, b.sample.nodes, b.sample.notch});
  BondState state = makeInitialBondState(layout, b.sample.nodes, b.sample.notch);
  NullObserver obs;
  NodeFields nodes = b.sample.nodes;
  EventSolver solver(layout, b.physics, b.scene, b.sample, b.dc, nodes, state, obs);
  const int n = solver.dofCount();
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<double> x(n), y1(n), y2(n);
  for (double& v : x) v = u(rng);
  solver.applyAssembled(x.data(), y1.data());
  solver.applyMatrixFree(x.data(), y2.data());
  const double delta = solver.system().regularization();
  double scale = 0, err = 0;
  for (int i = 0; i < n; ++i) {
    scale = std::max(scale, std::abs(y1[i]));
    err = std::max(err, std::abs(y1[i] - (y2[i] + delta * x[i])));
  }
  EXPECT_LT(err, 1e-12 * scale);
  EXPECT_GT(scale, 0);
}

// CG reaches the asked tolerance on the true residual, for every preconditioner
// and both operators, also after breaks.
TEST(EventSolver, ConjugateGradientResidualBelowTolerance) {
  for (const char* pc : {"cholesky", "ic", "jacobi"})
    for (const char* op : {"assembled", "matrix_free"}) {
      Built b({"sample.width=3", "sample.height=3", "sample.nodes_per_diameter=8", "sample.notch_length=0.6",
               std::string("solver.event_preconditioner=") + pc, std::string("solver.event_operator=") + op,
               "solver.max_steps=15"});
      GridStencilLayout layout(LayoutInputs{b.sample.sd, b.sample.horizon, b.sample.nodes, b.sample.notch});
      BondState state = makeInitialBondState(layout, b.sample.nodes, b.sample.notch);
      NullObserver obs;
      NodeFields nodes = b.sample.nodes;
      EventSolver solver(layout, b.physics, b.scene, b.sample, b.dc, nodes, state, obs);
      solver.run();  // 15 events
      ASSERT_EQ(solver.events().size(), 15u);
      for (const EventRecord& e : solver.events()) EXPECT_LE(e.residual, b.scene.solver.cg_tolerance) << pc << op;
      // Independent check of the last solve: ||K u - f|| / ||f|| with the matrix-free operator.
      solver.solveAndProbe();
      const int n = solver.dofCount();
      std::vector<double> x(n), ku(n), f(n);
      // Rebuild x and f from the padded unit solution: f = F(u_p), K u_f = -F(u_f, 0 on grips).
      // Equivalent: the linear force of the full unit field vanishes at every free dof.
      const auto& sd = b.sample.sd;
      std::vector<double> fx(sd.paddedSize()), fy(sd.paddedSize()), fpx(fx), fpy(fy), upx(fx), upy(fy);
      linearBondForces(layout, b.physics, nodes, state, solver.unitUx().data(), solver.unitUy().data(), fx.data(),
                       fy.data(), NodeBox::owned(sd));
      for (int ly = 0; ly < sd.ny; ++ly)
        for (int lx = 0; lx < sd.nx; ++lx) {
          const std::size_t i = sd.index(lx, ly);
          if (nodes.constraint[i] != kFree) upy[i] = solver.unitUy()[i];
        }
      linearBondForces(layout, b.physics, nodes, state, upx.data(), upy.data(), fpx.data(), fpy.data(),
                       NodeBox::owned(sd));
      double r2 = 0, f2 = 0;
      for (int ly = 0; ly < sd.ny; ++ly)
        for (int lx = 0; lx < sd.nx; ++lx) {
          const std::size_t i = sd.index(lx, ly);
          if (nodes.phase[i] == kPhaseVoid) continue;
          r2 += fx[i] * fx[i];
          f2 += fpx[i] * fpx[i];
          if (nodes.constraint[i] == kFree) {
            r2 += fy[i] * fy[i];
            f2 += fpy[i] * fpy[i];
          }
        }
      // The regularisation delta·u is part of the solved system, not of the physics: allow for it.
      EXPECT_LT(std::sqrt(r2 / f2), 1e-6) << pc << " " << op;
    }
}

// Homogeneous plate: in the centre, away from the free edges and the grips, the
// static response is uniaxial stress with the lattice's own constants: the
// traction across a horizontal cut over the strain is E_axial (lattice sum) and
// the lateral contraction is C1122/C1111.
TEST(EventSolver, HomogeneousPlateModulusMatchesLatticeSum) {
  Built b({"sample.width=6", "sample.height=6", "sample.nodes_per_diameter=10", "sample.notch_length=0",
           "sample.grains.phi=0.01"});
  // Make every node matrix.
  Sample& s = b.sample;
  for (auto& p : s.nodes.phase)
    if (p == kPhaseGrain) p = kPhaseMatrix;
  for (auto& g : s.nodes.grain) g = -1;
  GridStencilLayout layout(LayoutInputs{s.sd, s.horizon, s.nodes, s.notch});
  BondState state = makeInitialBondState(layout, s.nodes, s.notch);
  NullObserver obs;
  NodeFields nodes = s.nodes;
  EventSolver solver(layout, b.physics, b.scene, s, b.dc, nodes, state, obs);
  solver.solveAndProbe();
  const auto& sd = s.sd;
  const auto& h = s.horizon;
  const auto& ux = solver.unitUx();
  const auto& uy = solver.unitUy();
  const int r = sd.ny / 2, c0 = sd.nx / 3, c1 = 2 * sd.nx / 3, dr = 6;
  double eyy = 0, exx = 0;
  for (int lx = c0; lx < c1; ++lx)
    eyy += (uy[sd.index(lx, r + dr)] - uy[sd.index(lx, r - dr)]) / (2 * dr * sd.dx);
  eyy /= (c1 - c0);
  for (int ly = r - 2; ly <= r + 2; ++ly)
    exx += (ux[sd.index(c1, ly)] - ux[sd.index(c0, ly)]) / ((c1 - c0) * sd.dx);
  exx /= 5;
  // Traction across the cut between rows r-1 and r, over columns [c0, c1).
  const double kb = b.physics.constants(BondClass::Matrix).k;
  double fy_cut = 0;
  for (int ly = r - h.ghostWidth(); ly < r; ++ly)
    for (int lx = c0 - h.ghostWidth(); lx < c1 + h.ghostWidth(); ++lx)
      for (int k = h.forwardCount(); k < h.size(); ++k) {
        const Offset& o = h.offset(k);
        if (ly + o.oy < r) continue;  // does not cross the cut
        // Count the bond for the part of the cut [c0, c1) it crosses: crossing x at the cut line.
        const double t = (r - 0.5 - ly) / static_cast<double>(o.oy);
        const double xc = lx + t * o.ox;
        if (xc < c0 - 0.5 || xc >= c1 - 0.5) continue;
        const std::size_t i = sd.index(lx, ly), j = sd.index(lx + o.ox, ly + o.oy);
        const double sl = linearStretch(h.xiX(k), h.xiY(k), ux[j] - ux[i], uy[j] - uy[i], h.invLength(k));
        fy_cut += linearForceOverLength(kb, sl, h.invLength(k)) * h.xiY(k);
      }
  const double sigma = fy_cut / ((c1 - c0) * sd.dx);
  const LatticeModuli L = latticeModuli(h, b.physics.constants(BondClass::Matrix).c);
  std::printf("plate: E_static = %.6f, lattice E_axial = %.6f (%.3f%%); nu = %.5f, lattice %.5f\n", sigma / eyy,
              L.youngAxial(), 100 * (sigma / eyy / L.youngAxial() - 1), -exx / eyy, L.poissonAxial());
  EXPECT_NEAR(sigma / eyy, L.youngAxial(), 0.01 * L.youngAxial());
  EXPECT_NEAR(-exx / eyy, L.poissonAxial(), 0.01 * L.poissonAxial());
}

// Two independent chains (m = 1, a void column between them) pulled by the
// grips. Springs in series carry one force N = k_b·s_b; a chain fails when N
// reaches min_b k_b·s0_b. Chain B holds one grain-grain bond (k = 2 k_m,
// s0 = s0_m/4, i.e. k·s0 = k_m·s0_m/2) between two interface bonds: it breaks
// first, exactly at that bond; then chain A (all matrix) at its own load; then
// the grips are disconnected.
TEST(EventSolver, ClosedFormBreakSequenceOfTwoChains) {
  const double dx = 0.1, m = 1.0;
  const int nx = 3, ny = 12;
  Built base(kSmall);  // a Sample to overwrite (Sample has no default constructor)
  Sample& s = base.sample;
  s.notch = Notch{};
  s.horizon = HorizonStencil(m, dx);
  s.sd = Subdomain::whole(nx, ny, s.horizon.ghostWidth(), dx);
  s.nodes = NodeFields(s.sd.paddedSize());
  s.grip_rows = 1;
  s.width = nx * dx;
  s.height = ny * dx;
  for (int ly = 0; ly < ny; ++ly)
    for (int lx = 0; lx < nx; ++lx) {
      const std::size_t i = s.sd.index(lx, ly);
      if (lx == 1) continue;  // void column
      s.nodes.phase[i] = kPhaseMatrix;
      if (lx == 2 && (ly == 4 || ly == 5)) {
        s.nodes.phase[i] = kPhaseGrain;
        s.nodes.grain[i] = 0;
      }
      if (ly == 0) s.nodes.constraint[i] = kGripBottom;
      if (ly == ny - 1) s.nodes.constraint[i] = kGripTop;
    }
  s.materials = testing::testMaterials(0.5, 2.0);
  const BondPhysics physics(s.materials, dx, m * dx);
  Scene scene = defaultScene({"solver.method=event"});
  DerivedConstants dc;
  dc.strain_m = 1e-3;
  dc.sigma_m = 1.0;
  GridStencilLayout layout(LayoutInputs{s.sd, s.horizon, s.nodes, s.notch});
  BondState state = makeInitialBondState(layout, s.nodes, s.notch);
  NullObserver obs;
  NodeFields& nodes = s.nodes;
  EventSolver solver(layout, physics, scene, s, dc, nodes, state, obs);
  const RunOutcome out = solver.run();
  const auto km = physics.constants(BondClass::Matrix), kg = physics.constants(BondClass::Grain),
             ki = physics.constants(BondClass::Interface);
  ASSERT_NEAR(kg.k * kg.s0, 0.5 * km.k * km.s0, 1e-12 * km.k * km.s0);
  ASSERT_LT(kg.k * kg.s0, ki.k * ki.s0);
  const double delta = dc.strain_m * (ny - 1) * dx;  // grip separation at lambda = 1
  const int springs = ny - 1;
  const double n1a = delta / (springs * dx / km.k);
  const double n1b = delta / ((springs - 3) * dx / km.k + 2 * dx / ki.k + dx / kg.k);
  const double lambda_b = kg.k * kg.s0 / n1b, lambda_a = km.k * km.s0 / n1a;
  ASSERT_EQ(solver.events().size(), 2u);
  const EventRecord& e1 = solver.events()[0];
  const EventRecord& e2 = solver.events()[1];
  EXPECT_NEAR(e1.lambda, lambda_b, 1e-8 * lambda_b);
  EXPECT_EQ(e1.owner, static_cast<std::uint64_t>(4 * nx + 2));  // the grain-grain bond, owned by row 4
  EXPECT_EQ(s.horizon.offset(e1.k).oy, 1);
  EXPECT_NEAR(e1.stress, lambda_b * (n1a + n1b) / s.width, 1e-8 * e1.stress);
  EXPECT_NEAR(e2.lambda, lambda_a, 1e-8 * lambda_a);
  EXPECT_EQ(e2.owner % nx, 0u);  // a bond of chain A
  EXPECT_NEAR(e2.stress, lambda_a * n1a / s.width, 1e-8 * e2.stress);
  EXPECT_FALSE(e2.avalanche);  // lambda_a > lambda_b: the load had to rise
  EXPECT_TRUE(out.full_failure);
  EXPECT_NE(out.stop_reason.find("disconnected"), std::string::npos);
  EXPECT_NEAR(out.peak_stress, std::max(e1.stress, e2.stress), 1e-15);
}

// Same physics, same bits: layouts and thread counts.
TEST(EventSolver, LayoutsAndThreadsBitwiseIdentical) {
  Built b({"sample.width=3", "sample.height=3", "sample.nodes_per_diameter=8", "sample.notch_length=0.6",
           "solver.max_steps=40"});
  struct Result {
    std::vector<EventRecord> events;
    std::uint64_t checksum;
  };
  auto runWith = [&](auto layout_tag, int threads, const char* op) {
    using L = decltype(layout_tag);
    Scene scene = b.scene;
    scene.solver.event_operator = op;
    const Sample& s = b.sample;
    const L layout(LayoutInputs{s.sd, s.horizon, s.nodes, s.notch});
    BondState state = makeInitialBondState(layout, s.nodes, s.notch);
    NodeFields nodes = s.nodes;
    NullObserver obs;
    EventOptions options = eventOptionsOf(scene);
    options.threads = threads;
    EventSolver solver(layout, b.physics, scene, s, b.dc, nodes, state, obs, &options);
    solver.run();
    return Result{solver.events(), stateChecksum(layout, nodes, state)};
  };
  for (const char* op : {"assembled", "matrix_free"}) {
    const Result ref = runWith(GridStencilLayout(LayoutInputs{b.sample.sd, b.sample.horizon, b.sample.nodes, b.sample.notch}), 1, op);
    ASSERT_EQ(ref.events.size(), 40u);
    const Result others[] = {runWith(GridStencilLayout(LayoutInputs{b.sample.sd, b.sample.horizon, b.sample.nodes, b.sample.notch}), 2, op),
                             runWith(GridStencilLayout(LayoutInputs{b.sample.sd, b.sample.horizon, b.sample.nodes, b.sample.notch}), 3, op),
                             runWith(HorizonMaskLayout(LayoutInputs{b.sample.sd, b.sample.horizon, b.sample.nodes, b.sample.notch}), 2, op),
                             runWith(CsrLayout(LayoutInputs{b.sample.sd, b.sample.horizon, b.sample.nodes, b.sample.notch}), 1, op)};
    for (const Result& r : others) {
      EXPECT_EQ(r.checksum, ref.checksum) << op;
      ASSERT_EQ(r.events.size(), ref.events.size());
      for (std::size_t e = 0; e < r.events.size(); ++e) {
        EXPECT_EQ(std::memcmp(&r.events[e].lambda, &ref.events[e].lambda, sizeof(double)), 0) << op << " event " << e;
        EXPECT_EQ(r.events[e].owner, ref.events[e].owner);
        EXPECT_EQ(r.events[e].k, ref.events[e].k);
      }
    }
  }
}

// perigrain run --set solver.method=event on a shrunk default scene: full failure, outputs.
TEST(EventSolver, DriverRunsToFullFailure) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("perigrain_event_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  const std::string cmd = std::string(PERIGRAIN_BIN) +
                          " run --quiet --set solver.method=event --set sample.width=3 --set sample.height=3"
                          " --set sample.nodes_per_diameter=10 --set sample.notch_length=0.6 --out " +
                          dir.string() + " > " + dir.string() + ".log 2>&1";
  const int rc = std::system(cmd.c_str());
  ASSERT_TRUE(WIFEXITED(rc));
  EXPECT_EQ(WEXITSTATUS(rc), 0);
  std::ifstream in(dir / "summary.json");
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string summary = ss.str();
  EXPECT_NE(summary.find("\"full_failure\": true"), std::string::npos) << summary;
  for (const char* f : {"history.csv", "fields.h5", "crack.png", "stress_strain.png", "scene.resolved.toml"})
    EXPECT_TRUE(fs::exists(dir / f)) << f;
  std::ifstream h(dir / "history.csv");
  std::string line;
  int breaks = 0, finals = 0;
  while (std::getline(h, line)) {
    // The event column is the last but one (the residual follows it).
    breaks += line.ends_with(",break,") || line.ends_with(",snapback,");
    finals += line.ends_with(",final,");
  }
  EXPECT_GT(breaks, 10);
  EXPECT_EQ(finals, 1);
  fs::remove_all(dir);
  fs::remove(dir.string() + ".log");
}


// A square lattice of nodes (bonds to the 8 nearest, d = 1), the bottom row
// held (no unknowns), as the event solver hands it to its linear system.
struct Lattice {
  std::unique_ptr<EventLinearSystem> sys;
  std::vector<NodeDofs> dofs;
  std::vector<std::vector<int>> bonds_of_node;
  std::vector<std::pair<int, int>> ends;  // the bond's two nodes
};

Lattice latticeSystem(int side) {
  Lattice lat;
  std::vector<LinearBond> bonds;
  constexpr int kPerNode = 8;
  const int nodes = side * side;
  std::vector<std::int32_t> node_bonds(static_cast<std::size_t>(nodes) * kPerNode, -1);
  lat.bonds_of_node.assign(nodes, {});
  lat.dofs.assign(nodes, {});
  for (int n = side, next = 0; n < nodes; ++n) lat.dofs[n] = {next++, next++};
  const int offsets[4][2] = {{1, 0}, {-1, 1}, {0, 1}, {1, 1}};
  for (int y = 0; y < side; ++y)
    for (int x = 0; x < side; ++x)
      for (int k = 0; k < 4; ++k) {
        const int xj = x + offsets[k][0], yj = y + offsets[k][1];
        if (xj < 0 || xj >= side || yj >= side) continue;
        const int i = y * side + x, j = yj * side + xj;
        LinearBond b;
        const double len = std::hypot(offsets[k][0], offsets[k][1]);
        b.nx = offsets[k][0] / len;
        b.ny = offsets[k][1] / len;
        b.d = 1.0;
        b.bxx = b.nx * b.nx;
        b.bxy = b.nx * b.ny;
        b.byy = b.ny * b.ny;
        b.dof[0] = lat.dofs[i].x;
        b.dof[1] = lat.dofs[i].y;
        b.dof[2] = lat.dofs[j].x;
        b.dof[3] = lat.dofs[j].y;
        b.node_i = i;
        b.node_j = j;
        const int id = static_cast<int>(bonds.size());
        node_bonds[static_cast<std::size_t>(i) * kPerNode + k] = id;
        node_bonds[static_cast<std::size_t>(j) * kPerNode + 4 + k] = id;
        lat.bonds_of_node[i].push_back(id);
        lat.bonds_of_node[j].push_back(id);
        lat.ends.emplace_back(i, j);
        bonds.push_back(b);
      }
  lat.sys = std::make_unique<EventLinearSystem>(std::move(bonds), lat.dofs, std::move(node_bonds), kPerNode,
                                                EventLinearOptions{});
  return lat;
}

// A node losing the bonds that hold it leaves K + delta·I with an eigenvalue of
// order delta: the downdate that leaves it on one bond (a mechanism) and the one
// that detaches it are each followed by a refactorisation, and every solve
// still meets the tolerance; breaks that leave it held in both directions are
// downdates only.
TEST(EventSolver, DetachingNodeTriggersRefactorisation) {
  constexpr int kSide = 9, kCentre = 4 * kSide + 4;
  Lattice lat = latticeSystem(kSide);
  EventLinearSystem& sys = *lat.sys;
  const int n = sys.dofCount();
  std::vector<double> rhs(n, 0.0), x(n, 0.0);
  for (int i = 0; i < n; ++i) rhs[i] = std::sin(0.37 * i);
  ASSERT_TRUE(sys.solve(rhs, x, nullptr).converged);
  ASSERT_EQ(sys.totals().factorizations, 1);
  // The centre's bonds, the ones to its right and upper neighbours last.
  std::vector<int> order = lat.bonds_of_node[kCentre];
  ASSERT_EQ(order.size(), 8u);
  const auto bondTo = [&](int other) {
    return *std::find_if(order.begin(), order.end(),
                         [&](int b) { return lat.ends[b] == std::pair<int, int>(kCentre, other); });
  };
  const int right = bondTo(kCentre + 1), up = bondTo(kCentre + kSide);
  std::erase(order, right);
  std::erase(order, up);
  order.push_back(up);
  order.push_back(right);
  const std::int64_t expected[8] = {0, 0, 0, 0, 0, 0, 1, 2};
  for (std::size_t q = 0; q < order.size(); ++q) {
    sys.breakBond(order[q], 0.0);
    const CgStats st = sys.solve(rhs, x, nullptr);
    EXPECT_TRUE(st.converged) << q;
    EXPECT_LE(st.relative_residual, EventLinearOptions{}.tolerance) << q;
    const auto& t = sys.totals();
    EXPECT_EQ(t.downdates, static_cast<std::int64_t>(q + 1));
    EXPECT_EQ(t.refactor_detached, expected[q]) << "after break " << q;
    EXPECT_EQ(t.factorizations, 1 + expected[q]) << "after break " << q;
  }
  // Held by delta alone, the free node answers its load as x = f / delta.
  const double delta = sys.regularization();
  const int cx = lat.dofs[kCentre].x;
  EXPECT_NEAR(x[cx] * delta, rhs[cx], 1e-6 * std::abs(rhs[cx]));
  EXPECT_EQ(sys.totals().cg_fallbacks, 0);
}

// `perigrain run --check` with the event solver prints its memory estimate, whose
// factor is the one the run then factorises (same nnz(L)).
TEST(EventSolver, CheckPrintsTheFactorTheRunUses) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("perigrain_event_mem_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  const std::vector<std::string> sets = {"--set", "solver.method=event", "--set", "sample.width=3", "--set",
                                         "sample.height=3", "--set", "sample.nodes_per_diameter=10"};
  std::vector<std::string> check = {"run", "--check"};
  check.insert(check.end(), sets.begin(), sets.end());
  const auto c = perigrain_test::runPerigrain(check, dir, dir / "capture");
  ASSERT_EQ(c.exit_code, 0) << c.describe();
  const auto at = c.out.find("event solver     ");
  ASSERT_NE(at, std::string::npos) << c.out;
  EXPECT_NE(c.out.find("MemAvailable", at), std::string::npos) << c.out;
  // The number after `marker` in `text`, as printed.
  const auto nnz = [](const std::string& text, const std::string& marker) {
    const auto p = text.find(marker);
    if (p == std::string::npos) return std::string();
    const auto from = p + marker.size();
    return text.substr(from, text.find_first_of(" (", from) - from);
  };
  std::vector<std::string> run = {"run", "--quiet", "--out", (dir / "out").string(), "--set", "solver.max_steps=5"};
  run.insert(run.end(), sets.begin(), sets.end());
  const auto r = perigrain_test::runPerigrain(run, dir, dir / "capture");
  ASSERT_EQ(r.exit_code, 4) << r.describe();  // stopped by solver.max_steps
  const std::string promised = nnz(c.out, "nnz(L) = "), used = nnz(r.err, "factor nnz(L) ");
  EXPECT_FALSE(promised.empty()) << c.out;
  EXPECT_EQ(promised, used) << c.out << "\n" << r.err;
  fs::remove_all(dir);
}

// A scene whose event-solver estimate exceeds MemAvailable is refused (exit 2,
// the estimate and the available memory named, no output written); this one is
// refused by the grid model, before it is meshed.
TEST(EventSolver, RefusesASceneThatDoesNotFit) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("perigrain_event_big_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  for (bool check : {true, false}) {
    std::vector<std::string> args = {"run", "--set", "solver.method=event", "--set", "sample.width=1000", "--set",
                                     "sample.height=1000", "--out", (dir / "out").string()};
    if (check) args.insert(args.begin() + 1, "--check");
    const auto r = perigrain_test::runPerigrain(args, dir, dir / "capture", {}, 60);
    EXPECT_EQ(r.exit_code, 2) << r.describe();
    EXPECT_NE(r.err.find("solver.method"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("MemAvailable"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("does not fit"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(dir / "out"));
    EXPECT_LT(r.seconds, 30.0) << "refused before meshing";
  }
  fs::remove_all(dir);
}

// The refusal against a given amount of memory: the exact estimate decides.
TEST(EventSolver, MemoryRefusalComparesTheEstimateWithTheAvailableMemory) {
  EventMemoryEstimate e;
  e.factor_nonzeros = 1000;
  e.process_bytes = 0;
  e.factor_bytes = 600 << 20;
  e.matrix_bytes = 300 << 20;
  e.sample_bytes = 100 << 20;
  // Fits with the margin (1.3 × 1000 MiB), not without it.
  EXPECT_NO_THROW(refuseIfEventMemoryExceeds(e, 1300ll << 20, "scene.toml"));
  EXPECT_NO_THROW(refuseIfEventMemoryExceeds(e, -1, "scene.toml"));  // unknown: not refused
  try {
    refuseIfEventMemoryExceeds(e, 1299ll << 20, "scene.toml");
    ADD_FAILURE() << "not refused";
  } catch (const SceneError& err) {
    EXPECT_EQ(err.key, "solver.method");
    EXPECT_NE(err.detail.find("1000.0 MiB ("), std::string::npos) << err.detail;  // the estimate
    EXPECT_NE(err.detail.find("1.27 GiB"), std::string::npos) << err.detail;       // with the margin
    EXPECT_NE(err.detail.find("MemAvailable (/proc/meminfo) is 1.27 GiB"), std::string::npos) << err.detail;
  }
  e.factor_nonzeros = std::int64_t{1} << 31;  // beyond the factor's 32-bit indices
  EXPECT_THROW(refuseIfEventMemoryExceeds(e, std::int64_t{1} << 50, "scene.toml"), SceneError);
}

#endif  // PERIGRAIN_EVENT_COMPARE
}  // namespace
}  // namespace perigrain

#ifdef PERIGRAIN_EVENT_COMPARE
// ---------------------------------------------------------------------------
// Measurements for docs/accuracy.md, section "Event-driven solver vs snap-back"
// (binary test_event_compare, ctest label slow). Prints markdown tables; with
// PERIGRAIN_FIGURES=DIR it also writes the two stress-strain series of each case to
// DIR/event_envelope_<case>.csv (method, strain, stress_over_sigma_m), for a plot.
#include "harness/io/atomic_file.hpp"
#include "harness/io/number_text.hpp"
#include "harness/parallel/mpi_comm.hpp"
#include "harness/solvers/snapback/snapback_solver.hpp"

namespace perigrain {
namespace {

class Recorder final : public RunObserver {
 public:
  std::vector<double> strain, stress;
  void onHistory(const HistoryRow& r) override {
    strain.push_back(r.strain);
    stress.push_back(r.stress);
  }
};

struct CaseResult {
  double peak = 0, strain_at_peak = 0, d = 0, wall = 0;
  std::int64_t broken = 0, steps = 0;
  bool full_failure = false;
  std::vector<char> broken_set;
  Recorder rec;
};

double grainDamage(const Sample& s, const NodeFields& n) {
  std::int64_t g = 0, t = 0;
  for (int ly = 0; ly < s.sd.ny; ++ly)
    for (int lx = 0; lx < s.sd.nx; ++lx) {
      const std::size_t i = s.sd.index(lx, ly);
      t += n.damage[i];
      if (n.phase[i] == kPhaseGrain) g += n.damage[i];
    }
  return t > 0 ? static_cast<double>(g) / t : 0.0;
}

CaseResult runCase(const Built& b, bool event) {
  CaseResult r;
  GridStencilLayout layout(LayoutInputs{b.sample.sd, b.sample.horizon, b.sample.nodes, b.sample.notch});
  const BondState initial = makeInitialBondState(layout, b.sample.nodes, b.sample.notch);
  BondState state = initial;
  NodeFields nodes = b.sample.nodes;
  const auto t0 = std::chrono::steady_clock::now();
  RunOutcome out;
  if (event) {
    EventSolver solver(layout, b.physics, b.scene, b.sample, b.dc, nodes, state, r.rec);
    out = solver.run();
  } else {
    SerialComm comm(b.sample.sd.nx, b.sample.sd.ny, b.sample.sd.ghost, b.sample.sd.dx);
    SnapBackSolver solver(layout, b.physics, b.scene, b.sample, b.dc, nodes, state, r.rec, comm);
    out = solver.run();
  }
  r.wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  r.peak = out.peak_stress;
  r.strain_at_peak = out.strain_at_peak;
  r.full_failure = out.full_failure;
  r.broken = out.broken.total();
  r.steps = out.steps;
  r.d = grainDamage(b.sample, nodes);
  r.broken_set.resize(initial.slotCount());
  for (std::size_t s = 0; s < initial.slotCount(); ++s) r.broken_set[s] = initial.intact(s) && !state.intact(s);
  return r;
}

std::vector<std::string> compareSets(const std::string& phi, const std::string& psi) {
  std::vector<std::string> sets{"sample.grains.phi=" + phi, "materials.psi=" + psi};
  if (const char* small = std::getenv("PERIGRAIN_COMPARE_SMALL"); small && *small == '1') {
    sets.push_back("sample.width=4");
    sets.push_back("sample.height=4");
    sets.push_back("sample.notch_length=0.5");
  }
  return sets;
}

TEST(EventVsSnapback, ComparisonTable) {
  const char* fig = std::getenv("PERIGRAIN_FIGURES");
  std::printf("| phi | psi | peak snap-back | peak event | rel. diff | d snap-back | d event | broken snap-back | "
              "broken event | overlap (Jaccard) | wall snap-back (s) | wall event (s) | events |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  const std::pair<const char*, const char*> cases[] = {{"0.5", "0.25"}, {"0.5", "4"}, {"0.3", "0.25"}, {"0.3", "4"}};
  for (const auto& [phi, psi] : cases) {
    Built b(compareSets(phi, psi));
    const CaseResult sb = runCase(b, false);
    const CaseResult ev = runCase(b, true);
    std::int64_t both = 0, any = 0;
    for (std::size_t s = 0; s < sb.broken_set.size(); ++s) {
      both += sb.broken_set[s] && ev.broken_set[s];
      any += sb.broken_set[s] || ev.broken_set[s];
    }
    const double jaccard = any > 0 ? static_cast<double>(both) / any : 1.0;
    std::printf("| %s | %s | %.4f | %.4f | %+.1f%% | %.3f | %.3f | %lld | %lld | %.3f | %.1f | %.1f | %lld |\n", phi, psi,
                sb.peak, ev.peak, 100 * (ev.peak / sb.peak - 1), sb.d, ev.d, static_cast<long long>(sb.broken),
                static_cast<long long>(ev.broken), jaccard, sb.wall, ev.wall, static_cast<long long>(ev.steps));
    std::fflush(stdout);
    EXPECT_TRUE(sb.full_failure);
    EXPECT_TRUE(ev.full_failure);
    // The two methods trace the same failure: peaks within 25%, most bonds in common.
    EXPECT_NEAR(ev.peak, sb.peak, 0.25 * sb.peak);
    EXPECT_GT(jaccard, 0.3);
    if (fig) {
      // The snap-back run's history rows (explicit, damped), then the event solver's
      // (the exact quasi-static envelope).
      std::string csv = "method,strain,stress_over_sigma_m\n";
      for (const auto& [method, rec] : {std::pair{"snapback", &sb.rec}, std::pair{"event", &ev.rec}})
        for (std::size_t i = 0; i < rec->strain.size(); ++i)
          csv += std::string(method) + "," + g17(rec->strain[i]) + "," + g17(rec->stress[i]) + "\n";
      writeFileAtomic(std::string(fig) + "/event_envelope_phi" + phi + "_psi" + psi + ".csv", csv);
    }
  }
}

// Linear vs nonlinear bond model at the first break, and the regularisation.
TEST(EventVsSnapback, LinearisationAndRegularisation) {
  Built b(compareSets("0.5", "0.25"));
  GridStencilLayout layout(LayoutInputs{b.sample.sd, b.sample.horizon, b.sample.nodes, b.sample.notch});
  double lambda[2] = {0, 0};
  const double deltas[2] = {1e-10, 1e-12};
  for (int v = 0; v < 2; ++v) {
    BondState state = makeInitialBondState(layout, b.sample.nodes, b.sample.notch);
    NodeFields nodes = b.sample.nodes;
    NullObserver obs;
    EventOptions o = eventOptionsOf(b.scene);
    o.linear.regularization = deltas[v];
    EventSolver solver(layout, b.physics, b.scene, b.sample, b.dc, nodes, state, obs, &o);
    const auto [q, sigma1] = solver.solveAndProbe();
    lambda[v] = 1.0 / q;
    if (v == 0) {
      // Nonlinear stretch (the explicit kernel's Eq. 2) of the linear solution at the first break.
      for (std::size_t i = 0; i < nodes.size(); ++i) {
        nodes.ux[i] = lambda[0] * solver.unitUx()[i];
        nodes.uy[i] = lambda[0] * solver.unitUy()[i];
      }
      const double qn = maxStretchRatio(layout, b.physics, nodes, state);
      std::printf("first break: lambda = %.9g, peak-of-ramp stress = %.6f; nonlinear max s/s0 of that field = %.9f "
                  "(%+.3e relative)\n",
                  lambda[0], lambda[0] * sigma1, qn, qn - 1);
      EXPECT_LT(std::abs(qn - 1), 0.01);
    }
  }
  std::printf("regularisation: lambda_1(delta = 1e-10) / lambda_1(delta = 1e-12) - 1 = %.3e\n", lambda[0] / lambda[1] - 1);
  EXPECT_LT(std::abs(lambda[0] / lambda[1] - 1), 1e-6);
}

// CG iterations from a zero start against grid size, per preconditioner, and the
// cost of one operator application, assembled vs matrix-free.
TEST(EventVsSnapback, IterationsVsGridSize) {
  std::printf("| grid | dofs | jacobi its | ic its | cholesky: factor (s) | event after the factor (ms) | apply assembled (ms) | "
              "apply matrix-free (ms) |\n|---|---|---|---|---|---|---|---|\n");
  for (int npd : {4, 8, 16}) {
    int its[2] = {0, 0};
    double factor = 0, lowrank = 0, t_asm = 0, t_mf = 0;
    int dofs = 0;
    for (int p = 0; p < 3; ++p) {
      const char* pc = p == 0 ? "jacobi" : p == 1 ? "ic" : "cholesky";
      Built b({"sample.nodes_per_diameter=" + std::to_string(npd), std::string("solver.event_preconditioner=") + pc,
               "solver.max_steps=30"});
      GridStencilLayout layout(LayoutInputs{b.sample.sd, b.sample.horizon, b.sample.nodes, b.sample.notch});
      BondState state = makeInitialBondState(layout, b.sample.nodes, b.sample.notch);
      NodeFields nodes = b.sample.nodes;
      NullObserver obs;
      EventSolver solver(layout, b.physics, b.scene, b.sample, b.dc, nodes, state, obs);
      dofs = solver.dofCount();
      if (p < 2) {
        solver.solveAndProbe();
        its[p] = solver.lastSolve().iterations;
      } else {
        const auto w0 = std::chrono::steady_clock::now();
        solver.run();  // 30 events
        const double run_wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count();
        const auto& t = solver.linearTotals();
        factor = t.seconds_build / std::max<std::int64_t>(1, t.preconditioner_builds);
        lowrank = 0;
        std::vector<double> x(dofs, 1.0), y(dofs);
        auto time = [&](auto f) {
          const auto t0 = std::chrono::steady_clock::now();
          for (int r = 0; r < 20; ++r) f();
          return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count() / 20;
        };
        t_asm = time([&] { solver.applyAssembled(x.data(), y.data()); });
        t_mf = time([&] { solver.applyMatrixFree(x.data(), y.data()); });
        lowrank = 1000.0 * (run_wall - t.seconds_build) / 30;
      }
    }
    std::printf("| %d x %d | %d | %d | %d | %.2f | %.1f | %.2f | %.2f |\n", 8 * npd, 8 * npd, dofs, its[0], its[1],
                factor, lowrank, t_asm, t_mf);
    std::fflush(stdout);
    EXPECT_GT(its[0], its[1]);
  }
}

}  // namespace
}  // namespace perigrain
#endif
