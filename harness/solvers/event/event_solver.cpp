// Linear algebra of the event-driven solver: the assembled stiffness (Eigen
// sparse storage), its exact sparse LDL' factor kept current by one rank-one
// downdate per break (harness/solvers/event/sparse_ldl_factor.hpp), the PCG preconditioners
// and a deterministic PCG. See harness/solvers/event/event_solver.hpp.
#include "harness/solvers/event/event_solver.hpp"

#include <omp.h>

#include <Eigen/IterativeLinearSolvers>
#include <Eigen/SparseCore>
#include <chrono>
#include <cmath>
#include <stdexcept>

#include "harness/solvers/event/sparse_ldl_factor.hpp"

namespace perigrain {

namespace {
constexpr std::size_t kDotBlock = 2048;
using Clock = std::chrono::steady_clock;
double secondsSince(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }
}  // namespace

double deterministicDot(const double* a, const double* b, std::size_t n) {
  const std::size_t blocks = (n + kDotBlock - 1) / kDotBlock;
  std::vector<double> partial(blocks, 0.0);
#pragma omp parallel for schedule(static) if (blocks > 4)
  for (std::size_t blk = 0; blk < blocks; ++blk) {
    const std::size_t e = std::min(n, (blk + 1) * kDotBlock);
    double s = 0.0;
    for (std::size_t i = blk * kDotBlock; i < e; ++i) s = std::fma(a[i], b[i], s);
    partial[blk] = s;
  }
  double s = 0.0;
  for (double p : partial) s += p;
  return s;
}

struct EventLinearSystem::Impl {
  using RowMatrix = Eigen::SparseMatrix<double, Eigen::RowMajor, int>;
  using ColMatrix = Eigen::SparseMatrix<double, Eigen::ColMajor, int>;
  std::vector<LinearBond> bonds;
  std::vector<char> intact;
  std::vector<NodeDofs> nodes;
  std::vector<std::int32_t> node_bonds;
  int per_node = 0;
  EventLinearOptions opt;
  int n = 0;
  double delta = 0;
  RowMatrix K;  // K + delta·I over the free dofs (the pattern of every bond, broken ones as explicit zeros)
  // Positions in K.valuePtr() of bond b's off-diagonal entries (i-row x j-col, j-row x i-col), -1 if none.
  std::vector<std::array<std::int64_t, 8>> offdiag_pos;
  // Positions of each node's diagonal block entries (xx, xy, yx, yy), -1 if none.
  std::vector<std::array<std::int64_t, 4>> diag_pos;
  // "cholesky": the exact factor of the current K, kept so by one rank-one
  // downdate per break; refactorised when stale.
  std::unique_ptr<SparseLdlFactor> ldl;
  // "ic" / "jacobi": PCG preconditioners of a past K, rebuilt when stale.
  Eigen::IncompleteCholesky<double, Eigen::Lower, Eigen::AMDOrdering<int>> ic;
  Eigen::VectorXd inv_diag;
  bool stale = true;
  bool direct = false;               // "cholesky"
  bool detached_pending = false;     // the next refactorisation is for a (near) singular downdate
  std::int64_t downdates_since_factor = 0;
  std::int64_t downdates_since_rhs = 0;  // the kept forward solution followed this many downdates

  std::int64_t position(int row, int col) const {
    if (row < 0 || col < 0) return -1;
    const int* outer = K.outerIndexPtr();
    const int* inner = K.innerIndexPtr();
    const int* b = inner + outer[row];
    const int* e = inner + outer[row + 1];
    const int* p = std::lower_bound(b, e, col);
    if (p == e || *p != col) throw std::logic_error("event solver: matrix pattern entry missing");
    return p - inner;
  }

  // The node's diagonal block: its intact bonds in canonical order, plus delta.
  void refreshDiagonal(int node) {
    double xx = 0, xy = 0, yy = 0;
    for (int k = 0; k < per_node; ++k) {
      const std::int32_t b = node_bonds[static_cast<std::size_t>(node) * per_node + k];
      if (b < 0 || !intact[b]) continue;
      xx += bonds[b].bxx;
      xy += bonds[b].bxy;
      yy += bonds[b].byy;
    }
    double* v = K.valuePtr();
    const auto& p = diag_pos[node];
    if (p[0] >= 0) v[p[0]] = xx + delta;
    if (p[1] >= 0) v[p[1]] = xy;
    if (p[2] >= 0) v[p[2]] = xy;
    if (p[3] >= 0) v[p[3]] = yy + delta;
  }

