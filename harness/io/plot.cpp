#include "harness/io/plot.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-function"
#include <stb/stb_easy_font.h>
#pragma GCC diagnostic pop

namespace perigrain {

namespace {

constexpr Rgb kBlack{0, 0, 0};
constexpr Rgb kWhite{255, 255, 255};
constexpr Rgb kGridLine{228, 228, 228};
constexpr Rgb kText{30, 30, 30};

int textWidth(const std::string& text, int scale = 1) {
  std::string copy = text;  // stb_easy_font takes a non-const char*
  return stb_easy_font_width(copy.data()) * scale;
}

void drawRectOutline(Image& img, int x0, int y0, int x1, int y1, Rgb c) {  // inclusive corners
  img.fillRect(x0, y0, x1 + 1, y0 + 1, c);
  img.fillRect(x0, y1, x1 + 1, y1 + 1, c);
  img.fillRect(x0, y0, x0 + 1, y1 + 1, c);
  img.fillRect(x1, y0, x1 + 1, y1 + 1, c);
}

// ---- crack map geometry ---------------------------------------------------------------

constexpr int kMapTarget = 800;  // longer side of the map, pixels
constexpr int kMapLeft = 12, kMapTop = 44, kMapBottom = 40, kBarArea = 96, kMinBarHeight = 160;

// Pixel p (0 <= p < pixels) of an axis of `nodes` nodes shows nodes [first, last).
// Upscaling (pixels > nodes): the node under the pixel centre. Downscaling: every node
// whose index falls in [p, p + 1) * nodes / pixels, so no node (and no crack) is skipped.
std::pair<int, int> nodesOfPixel(long long p, long long pixels, long long nodes) {
  if (pixels > nodes) {
    const int c = static_cast<int>(((2 * p + 1) * nodes) / (2 * pixels));
    return {c, c + 1};
  }
  return {static_cast<int>((p * nodes) / pixels), static_cast<int>(((p + 1) * nodes) / pixels)};
}

// Inverse of nodesOfPixel: the pixel that shows node i.
int pixelOfNodeIndex(long long i, long long pixels, long long nodes) {
  if (pixels > nodes) return static_cast<int>(((2 * i + 1) * pixels) / (2 * nodes));
  return static_cast<int>(((i + 1) * pixels + nodes - 1) / nodes) - 1;  // ceil((i+1) P/N) - 1
}

}  // namespace

std::pair<int, int> CrackMapFrame::nodeColumns(int px) const { return nodesOfPixel(px, map_width, nx); }

std::pair<int, int> CrackMapFrame::nodeRows(int py) const {
  auto [a, b] = nodesOfPixel(py, map_height, ny);  // counted from the top, i.e. flipped
  return {ny - b, ny - a};
}

std::pair<int, int> CrackMapFrame::pixelOfNode(int ix, int iy) const {
  return {map_x0 + pixelOfNodeIndex(ix, map_width, nx), map_y0 + pixelOfNodeIndex(ny - 1 - iy, map_height, ny)};
}

CrackMapFrame crackMapFrame(int nx, int ny) {
  if (nx <= 0 || ny <= 0) throw std::invalid_argument("crackMapFrame: grid must be at least 1 x 1");
  CrackMapFrame f;
  f.nx = nx;
  f.ny = ny;
  const double scale = static_cast<double>(kMapTarget) / std::max(nx, ny);
  // scale >= 1 whenever the grid fits, so each node gets >= 1 pixel.
  f.map_width = std::max(1, static_cast<int>(std::lround(nx * scale)));
  f.map_height = std::max(1, static_cast<int>(std::lround(ny * scale)));
  f.map_x0 = kMapLeft;
  f.map_y0 = kMapTop;
  // At least wide enough for the legend line, even for a tall thin grid.
  f.image_width = std::max(kMapLeft + f.map_width + kBarArea, 480);
  f.image_height = kMapTop + std::max(f.map_height, kMinBarHeight) + kMapBottom;
  return f;
}

Rgb damageColor(int n, int neighbours) {
  return sequentialColor(1.0 - std::min(1.0, static_cast<double>(n) / damageScaleTop(neighbours)));
}

void renderCrackMap(const std::string& png_path, const StaticFields& fields, std::span<const std::uint16_t> damage,
                    int neighbours, double notch_length, double notch_y, const std::string& title) {
  const CrackMapFrame f = crackMapFrame(fields.nx, fields.ny);
  const std::size_t n = static_cast<std::size_t>(fields.nx) * static_cast<std::size_t>(fields.ny);
  if (fields.phase.size() != n || damage.size() != n)
    throw std::invalid_argument(fmt::format("renderCrackMap: phase ({}) and damage ({}) must hold nx*ny = {} values",
                                            fields.phase.size(), damage.size(), n));
  if (notch_length > 0 && !(fields.dx > 0)) throw std::invalid_argument("renderCrackMap: a notch needs dx > 0");

  Image img(f.image_width, f.image_height, kWhite);
  for (int py = 0; py < f.map_height; ++py) {
    const auto [iy0, iy1] = f.nodeRows(py);
    for (int px = 0; px < f.map_width; ++px) {
      const auto [ix0, ix1] = f.nodeColumns(px);
      int worst = 0;
      for (int iy = iy0; iy < iy1; ++iy)
        for (int ix = ix0; ix < ix1; ++ix)
          worst = std::max<int>(worst, damage[static_cast<std::size_t>(iy) * fields.nx + ix]);
      Rgb c;
      if (worst > 0) {
        c = damageColor(worst, neighbours);
      } else {
        // Undamaged: the phase of the block's central node (nearest-neighbour sampling).
        const std::size_t centre = static_cast<std::size_t>((iy0 + iy1 - 1) / 2) * fields.nx + (ix0 + ix1 - 1) / 2;
        const std::uint8_t phase = fields.phase[centre];
        c = phase == kPhaseMatrix ? kMatrixTone : phase == kPhaseGrain ? kGrainTone : kVoidTone;
      }
      img.set(f.map_x0 + px, f.map_y0 + py, c);
    }
  }

  // The notch: 3 px thick, clipped to the map, drawn over the nodes it cuts.
  if (notch_length > 0) {
    const double width = fields.nx * fields.dx, height = fields.ny * fields.dx;
    const int x1 = f.map_x0 + static_cast<int>(std::lround(std::min(notch_length / width, 1.0) * f.map_width));
    const int yc = f.map_y0 + static_cast<int>(std::floor((1.0 - notch_y / height) * f.map_height));
    const int y0 = std::max(f.map_y0, yc - 1), y1 = std::min(f.map_y0 + f.map_height, yc + 2);
    img.fillRect(f.map_x0, y0, x1, y1, kNotchTone);
  }

  // Colour bar for n in [0, top], top = damageScaleTop (y up as in the map).
  const int bar_x0 = f.map_x0 + f.map_width + 16, bar_x1 = bar_x0 + 18;
  const int bar_y0 = f.map_y0, bar_h = std::max(f.map_height, kMinBarHeight), bar_y1 = bar_y0 + bar_h;
  const int top = damageScaleTop(neighbours);
  for (int y = bar_y0; y < bar_y1; ++y) {
    const double t = bar_h > 1 ? 1.0 - static_cast<double>(y - bar_y0) / (bar_h - 1) : 1.0;
    img.fillRect(bar_x0, y, bar_x1, y + 1, damageColor(static_cast<int>(std::lround(t * top)), neighbours));
  }
  drawRectOutline(img, bar_x0 - 1, bar_y0 - 1, bar_x1, bar_y1, kBlack);
  for (int k = 0; k <= 2; ++k) {
    const int value = k == 0 ? 0 : k == 1 ? top / 2 : top;
    const int y = bar_y1 - 1 - static_cast<int>(std::lround(static_cast<double>(value) / top * (bar_h - 1)));
    img.fillRect(bar_x1 + 1, y, bar_x1 + 5, y + 1, kBlack);
    img.drawText(bar_x1 + 8, y - 3, k == 2 ? fmt::format(">={}", value) : fmt::format("{}", value), kText);
  }
  img.drawText(bar_x0 - 4, bar_y0 - 14, "n(x)", kText);

  // Legend below the map: the two phase tones and the notch.
  int lx = f.map_x0;
  const int ly = f.map_y0 + bar_h + 14;
  auto swatch = [&](Rgb c, const std::string& label, bool line) {
    if (line)
      img.fillRect(lx, ly + 3, lx + 16, ly + 6, c);
    else {
      img.fillRect(lx, ly, lx + 12, ly + 10, c);
      drawRectOutline(img, lx, ly, lx + 11, ly + 9, {120, 120, 120});
    }
    img.drawText(lx + 20, ly + 1, label, kText);
    lx += 20 + textWidth(label) + 18;
  };
  swatch(kMatrixTone, "matrix", false);
  swatch(kGrainTone, "grain", false);
  if (notch_length > 0) swatch(kNotchTone, "notch", true);
  img.drawText(lx, ly + 1, fmt::format("{} x {} nodes, damage = broken bonds per node", fields.nx, fields.ny), kText);

  img.drawText(kMapLeft, 12, title, kText, 2);
  img.writePng(png_path);
}

// ---- line plots -----------------------------------------------------------------------

AxisTicks niceAxis(double data_min, double data_max, int target_ticks) {
  // Far-out values would overflow max - min; nothing plotted on 800 px needs them.
  constexpr double kHuge = 1e300;
  if (!std::isfinite(data_min) && !std::isfinite(data_max)) data_min = 0, data_max = 1;
  if (!std::isfinite(data_min)) data_min = data_max;
  if (!std::isfinite(data_max)) data_max = data_min;
  data_min = std::clamp(data_min, -kHuge, kHuge);
  data_max = std::clamp(data_max, -kHuge, kHuge);
  if (data_min > data_max) std::swap(data_min, data_max);
  const double magnitude = std::max(std::abs(data_min), std::abs(data_max));
  if (data_max - data_min <= 1e-12 * magnitude || data_max - data_min < std::numeric_limits<double>::min()) {
    // Constant data: centre it in a range of +-10% of its value (or +-1 around zero).
    const double pad = magnitude > 0 ? 0.1 * magnitude : 1.0;
    data_min -= pad;
    data_max += pad;
  }
  target_ticks = std::clamp(target_ticks, 2, 50);
  const double raw = (data_max - data_min) / target_ticks;
  const double decade = std::pow(10.0, std::floor(std::log10(raw)));
  const double mantissa = raw / decade;
  const double nice = mantissa <= 1.0 ? 1.0 : mantissa <= 2.0 ? 2.0 : mantissa <= 5.0 ? 5.0 : 10.0;
  AxisTicks axis;
  axis.step = nice * decade;
  const double k0 = std::floor(data_min / axis.step), k1 = std::ceil(data_max / axis.step);
  axis.lo = k0 * axis.step;
  axis.hi = k1 * axis.step;
  // Integer multiples (not repeated additions) so that 0 is exactly 0, never -1e-17.
  for (double k = k0; k <= k1 && axis.values.size() < 200; k += 1.0) axis.values.push_back(k * axis.step);
  return axis;
}

namespace {

std::string formatTick(double v, const AxisTicks& axis) {
  if (v == 0.0) return "0";
  const double big = std::max(std::abs(axis.lo), std::abs(axis.hi));
  const int step_exp = static_cast<int>(std::floor(std::log10(axis.step) + 1e-9));
  if (big >= 1e5 || big < 1e-3) {
    const int v_exp = static_cast<int>(std::floor(std::log10(std::abs(v)) + 1e-9));
    return fmt::format("{:.{}g}", v, std::max(1, v_exp - step_exp + 1));
  }
  return fmt::format("{:.{}f}", v, std::max(0, -step_exp));
}

}  // namespace

namespace {

// The axes of a line plot and the pixel box they map into.
struct PlotFrame {
  AxisTicks xa, ya;
  std::vector<std::string> y_labels;
  int pw = 0, ph = 0, x0 = 0, y0 = 0, x1 = 0, y1 = 0;  // x0..x1, y0..y1: the inclusive plot box

