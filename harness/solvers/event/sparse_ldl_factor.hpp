// Sparse LDL' factor of a symmetric positive definite matrix that is kept exact
// under rank-one downdates (SuiteSparse CHOLMOD; the only file that sees it is
// sparse_ldl_factor.cpp). Used by the event solver (harness/solvers/event/event_solver.hpp):
// breaking one 2D bond removes (k/|xi|)·g·g' from the stiffness, g = (-n, n) on
// the bond's four unknowns, i.e. one rank-one downdate of the factor, whose cost
// is the columns of L on the elimination-tree path from those unknowns to the
// root (Davis & Hager, SIAM J. Matrix Anal. Appl. 20:606, 1999), not the number
// of earlier breaks.
//
// Determinism: the ordering is fixed by the pattern alone (see SparseLdlOrdering),
// the factor is simplicial (no BLAS), the numeric factorisation, downdates and
// forward solves are sequential, and the backward pass runs independent subtrees
// of the elimination tree on the OpenMP threads with each column's sum in a
// fixed order, so the same matrix gives the same bits on every run, layout and
// thread count.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

namespace perigrain {

// Fill-reducing ordering of the unknowns. kGiven keeps the caller's numbering
// (the event solver numbers the grid in nested-dissection order), followed by a
// postorder of the elimination tree; kAmd and kMetis are CHOLMOD's.
enum class SparseLdlOrdering { kGiven, kAmd, kMetis, kNesdis };
SparseLdlOrdering sparseLdlOrderingOf(const std::string& name);  // "given" | "amd" | "metis" | "nesdis"

// Memory of the factor from the symbolic analysis (exact for a simplicial LDL').
struct SparseLdlSize {
  std::int64_t n = 0;                   // unknowns
  std::int64_t factor_nonzeros = 0;     // nnz(L) including the diagonal D
  double flops = 0;                     // of one numeric factorisation (CHOLMOD's LL' count)
  std::int64_t factor_bytes = 0;        // the numeric factor (values, row indices, column arrays) and its copy in backward-pass order
  std::int64_t workspace_bytes = 0;     // update/solve workspace held between events
  std::int64_t factorize_peak_bytes = 0;  // transient during a factorisation (permuted copy of A)
};

// What a downdate did to the factor.
struct SparseLdlDowndate {
  bool ok = false;       // false: CHOLMOD failed or a pivot of D became <= 0 (the factor is no longer valid)
  double alpha = 0;      // det(A_new)/det(A_old) = 1 - c'·A^-1·c, the product of the pivot ratios on the path
  std::int64_t path = 0; // columns of L the downdate touched
};

class SparseLdlFactor {
 public:
  // The pattern of the symmetric n×n matrix, stored in full (both triangles) in
  // compressed rows with sorted column indices, i.e. compressed columns of the
  // same matrix. The arrays must stay alive while the object exists. Runs the
  // symbolic analysis (ordering, elimination tree, column counts).
  SparseLdlFactor(int n, const int* outer, const int* inner, SparseLdlOrdering ordering);
  ~SparseLdlFactor();
  SparseLdlFactor(const SparseLdlFactor&) = delete;
  SparseLdlFactor& operator=(const SparseLdlFactor&) = delete;

  const SparseLdlSize& size() const;
  bool factored() const;
  // Numeric factorisation of the matrix with the analysed pattern and these
  // values (same layout as `inner`). Throws std::runtime_error if not positive
  // definite. Forgets the forward solution.
  void factorize(const double* values);
  // The factor keeps the forward solution y = L^-1·P·b of one right-hand side b
  // (L unit lower triangular, P the ordering), so that a solve after a downdate
  // costs one backward pass. setRightHandSide computes it (one forward pass).
  void setRightHandSide(const double* b);
  bool hasRightHandSide() const;
  // L·D·L' -= c·c' for c with `count` (<= 4) non-zeros at unknowns `rows` (the
  // caller's numbering, distinct), and b += delta_b at the same unknowns: y is
  // updated along the same path (cholmod_updown_solve).
  SparseLdlDowndate downdate(const int* rows, const double* c, const double* delta_b, int count);
  // x = (L·D·L')^-1 b for the kept b: x = P'·L'^-1·D^-1·y, one backward pass.
  void solveKept(double* x);
  // x = (L·D·L')^-1 b for another b (x and b may not alias); the kept one stays.
  void solve(const double* b, double* x);
  // Subtrees of the elimination tree that the last backward pass ran as tasks
  // of their own (0: it ran on one thread).
  std::int64_t lastBackwardTasks() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace perigrain
