// The horizon's offsets as the layouts' evaluate-once sweeps need them, built
// once per layout: the constants of each forward offset f (the bond j -> j + xi_f
// that the sweeps evaluate at its owner j), and where the offset-major sweep
// finds each canonical k that a node accumulates.
#pragma once
#include <array>
#include <cstddef>

#include "kernel/grid.hpp"
#include "kernel/horizon.hpp"
#include "kernel/kernel_view.hpp"

namespace perigrain {

struct SweepPlan {
  static constexpr int kMaxForward = KernelView::kMaxOffsets / 2;
  int F = 0;      // forward offsets
  int reach = 0;  // ceil(m): rows below a node that its backward bonds reach
  // Per forward index f (canonical k = F + f).
  std::array<int, kMaxForward> ox{}, oy{}, shell{};
  std::array<std::ptrdiff_t, kMaxForward> delta{};
  std::array<double, kMaxForward> xi_x{}, xi_y{}, len{}, inv_len{};
  // Per canonical k: where node i finds the bond it accumulates. Backward k reads
  // the fm and y of forward index F-1-k at the partner (row dy = oy_k <= 0, column
  // dx = ox_k); forward k reads its own row's entry of index k-F.
  std::array<int, 2 * kMaxForward> src_f{}, src_dy{}, src_dx{};

  // Throws std::invalid_argument unless the sweeps can take (sd, h): ghosts that
  // hold the whole horizon (every bond of a box node ends inside the padded
  // arrays) and at most kMaxForward forward offsets (m <= 8).
  SweepPlan(const Subdomain& sd, const HorizonStencil& h);
};

}  // namespace perigrain
