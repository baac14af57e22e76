// SparseLdlFactor on CHOLMOD: simplicial LDL', rank-one downdates with the kept
// forward solution (cholmod_updown_solve), solves with reused workspace
// (cholmod_solve2). See sparse_ldl_factor.hpp.
#include "harness/solvers/event/sparse_ldl_factor.hpp"

#include <cholmod.h>
#include <pthread.h>
#include <signal.h>


#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <utility>
#include <vector>

namespace perigrain {

namespace {
// METIS, which cholmod_analyze calls to order the unknowns, traps SIGINT and SIGTERM
// with handlers of its own while it runs: a stop requested then was lost and the run
// went on to the end. Held pending on this thread meanwhile, the signal reaches the
// run's handler (harness/io/stop_signal.hpp) once METIS has put it back. (A signal
// taken by another thread of the process is not held; the event loop runs on one.)
class StopSignalsHeld {
 public:
  StopSignalsHeld() {
    sigset_t stop;
    sigemptyset(&stop);
    sigaddset(&stop, SIGINT);
    sigaddset(&stop, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &stop, &previous_);
  }
  ~StopSignalsHeld() { pthread_sigmask(SIG_SETMASK, &previous_, nullptr); }
  StopSignalsHeld(const StopSignalsHeld&) = delete;
  StopSignalsHeld& operator=(const StopSignalsHeld&) = delete;

 private:
  sigset_t previous_;
};
}  // namespace


namespace {
// Workspace CHOLMOD keeps per unknown (Common: Flag, Head, Iwork as ints, Xwork
// as maxrank doubles) and per solve (X, Y, E: one double each).
constexpr int kMaxRank = 2;  // the smallest CHOLMOD allows; every downdate here is rank one
constexpr std::int64_t kWorkspaceBytesPerUnknown = 4 * 4 + 8 * kMaxRank + 3 * 8;
// Column arrays of a simplicial factor (p, nz, next, prev, Perm, ColCount, IPerm)
// and of the symbolic copy kept for refactorisations (Perm, ColCount).
constexpr std::int64_t kColumnBytesPerUnknown = 7 * 4 + 2 * 4;

std::string statusText(int status) {
  switch (status) {
    case CHOLMOD_OK: return "ok";
    case CHOLMOD_OUT_OF_MEMORY: return "out of memory";
    case CHOLMOD_TOO_LARGE: return "problem too large for 32-bit indices";
    case CHOLMOD_INVALID: return "invalid input";
    case CHOLMOD_NOT_POSDEF: return "matrix not positive definite";
    case CHOLMOD_DSMALL: return "tiny pivot";
    default: return "status " + std::to_string(status);
  }
}
}  // namespace

SparseLdlOrdering sparseLdlOrderingOf(const std::string& name) {
  if (name == "given") return SparseLdlOrdering::kGiven;
  if (name == "amd") return SparseLdlOrdering::kAmd;
  if (name == "metis") return SparseLdlOrdering::kMetis;
  if (name == "nesdis") return SparseLdlOrdering::kNesdis;
  throw std::invalid_argument("sparse LDL' ordering \"" + name + "\"; allowed: \"given\", \"amd\", \"metis\"");
}

struct SparseLdlFactor::Impl {
  cholmod_common cm{};
  cholmod_sparse a{};                  // view of the caller's matrix (lower triangle used)
  cholmod_factor* symbolic = nullptr;  // the analysis, copied for every refactorisation
  cholmod_factor* factor = nullptr;    // numeric simplicial LDL'
  cholmod_sparse* c = nullptr;         // the downdate column (4 slots)
  cholmod_dense* kept = nullptr;       // y = L^-1·P·b of the kept right-hand side
  cholmod_dense* delta_b = nullptr;    // change of b passed to cholmod_updown_solve (zero between calls)
  cholmod_dense* pb = nullptr;         // P·b, and workspace of cholmod_solve2
  cholmod_dense* other = nullptr;      // L^-1·P·b of a right-hand side that is not kept
  cholmod_dense* ws_y = nullptr;
  cholmod_dense* ws_e = nullptr;
  bool has_rhs = false;
  cholmod_dense* xp = nullptr;         // the backward pass's result, pivot order
  std::vector<int> pinv;               // unknown -> pivot position
  std::vector<char> on_path;
  std::vector<int> path;
  std::vector<double> d_old;
  SparseLdlSize size;
  int n = 0;

