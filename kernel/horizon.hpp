// The horizon family of a node on the regular grid, in the one canonical order
// that every layout sums a node's bonds in.
#pragma once
#include <cstdint>
#include <vector>

namespace perigrain {

// One lattice offset xi = (ox, oy)·dx of the horizon family H(x) (paper, Sec. 2).
struct Offset {
  int ox = 0, oy = 0;
};

// All offsets with |xi| <= m·dx (the rule that gives the paper's 28 neighbours
// and ~14 bonds per node at m = 3; reference-notes: the strict rule < 3dx gives 24).
//
// Canonical order: lexicographic in (oy, ox). That order is antisymmetric:
// offset(2F-1-k) == -offset(k), so the first F offsets are the "backward" half
// (oy < 0, or oy == 0 and ox < 0) and the last F the "forward" half. Each bond
// is owned by the node at its backward end and stored once, at forward index
// f = k - F of its owner. Summing every node's bonds in increasing k is the
// invariant that makes forces bitwise identical across layouts and threads.
class HorizonStencil {
 public:
  HorizonStencil(double horizon_m, double dx);

  double dx() const { return dx_; }
  double horizon() const { return m_ * dx_; }
  int ghostWidth() const { return ghost_; }    // ceil(m): rows/columns a node reaches
  int size() const { return static_cast<int>(offsets_.size()); }  // 2F directed offsets
  int forwardCount() const { return size() / 2; }                 // F

  const Offset& offset(int k) const { return offsets_[k]; }
  bool isForward(int k) const { return k >= forwardCount(); }
  int forwardIndex(int k) const { return isForward(k) ? k - forwardCount() : forwardCount() - 1 - k; }
  int canonicalOfForward(int f) const { return forwardCount() + f; }
  int opposite(int k) const { return size() - 1 - k; }

  // Reference bond vector xi (exact: an integer times dx) and 1/|xi|.
  double xiX(int k) const { return offsets_[k].ox * dx_; }
  double xiY(int k) const { return offsets_[k].oy * dx_; }
  double length(int k) const { return length_[k]; }
  double invLength(int k) const { return inv_length_[k]; }
  // Index of the distinct bond length ("shell") of offset k, for exact energy sums.
  int shell(int k) const { return shell_[k]; }
  int shellCount() const { return static_cast<int>(shell_length_.size()); }
  double shellLength(int s) const { return shell_length_[s]; }

 private:
  double m_, dx_;
  int ghost_;
  std::vector<Offset> offsets_;
  std::vector<double> length_, inv_length_, shell_length_;
  std::vector<int> shell_;
};

}  // namespace perigrain
