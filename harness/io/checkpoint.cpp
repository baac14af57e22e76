#include "harness/io/checkpoint.hpp"

#include "harness/io/atomic_file.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <array>
#include <bit>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <utility>
#include <vector>

namespace perigrain {

namespace fs = std::filesystem;

namespace {

constexpr char kMagic[8] = {'P', 'G', 'C', 'K', 'P', 'T', '\r', '\n'};
constexpr std::size_t kHeaderSize = 48;
constexpr std::size_t kMaxKey = 256;
constexpr int kMaxDim = 1 << 24;  // nodes per side; sizes are checked against the file anyway

std::uint64_t fnv1a(std::string_view bytes) {
  std::uint64_t h = 0xcbf29ce484222325ULL;
  for (unsigned char c : bytes) h = (h ^ c) * 0x100000001b3ULL;
  return h;
}

class Writer {
 public:
  void u8(std::uint8_t v) { s_.push_back(static_cast<char>(v)); }
  void u16(std::uint16_t v) { le(v, 2); }
  void u32(std::uint32_t v) { le(v, 4); }
  void u64(std::uint64_t v) { le(v, 8); }
  void i32(std::int32_t v) { le(static_cast<std::uint32_t>(v), 4); }
  void f64(double v) { le(std::bit_cast<std::uint64_t>(v), 8); }
  void bytes(std::string_view b) { s_.append(b); }
  void reserve(std::size_t n) { s_.reserve(n); }
  std::string& str() { return s_; }

 private:
  void le(std::uint64_t v, int n) {
    for (int i = 0; i < n; ++i) s_.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
  }
  std::string s_;
};

// Bounds-checked little-endian reader over the bytes between the header and the checksum.
class Reader {
 public:
  Reader(std::string_view b, std::size_t pos, std::size_t end, const std::string& name)
      : b_(b), pos_(pos), end_(end), name_(name) {}
  std::uint64_t le(int n, const char* what) {
    need(static_cast<std::size_t>(n), what);
    std::uint64_t v = 0;
    for (int i = 0; i < n; ++i) v |= static_cast<std::uint64_t>(static_cast<unsigned char>(b_[pos_ + i])) << (8 * i);
    pos_ += static_cast<std::size_t>(n);
    return v;
  }
  std::uint8_t u8(const char* what) { return static_cast<std::uint8_t>(le(1, what)); }
  std::uint16_t u16(const char* what) { return static_cast<std::uint16_t>(le(2, what)); }
  std::uint32_t u32(const char* what) { return static_cast<std::uint32_t>(le(4, what)); }
  std::uint64_t u64(const char* what) { return le(8, what); }
  double f64(const char* what) { return std::bit_cast<double>(le(8, what)); }
  std::string_view bytes(std::size_t n, const char* what) {
    need(n, what);
    std::string_view v = b_.substr(pos_, n);
    pos_ += n;
    return v;
  }
  // Refuse an array before allocating it if it cannot fit in what is left.
  void need(std::size_t n, const char* what) const {
    if (n > end_ - pos_)
      throw CheckpointError(name_, CheckpointProblem::kMalformed,
                            std::string(what) + " runs past the end of the payload (needs " + std::to_string(n) +
                                " bytes at offset " + std::to_string(pos_) + ", " + std::to_string(end_ - pos_) +
                                " left)");
  }
  std::size_t pos() const { return pos_; }
  std::size_t left() const { return end_ - pos_; }

 private:
  std::string_view b_;
  std::size_t pos_, end_;
  const std::string& name_;
};

std::uint64_t readLe(std::string_view b, std::size_t at, int n) {
  std::uint64_t v = 0;
  for (int i = 0; i < n; ++i) v |= static_cast<std::uint64_t>(static_cast<unsigned char>(b[at + i])) << (8 * i);
  return v;
}

bool validKey(std::string_view k) {
  if (k.empty() || k.size() > kMaxKey) return false;
  for (unsigned char c : k)
    if (c < 0x21 || c > 0x7e) return false;
  return true;
}

// The file helpers of harness/io/atomic_file.hpp. A failed write is an output
// failure (FileError: no space, I/O error), not a bad checkpoint; the previous
// checkpoints are untouched by it. Reads report as CheckpointError.
void writeAll(const std::string& path, const std::string& bytes) { writeFileDurably(path, bytes); }

void renameOver(const std::string& from, const std::string& to) {
  try {
    renameDurably(from, to);
  } catch (const FileError&) {
    ::unlink(from.c_str());
    throw;
  }
}

std::string readAll(const std::string& path) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec))
    throw CheckpointError(path, CheckpointProblem::kIo,
                          fs::exists(path, ec) ? "not a regular file" : "does not exist");
  try {
    return readFileBytes(path);
  } catch (const FileError& e) {
    throw CheckpointError(path, CheckpointProblem::kIo, e.what());
  }
}

}  // namespace

