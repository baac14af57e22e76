// Phases, bond classes and the per-class bond constants (paper, Sec. 2).
#pragma once
#include <array>
#include <cstdint>
#include <optional>
#include <string_view>

namespace perigrain {

// Node phases on the grid.
inline constexpr std::uint8_t kPhaseMatrix = 0;
inline constexpr std::uint8_t kPhaseGrain = 1;
inline constexpr std::uint8_t kPhaseVoid = 255;  // no material: no bonds, no mass

// Every bond belongs to one class; its constants (k, s0) are those of the class.
//  - Matrix:     both ends in the matrix.
//  - Grain:      both ends in the same grain.
//  - Interface:  one end in a grain, one in the matrix (E_ab = min, K_ab = mean).
//  - InterGrain: the two ends in two different grains. At phi = 0.7 formerly
//    touching grains are closer than the horizon, so such bonds exist. By default
//    they take the Interface values: the bond crosses the matrix gap between the
//    grains, i.e. two grain–matrix boundaries, and welding them with grain values
//    would fuse neighbouring grains into one body that a crack could not pass
//    between; a per-pair override can say otherwise.
enum class BondClass : std::uint8_t { Matrix = 0, Grain = 1, Interface = 2, InterGrain = 3 };
inline constexpr int kBondClassCount = 4;
std::string_view bondClassName(BondClass c);

struct PhaseProperties {
  double E = 1.0;        // Young's modulus
  double G = 1.0;        // fracture energy
  double density = 1.0;  // mass density
};

struct PairOverride {
  std::optional<double> E, G;
};

// The user's material description.
struct MaterialModel {
  PhaseProperties matrix, grain;
  PairOverride interface, inter_grain;
};

// The constants of one bond class.
struct BondClassConstants {
  double E = 0, G = 0;  // resolved modulus and fracture energy
  double c = 0;         // micro-modulus (Eq. 4)
  double k = 0;         // bond stiffness c·dx^4 (Eq. 7)
  double s0 = 0;        // critical stretch (Eq. 6)
};

// Inter-phase rule (paper, Sec. 2): E_ab = min(E_a, E_b) and G_ab such that
// K_ab = (K_a + K_b)/2, i.e. G_ab = K_ab^2 / E_ab. Overrides replace either value.
PhaseProperties interPhase(const PhaseProperties& a, const PhaseProperties& b, const PairOverride& o);

// Everything the force kernel needs to know about materials, resolved for one
// grid spacing and horizon.
class BondPhysics {
 public:
  BondPhysics(const MaterialModel& model, double dx, double horizon);

  const BondClassConstants& constants(BondClass c) const { return classes_[static_cast<int>(c)]; }
  const MaterialModel& model() const { return model_; }
  double dx() const { return dx_; }
  double horizon() const { return horizon_; }
  double nodeMassOf(std::uint8_t phase) const;

  // The class of the bond between two present nodes. Symmetric in (i, j), and
  // written without branches (selects only), so that the force passes can
  // vectorise it over a row of bonds.
  static constexpr BondClass classify(std::uint8_t phase_i, std::int32_t grain_i, std::uint8_t phase_j,
                                      std::int32_t grain_j) {
    const bool matrix_i = phase_i == kPhaseMatrix, matrix_j = phase_j == kPhaseMatrix;
    return matrix_i && matrix_j     ? BondClass::Matrix
           : !matrix_i && !matrix_j ? (grain_i == grain_j ? BondClass::Grain : BondClass::InterGrain)
                                    : BondClass::Interface;
  }

  // k and s0 of the class, laid out for the kernel's inner loop.
  const double* stiffnessTable() const { return k_.data(); }
  const double* criticalStretchTable() const { return s0_.data(); }

 private:
  MaterialModel model_;
  double dx_, horizon_;
  std::array<BondClassConstants, kBondClassCount> classes_{};
  std::array<double, kBondClassCount> k_{}, s0_{};
};

}  // namespace perigrain