  void require(bool ok, const char* what) const {
    if (!ok || cm.status < CHOLMOD_OK)
      throw std::runtime_error(std::string("sparse LDL' factor: ") + what + " failed (" + statusText(cm.status) + ")");
  }
  // Parent of column j in the elimination tree: the first off-diagonal row of L(:, j).
  int parent(int j) const {
    const int* lp = static_cast<const int*>(factor->p);
    const int* li = static_cast<const int*>(factor->i);
    const int* lnz = static_cast<const int*>(factor->nz);
    return lnz[j] > 1 ? li[lp[j] + 1] : -1;
  }
  // *y = L^-1·P·b (one forward pass); x = P'·L'^-1·D^-1·y (one backward pass).
  void forward(const double* b, cholmod_dense** y);
  void backward(cholmod_dense* y, double* x);
  double pivot(int j) const {
    return static_cast<const double*>(factor->x)[static_cast<const int*>(factor->p)[j]];
  }
};

SparseLdlFactor::SparseLdlFactor(int n, const int* outer, const int* inner, SparseLdlOrdering ordering)
    : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.n = n;
  cholmod_start(&m.cm);
  m.cm.print = 0;  // errors are reported through the status, by require()
  m.cm.nmethods = 1;
  m.cm.method[0].ordering = ordering == SparseLdlOrdering::kAmd     ? CHOLMOD_AMD
                            : ordering == SparseLdlOrdering::kMetis ? CHOLMOD_METIS
                            : ordering == SparseLdlOrdering::kNesdis ? CHOLMOD_NESDIS
                                                                    : CHOLMOD_NATURAL;
  m.cm.postorder = 1;
  // Simplicial LDL' (what cholmod_updown modifies), columns exactly as long as
  // the analysis says: downdates never add entries.
  m.cm.supernodal = CHOLMOD_SIMPLICIAL;
  m.cm.final_asis = 1;
  m.cm.final_ll = 0;
  m.cm.grow2 = 0;
  m.cm.maxrank = kMaxRank;
  m.a.nrow = m.a.ncol = static_cast<std::size_t>(n);
  m.a.nzmax = static_cast<std::size_t>(outer[n]);
  m.a.p = const_cast<int*>(outer);
  m.a.i = const_cast<int*>(inner);
  m.a.stype = -1;  // compressed rows of a symmetric matrix = its compressed columns; the lower triangle is used
  m.a.itype = CHOLMOD_INT;
  m.a.xtype = CHOLMOD_PATTERN;
  m.a.dtype = CHOLMOD_DOUBLE;
  m.a.sorted = 1;
  m.a.packed = 1;
  {
    const StopSignalsHeld held;
    m.symbolic = cholmod_analyze(&m.a, &m.cm);
  }
  m.require(m.symbolic != nullptr, "symbolic analysis");
  const int* perm = static_cast<const int*>(m.symbolic->Perm);
  const int* counts = static_cast<const int*>(m.symbolic->ColCount);
  m.pinv.assign(n, 0);
  std::int64_t lnz = 0;
  for (int k = 0; k < n; ++k) {
    m.pinv[perm[k]] = k;
    lnz += counts[k];
  }
  m.on_path.assign(n, 0);
  m.size.n = n;
  m.size.factor_nonzeros = lnz;
  m.size.flops = m.cm.fl;
  m.size.factor_bytes = lnz * (8 + 4) + kColumnBytesPerUnknown * n;
  m.size.workspace_bytes = kWorkspaceBytesPerUnknown * n;
  // cholmod_factorize permutes A (a transposed copy of its lower triangle) unless
  // the ordering is the identity; the numeric pass needs one more double per unknown.
  const std::int64_t lower = (outer[n] + n) / 2;
  m.size.factorize_peak_bytes = lower * (8 + 4) + 4 * (n + 1) + 8 * n;
  m.c = cholmod_allocate_sparse(n, 1, 4, 1, 1, 0, CHOLMOD_REAL, &m.cm);
  m.require(m.c != nullptr, "allocation of the downdate column");
  m.kept = cholmod_zeros(n, 1, CHOLMOD_REAL, &m.cm);
  m.delta_b = cholmod_zeros(n, 1, CHOLMOD_REAL, &m.cm);
  m.pb = cholmod_zeros(n, 1, CHOLMOD_REAL, &m.cm);
  m.require(m.kept && m.delta_b && m.pb, "allocation of the solve vectors");
}

SparseLdlFactor::~SparseLdlFactor() {
  Impl& m = *impl_;
  for (cholmod_dense** d : {&m.kept, &m.delta_b, &m.pb, &m.other, &m.xp, &m.ws_y, &m.ws_e})
    cholmod_free_dense(d, &m.cm);
  cholmod_free_sparse(&m.c, &m.cm);
  cholmod_free_factor(&m.factor, &m.cm);
  cholmod_free_factor(&m.symbolic, &m.cm);
  cholmod_finish(&m.cm);
}

const SparseLdlSize& SparseLdlFactor::size() const { return impl_->size; }
bool SparseLdlFactor::factored() const { return impl_->factor != nullptr; }

