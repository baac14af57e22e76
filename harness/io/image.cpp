#include "harness/io/image.hpp"

#include <stb/stb_easy_font.h>
#include <stb/stb_image_write.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <stdexcept>

namespace perigrain {

Image::Image(int width, int height, Rgb fill) : width_(width), height_(height) {
  if (width <= 0 || height <= 0) throw std::invalid_argument("Image: non-positive size");
  pixels_.resize(static_cast<std::size_t>(width) * height * 3);
  for (std::size_t i = 0; i < pixels_.size(); i += 3) {
    pixels_[i] = fill.r;
    pixels_[i + 1] = fill.g;
    pixels_[i + 2] = fill.b;
  }
}

void Image::set(int x, int y, Rgb c) {
  if (x < 0 || y < 0 || x >= width_ || y >= height_) return;
  std::size_t i = (static_cast<std::size_t>(y) * width_ + x) * 3;
  pixels_[i] = c.r;
  pixels_[i + 1] = c.g;
  pixels_[i + 2] = c.b;
}

Rgb Image::get(int x, int y) const {
  std::size_t i = (static_cast<std::size_t>(y) * width_ + x) * 3;
  return {pixels_[i], pixels_[i + 1], pixels_[i + 2]};
}

void Image::fillRect(int x0, int y0, int x1, int y1, Rgb c) {
  for (int y = std::max(0, y0); y < std::min(height_, y1); ++y)
    for (int x = std::max(0, x0); x < std::min(width_, x1); ++x) set(x, y, c);
}

void Image::fillDisk(double cx, double cy, double radius, Rgb c) {
  int x0 = static_cast<int>(std::floor(cx - radius)), x1 = static_cast<int>(std::ceil(cx + radius));
  int y0 = static_cast<int>(std::floor(cy - radius)), y1 = static_cast<int>(std::ceil(cy + radius));
  for (int y = y0; y <= y1; ++y)
    for (int x = x0; x <= x1; ++x) {
      double ddx = x + 0.5 - cx, ddy = y + 0.5 - cy;
      if (ddx * ddx + ddy * ddy <= radius * radius) set(x, y, c);
    }
}

void Image::drawLine(double x0, double y0, double x1, double y1, Rgb c) {
  double len = std::max(std::abs(x1 - x0), std::abs(y1 - y0));
  int n = std::max(1, static_cast<int>(std::ceil(len)));
  for (int i = 0; i <= n; ++i) {
    double t = static_cast<double>(i) / n;
    set(static_cast<int>(std::floor(x0 + t * (x1 - x0))), static_cast<int>(std::floor(y0 + t * (y1 - y0))), c);
  }
}

void Image::drawText(int x, int y, const std::string& text, Rgb c, int scale) {
  // stb_easy_font emits quads (4 vertices of 16 bytes each: x, y, z floats + colour).
  static std::array<char, 99999> buffer;
  std::string copy = text;
  int quads = stb_easy_font_print(0, 0, copy.data(), nullptr, buffer.data(), static_cast<int>(buffer.size()));
  for (int q = 0; q < quads; ++q) {
    const float* v = reinterpret_cast<const float*>(buffer.data() + q * 64);
    float qx0 = v[0], qy0 = v[1], qx1 = v[8], qy1 = v[9];
    fillRect(x + static_cast<int>(qx0 * scale), y + static_cast<int>(qy0 * scale), x + static_cast<int>(qx1 * scale),
             y + static_cast<int>(qy1 * scale), c);
  }
}

void Image::writePng(const std::string& path) const {
  std::string tmp = path + ".tmp";
  if (!stbi_write_png(tmp.c_str(), width_, height_, 3, pixels_.data(), width_ * 3)) {
    std::remove(tmp.c_str());
    throw std::runtime_error("cannot write PNG " + path);
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    std::remove(tmp.c_str());
    throw std::runtime_error("cannot rename " + tmp + " to " + path);
  }
}

Rgb lerp(Rgb a, Rgb b, double t) {
  t = std::clamp(t, 0.0, 1.0);
  auto mix = [t](std::uint8_t p, std::uint8_t q) {
    return static_cast<std::uint8_t>(std::lround(p + t * (static_cast<double>(q) - p)));
  };
  return {mix(a.r, b.r), mix(a.g, b.g), mix(a.b, b.b)};
}

Rgb sequentialColor(double t) {
  // Five anchor points of matplotlib's "inferno" map (dark purple to yellow).
  static constexpr std::array<Rgb, 5> anchors{{{0, 0, 4}, {87, 16, 110}, {188, 55, 84}, {249, 142, 9}, {252, 255, 164}}};
  t = std::clamp(t, 0.0, 1.0) * (anchors.size() - 1);
  std::size_t i = std::min<std::size_t>(static_cast<std::size_t>(t), anchors.size() - 2);
  return lerp(anchors[i], anchors[i + 1], t - i);
}

}  // namespace perigrain
