// Exact quasi-static reference solver, solver.method = "event": static
// equilibrium of the geometrically linear bond model with event-driven bond
// breaking (sequentially linear analysis, as in lattice fracture models).
//
// Model (kernel/linear_bond_operator.hpp): every intact bond has the stiffness
// k·(n⊗n)/|xi| of the reference direction n, so between two breaks the response
// is exactly linear in the grip displacement. The grips are those of the
// snap-back solver (harness/solvers/snapback/snapback_solver.hpp, imposeGrips): on the top and
// bottom grip rows u_y = lambda·strain_m·(y - H/2) is prescribed, u_x is free.
// With u1 the equilibrium for lambda = 1 and the current bond set, every bond's
// stretch is s_b(lambda) = lambda·s_b(1), so the load factor at which the next
// bond reaches s0 is the closed form lambda_c = 1 / max_b (s_b(1)/s0_b).
//
// Event loop:
//  1. solve K·u1 = f1: with solver.event_preconditioner = "cholesky" (default)
//     exactly, by a sparse LDL' factor of K (SuiteSparse CHOLMOD, METIS
//     ordering, harness/solvers/event/sparse_ldl_factor.hpp) that every break downdates by
//     its bond's rank-one stiffness, together with the forward solution of f1,
//     so a solve is one backward pass; accepted when its true residual meets
//     solver.cg_tolerance, else recomputed from a fresh forward pass, then a
//     fresh factor, then polished by PCG; with "ic"/"jacobi" by PCG warm
//     started from the previous u1;
//  2. q_b = s_b(1)/s0_b for every intact bond; the most critical bond has the
//     largest q (exact ties: the smallest (global owner node, canonical offset),
//     i.e. the first in canonical bond order); lambda_c = 1/q_max;
//  3. the envelope point (lambda_c·strain_m, lambda_c·sigma(1)) is recorded;
//  4. that one bond breaks, K is updated, and the loop re-solves.
// One bond per solve: if after a break the next lambda_c is not above the
// load already applied (the running maximum of lambda_c), the next bond breaks
// at fixed load: an avalanche (history event "snapback": the envelope turns
// back, which strain control cannot follow and the paper's snap-back control
// approximates); otherwise the load is raised to lambda_c (event "break").
// Breaking only the single most critical bond and re-solving is exact for
// avalanches: the bonds that a simultaneous break would have taken are
// re-examined in the redistributed field, most critical first.
// Full failure as the snap-back driver defines it: the grips are no longer
// connected through intact bonds (union-find), or the load capacity of the
// current state, lambda_c·sigma(1), is below 1% of the peak (a residual ligament).
//
// Singular stiffness: the grips are frictionless, so x-translations are zero
// modes, and breaks create floating fragments and mechanisms. K + delta·I is
// solved instead, delta = 1e-10 × the mean diagonal of K: rigid-body modes
// carry no stretch, and the perturbation of the loaded modes is of order
// delta/lambda_min(K) (measured in docs/accuracy.md).
#pragma once
#include <fmt/format.h>
#include <omp.h>

#include <chrono>
#include <csignal>
#include <cstdio>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "harness/io/stop_signal.hpp"
#include "harness/sample/sample.hpp"
#include "harness/scene/scene.hpp"
#include "harness/solvers/event/event_memory.hpp"
#include "harness/solvers/event/sparse_ldl_factor.hpp"
#include "harness/solvers/grips.hpp"
#include "harness/solvers/run_types.hpp"
#include "kernel/exact_sum.hpp"
#include "kernel/force_kernel.hpp"
#include "kernel/linear_bond_operator.hpp"

