#include "harness/run/run_outputs.hpp"

namespace perigrain {

namespace fs = std::filesystem;

std::vector<std::uint16_t> initialBondCounts(const Sample& whole) {
  const Subdomain& sd = whole.sd;
  std::vector<std::uint16_t> out;
  out.reserve(sd.ownedCount());
  for (int ly = 0; ly < sd.ny; ++ly)
    for (int lx = 0; lx < sd.nx; ++lx) {
      const std::size_t i = sd.index(lx, ly);
      int n = 0;
      for (int k = 0; k < whole.horizon.size(); ++k) n += bondExists(sd, whole.horizon, whole.nodes, whole.notch, i, k);
      out.push_back(static_cast<std::uint16_t>(n));
    }
  return out;
}

std::string takeSnapshotSource(const fs::path& dir, int count, int nx, int ny, DomainComm& comm) {
  const fs::path target = dir / "fields.h5.restart";
  std::int64_t found = 0;
  if (comm.rank() == 0 && count > 0) {
    for (const char* name : {"fields.h5.restart", FieldsWriter::kPartialName, FieldsWriter::kH5Name}) {
      FieldsSnapshot probe;
      const fs::path p = dir / name;
      if (!fs::exists(p) || !readFieldsSnapshot(p.string(), count - 1, nx, ny, probe)) continue;
      if (p != target) fs::rename(p, target);
      found = 1;
      break;
    }
  }
  found = comm.maxInt64(found);
  return found ? target.string() : std::string();
}

}  // namespace perigrain
