// Disk packings (harness/sample/packing.hpp), meshing (harness/sample/meshing.hpp) and the
// `pack` subcommand (harness/app/pack_command.hpp).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <numbers>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include <unistd.h>

#include "harness/sample/meshing.hpp"
#include "harness/app/pack_command.hpp"
#include "harness/sample/packing.hpp"

namespace perigrain {
namespace {

namespace fs = std::filesystem;

// Generated packings are shared between tests (generation is deterministic).
const Packing& cachedPacking(int grains, std::uint64_t seed) {
  static std::map<std::pair<int, std::uint64_t>, Packing> cache;
  auto it = cache.find({grains, seed});
  if (it == cache.end()) {
    PackingOptions opt;
    opt.grains = grains;
    opt.seed = seed;
    it = cache.emplace(std::make_pair(grains, seed), generatePacking(opt)).first;
  }
  return it->second;
}

double areaFraction(const std::vector<Disk>& disks, double w, double h) {
  double a = 0;
  for (const Disk& d : disks) a += std::numbers::pi * d.r * d.r;
  return a / (w * h);
}

double meanRadius(const std::vector<Disk>& disks) {
  double s = 0;
  for (const Disk& d : disks) s += d.r;
  return s / static_cast<double>(disks.size());
}

// Largest disk-disk overlap by brute force over all N^2/2 pairs (independent of the
// cell lists inside the packing code), in units of the mean radius.
double bruteMaxOverlap(const std::vector<Disk>& disks) {
  double worst = 0;
  for (std::size_t i = 0; i < disks.size(); ++i)
    for (std::size_t j = i + 1; j < disks.size(); ++j) {
      const double dx = disks[j].x - disks[i].x, dy = disks[j].y - disks[i].y;
      worst = std::max(worst, disks[i].r + disks[j].r - std::sqrt(dx * dx + dy * dy));
    }
  return worst / meanRadius(disks);
}

fs::path tempDir() {
  fs::path dir = fs::temp_directory_path() / ("perigrain_test_packing_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  return dir;
}

void expectBitwiseEqual(const Packing& a, const Packing& b) {
  ASSERT_EQ(a.disks.size(), b.disks.size());
  EXPECT_EQ(0, std::memcmp(a.disks.data(), b.disks.data(), a.disks.size() * sizeof(Disk)));
  for (auto [p, q] : {std::pair{a.box_width, b.box_width}, {a.box_height, b.box_height}, {a.phi0, b.phi0},
                      {a.dispersion, b.dispersion}, {a.max_overlap, b.max_overlap}, {a.hexatic, b.hexatic}})
    EXPECT_EQ(0, std::memcmp(&p, &q, sizeof(double)));
  EXPECT_EQ(a.seed, b.seed);
  EXPECT_EQ(a.algorithm, b.algorithm);
  EXPECT_EQ(a.version, b.version);
}

// ------------------------------------------------------------------ quality

class PackingQuality : public ::testing::TestWithParam<std::tuple<int, int>> {};

TEST_P(PackingQuality, DenseInsideWallsSmallOverlapsAmorphous) {
  const auto [grains, seed] = GetParam();
  const Packing& p = cachedPacking(grains, static_cast<std::uint64_t>(seed));
  ASSERT_EQ(p.disks.size(), static_cast<std::size_t>(grains));
  // phi0 >= 0.80. Exception: 50 disks in a walled box of ~7 diameters, where half
  // the area lies within one diameter of a wall and the wall layers are loose, jam
  // at 0.76-0.79 (even a perfect hexagonal crystal in that box only reaches ~0.83).
  const double floor = grains >= 200 ? 0.80 : 0.76;
  EXPECT_GE(p.phi0, floor);
  EXPECT_LE(p.phi0, 0.82 * (1 + 1e-12));  // never denser than the target
  if (grains >= 1000) {
    EXPECT_NEAR(p.phi0, 0.82, 1e-9);  // walls matter little: the target is reached
  }
  EXPECT_NEAR(p.phi0, areaFraction(p.disks, p.box_width, p.box_height), 1e-15);
  EXPECT_NEAR(meanRadius(p.disks), 0.5, 1e-14);  // lengths in mean diameters
  const double brute = bruteMaxOverlap(p.disks);
  EXPECT_LE(brute, 0.01);
  EXPECT_NEAR(p.max_overlap, std::max(brute, 0.0), 1e-12);
  for (const Disk& d : p.disks) {
    EXPECT_GE(d.x - d.r, 0.0);
    EXPECT_LE(d.x + d.r, p.box_width);
    EXPECT_GE(d.y - d.r, 0.0);
    EXPECT_LE(d.y + d.r, p.box_height);
    // Radii uniform in [0.85, 1.15] * 0.5 before normalising the mean (which moves
    // them by a few percent at most for N >= 50).
    EXPECT_GT(d.r, 0.85 * 0.5 * 0.95);
    EXPECT_LT(d.r, 1.15 * 0.5 * 1.05);
  }
  EXPECT_NEAR(p.box_width / p.box_height, 1.0, 1e-12);
  EXPECT_LT(p.hexatic, 0.5);
  EXPECT_EQ(p.hexatic, hexaticOrder(p.disks, p.box_width, p.box_height));
  EXPECT_EQ(p.version, "perigrain-pack 1");
  EXPECT_EQ(p.seed, static_cast<std::uint64_t>(seed));
}

INSTANTIATE_TEST_SUITE_P(Sizes, PackingQuality,
                         ::testing::Combine(::testing::Values(50, 200, 1000), ::testing::Values(1, 2, 3)));

TEST(Packing, TwoThousandDisks) {
  PackingOptions opt;
  opt.grains = 2000;
  opt.seed = 11;
  const Packing p = generatePacking(opt);
  ASSERT_EQ(p.disks.size(), 2000u);
  EXPECT_GE(p.phi0, 0.81);
  EXPECT_LE(bruteMaxOverlap(p.disks), 0.01);
  EXPECT_LT(p.hexatic, 0.5);
}

TEST(Packing, AspectAndBoxOptions) {
  PackingOptions opt;
  opt.grains = 300;
  opt.aspect = 2.0;
  const Packing p = generatePacking(opt);
  EXPECT_NEAR(p.box_width / p.box_height, 2.0, 1e-12);
  EXPECT_GE(p.phi0, 0.80);
  EXPECT_LE(bruteMaxOverlap(p.disks), 0.01);

  // A given box, N derived from it: N = round(phi * W * H / (pi <r^2>)).
  PackingOptions box;
  box.box_width = 20;
  box.box_height = 10;
  box.dispersion = 0.15;
  const Packing q = generatePacking(box);
  const double mean_r2 = 0.25 + 0.15 * 0.15 / 12;
  EXPECT_EQ(q.disks.size(), static_cast<std::size_t>(std::lround(0.82 * 200 / (std::numbers::pi * mean_r2))));
  EXPECT_NEAR(q.box_width / q.box_height, 2.0, 1e-12);
  EXPECT_NEAR(q.box_width, 20.0, 0.2);  // grows only if the packing jammed below the target
  EXPECT_LE(bruteMaxOverlap(q.disks), 0.01);
}

TEST(Packing, TinyAndBadOptions) {
  PackingOptions one;
  one.grains = 1;  // one disk cannot fill 82% of a square: it ends touching the walls
  const Packing p = generatePacking(one);
  ASSERT_EQ(p.disks.size(), 1u);
  EXPECT_NEAR(p.phi0, std::numbers::pi / 4, 1e-12);

  auto bad = [](auto edit) {
    PackingOptions o;
    o.grains = 10;
    edit(o);
    EXPECT_THROW(generatePacking(o), std::invalid_argument);
  };
  bad([](PackingOptions& o) { o.grains = -1; });
  bad([](PackingOptions& o) { o.grains = 0; });  // and no box
  bad([](PackingOptions& o) { o.dispersion = -0.1; });
  bad([](PackingOptions& o) { o.dispersion = 1.0; });
  bad([](PackingOptions& o) { o.target_phi0 = 0.95; });
  bad([](PackingOptions& o) { o.aspect = 0; });
  bad([](PackingOptions& o) { o.box_width = 5; });  // height missing
}

TEST(Packing, BitwiseDeterministic) {
  for (auto [grains, seed] : {std::pair{200, 7}, {1000, 2}}) {
    PackingOptions opt;
    opt.grains = grains;
    opt.seed = static_cast<std::uint64_t>(seed);
    const Packing a = generatePacking(opt);
    const Packing b = generatePacking(opt);
    expectBitwiseEqual(a, b);
  }
  // Different seeds give different packings.
  EXPECT_NE(cachedPacking(200, 1).disks[0].x, cachedPacking(200, 2).disks[0].x);
}

TEST(Packing, HexaticOrderOfCrystalAndGas) {
  // Hexagonal crystal of equal touching disks: |psi6| = 1 (edge disks included: every
  // neighbour direction is a multiple of 60 degrees).
  std::vector<Disk> crystal;
  for (int row = 0; row < 12; ++row)
    for (int col = 0; col < 12; ++col)
      crystal.push_back({1.0 + col + 0.5 * (row % 2), 1.0 + row * std::sqrt(3.0) / 2, 0.5});
  EXPECT_NEAR(hexaticOrder(crystal, 15, 12), 1.0, 1e-12);
  // Square lattice: exp(6i·0) = 1 and exp(6i·pi/2) = -1, so an interior disk's four
  // neighbours cancel (psi6_i = 0); only edge disks contribute.
  std::vector<Disk> square;
  for (int row = 0; row < 10; ++row)
    for (int col = 0; col < 10; ++col) square.push_back({1.0 + col, 1.0 + row, 0.5});
  EXPECT_LT(hexaticOrder(square, 12, 12), 0.2);
  // Isolated disks have no neighbours: 0.
  EXPECT_EQ(hexaticOrder({{1, 1, 0.1}, {5, 5, 0.1}}, 10, 10), 0.0);
}

// ------------------------------------------------------------------ shrink

TEST(Packing, ShrinkToPhiIsExactAndKeepsCentres) {
  const Packing& p = cachedPacking(200, 1);
  for (double phi : {0.3, 0.5, 0.7}) {
    const std::vector<Disk> s = shrinkToPhi(p, phi);
    ASSERT_EQ(s.size(), p.disks.size());
    EXPECT_NEAR(areaFraction(s, p.box_width, p.box_height), phi, 1e-12 * phi);
    const double k = s[0].r / p.disks[0].r;
    EXPECT_NEAR(k, std::sqrt(phi / p.phi0), 1e-14);
    for (std::size_t i = 0; i < s.size(); ++i) {
      EXPECT_EQ(s[i].x, p.disks[i].x);
      EXPECT_EQ(s[i].y, p.disks[i].y);
      EXPECT_NEAR(s[i].r / p.disks[i].r, k, 1e-15);
    }
  }
  EXPECT_THROW(shrinkToPhi(p, 0.0), std::invalid_argument);
  EXPECT_THROW(shrinkToPhi(p, p.phi0 + 0.01), std::invalid_argument);
}

// ------------------------------------------------------------------ file format

TEST(PackingFile, RoundTripIsExact) {
  const fs::path path = tempDir() / "round_trip.csv";
  for (int grains : {50, 1000}) {
    const Packing& p = cachedPacking(grains, 3);
    writePacking(p, path.string());
    EXPECT_FALSE(fs::exists(path.string() + ".tmp"));
    const Packing q = readPacking(path.string());
    expectBitwiseEqual(p, q);
  }
  fs::remove_all(path.parent_path());
}

struct BadFile {
  const char* name;
  std::string text;
  int line;  // line the error must name
};

TEST(PackingFile, MalformedFilesNameTheLine) {
  const std::string head =
      "# box_width = 10\n"
      "# box_height = 10\n"
      "# phi0 = 0.5\n"
      "# N = 2\n";
  const std::string ok_rows = "0,1,1,0.5\n1,3,3,0.5\n";
  const std::vector<BadFile> cases = {
      {"missing header", head + ok_rows, 5},
      {"wrong header", head + "id,x,y\n" + ok_rows, 5},
      {"empty file", "", 1},
      {"missing box_height", "# box_width = 10\n# phi0 = 0.5\nid,x,y,r\n0,1,1,0.5\n", 3},
      {"missing phi0", "# box_width = 10\n# box_height = 10\nid,x,y,r\n0,1,1,0.5\n", 3},
      {"non-numeric box_width", "# box_width = ten\n# box_height = 10\n# phi0 = 0.5\nid,x,y,r\n", 1},
      {"comment without =", "# box_width = 10\n# just a remark\n", 2},
      {"duplicate key", "# box_width = 10\n# box_width = 11\n", 2},
      {"bad version", "# box_width = 10\n# version = perigrain-pack 2\n", 2},
      {"non-numeric x", head + "id,x,y,r\n0,1,1,0.5\n1,abc,3,0.5\n", 7},
      {"trailing junk in r", head + "id,x,y,r\n0,1,1,0.5x\n1,3,3,0.5\n", 6},
      {"nan y", head + "id,x,y,r\n0,1,nan,0.5\n1,3,3,0.5\n", 6},
      {"too few columns", head + "id,x,y,r\n0,1,1,0.5\n1,3,3\n", 7},
      {"too many columns", head + "id,x,y,r\n0,1,1,0.5,9\n1,3,3,0.5\n", 6},
      {"N mismatch", head + "id,x,y,r\n0,1,1,0.5\n", 4},
      {"zero radius", head + "id,x,y,r\n0,1,1,0\n1,3,3,0.5\n", 6},
      {"negative radius", head + "id,x,y,r\n0,1,1,0.5\n1,3,3,-0.5\n", 7},
      {"centre outside", head + "id,x,y,r\n0,1,1,0.5\n1,3,10.5,0.5\n", 7},
      {"duplicate id", head + "id,x,y,r\n0,1,1,0.5\n0,3,3,0.5\n", 7},
      {"non-sequential id", head + "id,x,y,r\n1,1,1,0.5\n2,3,3,0.5\n", 6},
      {"non-integer id", head + "id,x,y,r\n0.5,1,1,0.5\n1,3,3,0.5\n", 6},
      {"blank row", head + "id,x,y,r\n0,1,1,0.5\n\n1,3,3,0.5\n", 7},
  };
  const fs::path path = tempDir() / "bad.csv";
  for (const BadFile& c : cases) {
    {
      std::ofstream f(path, std::ios::binary | std::ios::trunc);
      f << c.text;
    }
    const std::string expected = path.string() + ":" + std::to_string(c.line) + ": ";
    try {
      readPacking(path.string());
      ADD_FAILURE() << c.name << ": no PackingError";
    } catch (const PackingError& e) {
      EXPECT_NE(std::string(e.what()).find(expected), std::string::npos)
          << c.name << ": message '" << e.what() << "' lacks '" << expected << "'";
    } catch (const std::exception& e) {
      ADD_FAILURE() << c.name << ": wrong exception type: " << e.what();
    }
  }
  // The good variant of the same file reads, CRLF line ends included.
  {
    std::ofstream f(path, std::ios::binary | std::ios::trunc);
    f << "# box_width = 10\r\n# box_height = 10\r\n# phi0 = 0.5\r\n# N = 2\r\n# unknown_key = ignored\r\n"
         "id,x,y,r\r\n0,1,1,0.5\r\n1,+3,3e0,0.5\r\n";
  }
  const Packing p = readPacking(path.string());
  ASSERT_EQ(p.disks.size(), 2u);
  EXPECT_EQ(p.disks[1].x, 3.0);
  EXPECT_EQ(p.box_height, 10.0);
  EXPECT_THROW(readPacking((tempDir() / "does_not_exist.csv").string()), PackingError);
  fs::remove_all(path.parent_path());
}

// ------------------------------------------------------------------ meshing

TEST(Meshing, MeshedFractionMatchesDisks) {
  const Packing& p = cachedPacking(200, 1);
  for (double phi : {0.5, 0.7}) {
    const std::vector<Disk> s = shrinkToPhi(p, phi);
    const MeshedSample m = meshDisks(s, p.box_width, p.box_height, 50);
    EXPECT_EQ(m.nx, static_cast<int>(std::lround(p.box_width * 50)));
    EXPECT_EQ(m.ny, static_cast<int>(std::lround(p.box_height * 50)));
    EXPECT_DOUBLE_EQ(m.dx, 0.02);
    ASSERT_EQ(m.phase.size(), static_cast<std::size_t>(m.nx) * m.ny);
    ASSERT_EQ(m.grain.size(), m.phase.size());
    EXPECT_NEAR(m.meshed_phi, phi, 0.01);
  }
}

TEST(Meshing, GrainIdsAreConsistent) {
  // The unshrunk packing has (small) overlaps, so some nodes lie in two disks.
  const Packing& p = cachedPacking(200, 2);
  const MeshedSample m = meshDisks(p.disks, p.box_width, p.box_height, 20);
  long in_two = 0, grain_nodes = 0;
  for (int iy = 0; iy < m.ny; ++iy)
    for (int ix = 0; ix < m.nx; ++ix) {
      const double x = (ix + 0.5) * m.dx, y = (iy + 0.5) * m.dx;
      int inside = 0, nearest = -1;
      double best = 1e300;
      for (std::size_t g = 0; g < p.disks.size(); ++g) {
        const double dx = x - p.disks[g].x, dy = y - p.disks[g].y, d2 = dx * dx + dy * dy;
        if (d2 < p.disks[g].r * p.disks[g].r) {
          ++inside;
          if (d2 < best) {
            best = d2;
            nearest = static_cast<int>(g);
          }
        }
      }
      const std::size_t k = static_cast<std::size_t>(iy) * m.nx + ix;
      if (inside > 1) ++in_two;
      grain_nodes += inside > 0;
      ASSERT_EQ(m.grain[k], inside == 0 ? -1 : nearest) << "node " << ix << "," << iy;
      ASSERT_EQ(m.phase[k], inside == 0 ? kPhaseMatrix : kPhaseGrain);
    }
  EXPECT_EQ(m.meshed_phi, static_cast<double>(grain_nodes) / (static_cast<double>(m.nx) * m.ny));
  (void)in_two;  // may be 0 or a few: both are fine

  // Hand-made: nodes at 0.25, 0.75, ... (2 nodes per diameter, exact in binary).
  // Disk 0 at (0.75, 0.75) r = 0.5: node (0.25, 0.75) is at distance exactly 0.5,
  // NOT inside (strict). Disk 1 at (1.5, 0.75) r = 0.8 overlaps disk 0; node
  // (1.25, 0.75) is inside both and nearer to disk 1.
  const MeshedSample h = meshDisks({{0.75, 0.75, 0.5}, {1.5, 0.75, 0.8}}, 3.0, 2.0, 2);
  ASSERT_EQ(h.nx, 6);
  ASSERT_EQ(h.ny, 4);
  auto id = [&](int ix, int iy) { return h.grain[static_cast<std::size_t>(iy) * h.nx + ix]; };
  EXPECT_EQ(id(0, 1), -1);  // (0.25, 0.75): on disk 0's circle
  EXPECT_EQ(id(1, 1), 0);   // (0.75, 0.75): centre of disk 0
  EXPECT_EQ(id(2, 1), 1);   // (1.25, 0.75): in both, nearer disk 1
  EXPECT_EQ(id(3, 1), 1);   // (1.75, 0.75)
  EXPECT_EQ(id(5, 1), -1);  // (2.75, 0.75)
  EXPECT_EQ(id(1, 3), -1);  // (0.75, 1.75)
}

// ------------------------------------------------------------------ pack command

int runCli(const std::string& args) {
  CLI::App app{"perigrain"};
  addPackCommand(app);
  try {
    app.parse(args, false);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  return 0;
}

TEST(PackCommand, WritesFileAndRejectsBadValuesWithCode2) {
  const fs::path dir = tempDir();
  const std::string out = (dir / "cli.csv").string(), png = (dir / "cli.png").string();
  EXPECT_EQ(runCli("pack --grains 60 --seed 4 --out " + out + " --png " + png + " --quiet"), 0);
  const Packing p = readPacking(out);
  EXPECT_EQ(p.disks.size(), 60u);
  EXPECT_EQ(p.seed, 4u);
  EXPECT_TRUE(fs::exists(png));
  PackingOptions opt;
  opt.grains = 60;
  opt.seed = 4;
  expectBitwiseEqual(p, generatePacking(opt));

  for (const char* bad : {"--grains 0", "--grains 10 --dispersion 0.5", "--grains 10 --dispersion -0.1",
                          "--grains 10 --aspect 0", "--grains 10 --phi0 0.4", "--grains 10 --phi0 0.9"})
    EXPECT_EQ(runCli(std::string("pack ") + bad + " --out " + out), 2) << bad;
  EXPECT_NE(runCli("pack --out " + out), 0);  // --grains is required
  fs::remove_all(dir);
}

}  // namespace
}  // namespace perigrain
