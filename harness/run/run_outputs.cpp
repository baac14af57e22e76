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

void writeBrokenBonds(const fs::path& dir, const BrokenBondMap& map) {
  std::string csv = "ix,iy,jx,jy,class\n";
  for (const BrokenBond& b : map.bonds) {
    const std::size_t i = static_cast<std::size_t>(b.iy) * map.nx + b.ix, j = static_cast<std::size_t>(b.jy) * map.nx + b.jx;
    const BondClass c = BondPhysics::classify(map.phase[i], map.grain[i], map.phase[j], map.grain[j]);
    csv += fmt::format("{},{},{},{},{}\n", b.ix, b.iy, b.jx, b.jy, bondClassName(c));
  }
  writeFileAtomic((dir / "broken_bonds.csv").string(), csv);
}

}  // namespace perigrain
