#include "harness/verify/verify_elastic.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <memory>
#include <numbers>
#include <random>
#include <stdexcept>

#include "kernel/bond_physics.hpp"
#include "kernel/force_kernel.hpp"
#include "kernel/integrator.hpp"
#include "layouts/grid_stencil_layout.hpp"

namespace perigrain::verify {

CubicModuli squareLatticeModuli(double m, double E) {
  // In units where dx = 1: c = 9E/(pi m^3), V = 1 (C does not depend on dx at fixed m).
  const double c = microModulus(E, m);
  CubicModuli L;
  const int g = static_cast<int>(std::ceil(m));
  for (int oy = -g; oy <= g; ++oy)
    for (int ox = -g; ox <= g; ++ox) {
      if ((ox == 0 && oy == 0) || ox * ox + oy * oy > m * m + 1e-9) continue;
      const double len = std::hypot(ox, oy), nx = ox / len, ny = oy / len;
      L.c11 += 0.5 * c * len * nx * nx * nx * nx;
      L.c12 += 0.5 * c * len * nx * nx * ny * ny;
    }
  L.c66 = L.c12;  // Cauchy relation of central-force lattices: C_xyxy = C_xxyy
  return L;
}

CubicModuli continuumModuli(double E) {
  const double nu = kPoissonRatio, c11 = E / (1.0 - nu * nu);
  return {c11, nu * c11, 0.5 * (1.0 - nu) * c11};
}

double lineFractureEnergyFactor(double m, double nx, double ny) {
  // Per unit length: sum over bonds (pairs) of |o·n|/dx × (1/2) k s0^2 |xi|; with
  // k = c dx^4 (Eq. 7), c = 9E/(pi h^3) (Eq. 4), s0^2 = 4 pi G/(9 E h) (Eq. 6),
  // (1/2) k s0^2 |xi| = 2 G dx |o| / m^4, so G_line/G = (1/m^4)·sum_{all o} |o|·|o·n|
  // (all offsets = twice the pairs, which cancels the 1/2 of pairs). The
  // continuum integral of r·|r cos| over the disk of radius m is m^4: factor 1.
  const double nn = std::hypot(nx, ny);
  nx /= nn;
  ny /= nn;
  const int g = static_cast<int>(std::ceil(m));
  double s = 0;
  for (int oy = -g; oy <= g; ++oy)
    for (int ox = -g; ox <= g; ++ox) {
      if ((ox == 0 && oy == 0) || ox * ox + oy * oy > m * m + 1e-9) continue;
      s += std::hypot(ox, oy) * std::abs(ox * nx + oy * ny);
    }
  return s / (m * m * m * m);
}

namespace {

// A cell: the grid, its layout and bond state, and the ghost filling that makes
// it periodic. The periodic ghosts are declared "inside the global grid" (the
// subdomain is placed at offset ghost in a larger global grid), so the kernel
// treats them exactly like an MPI halo.
class Cell {
 public:
  explicit Cell(const CellSpec& s)
      : spec_(s), h_(s.m, s.dx), g_(h_.ghostWidth()),
        sd_{s.nx + (s.periodic_x ? 2 * g_ : 0), s.ny + (s.periodic_y ? 2 * g_ : 0), s.periodic_x ? g_ : 0,
            s.periodic_y ? g_ : 0, s.nx, s.ny, g_, s.dx},
        nodes_(sd_.paddedSize()), physics_(s.materials, s.dx, s.m * s.dx),
        layout_(LayoutInputs{sd_, h_, nodes_, s.notch}) {  // the stencil layout reads only sd_ and h_
    if (s.periodic_x && s.nx < 2 * g_ + 1) throw std::invalid_argument("periodic cell narrower than the horizon");
    if (s.periodic_y && s.ny < 2 * g_ + 1) throw std::invalid_argument("periodic cell lower than the horizon");
    for (int ly = -g_; ly < s.ny + g_; ++ly)
      for (int lx = -g_; lx < s.nx + g_; ++lx) {
        const std::size_t i = sd_.index(lx, ly);
        int ix = lx, iy = ly;
        if (!image(ix, iy)) continue;  // void
        auto [p, gr] = s.phase_of ? s.phase_of(ix, iy) : std::pair<std::uint8_t, std::int32_t>{kPhaseMatrix, -1};
        nodes_.phase[i] = p;
        nodes_.grain[i] = gr;
        if (iy < s.grip_rows) nodes_.constraint[i] = kGripBottom;
        if (iy >= s.ny - s.grip_rows) nodes_.constraint[i] = kGripTop;
      }
    notch_ = s.notch;
    notch_.y += sd_.y0 * s.dx;  // spec's notch is in owned-grid coordinates
    state_ = makeInitialBondState(layout_, nodes_, notch_);
  }

