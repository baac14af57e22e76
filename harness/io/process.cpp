#include "harness/io/process.hpp"

#include <stdexcept>
#include <system_error>

namespace perigrain {

namespace fs = std::filesystem;

std::string selfExe() {
  std::error_code ec;
  const fs::path p = fs::read_symlink("/proc/self/exe", ec);
  if (ec) throw std::runtime_error("cannot resolve /proc/self/exe: " + ec.message());
  return p.string();
}

fs::path installedScript(const std::string& relative) {
  const fs::path bin = fs::path(selfExe()).parent_path();
  std::error_code ec;
  for (const fs::path& share : {bin.parent_path() / "share" / "perigrain", bin / "share" / "perigrain"})
    if (fs::is_regular_file(share / relative, ec)) return share / relative;
  return {};
}

std::string shellQuote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

}  // namespace perigrain