std::string_view checkpointProblemName(CheckpointProblem p) {
  switch (p) {
    case CheckpointProblem::kIo: return "cannot read";
    case CheckpointProblem::kTruncated: return "truncated";
    case CheckpointProblem::kTrailingData: return "trailing data";
    case CheckpointProblem::kNotCheckpoint: return "not a PeriGrain checkpoint";
    case CheckpointProblem::kVersion: return "incompatible version";
    case CheckpointProblem::kChecksum: return "checksum mismatch";
    case CheckpointProblem::kMalformed: return "malformed";
    case CheckpointProblem::kOtherScene: return "other scene";
    case CheckpointProblem::kOtherGrid: return "other grid";
    case CheckpointProblem::kLayout: return "bond state does not fit the layout";
  }
  return "?";
}

CheckpointError::CheckpointError(std::string path, CheckpointProblem problem, const std::string& detail)
    : std::runtime_error(path + ": checkpoint " + std::string(checkpointProblemName(problem)) + ": " + detail),
      path_(std::move(path)),
      problem_(problem) {}

bool sameBits(const CheckpointData& a, const CheckpointData& b) { return serializeCheckpoint(a) == serializeCheckpoint(b); }

std::uint64_t sceneHash(std::string_view resolved_scene_text) { return fnv1a(resolved_scene_text); }

std::string serializeCheckpoint(const CheckpointData& d) {
  if (d.nx <= 0 || d.ny <= 0 || d.nx > kMaxDim || d.ny > kMaxDim || d.forward_count <= 0 || d.forward_count > 4096)
    throw std::invalid_argument("checkpoint: bad grid " + std::to_string(d.nx) + " x " + std::to_string(d.ny) +
                                ", F = " + std::to_string(d.forward_count));
  const std::size_t n = d.nodeCount();
  for (const auto* v : {&d.ux, &d.uy, &d.vx, &d.vy, &d.fx, &d.fy})
    if (v->size() != n) throw std::invalid_argument("checkpoint: a node field does not hold nx*ny values");
  if (d.damage.size() != n) throw std::invalid_argument("checkpoint: damage does not hold nx*ny values");
  if (d.bond_bits.size() != bondWordCount(n, d.forward_count))
    throw std::invalid_argument("checkpoint: bond bits do not hold nx*ny*F bits");
  // The file's exact size up front: a checkpoint is the largest buffer of a run
  // (docs/reliability.md, "Memory"), and growing it by doubling would hold up to
  // twice its size at once.
  std::size_t size = sizeof kMagic + 4 + 4 + 8 + 8 + 4 * 4 + n * (6 * 8 + 2) + d.bond_bits.size() * 8 + 4 + 8;
  for (const auto& [key, value] : d.solver)
    size += 4 + key.size() + 1 + (std::holds_alternative<std::string>(value) ? 8 + std::get<std::string>(value).size() : 8);
  Writer w;
  w.reserve(size);
  w.bytes(std::string_view(kMagic, sizeof kMagic));
  w.u32(kCheckpointVersion);
  w.u32(0);
  w.u64(0);  // total size, patched below
  w.u64(d.scene_hash);
  w.i32(d.nx);
  w.i32(d.ny);
  w.i32(d.forward_count);
  w.i32(0);
  for (const auto* v : {&d.ux, &d.uy, &d.vx, &d.vy, &d.fx, &d.fy})
    for (double x : *v) w.f64(x);
  for (std::uint16_t x : d.damage) w.u16(x);
  // Bits past N·F are written as 0 so that equal states give equal files.
  const std::size_t total_bits = n * static_cast<std::size_t>(d.forward_count);
  for (std::size_t k = 0; k < d.bond_bits.size(); ++k) {
    std::uint64_t word = d.bond_bits[k];
    if (k + 1 == d.bond_bits.size() && total_bits % 64) word &= (std::uint64_t{1} << (total_bits % 64)) - 1;
    w.u64(word);
  }
  if (d.solver.size() > std::numeric_limits<std::uint32_t>::max()) throw std::invalid_argument("checkpoint: solver blob too large");
  w.u32(static_cast<std::uint32_t>(d.solver.size()));
  for (const auto& [key, value] : d.solver) {
    if (!validKey(key)) throw std::invalid_argument("checkpoint: solver key '" + key + "' is not 1..256 printable characters");
    w.u32(static_cast<std::uint32_t>(key.size()));
    w.bytes(key);
    if (const double* x = std::get_if<double>(&value)) {
      w.u8(0);
      w.f64(*x);
    } else if (const std::int64_t* i = std::get_if<std::int64_t>(&value)) {
      w.u8(1);
      w.u64(static_cast<std::uint64_t>(*i));
    } else {
      const std::string& s = std::get<std::string>(value);
      w.u8(2);
      w.u64(s.size());
      w.bytes(s);
    }
  }
  std::string& s = w.str();
  const std::uint64_t total = s.size() + 8;
  for (int i = 0; i < 8; ++i) s[16 + i] = static_cast<char>((total >> (8 * i)) & 0xff);
  const std::uint64_t h = fnv1a(s);
  for (int i = 0; i < 8; ++i) s.push_back(static_cast<char>((h >> (8 * i)) & 0xff));
  return std::move(s);  // s names the writer's buffer: moved out, not copied
}

