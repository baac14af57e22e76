// Exact (order-independent) summation of doubles, for every global quantity
// (energies, reaction forces) that must be identical whatever the layout, the
// thread count or the rank count. A fixed-point superaccumulator covering the
// whole double range, subnormals included: 69 signed digits of base 2^32 held
// in int64, so each digit absorbs 2^31 additions before a carry pass. Adding a
// value is exact; merging two accumulators (threads, MPI ranks: sum the digit
// arrays) is exact; value() rounds the exact sum the same way every time.
#pragma once
#include <array>
#include <bit>
#include <cmath>
#include <cstdint>

namespace perigrain {

class ExactSum {
 public:
  // add() places the 53-bit integer m of x = m·2^(e-53) at bit p = e - 53 + kBias
  // over digits p/32 .. p/32 + 2. Subnormals go down to e = -1073 (2^-1074 = 2^52·2^-1126),
  // so p >= kBias - 1126 >= 0; |x| < 2^1024 gives e <= 1024, top digit
  // (1024 - 53 + kBias)/32 + 2 = 68 = kDigits - 1. (kBias was 1080 with 67 digits: an
  // addend below ~2^-1027, e.g. a kinetic energy term of a nearly still node, wrote
  // digits_[-1] or below; found by UBSan.) 1144 = 1080 + 2·32 keeps every digit
  // boundary at the same power of two, so value() rounds every sum that was valid
  // before to the same bits.
  static constexpr int kDigits = 69;
  static constexpr int kBias = 1144;  // bit position of 2^0

  void add(double x) {
    // x = ±M·2^(E - 1075) with M the 53-bit significand (E = 1 for subnormals), read
    // from the bits; frexp/ldexp would cost several times the rest of add().
    const auto bits = std::bit_cast<std::uint64_t>(x);
    const int biased = static_cast<int>((bits >> 52) & 0x7ff);
    const std::uint64_t frac = bits & ((std::uint64_t{1} << 52) - 1);
    if (biased == 0 && frac == 0) return;  // ±0
    const std::uint64_t significand = biased == 0 ? frac : frac | (std::uint64_t{1} << 52);
    const auto m = (bits >> 63) ? -static_cast<std::int64_t>(significand) : static_cast<std::int64_t>(significand);
    const int p = (biased == 0 ? 1 : biased) - 1075 + kBias;  // x = m·2^(p - kBias)
    const int d = p >> 5, sh = p & 31;
    __int128 v = static_cast<__int128>(m) << sh;
    for (int c = 0; c < 3; ++c) {
      const auto lo = static_cast<std::int64_t>(static_cast<std::uint32_t>(v));
      digits_[d + c] += (c < 2) ? lo : static_cast<std::int64_t>(v);
      v = (v - lo) >> 32;
    }
    if (++pending_ >= (1 << 30)) normalize();
  }

  void merge(const ExactSum& o) {
    for (int i = 0; i < kDigits; ++i) digits_[i] += o.digits_[i];
    pending_ += o.pending_;
    normalize();
  }

  // Carry pass: digits 0..n-2 in [0, 2^32), the top one signed. The normalised
  // representation of a value is unique, so value() depends only on the sum.
  void normalize() {
    for (int i = 0; i + 1 < kDigits; ++i) {
      const std::int64_t c = digits_[i] >> 32;  // floor division
      digits_[i] -= c * (std::int64_t{1} << 32);
      digits_[i + 1] += c;
    }
    pending_ = 0;
  }

  double value() const {
    ExactSum t = *this;
    t.normalize();
    bool negative = t.digits_[kDigits - 1] < 0;
    if (negative) t.negate();
    int h = kDigits - 1;
    while (h >= 0 && t.digits_[h] == 0) --h;
    if (h < 0) return 0.0;
    // The top three digits hold >= 65 significant bits: sum them smallest first.
    double r = 0.0;
    for (int i = std::max(0, h - 2); i <= h; ++i)
      r += std::ldexp(static_cast<double>(t.digits_[i]), 32 * i - kBias);
    return negative ? -r : r;
  }

  const std::array<std::int64_t, kDigits>& digits() const { return digits_; }
  std::array<std::int64_t, kDigits>& digits() { return digits_; }

 private:
  void negate() {
    for (auto& d : digits_) d = -d;
    normalize();
  }
  std::array<std::int64_t, kDigits> digits_{};
  std::int64_t pending_ = 0;
};

}  // namespace perigrain