namespace perigrain {

// One bond of the linear system: its four displacement unknowns (dof index or -1
// for a prescribed or absent component), its two end nodes (compact node ids) and
// its stiffness block B = (k/|xi|^3)·xi⊗xi = (k/|xi|)·n⊗n.
struct LinearBond {
  std::int32_t dof[4] = {-1, -1, -1, -1};  // i.x, i.y, j.x, j.y
  std::int32_t node_i = -1, node_j = -1;
  double bxx = 0, bxy = 0, byy = 0;
  double nx = 0, ny = 0, d = 0;  // reference direction n and k/|xi| (B = d·n⊗n)
};

struct NodeDofs {
  std::int32_t x = -1, y = -1;
};

// The linearised bond of stiffness k_bond along canonical offset k of h between
// nodes i and j (compact ids) with their dofs: B = (k_bond/|xi|^3)·xi⊗xi.
inline LinearBond linearisedBond(double k_bond, const HorizonStencil& h, int k, std::int32_t node_i,
                                 const NodeDofs& di, std::int32_t node_j, const NodeDofs& dj) {
  LinearBond lb;
  lb.dof[0] = di.x;
  lb.dof[1] = di.y;
  lb.dof[2] = dj.x;
  lb.dof[3] = dj.y;
  lb.node_i = node_i;
  lb.node_j = node_j;
  const double inv = h.invLength(k), c = k_bond * inv * inv * inv;
  lb.nx = h.xiX(k) * inv;
  lb.ny = h.xiY(k) * inv;
  lb.d = k_bond * inv;
  lb.bxx = c * h.xiX(k) * h.xiX(k);
  lb.bxy = c * h.xiX(k) * h.xiY(k);
  lb.byy = c * h.xiY(k) * h.xiY(k);
  return lb;
}

struct EventLinearOptions {
  std::string preconditioner = "cholesky";  // "cholesky" (exact factor, downdated per break) | "ic" | "jacobi"
  bool matrix_free = false;                 // operator: layout traversal instead of the assembled matrix
  double tolerance = 1e-10;                 // ||K u - f|| / ||f||
  double regularization = 1e-10;            // delta·(mean diagonal) added to every diagonal entry
  int refresh_iterations = 12;              // "ic"/"jacobi": rebuild the preconditioner after a solve that took more
  std::string ordering = "metis";           // "cholesky": fill-reducing ordering (sparse_ldl_factor.hpp)
  // "cholesky": a downdate that keeps less than this fraction of the determinant
  // (1 - c'·K^-1·c: a fragment or mechanism detaching) is followed by a refactorisation.
  double downdate_alpha_floor = 1e-6;
  int max_iterations = 20000;
};

struct CgStats {
  int iterations = 0;
  double relative_residual = 0;  // true residual ||f - A x|| / ||f|| at exit
  bool converged = false;
  bool preconditioner_rebuilt = false;
};

struct EventLinearTotals {
  std::int64_t solves = 0, iterations = 0, operator_applications = 0, preconditioner_builds = 0;
  std::int64_t direct_solves = 0, cg_fallbacks = 0;  // "cholesky": solves accepted by the factor alone, PCG polishes
  // "cholesky": numeric factorisations, of which after a failed residual check or
  // a (near) singular downdate; downdates and the factor columns they touched.
  std::int64_t factorizations = 0, refactor_residual = 0, refactor_detached = 0;
  std::int64_t downdates = 0, downdate_path_columns = 0, forward_solves = 0;
  int max_iterations = 0;
  double seconds_build = 0, seconds_solve = 0;  // preconditioner/factor builds; solves incl. checks and PCG
  double seconds_analysis = 0, seconds_factor = 0, seconds_downdate = 0, seconds_forward = 0,
         seconds_backward = 0, seconds_check = 0;
};

class EventLinearSystem {
 public:
  // bonds: every bond that may ever carry load, in canonical order; node_bonds:
  // per node, `per_node` entries (canonical offsets k = 0..2F-1), bond id or -1.
  EventLinearSystem(std::vector<LinearBond> bonds, std::vector<NodeDofs> nodes, std::vector<std::int32_t> node_bonds,
                    int per_node, const EventLinearOptions& options);
  ~EventLinearSystem();
  EventLinearSystem(const EventLinearSystem&) = delete;
  EventLinearSystem& operator=(const EventLinearSystem&) = delete;

  int dofCount() const;
  double regularization() const;  // the absolute delta added to the diagonal
  // Remove bond b from the matrix (its off-diagonal blocks become 0, the two
  // diagonal blocks are re-summed in canonical order) and, with "cholesky", from
  // the factor (one rank-one downdate). prescribed_elongation: n·(u_p,j - u_p,i)
  // of the bond in the prescribed (unit) field: its share of the right-hand side.
  void breakBond(int b, double prescribed_elongation);
  // y = (K + delta·I)·x on the assembled matrix.
  void applyAssembled(const double* x, double* y) const;
  // Solves (K + delta·I)·x = rhs from the initial guess x. If matrix_free is
  // non-null it is the operator y = K·x (delta·x is added here).
  CgStats solve(const std::vector<double>& rhs, std::vector<double>& x,
                const std::function<void(const double*, double*)>* matrix_free);
  const EventLinearTotals& totals() const { return totals_; }
  std::int64_t nonZeros() const;
  // "cholesky": the factor's size from the symbolic analysis; nullptr otherwise.
  const SparseLdlSize* factorSize() const;
  // Bytes of the assembled matrix and the per-bond and per-node tables.
  std::int64_t matrixBytes() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  EventLinearTotals totals_;
};

// Fixed-order dot product (blocks of kDotBlock, partial sums in block order).
double deterministicDot(const double* a, const double* b, std::size_t n);

}  // namespace perigrain

