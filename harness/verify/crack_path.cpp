#include "harness/verify/crack_path.hpp"

#include <cmath>
#include <limits>
#include <utility>

#include "harness/io/fields_file.hpp"
#include "kernel/horizon.hpp"

namespace perigrain {

namespace fs = std::filesystem;

std::optional<DamageField> readFinalDamage(const fs::path& h5) {
  const std::optional<FieldsReader> r = FieldsReader::open(h5.string());
  FieldsSnapshot last;
  if (!r || r->snapshotCount() == 0 || !r->snapshot(r->snapshotCount() - 1, last)) return std::nullopt;
  return DamageField{r->nx(), r->ny(), std::move(last.damage)};
}

// The crack path y_c(x), in node rows: for every column, the n-weighted median row
// of the nodes with n >= 0.3 of the full neighbour count (at m = 3 the rows next to
// a straight crack have n ~ 12/28, the second rows ~ 7/28, the third 1/28: the
// two faces), leaving out skip_rows rows at the top and bottom (the grips and one
// horizon next to them, where the driver's grips break bonds of their own,
// docs/accuracy.md section 9). NaN where a column has no such node. The median,
// not the mean, so that a short side branch does not move the path.
std::vector<double> crackPath(const DamageField& f, double m, int skip_rows) {
  const double threshold = 0.3 * HorizonStencil(m, 1.0).size();
  std::vector<double> path(f.nx, std::numeric_limits<double>::quiet_NaN());
  for (int ix = 0; ix < f.nx; ++ix) {
    std::vector<std::pair<int, double>> w;  // (row, weight) in increasing row
    double total = 0;
    for (int iy = skip_rows; iy < f.ny - skip_rows; ++iy) {
      const double n = f.n[static_cast<std::size_t>(iy) * f.nx + ix];
      if (n >= threshold) {
        w.push_back({iy, n});
        total += n;
      }
    }
    if (w.empty()) continue;
    double acc = 0;
    for (const auto& [iy, n] : w) {
      acc += n;
      if (acc >= 0.5 * total) {
        path[ix] = iy;
        break;
      }
    }
  }
  return path;
}

PathDistance pathDistance(const std::vector<double>& a, const std::vector<double>& ref) {
  PathDistance d;
  if (a.size() != ref.size()) return d;
  double sum = 0;
  int both = 0, in_ref = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (!std::isfinite(ref[i])) continue;
    ++in_ref;
    if (!std::isfinite(a[i])) continue;
    ++both;
    sum += std::abs(a[i] - ref[i]);
  }
  if (both > 0) d.mean_dx = sum / both;
  if (in_ref > 0) d.shared = static_cast<double>(both) / in_ref;
  return d;
}

}  // namespace perigrain
