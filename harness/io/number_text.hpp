// How numbers are written into text outputs (CSV, JSON-adjacent tables).
#pragma once
#include <fmt/format.h>

#include <string>

namespace perigrain {

// 17 significant digits: reads back as the same double.
inline std::string g17(double v) { return fmt::format("{:.17g}", v); }

// The shortest decimal that reads back as the same double (0.3, not 0.29999999999999999):
// for text a person reads and edits, such as command lines and scripts.
inline std::string shortestText(double v) { return fmt::format("{}", v); }

}  // namespace perigrain