namespace perigrain {

struct EventOptions {
  EventLinearOptions linear;
  // Threads of the event loop (run, solveAndProbe); 0: the run's OpenMP
  // threads (OMP_NUM_THREADS). Most of an event is the factor's work: the
  // downdate is sequential, the backward pass runs the elimination tree's
  // subtrees on the threads (docs/performance.md, "Event solver"). Any count
  // gives the same bits.
  int threads = 0;
};

// Sets the OpenMP thread count for a scope and restores it after.
class ScopedThreadCount {
 public:
  explicit ScopedThreadCount(int threads) : saved_(omp_get_max_threads()) {
    if (threads > 0) omp_set_num_threads(threads);
  }
  ~ScopedThreadCount() { omp_set_num_threads(saved_); }
  ScopedThreadCount(const ScopedThreadCount&) = delete;
  ScopedThreadCount& operator=(const ScopedThreadCount&) = delete;

 private:
  int saved_;
};

inline EventOptions eventOptionsOf(const Scene& scene) {
  EventOptions o;
  o.linear.preconditioner = scene.solver.event_preconditioner;
  o.linear.matrix_free = scene.solver.event_operator == "matrix_free";
  o.linear.tolerance = scene.solver.cg_tolerance;
  return o;
}

// One broken bond of the event sequence.
struct EventRecord {
  double lambda = 0;                // critical load factor of the state before the break
  double strain = 0, stress = 0;    // envelope point (stress / sigma_m)
  std::uint64_t owner = 0;          // global index of the bond's owner (backward end)
  int k = 0;                        // canonical offset from the owner
  bool avalanche = false;           // broke at fixed (already applied) load
  int cg_iterations = 0;
  double residual = 0;              // ||K u - f|| / ||f|| of the solve before the break
};

template <BondLayout L>
class EventSolver {
 public:
  EventSolver(const L& layout, const BondPhysics& physics, const Scene& scene, const Sample& sample,
              const DerivedConstants& dc, NodeFields& nodes, BondState& state, RunObserver& observer,
              const EventOptions* options = nullptr)
      : layout_(layout), physics_(physics), scene_(scene), sample_(sample), dc_(dc), nodes_(nodes), state_(state),
        obs_(observer), sd_(layout.subdomain()), opt_(options ? *options : eventOptionsOf(scene)) {
    unit_strain_ = dc_.strain_m;
    numberNodes();
    std::vector<NodeDofs> dofs = nestedDissectionDofs();
    std::vector<std::int32_t> node_bonds;
    std::vector<LinearBond> lin = collectBonds(dofs, node_bonds);
    dofs_ = dofs;
    node_bonds_ = node_bonds;
    system_ = std::make_unique<EventLinearSystem>(std::move(lin), std::move(dofs), std::move(node_bonds),
                                                  layout_.horizon().size(), opt_.linear);
    allocateFields();
    matrix_free_ = [this](const double* x, double* y) { applyMatrixFree(x, y); };
  }

  RunOutcome run() {
    const ScopedThreadCount threads(opt_.threads);
    start_ = std::chrono::steady_clock::now();
    applied_lambda_ = 0.0;
    grips_connected_ = gripsConnected(layout_, nodes_, state_);
    record(0.0, 0.0, "start");
    bool in_avalanche = false;
    while (true) {
      solveUnit();
      const Critical c = mostCritical();
      const double sigma1 = unitReaction();
      const double lambda = c.q > 0.0 ? 1.0 / c.q : std::numeric_limits<double>::infinity();
      last_lambda_ = lambda;
      if (stopsBeforeEvent(c, lambda, sigma1)) break;
      const bool avalanche = lambda <= applied_lambda_;
      if (!avalanche) applied_lambda_ = lambda;
      if (avalanche && !in_avalanche) ++out_.snapbacks;
      in_avalanche = avalanche;
      const double strain = lambda * unit_strain_, stress = lambda * sigma1;
      breakAt(c, lambda, strain, stress, avalanche);
      // SIGINT / SIGTERM (harness/io/stop_signal.hpp), polled once per event (one
      // rank only: no collective needed). No checkpoint: --restart is snap-back only.
      if (stopRequested()) {
        out_.stop_signal = stopSignal();
        out_.stop_reason = fmt::format("stopped by signal {} ({}) before full failure", out_.stop_signal,
                                       out_.stop_signal == SIGINT ? "SIGINT" : "SIGTERM");
        record(strain, stress, "stopped");
        break;
      }
      if (!gripsStillConnectedAfter(c.bond)) {
        finishDisconnected(strain, stress);
        break;
      }
    }
    out_.strain = applied_lambda_ * unit_strain_;
    out_.time = out_.strain / scene_.loading.strain_rate;
    out_.final_stress = stress_;
    out_.released_energy = out_.broken.releasedEnergy(physics_, layout_.horizon());
    out_.kernel_passes = system_->totals().operator_applications + kernel_passes_;
    progress(out_.strain);
    printTotals();
    return out_;
  }

