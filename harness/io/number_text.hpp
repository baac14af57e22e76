// How numbers are written into text outputs (CSV, JSON-adjacent tables).
#pragma once
#include <fmt/format.h>

#include <string>

namespace perigrain {

// 17 significant digits: reads back as the same double.
inline std::string g17(double v) { return fmt::format("{:.17g}", v); }

}  // namespace perigrain
