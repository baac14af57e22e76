// Sequentially linear fracture of the homogeneous lattice under end traction
// (SENT) and under a prescribed K-field (boundary layer); see lefm_lattice.hpp.
#include "harness/verify/lefm_lattice.hpp"

#include <cmath>
#include <complex>
#include <limits>
#include <numbers>
#include <stdexcept>

#include "harness/solvers/event/event_solver.hpp"
#include "kernel/bond_physics.hpp"
#include "kernel/grid.hpp"
#include "kernel/horizon.hpp"

namespace perigrain::verify {

namespace {

using cplx = std::complex<double>;

// A lattice problem: which node components are prescribed (and to what, at unit
// load), the external forces at unit load, the notch.
struct Problem {
  int nx = 0, ny = 0;
  double m = 3.0;
  Notch notch{};
  double tip_x = 0, tip_y = 0;
  std::vector<char> fix_x, fix_y;   // component prescribed
  std::vector<double> ux, uy;       // its value at unit load
  std::vector<double> fx, fy;       // external force at unit load (free components)
  std::size_t index(int ix, int iy) const { return static_cast<std::size_t>(iy) * nx + ix; }
  void allocate() {
    const std::size_t n = static_cast<std::size_t>(nx) * ny;
    fix_x.assign(n, 0);
    fix_y.assign(n, 0);
    ux.assign(n, 0.0);
    uy.assign(n, 0.0);
    fx.assign(n, 0.0);
    fy.assign(n, 0.0);
  }
};

LatticeFracture solveEvents(const Problem& p, int max_events, double stop_fraction) {
  const HorizonStencil h(p.m, 1.0);
  const int nk = h.size(), nf = h.forwardCount();
  const std::size_t nn = static_cast<std::size_t>(p.nx) * p.ny;
  // Unknowns in row-major order (the factor's METIS ordering does the rest).
  std::vector<NodeDofs> dofs(nn);
  std::int32_t next = 0;
  for (std::size_t i = 0; i < nn; ++i) {
    if (!p.fix_x[i]) dofs[i].x = next++;
    if (!p.fix_y[i]) dofs[i].y = next++;
  }
  const double k_bond = bondStiffness(microModulus(1.0, p.m), 1.0);
  const double s0 = criticalStretch(1.0, 1.0, p.m);
  std::vector<LinearBond> bonds;
  std::vector<double> inv_len;
  std::vector<std::int32_t> node_bonds(nn * nk, -1);
  for (int iy = 0; iy < p.ny; ++iy)
    for (int ix = 0; ix < p.nx; ++ix)
      for (int f = 0; f < nf; ++f) {
        const int k = h.canonicalOfForward(f);
        const Offset& o = h.offset(k);
        const int jx = ix + o.ox, jy = iy + o.oy;
        if (jx < 0 || jx >= p.nx || jy < 0 || jy >= p.ny) continue;
        if (p.notch.cuts(ix + 0.5, iy + 0.5, jx + 0.5, jy + 0.5)) continue;
        const std::size_t i = p.index(ix, iy), j = p.index(jx, jy);
        const LinearBond b = linearisedBond(k_bond, h, k, static_cast<std::int32_t>(i), dofs[i],
                                            static_cast<std::int32_t>(j), dofs[j]);
        if (b.dof[0] < 0 && b.dof[1] < 0 && b.dof[2] < 0 && b.dof[3] < 0) continue;  // carries nothing free
        const double inv = h.invLength(k);
        const auto id = static_cast<std::int32_t>(bonds.size());
        node_bonds[i * nk + k] = id;
        node_bonds[j * nk + h.opposite(k)] = id;
        bonds.push_back(b);
        inv_len.push_back(inv);
      }
  // Right-hand side at unit load: the external forces, less each bond's force on
  // its free components in the prescribed field (a = g·u_p, g = (-n, n)).
  std::vector<double> rhs(next, 0.0), elong_p(bonds.size(), 0.0);
  for (std::size_t i = 0; i < nn; ++i) {
    if (dofs[i].x >= 0) rhs[dofs[i].x] += p.fx[i];
    if (dofs[i].y >= 0) rhs[dofs[i].y] += p.fy[i];
  }
  auto addPrescribed = [&](std::size_t b, double sign) {
    const LinearBond& B = bonds[b];
    const double g[4] = {-B.nx, -B.ny, B.nx, B.ny};
    const double a = elong_p[b];
    if (a == 0.0) return;
    for (int e = 0; e < 4; ++e)
      if (B.dof[e] >= 0) rhs[B.dof[e]] -= sign * B.d * a * g[e];
  };
  for (std::size_t b = 0; b < bonds.size(); ++b) {
    const LinearBond& B = bonds[b];
    const std::size_t i = B.node_i, j = B.node_j;
    const double up[4] = {p.fix_x[i] ? p.ux[i] : 0.0, p.fix_y[i] ? p.uy[i] : 0.0, p.fix_x[j] ? p.ux[j] : 0.0,
                          p.fix_y[j] ? p.uy[j] : 0.0};
    elong_p[b] = B.nx * (up[2] - up[0]) + B.ny * (up[3] - up[1]);
    addPrescribed(b, 1.0);
  }
  LatticeFracture out;
  out.nodes = static_cast<int>(nn);
  out.bonds = static_cast<int>(bonds.size());
  EventLinearSystem system(bonds, dofs, node_bonds, nk, EventLinearOptions{});
  std::vector<double> x(next, 0.0);
  std::vector<char> intact(bonds.size(), 1);
  auto solve = [&] {
    const CgStats st = system.solve(rhs, x, nullptr);
    if (!st.converged) throw std::runtime_error("lefm lattice: the linear solve did not converge");
  };
  auto comp = [&](std::int32_t dof, double prescribed) { return dof >= 0 ? x[dof] : prescribed; };
  auto elongation = [&](std::size_t b) {
    const LinearBond& B = bonds[b];
    const std::size_t i = B.node_i, j = B.node_j;
    return B.nx * (comp(B.dof[2], p.ux[j]) - comp(B.dof[0], p.ux[i])) +
           B.ny * (comp(B.dof[3], p.uy[j]) - comp(B.dof[1], p.uy[i]));
  };
  solve();
  for (std::size_t b = 0; b < bonds.size(); ++b) {
    const double e = elongation(b);
    out.energy += 0.5 * bonds[b].d * e * e;
  }
  for (int event = 0;; ++event) {
    // The most critical intact bond (ties: the first in bond order).
    double q_max = 0.0;
    std::int64_t crit = -1;
    for (std::size_t b = 0; b < bonds.size(); ++b) {
      if (!intact[b]) continue;
      const double q = elongation(b) * inv_len[b] / s0;
      if (q > q_max) q_max = q, crit = static_cast<std::int64_t>(b);
    }
    if (crit < 0) break;
    const double lambda = 1.0 / q_max;
    if (event == 0) out.first = lambda;
    if (event >= max_events || lambda < stop_fraction * out.peak) break;
    const LinearBond& B = bonds[crit];
    const int ix = B.node_i % p.nx, iy = B.node_i / p.nx, jx = B.node_j % p.nx, jy = B.node_j / p.nx;
    out.events.push_back({lambda, 0.5 * (ix + jx) + 0.5 - p.tip_x, 0.5 * (iy + jy) + 0.5 - p.tip_y});
    if (lambda > out.peak) out.peak = lambda, out.peak_event = event;
    intact[crit] = 0;
    addPrescribed(crit, -1.0);
    system.breakBond(static_cast<int>(crit), elong_p[crit]);
    solve();
  }
  return out;
}

}  // namespace

AnisotropicKField::AnisotropicKField(const CubicModuli& c) {
  const double det = c.c11 * c.c11 - c.c12 * c.c12;
  s11_ = s22_ = c.c11 / det;
  s12_ = -c.c12 / det;
  s66_ = 1.0 / c.c66;
  const double b = 2 * s12_ + s66_;
  const cplx disc = std::sqrt(cplx(b * b - 4 * s11_ * s22_, 0.0));
  auto root = [&](double sign) {
    cplx mu = std::sqrt((-b + sign * disc) / (2 * s11_));
    return mu.imag() < 0 ? -mu : mu;
  };
  const cplx mu1 = root(1.0), mu2 = root(-1.0);
  if (std::abs(mu1.real()) > 1e-12 || std::abs(mu2.real()) > 1e-12 || std::abs(mu1 - mu2) < 1e-9)
    throw std::invalid_argument("AnisotropicKField: expects distinct imaginary roots (cubic, 2 S12 + S66 > 2 S11)");
  b1_ = mu1.imag();
  b2_ = mu2.imag();
  e_eff_ = 1.0 / (std::sqrt(s11_ * s22_ / 2) * std::sqrt(std::sqrt(s22_ / s11_) + b / (2 * s11_)));
}

void AnisotropicKField::displacement(double x, double y, double& ux, double& uy) const {
  const cplx mu1(0.0, b1_), mu2(0.0, b2_);
  const cplx p1 = s11_ * mu1 * mu1 + s12_, p2 = s11_ * mu2 * mu2 + s12_;
  const cplx q1 = s12_ * mu1 + s22_ / mu1, q2 = s12_ * mu2 + s22_ / mu2;
  const double r = std::hypot(x, y), th = std::atan2(y, x);
  // cos + mu sin stays off the negative real axis for |theta| < pi: the principal root is continuous there.
  const cplx z1 = std::sqrt(cplx(std::cos(th), 0.0) + mu1 * std::sin(th));
  const cplx z2 = std::sqrt(cplx(std::cos(th), 0.0) + mu2 * std::sin(th));
  const double a = std::sqrt(2 * r / std::numbers::pi);
  ux = a * ((mu1 * p2 * z2 - mu2 * p1 * z1) / (mu1 - mu2)).real();
  uy = a * ((mu1 * q2 * z2 - mu2 * q1 * z1) / (mu1 - mu2)).real();
}

double tadaSentF(double x) {
  return 1.12 - 0.231 * x + 10.55 * x * x - 21.72 * x * x * x + 30.39 * x * x * x * x;
}

LatticeFracture sentUniformTraction(const SentTractionSpec& s) {
  if (s.ny % 2 != 0 || s.notch <= 0 || s.notch >= s.nx) throw std::invalid_argument("sentUniformTraction: bad spec");
  Problem p;
  p.nx = s.nx;
  p.ny = s.ny;
  p.m = s.m;
  p.notch = Notch{static_cast<double>(s.notch), 0.5 * s.ny};
  p.tip_x = s.notch;
  p.tip_y = 0.5 * s.ny;
  p.allocate();
  for (int ix = 0; ix < s.nx; ++ix) {
    p.fy[p.index(ix, 0)] = -1.0;
    p.fy[p.index(ix, s.ny - 1)] = 1.0;
  }
  const std::size_t a = p.index(s.nx - 1, s.ny / 4), b = p.index(s.nx - 1, 3 * s.ny / 4);
  p.fix_x[a] = p.fix_y[a] = 1;
  p.fix_x[b] = 1;
  return solveEvents(p, s.max_events, s.stop_fraction);
}

LatticeFracture kFieldInitiation(int half, double m, int max_events) {
  Problem p;
  p.nx = p.ny = 2 * half;
  p.m = m;
  p.notch = Notch{static_cast<double>(half), static_cast<double>(half)};
  p.tip_x = p.tip_y = half;
  p.allocate();
  const AnisotropicKField field(squareLatticeModuli(m, 1.0));
  const int layers = static_cast<int>(std::ceil(m));
  for (int iy = 0; iy < p.ny; ++iy)
    for (int ix = 0; ix < p.nx; ++ix) {
      if (ix >= layers && ix < p.nx - layers && iy >= layers && iy < p.ny - layers) continue;
      const std::size_t i = p.index(ix, iy);
      p.fix_x[i] = p.fix_y[i] = 1;
      field.displacement(ix + 0.5 - half, iy + 0.5 - half, p.ux[i], p.uy[i]);
    }
  // The K-field loads the tip; stop_fraction 0 keeps breaking until max_events.
  return solveEvents(p, max_events, 0.0);
}

}  // namespace perigrain::verify