  // One line on stderr: where the linear algebra went.
  void printTotals() const {
    const auto& t = system_->totals();
    const SparseLdlSize* f = system_->factorSize();
    std::string factor;
    if (f)
      factor = fmt::format("; factor nnz(L) {} ({:.1f} MiB): analysis {:.2f} s, {} factorisations {:.2f} s ({} after a "
                           "residual check, {} after a detaching fragment), {} downdates {:.2f} s ({:.0f} columns "
                           "each), {} forward passes {:.2f} s, backward passes {:.2f} s, residual checks {:.2f} s",
                           f->factor_nonzeros, f->factor_bytes / 1048576.0, t.seconds_analysis, t.factorizations,
                           t.seconds_factor, t.refactor_residual, t.refactor_detached, t.downdates,
                           t.seconds_downdate,
                           t.downdates > 0 ? static_cast<double>(t.downdate_path_columns) / t.downdates : 0.0,
                           t.forward_solves, t.seconds_forward, t.seconds_backward, t.seconds_check);
    std::fprintf(stderr,
                 "event solver: %lld solves (%lld direct, %lld CG polishes), %lld CG iterations (max %d), %s, %s "
                 "operator, %d dofs, %lld nonzeros%s\n",
                 static_cast<long long>(t.solves), static_cast<long long>(t.direct_solves),
                 static_cast<long long>(t.cg_fallbacks), static_cast<long long>(t.iterations), t.max_iterations,
                 opt_.linear.preconditioner.c_str(), opt_.linear.matrix_free ? "matrix-free" : "assembled",
                 system_->dofCount(), static_cast<long long>(system_->nonZeros()), factor.c_str());
  }

  // What the run will hold: the factor from the symbolic analysis (done by the
  // constructor), the linear system, the event loop's own arrays, and
  // `sample_bytes` of node fields and layout (the caller's count).
  EventMemoryEstimate memoryEstimate(std::int64_t sample_bytes) const {
    EventMemoryEstimate e;
    e.unknowns = system_->dofCount();
    if (const SparseLdlSize* f = system_->factorSize()) {
      e.factor_nonzeros = f->factor_nonzeros;
      e.factor_bytes = f->factor_bytes;
      e.factorize_peak_bytes = f->factorize_peak_bytes;
      e.workspace_bytes = f->workspace_bytes;
    }
    e.matrix_bytes = system_->matrixBytes();
    // Per padded node: node_of_ and eight displacement/force arrays; per node: its
    // index, dofs and search marks, its bonds; per unknown: the solution, the
    // right-hand side and the solve's vectors (residual, PCG's four, the factor's five).
    constexpr std::int64_t kVectorsPerUnknown = 12;
    e.solver_bytes = static_cast<std::int64_t>(bonds_.size() * sizeof(Bond) + node_of_.size() * (4 + 8 * 8) +
                                               padded_.size() * (8 + sizeof(NodeDofs) + 4 + 4) +
                                               node_bonds_.size() * 4) +
                     kVectorsPerUnknown * 8 * e.unknowns;
    e.sample_bytes = sample_bytes;
    return e;
  }

  const std::vector<EventRecord>& events() const { return events_; }
  const EventLinearTotals& linearTotals() const { return system_->totals(); }
  const EventLinearSystem& system() const { return *system_; }
  double unitStrain() const { return unit_strain_; }
  int threads() const { return opt_.threads > 0 ? opt_.threads : omp_get_max_threads(); }
  // The current unit solution (lambda = 1), padded arrays.
  const std::vector<double>& unitUx() const { return u1_x_; }
  const std::vector<double>& unitUy() const { return u1_y_; }
  // Solve for the current bond set and return (q_max, reaction at lambda = 1).
  std::pair<double, double> solveAndProbe() {
    const ScopedThreadCount threads(opt_.threads);
    solveUnit();
    return {mostCritical().q, unitReaction()};
  }
  const CgStats& lastSolve() const { return last_cg_; }
  std::size_t bondCount() const { return bonds_.size(); }

  // The matrix-free operator y = K·x over the free dofs (the layouts' traversal).
  void applyMatrixFree(const double* x, double* y) {
    scatter(x, sx_, sy_, nullptr, nullptr);
    linearBondForces(layout_, physics_, nodes_, state_, sx_.data(), sy_.data(), fx_.data(), fy_.data(),
                     NodeBox::owned(sd_));
    gather(fx_, fy_, y, -1.0);
  }
  void applyAssembled(const double* x, double* y) const { system_->applyAssembled(x, y); }
  int dofCount() const { return system_->dofCount(); }

 private:
  struct Bond {
    std::size_t i = 0, j = 0, slot = 0;
    std::uint64_t owner = 0;
    double s0 = 0;
    int k = 0;
    std::uint8_t cls = 0;
    bool broken = false;
  };
  struct Critical {
    double q = -std::numeric_limits<double>::infinity();
    std::int32_t bond = -1;
  };