  void setOffDiagonal(int b, bool on) {
    const LinearBond& B = bonds[b];
    const double vals[4] = {-B.bxx, -B.bxy, -B.bxy, -B.byy};  // (x,x) (x,y) (y,x) (y,y)
    double* v = K.valuePtr();
    for (int e = 0; e < 8; ++e) {
      const std::int64_t p = offdiag_pos[b][e];
      if (p >= 0) v[p] = on ? vals[e % 4] : 0.0;
    }
  }

  // Bond b's stiffness restricted to the free dofs is d·g·g' with g = (-n, n):
  // removing it is the rank-one downdate by c = sqrt(d)·g. Its force on the
  // free dofs in the prescribed field, -d·a·g (a = g·u_p), leaves the
  // right-hand side, which changes by +d·a·g: the factor's forward solution
  // follows along the same path.
  void downdate(int b, double a, EventLinearTotals& totals) {
    const LinearBond& B = bonds[b];
    const double s = std::sqrt(B.d);
    const double g[4] = {-B.nx, -B.ny, B.nx, B.ny};
    int rows[4];
    double vals[4], delta_b[4];
    int count = 0;
    for (int e = 0; e < 4; ++e)
      if (B.dof[e] >= 0) {
        rows[count] = B.dof[e];
        delta_b[count] = B.d * a * g[e];
        vals[count++] = s * g[e];
      }
    if (count == 0) return;
    const auto t0 = Clock::now();
    const SparseLdlDowndate r = ldl->downdate(rows, vals, delta_b, count);
    totals.seconds_downdate += secondsSince(t0);
    ++totals.downdates;
    totals.downdate_path_columns += r.path;
    ++downdates_since_factor;
    ++downdates_since_rhs;
    // A fragment or a mechanism detaching leaves K + delta·I with an eigenvalue
    // of order delta: the downdate then cancels nearly all of a pivot, and its
    // rounding error (relative, ~eps/alpha) is no longer small. CHOLMOD's own
    // report is a non-positive pivot (r.ok false). Either way: refactorise.
    if (!r.ok || r.alpha < opt.downdate_alpha_floor) {
      stale = true;
      detached_pending = true;
    }
  }

  void factorize(EventLinearTotals& totals, bool after_residual) {
    const auto t0 = Clock::now();
    ldl->factorize(K.valuePtr());
    totals.seconds_factor += secondsSince(t0);
    ++totals.factorizations;
    if (after_residual)
      ++totals.refactor_residual;
    else if (detached_pending)
      ++totals.refactor_detached;
    detached_pending = false;
    downdates_since_factor = 0;
    stale = false;
  }

  void setRightHandSide(const double* b, EventLinearTotals& totals) {
    const auto t0 = Clock::now();
    ldl->setRightHandSide(b);
    totals.seconds_forward += secondsSince(t0);
    ++totals.forward_solves;
    downdates_since_rhs = 0;
  }

  void build(EventLinearTotals& totals) {
    if (direct) {
      factorize(totals, false);
    } else if (opt.preconditioner == "ic") {
      ColMatrix c = K;
      ic.compute(c);
      if (ic.info() != Eigen::Success) throw std::runtime_error("event solver: incomplete Cholesky failed");
    } else {
      inv_diag = K.diagonal().cwiseInverse();
    }
    stale = false;
  }

  // y = K·x, rows in parallel, each row summed in order.
  void multiply(const double* x, double* y) const {
    const int* outer = K.outerIndexPtr();
    const int* inner = K.innerIndexPtr();
    const double* v = K.valuePtr();
#pragma omp parallel for schedule(static)
    for (int r = 0; r < n; ++r) {
      double s = 0.0;
      for (int p = outer[r]; p < outer[r + 1]; ++p) s = std::fma(v[p], x[inner[p]], s);
      y[r] = s;
    }
  }

