// The crack path of a run from its final damage field, and the distance between
// two paths: the crack-path error of `perigrain verify --pareto` (docs/accuracy.md).
#pragma once
#include <cstdint>
#include <filesystem>
#include <limits>
#include <optional>
#include <vector>

namespace perigrain {

// The final broken-bond count n(x) of a run on its grid.
struct DamageField {
  int nx = 0, ny = 0;
  std::vector<std::uint16_t> n;  // row-major, index iy * nx + ix (harness/io/fields_file.hpp)
};
// The last snapshot's damage of a fields.h5; nullopt if it cannot be read.
std::optional<DamageField> readFinalDamage(const std::filesystem::path& h5);
// y_c(x) in node rows, one per column (NaN: no crack in that column): the
// n-weighted median row of the nodes with n >= 0.3 x the neighbour count of
// horizon m, skipping skip_rows rows at the top and at the bottom.
std::vector<double> crackPath(const DamageField& f, double m, int skip_rows);
struct PathDistance {
  double mean_dx = std::numeric_limits<double>::quiet_NaN();  // mean |y_c - y_c,ref| in dx over shared columns
  double shared = 0;  // fraction of the reference's crack columns where the run has one too
};
PathDistance pathDistance(const std::vector<double>& path, const std::vector<double>& reference);

}  // namespace perigrain