namespace {

using P = CheckpointProblem;

// The envelope: magic, header size, version, the declared total size, the
// trailing FNV-1a of everything before it, and the (zero) header flags.
void checkEnvelope(std::string_view b, const std::string& name) {
  const std::size_t size = b.size();
  if (size < 8 || std::memcmp(b.data(), kMagic, 8) != 0) {
    if (size < 8 && (size == 0 || std::memcmp(b.data(), kMagic, size) == 0))
      throw CheckpointError(name, P::kTruncated, "file is " + std::to_string(size) + " bytes, shorter than the header");
    throw CheckpointError(name, P::kNotCheckpoint, "the file does not start with the checkpoint magic \"PGCKPT\"");
  }
  if (size < kHeaderSize + 8)
    throw CheckpointError(name, P::kTruncated,
                          "file is " + std::to_string(size) + " bytes, shorter than the header (" +
                              std::to_string(kHeaderSize + 8) + ")");
  const auto version = static_cast<std::uint32_t>(readLe(b, 8, 4));
  if (version != kCheckpointVersion)
    throw CheckpointError(name, P::kVersion,
                          "format version " + std::to_string(version) + ", this build reads version " +
                              std::to_string(kCheckpointVersion));
  const std::uint64_t declared = readLe(b, 16, 8);
  if (declared > size)
    throw CheckpointError(name, P::kTruncated,
                          "file is " + std::to_string(size) + " bytes, its header says " + std::to_string(declared));
  if (declared < size)
    throw CheckpointError(name, P::kTrailingData,
                          "file is " + std::to_string(size) + " bytes, its header says " + std::to_string(declared));
  const std::uint64_t stored = readLe(b, size - 8, 8);
  const std::uint64_t actual = fnv1a(b.substr(0, size - 8));
  if (stored != actual) {
    std::ostringstream m;
    m << "stored FNV-1a " << std::hex << stored << ", computed " << actual << " (the file is damaged)";
    throw CheckpointError(name, P::kChecksum, m.str());
  }
  if (readLe(b, 12, 4) != 0) throw CheckpointError(name, P::kMalformed, "unknown flags in the header");
}

// The scene hash and the grid of the header, in range.
void readGridHeader(std::string_view b, const std::string& name, CheckpointData& d) {
  d.scene_hash = readLe(b, 24, 8);
  d.nx = static_cast<std::int32_t>(readLe(b, 32, 4));
  d.ny = static_cast<std::int32_t>(readLe(b, 36, 4));
  d.forward_count = static_cast<std::int32_t>(readLe(b, 40, 4));
  if (d.nx <= 0 || d.ny <= 0 || d.nx > kMaxDim || d.ny > kMaxDim || d.forward_count <= 0 || d.forward_count > 4096 ||
      readLe(b, 44, 4) != 0)
    throw CheckpointError(name, P::kMalformed,
                          "grid " + std::to_string(d.nx) + " x " + std::to_string(d.ny) + ", F = " +
                              std::to_string(d.forward_count) + " is out of range");
}

// The node fields, damage and bond bits of d's grid.
void readNodesAndBonds(Reader& r, const std::string& name, CheckpointData& d) {
  const std::size_t n = d.nodeCount();
  // 6 doubles + 1 u16 per node + the bond words: refuse before allocating anything.
  const std::size_t words = bondWordCount(n, d.forward_count);
  if (n > r.left() / 50 || words > (r.left() - 50 * n) / 8)
    throw CheckpointError(name, P::kMalformed,
                          "a " + std::to_string(d.nx) + " x " + std::to_string(d.ny) + " grid does not fit in " +
                              std::to_string(r.left()) + " payload bytes");
  for (auto* v : {&d.ux, &d.uy, &d.vx, &d.vy, &d.fx, &d.fy}) {
    v->resize(n);
    for (double& x : *v) x = r.f64("node field");
  }
  d.damage.resize(n);
  for (auto& x : d.damage) x = r.u16("damage");
  d.bond_bits.resize(words);
  for (auto& x : d.bond_bits) x = r.u64("bond state");
  const std::size_t total_bits = n * static_cast<std::size_t>(d.forward_count);
  if (total_bits % 64 && (d.bond_bits.back() >> (total_bits % 64)) != 0)
    throw CheckpointError(name, P::kMalformed, "bond state has bits set past the last bond");
}

// One solver value: type 0 double, 1 int64, 2 bytes.
SolverValue readSolverValue(Reader& r, const std::string& name, const std::string& key) {
  const std::uint8_t type = r.u8("solver value type");
  if (type == 0) return r.f64("solver value");
  if (type == 1) return static_cast<std::int64_t>(r.u64("solver value"));
  if (type == 2) {
    const std::uint64_t blen = r.u64("solver bytes length");
    r.need(blen, "solver bytes");
    return std::string(r.bytes(static_cast<std::size_t>(blen), "solver bytes"));
  }
  throw CheckpointError(name, P::kMalformed, "solver key '" + key + "' has unknown type " + std::to_string(type));
}

// The solver entries: printable keys in strictly increasing order.
void readSolverEntries(Reader& r, const std::string& name, CheckpointData& d) {
  const std::uint32_t count = r.u32("solver entry count");
  // Smallest entry: 4 (length) + 1 (key) + 1 (type) + 8 (value).
  if (count > r.left() / 14)
    throw CheckpointError(name, P::kMalformed, std::to_string(count) + " solver entries cannot fit in the payload");
  std::string previous;
  for (std::uint32_t e = 0; e < count; ++e) {
    const std::uint32_t len = r.u32("solver key length");
    if (len == 0 || len > kMaxKey)
      throw CheckpointError(name, P::kMalformed, "solver key " + std::to_string(e) + " has length " + std::to_string(len));
    std::string key(r.bytes(len, "solver key"));
    if (!validKey(key)) throw CheckpointError(name, P::kMalformed, "solver key " + std::to_string(e) + " is not printable");
    if (e > 0 && !(previous < key))
      throw CheckpointError(name, P::kMalformed, "solver key '" + key + "' is out of order or repeated");
    SolverValue value = readSolverValue(r, name, key);
    d.solver.emplace(key, std::move(value));
    previous = std::move(key);
  }
}

}  // namespace

