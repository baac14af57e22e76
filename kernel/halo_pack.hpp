// Halo pack/unpack: the ghost rows and columns of ux, uy that a neighbouring
// subdomain needs, copied to and from one contiguous buffer. kernel/ never
// calls MPI: harness/ sends the buffer. Node fields are the same padded SoA
// arrays in every layout, so the layout only supplies the subdomain; the
// template keeps the call sites layout-generic like the rest of the kernel.
//
// Exchange in two phases so corners arrive without diagonal messages: first
// left/right (owned rows only), then bottom/top over the full padded width
// (which then carries the corner ghosts received in the first phase).
// Buffer format: the box's ux row by row, then its uy row by row (2·area doubles).
#pragma once
#include <algorithm>
#include <cstddef>

#include "kernel/bond_layout.hpp"
#include "kernel/grid.hpp"

namespace perigrain {

enum class HaloSide { Left = 0, Right = 1, Bottom = 2, Top = 3 };

// Owned nodes a neighbour on `side` needs (what this subdomain sends).
inline NodeBox haloSendBox(const Subdomain& sd, HaloSide side) {
  const int g = sd.ghost;
  switch (side) {
    case HaloSide::Left: return {0, std::min(g, sd.nx), 0, sd.ny};
    case HaloSide::Right: return {std::max(sd.nx - g, 0), sd.nx, 0, sd.ny};
    case HaloSide::Bottom: return {-g, sd.nx + g, 0, std::min(g, sd.ny)};
    case HaloSide::Top: return {-g, sd.nx + g, std::max(sd.ny - g, 0), sd.ny};
  }
  return {};
}

// Ghost nodes filled from the neighbour on `side` (what this subdomain receives).
inline NodeBox haloRecvBox(const Subdomain& sd, HaloSide side) {
  const int g = sd.ghost;
  switch (side) {
    case HaloSide::Left: return {-g, 0, 0, sd.ny};
    case HaloSide::Right: return {sd.nx, sd.nx + g, 0, sd.ny};
    case HaloSide::Bottom: return {-g, sd.nx + g, -g, 0};
    case HaloSide::Top: return {-g, sd.nx + g, sd.ny, sd.ny + g};
  }
  return {};
}

inline std::size_t haloDoubles(const NodeBox& b) {
  return b.empty() ? 0 : 2 * static_cast<std::size_t>(b.lx1 - b.lx0) * static_cast<std::size_t>(b.ly1 - b.ly0);
}

// Copies ux, uy of `box` (local coordinates, ghosts allowed) into buf; returns
// the doubles written (haloDoubles(box)).
template <BondLayout L>
std::size_t packHalo(const L& layout, const NodeFields& nodes, NodeBox box, double* buf) {
  if (box.empty()) return 0;
  const Subdomain& sd = layout.subdomain();
  const std::size_t w = static_cast<std::size_t>(box.lx1 - box.lx0), area = w * (box.ly1 - box.ly0);
  for (int ly = box.ly0; ly < box.ly1; ++ly) {
    const std::size_t src = sd.index(box.lx0, ly), dst = static_cast<std::size_t>(ly - box.ly0) * w;
    std::copy_n(nodes.ux.data() + src, w, buf + dst);
    std::copy_n(nodes.uy.data() + src, w, buf + area + dst);
  }
  return 2 * area;
}

// The inverse: writes ux, uy of `box` from buf; returns the doubles read.
template <BondLayout L>
std::size_t unpackHalo(const L& layout, NodeFields& nodes, NodeBox box, const double* buf) {
  if (box.empty()) return 0;
  const Subdomain& sd = layout.subdomain();
  const std::size_t w = static_cast<std::size_t>(box.lx1 - box.lx0), area = w * (box.ly1 - box.ly0);
  for (int ly = box.ly0; ly < box.ly1; ++ly) {
    const std::size_t dst = sd.index(box.lx0, ly), src = static_cast<std::size_t>(ly - box.ly0) * w;
    std::copy_n(buf + src, w, nodes.ux.data() + dst);
    std::copy_n(buf + area + src, w, nodes.uy.data() + dst);
  }
  return 2 * area;
}

}  // namespace perigrain