  // y = (K + delta·I)·x by the chosen operator.
  void apply(const double* x, double* y, const std::function<void(const double*, double*)>* matrix_free,
             EventLinearTotals& totals) const {
    ++totals.operator_applications;
    if (!matrix_free) return multiply(x, y);
    (*matrix_free)(x, y);
    const double d = delta;
#pragma omp parallel for schedule(static)
    for (int i = 0; i < n; ++i) y[i] = std::fma(d, x[i], y[i]);
  }

  // ||b - (K + delta·I)·x||, r = the residual.
  double residualNorm(const double* b, const double* x, double* r,
                      const std::function<void(const double*, double*)>* matrix_free, EventLinearTotals& totals) const {
    apply(x, r, matrix_free, totals);
#pragma omp parallel for schedule(static)
    for (int i = 0; i < n; ++i) r[i] = b[i] - r[i];
    return std::sqrt(deterministicDot(r, r, n));
  }

  // The factor is exact for the current K (one downdate per break) and keeps
  // the forward solution of the current right-hand side (updated along the same
  // path): one backward pass, accepted if the true residual meets the
  // tolerance. Otherwise, in turn: a fresh forward solution of b (the kept one
  // drifted), a fresh factor (the downdates drifted); false if neither passes:
  // the caller polishes by PCG, preconditioned by the fresh factor.
  bool directSolve(const double* b, Eigen::VectorXd& xe, Eigen::VectorXd& r, double bnorm,
                   const std::function<void(const double*, double*)>* matrix_free, CgStats& st,
                   EventLinearTotals& totals) {
    for (int attempt = 0; attempt < 3; ++attempt) {
      if (attempt == 1 && downdates_since_rhs == 0) continue;
      if (attempt == 2) {
        if (downdates_since_factor == 0) break;
        const auto t_build = Clock::now();
        factorize(totals, true);
        st.preconditioner_rebuilt = true;
        ++totals.preconditioner_builds;
        totals.seconds_build += secondsSince(t_build);
      }
      if (attempt > 0 || !ldl->hasRightHandSide()) setRightHandSide(b, totals);
      const auto t_solve = Clock::now();
      ldl->solveKept(xe.data());
      totals.seconds_backward += secondsSince(t_solve);
      const auto t_check = Clock::now();
      st.relative_residual = residualNorm(b, xe.data(), r.data(), matrix_free, totals) / bnorm;
      totals.seconds_check += secondsSince(t_check);
      if (st.relative_residual <= opt.tolerance) {
        st.converged = true;
        ++totals.direct_solves;
        return true;
      }
    }
    ++totals.cg_fallbacks;
    return false;
  }

  void pcg(const Eigen::Map<const Eigen::VectorXd>& b, Eigen::VectorXd& xe,
           const std::function<void(const double*, double*)>* matrix_free, CgStats& st, EventLinearTotals& totals);
  // The solves' vectors live as long as the system: allocated per event, they
  // were fresh pages every time (page faults, and the heap trimmed back after).
  Eigen::VectorXd solve_residual, solve_x, pcg_r, pcg_z, pcg_p, pcg_q;