  // Data inside the axis range maps into the box; the clamp only matters for values niceAxis
  // clipped (|v| > 1e300), and keeps drawLine's per-pixel loop from running to infinity.
  double px(double v) const { return std::clamp(x0 + (v - xa.lo) / (xa.hi - xa.lo) * (pw - 1), x0 - 4.0, x1 + 4.0); }
  double py(double v) const { return std::clamp(y1 - (v - ya.lo) / (ya.hi - ya.lo) * (ph - 1), y0 - 4.0, y1 + 4.0); }
};

// Axes over the finite points of every series (0..1 when there are none); the
// left margin fits the y tick labels.
PlotFrame plotFrame(const std::vector<Series>& series, int width, int height) {
  double x_min = std::numeric_limits<double>::infinity(), x_max = -x_min, y_min = x_min, y_max = -x_min;
  for (const Series& s : series) {
    const std::size_t n = std::min(s.x.size(), s.y.size());
    for (std::size_t i = 0; i < n; ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
      x_min = std::min(x_min, s.x[i]);
      x_max = std::max(x_max, s.x[i]);
      y_min = std::min(y_min, s.y[i]);
      y_max = std::max(y_max, s.y[i]);
    }
  }
  const bool any_point = std::isfinite(x_min);
  PlotFrame f;
  f.xa = any_point ? niceAxis(x_min, x_max, std::max(2, width / 110)) : niceAxis(0, 1);
  f.ya = any_point ? niceAxis(y_min, y_max, std::max(2, height / 80)) : niceAxis(0, 1);
  int y_label_w = 0;
  for (double v : f.ya.values) {
    f.y_labels.push_back(formatTick(v, f.ya));
    y_label_w = std::max(y_label_w, textWidth(f.y_labels.back()));
  }
  const int left = std::min(width / 2, 14 + y_label_w + 10), right = 24, top = 52, bottom = 48;
  f.pw = std::max(2, width - left - right);
  f.ph = std::max(2, height - top - bottom);
  f.x0 = left;
  f.y0 = top;
  f.x1 = left + f.pw - 1;
  f.y1 = top + f.ph - 1;
  return f;
}

// Grid lines, ticks and tick labels.
void drawGrid(Image& img, const PlotFrame& f) {
  for (std::size_t i = 0; i < f.xa.values.size(); ++i) {
    const int x = static_cast<int>(std::lround(f.px(f.xa.values[i])));
    img.fillRect(x, f.y0, x + 1, f.y1 + 1, kGridLine);
    img.fillRect(x, f.y1 + 1, x + 1, f.y1 + 6, kBlack);
    const std::string label = formatTick(f.xa.values[i], f.xa);
    img.drawText(x - textWidth(label) / 2, f.y1 + 9, label, kText);
  }
  for (std::size_t i = 0; i < f.ya.values.size(); ++i) {
    const int y = static_cast<int>(std::lround(f.py(f.ya.values[i])));
    img.fillRect(f.x0, y, f.x1 + 1, y + 1, kGridLine);
    img.fillRect(f.x0 - 5, y, f.x0, y + 1, kBlack);
    img.drawText(f.x0 - 8 - textWidth(f.y_labels[i]), y - 3, f.y_labels[i], kText);
  }
}

void drawSeries(Image& img, const PlotFrame& f, const Series& s) {
  const std::size_t n = std::min(s.x.size(), s.y.size());
  auto finite = [&](std::size_t i) { return i < n && std::isfinite(s.x[i]) && std::isfinite(s.y[i]); };
  for (std::size_t i = 0; i < n; ++i) {
    if (!finite(i)) continue;
    const double ax = f.px(s.x[i]), ay = f.py(s.y[i]);
    if (s.line && finite(i + 1)) {
      // 2 px wide: the line itself and a copy one pixel right and down.
      const double bx = f.px(s.x[i + 1]), by = f.py(s.y[i + 1]);
      img.drawLine(ax, ay, bx, by, s.color);
      img.drawLine(ax + 1, ay, bx + 1, by, s.color);
      img.drawLine(ax, ay + 1, bx, by + 1, s.color);
    }
    const bool isolated = !(i > 0 && finite(i - 1)) && !finite(i + 1);
    if (s.markers)
      img.fillDisk(ax + 0.5, ay + 0.5, 3.5, s.color);
    else if (isolated)  // a lone point would otherwise be invisible
      img.fillDisk(ax + 0.5, ay + 0.5, 2.0, s.color);
  }
}

// Legend, top-right inside the box, for series that have a label.
void drawLegend(Image& img, const PlotFrame& f, const std::vector<Series>& series) {
  int entries = 0, legend_w = 0;
  for (const Series& s : series)
    if (!s.label.empty()) ++entries, legend_w = std::max(legend_w, textWidth(s.label));
  if (entries == 0) return;
  const int w = legend_w + 44, h = entries * 14 + 8;
  const int lx = std::max(f.x0 + 2, f.x1 - 8 - w), ly = f.y0 + 8;
  img.fillRect(lx, ly, lx + w, ly + h, kWhite);
  drawRectOutline(img, lx, ly, lx + w - 1, ly + h - 1, {150, 150, 150});
  int row = 0;
  for (const Series& s : series) {
    if (s.label.empty()) continue;
    const int y = ly + 4 + row * 14;
    img.fillRect(lx + 6, y + 4, lx + 30, y + 6, s.color);
    if (s.markers) img.fillDisk(lx + 18, y + 5, 3.5, s.color);
    img.drawText(lx + 36, y + 1, s.label, kText);
    ++row;
  }
}

}  // namespace

void renderLinePlot(const std::string& png_path, const std::vector<Series>& series, const std::string& title,
                    const std::string& x_label, const std::string& y_label, int width, int height) {
  width = std::max(width, 160);
  height = std::max(height, 120);
  const PlotFrame f = plotFrame(series, width, height);
  Image img(width, height, kWhite);
  // Grid lines and ticks first, data on top, box last.
  drawGrid(img, f);
  for (const Series& s : series) drawSeries(img, f, s);
  drawRectOutline(img, f.x0, f.y0, f.x1, f.y1, kBlack);
  drawLegend(img, f, series);
  img.drawText(std::max(2, (width - textWidth(title, 2)) / 2), 10, title, kText, 2);
  img.drawText(f.x0, f.y0 - 14, y_label, kText);  // stb_easy_font cannot rotate: y label above the axis
  img.drawText(f.x0 + (f.pw - textWidth(x_label)) / 2, f.y1 + 26, x_label, kText);
  img.writePng(png_path);
}

}  // namespace perigrain
