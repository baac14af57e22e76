// The layouts, by name: the one list that the driver (`perigrain run --layout`,
// solver.layout), `perigrain scale`, the tests and the benchmarks draw from.
// A layout plugs in by being a BondLayout (kernel/bond_layout.hpp) with a kName,
// built as L(const LayoutInputs&), in layouts/, and by one entry in
// RegisteredLayouts below; an EvaluateOnceLayout also brings its own sweep.
#pragma once
#include <array>
#include <concepts>
#include <cstddef>
#include <span>
#include <string>
#include <string_view>
#include <type_traits>
#include <variant>

#include "kernel/bond_layout.hpp"
#include "layouts/csr_layout.hpp"
#include "layouts/grid_stencil_layout.hpp"
#include "layouts/horizon_mask_layout.hpp"

namespace perigrain {

template <class... Ls>
struct LayoutList {
  static_assert((BondLayout<Ls> && ...), "a registered layout is a BondLayout");
  static_assert((std::constructible_from<Ls, const LayoutInputs&> && ...), "every layout is built from LayoutInputs");

  static constexpr std::size_t kSize = sizeof...(Ls);
  using Variant = std::variant<Ls...>;
  static constexpr std::array<std::string_view, kSize> kNames{Ls::kName...};

  // fn(std::type_identity<L>{}) for every layout L, in registration order.
  template <class Fn>
  static void forEach(Fn&& fn) {
    (fn(std::type_identity<Ls>{}), ...);
  }
};

// The registered layouts, in the order their names are listed.
using RegisteredLayouts = LayoutList<GridStencilLayout, HorizonMaskLayout, CsrLayout>;

// Any registered layout, chosen at run time; everything under a std::visit of it is static.
using AnyLayout = RegisteredLayouts::Variant;

// The registered names, in registration order: "stencil", "mask", "csr".
inline constexpr std::span<const std::string_view> layoutNames() { return RegisteredLayouts::kNames; }
bool isLayoutName(std::string_view name);
std::string layoutNameList();  // "stencil, mask, csr"

namespace detail {
template <class... Ls>
constexpr auto joinedNames(std::type_identity<LayoutList<Ls...>>) {
  std::array<char, (Ls::kName.size() + ...) + sizeof...(Ls) - 1> out{};
  std::size_t at = 0;
  auto put = [&](std::string_view name) {
    if (at > 0) out[at++] = '|';
    for (char c : name) out[at++] = c;
  };
  (put(Ls::kName), ...);
  return out;
}
inline constexpr auto kLayoutChoiceChars = joinedNames(std::type_identity<RegisteredLayouts>{});
}  // namespace detail

// The names as one compile-time string, "stencil|mask|csr" (the scene key
// table's format for a fixed set of values).
inline constexpr std::string_view kLayoutChoices{detail::kLayoutChoiceChars.data(), detail::kLayoutChoiceChars.size()};

// The std::invalid_argument for a name that names no layout (it lists the names).
[[noreturn]] void throwUnknownLayout(std::string_view name);

namespace detail {
template <class Fn, class First, class... Rest>
decltype(auto) withLayoutOf(std::string_view name, Fn& fn, std::type_identity<LayoutList<First, Rest...>>) {
  if (name == First::kName) return fn(std::type_identity<First>{});
  if constexpr (sizeof...(Rest) > 0)
    return withLayoutOf(name, fn, std::type_identity<LayoutList<Rest...>>{});
  else
    throwUnknownLayout(name);
}
}  // namespace detail

// fn(std::type_identity<L>{}) for the registered layout L named `name` (every
// branch returns what fn returns); throws std::invalid_argument for an unknown name.
template <class Fn>
decltype(auto) withLayout(std::string_view name, Fn&& fn) {
  return detail::withLayoutOf(name, fn, std::type_identity<RegisteredLayouts>{});
}

// The layout named `name`, built from `in`.
inline AnyLayout makeLayout(std::string_view name, const LayoutInputs& in) {
  return withLayout(name, [&](auto tag) { return AnyLayout(std::in_place_type<typename decltype(tag)::type>, in); });
}

}  // namespace perigrain
