// Dense random disk packings in a walled box: soft-disk growth + FIRE.
//
// Algorithm (the soft-disk jamming protocol of O'Hern, Silbert, Liu & Nagel,
// PRE 68:011306, 2003, compressing by radius growth, with the FIRE minimiser of
// Bitzek et al., PRL 97:170201, 2006):
//  1. Radii u_i uniform in [1-D, 1+D]·0.5 (D = dispersion, default 0.15), then
//     r_i = u_i·0.5/<u> so that the mean diameter is 1. The spread keeps the packing
//     amorphous (monodisperse disks crystallise).
//  2. A box with hard WALLS, not periodic (the paper's samples are finite DEM
//     packings): W·H = sum(pi r_i^2)/phi_target with W/H = aspect, or the box given.
//  3. Centres uniform in the box, every radius scaled by s = sqrt(phi_start/phi_full)
//     (phi_start = 0.4). Energy U = sum 1/2·delta_ij^2 over disk-disk overlaps
//     delta_ij = r_i + r_j - |x_i - x_j| > 0 (harmonic soft disks, stiffness 1); the
//     walls are hard constraints (centres projected into [r, W - r]).
//  4. Grow s by factors 1 + ds (ds = 0.1 at first) up to 1, minimising U with FIRE
//     after every step until the largest overlap is <= 0.5·tolerance·mean radius.
//     Such fast, quench-like growth from a random state keeps the packing
//     disordered (low hexatic order); slower growth (ds = 0.01) packed no denser.
//  5. A step that FIRE cannot bring under that within its budget means the packing
//     jammed below phi_target: restore the last accepted state and halve ds, until
//     ds < 1e-4 (this is the "back off": the packing ends just below its jamming
//     point, whose overlaps all are within tolerance).
//  6. Scale every length by 1/s, so the radii are exactly those drawn in step 1 and
//     the mean diameter is 1; only the box grows (and phi0 drops below the target)
//     when step 5 backed off. Bulk jamming is near phi = 0.835 for this protocol, so
//     the default target 0.82 is reached for large N; with walls, small boxes jam
//     lower because the layers along the walls are looser: phi0 = 0.803-0.815 at
//     N = 200 (mean 0.811), 0.76-0.79 at N = 50, where half the box lies within one
//     diameter of a wall (a hexagonal crystal in that box only reaches ~0.83).
// Neighbours: a Verlet list (skin 0.1 mean diameter) built from a cell list. Every
// loop runs in a fixed order and the random numbers are our own transforms of
// mt19937_64's raw output, so a seed gives the same bits on every run.
#include "harness/sample/packing.hpp"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <numbers>
#include <random>
#include <sstream>
#include <system_error>

namespace perigrain {

namespace {

// Uniform double in [0, 1) from the top 53 bits of one raw 64-bit draw. Unlike
// std::uniform_real_distribution this is fully specified, hence portable.
double uniform01(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }

// Counting-sort cell grid over [0, W] x [0, H]. Items keep their index order inside
// each cell, so traversal order is a deterministic function of the positions.
struct CellGrid {
  int ncx = 1, ncy = 1;
  double inv_cell_x = 0, inv_cell_y = 0;
  std::vector<int> start;  // ncx*ncy + 1 offsets into items
  std::vector<int> items;