  void precondition(const Eigen::VectorXd& r, Eigen::VectorXd& z) const {
    if (direct)
      ldl->solve(r.data(), z.data());
    else if (opt.preconditioner == "ic")
      z = ic.solve(r);
    else
      z = inv_diag.cwiseProduct(r);
  }
};

EventLinearSystem::EventLinearSystem(std::vector<LinearBond> bonds, std::vector<NodeDofs> nodes,
                                     std::vector<std::int32_t> node_bonds, int per_node,
                                     const EventLinearOptions& options)
    : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.bonds = std::move(bonds);
  m.nodes = std::move(nodes);
  m.node_bonds = std::move(node_bonds);
  m.per_node = per_node;
  m.opt = options;
  m.intact.assign(m.bonds.size(), 1);
  m.direct = options.preconditioner == "cholesky";
  for (const NodeDofs& d : m.nodes) m.n = std::max({m.n, d.x + 1, d.y + 1});
  // Pattern: every node's own block and every bond's two off-diagonal blocks.
  std::vector<Eigen::Triplet<double, int>> t;
  t.reserve(m.nodes.size() * 4 + m.bonds.size() * 8);
  for (const NodeDofs& d : m.nodes) {
    const int a[2] = {d.x, d.y};
    for (int r : a)
      for (int c : a)
        if (r >= 0 && c >= 0) t.emplace_back(r, c, 0.0);
  }
  for (const LinearBond& b : m.bonds)
    for (int r = 0; r < 2; ++r)
      for (int c = 2; c < 4; ++c)
        if (b.dof[r] >= 0 && b.dof[c] >= 0) {
          t.emplace_back(b.dof[r], b.dof[c], 0.0);
          t.emplace_back(b.dof[c], b.dof[r], 0.0);
        }
  m.K.resize(m.n, m.n);
  m.K.setFromTriplets(t.begin(), t.end());
  m.K.makeCompressed();
  m.diag_pos.resize(m.nodes.size());
  for (std::size_t i = 0; i < m.nodes.size(); ++i) {
    const NodeDofs& d = m.nodes[i];
    m.diag_pos[i] = {m.position(d.x, d.x), d.y >= 0 && d.x >= 0 ? m.position(d.x, d.y) : -1,
                     d.y >= 0 && d.x >= 0 ? m.position(d.y, d.x) : -1, m.position(d.y, d.y)};
  }
  m.offdiag_pos.resize(m.bonds.size());
  for (std::size_t b = 0; b < m.bonds.size(); ++b) {
    const auto& d = m.bonds[b].dof;
    // e = 0..3: row of i (x,y) against column of j (x,y); e = 4..7: row of j against column of i.
    m.offdiag_pos[b] = {m.position(d[0], d[2]), m.position(d[0], d[3]), m.position(d[1], d[2]), m.position(d[1], d[3]),
                        m.position(d[2], d[0]), m.position(d[2], d[1]), m.position(d[3], d[0]), m.position(d[3], d[1])};
  }
  // Mean diagonal of K (delta = 0) sets the scale of the regularisation.
  double trace = 0;
  std::int64_t count = 0;
  for (std::size_t i = 0; i < m.nodes.size(); ++i) {
    m.refreshDiagonal(static_cast<int>(i));
    if (m.diag_pos[i][0] >= 0) trace += m.K.valuePtr()[m.diag_pos[i][0]], ++count;
    if (m.diag_pos[i][3] >= 0) trace += m.K.valuePtr()[m.diag_pos[i][3]], ++count;
  }
  m.delta = options.regularization * (count > 0 ? trace / count : 1.0);
  for (std::size_t i = 0; i < m.nodes.size(); ++i) m.refreshDiagonal(static_cast<int>(i));
  for (std::size_t b = 0; b < m.bonds.size(); ++b) m.setOffDiagonal(static_cast<int>(b), true);
  if (m.direct) {
    const auto t0 = Clock::now();
    m.ldl = std::make_unique<SparseLdlFactor>(m.n, m.K.outerIndexPtr(), m.K.innerIndexPtr(),
                                              sparseLdlOrderingOf(options.ordering));
    totals_.seconds_analysis = secondsSince(t0);
  }
}

EventLinearSystem::~EventLinearSystem() = default;

int EventLinearSystem::dofCount() const { return impl_->n; }
double EventLinearSystem::regularization() const { return impl_->delta; }
std::int64_t EventLinearSystem::nonZeros() const { return impl_->K.nonZeros(); }

void EventLinearSystem::breakBond(int b, double prescribed_elongation) {
  Impl& m = *impl_;
  if (!m.intact[b]) return;
  m.intact[b] = 0;
  m.setOffDiagonal(b, false);
  if (m.bonds[b].node_i >= 0) m.refreshDiagonal(m.bonds[b].node_i);
  if (m.bonds[b].node_j >= 0) m.refreshDiagonal(m.bonds[b].node_j);
  if (m.direct && !m.stale && m.ldl->factored()) m.downdate(b, prescribed_elongation, totals_);
}

const SparseLdlSize* EventLinearSystem::factorSize() const { return impl_->ldl ? &impl_->ldl->size() : nullptr; }

std::int64_t EventLinearSystem::matrixBytes() const {
  const Impl& m = *impl_;
  // K (values, column indices, row starts), the entry positions of every bond and
  // node, the bonds themselves.
  return static_cast<std::int64_t>(m.K.nonZeros()) * (8 + 4) + 4 * (m.n + 1) +
         static_cast<std::int64_t>(m.bonds.size()) * (8 * 8 + sizeof(LinearBond) + 1) +
         static_cast<std::int64_t>(m.nodes.size()) * (4 * 8 + sizeof(NodeDofs)) +
         static_cast<std::int64_t>(m.node_bonds.size()) * 4;
}

