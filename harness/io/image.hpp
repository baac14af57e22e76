// Minimal RGB raster used for every PNG PeriGrain writes (crack maps, packings).
// PNG encoding is stb_image_write (Debian libstb); text labels use stb_easy_font.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace perigrain {

struct Rgb {
  std::uint8_t r = 0, g = 0, b = 0;
};

class Image {
 public:
  Image(int width, int height, Rgb fill = {255, 255, 255});
  int width() const { return width_; }
  int height() const { return height_; }
  // (x, y) with y = 0 at the TOP row, as in every image format.
  void set(int x, int y, Rgb c);
  Rgb get(int x, int y) const;
  void fillRect(int x0, int y0, int x1, int y1, Rgb c);      // half-open [x0,x1)x[y0,y1)
  void fillDisk(double cx, double cy, double radius, Rgb c);  // pixel centres inside
  void drawLine(double x0, double y0, double x1, double y1, Rgb c);
  // Text with stb_easy_font (about 6 px per character at scale 1).
  void drawText(int x, int y, const std::string& text, Rgb c, int scale = 1);
  // Writes to path + ".tmp" then renames, so a reader never sees half a PNG.
  // Throws std::runtime_error on failure.
  void writePng(const std::string& path) const;

 private:
  int width_, height_;
  std::vector<std::uint8_t> pixels_;  // RGB, row-major, top row first
};

// Linear interpolation between two colours, t in [0,1] (clamped).
Rgb lerp(Rgb a, Rgb b, double t);
// A perceptual sequential colour scale (viridis-like), t in [0,1].
Rgb sequentialColor(double t);

}  // namespace perigrain