  void build(const std::vector<double>& x, const std::vector<double>& y, double w, double h, double cell) {
    const int n = static_cast<int>(x.size());
    if (!(cell > 0)) cell = std::max(w, h);  // degenerate input (zero radii): one cell
    ncx = std::max(1, static_cast<int>(std::floor(w / cell)));
    ncy = std::max(1, static_cast<int>(std::floor(h / cell)));
    // Keep the grid modest for very sparse inputs.
    while (static_cast<long long>(ncx) * ncy > 4LL * n + 16) {
      ncx = std::max(1, ncx / 2);
      ncy = std::max(1, ncy / 2);
    }
    inv_cell_x = ncx / w;
    inv_cell_y = ncy / h;
    start.assign(static_cast<std::size_t>(ncx) * ncy + 1, 0);
    std::vector<int> cell_of(n);
    for (int i = 0; i < n; ++i) {
      cell_of[i] = cellIndex(x[i], y[i]);
      ++start[cell_of[i] + 1];
    }
    for (std::size_t c = 1; c < start.size(); ++c) start[c] += start[c - 1];
    items.resize(n);
    std::vector<int> fill(start.begin(), start.end() - 1);
    for (int i = 0; i < n; ++i) items[fill[cell_of[i]]++] = i;
  }
  int cellIndex(double px, double py) const {
    const int cx = std::clamp(static_cast<int>(std::floor(px * inv_cell_x)), 0, ncx - 1);
    const int cy = std::clamp(static_cast<int>(std::floor(py * inv_cell_y)), 0, ncy - 1);
    return cy * ncx + cx;
  }
  // Calls f(i, j) once for every unordered pair in the same or adjacent cells
  // (half stencil: own cell, E, NW, N, NE), in a fixed order.
  template <class F>
  void forEachCandidatePair(F&& f) const {
    static constexpr std::array<std::array<int, 2>, 4> kForward{{{1, 0}, {-1, 1}, {0, 1}, {1, 1}}};
    for (int cy = 0; cy < ncy; ++cy)
      for (int cx = 0; cx < ncx; ++cx) {
        const int c = cy * ncx + cx;
        for (int a = start[c]; a < start[c + 1]; ++a) {
          for (int b = a + 1; b < start[c + 1]; ++b) f(items[a], items[b]);
          for (const auto& d : kForward) {
            const int ox = cx + d[0], oy = cy + d[1];
            if (ox < 0 || ox >= ncx || oy >= ncy) continue;
            const int o = oy * ncx + ox;
            for (int b = start[o]; b < start[o + 1]; ++b) f(items[a], items[b]);
          }
        }
      }
  }
};

// Puts a centre coordinate c in [rad, len - rad] such that c - rad >= 0 and
// c + rad <= len hold exactly in floating point (nextafter fixes the last ulp).
// Returns -1 if c was moved off the low wall, +1 off the high wall, else 0.
int clampCoordinate(double& c, double rad, double len) {
  int side = 0;
  if (c - rad < 0) {
    c = rad;
    while (c - rad < 0) c = std::nextafter(c, len);
    side = -1;
  }
  if (c + rad > len) {
    c = len - rad;
    while (c + rad > len) c = std::nextafter(c, 0.0);
    side = 1;
  }
  return side;
}

// Soft harmonic disks in a box with hard walls, minimised with FIRE.
class SoftDisks {
 public:
  SoftDisks(std::vector<double> x, std::vector<double> y, std::vector<double> r0, double w, double h)
      : n_(static_cast<int>(x.size())), w_(w), h_(h), x_(std::move(x)), y_(std::move(y)), r0_(std::move(r0)),
        r_(r0_), vx_(n_, 0.0), vy_(n_, 0.0), fx_(n_, 0.0), fy_(n_, 0.0) {
    double sum = 0, mx = 0;
    for (double r : r0_) {
      sum += r;
      mx = std::max(mx, r);
    }
    mean_r0_ = sum / n_;
    max_r0_ = mx;
    skin_ = 0.2 * mean_r0_;
  }

  void setScale(double s) {
    s_ = s;
    for (int i = 0; i < n_; ++i) {
      r_[i] = s * r0_[i];
      clampInside(i);
    }
    list_valid_ = false;
  }

  enum class Outcome { kConverged, kBudget };

