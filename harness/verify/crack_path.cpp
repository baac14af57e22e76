#include "harness/verify/crack_path.hpp"

#include <fmt/format.h>
#include <hdf5.h>

#include <cmath>
#include <limits>

namespace perigrain {

namespace fs = std::filesystem;

std::optional<DamageField> readFinalDamage(const fs::path& h5) {
  H5E_auto2_t old_func;
  void* old_data;
  H5Eget_auto2(H5E_DEFAULT, &old_func, &old_data);
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // a missing file is reported by the caller
  std::optional<DamageField> out;
  const hid_t f = H5Fopen(h5.string().c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f >= 0) {
    DamageField d;
    const hid_t anx = H5Aopen(f, "nx", H5P_DEFAULT), any = H5Aopen(f, "ny", H5P_DEFAULT);
    if (anx >= 0 && any >= 0 && H5Aread(anx, H5T_NATIVE_INT, &d.nx) >= 0 && H5Aread(any, H5T_NATIVE_INT, &d.ny) >= 0) {
      int last = -1;
      while (H5Lexists(f, fmt::format("snapshot_{:04d}", last + 1).c_str(), H5P_DEFAULT) > 0) ++last;
      if (last >= 0) {
        const hid_t ds = H5Dopen2(f, fmt::format("snapshot_{:04d}/damage", last).c_str(), H5P_DEFAULT);
        if (ds >= 0) {
          d.n.resize(static_cast<std::size_t>(d.nx) * d.ny);
          if (H5Dread(ds, H5T_NATIVE_UINT16, H5S_ALL, H5S_ALL, H5P_DEFAULT, d.n.data()) >= 0) out = std::move(d);
          H5Dclose(ds);
        }
      }
    }
    if (anx >= 0) H5Aclose(anx);
    if (any >= 0) H5Aclose(any);
    H5Fclose(f);
  }
  H5Eset_auto2(H5E_DEFAULT, old_func, old_data);
  return out;
}

// The crack path y_c(x), in node rows: for every column, the n-weighted median row
// of the nodes with n >= 0.3 of the full neighbour count (at m = 3 the rows next to
// a straight crack have n ~ 12/28, the second rows ~ 7/28, the third 1/28: the
// two faces), leaving out skip_rows rows at the top and bottom (the grips and one
// horizon next to them, where the driver's grips break bonds of their own,
// docs/accuracy.md section 9). NaN where a column has no such node. The median,
// not the mean, so that a short side branch does not move the path.
std::vector<double> crackPath(const DamageField& f, double m, int skip_rows) {
  int neighbours = 0;
  const int r = static_cast<int>(std::floor(m));
  for (int i = -r; i <= r; ++i)
    for (int j = -r; j <= r; ++j)
      if ((i || j) && i * i + j * j <= m * m * (1 + 1e-12)) ++neighbours;
  const double threshold = 0.3 * neighbours;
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