  // The load capacity below 1% of the peak (a residual ligament, or nothing in
  // tension) after the peak: the final state is shown at its own critical point
  // (the most it carries).
  static constexpr double kLostCapacityFraction = 0.01;

  // Why the run ends before the event at load factor lambda, if it does: lost
  // capacity (full failure), no stretched bond, or a step or strain limit.
  bool stopsBeforeEvent(const Critical& c, double lambda, double sigma1) {
    const double capacity = std::isfinite(lambda) ? lambda * sigma1 : 0.0;
    if (out_.peak_stress > 0.0 && capacity <= kLostCapacityFraction * out_.peak_stress) {
      const double lf = std::isfinite(lambda) ? lambda : 0.0;
      setDisplacement(lf);
      stress_ = capacity;
      out_.full_failure = true;
      out_.stop_reason = "full failure: the load capacity fell below 1% of the peak (a residual ligament remains)";
      record(lf * unit_strain_, stress_, "final");
      return true;
    }
    if (c.bond < 0) {
      out_.stop_reason = "no intact bond is stretched";
      return true;
    }
    if (out_.steps >= scene_.solver.max_steps) {
      out_.stop_reason = "solver.max_steps (events) reached before full failure";
      return true;
    }
    if (lambda * unit_strain_ > scene_.loading.max_strain) {
      out_.stop_reason = "loading.max_strain reached before full failure";
      return true;
    }
    return false;
  }

  // The event: the sample at load factor lambda, its most critical bond broken,
  // the history row, snapshot and progress.
  void breakAt(const Critical& c, double lambda, double strain, double stress, bool avalanche) {
    if (stress > out_.peak_stress) {
      out_.peak_stress = stress;
      out_.strain_at_peak = strain;
    }
    setDisplacement(lambda);
    stress_ = stress;
    EventRecord e;
    e.lambda = lambda;
    e.strain = strain;
    e.stress = stress;
    e.owner = bonds_[c.bond].owner;
    e.k = bonds_[c.bond].k;
    e.avalanche = avalanche;
    e.cg_iterations = last_cg_.iterations;
    e.residual = last_cg_.relative_residual;
    events_.push_back(e);
    breakBond(c.bond);
    ++out_.steps;
    record(strain, stress, avalanche ? "snapback" : "break");
    maybeSnapshot();
    progress(strain);
  }

  // The grips no longer connected: the final state at the applied load.
  void finishDisconnected(double strain, double stress) {
    record(strain, stress, "disconnected");
    solveUnit();
    const double sigma_final = unitReaction();
    setDisplacement(applied_lambda_);
    stress_ = applied_lambda_ * sigma_final;
    out_.full_failure = true;
    out_.stop_reason = "full failure: grips disconnected";
    record(applied_lambda_ * unit_strain_, stress_, "final");
  }

  // Nodes in global order (void nodes left out): padded_ and its inverse node_of_.
  void numberNodes() {
    node_of_.assign(sd_.paddedSize(), -1);
    for (int ly = 0; ly < sd_.ny; ++ly)
      for (int lx = 0; lx < sd_.nx; ++lx) {
        const std::size_t i = sd_.index(lx, ly);
        if (nodes_.phase[i] == kPhaseVoid) continue;
        node_of_[i] = static_cast<std::int32_t>(padded_.size());
        padded_.push_back(i);
      }
  }

  // Degrees of freedom: x always (frictionless grips), y unless prescribed.
  // Unknowns numbered in a nested-dissection order of the grid (separators of
  // ceil(m) rows or columns, which no bond crosses, numbered after the two
  // halves they separate): a fill-reducing order of its own (the "given"
  // ordering of sparse_ldl_factor.hpp) and a local one for the PCG paths. A
  // fixed function of the grid, so the same for every layout and thread count.
  std::vector<NodeDofs> nestedDissectionDofs() const {
    std::vector<NodeDofs> dofs(padded_.size());
    std::int32_t next = 0;
    const int g = std::max(1, layout_.horizon().ghostWidth());
    auto number = [&](int lx, int ly) {
      const std::size_t i = sd_.index(lx, ly);
      const std::int32_t n = node_of_[i];
      if (n < 0) return;
      dofs[n].x = next++;
      if (nodes_.constraint[i] == kFree) dofs[n].y = next++;
    };
    auto numberBox = [&](int x0, int x1, int y0, int y1) {
      for (int ly = y0; ly < y1; ++ly)
        for (int lx = x0; lx < x1; ++lx) number(lx, ly);
    };
    std::function<void(int, int, int, int)> dissect = [&](int x0, int x1, int y0, int y1) {
      const int w = x1 - x0, hgt = y1 - y0;
      if (w <= 0 || hgt <= 0) return;
      if (w * hgt <= 8 * g * g || (w <= 2 * g + 1 && hgt <= 2 * g + 1)) {
        numberBox(x0, x1, y0, y1);
      } else if (w >= hgt) {
        const int mid = x0 + (w - g) / 2;
        dissect(x0, mid, y0, y1);
        dissect(mid + g, x1, y0, y1);
        numberBox(mid, mid + g, y0, y1);
      } else {
        const int mid = y0 + (hgt - g) / 2;
        dissect(x0, x1, y0, mid);
        dissect(x0, x1, mid + g, y1);
        numberBox(x0, x1, mid, mid + g);
      }
    };
    dissect(0, sd_.nx, 0, sd_.ny);
    return dofs;
  }