  // FIRE (Bitzek et al. 2006) with a semi-implicit Euler MD step and unit masses,
  // until the largest overlap is <= target_abs (kConverged) or after max_iter steps
  // (kBudget: in practice, the packing is jammed at this size).
  Outcome minimise(double target_abs, long max_iter) {
    constexpr int kNMin = 5;
    constexpr double kFInc = 1.1, kFDec = 0.5, kAlphaStart = 0.1, kFAlpha = 0.99;
    // Stiffness 1, mass 1: a contact oscillates with period 2 pi; a disk with ~6
    // contacts and walls stays stable with dt up to ~0.5.
    constexpr double kDt0 = 0.05, kDtMax = 0.3;
    double dt = kDt0, alpha = kAlphaStart;
    int n_positive = 0;
    std::fill(vx_.begin(), vx_.end(), 0.0);
    std::fill(vy_.begin(), vy_.end(), 0.0);
    for (long it = 0;; ++it) {
      const double max_ov = computeForces();
      if (max_ov <= target_abs) return Outcome::kConverged;
      if (it >= max_iter) return Outcome::kBudget;
      double p = 0, v2 = 0, f2 = 0;
      for (int i = 0; i < n_; ++i) {
        const double fi2 = fx_[i] * fx_[i] + fy_[i] * fy_[i];
        f2 += fi2;
        v2 += vx_[i] * vx_[i] + vy_[i] * vy_[i];
        p += fx_[i] * vx_[i] + fy_[i] * vy_[i];
      }
      if (p > 0 && f2 > 0) {
        // v <- (1 - alpha) v + alpha |v| F/|F|
        const double mix = alpha * std::sqrt(v2) / std::sqrt(f2);
        for (int i = 0; i < n_; ++i) {
          vx_[i] = (1 - alpha) * vx_[i] + mix * fx_[i];
          vy_[i] = (1 - alpha) * vy_[i] + mix * fy_[i];
        }
        if (++n_positive > kNMin) {
          dt = std::min(dt * kFInc, kDtMax);
          alpha *= kFAlpha;
        }
      } else {
        dt *= kFDec;
        alpha = kAlphaStart;
        n_positive = 0;
        std::fill(vx_.begin(), vx_.end(), 0.0);
        std::fill(vy_.begin(), vy_.end(), 0.0);
      }
      for (int i = 0; i < n_; ++i) {
        vx_[i] += dt * fx_[i];
        vy_[i] += dt * fy_[i];
        x_[i] += dt * vx_[i];
        y_[i] += dt * vy_[i];
        // Hard walls: project back inside and stop the motion into the wall.
        if (clampCoordinate(x_[i], r_[i], w_) != 0) vx_[i] = 0;
        if (clampCoordinate(y_[i], r_[i], h_) != 0) vy_[i] = 0;
      }
    }
  }

  void clampInside(int i) {
    clampCoordinate(x_[i], r_[i], w_);
    clampCoordinate(y_[i], r_[i], h_);
  }

  std::pair<std::vector<double>, std::vector<double>> positions() const { return {x_, y_}; }
  void setPositions(const std::pair<std::vector<double>, std::vector<double>>& p) {
    x_ = p.first;
    y_ = p.second;
    list_valid_ = false;
  }
  const std::vector<double>& x() const { return x_; }
  const std::vector<double>& y() const { return y_; }
  const std::vector<double>& r() const { return r_; }
  double meanR0() const { return mean_r0_; }

 private:
  void buildList() {
    cells_.build(x_, y_, w_, h_, 2 * max_r0_ * s_ + skin_);
    pi_.clear();
    pj_.clear();
    cells_.forEachCandidatePair([&](int i, int j) {
      const double dx = x_[j] - x_[i], dy = y_[j] - y_[i];
      const double cut = r_[i] + r_[j] + skin_;
      if (dx * dx + dy * dy < cut * cut) {
        pi_.push_back(i);
        pj_.push_back(j);
      }
    });
    x_ref_ = x_;
    y_ref_ = y_;
    list_valid_ = true;
  }

  // Verlet list valid while no disk moved more than skin/2 since it was built.
  bool listStale() const {
    const double lim2 = 0.25 * skin_ * skin_;
    for (int i = 0; i < n_; ++i) {
      const double dx = x_[i] - x_ref_[i], dy = y_[i] - y_ref_[i];
      if (dx * dx + dy * dy > lim2) return true;
    }
    return false;
  }

  // Harmonic overlap forces F = k delta n (k = 1); returns the largest overlap. The
  // walls are hard constraints (positions are projected inside), so they exert no
  // force here.
  double computeForces() {
    if (!list_valid_ || listStale()) buildList();
    std::fill(fx_.begin(), fx_.end(), 0.0);
    std::fill(fy_.begin(), fy_.end(), 0.0);
    double max_ov = 0;
    const std::size_t np = pi_.size();
    for (std::size_t p = 0; p < np; ++p) {
      const int i = pi_[p], j = pj_[p];
      const double dx = x_[j] - x_[i], dy = y_[j] - y_[i];
      const double sum = r_[i] + r_[j];
      const double d2 = dx * dx + dy * dy;
      if (d2 >= sum * sum) continue;
      const double d = std::sqrt(d2);
      const double delta = sum - d;
      max_ov = std::max(max_ov, delta);
      if (d > 0) {
        const double f = delta / d;  // |F| / |dx|
        fx_[i] -= f * dx;
        fy_[i] -= f * dy;
        fx_[j] += f * dx;
        fy_[j] += f * dy;
      } else {  // coincident centres: separate along x, deterministically
        fx_[i] -= delta;
        fx_[j] += delta;
      }
    }
    return max_ov;
  }

