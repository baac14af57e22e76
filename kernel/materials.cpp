#include "kernel/materials.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "kernel/bond_physics.hpp"

namespace perigrain {

std::string_view bondClassName(BondClass c) {
  switch (c) {
    case BondClass::Matrix: return "matrix";
    case BondClass::Grain: return "grain";
    case BondClass::Interface: return "interface";
    case BondClass::InterGrain: return "inter_grain";
  }
  return "?";
}

PhaseProperties interPhase(const PhaseProperties& a, const PhaseProperties& b, const PairOverride& o) {
  PhaseProperties p;
  p.E = o.E.value_or(std::min(a.E, b.E));
  if (o.G) {
    p.G = *o.G;
  } else {
    const double K = 0.5 * (toughness(a.E, a.G) + toughness(b.E, b.G));
    p.G = K * K / p.E;
  }
  p.density = 0.5 * (a.density + b.density);  // unused: bonds carry no mass
  return p;
}

BondPhysics::BondPhysics(const MaterialModel& model, double dx, double horizon)
    : model_(model), dx_(dx), horizon_(horizon) {
  auto check = [](const PhaseProperties& p, const char* what) {
    if (!(p.E > 0 && p.G > 0 && p.density > 0) || !std::isfinite(p.E) || !std::isfinite(p.G) ||
        !std::isfinite(p.density))
      throw std::invalid_argument(std::string(what) + ": E, G and density must be finite and > 0");
  };
  check(model.matrix, "matrix");
  check(model.grain, "grain");
  const PhaseProperties interface = interPhase(model.matrix, model.grain, model.interface);
  PairOverride inter_grain = model.inter_grain;
  if (!inter_grain.E) inter_grain.E = interface.E;
  if (!inter_grain.G) inter_grain.G = interface.G;
  const PhaseProperties inter = interPhase(model.grain, model.grain, inter_grain);
  const std::array<PhaseProperties, kBondClassCount> props{model.matrix, model.grain, interface, inter};
  for (int c = 0; c < kBondClassCount; ++c) {
    check(props[c], "bond class");
    BondClassConstants& bc = classes_[c];
    bc.E = props[c].E;
    bc.G = props[c].G;
    bc.c = microModulus(bc.E, horizon);
    bc.k = bondStiffness(bc.c, dx);
    bc.s0 = criticalStretch(bc.E, bc.G, horizon);
    k_[c] = bc.k;
    s0_[c] = bc.s0;
  }
}

double BondPhysics::nodeMassOf(std::uint8_t phase) const {
  if (phase == kPhaseMatrix) return nodeMass(model_.matrix.density, dx_);
  if (phase == kPhaseVoid) return 0.0;
  return nodeMass(model_.grain.density, dx_);
}

}  // namespace perigrain