  // The linearised bond of b for the assembled system: its dofs and B = c·xi⊗xi.
  LinearBond linearBond(const Bond& b, const std::vector<NodeDofs>& dofs) const {
    const std::int32_t ni = node_of_[b.i], nj = node_of_[b.j];
    return linearisedBond(physics_.constants(static_cast<BondClass>(b.cls)).k, layout_.horizon(), b.k, ni, dofs[ni], nj,
                          dofs[nj]);
  }

  // The intact bonds in canonical order (owner in global order, then forward
  // offset) into bonds_, their linearised forms, and each node's bond per
  // canonical offset in node_bonds (-1: none).
  std::vector<LinearBond> collectBonds(const std::vector<NodeDofs>& dofs, std::vector<std::int32_t>& node_bonds) {
    const HorizonStencil& h = layout_.horizon();
    const int nf = h.forwardCount(), nk = h.size();
    std::vector<LinearBond> lin;
    node_bonds.assign(padded_.size() * nk, -1);
    for (std::size_t n = 0; n < padded_.size(); ++n) {
      const std::size_t i = padded_[n];
      for (int f = 0; f < nf; ++f) {
        const std::size_t slot = layout_.slotOf(i, f);
        if (slot == kNoSlot || !state_.intact(slot)) continue;
        const int k = h.canonicalOfForward(f);
        const std::size_t j = static_cast<std::size_t>(static_cast<std::ptrdiff_t>(i) + sd_.delta(h.offset(k)));
        if (!sd_.isOwned(j) || node_of_[j] < 0)
          throw std::invalid_argument("event solver: a bond leaves the subdomain (one subdomain only)");
        Bond b;
        b.i = i;
        b.j = j;
        b.slot = slot;
        b.k = k;
        b.cls = static_cast<std::uint8_t>(
            BondPhysics::classify(nodes_.phase[i], nodes_.grain[i], nodes_.phase[j], nodes_.grain[j]));
        b.s0 = physics_.constants(static_cast<BondClass>(b.cls)).s0;
        b.owner = sd_.globalIndex(i);
        const std::int32_t id = static_cast<std::int32_t>(bonds_.size());
        bonds_.push_back(b);
        lin.push_back(linearBond(b, dofs));
        node_bonds[static_cast<std::size_t>(node_of_[i]) * nk + k] = id;
        node_bonds[static_cast<std::size_t>(node_of_[j]) * nk + h.opposite(k)] = id;
      }
    }
    return lin;
  }

  // The prescribed field for lambda = 1 (grip y only) and the zeroed work fields.
  void allocateFields() {
    const double yc = 0.5 * sample_.height;
    up_x_.assign(sd_.paddedSize(), 0.0);
    up_y_.assign(sd_.paddedSize(), 0.0);
    for (std::size_t n = 0; n < padded_.size(); ++n) {
      const std::size_t i = padded_[n];
      if (nodes_.constraint[i] != kFree) up_y_[i] = unit_strain_ * (sd_.positionY(sd_.localY(i)) - yc);
    }
    u1_x_ = up_x_;
    u1_y_ = up_y_;
    sx_.assign(sd_.paddedSize(), 0.0);
    sy_.assign(sd_.paddedSize(), 0.0);
    fx_.assign(sd_.paddedSize(), 0.0);
    fy_.assign(sd_.paddedSize(), 0.0);
    x_.assign(system_->dofCount(), 0.0);
  }

  void scatter(const double* x, std::vector<double>& ux, std::vector<double>& uy, const std::vector<double>* px,
               const std::vector<double>* py) {
    const std::size_t nn = padded_.size();
#pragma omp parallel for schedule(static)
    for (std::size_t n = 0; n < nn; ++n) {
      const std::size_t i = padded_[n];
      const NodeDofs& d = dofs_[n];
      ux[i] = d.x >= 0 ? x[d.x] : (px ? (*px)[i] : 0.0);
      uy[i] = d.y >= 0 ? x[d.y] : (py ? (*py)[i] : 0.0);
    }
  }
  void gather(const std::vector<double>& fx, const std::vector<double>& fy, double* y, double sign) const {
    const std::size_t nn = padded_.size();
#pragma omp parallel for schedule(static)
    for (std::size_t n = 0; n < nn; ++n) {
      const std::size_t i = padded_[n];
      const NodeDofs& d = dofs_[n];
      if (d.x >= 0) y[d.x] = sign * fx[i];
      if (d.y >= 0) y[d.y] = sign * fy[i];
    }
  }

