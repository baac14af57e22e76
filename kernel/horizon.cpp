#include "kernel/horizon.hpp"

#include "kernel/bond_physics.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <stdexcept>
#include <string>

namespace perigrain {

HorizonStencil::HorizonStencil(double horizon_m, double dx) : m_(horizon_m), dx_(dx) {
  if (!(horizon_m >= 1.0 && horizon_m <= 8.0))
    throw std::invalid_argument("horizon m = h/dx must lie in [1, 8], got " + std::to_string(horizon_m));
  if (!(dx > 0.0) || !std::isfinite(dx)) throw std::invalid_argument("grid spacing dx must be > 0");
  ghost_ = static_cast<int>(std::ceil(horizon_m - 1e-12));
  // |xi| <= m dx, decided in integers where m is (nearly) integral so that m = 3
  // keeps (2,2) (8 <= 9) and (0,3) (9 <= 9) without floating-point doubt.
  const double m2 = horizon_m * horizon_m;
  for (int oy = -ghost_; oy <= ghost_; ++oy)
    for (int ox = -ghost_; ox <= ghost_; ++ox) {
      if (ox == 0 && oy == 0) continue;
      if (static_cast<double>(ox * ox + oy * oy) <= m2 * (1.0 + 1e-12)) offsets_.push_back({ox, oy});
    }
  // Loops above already produce lexicographic (oy, ox) order.
  std::map<int, int> shell_of_sq;
  for (const auto& o : offsets_) shell_of_sq.emplace(o.ox * o.ox + o.oy * o.oy, 0);
  int s = 0;
  for (auto& [sq, idx] : shell_of_sq) {
    idx = s++;
    shell_length_.push_back(std::sqrt(static_cast<double>(sq)) * dx);
  }
  for (const auto& o : offsets_) {
    int sq = o.ox * o.ox + o.oy * o.oy;
    // The same expression the kernel uses for deformed bonds, so s = 0 exactly at rest.
    const double len = deformedLength(o.ox * dx, o.oy * dx);
    length_.push_back(len);
    inv_length_.push_back(1.0 / len);
    shell_.push_back(shell_of_sq[sq]);
  }
}

}  // namespace perigrain
