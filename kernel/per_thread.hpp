// Scratch that an object owns for the threads of its passes: one T per thread,
// kept between passes (its buffers grow once, then are reused), handed out for
// a given thread count before the threads start. Scratch is not state: a copy
// starts empty, and nothing a pass computes depends on what a previous pass left.
#pragma once
#include <cstddef>
#include <span>
#include <vector>

namespace perigrain {

template <class T>
class PerThread {
 public:
  PerThread() = default;
  PerThread(const PerThread&) {}
  PerThread& operator=(const PerThread&) { return *this; }
  PerThread(PerThread&&) noexcept = default;
  PerThread& operator=(PerThread&&) noexcept = default;

  // One T per thread t < threads (to be called by one thread, before the others use them).
  std::span<T> forThreads(int threads) {
    const std::size_t n = threads > 0 ? static_cast<std::size_t>(threads) : 1;
    if (items_.size() < n) items_.resize(n);
    return {items_.data(), n};
  }

 private:
  std::vector<T> items_;
};

}  // namespace perigrain
