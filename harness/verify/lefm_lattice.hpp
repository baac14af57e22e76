// Crack initiation on the homogeneous square lattice under loadings that the
// driver's grips (clamped, u_y prescribed) do not give, for the LEFM checks of
// `perigrain verify`:
//  - a tall single-edge-notched strip under uniform end traction (free end
//    rotation: the loading of Tada's F(a/W)),
//  - a square cell around a semi-infinite crack with the anisotropic mode-I
//    K-field prescribed on its outer layers (a "boundary layer": the tip sees K
//    and nothing else, so the K at which it breaks is a property of the tip).
// Both are solved as the event solver solves a run (sequentially linear: the
// linearised bond model, exact sparse factor downdated per break, the single
// most critical bond broken per solve; harness/solvers/event/event_solver.hpp),
// in units dx = 1, E = 1, G = 1 (the model is linear: only ratios matter).
#pragma once
#include <vector>

#include "harness/verify/verify_elastic.hpp"

namespace perigrain::verify {

// Mode-I near-tip field of a plane anisotropic sheet with S16 = S26 = 0 (Sih,
// Paris & Irwin, Int. J. Fract. Mech. 1:189, 1965), compliances from the cubic
// lattice moduli: S11 = S22 = C11/(C11^2 - C12^2), S12 = -C12/(C11^2 - C12^2),
// S66 = 1/C66. The crack lies along -x from the origin.
class AnisotropicKField {
 public:
  explicit AnisotropicKField(const CubicModuli& c);
  // Displacement (ux, uy) at (x, y) for K_I = 1.
  void displacement(double x, double y, double& ux, double& uy) const;
  // G = K^2 / E_eff: 1/E_eff = sqrt(S11 S22 / 2)·sqrt(sqrt(S22/S11) + (2 S12 + S66)/(2 S11)).
  double effectiveModulus() const { return e_eff_; }

 private:
  double s11_ = 0, s12_ = 0, s22_ = 0, s66_ = 0, e_eff_ = 0;
  double b1_ = 0, b2_ = 0;  // the roots mu_j = i·b_j of S11 mu^4 + (2 S12 + S66) mu^2 + S22 = 0
};

struct LatticeEvent {
  double lambda = 0;   // load factor at which this bond reaches s0 (unit load: traction 1 or K = 1)
  double x = 0, y = 0; // the bond's midpoint relative to the notch tip, in dx
};

struct LatticeFracture {
  std::vector<LatticeEvent> events;
  double first = 0;        // lambda of the first break (exact for the linearised lattice)
  double peak = 0;         // the largest lambda of the sequence (the quasi-static peak)
  int peak_event = 0;      // index of the event that set it
  double energy = 0;       // (1/2) f·u of the intact lattice at unit load (Irwin-Kies)
  int nodes = 0, bonds = 0;
};

struct SentTractionSpec {
  int nx = 60, ny = 180;   // W = nx dx, H = ny dx (ny even: the notch line lies between two rows)
  int notch = 18;          // a = notch·dx, cut from x = 0 along y = (ny/2) dx (the driver's line cut)
  double m = 3.0;
  int max_events = 0;      // 0: elastic solve only (energy, first break)
  double stop_fraction = 0.8;  // stop once lambda < this × peak (unstable growth under load control)
};

// Uniform traction sigma = 1 on the top and bottom node rows (force dx per node
// per unit thickness), free to rotate; rigid modes removed by pinning (x, y) of
// one node and x of a second on the right edge at y = H/4 and 3H/4 (the load is
// self-equilibrated, so the pins carry no force).
LatticeFracture sentUniformTraction(const SentTractionSpec& spec);

// The (2 half) x (2 half) cell, crack from the left edge to its centre along a
// line between two rows, the K_I = 1 field of the lattice's moduli prescribed
// (both components) on the outer ceil(m) layers.
LatticeFracture kFieldInitiation(int half, double m, int max_events);

// Tada's F(a/W) for SENT with free end rotation (reference-notes).
double tadaSentF(double x);

}  // namespace perigrain::verify
