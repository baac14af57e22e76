// Static linear-elastic solves on the discrete lattice, for `perigrain verify`:
// the stiffness operator is the kernel's own force pass (computeForcesAndDamage
// over GridStencilLayout) applied to tiny displacements, so every number below
// measures the kernel, not a re-implementation of it. Cells may be periodic in x
// and/or y (ghost layers filled with periodic images plus the macroscopic
// strain), and may have grips (u_y prescribed, u_x free, as in the driver).
#pragma once
#include <array>
#include <cstdint>
#include <functional>
#include <vector>

#include "kernel/grid.hpp"
#include "kernel/horizon.hpp"
#include "kernel/materials.hpp"

namespace perigrain::verify {

// Exact elastic constants of the bond family on the square grid (plane, unit
// thickness), C_ijkl = (c/2)·sum_j V_j·|xi_j|·n_i n_j n_k n_l (reference-notes):
// C11 = C_xxxx, C12 = C_xxyy, C66 = C_xyxy. Bond-based (central-force) lattices
// obey the Cauchy relation C66 = C12; the grid is cubic, so the shear modulus on
// the axes (C66) differs from the one at 45° ((C11 - C12)/2).
struct CubicModuli {
  double c11 = 0, c12 = 0, c66 = 0;
  double youngAxial() const { return c11 - c12 * c12 / c11; }  // uniaxial stress along x (sigma_yy = 0)
  double poissonAxial() const { return c12 / c11; }
  double bulk() const { return 0.5 * (c11 + c12); }        // 2D bulk modulus (exact for cubic symmetry)
  double shear45() const { return 0.5 * (c11 - c12); }     // = E_x / (2 (1 + nu_x))
  double anisotropy() const { return 2.0 * c66 / (c11 - c12); }  // 1 for an isotropic sheet
};
// Written out from the formula over integer offsets |o| <= m (m + 1e-9 as the
// horizon family's own rule), independent of HorizonStencil.
CubicModuli squareLatticeModuli(double m, double E);
// Continuum bond-based PD in 2D plane stress (Eq. 4, nu = 1/3): C11 = 9E/8, C12 = C66 = 3E/8.
CubicModuli continuumModuli(double E);

// Energy released per unit length when every bond crossing a straight line of
// unit normal n breaks at s0: sum over bond pairs of (number crossing per unit
// length = |o·n|/dx) × (1/2) k s0^2 |xi| (reference-notes), in units of G (Eq. 6).
double lineFractureEnergyFactor(double m, double nx, double ny);

struct CellSpec {
  int nx = 40, ny = 40;
  double dx = 0.05, m = 3.0;
  bool periodic_x = false, periodic_y = false;
  int grip_rows = 0;   // rows at the bottom and at the top with u_y prescribed
  Notch notch{};       // cuts bonds (from x = 0 of the owned grid)
  MaterialModel materials{};
  // phase/grain of owned node (ix, iy); default: all matrix
  std::function<std::pair<std::uint8_t, std::int32_t>(int, int)> phase_of;
};

struct ElasticResult {
  double sxx = 0, syy = 0, sxy = 0;  // mean stress (virial over the nominal area nx·ny·dx²)
  double eyy_measured = 0;           // (mean u_y top row - bottom row)/((ny-1)dx), for free-y plates
  double grip_force = 0;             // mean of the forces on the two grips (y), per unit thickness
  double energy = 0;                 // elastic energy of the intact bonds (kernel's elasticEnergy)
  int cg_iterations = 0;
  double residual = 0;               // final ||r|| / ||b||
  std::int64_t kernel_passes = 0;
};

// Equilibrium under macroscopic strain (exx, eyy) applied through the periodic
// images (and, for grips, u_y = eyy·(y - H/2) on the grip rows).
ElasticResult solveElastic(const CellSpec& spec, double exx, double eyy, double tol = 1e-10, int max_iter = 20000);

// Sum of |xi| over the bonds of each class (BondClass order): the phase fractions
// as the kernel sees them (interface bonds take E = min(Eg, Em)).
std::array<double, 4> bondClassWeights(const CellSpec& spec);

// Largest eigenvalue of M^-1 K (power iteration on the kernel's force pass) of a
// free plate: Verlet is stable for dt < 2/sqrt(lambda_max).
double maxEigenvalue(const CellSpec& spec, int iterations = 400);

struct VerletEnergyTrace {
  std::vector<double> step, energy;  // total energy / initial
  bool blew_up = false;
  double dt_crit_sa = 0;             // the kernel's Silling–Askari bound
};
// Undamped Verlet on a free plate from a random displacement field, dt = factor·dt_SA.
VerletEnergyTrace verletEnergy(const CellSpec& spec, double dt_factor, int steps, std::uint64_t seed = 3);

// Damped Verlet from rest after a grip jump to strain e; steps until kinetic
// energy < tol × elastic energy (two checks in a row, every 10 steps).
std::int64_t stepsToEquilibrium(const CellSpec& spec, double damping_fraction, double tol, std::int64_t max_steps);

// A straight cut separating a strip of a periodic cell: every bond crossing the
// lines y = y0 and y = y0 + L/2 (angle 0) or x - y = c and x - y = c + L/2... (45°)
// breaks when the strip is displaced rigidly by `opening` normal to the lines.
// Returns the released energy per unit length of crack (kernel's break counts
// × (1/2)k s0^2|xi|), in units of G.
double separationEnergyFactor(int n, double m, bool diagonal);

}  // namespace perigrain::verify
