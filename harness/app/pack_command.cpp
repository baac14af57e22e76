#include "harness/app/pack_command.hpp"

#include <chrono>
#include <cstdint>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <memory>
#include <string>

#include "harness/io/process.hpp"
#include "harness/run/run_memory.hpp"
#include "harness/sample/packing.hpp"
#include "harness/scene/scene.hpp"

namespace perigrain {

namespace {

struct PackArgs {
  int grains = 0;
  std::uint64_t seed = 1;
  std::string out;
  double dispersion = 0.15;
  double aspect = 1.0;
  double phi0 = 0.82;
  std::string png;
  bool quiet = false;
};

std::string num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

[[noreturn]] void badValue(const std::string& what) {
  std::fprintf(stderr, "perigrain pack: %s\n", what.c_str());
  throw CLI::RuntimeError(2);
}

void runPack(const PackArgs& a) {
  // Range checks here rather than with CLI::Range, whose ValidationError exits
  // with CLI11's code (105): bad values must exit with 2.
  // ~200 bytes per disk (positions, radii, velocities, forces, cell lists) and
  // FIRE steps that grow with N: ten million disks is ~2 GB and hours here.
  constexpr int kMaxGrains = 10'000'000;
  if (a.grains < 1 || a.grains > kMaxGrains)
    badValue("--grains must be >= 1 and <= " + std::to_string(kMaxGrains) + " (got " + std::to_string(a.grains) +
             "; a packing needs about 200 bytes per disk)");
  if (!(a.dispersion >= 0 && a.dispersion < 0.5))
    badValue("--dispersion must be in [0, 0.5) (got " + num(a.dispersion) + ")");
  if (!(a.aspect > 0)) badValue("--aspect must be > 0 (got " + num(a.aspect) + ")");
  if (!(a.phi0 >= 0.5 && a.phi0 <= 0.88)) badValue("--phi0 must be in [0.5, 0.88] (got " + num(a.phi0) + ")");
  try {
    refuseIfPackMemoryExceeds(a.grains, availableMemoryBytes());
  } catch (const SceneError& e) {
    badValue(e.detail);
  }

  PackingOptions opt;
  opt.grains = a.grains;
  opt.seed = a.seed;
  opt.dispersion = a.dispersion;
  opt.aspect = a.aspect;
  opt.target_phi0 = a.phi0;
  try {
    const auto t0 = std::chrono::steady_clock::now();
    const Packing p = generatePacking(opt);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    writePacking(p, a.out);
    // The picture with matplotlib (PNG and an SVG beside it); without it one line says
    // how to draw it later from the packing file.
    if (!a.png.empty()) {
      const std::string svg = std::filesystem::path(a.png).replace_extension(".svg").string();
      drawFigures("perigrain pack", "pack/packing_figure.py", {a.out, a.png}, a.png + " and " + svg);
    }
    if (!a.quiet)
      std::printf("pack: N=%zu box=%.4fx%.4f phi0=%.4f max_overlap=%.3g%% hexatic=%.3f seconds=%.3f -> %s\n",
                  p.disks.size(), p.box_width, p.box_height, p.phi0, 100 * p.max_overlap, p.hexatic, seconds,
                  a.out.c_str());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "perigrain pack: %s\n", e.what());
    throw CLI::RuntimeError(1);
  }
}

}  // namespace

void addPackCommand(CLI::App& app) {
  auto args = std::make_shared<PackArgs>();
  CLI::App* sub = app.add_subcommand(
      "pack", "Generate a dense random packing of polydisperse disks in a walled box (soft disks + FIRE)");
  sub->add_option("--grains", args->grains, "Number of disks (>= 1)")->required();
  sub->add_option("--seed", args->seed, "Random seed")->capture_default_str();
  sub->add_option("--out", args->out, "Output CSV file")->required();
  sub->add_option("--dispersion", args->dispersion, "Radii uniform in [1-D, 1+D] x mean radius, D in [0, 0.5)")
      ->capture_default_str();
  sub->add_option("--aspect", args->aspect, "Box aspect ratio W/H (> 0)")->capture_default_str();
  sub->add_option("--phi0", args->phi0, "Target solid fraction in [0.5, 0.88]")->capture_default_str();
  sub->add_option("--png", args->png,
                  "Also draw the packing with matplotlib to this PNG and an SVG beside it (share/perigrain/pack/"
                  "packing_figure.py; without matplotlib stderr gives the command that draws them later)");
  sub->add_flag("--quiet", args->quiet, "Do not print the summary line");
  sub->callback([args]() { runPack(*args); });
}

}  // namespace perigrain
