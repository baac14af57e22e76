// The halo of ux, uy between subdomains, packed for the MPI exchange (kernel/
// never calls MPI: harness/ sends the buffers): one message per neighbour, all
// eight neighbours (dx, dy) in {-1, 0, 1}^2 at once, so that the corner ghosts
// come straight from the diagonal neighbour. Node fields are the
// same padded SoA arrays in every layout, so only the subdomain matters.
// Buffer format: the box's ux row by row, then its uy row by row (2·area doubles).
#pragma once
#include <algorithm>
#include <cstddef>
#include <utility>

#include "kernel/bond_layout.hpp"
#include "kernel/grid.hpp"

namespace perigrain {

// Towards the neighbour in direction (dx, dy): the owned nodes it needs (send)
// and the ghosts of this subdomain it fills (recv), in local coordinates.
struct HaloBoxes {
  NodeBox send, recv;
};

inline HaloBoxes haloBoxes(const Subdomain& sd, int dx, int dy) {
  const int g = sd.ghost;
  // The columns (rows) along one axis: the g owned ones next to the neighbour,
  // the g ghost ones beyond them, or all owned ones when the neighbour is level.
  auto range = [g](int d, int n, bool send) -> std::pair<int, int> {
    if (d < 0) return send ? std::pair{0, g} : std::pair{-g, 0};
    if (d > 0) return send ? std::pair{n - g, n} : std::pair{n, n + g};
    return {0, n};
  };
  const auto [sx0, sx1] = range(dx, sd.nx, true);
  const auto [sy0, sy1] = range(dy, sd.ny, true);
  const auto [rx0, rx1] = range(dx, sd.nx, false);
  const auto [ry0, ry1] = range(dy, sd.ny, false);
  return {{sx0, sx1, sy0, sy1}, {rx0, rx1, ry0, ry1}};
}

inline std::size_t haloDoubles(const NodeBox& b) {
  return b.empty() ? 0 : 2 * static_cast<std::size_t>(b.lx1 - b.lx0) * static_cast<std::size_t>(b.ly1 - b.ly0);
}

namespace detail {
// Copies ux, uy of the rows of `box` to buf (kPack) or back.
template <bool kPack, class Fields, class Buffer>
std::size_t copyHalo(const Subdomain& sd, Fields& nodes, NodeBox box, Buffer* buf) {
  if (box.empty()) return 0;
  const std::size_t w = static_cast<std::size_t>(box.lx1 - box.lx0), area = w * (box.ly1 - box.ly0);
  for (int ly = box.ly0; ly < box.ly1; ++ly) {
    const std::size_t node = sd.index(box.lx0, ly), at = static_cast<std::size_t>(ly - box.ly0) * w;
    if constexpr (kPack) {
      std::copy_n(nodes.ux.data() + node, w, buf + at);
      std::copy_n(nodes.uy.data() + node, w, buf + area + at);
    } else {
      std::copy_n(buf + at, w, nodes.ux.data() + node);
      std::copy_n(buf + area + at, w, nodes.uy.data() + node);
    }
  }
  return 2 * area;
}
}  // namespace detail

// Copies ux, uy of `box` (local coordinates, ghosts allowed) into buf; returns
// the doubles written (haloDoubles(box)).
inline std::size_t packHalo(const Subdomain& sd, const NodeFields& nodes, NodeBox box, double* buf) {
  return detail::copyHalo<true>(sd, nodes, box, buf);
}

// The inverse: writes ux, uy of `box` from buf; returns the doubles read.
inline std::size_t unpackHalo(const Subdomain& sd, NodeFields& nodes, NodeBox box, const double* buf) {
  return detail::copyHalo<false>(sd, nodes, box, buf);
}

}  // namespace perigrain
