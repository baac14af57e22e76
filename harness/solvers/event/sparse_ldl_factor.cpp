// SparseLdlFactor on CHOLMOD: simplicial LDL', rank-one downdates with the kept
// forward solution (cholmod_updown_solve), forward solves with reused workspace
// (cholmod_solve2), and a backward pass of its own over CHOLMOD's columns (one
// per event, the solver's dominant cost). See sparse_ldl_factor.hpp.
#include "harness/solvers/event/sparse_ldl_factor.hpp"

#include <cholmod.h>
#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#endif
#include <omp.h>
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
// Column arrays of a simplicial factor (p, nz, next, prev, Perm, ColCount, IPerm),
// of the symbolic copy kept for refactorisations (Perm, ColCount), and of the
// backward pass (two positions in its copy, the supernode, p and nz as found,
// its result; at most one supernode per column: six int arrays, its work, four
// flags).
constexpr std::int64_t kColumnBytesPerUnknown = 7 * 4 + 2 * 4 + (2 * 8 + 3 * 4 + 8) + (6 * 4 + 8 + 4);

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
  std::vector<int> pinv;               // unknown -> pivot position
  std::vector<char> on_path;
  std::vector<int> path;
  std::vector<double> d_old;
  SparseLdlSize size;
  int n = 0;
  // The backward pass's schedule, from the factor's pattern (fixed by the
  // analysis; a downdate keeps it): supernode s holds columns
  // super_start[s]..super_start[s+1]-1 and super_below[s] rows below them; its
  // subtree the supernodes super_first[s]..s of the postorder, super_work[s]
  // entries of L; children in compressed rows.
  std::vector<int> super_start, super_below, super_first, child_start, children, roots;
  std::vector<std::int64_t> super_work;
  bool postordered = false;
  // L's values once more, in the order the backward pass reads them (one
  // forward stream through memory; CHOLMOD's columns lie in the opposite
  // order), a supernode copied again when a factorisation or downdate changed it.
  std::vector<double> ordered_values;
  std::vector<char> super_changed;         // since the last backward pass
  std::vector<char> super_changed_before;  // between the two passes before
  std::vector<char> super_in_place;        // the pass reads it from CHOLMOD's columns
  mutable std::vector<char> super_thread;  // the last pass ran it on the calling thread (0) or another (1)
  std::vector<std::int64_t> column_below_at, column_pivot_at;
  std::vector<int> column_super;             // supernode of each column
  std::vector<int> pattern_lp, pattern_nz;  // where the schedule found each column
  mutable std::int64_t backward_tasks = 0;  // subtrees the last backward pass ran as tasks of their own
  std::size_t gather_width = 0;                        // the most rows below a supernode plus its columns
  mutable std::vector<std::vector<double>> workspace;  // per thread: x of the rows below a supernode, its sums
  std::vector<double> xp_work;                         // the backward pass's result, pivot order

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
  void buildSchedule();
  void backwardSupernode(int s, const double* y, double* x, double* gathered) const;
  void copyColumn(int j);
  void markAllChanged();
  void refreshCopy();
  void backwardSubtree(int top, const double* y, double* x, std::int64_t cutoff) const;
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
  // Values and row indices, and the values once more in the backward pass's order.
  m.size.factor_bytes = lnz * (8 + 4 + 8) + kColumnBytesPerUnknown * n;
  // CHOLMOD's, and one gather buffer per thread (at most n entries).
  m.size.workspace_bytes = (kWorkspaceBytesPerUnknown + 8 * std::max(1, omp_get_max_threads())) * n;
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
  for (cholmod_dense** d : {&m.kept, &m.delta_b, &m.pb, &m.other, &m.ws_y, &m.ws_e})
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
  m.markAllChanged();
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

