// Exact elastic constants of the discrete bond family on the square grid (the
// lattice sum of reference-notes), used to normalise stresses and to derive the
// sample's lowest mode: the grid is cubic, so these differ from the continuum
// values of Eq. 4 by a few percent at m = 3.
#pragma once
#include "kernel/horizon.hpp"

namespace perigrain {

struct LatticeModuli {
  double c1111 = 0;  // C_xxxx = C_yyyy
  double c1122 = 0;  // C_xxyy
  // Young's modulus along a grid axis under uniaxial stress, and Poisson's ratio.
  double youngAxial() const { return c1111 - c1122 * c1122 / c1111; }
  double poissonAxial() const { return c1122 / c1111; }
};

// C_ijkl = (c/2)·sum_j V_j·|xi_j|·n_i n_j n_k n_l with V_j = dx^2 (unit thickness).
inline LatticeModuli latticeModuli(const HorizonStencil& h, double micro_modulus) {
  LatticeModuli L;
  const double dx = h.dx();
  for (int k = 0; k < h.size(); ++k) {
    const double len = h.length(k), nx = h.xiX(k) / len, ny = h.xiY(k) / len;
    L.c1111 += 0.5 * micro_modulus * dx * dx * len * nx * nx * nx * nx;
    L.c1122 += 0.5 * micro_modulus * dx * dx * len * nx * nx * ny * ny;
  }
  return L;
}

}  // namespace perigrain
