#include "layouts/layout_registry.hpp"

#include <algorithm>
#include <stdexcept>

namespace perigrain {

bool isLayoutName(std::string_view name) {
  const auto names = layoutNames();
  return std::find(names.begin(), names.end(), name) != names.end();
}

std::string layoutNameList() {
  std::string list;
  for (std::string_view n : layoutNames()) list += (list.empty() ? "" : ", ") + std::string(n);
  return list;
}

void throwUnknownLayout(std::string_view name) {
  throw std::invalid_argument("unknown layout '" + std::string(name) + "'; allowed: " + layoutNameList());
}

}  // namespace perigrain