namespace {
// Entries ahead of the one in use that a dot product asks the memory for.
constexpr int kPrefetchDistance = 512;

// sum_k a[k]·b[k] as sixteen partial sums (lane k mod 16; the tail goes to
// lanes 0, 1, ...), combined pairwise in a fixed tree: a fixed function of
// the two arrays, the same bits with and without the vector unit.
double fixedOrderDot(const double* a, const double* b, int count) {
  alignas(32) double acc[16];
  int k = 0;
#if defined(__AVX2__) && defined(__FMA__)
  __m256d s0 = _mm256_setzero_pd(), s1 = s0, s2 = s0, s3 = s0;
  for (; k + 16 <= count; k += 16) {
    __builtin_prefetch(a + k + kPrefetchDistance);
    __builtin_prefetch(a + k + kPrefetchDistance + 8);
    s0 = _mm256_fmadd_pd(_mm256_loadu_pd(a + k), _mm256_loadu_pd(b + k), s0);
    s1 = _mm256_fmadd_pd(_mm256_loadu_pd(a + k + 4), _mm256_loadu_pd(b + k + 4), s1);
    s2 = _mm256_fmadd_pd(_mm256_loadu_pd(a + k + 8), _mm256_loadu_pd(b + k + 8), s2);
    s3 = _mm256_fmadd_pd(_mm256_loadu_pd(a + k + 12), _mm256_loadu_pd(b + k + 12), s3);
  }
  _mm256_store_pd(acc, s0);
  _mm256_store_pd(acc + 4, s1);
  _mm256_store_pd(acc + 8, s2);
  _mm256_store_pd(acc + 12, s3);
#else
  std::fill(acc, acc + 16, 0.0);
  for (; k + 16 <= count; k += 16)
    for (int t = 0; t < 16; ++t) acc[t] = std::fma(a[k + t], b[k + t], acc[t]);
#endif
  for (int t = 0; k + t < count; ++t) acc[t] = std::fma(a[k + t], b[k + t], acc[t]);
  double h[8];
  for (int t = 0; t < 8; ++t) h[t] = acc[t] + acc[t + 8];
  return ((h[0] + h[1]) + (h[2] + h[3])) + ((h[4] + h[5]) + (h[6] + h[7]));
}
}  // namespace

// One supernode S = columns j0..j1 of L'·x = D^-1·y, from the copy of its
// values in backward-pass order (see copyColumn): x_R of the rows R below S
// gathered once, every column's sum over R (columns j0..j1, one contiguous dot
// product each), then the triangle within S, last column first.
void SparseLdlFactor::Impl::backwardSupernode(int s, const double* y, double* x, double* gathered) const {
  const int* lp = static_cast<const int*>(factor->p);
  const int* li = static_cast<const int*>(factor->i);
  const int j0 = super_start[s], j1 = super_start[s + 1] - 1;
  const int below = super_below[s];
  const int* rows = li + lp[j1] + 1;
  for (int t = 0; t < below; ++t) gathered[t] = x[rows[t]];
  double* sums = gathered + below;
  // The same values, hence the same bits, from the copy or in place.
  const double* lx = static_cast<const double*>(factor->x);
  const bool in_place = super_in_place[s];
  super_thread[s] = static_cast<char>(std::min(omp_get_thread_num(), 1));
  for (int j = j0; j <= j1; ++j) {
    const double* v = in_place ? lx + lp[j] + 1 + (j1 - j) : ordered_values.data() + column_below_at[j];
    sums[j - j0] = fixedOrderDot(v, gathered, below);
  }
  for (int j = j1; j >= j0; --j) {
    const double* v = in_place ? lx + lp[j] : ordered_values.data() + column_pivot_at[j];
    x[j] = y[j] / v[0] - (sums[j - j0] + fixedOrderDot(v + 1, x + j + 1, j1 - j));
  }
}

// The subtree of supernodes rooted at `top`: its chain of single children in
// turn, then its children's subtrees, those with more than `cutoff` entries of L
// as tasks of their own (a supernode needs only its ancestors, done before the
// task starts). Each thread gathers into its own workspace (a task is tied to
// its thread); no task scheduling point falls inside one supernode.
void SparseLdlFactor::Impl::backwardSubtree(int top, const double* y, double* x, std::int64_t cutoff) const {
  double* gathered = workspace[omp_get_thread_num()].data();
  int s = top;
  while (super_work[s] > cutoff) {
    backwardSupernode(s, y, x, gathered);
    const int c0 = child_start[s], c1 = child_start[s + 1];
    if (c1 - c0 == 1) {
      s = children[c0];
      continue;
    }
    for (int c = c0; c < c1; ++c) {
      const int k = children[c];
      if (super_work[k] > cutoff) {
#pragma omp atomic
        ++backward_tasks;
#pragma omp task firstprivate(k) default(shared)
        backwardSubtree(k, y, x, cutoff);
      }
    }
    for (int c = c0; c < c1; ++c) {
      const int k = children[c];
      if (super_work[k] <= cutoff)
        for (int q = k; q >= super_first[k]; --q) backwardSupernode(q, y, x, gathered);
    }
    return;
  }
  for (int q = s; q >= super_first[s]; --q) backwardSupernode(q, y, x, gathered);
}