  // Owned coordinates of the periodic image of (lx, ly); false if it is void.
  bool image(int& lx, int& ly) const {
    if (lx < 0 || lx >= spec_.nx) {
      if (!spec_.periodic_x) return false;
      lx = ((lx % spec_.nx) + spec_.nx) % spec_.nx;
    }
    if (ly < 0 || ly >= spec_.ny) {
      if (!spec_.periodic_y) return false;
      ly = ((ly % spec_.ny) + spec_.ny) % spec_.ny;
    }
    return true;
  }

  // Ghost u = image u + Ebar·(X_ghost - X_image).
  void fillGhosts(std::array<double, 4> e) {
    for (int ly = -g_; ly < spec_.ny + g_; ++ly)
      for (int lx = -g_; lx < spec_.nx + g_; ++lx) {
        if (lx >= 0 && lx < spec_.nx && ly >= 0 && ly < spec_.ny) continue;
        int ix = lx, iy = ly;
        if (!image(ix, iy)) continue;
        const std::size_t i = sd_.index(lx, ly), j = sd_.index(ix, iy);
        const double sx = (lx - ix) * spec_.dx, sy = (ly - iy) * spec_.dx;
        nodes_.ux[i] = nodes_.ux[j] + e[0] * sx + e[1] * sy;
        nodes_.uy[i] = nodes_.uy[j] + e[2] * sx + e[3] * sy;
        nodes_.vx[i] = nodes_.vx[j];
        nodes_.vy[i] = nodes_.vy[j];
      }
  }

  BreakCounts forces(std::array<double, 4> e = {0, 0, 0, 0}) {
    fillGhosts(e);
    ++passes_;
    return computeForcesAndDamage(layout_, physics_, nodes_, state_, NodeBox::owned(sd_));
  }

  bool freeX(std::size_t) const { return true; }
  bool freeY(std::size_t i) const { return nodes_.constraint[i] == kFree; }

  // Mean stress by the virial of the intact bonds seen from the owned nodes
  // (each bond twice, hence 1/2), over the nominal area nx·ny·dx^2.
  std::array<double, 3> virialStress() const {
    double sxx = 0, syy = 0, sxy = 0;
    const double* kt = physics_.stiffnessTable();
    for (int ly = 0; ly < spec_.ny; ++ly)
      for (int lx = 0; lx < spec_.nx; ++lx) {
        const std::size_t i = sd_.index(lx, ly);
        for (int k = 0; k < h_.size(); ++k) {
          if (!bondExists(sd_, h_, nodes_, notch_, i, k)) continue;
          const std::size_t j = static_cast<std::size_t>(static_cast<std::ptrdiff_t>(i) + sd_.delta(h_.offset(k)));
          const double yx = h_.xiX(k) + (nodes_.ux[j] - nodes_.ux[i]);
          const double yy = h_.xiY(k) + (nodes_.uy[j] - nodes_.uy[i]);
          const double r = deformedLength(yx, yy);
          const double s = bondStretch(r, h_.length(k), h_.invLength(k));
          const int cls = static_cast<int>(
              BondPhysics::classify(nodes_.phase[i], nodes_.grain[i], nodes_.phase[j], nodes_.grain[j]));
          const double fm = bondForceOverLength(kt[cls], s, r);
          sxx += 0.5 * fm * yx * h_.xiX(k);
          syy += 0.5 * fm * yy * h_.xiY(k);
          sxy += 0.5 * fm * yx * h_.xiY(k);
        }
      }
    const double a = spec_.nx * spec_.ny * spec_.dx * spec_.dx;
    return {sxx / a, syy / a, sxy / a};
  }