CheckpointData parseCheckpoint(std::string_view b, const std::string& name) {
  checkEnvelope(b, name);
  CheckpointData d;
  readGridHeader(b, name, d);
  Reader r(b, kHeaderSize, b.size() - 8, name);
  readNodesAndBonds(r, name, d);
  readSolverEntries(r, name, d);
  if (r.left() != 0)
    throw CheckpointError(name, P::kMalformed, std::to_string(r.left()) + " unread bytes after the solver entries");
  return d;
}

CheckpointData parseCheckpoint(std::string_view bytes, const std::string& name, const CheckpointExpect& ex) {
  CheckpointData d = parseCheckpoint(bytes, name);
  if (d.scene_hash != ex.scene_hash) {
    std::ostringstream m;
    m << "written by another scene (scene hash " << std::hex << d.scene_hash << ", this run's resolved scene hashes to "
      << ex.scene_hash << "); restart with the scene.resolved.toml of that run";
    throw CheckpointError(name, CheckpointProblem::kOtherScene, m.str());
  }
  if (d.nx != ex.nx || d.ny != ex.ny || d.forward_count != ex.forward_count)
    throw CheckpointError(name, CheckpointProblem::kOtherGrid,
                          "grid " + std::to_string(d.nx) + " x " + std::to_string(d.ny) + " with F = " +
                              std::to_string(d.forward_count) + ", this run has " + std::to_string(ex.nx) + " x " +
                              std::to_string(ex.ny) + " with F = " + std::to_string(ex.forward_count));
  return d;
}