// Fundamental supernodes (column j+1 is j's parent and its pattern is j's
// without row j+1), their elimination tree, the size of each subtree, and
// where each column's values go in the backward pass's copy. The tree is
// CHOLMOD's postorder, so a subtree is a contiguous range of supernodes; where
// it is not, the backward pass stays sequential.
void SparseLdlFactor::Impl::buildSchedule() {
  const int* lp = static_cast<const int*>(factor->p);
  const int* li = static_cast<const int*>(factor->i);
  const int* lnz = static_cast<const int*>(factor->nz);
  auto nests = [&](int j) {  // column j+1's rows are column j's after its first two
    if (j + 1 >= n || parent(j) != j + 1 || lnz[j + 1] != lnz[j] - 1) return false;
    return std::equal(li + lp[j] + 1, li + lp[j] + lnz[j], li + lp[j + 1]);
  };
  super_start.clear();
  std::vector<int> super_of(n);
  for (int j = 0; j < n;) {
    int j1 = j;
    while (nests(j1)) ++j1;
    for (int q = j; q <= j1; ++q) super_of[q] = static_cast<int>(super_start.size());
    super_start.push_back(j);
    j = j1 + 1;
  }
  const int ns = static_cast<int>(super_start.size());
  super_start.push_back(n);
  super_below.assign(ns, 0);
  super_work.assign(ns, 0);
  super_first.resize(ns);
  std::vector<int> parent_of(ns, -1), count(ns, 0), size(ns, 1);
  std::size_t widest = 0;
  postordered = true;
  for (int s = 0; s < ns; ++s) {
    const int j0 = super_start[s], j1 = super_start[s + 1] - 1;
    super_below[s] = lnz[j1] - 1;
    widest = std::max(widest, static_cast<std::size_t>(super_below[s] + j1 - j0 + 1));
    for (int j = j0; j <= j1; ++j) super_work[s] += lnz[j];
    super_first[s] = s;
  }
  for (int s = 0; s < ns; ++s) {  // children before parents
    const int pj = parent(super_start[s + 1] - 1);
    if (pj < 0) continue;
    const int p = super_of[pj];
    parent_of[s] = p;
    if (p <= s) postordered = false;
    ++count[p];
    super_work[p] += super_work[s];
    size[p] += size[s];
    super_first[p] = std::min(super_first[p], super_first[s]);
  }
  for (int s = 0; s < ns; ++s) postordered = postordered && s - super_first[s] + 1 == size[s];
  child_start.assign(ns + 1, 0);
  for (int s = 0; s < ns; ++s) child_start[s + 1] = child_start[s] + count[s];
  children.assign(child_start[ns], 0);
  std::vector<int> fill(child_start.begin(), child_start.end() - 1);
  roots.clear();
  for (int s = 0; s < ns; ++s) {
    if (parent_of[s] < 0)
      roots.push_back(s);
    else
      children[fill[parent_of[s]]++] = s;
  }
  // The copy's order is the pass's: supernodes last first; in each, the parts
  // below S of columns j0..j1, then pivot and triangle of columns j1..j0.
  column_below_at.assign(n, 0);
  column_pivot_at.assign(n, 0);
  std::int64_t at = 0;
  for (int s = ns - 1; s >= 0; --s) {
    const int j0 = super_start[s], j1 = super_start[s + 1] - 1;
    for (int j = j0; j <= j1; ++j) {
      column_below_at[j] = at;
      at += super_below[s];
    }
    for (int j = j1; j >= j0; --j) {
      column_pivot_at[j] = at;
      at += 1 + (j1 - j);
    }
  }
  ordered_values.assign(static_cast<std::size_t>(at), 0.0);
  super_changed.assign(ns, 1);
  super_changed_before.assign(ns, 0);
  super_in_place.assign(ns, 0);
  super_thread.assign(ns, 0);
  column_super = std::move(super_of);
  gather_width = widest;
  workspace.clear();
  pattern_lp.assign(lp, lp + n);
  pattern_nz.assign(lnz, lnz + n);
  xp_work.assign(n, 0.0);
}