  const CellSpec& spec() const { return spec_; }
  const Subdomain& sd() const { return sd_; }
  const HorizonStencil& horizon() const { return h_; }
  NodeFields& nodes() { return nodes_; }
  const BondPhysics& physics() const { return physics_; }
  const GridStencilLayout& layout() const { return layout_; }
  BondState& state() { return state_; }
  const Notch& notch() const { return notch_; }
  std::int64_t passes() const { return passes_; }
  int ghost() const { return g_; }

 private:
  CellSpec spec_;
  HorizonStencil h_;
  int g_;
  Subdomain sd_;
  NodeFields nodes_;
  BondPhysics physics_;
  GridStencilLayout layout_;
  Notch notch_{};
  BondState state_;
  std::int64_t passes_ = 0;
};

using Field = std::vector<double>;  // 2 per owned node: (x, y) interleaved

struct Operator {
  Cell& cell;
  std::vector<char> free;  // per DOF
  bool null_x, null_y;     // translation null spaces to project out

  std::size_t dofs() const { return 2 * cell.sd().ownedCount(); }
  std::size_t nodeIndex(std::size_t d) const {
    const std::size_t n = d / 2;
    return cell.sd().index(static_cast<int>(n % cell.spec().nx), static_cast<int>(n / cell.spec().nx));
  }
  void project(Field& v) const {
    for (int c = 0; c < 2; ++c) {
      if (!(c == 0 ? null_x : null_y)) continue;
      double s = 0;
      std::size_t n = 0;
      for (std::size_t d = c; d < v.size(); d += 2)
        if (free[d]) s += v[d], ++n;
      if (n)
        for (std::size_t d = c; d < v.size(); d += 2)
          if (free[d]) v[d] -= s / n;
    }
  }
  // Internal forces at the displacement `u` (total), ghosts from Ebar.
  Field force(const Field& u, std::array<double, 4> e) {
    NodeFields& nf = cell.nodes();
    for (std::size_t d = 0; d < u.size(); d += 2) {
      const std::size_t i = nodeIndex(d);
      nf.ux[i] = u[d];
      nf.uy[i] = u[d + 1];
    }
    cell.forces(e);
    Field f(u.size());
    for (std::size_t d = 0; d < u.size(); d += 2) {
      const std::size_t i = nodeIndex(d);
      f[d] = free[d] ? nf.fx[i] : 0.0;
      f[d + 1] = free[d + 1] ? nf.fy[i] : 0.0;
    }
    return f;
  }
  // K·p = -F(p), with p scaled to a tiny amplitude so that the bond response is
  // linear to ~1e-8 (geometric terms ~ |p|/|xi|, rounding of s ~ 1e-16/|s|).
  Field apply(const Field& p) {
    double amax = 0;
    for (double v : p) amax = std::max(amax, std::abs(v));
    if (amax == 0) return Field(p.size(), 0.0);
    const double scale = 1e-7 * cell.spec().dx / amax;
    Field q(p.size());
    for (std::size_t d = 0; d < p.size(); ++d) q[d] = free[d] ? p[d] * scale : 0.0;
    Field f = force(q, {0, 0, 0, 0});
    for (std::size_t d = 0; d < f.size(); ++d) f[d] = -f[d] / scale;
    return f;
  }
};

double dot(const Field& a, const Field& b) {
  double s = 0;
  for (std::size_t i = 0; i < a.size(); ++i) s += a[i] * b[i];
  return s;
}

Operator makeOperator(Cell& cell) {
  Operator op{cell, {}, true, cell.spec().grip_rows == 0};
  op.free.assign(op.dofs(), 1);
  for (std::size_t d = 0; d < op.dofs(); d += 2) {
    const std::size_t i = op.nodeIndex(d);
    if (cell.nodes().phase[i] == kPhaseVoid) op.free[d] = op.free[d + 1] = 0;
    if (!cell.freeY(i)) op.free[d + 1] = 0;
    // A DOF that no bond stiffens (the outer grip row reaches the free material
    // only through the vertical (0, 3) bond, so its u_x has zero stiffness) is a
    // linear mechanism: hold it, which changes nothing in the linear solution.
    const Subdomain& sd = cell.sd();
    const HorizonStencil& h = cell.horizon();
    double sx = 0, sy = 0;
    for (int k = 0; k < h.size(); ++k) {
      if (!bondExists(sd, h, cell.nodes(), cell.notch(), i, k)) continue;
      sx += h.xiX(k) * h.xiX(k);
      sy += h.xiY(k) * h.xiY(k);
    }
    if (sx == 0) op.free[d] = 0;
    if (sy == 0) op.free[d + 1] = 0;
  }
  return op;
}

}  // namespace

ElasticResult solveElastic(const CellSpec& spec, double exx, double eyy, double tol, int max_iter) {
  Cell cell(spec);
  Operator op = makeOperator(cell);
  const Subdomain& sd = cell.sd();
  const double height = spec.ny * spec.dx;
  // Affine start: u = (exx·x, eyy·y); with grips, u_y = eyy·(y - H/2) as in the driver.
  Field u0(op.dofs());
  for (std::size_t d = 0; d < u0.size(); d += 2) {
    const int ix = static_cast<int>((d / 2) % spec.nx), iy = static_cast<int>((d / 2) / spec.nx);
    const double x = (ix + 0.5) * spec.dx, y = (iy + 0.5) * spec.dx;
    u0[d] = exx * x;
    u0[d + 1] = eyy * (y - 0.5 * height);
  }
  const std::array<double, 4> e{exx, 0, 0, eyy};
  Field b = op.force(u0, e);
  op.project(b);
  // Scale of the forces: the stiffness times the affine field itself. An affine
  // field that is already in equilibrium (a periodic homogeneous cell) leaves b at
  // rounding level: nothing to solve.
  const Field ku = op.apply(u0);
  const double scale_norm = std::sqrt(dot(ku, ku));
  // Conjugate gradients on K w = F(u0) (K symmetric positive semi-definite).
  Field w(b.size(), 0.0), r = b, p = r;
  const double bnorm = std::sqrt(dot(b, b));
  double rr = dot(r, r);
  int it = 0;
  const bool trivial = !(bnorm > 1e-12 * scale_norm);
  while (!trivial && it < max_iter && std::sqrt(rr) > tol * bnorm) {
    Field ap = op.apply(p);
    op.project(ap);
    const double pap = dot(p, ap);
    if (!(pap > 0)) break;  // breakdown at rounding level: converged as far as it goes
    const double alpha = rr / pap;
    for (std::size_t d = 0; d < w.size(); ++d) {
      w[d] += alpha * p[d];
      r[d] -= alpha * ap[d];
    }
    const double rr_new = dot(r, r);
    for (std::size_t d = 0; d < p.size(); ++d) p[d] = r[d] + rr_new / rr * p[d];
    rr = rr_new;
    ++it;
  }
  for (std::size_t d = 0; d < w.size(); ++d) u0[d] += w[d];
  Field f = op.force(u0, e);  // true residual of the nonlinear kernel at the solution
  op.project(f);
  ElasticResult res;
  res.cg_iterations = it;
  res.residual = trivial ? 0.0 : std::sqrt(dot(f, f)) / bnorm;
  const auto s = cell.virialStress();
  res.sxx = s[0];
  res.syy = s[1];
  res.sxy = s[2];
  NodeFields& nf = cell.nodes();
  double top = 0, bottom = 0;
  for (int lx = 0; lx < spec.nx; ++lx) {
    top += nf.uy[sd.index(lx, spec.ny - 1)];
    bottom += nf.uy[sd.index(lx, 0)];
  }
  res.eyy_measured = (top - bottom) / spec.nx / ((spec.ny - 1) * spec.dx);
  double fb = 0, ft = 0;
  for (int ly = 0; ly < spec.ny; ++ly)
    for (int lx = 0; lx < spec.nx; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      if (nf.constraint[i] == kGripBottom) fb += nf.fy[i];
      if (nf.constraint[i] == kGripTop) ft -= nf.fy[i];
    }
  res.grip_force = 0.5 * (fb + ft);
  res.energy = elasticEnergy(cell.layout(), cell.physics(), nf, cell.state()).value();
  res.kernel_passes = cell.passes();
  return res;
}

std::array<double, 4> bondClassWeights(const CellSpec& spec) {
  Cell cell(spec);
  const Subdomain& sd = cell.sd();
  const HorizonStencil& h = cell.horizon();
  const NodeFields& nf = cell.nodes();
  std::array<double, 4> w{};
  const Notch none{};
  for (int ly = 0; ly < spec.ny; ++ly)
    for (int lx = 0; lx < spec.nx; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      for (int k = h.forwardCount(); k < h.size(); ++k) {
        if (!bondExists(sd, h, nf, none, i, k)) continue;
        const std::size_t j = static_cast<std::size_t>(static_cast<std::ptrdiff_t>(i) + sd.delta(h.offset(k)));
        w[static_cast<int>(BondPhysics::classify(nf.phase[i], nf.grain[i], nf.phase[j], nf.grain[j]))] += h.length(k);
      }
    }
  return w;
}

double maxEigenvalue(const CellSpec& spec, int iterations) {
  Cell cell(spec);
  Operator op = makeOperator(cell);
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> uni(-1.0, 1.0);
  Field v(op.dofs());
  for (auto& x : v) x = uni(rng);
  double lambda = 0;
  const double mass = cell.physics().nodeMassOf(kPhaseMatrix);
  for (int it = 0; it < iterations; ++it) {
    const double n = std::sqrt(dot(v, v));
    for (auto& x : v) x /= n;
    Field kv = op.apply(v);
    lambda = dot(v, kv) / mass;  // Rayleigh quotient of M^-1 K (uniform mass)
    v = std::move(kv);
  }
  return lambda;
}

VerletEnergyTrace verletEnergy(const CellSpec& spec, double dt_factor, int steps, std::uint64_t seed) {
  Cell cell(spec);
  NodeFields& nf = cell.nodes();
  const Subdomain& sd = cell.sd();
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uni(-1.0, 1.0);
  const double amp = 1e-4 * spec.dx;  // far below s0: no bond breaks
  for (int ly = 0; ly < spec.ny; ++ly)
    for (int lx = 0; lx < spec.nx; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      nf.ux[i] = amp * uni(rng);
      nf.uy[i] = amp * uni(rng);
    }
  VerletEnergyTrace t;
  cell.forces();
  t.dt_crit_sa = criticalTimeStep(cell.layout(), cell.physics(), nf, cell.state());
  const VerletParameters p{dt_factor * t.dt_crit_sa, 0.0};
  auto energy = [&] {
    cell.fillGhosts({0, 0, 0, 0});
    return elasticEnergy(cell.layout(), cell.physics(), nf, cell.state()).value() +
           kineticEnergy(nf, cell.physics(), sd).value();
  };
  const double e0 = energy();
  const NodeBox owned = NodeBox::owned(sd);
  for (int s = 1; s <= steps; ++s) {
    verletFirstHalf(nf, cell.physics(), sd, owned, p);
    cell.forces();
    verletSecondHalf(nf, cell.physics(), sd, owned, p);
    if (s % 5 == 0 || s == steps) {
      const double e = energy() / e0;
      t.step.push_back(s);
      t.energy.push_back(e);
      if (!std::isfinite(e) || e > 10.0) {
        t.blew_up = true;
        break;
      }
    }
  }
  return t;
}

std::int64_t stepsToEquilibrium(const CellSpec& spec, double damping_fraction, double tol, std::int64_t max_steps) {
  Cell cell(spec);
  NodeFields& nf = cell.nodes();
  const Subdomain& sd = cell.sd();
  const double height = spec.ny * spec.dx, e = 1e-6;
  for (int ly = 0; ly < spec.ny; ++ly)
    for (int lx = 0; lx < spec.nx; ++lx) nf.uy[sd.index(lx, ly)] = e * ((ly + 0.5) * spec.dx - 0.5 * height);
  cell.forces();
  const double dt = 0.7 * criticalTimeStep(cell.layout(), cell.physics(), nf, cell.state());
  // The driver's damping (harness/sample/sample.cpp deriveConstants): gamma = 2 zeta omega_1,
  // omega_1 = pi sqrt(E_axial/rho)/H, the lowest longitudinal mode of the clamped sample.
  const double ea = squareLatticeModuli(spec.m, spec.materials.matrix.E).youngAxial();
  const double omega1 = std::numbers::pi * std::sqrt(ea / spec.materials.matrix.density) / height;
  const VerletParameters p{dt, 2.0 * damping_fraction * omega1};
  const NodeBox owned = NodeBox::owned(sd);
  int hits = 0;
  for (std::int64_t s = 1; s <= max_steps; ++s) {
    verletFirstHalf(nf, cell.physics(), sd, owned, p);
    cell.forces();
    verletSecondHalf(nf, cell.physics(), sd, owned, p);
    if (s % 10 == 0) {
      const double ke = kineticEnergy(nf, cell.physics(), sd).value();
      const double u = elasticEnergy(cell.layout(), cell.physics(), nf, cell.state()).value();
      hits = ke <= tol * u ? hits + 1 : 0;
      if (hits >= 2) return s;
    }
  }
  return -1;
}

double separationEnergyFactor(int n, double m, bool diagonal) {
  CellSpec s;
  s.nx = s.ny = n;
  s.dx = 1.0 / n;
  s.m = m;
  s.periodic_x = s.periodic_y = true;
  s.materials.matrix = {1.0, 1e-4, 1.0};
  s.materials.grain = s.materials.matrix;
  Cell cell(s);
  const double delta = 2.0 * s.dx;  // every crossing bond stretches far past s0 (>= 0.3 at m <= 3)
  const double nrm_x = diagonal ? std::numbers::sqrt2 / 2 : 0.0, nrm_y = diagonal ? -std::numbers::sqrt2 / 2 : 1.0;
  NodeFields& nf = cell.nodes();
  // Two lines per period (at t = n/4 - 1/2 and 3n/4 - 1/2 in index units, t = iy or
  // ix - iy): u jumps by delta·n across each; the periodic shift carries 2·delta·n.
  for (int iy = 0; iy < n; ++iy)
    for (int ix = 0; ix < n; ++ix) {
      // Unwrapped t: the lines repeat every n/2 in t, so no other jump sits inside the cell.
      const int t = diagonal ? ix - iy : iy;
      const double jumps = std::floor((t - (n / 4 - 0.5)) / (0.5 * n)) + 1.0;
      const std::size_t i = cell.sd().index(ix, iy);
      nf.ux[i] = jumps * delta * nrm_x;
      nf.uy[i] = jumps * delta * nrm_y;
    }
  const double j = 2.0 * delta / (n * s.dx);
  // Periodic shift: x -> x + L crosses both lines (diagonal only), y -> y + L crosses
  // both lines upward (rows) or, for t = ix - iy, backward.
  std::array<double, 4> e{};
  if (diagonal) e = {j * nrm_x, -j * nrm_x, j * nrm_y, -j * nrm_y};
  else e = {0, 0, 0, j};
  const BreakCounts c = cell.forces(e);
  const double released = c.releasedEnergy(cell.physics(), cell.horizon());
  const double crack_length = 2.0 * n * s.dx * (diagonal ? std::numbers::sqrt2 : 1.0);
  return released / crack_length / s.materials.matrix.G;
}

}  // namespace perigrain::verify
