// The opt-in fast arithmetic of the force pass ("fast mode", KernelPrecision::Fast).
//
// Exact mode (the default) computes r = sqrt(y·y) and fm = k·s/r with double
// IEEE sqrt and divide, whose issue rate bounds the pass. Fast mode gets 1/r
// from a single-precision sqrt and divide (correctly rounded, ~2x the
// throughput of the double ones here, and gcc vectorises them in the same loop)
// refined by two Newton steps in double:
//   ir0 = 1.0f / sqrtf(float(r2))          (relative error ~ 2^-24)
//   ir  = ir + ir·(1/2 − (r2/2)·ir·ir)     twice (~2^-48, then rounding level)
//   r   = r2·ir,  s = (r − |xi|)/|xi|,  fm = k·s·ir   (bondResponse<Fast>, bond_physics.hpp)
// Every operation is correctly rounded IEEE arithmetic written in the source
// (explicit FMAs, -ffp-contract=off), so fast mode is deterministic: bitwise
// identical across layouts, threads, ranks and vector/scalar code paths, like
// exact mode, but NOT identical to exact mode. Its error against exact mode is
// measured in tests/test_fast_mode.cpp and docs/performance.md: s carries the
// relative error of r, amplified by |xi|/(r − |xi|) ~ 1/s, i.e. ~1e-16/s.
// (Not covered: r2 outside float's range, i.e. |y| < 1e-19 or > 1e19.)
#pragma once
#include <cmath>

namespace perigrain {

// 1/sqrt(r2): float estimate, two Newton steps in double with explicit FMAs.
[[gnu::always_inline]] inline double fastInvSqrt(double r2) {
  double ir = static_cast<double>(1.0f / std::sqrt(static_cast<float>(r2)));
  const double h = 0.5 * r2;
  ir = std::fma(ir, std::fma(-h * ir, ir, 0.5), ir);
  ir = std::fma(ir, std::fma(-h * ir, ir, 0.5), ir);
  return ir;
}

}  // namespace perigrain
