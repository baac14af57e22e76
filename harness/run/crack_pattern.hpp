// How the final crack met the grains it reached: the abstract's "three types of
// crack patterns depending on the toughness ratio", told apart per grain from the
// broken bonds of the final state (broken_bonds.csv) and the grain of every node.
//
// Per grain (centre: the mean of its nodes; radius r: of the disk of its node
// count, r = sqrt(N/pi) dx), from the bonds the run broke, in grid units:
//  - reached: a broken bond's midpoint lies within r + h of the centre (the crack
//    came within one horizon of the grain);
//  - crossed: at least kCrackLength·r·n_line bonds inside the grain (both ends in
//    it) broke (n_line: the bonds that cross a unit length of a straight line, from
//    the horizon): a crack through the grain over at least half its radius;
//  - deflected: not crossed, and as many bonds joining the grain to the rest broke:
//    a crack along at least that length of its interface;
//  - bypassed: reached, neither (the crack passed by in the matrix).
// Grains cut by the sample's edges are left out (their centre and radius are not
// the disk's).
#pragma once
#include <cstdint>
#include <span>
#include <vector>

#include "kernel/horizon.hpp"

namespace perigrain {

struct BrokenBond {
  int ix, iy, jx, jy;  // owner and partner node, grid indices
};

// Rank 0's view of a finished run: the whole grid's phase and grain id (row-major,
// nx·ny) and every bond broken since the start (the notch's bonds excluded).
struct BrokenBondMap {
  int nx = 0, ny = 0;
  std::vector<std::uint8_t> phase;
  std::vector<std::int32_t> grain;
  std::vector<BrokenBond> bonds;
};

struct CrackAtGrains {
  int grains = 0;   // whole grains (not cut by an edge)
  int reached = 0;  // of them, reached by the crack
  int crossed = 0, deflected = 0, bypassed = 0;  // reached = crossed + deflected + bypassed
  // The run's type: the most frequent of the three among the reached grains
  // ("crossed" > "deflected" > "bypassed" on ties), "none" if no grain was reached.
  const char* dominant() const;
};

// The length of crack, in grain radii, that counts as crossing a grain or running
// along its interface.
inline constexpr double kCrackLength = 0.5;

// Bonds of `h` that cross a unit length (dx) of a straight line along x.
int bondsCrossingUnitLine(const HorizonStencil& h);

CrackAtGrains crackAtGrains(const BrokenBondMap& map, const HorizonStencil& h);

}  // namespace perigrain
