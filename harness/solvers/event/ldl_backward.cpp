// LdlBackwardPass: supernodes, the subtree schedule, the pass. See ldl_backward.hpp.
#include "harness/solvers/event/ldl_backward.hpp"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <numeric>

namespace perigrain {

namespace {
// Independent subtrees per thread: enough to balance the load, few enough that
// the sequential part above them stays small.
constexpr int kSubtreesPerThread = 4;
constexpr int kLanes = 8;

// sum_r a[r]·b[r] in eight lanes (r mod 8, fused multiply-adds), added up in a
// fixed tree: the same bits whether or not the compiler vectorises the lanes.
double dot(const double* a, const double* b, int n) {
  double lane[kLanes] = {};
  int r = 0;
  for (; r + kLanes <= n; r += kLanes)
    for (int k = 0; k < kLanes; ++k) lane[k] = std::fma(a[r + k], b[r + k], lane[k]);
  for (int k = 0; r < n; ++r, ++k) lane[k] = std::fma(a[r], b[r], lane[k]);
  return ((lane[0] + lane[1]) + (lane[2] + lane[3])) + ((lane[4] + lane[5]) + (lane[6] + lane[7]));
}
}  // namespace

LdlBackwardPass::LdlBackwardPass(const int* lp, const int* li, const int* lnz, int n) {
  // Column j + 1 continues j's supernode when it is j's parent and the patterns
  // nest exactly (|L(:, j)| = |L(:, j + 1)| + 1; chordality makes them equal).
  std::vector<int> sn_of(n, 0);
  for (int j = 0; j < n; ++j) {
    const bool continues = j > 0 && lnz[j - 1] == lnz[j] + 1 && li[lp[j - 1] + 1] == j;
    if (!continues) first_.push_back(j);
    sn_of[j] = static_cast<int>(first_.size()) - 1;
  }
  first_.push_back(n);
  const int ns = static_cast<int>(first_.size()) - 1;
  below_.assign(ns, 0);
  parent_.assign(ns, -1);
  descendant_.resize(ns);
  weight_.assign(ns, 0.0);
  std::iota(descendant_.begin(), descendant_.end(), 0);
  std::vector<int> size(ns, 1);
  for (int s = 0; s < ns; ++s) {
    const int l = first_[s + 1] - 1;
    below_[s] = lnz[l] - 1;
    max_below_ = std::max(max_below_, below_[s]);
    for (int j = first_[s]; j <= l; ++j) weight_[s] += lnz[j];
    if (below_[s] > 0) parent_[s] = sn_of[li[lp[l] + 1]];
  }
  // Children precede parents in a postorder: subtree weights, first descendants.
  postordered_ = true;
  for (int s = 0; s < ns; ++s) {
    const int p = parent_[s];
    if (p < 0) continue;
    if (p <= s) postordered_ = false;
    if (!postordered_) break;
    weight_[p] += weight_[s];
    descendant_[p] = std::min(descendant_[p], descendant_[s]);
    size[p] += size[s];
  }
  for (int s = 0; s < ns && postordered_; ++s) postordered_ = size[s] == s - descendant_[s] + 1;
}

const LdlBackwardPass::Schedule& LdlBackwardPass::scheduleFor(int threads) const {
  if (!postordered_) threads = 1;
  auto found = schedules_.find(threads);
  if (found != schedules_.end()) return found->second;
  const int ns = static_cast<int>(parent_.size());
  std::vector<std::vector<int>> children(ns);
  std::vector<int> frontier;
  for (int s = 0; s < ns; ++s) (parent_[s] < 0 ? frontier : children[parent_[s]]).push_back(s);
  Schedule sc;
  double total = 0;
  for (int s : frontier) total += weight_[s];
  const auto heavier = [&](int a, int b) { return weight_[a] != weight_[b] ? weight_[a] > weight_[b] : a > b; };
  // Split the heaviest subtree (its root supernode moves to the sequential top)
  // until there are enough subtrees and none dominates.
  while (threads > 1 && !frontier.empty()) {
    const auto h = std::min_element(frontier.begin(), frontier.end(), heavier);
    const int s = *h;
    const bool enough = static_cast<int>(frontier.size()) >= kSubtreesPerThread * threads;
    if ((enough && weight_[s] * kSubtreesPerThread * threads <= total) || children[s].empty()) break;
    frontier.erase(h);
    sc.top.push_back(s);
    frontier.insert(frontier.end(), children[s].begin(), children[s].end());
  }
  std::sort(sc.top.begin(), sc.top.end(), std::greater<int>());
  // Longest subtree first to the least loaded thread.
  std::sort(frontier.begin(), frontier.end(), heavier);
  sc.lists.assign(threads, {});
  std::vector<double> load(threads, 0.0);
  for (int s : frontier) {
    const int t = static_cast<int>(std::min_element(load.begin(), load.end()) - load.begin());
    load[t] += weight_[s];
    sc.lists[t].push_back({descendant_[s], s});
  }
  return schedules_.emplace(threads, std::move(sc)).first->second;
}

void LdlBackwardPass::supernode(int s, const int* lp, const int* li, const double* lx, const double* y, double* x,
                                double* rows_x) const {
  const int f = first_[s], l = first_[s + 1] - 1, nr = below_[s];
  const int* rows = li + lp[l] + 1;
  for (int r = 0; r < nr; ++r) rows_x[r] = x[rows[r]];
  for (int j = l; j >= f; --j) {
    const double* col = lx + lp[j];  // D_j, rows j+1..l, then the rows below the supernode
    const double inside = dot(col + 1, x + j + 1, l - j);
    const double below = dot(col + 1 + (l - j), rows_x, nr);
    x[j] = y[j] / col[0] - (inside + below);
  }
}

void LdlBackwardPass::run(const int* lp, const int* li, const double* lx, const double* y, double* x) const {
  const Schedule& sc = scheduleFor(std::max(1, omp_get_max_threads()));
  const int threads = static_cast<int>(sc.lists.size());
  std::vector<double> rows_x(static_cast<std::size_t>(max_below_) + 1);
  for (int s : sc.top) supernode(s, lp, li, lx, y, x, rows_x.data());
  // One list per iteration: every list runs whatever number of threads the
  // runtime grants; each x_j is computed by exactly one of them.
#pragma omp parallel for schedule(static, 1) num_threads(threads) if (threads > 1)
  for (int t = 0; t < threads; ++t) {
    std::vector<double> buffer(static_cast<std::size_t>(max_below_) + 1);
    for (const Range& range : sc.lists[t])
      for (int s = range.last; s >= range.first; --s) supernode(s, lp, li, lx, y, x, buffer.data());
  }
}

}  // namespace perigrain
