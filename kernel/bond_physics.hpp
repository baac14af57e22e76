// The physics of one bond, written once. Every layout and every solver calls
// these; equation numbers refer to the paper (../shared/000_53e523199b3d74ff.txt).
//
// Arithmetic contract: the project builds with -ffp-contract=off and no
// fast-math, so these expressions round exactly as written; the one fused
// multiply-add is spelled std::fma. Each function is symmetric under
// (y -> -y), which is why a bond evaluated from either end gives the same bits.
#pragma once
#include <cmath>
#include <numbers>

namespace perigrain {

// Poisson ratio of bond-based peridynamics in 2D (plane stress): fixed at 1/3 (paper, Sec. 2).
inline constexpr double kPoissonRatio = 1.0 / 3.0;

// Eq. 4: E = c·pi·h^3·(1 - nu)/6  =>  c = 6E / (pi h^3 (1 - nu)) = 9E/(pi h^3) for nu = 1/3.
constexpr double microModulus(double E, double horizon) {
  return 6.0 * E / (std::numbers::pi * horizon * horizon * horizon * (1.0 - kPoissonRatio));
}

// Eq. 6: G = 9 E h s0^2 / (4 pi)  =>  s0 = sqrt(4 pi G / (9 E h)).
inline double criticalStretch(double E, double G, double horizon) {
  return std::sqrt(4.0 * std::numbers::pi * G / (9.0 * E * horizon));
}

// Inverse of Eq. 6, for checks and for the energy bookkeeping.
constexpr double fractureEnergy(double E, double s0, double horizon) {
  return 9.0 * E * horizon * s0 * s0 / (4.0 * std::numbers::pi);
}

// Eq. 7: k = c·(dx)^4 (micro-modulus times the two nodal volumes dx^2, unit thickness).
constexpr double bondStiffness(double c, double dx) { return c * dx * dx * dx * dx; }

// Eq. 7: m_i = (dx)^2·rho(x_i).
constexpr double nodeMass(double density, double dx) { return density * dx * dx; }

// Toughness of a phase, K = sqrt(E·G) (paper, Sec. 2).
inline double toughness(double E, double G) { return std::sqrt(E * G); }

// One component of the deformed bond vector y = xi + eta from node i to node j,
// eta = u_j - u_i (Eq. 2). Written as xi + (u_j - u_i): seen from j, the same bond
// gives -xi + (u_i - u_j), the exact negation (IEEE negation commutes with + and -).
constexpr double deformedComponent(double xi, double u_i, double u_j) { return xi + (u_j - u_i); }

// Deformed bond length r = |xi + eta|, from the deformed bond vector y = xi + eta.
// Always inlined, like bondResponse: a call left inside a sweep loop keeps it scalar.
[[gnu::always_inline]] inline double deformedLength(double yx, double yy) { return std::sqrt(std::fma(yx, yx, yy * yy)); }

// Eq. 2: s = (|xi + eta| - |xi|)/|xi|, as (r - |xi|)·(1/|xi|). |xi| is computed by
// deformedLength() of the reference vector itself (HorizonStencil::length), so an
// undeformed or rigidly translated bond has r == |xi| and s == 0 exactly.
constexpr double bondStretch(double r, double len0, double inv_len0) { return (r - len0) * inv_len0; }

// Eq. 5: a bond is broken for good once its stretch reaches s0. The decision
// depends only on the bond's own stretch, so both ends (and every rank that
// holds a copy) decide alike, whatever the visit order.
constexpr bool bondBreaks(double s, double s0) { return s >= s0; }

// Eq. 1, 3 and 7: the force on node i from an intact bond is k·s·(y/r); this is
// the scalar fm = k·s/r that multiplies y. One division.
constexpr double bondForceOverLength(double k, double s, double r) { return k * s / r; }

// What a bond does under its deformed vector y: stretch s (Eq. 2) and the scalar
// fm = k·s/r (Eq. 1, 3, 7) with which it pulls on y's tail, f_i = fm·y.
struct BondResponse {
  double s, fm;
};

// THE evaluation of an intact bond, for every pass and layout: from y and the
// constants of its offset (|xi|, 1/|xi|) and class (k): r = sqrt(y·y) (IEEE),
// s = (r - |xi|)/|xi|, fm = k·s/r. Symmetric under y -> -y. Always inlined:
// the sweeps' loops vectorise only with it inside them.
[[gnu::always_inline]] inline BondResponse bondResponse(double yx, double yy, double len0, double inv_len0, double k) {
  const double r = deformedLength(yx, yy);
  const double s = bondStretch(r, len0, inv_len0);
  return {s, bondForceOverLength(k, s, r)};
}

// Elastic energy stored in one bond (reference-notes): w = (1/2) k s^2 |xi|.
constexpr double bondEnergy(double k, double s, double len0) { return 0.5 * k * s * s * len0; }

}  // namespace perigrain