void SparseLdlFactor::factorize(const double* values) {
  Impl& m = *impl_;
  cholmod_free_factor(&m.factor, &m.cm);
  m.factor = cholmod_copy_factor(m.symbolic, &m.cm);
  m.require(m.factor != nullptr, "copy of the symbolic factor");
  m.a.x = const_cast<double*>(values);
  m.a.xtype = CHOLMOD_REAL;
  const int ok = cholmod_factorize(&m.a, m.factor, &m.cm);
  m.a.xtype = CHOLMOD_PATTERN;
  m.a.x = nullptr;
  if (ok && m.cm.status == CHOLMOD_NOT_POSDEF) {
    const std::size_t minor = m.factor->minor;
    cholmod_free_factor(&m.factor, &m.cm);
    throw std::runtime_error("sparse LDL' factor: the matrix is not positive definite (pivot " +
                             std::to_string(minor) + ")");
  }
  m.require(ok != 0, "numeric factorisation");
  if (m.factor->is_super || m.factor->is_ll)
    throw std::logic_error("sparse LDL' factor: CHOLMOD did not return a simplicial LDL' factor");
  m.has_rhs = false;
}

bool SparseLdlFactor::hasRightHandSide() const { return impl_->has_rhs; }

void SparseLdlFactor::Impl::forward(const double* b, cholmod_dense** y) {
  if (!factor) throw std::logic_error("sparse LDL' factor: solve before factorize");
  const int* perm = static_cast<const int*>(factor->Perm);
  double* p = static_cast<double*>(pb->x);
  for (int k = 0; k < n; ++k) p[k] = b[perm[k]];
  const int ok = cholmod_solve2(CHOLMOD_L, factor, pb, nullptr, y, nullptr, &ws_y, &ws_e, &cm);
  require(ok != 0, "forward solve");
}

void SparseLdlFactor::Impl::backward(cholmod_dense* y, double* x) {
  const int ok = cholmod_solve2(CHOLMOD_DLt, factor, y, nullptr, &xp, nullptr, &ws_y, &ws_e, &cm);
  require(ok != 0, "backward solve");
  const int* perm = static_cast<const int*>(factor->Perm);
  const double* v = static_cast<const double*>(xp->x);
  for (int k = 0; k < n; ++k) x[perm[k]] = v[k];
}

void SparseLdlFactor::setRightHandSide(const double* b) {
  impl_->forward(b, &impl_->kept);
  impl_->has_rhs = true;
}

SparseLdlDowndate SparseLdlFactor::downdate(const int* rows, const double* values, const double* delta_b,
                                             int count) {
  Impl& m = *impl_;
  SparseLdlDowndate r;
  if (!m.factor || count <= 0 || count > 4) throw std::logic_error("sparse LDL' factor: bad downdate");
  std::array<std::pair<int, int>, 4> entries;  // (pivot position, input index)
  for (int e = 0; e < count; ++e) entries[e] = {m.pinv[rows[e]], e};
  std::sort(entries.begin(), entries.begin() + count);
  double* db = static_cast<double*>(m.delta_b->x);
  int* cp = static_cast<int*>(m.c->p);
  int* ci = static_cast<int*>(m.c->i);
  double* cx = static_cast<double*>(m.c->x);
  cp[0] = 0;
  cp[1] = count;
  for (int e = 0; e < count; ++e) {
    ci[e] = entries[e].first;
    cx[e] = values[entries[e].second];
    db[entries[e].first] = delta_b ? delta_b[entries[e].second] : 0.0;
  }
  // The columns the downdate changes: the elimination-tree paths from c's rows
  // to the root (the factor's pattern, hence its tree, is kept by a downdate).
  m.path.clear();
  m.d_old.clear();
  for (int e = 0; e < count; ++e)
    for (int j = entries[e].first; j >= 0 && !m.on_path[j]; j = m.parent(j)) {
      m.on_path[j] = 1;
      m.path.push_back(j);
      m.d_old.push_back(m.pivot(j));
    }
  const int ok = m.has_rhs ? cholmod_updown_solve(0, m.c, m.factor, m.kept, m.delta_b, &m.cm)
                           : cholmod_updown(0, m.c, m.factor, &m.cm);
  for (int e = 0; e < count; ++e) db[entries[e].first] = 0.0;
  r.ok = ok != 0 && m.cm.status == CHOLMOD_OK && !m.factor->is_super && !m.factor->is_ll;
  double log_ratio = 0.0;
  for (std::size_t q = 0; q < m.path.size(); ++q) {
    const int j = m.path[q];
    m.on_path[j] = 0;
    if (!r.ok) continue;
    const double d = m.pivot(j);
    if (!(d > 0.0) || !std::isfinite(d)) {
      r.ok = false;
      continue;
    }
    log_ratio += std::log(d / m.d_old[q]);
  }
  r.path = static_cast<std::int64_t>(m.path.size());
  r.alpha = r.ok ? std::exp(log_ratio) : 0.0;
  if (!r.ok) {  // invalid: the caller refactorises
    cholmod_free_factor(&m.factor, &m.cm);
    m.has_rhs = false;
  }
  return r;
}

void SparseLdlFactor::solveKept(double* x) {
  Impl& m = *impl_;
  if (!m.factor || !m.has_rhs) throw std::logic_error("sparse LDL' factor: solve without a right-hand side");
  m.backward(m.kept, x);
}

void SparseLdlFactor::solve(const double* b, double* x) {
  Impl& m = *impl_;
  m.forward(b, &m.other);
  m.backward(m.other, x);
}

}  // namespace perigrain
