// Pictures of a run without Python: crack maps of the damage field n(x) and line plots
// (stress-strain curves, snap-back traces). Both are PNGs drawn with harness/io/image.hpp.
#pragma once
#include <cstdint>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "harness/io/image.hpp"
#include "harness/io/atomic_file.hpp"
#include "harness/io/fields_file.hpp"

namespace perigrain {

// Colours of the crack map (exposed so that tests and legends agree with the renderer).
inline constexpr Rgb kMatrixTone{205, 205, 205};  // light grey
inline constexpr Rgb kGrainTone{230, 205, 160};   // light tan
inline constexpr Rgb kVoidTone{255, 255, 255};
inline constexpr Rgb kNotchTone{31, 119, 180};    // matplotlib's tab:blue: apart from the
                                                  // damage scale's pale-to-black colours

// The damage scale of every crack map (this renderer, share/perigrain/run/figures.py and
// the study's figures): matplotlib's "inferno" reversed, pale for a bond or two broken,
// black at n = neighbours / 2 and beyond (a node on a straight crack line loses up to 11
// of its 28 bonds at m = 3; more only in fragments).
inline int damageScaleTop(int neighbours) { return neighbours / 2 > 1 ? neighbours / 2 : 1; }
Rgb damageColor(int n, int neighbours);

// Where renderCrackMap puts the grid in the picture. The map is scaled so that its longer
// side is ~800 px; when the grid is smaller each node covers >= 1 px, when it is larger
// each pixel covers a block of nodes and shows their maximum damage.
struct CrackMapFrame {
  int nx = 0, ny = 0;
  int image_width = 0, image_height = 0;
  int map_x0 = 0, map_y0 = 0, map_width = 0, map_height = 0;  // the grid's pixels, top-left
  // Nodes shown by map pixel column px (0-based inside the map): [first, last).
  std::pair<int, int> nodeColumns(int px) const;
  std::pair<int, int> nodeRows(int py) const;  // py counted from the map's top: high iy first
  // Image pixel (x, y) showing node (ix, iy); y is flipped so that iy = 0 is at the bottom.
  std::pair<int, int> pixelOfNode(int ix, int iy) const;
};
CrackMapFrame crackMapFrame(int nx, int ny);

// Crack map: phases in two tones (matrix light grey, grains light tan), nodes with damage
// n > 0 coloured on top by damageColor(n, neighbours) (neighbours = bonds of a full
// interior node, e.g. 28), voids white, the notch as a blue line from the left
// edge to x = notch_length at y = notch_y (length units; notch_length <= 0: none), a
// colour bar and a title. Throws std::invalid_argument if the arrays do not hold nx*ny
// values, std::runtime_error if the PNG cannot be written.
void renderCrackMap(const std::string& png_path, const StaticFields& fields, std::span<const std::uint16_t> damage,
                    int neighbours, double notch_length, double notch_y, const std::string& title);

// Nice axis: ticks at multiples of step = {1, 2, 5} x 10^k, [lo, hi] = the data range
// widened to whole steps. Degenerate input (empty/NaN/equal bounds) gives a sane range.
struct AxisTicks {
  double lo = 0, hi = 1, step = 0.2;
  std::vector<double> values;
};
AxisTicks niceAxis(double data_min, double data_max, int target_ticks = 6);

// Line plot with axes, ticks, tick labels, axis labels, title and a legend (series with
// a label). Non-finite points break the line; empty series, empty input and constant data
// still give a valid picture. Sizes below 160 x 120 are raised to that.
struct Series {
  std::vector<double> x, y;
  Rgb color;
  std::string label;
  bool markers = false;
  bool line = true;  // false: markers only (e.g. events on top of a curve)
};
void renderLinePlot(const std::string& png_path, const std::vector<Series>& series, const std::string& title,
                    const std::string& x_label, const std::string& y_label, int width = 900, int height = 600);

}  // namespace perigrain
