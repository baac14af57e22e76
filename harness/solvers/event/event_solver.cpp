// Linear algebra of the event-driven solver: assembled stiffness (Eigen sparse),
// preconditioners, deterministic PCG. See harness/solvers/event/event_solver.hpp.
#include "harness/solvers/event/event_solver.hpp"

#include <omp.h>

#include <Eigen/IterativeLinearSolvers>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <chrono>
#include <cmath>
#include <stdexcept>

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
  RowMatrix K;  // K + delta·I over the free dofs
  // Positions in K.valuePtr() of bond b's off-diagonal entries (i-row x j-col, j-row x i-col), -1 if none.
  std::vector<std::array<std::int64_t, 8>> offdiag_pos;
  // Positions of each node's diagonal block entries (xx, xy, yx, yy), -1 if none.
  std::vector<std::array<std::int64_t, 4>> diag_pos;
  // Preconditioners.
  // The unknowns come numbered in nested-dissection order of the grid (event_solver.hpp).
  Eigen::SimplicialLLT<ColMatrix, Eigen::Lower, Eigen::NaturalOrdering<int>> llt;
  Eigen::IncompleteCholesky<double, Eigen::Lower, Eigen::AMDOrdering<int>> ic;
  Eigen::VectorXd inv_diag;
  bool stale = true;
  // Low-rank (Woodbury) state since the last factorisation of K0: the solution
  // u0 = K0^-1 f0, for each bond broken since: w_b = K0^-1 g_b, t_b = G_b·u0_full,
  // and the Cholesky factor (rows) of the capacitance S = D^-1 - U^T K0^-1 U.
  bool low_rank = false;
  bool have_u0 = false;
  Eigen::VectorXd u0;
  std::vector<int> updated;
  std::vector<Eigen::VectorXd> w;
  std::vector<double> t;
  std::vector<std::vector<double>> srows;

  // g_b·x for the free part of G_b (G_b·u = n·(u_j - u_i)).
  double gDot(int b, const double* x) const {
    const LinearBond& B = bonds[b];
    const double c[4] = {-B.nx, -B.ny, B.nx, B.ny};
    double s = 0.0;
    for (int e = 0; e < 4; ++e)
      if (B.dof[e] >= 0) s = std::fma(c[e], x[B.dof[e]], s);
    return s;
  }
  Eigen::VectorXd gVector(int b) const {
    const LinearBond& B = bonds[b];
    const double c[4] = {-B.nx, -B.ny, B.nx, B.ny};
    Eigen::VectorXd g = Eigen::VectorXd::Zero(n);
    for (int e = 0; e < 4; ++e)
      if (B.dof[e] >= 0) g[B.dof[e]] += c[e];
    return g;
  }
  void clearLowRank() {
    updated.clear();
    w.clear();
    t.clear();
    srows.clear();
  }
  // Appends bond b to the update; false if it must wait for a refactorisation
  // (no factor yet, rank limit, or a near-singular capacitance: a mechanism).
  bool appendLowRank(int b, double a) {
    if (stale || !have_u0 || static_cast<int>(updated.size()) >= opt.max_update_rank) return false;
    Eigen::VectorXd wb = llt.solve(gVector(b));
    const std::size_t r = updated.size();
    std::vector<double> row(r + 1, 0.0);
    for (std::size_t c = 0; c < r; ++c) {
      double sc = -gDot(updated[c], wb.data());  // S_cb
      for (std::size_t q = 0; q < c; ++q) sc -= srows[c][q] * row[q];
      row[c] = sc / srows[c][c];
    }
    const double sbb = 1.0 / bonds[b].d - gDot(b, wb.data());
    double d2 = sbb;
    for (std::size_t q = 0; q < r; ++q) d2 -= row[q] * row[q];
    if (!(d2 > 1e-9 / bonds[b].d)) return false;
    row[r] = std::sqrt(d2);
    srows.push_back(std::move(row));
    updated.push_back(b);
    w.push_back(std::move(wb));
    t.push_back(gDot(b, u0.data()) + a);
    return true;
  }
  // x = u0 + W S^-1 t.
  void lowRankSolution(Eigen::VectorXd& x) const {
    const std::size_t r = updated.size();
    std::vector<double> z(r), y(r);
    for (std::size_t i = 0; i < r; ++i) {
      double s = t[i];
      for (std::size_t q = 0; q < i; ++q) s -= srows[i][q] * z[q];
      z[i] = s / srows[i][i];
    }
    for (std::size_t i = r; i-- > 0;) {
      double s = z[i];
      for (std::size_t q = i + 1; q < r; ++q) s -= srows[q][i] * y[q];
      y[i] = s / srows[i][i];
    }
    x = u0;
    const int nn = n;
#pragma omp parallel for schedule(static)
    for (int e = 0; e < nn; ++e) {
      double s = x[e];
      for (std::size_t i = 0; i < r; ++i) s = std::fma(w[i][e], y[i], s);
      x[e] = s;
    }
  }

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

  void build() {
    const auto t0 = Clock::now();
    if (opt.preconditioner == "cholesky") {
      ColMatrix c = K;
      llt.compute(c);
      if (llt.info() != Eigen::Success) throw std::runtime_error("event solver: Cholesky factorisation failed");
      clearLowRank();
      have_u0 = false;
    } else if (opt.preconditioner == "ic") {
      ColMatrix c = K;
      ic.compute(c);
      if (ic.info() != Eigen::Success) throw std::runtime_error("event solver: incomplete Cholesky failed");
    } else {
      inv_diag = K.diagonal().cwiseInverse();
    }
    stale = false;
    (void)t0;
  }

  void precondition(const Eigen::VectorXd& r, Eigen::VectorXd& z) const {
    if (opt.preconditioner == "cholesky")
      z = llt.solve(r);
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
  m.low_rank = options.preconditioner == "cholesky";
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
}