// Column j's values into the backward pass's copy: pivot and the rows within
// its supernode, then the rows below it.
void SparseLdlFactor::Impl::copyColumn(int j) {
  const double* lx = static_cast<const double*>(factor->x) + static_cast<const int*>(factor->p)[j];
  const int within = super_start[column_super[j] + 1] - 1 - j;
  const int count = static_cast<const int*>(factor->nz)[j];
  std::copy(lx, lx + 1 + within, ordered_values.data() + column_pivot_at[j]);
  std::copy(lx + 1 + within, lx + count, ordered_values.data() + column_below_at[j]);
}

void SparseLdlFactor::Impl::markAllChanged() {
  if (super_start.empty()) buildSchedule();
  std::fill(super_changed.begin(), super_changed.end(), 1);
  std::fill(super_changed_before.begin(), super_changed_before.end(), 0);  // a new factor: copy it all
}

// Before a backward pass: the supernodes that a factorisation or downdate
// changed since the last pass are copied into the pass's order, except those
// changed before that pass too (the top separators, on every downdate's path):
// copied each time, they cost more than they save, so the pass reads them in
// place until they stop changing, if the last pass ran them on this thread
// too. Copied by this thread, which wrote them and still holds them in its
// cache: read or copied by another, they would move to its core and back for
// the next downdate.
void SparseLdlFactor::Impl::refreshCopy() {
  const int ns = static_cast<int>(super_start.size()) - 1;
  for (int s = 0; s < ns; ++s) {
    const bool changed = super_changed[s];
    if (changed && super_changed_before[s] && super_thread[s] == 0) {
      super_in_place[s] = 1;
    } else if (changed || super_in_place[s]) {
      for (int j = super_start[s]; j < super_start[s + 1]; ++j) copyColumn(j);
      super_in_place[s] = 0;
    }
    super_changed_before[s] = changed;
    super_changed[s] = 0;
  }
}

void SparseLdlFactor::Impl::backward(cholmod_dense* y, double* x) {
  const int threads = std::max(1, omp_get_max_threads());
  if (static_cast<int>(workspace.size()) < threads) workspace.resize(threads, std::vector<double>(gather_width));
  const double* yv = static_cast<const double*>(y->x);
  double* v = xp_work.data();
  // Subtrees below a sixteenth of each thread's share run whole on one thread.
  const std::int64_t total = size.factor_nonzeros;
  const std::int64_t cutoff = std::max<std::int64_t>(total / (16 * threads), 1 << 14);
  const int ns = static_cast<int>(super_start.size()) - 1;
  backward_tasks = 0;
  refreshCopy();
  if (threads > 1 && postordered && total > 4 * cutoff) {
    // The main tree's root on the calling thread: the top separators, which
    // every downdate (on this thread) changes, stay in its cache.
#pragma omp parallel default(shared)
#pragma omp master
    {
      for (std::size_t k = 0; k + 1 < roots.size(); ++k) {
        const int r = roots[k];
#pragma omp task firstprivate(r) default(shared)
        backwardSubtree(r, yv, v, cutoff);
      }
      backwardSubtree(roots.back(), yv, v, cutoff);
    }
  } else {
    double* gathered = workspace[0].data();
    for (int s = ns - 1; s >= 0; --s) backwardSupernode(s, yv, v, gathered);
  }
  const int* perm = static_cast<const int*>(factor->Perm);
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
  const int* lp = static_cast<const int*>(m.factor->p);
  const int* lnz = static_cast<const int*>(m.factor->nz);
  for (std::size_t q = 0; q < m.path.size(); ++q) {
    const int j = m.path[q];
    m.on_path[j] = 0;
    if (!r.ok) continue;
    if (lp[j] != m.pattern_lp[j] || lnz[j] != m.pattern_nz[j])
      throw std::logic_error("sparse LDL' factor: a downdate moved a column of the factor");
    m.super_changed[m.column_super[j]] = 1;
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

std::int64_t SparseLdlFactor::lastBackwardTasks() const { return impl_->backward_tasks; }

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