  void solveUnit() {
    // f1 = F(u_p): the linear bond forces of the prescribed field at the free
    // dofs; it changes only when a bond to a grip node breaks.
    if (rhs_stale_) {
      linearBondForces(layout_, physics_, nodes_, state_, up_x_.data(), up_y_.data(), fx_.data(), fy_.data(),
                       NodeBox::owned(sd_));
      ++kernel_passes_;
      rhs_.resize(x_.size());
      gather(fx_, fy_, rhs_.data(), 1.0);
      rhs_stale_ = false;
    }
    last_cg_ = system_->solve(rhs_, x_, opt_.linear.matrix_free ? &matrix_free_ : nullptr);
    if (!last_cg_.converged)
      throw InstabilityError("event solver: conjugate gradients did not converge at event " +
                             std::to_string(out_.steps) + " (relative residual " +
                             std::to_string(last_cg_.relative_residual) + ", tolerance " +
                             std::to_string(opt_.linear.tolerance) + "); try solver.event_preconditioner = \"cholesky\"",
                             InstabilityError::Where{"solver", out_.steps});
    scatter(x_.data(), u1_x_, u1_y_, &up_x_, &up_y_);
  }

  // Largest s/s0 over the intact bonds, ties to the first in canonical order.
  Critical mostCritical() const {
    const HorizonStencil& h = layout_.horizon();
    const int threads = omp_get_max_threads();
    const std::size_t nb = bonds_.size();
    constexpr std::size_t kChunk = 8192;
    const std::size_t chunks = (nb + kChunk - 1) / kChunk;
    std::vector<Critical> best(chunks);
#pragma omp parallel for schedule(static) num_threads(threads)
    for (std::size_t c = 0; c < chunks; ++c) {
      Critical b;
      const std::size_t e = std::min(nb, (c + 1) * kChunk);
      for (std::size_t n = c * kChunk; n < e; ++n) {
        const Bond& bd = bonds_[n];
        if (bd.broken) continue;
        const double s = linearStretch(h.xiX(bd.k), h.xiY(bd.k), u1_x_[bd.j] - u1_x_[bd.i], u1_y_[bd.j] - u1_y_[bd.i],
                                       h.invLength(bd.k));
        const double q = s / bd.s0;
        if (q > b.q) {
          b.q = q;
          b.bond = static_cast<std::int32_t>(n);
        }
      }
      best[c] = b;
    }
    Critical r;
    for (const Critical& b : best)
      if (b.q > r.q) r = b;
    return r;
  }

  // Reaction stress of the unit solution, (F_bottom - F_top)/(2W)/sigma_m, exact sum.
  double unitReaction() {
    const int g = sample_.grip_rows;
    const NodeBox bottom{0, sd_.nx, 0, std::min(g, sd_.ny)}, top{0, sd_.nx, std::max(0, sd_.ny - g), sd_.ny};
    linearBondForces(layout_, physics_, nodes_, state_, u1_x_.data(), u1_y_.data(), fx_.data(), fy_.data(), bottom);
    linearBondForces(layout_, physics_, nodes_, state_, u1_x_.data(), u1_y_.data(), fx_.data(), fy_.data(), top);
    kernel_passes_ += 2;
    ExactSum f;
    for (const NodeBox& b : {bottom, top})
      for (int ly = b.ly0; ly < b.ly1; ++ly)
        for (int lx = 0; lx < sd_.nx; ++lx) {
          const std::size_t i = sd_.index(lx, ly);
          if (nodes_.constraint[i] == kGripBottom) f.add(fy_[i]);
          if (nodes_.constraint[i] == kGripTop) f.add(-fy_[i]);
        }
    return f.value() / (2.0 * sample_.width) / dc_.sigma_m;
  }

  void breakBond(std::int32_t b) {
    Bond& bd = bonds_[b];
    bd.broken = true;
    state_.breakBond(bd.slot);
    ++nodes_.damage[bd.i];
    ++nodes_.damage[bd.j];
    ++out_.broken.by_class_shell[bd.cls][layout_.horizon().shell(bd.k)];
    const HorizonStencil& h = layout_.horizon();
    const double inv = h.invLength(bd.k);
    const double a = (h.xiX(bd.k) * inv) * (up_x_[bd.j] - up_x_[bd.i]) + (h.xiY(bd.k) * inv) * (up_y_[bd.j] - up_y_[bd.i]);
    system_->breakBond(b, a);
    if (nodes_.constraint[bd.i] != kFree || nodes_.constraint[bd.j] != kFree) rhs_stale_ = true;
  }