EventLinearSystem::~EventLinearSystem() = default;

int EventLinearSystem::dofCount() const { return impl_->n; }
double EventLinearSystem::regularization() const { return impl_->delta; }
std::int64_t EventLinearSystem::nonZeros() const { return impl_->K.nonZeros(); }

void EventLinearSystem::breakBond(int b, double prescribed_elongation) {
  Impl& m = *impl_;
  if (!m.intact[b]) return;
  if (m.low_rank && !m.appendLowRank(b, prescribed_elongation)) m.stale = true;
  m.intact[b] = 0;
  m.setOffDiagonal(b, false);
  if (m.bonds[b].node_i >= 0) m.refreshDiagonal(m.bonds[b].node_i);
  if (m.bonds[b].node_j >= 0) m.refreshDiagonal(m.bonds[b].node_j);
}

void EventLinearSystem::applyAssembled(const double* x, double* y) const {
  const Impl& m = *impl_;
  const int* outer = m.K.outerIndexPtr();
  const int* inner = m.K.innerIndexPtr();
  const double* v = m.K.valuePtr();
#pragma omp parallel for schedule(static)
  for (int r = 0; r < m.n; ++r) {
    double s = 0.0;
    for (int p = outer[r]; p < outer[r + 1]; ++p) s = std::fma(v[p], x[inner[p]], s);
    y[r] = s;
  }
}

CgStats EventLinearSystem::solve(const std::vector<double>& rhs, std::vector<double>& xv,
                                 const std::function<void(const double*, double*)>* matrix_free) {
  Impl& m = *impl_;
  CgStats st;
  const int n = m.n;
  auto t_build = Clock::now();
  if (m.stale) {
    m.build();
    st.preconditioner_rebuilt = true;
    ++totals_.preconditioner_builds;
    totals_.seconds_build += secondsSince(t_build);
  }
  const auto t0 = Clock::now();
  auto apply = [&](const Eigen::VectorXd& x, Eigen::VectorXd& y) {
    ++totals_.operator_applications;
    if (matrix_free) {
      (*matrix_free)(x.data(), y.data());
      const double d = m.delta;
#pragma omp parallel for schedule(static)
      for (int i = 0; i < n; ++i) y[i] = std::fma(d, x[i], y[i]);
    } else {
      applyAssembled(x.data(), y.data());
    }
  };
  Eigen::Map<const Eigen::VectorXd> b(rhs.data(), n);
  Eigen::Map<Eigen::VectorXd> x(xv.data(), n);
  Eigen::VectorXd r(n), z(n), p(n), q(n), xe = x;
  const double bnorm = std::sqrt(deterministicDot(b.data(), b.data(), n));
  if (!(bnorm > 0.0)) {
    x.setZero();
    st.converged = true;
    ++totals_.solves;
    return st;
  }
  const double target = m.opt.tolerance * bnorm;
  if (m.low_rank) {
    // Exact solution by the factor (right after a factorisation) or by the
    // low-rank update of it; accepted if its true residual meets the tolerance,
    // else polished by PCG below (preconditioned by the same factor).
    if (!m.have_u0) {
      m.u0 = m.llt.solve(b);
      m.have_u0 = true;
      xe = m.u0;
    } else {
      m.lowRankSolution(xe);
    }
    apply(xe, q);
    r = b - q;
    st.relative_residual = std::sqrt(deterministicDot(r.data(), r.data(), n)) / bnorm;
    if (st.relative_residual <= m.opt.tolerance) {
      st.converged = true;
      x = xe;
      ++totals_.solves;
      ++totals_.low_rank_solves;
      totals_.seconds_solve += secondsSince(t0);
      return st;
    }
    ++totals_.cg_fallbacks;
  }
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
  x = xe;
  if (st.iterations > m.opt.refresh_iterations) m.stale = true;
  ++totals_.solves;
  totals_.iterations += st.iterations;
  totals_.max_iterations = std::max(totals_.max_iterations, st.iterations);
  totals_.seconds_solve += secondsSince(t0);
  return st;
}

}  // namespace perigrain
