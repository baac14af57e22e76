// The backward pass x = L'^-1·D^-1·y of a simplicial LDL' factor held by
// columns as CHOLMOD holds it (column j at lp[j] .. lp[j] + lnz[j] - 1 of li/lx,
// the pivot D_j first, then the rows below in increasing order), for the event
// solver's one solve per broken bond (harness/solvers/event/sparse_ldl_factor.hpp).
//
// Why not cholmod_solve: that pass reads a row index for every entry of L and is
// sequential. Here consecutive columns with nested patterns (fundamental
// supernodes) read the indices of the rows below them once, and independent
// subtrees of the elimination tree run on different threads. Each x_j is still
// computed by one thread in one fixed order (eight-lane fused dot products over
// the rows inside the supernode and the rows below it), so the result is bitwise the
// same for every thread count.
#pragma once

#include <map>
#include <vector>

namespace perigrain {

class LdlBackwardPass {
 public:
  LdlBackwardPass() = default;
  // The pattern of L (n columns). Requires a postordered elimination tree (every
  // subtree a contiguous range of columns), as CHOLMOD's analysis leaves it;
  // otherwise the pass runs on one thread.
  LdlBackwardPass(const int* lp, const int* li, const int* lnz, int n);
  int supernodeCount() const { return static_cast<int>(first_.size()) - 1; }
  // x = L'^-1·D^-1·y in pivot order, with the values lx of a factor of this pattern.
  void run(const int* lp, const int* li, const double* lx, const double* y, double* x) const;

 private:
  struct Range {
    int first = 0, last = 0;  // supernodes of one subtree, run from last down to first
  };
  struct Schedule {
    std::vector<int> top;                   // supernodes above the subtrees, run first, descending
    std::vector<std::vector<Range>> lists;  // per thread, independent subtrees
  };
  const Schedule& scheduleFor(int threads) const;
  void supernode(int s, const int* lp, const int* li, const double* lx, const double* y, double* x,
                 double* rows_x) const;

  std::vector<int> first_;       // first column of each supernode; first_.back() = n
  std::vector<int> below_;       // rows below each supernode
  std::vector<int> parent_;      // supernode tree, -1 at a root
  std::vector<int> descendant_;  // first supernode of each subtree
  std::vector<double> weight_;   // entries of L in each subtree
  int max_below_ = 0;
  bool postordered_ = false;
  mutable std::map<int, Schedule> schedules_;
};

}  // namespace perigrain
