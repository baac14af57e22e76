// Intact/broken state of every bond, one bit per bond slot. The slot of a bond
// is chosen by the layout (where bonds live); the state itself is one
// layout-independent bit array, so every solver, the checkpoint and the
// equivalence tests handle bond state the same way whatever the layout.
#pragma once
#include <cstddef>
#include <cstdint>
#include <vector>

namespace perigrain {

class BondState {
 public:
  BondState() = default;
  explicit BondState(std::size_t slots) : slots_(slots), words_((slots + 63) / 64, 0) {}

  std::size_t slotCount() const { return slots_; }
  bool intact(std::size_t slot) const { return (words_[slot >> 6] >> (slot & 63)) & 1u; }
  void setIntact(std::size_t slot) { words_[slot >> 6] |= std::uint64_t{1} << (slot & 63); }
  void breakBond(std::size_t slot) { words_[slot >> 6] &= ~(std::uint64_t{1} << (slot & 63)); }
  const std::uint64_t* words() const { return words_.data(); }
  std::uint64_t* words() { return words_.data(); }
  std::size_t wordCount() const { return words_.size(); }

 private:
  std::size_t slots_ = 0;
  std::vector<std::uint64_t> words_;
};

}  // namespace perigrain