  int n_;
  double w_, h_;
  std::vector<double> x_, y_, r0_, r_, vx_, vy_, fx_, fy_;
  double mean_r0_ = 0, max_r0_ = 0, skin_ = 0, s_ = 1;
  CellGrid cells_;
  std::vector<int> pi_, pj_;
  std::vector<double> x_ref_, y_ref_;
  bool list_valid_ = false;
};

double areaSum(const std::vector<Disk>& disks) {
  double a = 0;
  for (const Disk& d : disks) a += std::numbers::pi * d.r * d.r;
  return a;
}

// Throws std::invalid_argument on options out of range.
void validatePackingOptions(const PackingOptions& opt, bool box_given) {
  if (!(opt.dispersion >= 0 && opt.dispersion < 1)) throw std::invalid_argument("packing: dispersion must be in [0, 1)");
  if (!(opt.target_phi0 > 0 && opt.target_phi0 < 0.9069))
    throw std::invalid_argument("packing: target_phi0 must be in (0, 0.9069)");
  if (!(opt.overlap_tolerance > 0)) throw std::invalid_argument("packing: overlap_tolerance must be > 0");
  if (box_given && !(opt.box_width > 0 && opt.box_height > 0))
    throw std::invalid_argument("packing: give both box_width and box_height, or neither");
  if (!box_given && !(opt.aspect > 0 && std::isfinite(opt.aspect)))
    throw std::invalid_argument("packing: aspect must be > 0");
}

// opt.grains, or (0) as many as fill the given box to target_phi0 on average.
int grainCount(const PackingOptions& opt, bool box_given) {
  int n = opt.grains;
  if (n < 0) throw std::invalid_argument("packing: grains must be >= 0");
  if (n == 0) {
    if (!box_given) throw std::invalid_argument("packing: give grains or a box");
    // <r^2> of r uniform in 0.5[1-D, 1+D]: 0.25 + variance (0.5·2D)^2/12 = 0.25 + D^2/12.
    const double mean_r2 = 0.25 + opt.dispersion * opt.dispersion / 12.0;
    n = static_cast<int>(std::lround(opt.target_phi0 * opt.box_width * opt.box_height / (std::numbers::pi * mean_r2)));
    if (n < 1) throw std::invalid_argument("packing: box too small for one grain");
  }
  return n;
}

// Radii uniform in 0.5[1-D, 1+D], normalised to a mean diameter of 1; their total area in `area`.
std::vector<double> drawRadii(int n, double dispersion, std::mt19937_64& rng, double& area) {
  std::vector<double> r0(n);
  double sum_u = 0;
  for (int i = 0; i < n; ++i) {
    r0[i] = 0.5 * (1.0 + dispersion * (2.0 * uniform01(rng) - 1.0));
    sum_u += r0[i];
  }
  const double norm = 0.5 / (sum_u / n);
  area = 0;
  for (int i = 0; i < n; ++i) {
    r0[i] *= norm;
    area += std::numbers::pi * r0[i] * r0[i];
  }
  return r0;
}

// Grows the radii from s_start towards s_fit by factors 1 + ds, minimising after
// each step until the largest overlap is <= aim. A step whose minimisation does
// not get there within the budget means the packing jammed: restore the last good
// state and halve ds; stop when s = s_fit or ds < 1e-4 (the jamming point is then
// bracketed to 0.01% in radius). Returns the last good scale.
double growToJamming(SoftDisks& sys, double s_start, double s_fit, double aim) {
  constexpr double kFirstStep = 0.1;  // radius growth of the first steps: 21% in fraction
  constexpr double kMinStep = 1e-4;
  constexpr long kBudget = 3000;       // FIRE steps allowed per growth step
  double s = s_start;
  sys.setScale(s);
  sys.minimise(aim, 10 * kBudget);  // phi_start is far below jamming: this converges
  auto saved = sys.positions();
  for (double ds = kFirstStep; s < s_fit && ds >= kMinStep;) {
    const double s_try = std::min(s_fit, s * (1 + ds));
    sys.setScale(s_try);
    if (sys.minimise(aim, kBudget) == SoftDisks::Outcome::kConverged) {
      s = s_try;
      saved = sys.positions();
    } else {
      ds *= 0.5;
      sys.setPositions(saved);
      sys.setScale(s);
    }
  }
  return s;
}

// The packing at the drawn radii r0: positions and box scaled back by 1/s.
Packing scaledBack(const SoftDisks& sys, const std::vector<double>& r0, double w, double h, double s,
                   const PackingOptions& opt) {
  const int n = static_cast<int>(r0.size());
  Packing out;
  out.box_width = w / s;
  out.box_height = h / s;
  std::vector<double> fx(sys.x()), fy(sys.y());
  for (int i = 0; i < n; ++i) {
    if (s != 1.0) {
      fx[i] /= s;
      fy[i] /= s;
    }
  }
  for (int i = 0; i < n; ++i) {  // the 1/s scaling may round a disk an ulp into a wall
    clampCoordinate(fx[i], r0[i], out.box_width);
    clampCoordinate(fy[i], r0[i], out.box_height);
  }
  out.disks.resize(n);
  for (int i = 0; i < n; ++i) out.disks[i] = {fx[i], fy[i], r0[i]};
  out.phi0 = areaSum(out.disks) / (out.box_width * out.box_height);
  out.seed = opt.seed;
  out.dispersion = opt.dispersion;
  out.algorithm = kPackingAlgorithm;
  out.version = kPackingVersion;
  return out;
}

}  // namespace

double maxRelativeOverlap(const std::vector<Disk>& disks, double box_w, double box_h) {
  if (disks.empty()) return 0;
  const int n = static_cast<int>(disks.size());
  std::vector<double> x(n), y(n);
  double sum_r = 0, max_r = 0;
  for (int i = 0; i < n; ++i) {
    x[i] = disks[i].x;
    y[i] = disks[i].y;
    sum_r += disks[i].r;
    max_r = std::max(max_r, disks[i].r);
  }
  double max_ov = 0;
  for (const Disk& d : disks) {
    max_ov = std::max({max_ov, d.r - d.x, d.x + d.r - box_w, d.r - d.y, d.y + d.r - box_h});
  }
  CellGrid cells;
  cells.build(x, y, box_w, box_h, 2 * max_r);
  cells.forEachCandidatePair([&](int i, int j) {
    const double dx = x[j] - x[i], dy = y[j] - y[i];
    const double sum = disks[i].r + disks[j].r;
    const double d2 = dx * dx + dy * dy;
    if (d2 < sum * sum) max_ov = std::max(max_ov, sum - std::sqrt(d2));
  });
  return max_ov / (sum_r / n);
}

Packing generatePacking(const PackingOptions& opt) {
  const bool box_given = opt.box_width > 0 || opt.box_height > 0;
  validatePackingOptions(opt, box_given);
  const int n = grainCount(opt, box_given);
  std::mt19937_64 rng(opt.seed);
  // 1. Radii.
  double area = 0;
  const std::vector<double> r0 = drawRadii(n, opt.dispersion, rng, area);
  // 2. Box.
  double w = opt.box_width, h = opt.box_height;
  if (!box_given) {
    const double box_area = area / opt.target_phi0;
    w = std::sqrt(box_area * opt.aspect);
    h = box_area / w;
  }
  const double phi_full = area / (w * h);  // fraction at s = 1 (the target, up to rounding)

  // 3. Random centres, radii scaled down to phi_start.
  double max_r0 = 0;
  for (double r : r0) max_r0 = std::max(max_r0, r);
  // A disk wider than the box cannot fit (e.g. one disk at phi 0.82): cap s.
  const double s_fit = std::min(1.0, std::min(w, h) / (2 * max_r0));
  const double phi_start = std::min(0.4, phi_full);
  const double s_start = std::min(s_fit, std::sqrt(phi_start / phi_full));
  std::vector<double> x(n), y(n);
  for (int i = 0; i < n; ++i) {
    const double rr = s_start * r0[i];
    x[i] = rr + uniform01(rng) * (w - 2 * rr);
    y[i] = rr + uniform01(rng) * (h - 2 * rr);
  }
  SoftDisks sys(std::move(x), std::move(y), r0, w, h);
  const double mean_r = sys.meanR0();  // 0.5 up to rounding
  const double tol_abs = opt.overlap_tolerance * mean_r;

  // 4./5. Grow the radii towards s = 1 (phi_target). The aim is half the
  // tolerance, so the reported overlap has a margin.
  const double s = growToJamming(sys, s_start, s_fit, 0.5 * tol_abs);

  // 6. Scale back to the drawn radii (the box grows by 1/s).
  Packing out = scaledBack(sys, r0, w, h, s, opt);
  out.max_overlap = maxRelativeOverlap(out.disks, out.box_width, out.box_height);
  out.hexatic = hexaticOrder(out.disks, out.box_width, out.box_height);
  return out;
}

std::vector<Disk> shrinkToPhi(const Packing& packing, double phi) {
  if (!(phi > 0 && phi <= packing.phi0)) throw std::invalid_argument("shrinkToPhi: need 0 < phi <= phi0");
  // Homothety of each grain about its own centre: radii * sqrt(phi/phi0). Computed
  // from the actual area sum (not the stored phi0, which went through a file) so
  // that the result's fraction is phi up to rounding.
  const double current = areaSum(packing.disks) / (packing.box_width * packing.box_height);
  const double k = std::sqrt(phi / current);
  std::vector<Disk> out = packing.disks;
  for (Disk& d : out) d.r *= k;
  return out;
}

double hexaticOrder(const std::vector<Disk>& disks, double box_w, double box_h) {
  const int n = static_cast<int>(disks.size());
  if (n == 0) return 0;
  constexpr double kCut = 1.2;  // neighbours: |x_i - x_j| < kCut (r_i + r_j)
  std::vector<double> x(n), y(n), sre(n, 0.0), sim(n, 0.0);
  std::vector<int> count(n, 0);
  double max_r = 0;
  for (int i = 0; i < n; ++i) {
    x[i] = disks[i].x;
    y[i] = disks[i].y;
    max_r = std::max(max_r, disks[i].r);
  }
  CellGrid cells;
  cells.build(x, y, box_w, box_h, kCut * 2 * max_r);
  cells.forEachCandidatePair([&](int i, int j) {
    const double dx = x[j] - x[i], dy = y[j] - y[i];
    const double d2 = dx * dx + dy * dy;
    const double cut = kCut * (disks[i].r + disks[j].r);
    if (d2 >= cut * cut || d2 == 0) return;
    // exp(6 i theta) = ((dx + i dy)/d)^6 with plain arithmetic (no libm trig).
    const double d = std::sqrt(d2);
    const double c = dx / d, s = dy / d;
    const double c2 = c * c - s * s, s2 = 2 * c * s;          // z^2
    const double c3 = c2 * c - s2 * s, s3 = c2 * s + s2 * c;  // z^3
    const double c6 = c3 * c3 - s3 * s3, s6 = 2 * c3 * s3;    // z^6, even: same for j->i
    sre[i] += c6;
    sim[i] += s6;
    sre[j] += c6;
    sim[j] += s6;
    ++count[i];
    ++count[j];
  });
  double re = 0, im = 0;
  int used = 0;
  for (int i = 0; i < n; ++i) {
    if (count[i] == 0) continue;
    re += sre[i] / count[i];
    im += sim[i] / count[i];
    ++used;
  }
  if (used == 0) return 0;
  return std::sqrt(re * re + im * im) / used;
}

// ---------------------------------------------------------------- file format

namespace {

std::string formatDouble(double v) {
  std::array<char, 64> buf{};
  // %.17g, but locale-independent.
  auto res = std::to_chars(buf.data(), buf.data() + buf.size(), v, std::chars_format::general, 17);
  return std::string(buf.data(), res.ptr);
}

[[noreturn]] void fail(const std::string& path, long line, const std::string& what) {
  throw PackingError(path + ":" + std::to_string(line) + ": " + what);
}

std::string trim(std::string_view s) {
  std::size_t a = 0, b = s.size();
  while (a < b && (s[a] == ' ' || s[a] == '\t')) ++a;
  while (b > a && (s[b - 1] == ' ' || s[b - 1] == '\t')) --b;
  return std::string(s.substr(a, b - a));
}

bool parseDouble(std::string_view s, double& v) {
  const std::string t = trim(s);
  if (t.empty()) return false;
  const char* first = t.data();
  if (*first == '+') ++first;  // from_chars rejects a leading '+'
  auto res = std::from_chars(first, t.data() + t.size(), v);
  return res.ec == std::errc() && res.ptr == t.data() + t.size() && std::isfinite(v);
}

bool parseInt(std::string_view s, long long& v) {
  const std::string t = trim(s);
  if (t.empty()) return false;
  auto res = std::from_chars(t.data(), t.data() + t.size(), v);
  return res.ec == std::errc() && res.ptr == t.data() + t.size();
}

bool parseU64(std::string_view s, std::uint64_t& v) {
  const std::string t = trim(s);
  if (t.empty()) return false;
  auto res = std::from_chars(t.data(), t.data() + t.size(), v);
  return res.ec == std::errc() && res.ptr == t.data() + t.size();
}


// What the '# key = value' comments have given so far.
struct PackingHeader {
  std::map<std::string, long> key_line;  // key -> line it was given on
  long n_declared = -1, n_line = 0;
};

// One value of a '# key = value' comment into p (unknown keys: ignored, forward compatible).
void readHeaderValue(const std::string& path, long line_no, const std::string& key, const std::string& value,
                     Packing& p, PackingHeader& h) {
  auto number = [&](double& out) {
    if (!parseDouble(value, out)) fail(path, line_no, "'" + key + "' is not a finite number: '" + value + "'");
  };
  if (key == "box_width" || key == "box_height") {
    double v;
    number(v);
    // Upper bound: coordinates / dx must fit an int when meshed (found by fuzzing:
    // tests/fuzz/regressions/fuzz_packing/).
    if (v <= 0 || v > 1e6) fail(path, line_no, "'" + key + "' must be in (0, 1e6] (mean diameters)");
    (key == "box_width" ? p.box_width : p.box_height) = v;
  } else if (key == "phi0") {
    number(p.phi0);
    if (p.phi0 <= 0 || p.phi0 > 1) fail(path, line_no, "'phi0' must be in (0, 1]");
  } else if (key == "seed") {
    if (!parseU64(value, p.seed)) fail(path, line_no, "'seed' is not an unsigned integer: '" + value + "'");
  } else if (key == "N") {
    long long v;
    if (!parseInt(value, v) || v < 0) fail(path, line_no, "'N' is not a count: '" + value + "'");
    h.n_declared = static_cast<long>(v);
    h.n_line = line_no;
  } else if (key == "dispersion") {
    number(p.dispersion);
  } else if (key == "max_overlap") {
    number(p.max_overlap);
  } else if (key == "hexatic") {
    number(p.hexatic);
  } else if (key == "algorithm") {
    p.algorithm = value;
  } else if (key == "version") {
    if (value != kPackingVersion)
      fail(path, line_no, "unsupported version '" + value + "' (expected '" + kPackingVersion + "')");
    p.version = value;
  }
}

// A '# key = value' line: each key once.
void readHeaderComment(const std::string& path, long line_no, const std::string& line, Packing& p, PackingHeader& h) {
  const auto eq = line.find('=');
  if (eq == std::string::npos) fail(path, line_no, "comment is not '# key = value'");
  const std::string key = trim(std::string_view(line).substr(1, eq - 1));
  const std::string value = trim(std::string_view(line).substr(eq + 1));
  if (key.empty()) fail(path, line_no, "empty key in comment");
  if (h.key_line.count(key)) fail(path, line_no, "duplicate key '" + key + "'");
  h.key_line[key] = line_no;
  readHeaderValue(path, line_no, key, value, p, h);
}

// The line after the comments: the column header, once the required keys are given.
void readColumnHeader(const std::string& path, long line_no, const std::string& line, const PackingHeader& h) {
  if (trim(line) != "id,x,y,r") fail(path, line_no, "expected the header 'id,x,y,r'");
  for (const char* k : {"box_width", "box_height", "phi0"})
    if (!h.key_line.count(k)) fail(path, line_no, std::string("missing required comment '# ") + k + " = ...'");
}

// A disk row id,x,y,r: ids in sequence, the disk inside the box.
Disk readDiskRow(const std::string& path, long line_no, const std::string& line, const Packing& p) {
  std::array<std::string_view, 4> field;
  std::size_t count = 0, pos = 0;
  const std::string_view sv(line);
  while (true) {
    const std::size_t c = sv.find(',', pos);
    const std::string_view part = sv.substr(pos, c == std::string_view::npos ? std::string_view::npos : c - pos);
    if (count < 4) field[count] = part;
    ++count;
    if (c == std::string_view::npos) break;
    pos = c + 1;
  }
  if (count != 4) fail(path, line_no, "expected 4 columns id,x,y,r, found " + std::to_string(count));
  long long id;
  if (!parseInt(field[0], id)) fail(path, line_no, "id is not an integer: '" + std::string(field[0]) + "'");
  if (id != static_cast<long long>(p.disks.size()))
    fail(path, line_no,
         "id " + std::to_string(id) + " out of sequence (expected " + std::to_string(p.disks.size()) + ")");
  Disk d{};
  const char* names[3] = {"x", "y", "r"};
  double* dst[3] = {&d.x, &d.y, &d.r};
  for (int k = 0; k < 3; ++k)
    if (!parseDouble(field[k + 1], *dst[k]))
      fail(path, line_no, std::string(names[k]) + " is not a finite number: '" + std::string(field[k + 1]) + "'");
  if (d.r <= 0) fail(path, line_no, "radius must be > 0");
  if (d.r > std::max(p.box_width, p.box_height))
    fail(path, line_no, "radius " + std::string(field[3]) + " is larger than the box; allowed 0 < r <= max(box_width, box_height)");
  if (d.x < 0 || d.x > p.box_width || d.y < 0 || d.y > p.box_height)
    fail(path, line_no, "disk centre outside the box");
  return d;
}

}  // namespace

void writePacking(const Packing& p, const std::string& path) {
  std::ostringstream os;
  os << "# box_width = " << formatDouble(p.box_width) << '\n'
     << "# box_height = " << formatDouble(p.box_height) << '\n'
     << "# phi0 = " << formatDouble(p.phi0) << '\n'
     << "# seed = " << p.seed << '\n'
     << "# N = " << p.disks.size() << '\n'
     << "# dispersion = " << formatDouble(p.dispersion) << '\n'
     << "# algorithm = " << p.algorithm << '\n'
     << "# version = " << (p.version.empty() ? std::string(kPackingVersion) : p.version) << '\n'
     << "# max_overlap = " << formatDouble(p.max_overlap) << '\n'
     << "# hexatic = " << formatDouble(p.hexatic) << '\n'
     << "id,x,y,r\n";
  for (std::size_t i = 0; i < p.disks.size(); ++i) {
    const Disk& d = p.disks[i];
    os << i << ',' << formatDouble(d.x) << ',' << formatDouble(d.y) << ',' << formatDouble(d.r) << '\n';
  }
  const std::string tmp = path + ".tmp";
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    if (!f) throw std::runtime_error("writePacking: cannot open " + tmp);
    const std::string s = os.str();
    f.write(s.data(), static_cast<std::streamsize>(s.size()));
    f.close();
    if (!f) throw std::runtime_error("writePacking: write failed: " + tmp);
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) throw std::runtime_error("writePacking: cannot rename " + tmp + " to " + path + ": " + ec.message());
}

Packing readPacking(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw PackingError(path + ":0: cannot open file");
  Packing p;
  PackingHeader h;
  long line_no = 0;
  bool header = false;
  std::string line;
  while (std::getline(f, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (header) {
      p.disks.push_back(readDiskRow(path, line_no, line, p));
    } else if (!line.empty() && line[0] == '#') {
      readHeaderComment(path, line_no, line, p, h);
    } else {
      readColumnHeader(path, line_no, line, h);
      header = true;
    }
  }
  if (!header) fail(path, line_no + 1, "missing header 'id,x,y,r'");
  if (h.n_declared >= 0 && h.n_declared != static_cast<long>(p.disks.size()))
    fail(path, h.n_line,
         "N = " + std::to_string(h.n_declared) + " but the file has " + std::to_string(p.disks.size()) + " disk rows");
  return p;
}

}  // namespace perigrain