  // The grips after bond b broke. It can only disconnect them by disconnecting
  // its own two ends, so a short search over intact bonds from one end for the
  // other settles most breaks (in the bulk they share neighbours); otherwise
  // the union-find over every bond decides.
  bool gripsStillConnectedAfter(std::int32_t b) {
    if (grips_connected_ && endsStillConnected(b)) return true;
    return grips_connected_ = gripsConnected(layout_, nodes_, state_);
  }
  bool endsStillConnected(std::int32_t b) {
    constexpr std::size_t kSearchNodes = 256;
    const int nk = layout_.horizon().size();
    const std::int32_t from = node_of_[bonds_[b].i], to = node_of_[bonds_[b].j];
    if (seen_.empty()) seen_.assign(padded_.size(), 0);
    ++search_epoch_;
    queue_.assign(1, from);
    seen_[from] = search_epoch_;
    for (std::size_t head = 0; head < queue_.size() && queue_.size() <= kSearchNodes; ++head) {
      const std::int32_t u = queue_[head];
      for (int k = 0; k < nk; ++k) {
        const std::int32_t e = node_bonds_[static_cast<std::size_t>(u) * nk + k];
        if (e < 0 || bonds_[e].broken) continue;
        const std::int32_t v = node_of_[bonds_[e].i] == u ? node_of_[bonds_[e].j] : node_of_[bonds_[e].i];
        if (v == to) return true;
        if (seen_[v] != search_epoch_) {
          seen_[v] = search_epoch_;
          queue_.push_back(v);
        }
      }
    }
    return false;
  }

  void setDisplacement(double lambda) {
    for (std::size_t n = 0; n < padded_.size(); ++n) {
      const std::size_t i = padded_[n];
      nodes_.ux[i] = lambda * u1_x_[i];
      nodes_.uy[i] = lambda * u1_y_[i];
      nodes_.vx[i] = 0.0;
      nodes_.vy[i] = 0.0;
    }
  }

  void maybeSnapshot() {
    const int n = scene_.output.snapshots;
    if (snapshots_taken_ >= n) return;
    if (crackExtent() >= static_cast<double>(snapshots_taken_ + 1) / (n + 1)) {
      ++snapshots_taken_;
      obs_.onSnapshot(out_.steps, out_.time, applied_lambda_ * unit_strain_, nodes_);
    }
  }

  double crackExtent() const {  // one rank: the subdomain is the whole grid
    return (static_cast<double>(rightmostDamagedColumn(nodes_, sd_, sample_.grip_rows + sd_.ghost, crackCoreDamage(layout_.horizon()))) + 1.0) / sd_.nx_global;
  }

  void record(double strain, double stress, const char* event) {
    HistoryRow r;
    r.step = out_.steps;
    r.time = applied_lambda_ * unit_strain_ / scene_.loading.strain_rate;
    r.strain = strain;
    r.stress = stress;
    for (int c = 0; c < kBondClassCount; ++c) r.broken[c] = out_.broken.ofClass(static_cast<BondClass>(c));
    r.released_energy = out_.broken.releasedEnergy(physics_, layout_.horizon());
    r.snapbacks = out_.snapbacks;
    r.event = event;
    obs_.onHistory(r);
  }

  void progress(double strain) {
    obs_.onProgress(progressAt(out_.steps, strain, stress_, out_.broken.total(), out_.snapbacks, crackExtent(), start_));
  }

  const L& layout_;
  const BondPhysics& physics_;
  const Scene& scene_;
  const Sample& sample_;
  const DerivedConstants& dc_;
  NodeFields& nodes_;
  BondState& state_;
  RunObserver& obs_;
  const Subdomain& sd_;
  EventOptions opt_;
  double unit_strain_ = 0;
  std::vector<std::int32_t> node_of_;
  std::vector<std::size_t> padded_;
  std::vector<NodeDofs> dofs_;
  std::vector<Bond> bonds_;
  std::unique_ptr<EventLinearSystem> system_;
  std::vector<double> up_x_, up_y_, u1_x_, u1_y_, sx_, sy_, fx_, fy_, x_, rhs_;
  std::function<void(const double*, double*)> matrix_free_;
  CgStats last_cg_;
  RunOutcome out_;
  std::vector<EventRecord> events_;
  double applied_lambda_ = 0, last_lambda_ = 0, stress_ = 0;
  std::int64_t kernel_passes_ = 0;
  int snapshots_taken_ = 0;
  bool rhs_stale_ = true;
  bool grips_connected_ = true;
  std::vector<std::int32_t> node_bonds_;  // per compact node, per canonical offset: bond id or -1
  std::vector<std::uint32_t> seen_;       // endsStillConnected's visited marks (epoch stamps)
  std::vector<std::int32_t> queue_;
  std::uint32_t search_epoch_ = 0;
  std::chrono::steady_clock::time_point start_;
};

}  // namespace perigrain