void EventLinearSystem::applyAssembled(const double* x, double* y) const { impl_->multiply(x, y); }

CgStats EventLinearSystem::solve(const std::vector<double>& rhs, std::vector<double>& xv,
                                 const std::function<void(const double*, double*)>* matrix_free) {
  Impl& m = *impl_;
  CgStats st;
  const int n = m.n;
  if (m.stale) {
    const auto t_build = Clock::now();
    m.build(totals_);
    st.preconditioner_rebuilt = true;
    ++totals_.preconditioner_builds;
    totals_.seconds_build += secondsSince(t_build);
  }
  const auto t0 = Clock::now();
  Eigen::Map<const Eigen::VectorXd> b(rhs.data(), n);
  Eigen::Map<Eigen::VectorXd> x(xv.data(), n);
  Eigen::VectorXd& r = m.solve_residual;
  Eigen::VectorXd& xe = m.solve_x;
  r.resize(n);
  xe = x;
  const double bnorm = std::sqrt(deterministicDot(b.data(), b.data(), n));
  ++totals_.solves;
  if (!(bnorm > 0.0)) {
    x.setZero();
    st.converged = true;
    return st;
  }
  if (m.direct && m.directSolve(b.data(), xe, r, bnorm, matrix_free, st, totals_)) {
    x = xe;
    totals_.seconds_solve += secondsSince(t0);
    return st;
  }
  m.pcg(b, xe, matrix_free, st, totals_);
  x = xe;
  if (!m.direct && st.iterations > m.opt.refresh_iterations) m.stale = true;
  totals_.iterations += st.iterations;
  totals_.max_iterations = std::max(totals_.max_iterations, st.iterations);
  totals_.seconds_solve += secondsSince(t0);
  return st;
}

void EventLinearSystem::Impl::pcg(const Eigen::Map<const Eigen::VectorXd>& b, Eigen::VectorXd& xe,
                                  const std::function<void(const double*, double*)>* matrix_free, CgStats& st,
                                  EventLinearTotals& totals) {
  Impl& m = *this;
  auto apply = [&](const Eigen::VectorXd& v, Eigen::VectorXd& y) { m.apply(v.data(), y.data(), matrix_free, totals); };
  Eigen::VectorXd &r = pcg_r, &z = pcg_z, &p = pcg_p, &q = pcg_q;
  for (Eigen::VectorXd* v : {&r, &z, &p, &q}) v->resize(n);
  const double bnorm = std::sqrt(deterministicDot(b.data(), b.data(), n));
  const double target = m.opt.tolerance * bnorm;
  for (int restart = 0; restart < 4 && !st.converged; ++restart) {
    apply(xe, q);
    r = b - q;
    double rnorm = std::sqrt(deterministicDot(r.data(), r.data(), n));
    if (rnorm <= target) {
      st.converged = true;
      st.relative_residual = rnorm / bnorm;
      break;
    }
    m.precondition(r, z);
    p = z;
    double rz = deterministicDot(r.data(), z.data(), n);
    while (st.iterations < m.opt.max_iterations) {
      apply(p, q);
      ++st.iterations;
      const double alpha = rz / deterministicDot(p.data(), q.data(), n);
      xe += alpha * p;
      r -= alpha * q;
      rnorm = std::sqrt(deterministicDot(r.data(), r.data(), n));
      if (rnorm <= target) break;
      m.precondition(r, z);
      const double rz_new = deterministicDot(r.data(), z.data(), n);
      const double beta = rz_new / rz;
      rz = rz_new;
      p = z + beta * p;
    }
    // The recursive residual drifts from the true one: check the true residual.
    apply(xe, q);
    r = b - q;
    st.relative_residual = std::sqrt(deterministicDot(r.data(), r.data(), n)) / bnorm;
    st.converged = st.relative_residual <= m.opt.tolerance;
    if (st.iterations >= m.opt.max_iterations) break;
  }
}

}  // namespace perigrain
