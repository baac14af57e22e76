// The event solver's sparse LDL' factor (harness/solvers/event/sparse_ldl_factor.hpp)
// on spring lattices: a factor after k rank-one downdates against a fresh factor
// of the reduced matrix, the forward solution kept through downdates against a
// fresh one, the determinant ratio a downdate reports, a detaching node reported
// as (near) singular, and the kept solve against the matrix, bitwise across
// thread counts.
#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <random>
#include <vector>

#include "harness/solvers/event/sparse_ldl_factor.hpp"

namespace perigrain {
namespace {

// nx × ny nodes, two unknowns each, a spring (stiffness d·n⊗n) to every
// neighbour within distance 2, plus delta on the diagonal. Stored in full,
// compressed rows, sorted: the layout SparseLdlFactor takes.
struct SpringLattice {
  struct Spring {
    int i = 0, j = 0;
    double nx = 0, ny = 0, d = 0;
  };
  int nodes = 0, n = 0;
  double delta = 0;
  std::vector<Spring> springs;
  std::vector<char> intact;
  std::vector<int> outer, inner;

  SpringLattice(int nx, int ny, double delta_, std::uint64_t seed) : nodes(nx * ny), n(2 * nx * ny), delta(delta_) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> stiffness(0.5, 1.5);
    for (int y = 0; y < ny; ++y)
      for (int x = 0; x < nx; ++x)
        for (int oy = 0; oy <= 2; ++oy)
          for (int ox = -2; ox <= 2; ++ox) {
            if (oy == 0 && ox <= 0) continue;
            if (ox * ox + oy * oy > 4 || x + ox < 0 || x + ox >= nx || y + oy >= ny) continue;
            const double len = std::sqrt(static_cast<double>(ox * ox + oy * oy));
            springs.push_back({y * nx + x, (y + oy) * nx + x + ox, ox / len, oy / len, stiffness(rng)});
          }
    intact.assign(springs.size(), 1);
    std::vector<std::vector<int>> cols(n);
    for (int v = 0; v < nodes; ++v)
      for (int a = 0; a < 2; ++a)
        for (int b = 0; b < 2; ++b) cols[2 * v + a].push_back(2 * v + b);
    for (const Spring& s : springs)
      for (int a = 0; a < 2; ++a)
        for (int b = 0; b < 2; ++b) {
          cols[2 * s.i + a].push_back(2 * s.j + b);
          cols[2 * s.j + a].push_back(2 * s.i + b);
        }
    outer.push_back(0);
    for (auto& c : cols) {
      std::sort(c.begin(), c.end());
      inner.insert(inner.end(), c.begin(), c.end());
      outer.push_back(static_cast<int>(inner.size()));
    }
  }
  std::size_t at(int row, int col) const {
    const auto b = inner.begin() + outer[row], e = inner.begin() + outer[row + 1];
    return static_cast<std::size_t>(std::lower_bound(b, e, col) - inner.begin());
  }
  // Values of the matrix of the intact springs (broken ones as explicit zeros).
  std::vector<double> values() const {
    std::vector<double> v(inner.size(), 0.0);
    for (int r = 0; r < n; ++r) v[at(r, r)] += delta;
    for (std::size_t k = 0; k < springs.size(); ++k) {
      if (!intact[k]) continue;
      const Spring& s = springs[k];
      const double g[2] = {s.nx, s.ny};
      for (int a = 0; a < 2; ++a)
        for (int b = 0; b < 2; ++b) {
          const double e = s.d * g[a] * g[b];
          v[at(2 * s.i + a, 2 * s.i + b)] += e;
          v[at(2 * s.j + a, 2 * s.j + b)] += e;
          v[at(2 * s.i + a, 2 * s.j + b)] -= e;
          v[at(2 * s.j + a, 2 * s.i + b)] -= e;
        }
    }
    return v;
  }
  // c = sqrt(d)·g for spring k: its four unknowns and values.
  void column(std::size_t k, int rows[4], double c[4]) const {
    const Spring& s = springs[k];
    const double r = std::sqrt(s.d);
    const int r4[4] = {2 * s.i, 2 * s.i + 1, 2 * s.j, 2 * s.j + 1};
    const double g[4] = {-s.nx, -s.ny, s.nx, s.ny};
    for (int e = 0; e < 4; ++e) {
      rows[e] = r4[e];
      c[e] = r * g[e];
    }
  }
  std::vector<double> multiply(const std::vector<double>& x) const {
    const std::vector<double> v = values();
    std::vector<double> y(n, 0.0);
    for (int r = 0; r < n; ++r)
      for (int p = outer[r]; p < outer[r + 1]; ++p) y[r] += v[p] * x[inner[p]];
    return y;
  }
};

std::vector<double> randomVector(int n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<double> v(n);
  for (double& e : v) e = u(rng);
  return v;
}

double maxAbs(const std::vector<double>& v) {
  double m = 0;
  for (double e : v) m = std::max(m, std::abs(e));
  return m;
}

double maxDiff(const std::vector<double>& a, const std::vector<double>& b) {
  double m = 0;
  for (std::size_t i = 0; i < a.size(); ++i) m = std::max(m, std::abs(a[i] - b[i]));
  return m;
}

constexpr SparseLdlOrdering kOrderings[] = {SparseLdlOrdering::kGiven, SparseLdlOrdering::kAmd,
                                            SparseLdlOrdering::kMetis};

// The oracle of the downdate path: after k downdates the factor solves the
// reduced matrix as a fresh factorisation of it does, and the forward solution
// it kept (b changing by delta_b at each spring) is the fresh forward solution.
TEST(SparseLdlFactor, DowndatesMatchAFreshFactorOfTheReducedMatrix) {
  for (SparseLdlOrdering ordering : kOrderings) {
    SpringLattice lat(14, 11, 1e-3, 3);
    SparseLdlFactor ldl(lat.n, lat.outer.data(), lat.inner.data(), ordering);
    ldl.factorize(lat.values().data());
    std::vector<double> b = randomVector(lat.n, 11);
    ldl.setRightHandSide(b.data());
    std::mt19937_64 rng(5);
    constexpr int kDowndates = 60;
    for (int k = 0; k < kDowndates; ++k) {
      std::size_t s;
      do s = rng() % lat.springs.size();
      while (!lat.intact[s]);
      lat.intact[s] = 0;
      int rows[4];
      double c[4], db[4];
      lat.column(s, rows, c);
      for (int e = 0; e < 4; ++e) {
        db[e] = 0.25 * (e + 1) * c[e];
        b[rows[e]] += db[e];
      }
      const SparseLdlDowndate r = ldl.downdate(rows, c, db, 4);
      ASSERT_TRUE(r.ok) << "downdate " << k;
      EXPECT_GT(r.alpha, 0.0);
      EXPECT_LT(r.alpha, 1.0);
    }
    SparseLdlFactor fresh(lat.n, lat.outer.data(), lat.inner.data(), ordering);
    const std::vector<double> reduced = lat.values();
    fresh.factorize(reduced.data());
    std::vector<double> x_kept(lat.n), x_fresh(lat.n), x_down(lat.n);
    ldl.solveKept(x_kept.data());
    fresh.solve(b.data(), x_fresh.data());
    const double scale = maxAbs(x_fresh);
    EXPECT_LT(maxDiff(x_kept, x_fresh), 1e-12 * scale) << "kept forward solution";
    for (std::uint64_t seed : {21u, 22u}) {
      const std::vector<double> v = randomVector(lat.n, seed);
      ldl.solve(v.data(), x_down.data());
      fresh.solve(v.data(), x_fresh.data());
      EXPECT_LT(maxDiff(x_down, x_fresh), 1e-12 * maxAbs(x_fresh)) << "downdated factor";
    }
    // And both solve the reduced matrix.
    const std::vector<double> ax = lat.multiply(x_kept);
    EXPECT_LT(maxDiff(ax, b), 1e-11 * maxAbs(b));
  }
}

// The determinant ratio of one downdate, 1 - c'·A^-1·c, from an independent solve.
TEST(SparseLdlFactor, DowndateReportsTheDeterminantRatio) {
  SpringLattice lat(9, 8, 1e-3, 4);
  SparseLdlFactor ldl(lat.n, lat.outer.data(), lat.inner.data(), SparseLdlOrdering::kMetis);
  const std::vector<double> v = lat.values();
  ldl.factorize(v.data());
  const std::size_t s = lat.springs.size() / 2;
  int rows[4];
  double c[4];
  lat.column(s, rows, c);
  std::vector<double> cv(lat.n, 0.0), w(lat.n);
  for (int e = 0; e < 4; ++e) cv[rows[e]] = c[e];
  ldl.solve(cv.data(), w.data());
  double ctw = 0;
  for (int e = 0; e < 4; ++e) ctw += c[e] * w[rows[e]];
  const SparseLdlDowndate r = ldl.downdate(rows, c, nullptr, 4);
  ASSERT_TRUE(r.ok);
  EXPECT_NEAR(r.alpha, 1.0 - ctw, 1e-12);
  EXPECT_GT(r.path, 0);
}

// Removing the last springs of a corner node leaves it held by delta alone: the
// last downdate keeps a fraction ~delta/d of the determinant (or CHOLMOD finds a
// non-positive pivot), which the event solver takes for a detaching fragment.
TEST(SparseLdlFactor, DetachingNodeIsReportedNearSingular) {
  constexpr double kDelta = 1e-10;
  SpringLattice lat(8, 8, kDelta, 6);
  SparseLdlFactor ldl(lat.n, lat.outer.data(), lat.inner.data(), SparseLdlOrdering::kMetis);
  const std::vector<double> v = lat.values();
  ldl.factorize(v.data());
  std::vector<std::size_t> corner;
  for (std::size_t k = 0; k < lat.springs.size(); ++k)
    if (lat.springs[k].i == 0) corner.push_back(k);
  ASSERT_GE(corner.size(), 3u);
  for (std::size_t q = 0; q < corner.size(); ++q) {
    int rows[4];
    double c[4];
    lat.column(corner[q], rows, c);
    const SparseLdlDowndate r = ldl.downdate(rows, c, nullptr, 4);
    if (q + 1 < corner.size()) {
      ASSERT_TRUE(r.ok) << q;
      continue;
    }
    EXPECT_TRUE(!r.ok || r.alpha < 1e-6) << "alpha " << r.alpha;
    EXPECT_EQ(ldl.factored(), r.ok);
  }
}

// The kept solve solves the matrix, bitwise the same for 1, 2 and 3 threads
// (a simplicial factor: no BLAS and no threads in the numerics).
// The backward pass runs subtrees of the elimination tree on the threads: the
// same bits on 1, 2 and 3 threads (the lattice is large enough that 2 and 3
// threads do split it under the fill-reducing orderings), before and after downdates (which the pass's copy of
// the factor follows), and the matrix solved.
TEST(SparseLdlFactor, KeptSolveSolvesTheMatrixBitwiseAcrossThreads) {
  SpringLattice lat(64, 60, 1e-3, 8);
  std::vector<double> b = randomVector(lat.n, 9);
  for (SparseLdlOrdering ordering : kOrderings) {
    SpringLattice l = lat;
    std::vector<double> bb = b;
    SparseLdlFactor ldl(l.n, l.outer.data(), l.inner.data(), ordering);
    ldl.factorize(l.values().data());
    ldl.setRightHandSide(bb.data());
    std::mt19937_64 rng(17);
    for (int round = 0; round < 2; ++round) {
      const int saved = omp_get_max_threads();
      std::vector<std::vector<double>> xs;
      for (int threads : {1, 2, 3}) {
        omp_set_num_threads(threads);
        std::vector<double> x(l.n);
        ldl.solveKept(x.data());
        if (threads == 1)
          EXPECT_EQ(ldl.lastBackwardTasks(), 0);
        else if (ordering != SparseLdlOrdering::kGiven)  // the lattice's own numbering is banded: one chain
          EXPECT_GT(ldl.lastBackwardTasks(), 1) << "threads " << threads;
        xs.push_back(std::move(x));
      }
      omp_set_num_threads(saved);
      for (std::size_t t = 1; t < xs.size(); ++t)
        EXPECT_EQ(std::memcmp(xs[t].data(), xs[0].data(), sizeof(double) * l.n), 0)
            << "threads " << t + 1 << ", round " << round;
      const std::vector<double> ax = l.multiply(xs[0]);
      EXPECT_LT(maxDiff(ax, bb), 1e-10 * maxAbs(bb)) << "round " << round;
      for (int k = 0; k < 40; ++k) {  // then break springs
        std::size_t sp;
        do sp = rng() % l.springs.size();
        while (!l.intact[sp]);
        l.intact[sp] = 0;
        int rows[4];
        double c[4];
        l.column(sp, rows, c);
        ASSERT_TRUE(ldl.downdate(rows, c, nullptr, 4).ok);
      }
    }
  }
}

}  // namespace
}  // namespace perigrain
