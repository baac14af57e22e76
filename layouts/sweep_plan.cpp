#include "layouts/sweep_plan.hpp"

#include <stdexcept>
#include <string>

namespace perigrain {

namespace {

void requireSweepable(const Subdomain& sd, const HorizonStencil& h) {
  if (sd.ghost < h.ghostWidth())
    throw std::invalid_argument("evaluate-once sweep: ghost layers " + std::to_string(sd.ghost) +
                                " thinner than the horizon's reach " + std::to_string(h.ghostWidth()));
  if (h.forwardCount() > SweepPlan::kMaxForward)
    throw std::invalid_argument("evaluate-once sweep: " + std::to_string(h.forwardCount()) +
                                " forward offsets, at most " + std::to_string(SweepPlan::kMaxForward) +
                                " (horizon m <= 8)");
}

}  // namespace

SweepPlan::SweepPlan(const Subdomain& sd, const HorizonStencil& h) {
  requireSweepable(sd, h);
  F = h.forwardCount();
  reach = h.ghostWidth();
  for (int f = 0; f < F; ++f) {
    const int k = h.canonicalOfForward(f);
    ox[f] = h.offset(k).ox;
    oy[f] = h.offset(k).oy;
    shell[f] = h.shell(k);
    delta[f] = sd.delta(h.offset(k));
    xi_x[f] = h.xiX(k);
    xi_y[f] = h.xiY(k);
    len[f] = h.length(k);
    inv_len[f] = h.invLength(k);
  }
  for (int k = 0; k < 2 * F; ++k) {
    src_f[k] = h.forwardIndex(k);
    src_dy[k] = h.isForward(k) ? 0 : h.offset(k).oy;
    src_dx[k] = h.isForward(k) ? 0 : h.offset(k).ox;
  }
}

}  // namespace perigrain
