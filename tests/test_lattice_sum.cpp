// The effective modulus of the discrete lattice against the exact lattice sum
// C_ijkl = (c/2)·sum_j V_j·|xi_j|·n_i n_j n_k n_l (reference-notes): the square
// grid is cubic, not isotropic, so the continuum E of Eq. 4 is only approached.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "kernel/bond_physics.hpp"
#include "kernel/force_kernel.hpp"
#include "layouts/grid_stencil_layout.hpp"
#include "tests/sample_builder.hpp"

namespace perigrain {
namespace {

struct LatticeModuli {
  double c1111 = 0, c1122 = 0;
};

// The sum over the horizon family, written out here from the formula (not
// taken from the kernel): V_j = dx^2, xi = (ox, oy)·dx.
LatticeModuli latticeSum(double m, double dx, double c) {
  LatticeModuli L;
  const int g = static_cast<int>(std::ceil(m));
  for (int oy = -g; oy <= g; ++oy)
    for (int ox = -g; ox <= g; ++ox) {
      if ((ox == 0 && oy == 0) || ox * ox + oy * oy > m * m + 1e-9) continue;
      const double len = std::hypot(ox, oy) * dx, nx = ox * dx / len, ny = oy * dx / len;
      L.c1111 += 0.5 * c * dx * dx * len * nx * nx * nx * nx;
      L.c1122 += 0.5 * c * dx * dx * len * nx * nx * ny * ny;
    }
  return L;
}

class LatticeSum : public ::testing::TestWithParam<double> {};

// Uniaxial strain u = (eps·x, 0): in the interior rows, the x-force the left
// boundary band needs to be held (its nodes miss their bonds to x < 0) is the
// traction sigma_xx·dx carried through each row; sigma_xx/eps = C_1111.
TEST_P(LatticeSum, UniaxialStrainModulusAlongXMatchesLatticeSum) {
  const double m = GetParam(), dx = 0.05, E = 1.0, eps = 1e-7;
  testing::TestSampleOptions o{.nx = 50, .ny = 40, .dx = dx, .m = m};
  auto s = testing::makeTestSample(o);
  MaterialModel mat;
  mat.matrix = {E, 1.0, 1.0};
  mat.grain = mat.matrix;
  BondPhysics physics(mat, dx, m * dx);
  GridStencilLayout layout(LayoutInputs{s.sd, s.horizon, s.nodes, s.notch});
  BondState state = makeInitialBondState(layout, s.nodes, s.notch);
  for (int ly = 0; ly < s.sd.ny; ++ly)
    for (int lx = 0; lx < s.sd.nx; ++lx) s.nodes.ux[s.sd.index(lx, ly)] = eps * s.sd.positionX(lx);
  computeForcesAndDamage(layout, physics, s.nodes, state, NodeBox::owned(s.sd));

  const LatticeModuli L = latticeSum(m, dx, physics.constants(BondClass::Matrix).c);
  const int g = s.sd.ghost;
  for (int ly = g; ly < s.sd.ny - g; ++ly) {
    double row_force = 0;
    for (int lx = 0; lx < g; ++lx) row_force += s.nodes.fx[s.sd.index(lx, ly)];
    const double modulus = row_force / dx / eps;
    EXPECT_NEAR(modulus, L.c1111, 1e-4 * L.c1111) << "row " << ly;  // far inside the 0.5% asked for
  }
  // The continuum plane-stress value C11 = E/(1 - nu^2) = 9E/8 is approached
  // but not met by the discrete family: report the gap, and check it is a few %.
  const double continuum = E / (1 - kPoissonRatio * kPoissonRatio);
  std::printf("m = %.2f: lattice C1111 = %.6f, C1122 = %.6f, continuum C11 = %.6f (%.2f%%), E_x = %.6f\n", m, L.c1111,
              L.c1122, continuum, 100 * (L.c1111 / continuum - 1), L.c1111 - L.c1122 * L.c1122 / L.c1111);
  EXPECT_LT(std::abs(L.c1111 / continuum - 1), 0.20);  // 5.3% at m = 3, 18% at m = 2
}

INSTANTIATE_TEST_SUITE_P(Horizons, LatticeSum, ::testing::Values(3.0, 2.0, 4.0, 3.5));

}  // namespace
}  // namespace perigrain