void writeCheckpointFile(const std::string& path, const CheckpointData& data) {
  const std::string bytes = serializeCheckpoint(data);
  const std::string tmp = path + ".tmp";
  writeAll(tmp, bytes);
  renameOver(tmp, path);
}

CheckpointData readCheckpointFile(const std::string& path, const CheckpointExpect& expect) {
  return parseCheckpoint(readAll(path), path, expect);
}

void writeCheckpoint(const std::string& dir, const CheckpointData& data) {
  const fs::path d(dir);
  const std::string cur = (d / kCheckpointName).string(), prev = (d / kCheckpointPrevName).string();
  const std::string tmp = cur + ".tmp";
  writeAll(tmp, serializeCheckpoint(data));
  // Keep the current one as the previous one without ever leaving ckpt.bin absent:
  // hard-link it (the old prev goes first), then rename the new one over it.
  std::error_code ec;
  if (fs::exists(cur, ec)) {
    if (::unlink(prev.c_str()) != 0 && errno != ENOENT)
      throw FileError("cannot remove", prev, errno);
    if (::link(cur.c_str(), prev.c_str()) != 0) {
      // Filesystems without hard links: copy (ckpt.bin stays in place meanwhile).
      const std::string old = readAll(cur);
      writeAll(prev + ".tmp", old);
      renameOver(prev + ".tmp", prev);
    }
  }
  renameOver(tmp, cur);
}

bool readLatestCheckpoint(const std::string& dir, const CheckpointExpect& expect, CheckpointData& out) {
  const fs::path d(dir);
  std::error_code ec;
  for (const char* name : {kCheckpointName, kCheckpointPrevName}) {
    const fs::path p = d / name;
    if (!fs::exists(p, ec)) continue;
    out = readCheckpointFile(p.string(), expect);
    return true;
  }
  return false;
}

namespace {
// The node fields a checkpoint holds (with the damage counts), each with its array in the file.
using NodeArray = std::vector<double> NodeFields::*;
using FileArray = std::vector<double> CheckpointData::*;
constexpr std::array<std::pair<NodeArray, FileArray>, 6> kCheckpointedFields{{{&NodeFields::ux, &CheckpointData::ux},
                                                                              {&NodeFields::uy, &CheckpointData::uy},
                                                                              {&NodeFields::vx, &CheckpointData::vx},
                                                                              {&NodeFields::vy, &CheckpointData::vy},
                                                                              {&NodeFields::fx, &CheckpointData::fx},
                                                                              {&NodeFields::fy, &CheckpointData::fy}}};
}  // namespace

void exportNodeFieldsInto(const Subdomain& sd, const NodeFields& nodes, CheckpointData& data) {
  const std::size_t n = static_cast<std::size_t>(sd.nx_global) * sd.ny_global;
  for (const auto& field : kCheckpointedFields)
    if ((data.*field.second).size() != n) (data.*field.second).assign(n, 0.0);
  if (data.damage.size() != n) data.damage.assign(n, 0);
  for (int ly = 0; ly < sd.ny; ++ly)
    for (int lx = 0; lx < sd.nx; ++lx) {
      const std::size_t i = sd.index(lx, ly), g = sd.globalIndex(i);
      for (const auto& [node, file] : kCheckpointedFields) (data.*file)[g] = (nodes.*node)[i];
      data.damage[g] = nodes.damage[i];
    }
}

void importNodeFields(const Subdomain& sd, const CheckpointData& data, NodeFields& nodes) {
  const std::size_t n = static_cast<std::size_t>(sd.nx_global) * sd.ny_global;
  if (data.nx != sd.nx_global || data.ny != sd.ny_global || data.nodeCount() != n || data.ux.size() != n)
    throw CheckpointError("<node fields>", CheckpointProblem::kOtherGrid,
                          "checkpoint grid " + std::to_string(data.nx) + " x " + std::to_string(data.ny) +
                              ", the subdomain's global grid is " + std::to_string(sd.nx_global) + " x " +
                              std::to_string(sd.ny_global));
  for (int ly = -sd.ghost; ly < sd.ny + sd.ghost; ++ly)
    for (int lx = -sd.ghost; lx < sd.nx + sd.ghost; ++lx) {
      if (!sd.insideGlobal(lx, ly)) continue;
      const std::size_t i = sd.index(lx, ly), g = sd.globalIndex(i);
      for (const auto& [node, file] : kCheckpointedFields) (nodes.*node)[i] = (data.*file)[g];
      nodes.damage[i] = data.damage[g];
    }
}

}  // namespace perigrain
