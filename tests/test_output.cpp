// Output layer: atomic small files, the HDF5/XDMF field writer and reader, the built-in
// crack maps and line plots.
#include <gtest/gtest.h>
#include <hdf5.h>
#include <stb/stb_image.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "harness/io/atomic_file.hpp"
#include "harness/io/fields_file.hpp"
#include "harness/io/plot.hpp"
#include "harness/run/progress_eta.hpp"
#include "harness/run/run_figures.hpp"

// In perigrain so that gtest finds them by argument-dependent lookup.
namespace perigrain {
bool operator==(Rgb a, Rgb b) { return a.r == b.r && a.g == b.g && a.b == b.b; }
std::ostream& operator<<(std::ostream& os, Rgb c) {
  return os << "rgb(" << int(c.r) << "," << int(c.g) << "," << int(c.b) << ")";
}
}  // namespace perigrain

namespace fs = std::filesystem;
using namespace perigrain;

namespace {

// A fresh directory per test, removed afterwards.
class OutputTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() /
           (std::string("perigrain_") + info->test_suite_name() + "_" + info->name() + "_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string path(const std::string& name) const { return (dir_ / name).string(); }
  fs::path dir_;
};

std::string readText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

bool hasPngSignature(const std::string& path) {
  static const unsigned char sig[8] = {0x89, 'P', 'N', 'G', 0x0D, 0x0A, 0x1A, 0x0A};
  const std::string bytes = readText(path);
  return bytes.size() > 8 && std::memcmp(bytes.data(), sig, 8) == 0;
}

struct Png {
  int width = 0, height = 0;
  std::vector<unsigned char> rgb;
  Rgb at(int x, int y) const {
    const std::size_t i = (static_cast<std::size_t>(y) * width + x) * 3;
    return {rgb[i], rgb[i + 1], rgb[i + 2]};
  }
};

Png loadPng(const std::string& path) {
  Png png;
  int comp = 0;
  unsigned char* data = stbi_load(path.c_str(), &png.width, &png.height, &comp, 3);
  if (data == nullptr) throw std::runtime_error("stbi_load failed for " + path);
  png.rgb.assign(data, data + static_cast<std::size_t>(png.width) * png.height * 3);
  stbi_image_free(data);
  return png;
}

int brightness(Rgb c) { return c.r + c.g + c.b; }

// ---- HDF5 reading ---------------------------------------------------------------------

template <class T>
std::vector<T> readDataset(hid_t file, const std::string& name, hid_t mem_type, hid_t expected_file_type,
                           std::vector<hsize_t> expected_dims) {
  hid_t dset = H5Dopen2(file, name.c_str(), H5P_DEFAULT);
  EXPECT_GE(dset, 0) << name;
  if (dset < 0) return {};
  hid_t type = H5Dget_type(dset);
  EXPECT_GT(H5Tequal(type, expected_file_type), 0) << name << " has an unexpected stored type";
  H5Tclose(type);
  hid_t space = H5Dget_space(dset);
  std::vector<hsize_t> dims(static_cast<std::size_t>(H5Sget_simple_extent_ndims(space)));
  H5Sget_simple_extent_dims(space, dims.data(), nullptr);
  H5Sclose(space);
  EXPECT_EQ(dims, expected_dims) << name;
  std::size_t count = 1;
  for (hsize_t d : dims) count *= d;
  std::vector<T> values(count);
  EXPECT_GE(H5Dread(dset, mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data()), 0) << name;
  H5Dclose(dset);
  return values;
}

template <class T>
T readAttribute(hid_t file, const std::string& object, const char* name, hid_t mem_type) {
  T value{};
  hid_t attr = H5Aopen_by_name(file, object.c_str(), name, H5P_DEFAULT, H5P_DEFAULT);
  EXPECT_GE(attr, 0) << object << "@" << name;
  if (attr < 0) return value;
  EXPECT_GE(H5Aread(attr, mem_type, &value), 0);
  H5Aclose(attr);
  return value;
}

// Read-only open. Locking off to match the writer: HDF5 refuses to open a file a second
// time in the same process with different locking flags (another process would not care).
hid_t openForReading(const std::string& path) {
  hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
  H5Pset_file_locking(fapl, false, true);
  hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, fapl);
  H5Pclose(fapl);
  return file;
}

bool pathExists(hid_t file, const std::string& path) {  // "/a/b" : every link on the way
  std::string partial;
  std::size_t pos = 1;
  while (pos <= path.size()) {
    std::size_t next = path.find('/', pos);
    if (next == std::string::npos) next = path.size();
    partial += "/" + path.substr(pos, next - pos);
    if (H5Lexists(file, partial.c_str(), H5P_DEFAULT) <= 0) return false;
    pos = next + 1;
  }
  return true;
}

std::vector<hsize_t> datasetDims(hid_t file, const std::string& name) {
  hid_t dset = H5Dopen2(file, name.c_str(), H5P_DEFAULT);
  if (dset < 0) return {};
  hid_t space = H5Dget_space(dset);
  std::vector<hsize_t> dims(static_cast<std::size_t>(H5Sget_simple_extent_ndims(space)));
  H5Sget_simple_extent_dims(space, dims.data(), nullptr);
  H5Sclose(space);
  H5Dclose(dset);
  return dims;
}

// ---- a small test grid ------------------------------------------------------------------

constexpr int kNx = 7, kNy = 5;
constexpr int kN = kNx * kNy;

StaticFields smallFields() {
  StaticFields f;
  f.nx = kNx;
  f.ny = kNy;
  f.dx = 0.25;
  for (int i = 0; i < kN; ++i) {
    f.phase.push_back(i % 5 == 0 ? kPhaseGrain : i == 17 ? kPhaseVoid : kPhaseMatrix);
    f.grain.push_back(f.phase.back() == kPhaseGrain ? i / 5 : -1);
    f.initial_bonds.push_back(f.phase.back() == kPhaseVoid ? 0 : static_cast<std::uint16_t>(8 + i % 21));
  }
  return f;
}

std::string readStringAttribute(hid_t file, const std::string& object, const char* name) {
  hid_t attr = H5Aopen_by_name(file, object.c_str(), name, H5P_DEFAULT, H5P_DEFAULT);
  EXPECT_GE(attr, 0) << object << "@" << name;
  if (attr < 0) return {};
  hid_t type = H5Aget_type(attr);
  EXPECT_GT(H5Tis_variable_str(type), 0) << object << "@" << name << ": h5py reads variable-length strings as str";
  char* text = nullptr;
  EXPECT_GE(H5Aread(attr, type, &text), 0);
  std::string value = text ? text : "";
  H5free_memory(text);
  H5Tclose(type);
  H5Aclose(attr);
  return value;
}

struct SnapshotData {
  std::int64_t step;
  double time, strain;
  std::vector<std::uint16_t> damage;
  std::vector<double> ux, uy;
};

SnapshotData makeSnapshot(int k) {
  SnapshotData s{1000 * (k + 1) + 7, 1.25e-6 * (k + 1) + 1e-9 / 3, 3e-4 * (k + 1) / 7, {}, {}, {}};
  for (int i = 0; i < kN; ++i) {
    s.damage.push_back(static_cast<std::uint16_t>((i * 7 + k * 11) % 29 + (i == 3 ? 60000 : 0)));
    s.ux.push_back(std::sin(i + 0.1 * k) * 1e-3 / 3);
    s.uy.push_back(-std::cos(i * 1.7 + k) * 1e-4 - 1e-300 * i);  // includes subnormal-range bits
  }
  return s;
}

void writeSnapshot(FieldsWriter& w, const SnapshotData& s) {
  w.writeSnapshot(s.step, s.time, s.strain, s.damage, s.ux, s.uy);
}

// Compares everything in `h5_path` with what was written: static fields and the first
// `count` snapshots, and that no further snapshot group exists.
void expectFileMatches(const std::string& h5_path, int count) {
  const StaticFields f = smallFields();
  hid_t file = openForReading(h5_path);
  ASSERT_GE(file, 0) << h5_path;
  EXPECT_EQ(readAttribute<std::int32_t>(file, "/", "nx", H5T_NATIVE_INT32), kNx);
  EXPECT_EQ(readAttribute<std::int32_t>(file, "/", "ny", H5T_NATIVE_INT32), kNy);
  EXPECT_EQ(readAttribute<double>(file, "/", "dx", H5T_NATIVE_DOUBLE), f.dx);

  auto coords = readDataset<double>(file, "/coordinates", H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, {kN, 3});
  ASSERT_EQ(coords.size(), 3u * kN);
  for (int iy = 0; iy < kNy; ++iy)
    for (int ix = 0; ix < kNx; ++ix) {
      const int i = iy * kNx + ix;
      EXPECT_EQ(coords[3 * i], (ix + 0.5) * f.dx) << i;
      EXPECT_EQ(coords[3 * i + 1], (iy + 0.5) * f.dx) << i;
      EXPECT_EQ(coords[3 * i + 2], 0.0) << i;
    }
  EXPECT_EQ(readDataset<std::uint8_t>(file, "/phase", H5T_NATIVE_UINT8, H5T_STD_U8LE, {kN}), f.phase);
  EXPECT_EQ(readDataset<std::int32_t>(file, "/grain_id", H5T_NATIVE_INT32, H5T_STD_I32LE, {kN}), f.grain);
  EXPECT_EQ(readDataset<std::uint16_t>(file, "/initial_bonds", H5T_NATIVE_UINT16, H5T_STD_U16LE, {kN}),
            f.initial_bonds);
  const auto index = readDataset<std::int64_t>(file, "/node_index", H5T_NATIVE_INT64, H5T_STD_I64LE, {kN, 1});
  for (int i = 0; i < static_cast<int>(index.size()); ++i) EXPECT_EQ(index[i], i);
  // Units and legend: what a reader needs to interpret the numbers.
  EXPECT_EQ(readStringAttribute(file, "/", "format"), "perigrain-fields 2");
  EXPECT_EQ(readStringAttribute(file, "/", "unit_system"), "nondimensional");
  EXPECT_EQ(readStringAttribute(file, "/", "length_units"), "D");
  EXPECT_EQ(readStringAttribute(file, "/", "phase_legend"), "0 = matrix, 1 = grain, 255 = void");
  EXPECT_EQ(readStringAttribute(file, "/phase", "legend"), "0 = matrix, 1 = grain, 255 = void");
  EXPECT_EQ(readAttribute<std::uint8_t>(file, "/phase", "void", H5T_NATIVE_UINT8), kPhaseVoid);
  EXPECT_EQ(readStringAttribute(file, "/coordinates", "units"), "D");
  for (const char* d : {"/coordinates", "/node_index", "/phase", "/grain_id", "/initial_bonds"})
    EXPECT_FALSE(readStringAttribute(file, d, "description").empty()) << d;

  for (int k = 0; k < count; ++k) {
    const SnapshotData s = makeSnapshot(k);
    char group[32];
    std::snprintf(group, sizeof group, "/snapshot_%04d", k);
    const std::string g = group;
    EXPECT_EQ(readAttribute<std::int64_t>(file, g, "step", H5T_NATIVE_INT64), s.step);
    EXPECT_EQ(readAttribute<double>(file, g, "time", H5T_NATIVE_DOUBLE), s.time);
    EXPECT_EQ(readAttribute<double>(file, g, "strain", H5T_NATIVE_DOUBLE), s.strain);
    EXPECT_EQ(readStringAttribute(file, g, "time_units"), f.units.time);
    EXPECT_EQ(readDataset<std::uint16_t>(file, g + "/damage", H5T_NATIVE_UINT16, H5T_STD_U16LE, {kN}), s.damage);
    EXPECT_EQ(readStringAttribute(file, g + "/damage", "units"), "bonds");
    // The 0-1 fraction of the node's initial bonds that are broken (0 where it has none).
    const auto fraction = readDataset<float>(file, g + "/damage_fraction", H5T_NATIVE_FLOAT, H5T_IEEE_F32LE, {kN});
    ASSERT_EQ(fraction.size(), static_cast<std::size_t>(kN));
    for (int i = 0; i < kN; ++i) {
      const float expect = f.initial_bonds[i] > 0 ? static_cast<float>(double(s.damage[i]) / f.initial_bonds[i]) : 0.0f;
      EXPECT_EQ(fraction[i], expect) << g << " node " << i;
    }
    EXPECT_EQ(readStringAttribute(file, g + "/damage_fraction", "units"), "1");
    auto disp = readDataset<double>(file, g + "/displacement", H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, {kN, 3});
    ASSERT_EQ(disp.size(), 3u * kN);
    for (int i = 0; i < kN; ++i) {
      EXPECT_EQ(disp[3 * i], s.ux[i]) << g << " node " << i;
      EXPECT_EQ(disp[3 * i + 1], s.uy[i]) << g << " node " << i;
      EXPECT_EQ(disp[3 * i + 2], 0.0) << g << " node " << i;
    }
  }
  char extra[32];
  std::snprintf(extra, sizeof extra, "snapshot_%04d", count);
  EXPECT_LE(H5Lexists(file, extra, H5P_DEFAULT), 0) << "unexpected group " << extra;
  H5Fclose(file);
}

// Checks the .xmf: well nested, every DataItem names `h5_name` and an existing dataset of
// the declared Dimensions, the snapshots named are exactly 0 .. count-1, and the times,
// steps and strains are the ones written.
void expectXmfMatches(const std::string& xmf_path, const std::string& h5_path, const std::string& h5_name,
                      int count) {
  const std::string xml = readText(xmf_path);
  ASSERT_FALSE(xml.empty()) << xmf_path;

  // Nesting: every <Tag ...> is closed by </Tag> in order; <?..?>, <!..> and <.../> stand alone.
  std::vector<std::string> stack;
  for (std::size_t pos = xml.find('<'); pos != std::string::npos; pos = xml.find('<', pos + 1)) {
    const std::size_t end = xml.find('>', pos);
    ASSERT_NE(end, std::string::npos);
    const std::string tag = xml.substr(pos + 1, end - pos - 1);
    if (tag[0] == '?' || tag[0] == '!' || tag.back() == '/') continue;
    if (tag[0] == '/') {
      ASSERT_FALSE(stack.empty()) << "stray " << tag;
      EXPECT_EQ(stack.back(), tag.substr(1));
      stack.pop_back();
    } else {
      stack.push_back(tag.substr(0, tag.find(' ')));
    }
  }
  EXPECT_TRUE(stack.empty()) << "unclosed <" << (stack.empty() ? "" : stack.back()) << ">";
  EXPECT_NE(xml.find("CollectionType=\"Temporal\""), std::string::npos);

  hid_t file = openForReading(h5_path);
  ASSERT_GE(file, 0) << h5_path;
  std::set<std::string> snapshots;
  int items = 0;
  const std::string open_tag = "<DataItem ";
  for (std::size_t pos = xml.find(open_tag); pos != std::string::npos; pos = xml.find(open_tag, pos + 1)) {
    const std::size_t gt = xml.find('>', pos), close = xml.find("</DataItem>", pos);
    ASSERT_NE(close, std::string::npos);
    const std::string attrs = xml.substr(pos, gt - pos), text = xml.substr(gt + 1, close - gt - 1);
    const std::size_t colon = text.find(':');
    ASSERT_NE(colon, std::string::npos) << text;
    EXPECT_EQ(text.substr(0, colon), h5_name) << text;
    const std::string dataset = text.substr(colon + 1);
    EXPECT_TRUE(pathExists(file, dataset)) << "xmf names missing dataset " << dataset;
    const std::size_t d = attrs.find("Dimensions=\"");
    ASSERT_NE(d, std::string::npos);
    std::istringstream dims_text(attrs.substr(d + 12, attrs.find('"', d + 12) - d - 12));
    std::vector<hsize_t> declared;
    for (hsize_t v; dims_text >> v;) declared.push_back(v);
    EXPECT_EQ(declared, datasetDims(file, dataset)) << dataset;
    ++items;
  }
  H5Fclose(file);
  EXPECT_EQ(items, count * 8);  // topology, geometry + 6 attributes per grid

  const std::string prefix = h5_name + ":/snapshot_";
  for (std::size_t pos = xml.find(prefix); pos != std::string::npos; pos = xml.find(prefix, pos + 1))
    snapshots.insert(xml.substr(pos + h5_name.size() + 2, 13));
  std::set<std::string> expected;
  for (int k = 0; k < count; ++k) {
    char name[32];
    std::snprintf(name, sizeof name, "snapshot_%04d", k);
    expected.insert(name);
  }
  EXPECT_EQ(snapshots, expected);

  // Time values, steps and strains in writing order.
  auto values = [&](const std::string& key) {
    std::vector<std::string> out;
    for (std::size_t pos = xml.find(key); pos != std::string::npos; pos = xml.find(key, pos + 1)) {
      const std::size_t b = pos + key.size();
      out.push_back(xml.substr(b, xml.find('"', b) - b));
    }
    return out;
  };
  const auto times = values("<Time Value=\""), steps = values("Name=\"step\" Value=\"");
  const auto strains = values("Name=\"strain\" Value=\"");
  ASSERT_EQ(times.size(), static_cast<std::size_t>(count));
  ASSERT_EQ(steps.size(), static_cast<std::size_t>(count));
  ASSERT_EQ(strains.size(), static_cast<std::size_t>(count));
  for (int k = 0; k < count; ++k) {
    const SnapshotData s = makeSnapshot(k);
    EXPECT_EQ(std::strtod(times[k].c_str(), nullptr), s.time);  // round-trip exact
    EXPECT_EQ(std::strtoll(steps[k].c_str(), nullptr, 10), s.step);
    EXPECT_EQ(std::strtod(strains[k].c_str(), nullptr), s.strain);
  }
  if (count > 0) {
    // One vertex cell per node: what ParaView's three XDMF readers and meshio all read.
    EXPECT_NE(xml.find("TopologyType=\"Polyvertex\" NumberOfElements=\"35\""), std::string::npos) << xml;
    EXPECT_EQ(xml.find("SMesh"), std::string::npos) << "a structured topology over N-long datasets";
  }
}

}  // namespace

// ---- writeFileAtomic ----------------------------------------------------------------------

TEST_F(OutputTest, WriteFileAtomicCreatesAndReplaces) {
  const std::string p = path("a.json");
  writeFileAtomic(p, "first version, longer than the second");
  EXPECT_EQ(readText(p), "first version, longer than the second");
  writeFileAtomic(p, "second");
  EXPECT_EQ(readText(p), "second");  // replaced, not overwritten in place (no stale tail)
  writeFileAtomic(p, "");
  EXPECT_EQ(readText(p), "");
  EXPECT_FALSE(fs::exists(p + ".tmp"));
  int files = 0;
  for (const auto& e : fs::directory_iterator(dir_)) files += e.is_regular_file();
  EXPECT_EQ(files, 1);
}

TEST_F(OutputTest, WriteFileAtomicThrowsWithPathAndReason) {
  const std::string p = path("no_such_dir/a.json");
  try {
    writeFileAtomic(p, "x");
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(p), std::string::npos) << what;
    EXPECT_NE(what.find(std::strerror(ENOENT)), std::string::npos) << what;
  }
}

// ---- FieldsWriter ----------------------------------------------------------------------

TEST_F(OutputTest, FieldsWriterRoundTripAfterFinish) {
  writeFileAtomic(path("fields.h5"), "stale file of an earlier run");
  {
    FieldsWriter w(dir_.string(), smallFields());
    EXPECT_TRUE(fs::exists(path("fields.h5.partial")));
    EXPECT_FALSE(fs::exists(path("fields.h5"))) << "stale fields.h5 must be removed";
    EXPECT_EQ(w.snapshotCount(), 0);
    writeSnapshot(w, makeSnapshot(0));
    writeSnapshot(w, makeSnapshot(1));
    EXPECT_EQ(w.snapshotCount(), 2);
    EXPECT_FALSE(fs::exists(path("fields.h5")));
    w.finish();
    w.finish();  // idempotent
    EXPECT_THROW(writeSnapshot(w, makeSnapshot(2)), std::logic_error);
    EXPECT_EQ(w.snapshotCount(), 2);
  }
  EXPECT_TRUE(fs::exists(path("fields.h5")));
  EXPECT_FALSE(fs::exists(path("fields.h5.partial")));
  EXPECT_FALSE(fs::exists(path("fields.xmf.tmp")));
  expectFileMatches(path("fields.h5"), 2);
}

TEST_F(OutputTest, FieldsXmfNamesExactlyTheWrittenSnapshots) {
  FieldsWriter w(dir_.string(), smallFields());
  expectXmfMatches(path("fields.xmf"), path("fields.h5.partial"), "fields.h5.partial", 0);
  writeSnapshot(w, makeSnapshot(0));
  expectXmfMatches(path("fields.xmf"), path("fields.h5.partial"), "fields.h5.partial", 1);
  writeSnapshot(w, makeSnapshot(1));
  expectXmfMatches(path("fields.xmf"), path("fields.h5.partial"), "fields.h5.partial", 2);
  w.finish();
  expectXmfMatches(path("fields.xmf"), path("fields.h5"), "fields.h5", 2);
  EXPECT_EQ(readText(path("fields.xmf")).find(".partial"), std::string::npos);
}

TEST_F(OutputTest, FieldsWriterDestroyedWithoutFinishKeepsPartial) {
  {
    FieldsWriter w(dir_.string(), smallFields());
    writeSnapshot(w, makeSnapshot(0));
  }
  EXPECT_FALSE(fs::exists(path("fields.h5")));
  ASSERT_TRUE(fs::exists(path("fields.h5.partial")));
  expectFileMatches(path("fields.h5.partial"), 1);
  expectXmfMatches(path("fields.xmf"), path("fields.h5.partial"), "fields.h5.partial", 1);
}

// A killed run (no destructor, no atexit) must leave a readable .partial holding every
// snapshot the .xmf names: this is what H5Fflush in writeSnapshot is for.
TEST_F(OutputTest, FieldsWriterKilledProcessLeavesReadablePartial) {
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    int code = 0;
    try {
      auto* w = new FieldsWriter(dir_.string(), smallFields());  // never deleted: simulated crash
      writeSnapshot(*w, makeSnapshot(0));
      writeSnapshot(*w, makeSnapshot(1));
    } catch (...) {
      code = 3;
    }
    ::_exit(code);
  }
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFEXITED(status));
  ASSERT_EQ(WEXITSTATUS(status), 0);
  EXPECT_FALSE(fs::exists(path("fields.h5")));
  expectFileMatches(path("fields.h5.partial"), 2);
  expectXmfMatches(path("fields.xmf"), path("fields.h5.partial"), "fields.h5.partial", 2);
}

TEST_F(OutputTest, FieldsWriterRejectsWrongSizes) {
  StaticFields bad = smallFields();
  bad.phase.pop_back();
  EXPECT_THROW(FieldsWriter(dir_.string(), bad), std::invalid_argument);
  StaticFields empty;
  EXPECT_THROW(FieldsWriter(dir_.string(), empty), std::invalid_argument);

  FieldsWriter w(dir_.string(), smallFields());
  SnapshotData s = makeSnapshot(0);
  s.damage.pop_back();
  EXPECT_THROW(writeSnapshot(w, s), std::invalid_argument);
  s = makeSnapshot(0);
  s.uy.push_back(0);
  EXPECT_THROW(writeSnapshot(w, s), std::invalid_argument);
  EXPECT_EQ(w.snapshotCount(), 0);
  writeSnapshot(w, makeSnapshot(0));  // the rejected calls left nothing behind
  w.finish();
  expectFileMatches(path("fields.h5"), 1);
}

TEST_F(OutputTest, FieldsWriterRejectsMissingInitialBonds) {
  StaticFields bad = smallFields();
  bad.initial_bonds.pop_back();
  EXPECT_THROW(FieldsWriter(dir_.string(), bad), std::invalid_argument);
}

// The one reader (restart, study, verify): what the writer wrote, units included.
TEST_F(OutputTest, FieldsReaderReadsBackStaticFieldsUnitsAndSnapshots) {
  StaticFields f = smallFields();
  f.units = FieldUnits{"SI", "m", "s"};
  {
    FieldsWriter w(dir_.string(), f);
    writeSnapshot(w, makeSnapshot(0));
    writeSnapshot(w, makeSnapshot(1));
    w.finish();
  }
  const std::optional<FieldsReader> r = FieldsReader::open(path("fields.h5"));
  ASSERT_TRUE(r.has_value());
  EXPECT_EQ(r->snapshotCount(), 2);
  StaticFields back;
  ASSERT_TRUE(r->staticFields(back));
  EXPECT_EQ(back.phase, f.phase);
  EXPECT_EQ(back.grain, f.grain);
  EXPECT_EQ(back.initial_bonds, f.initial_bonds);
  EXPECT_EQ(back.units.system, "SI");
  EXPECT_EQ(back.units.length, "m");
  EXPECT_EQ(back.units.time, "s");
  FieldsSnapshot snap;
  ASSERT_TRUE(r->snapshot(1, snap));
  const SnapshotData s = makeSnapshot(1);
  EXPECT_EQ(snap.step, s.step);
  EXPECT_EQ(snap.time, s.time);
  EXPECT_EQ(snap.damage, s.damage);
  EXPECT_EQ(snap.ux, s.ux);
  EXPECT_EQ(snap.uy, s.uy);
  EXPECT_FALSE(r->snapshot(2, snap));
  const std::string xml = readText(path("fields.xmf"));
  EXPECT_NE(xml.find("<Information Name=\"time_units\" Value=\"s\"/>"), std::string::npos) << xml;
  EXPECT_NE(xml.find("<Information Name=\"phase_legend\" Value=\"0 = matrix, 1 = grain, 255 = void\"/>"),
            std::string::npos);
}

// ---- crack map ----------------------------------------------------------------------------

TEST(CrackMapFrame, PixelsAndNodesAgreeAndEveryNodeIsShown) {
  for (auto [nx, ny] : std::vector<std::pair<int, int>>{{7, 5}, {40, 20}, {800, 400}, {801, 3}, {1700, 10}, {3, 2000}}) {
    const CrackMapFrame f = crackMapFrame(nx, ny);
    SCOPED_TRACE(testing::Message() << nx << " x " << ny);
    EXPECT_NEAR(std::max(f.map_width, f.map_height), 800, 2);
    if (std::max(nx, ny) <= 800) {
      EXPECT_GE(f.map_width, nx);
      EXPECT_GE(f.map_height, ny);
    }
    EXPECT_LE(f.map_x0 + f.map_width, f.image_width);
    EXPECT_LE(f.map_y0 + f.map_height, f.image_height);
    int next = 0;  // columns: contiguous cover of [0, nx)
    for (int px = 0; px < f.map_width; ++px) {
      auto [a, b] = f.nodeColumns(px);
      ASSERT_LT(a, b);
      ASSERT_TRUE(a == next || a == next - 1) << px;  // upscaling repeats a node
      next = b;
    }
    EXPECT_EQ(next, nx);
    for (int ix = 0; ix < nx; ++ix) {
      auto [x, y] = f.pixelOfNode(ix, 0);
      auto [a, b] = f.nodeColumns(x - f.map_x0);
      ASSERT_TRUE(a <= ix && ix < b) << ix;
      auto [ra, rb] = f.nodeRows(y - f.map_y0);
      ASSERT_TRUE(ra <= 0 && 0 < rb);
    }
    for (int iy = 0; iy < ny; ++iy) {
      auto [x, y] = f.pixelOfNode(0, iy);
      auto [a, b] = f.nodeRows(y - f.map_y0);
      ASSERT_TRUE(a <= iy && iy < b) << iy;
    }
    // y up is up: the top node row is drawn at the top of the map.
    auto [ta, tb] = f.nodeRows(0);
    EXPECT_EQ(tb, ny) << "top map row must show the highest node row";
    auto [ba, bb] = f.nodeRows(f.map_height - 1);
    EXPECT_EQ(ba, 0) << "bottom map row must show node row 0";
    EXPECT_LT(ta, tb);
    EXPECT_LT(ba, bb);
  }
}

TEST_F(OutputTest, CrackMapColours) {
  StaticFields f;
  f.nx = 40;
  f.ny = 20;
  f.dx = 0.5;
  std::vector<std::uint16_t> damage(f.nx * f.ny, 0);
  for (int iy = 0; iy < f.ny; ++iy)
    for (int ix = 0; ix < f.nx; ++ix) {
      const bool in_grain = (ix - 22) * (ix - 22) + (iy - 10) * (iy - 10) <= 25;
      f.phase.push_back(in_grain ? kPhaseGrain : kPhaseMatrix);
      f.grain.push_back(in_grain ? 0 : -1);
    }
  f.phase[3 * f.nx + 35] = kPhaseVoid;
  damage[17 * f.nx + 30] = 5;   // near the top, mid-scale
  damage[10 * f.nx + 22] = 28;  // in the grain
  const std::string png = path("crack.png");
  renderCrackMap(png, f, damage, 28, /*notch_length=*/8.0, /*notch_y=*/5.0, "phi = 0.5, psi = 4");
  ASSERT_TRUE(hasPngSignature(png));
  EXPECT_FALSE(fs::exists(png + ".tmp"));

  const Png img = loadPng(png);
  const CrackMapFrame fr = crackMapFrame(f.nx, f.ny);
  ASSERT_EQ(img.width, fr.image_width);
  ASSERT_EQ(img.height, fr.image_height);
  auto node = [&](int ix, int iy) {
    auto [x, y] = fr.pixelOfNode(ix, iy);
    return img.at(x, y);
  };
  EXPECT_EQ(node(5, 3), kMatrixTone);
  EXPECT_EQ(node(22, 12), kGrainTone);
  EXPECT_EQ(node(35, 3), kVoidTone);
  EXPECT_EQ(node(30, 17), damageColor(5, 28));
  EXPECT_EQ(node(30, 17), sequentialColor(1.0 - 5.0 / 14));
  EXPECT_NE(node(30, 17), kMatrixTone);
  EXPECT_EQ(node(22, 10), damageColor(14, 28)) << "beyond the top of the scale: its colour";
  EXPECT_EQ(node(30, 2), kMatrixTone) << "mirror image of the damaged node: y is not flipped";
  EXPECT_LT(fr.pixelOfNode(30, 17).second, fr.map_y0 + fr.map_height / 2);

  // Notch at y = 5 (mid-height) from x = 0 to 8 (of 20): there, not beyond.
  const int notch_row = fr.map_y0 + fr.map_height / 2;
  for (double x : {0.1, 2.0, 7.5}) {
    const int px = fr.map_x0 + static_cast<int>(x / 20.0 * fr.map_width);
    EXPECT_EQ(img.at(px, notch_row), kNotchTone) << "notch at x = " << x;
  }
  EXPECT_EQ(img.at(fr.map_x0 + static_cast<int>(17.0 / 20.0 * fr.map_width), notch_row), kMatrixTone);
  // Title: dark text pixels above the map.
  int dark = 0;
  for (int y = 0; y < fr.map_y0; ++y)
    for (int x = 0; x < img.width; ++x) dark += brightness(img.at(x, y)) < 200;
  EXPECT_GT(dark, 50);
  // Colour bar right of the map, top = the top of the scale.
  bool bar_top = false;
  for (int x = fr.map_x0 + fr.map_width; x < img.width; ++x) bar_top |= img.at(x, fr.map_y0) == damageColor(14, 28);
  EXPECT_TRUE(bar_top);
}

// The scale every crack map shares (perigrain.figures.DAMAGE_CMAP = inferno_r over
// 0 .. neighbours / 2): darker with more broken bonds, one colour from the top on, the
// notch's tone apart from all of it.
TEST(CrackMapScale, DarkensToItsTopAtHalfTheNeighbours) {
  EXPECT_EQ(damageScaleTop(28), 14);
  EXPECT_EQ(damageScaleTop(1), 1);
  int previous = brightness(damageColor(0, 28));
  for (int n = 1; n <= 14; ++n) {
    EXPECT_LT(brightness(damageColor(n, 28)), previous) << n;
    previous = brightness(damageColor(n, 28));
    EXPECT_NE(damageColor(n, 28), kNotchTone);
  }
  for (int n : {15, 20, 28, 60}) EXPECT_EQ(damageColor(n, 28), damageColor(14, 28)) << n;
  EXPECT_EQ(damageColor(14, 28), sequentialColor(0.0));
}

TEST_F(OutputTest, CrackMapDownscaleKeepsIsolatedDamage) {
  StaticFields f;
  f.nx = 1700;
  f.ny = 10;
  f.dx = 1.0;
  f.phase.assign(f.nx * f.ny, kPhaseMatrix);
  f.grain.assign(f.nx * f.ny, -1);
  std::vector<std::uint16_t> damage(f.nx * f.ny, 0);
  damage[7 * f.nx + 1234] = 28;
  damage[7 * f.nx + 1235] = 3;  // same pixel: the maximum wins
  const std::string png = path("wide.png");
  renderCrackMap(png, f, damage, 28, 0.0, 0.0, "wide");
  const Png img = loadPng(png);
  const CrackMapFrame fr = crackMapFrame(f.nx, f.ny);
  EXPECT_LE(fr.map_width, 800);
  auto [x, y] = fr.pixelOfNode(1234, 7);
  EXPECT_EQ(img.at(x, y), damageColor(28, 28));
  auto [x2, y2] = fr.pixelOfNode(100, 7);
  EXPECT_EQ(img.at(x2, y2), kMatrixTone);
}

TEST_F(OutputTest, CrackMapRejectsBadInput) {
  StaticFields f = smallFields();
  std::vector<std::uint16_t> damage(kN - 1, 0);
  EXPECT_THROW(renderCrackMap(path("x.png"), f, damage, 28, 0, 0, "t"), std::invalid_argument);
  damage.push_back(0);
  f.dx = 0;
  EXPECT_THROW(renderCrackMap(path("x.png"), f, damage, 28, 1.0, 0.5, "t"), std::invalid_argument);
  f.dx = 0.25;
  EXPECT_NO_THROW(renderCrackMap(path("x.png"), f, damage, 0, 1.0, 0.5, ""));  // max_damage 0 tolerated
  EXPECT_TRUE(hasPngSignature(path("x.png")));
}

// ---- axes and line plots -------------------------------------------------------------------

TEST(NiceAxis, StepsAreOneTwoFiveAndCoverTheData) {
  auto mantissa_ok = [](double step) {
    const double m = step / std::pow(10.0, std::floor(std::log10(step) + 1e-9));
    return std::abs(m - 1) < 1e-9 || std::abs(m - 2) < 1e-9 || std::abs(m - 5) < 1e-9;
  };
  AxisTicks a = niceAxis(0, 0.93, 5);
  EXPECT_DOUBLE_EQ(a.step, 0.2);
  EXPECT_EQ(a.lo, 0.0);
  EXPECT_DOUBLE_EQ(a.hi, 1.0);
  ASSERT_EQ(a.values.size(), 6u);
  EXPECT_EQ(a.values[0], 0.0);

  for (auto [lo, hi] : std::vector<std::pair<double, double>>{
           {-3.7, 12.1}, {1e-4, 3.3e-3}, {2e6, 9.1e7}, {-1, -0.5}, {5, 5}, {0, 0}, {-2e-9, -2e-9},
           {NAN, NAN}, {NAN, 4}, {-INFINITY, INFINITY}, {-1e308, 1e308}, {7, 3}}) {
    SCOPED_TRACE(testing::Message() << lo << " .. " << hi);
    AxisTicks t = niceAxis(lo, hi);
    EXPECT_TRUE(std::isfinite(t.lo) && std::isfinite(t.hi));
    EXPECT_LT(t.lo, t.hi);
    EXPECT_TRUE(mantissa_ok(t.step)) << t.step;
    EXPECT_GE(t.values.size(), 2u);
    EXPECT_LE(t.values.size(), 60u);
    if (std::isfinite(lo) && std::isfinite(hi) && std::abs(lo) < 1e300) {
      EXPECT_LE(t.lo, std::min(lo, hi));
      EXPECT_GE(t.hi, std::max(lo, hi));
    }
  }
}

TEST_F(OutputTest, LinePlotDrawsSeriesAxesAndTitle) {
  Series stress{{}, {}, {200, 30, 30}, "stress", true};
  Series envelope{{}, {}, {30, 60, 200}, "envelope", false};
  for (int i = 0; i <= 40; ++i) {
    const double e = i * 2.5e-5;
    stress.x.push_back(e);
    stress.y.push_back(3e6 * std::sin(i * 0.2) * std::exp(-i * 0.02));
    envelope.x.push_back(e);
    envelope.y.push_back(3e6 * std::exp(-i * 0.02));
  }
  const std::string png = path("stress.png");
  renderLinePlot(png, {stress, envelope}, "stress-strain", "strain", "stress (Pa)");
  ASSERT_TRUE(hasPngSignature(png));
  const Png img = loadPng(png);
  ASSERT_EQ(img.width, 900);
  ASSERT_EQ(img.height, 600);
  int red = 0, blue = 0, dark_top = 0, dark_left = 0;
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) {
      const Rgb c = img.at(x, y);
      red += c == stress.color;
      blue += c == envelope.color;
      if (y < 35) dark_top += brightness(c) < 200;
      if (x < 40) dark_left += brightness(c) < 200;  // y tick labels
    }
  EXPECT_GT(red, 300);
  EXPECT_GT(blue, 300);
  EXPECT_GT(dark_top, 50) << "title";
  EXPECT_GT(dark_left, 50) << "tick labels";
  EXPECT_EQ(img.at(0, 0), (Rgb{255, 255, 255}));
}

TEST_F(OutputTest, LinePlotDegenerateInputsDoNotCrash) {
  const Rgb red{200, 30, 30};
  std::vector<std::pair<std::string, std::vector<Series>>> cases = {
      {"none", {}},
      {"empty_series", {Series{{}, {}, red, "empty", false}}},
      {"single_point", {Series{{1.0}, {2.0}, red, "", false}}},
      {"constant", {Series{{0, 1, 2}, {5, 5, 5}, red, "c", true}}},
      {"vertical", {Series{{3, 3, 3}, {0, 1, 2}, red, "v", false}}},
      {"nan_only", {Series{{NAN, NAN}, {1, NAN}, red, "n", true}}},
      {"nan_gap", {Series{{0, 1, NAN, 3}, {0, 1, 2, 3}, red, "g", false}}},
      {"mismatched", {Series{{0, 1, 2, 3}, {1, 2}, red, "m", false}}},
      {"infinite", {Series{{0, INFINITY, 2}, {1, 2, -INFINITY}, red, "i", false}}},
      {"huge", {Series{{-1e308, 1e308}, {1e308, -1e308}, red, "h", true}}},
      {"tiny_range", {Series{{1.0, 1.0 + 1e-15}, {1e-300, 2e-300}, red, "t", false}}},
  };
  for (const auto& [name, series] : cases) {
    SCOPED_TRACE(name);
    const std::string png = path(name + ".png");
    EXPECT_NO_THROW(renderLinePlot(png, series, name, "x", "y"));
    EXPECT_TRUE(hasPngSignature(png));
  }
  EXPECT_NO_THROW(renderLinePlot(path("small.png"), cases[3].second, "t", "x", "y", 10, -5));
  const Png small = loadPng(path("small.png"));
  EXPECT_EQ(small.width, 160);
  EXPECT_EQ(small.height, 120);
  // A lone point is still visible.
  const Png single = loadPng(path("single_point.png"));
  int red_pixels = 0;
  for (int y = 0; y < single.height; ++y)
    for (int x = 0; x < single.width; ++x) red_pixels += single.at(x, y) == red;
  EXPECT_GT(red_pixels, 4);
}

// ---- the stress-strain envelope (paper, Fig. 2) and the built-in figure ------------------

// The envelope's rows from a snap-back history's events: the first snap-back trigger
// after each start of loading, the equilibria, the ramp through the equilibria before
// the first peak.
TEST(StressStrainEnvelope, PeaksAreTheFirstTriggerAfterEachStartOfLoading) {
  const std::vector<std::string> ev{"start", "equilibrium", "elastic_jump", "", "snapback", "", "snapback", "",
                                    "equilibrium", "elastic_jump", "snapback", "snapback", "equilibrium", "final"};
  const StressStrainEnvelope env = stressStrainEnvelope(ev);
  EXPECT_EQ(env.peaks, (std::vector<std::size_t>{4, 10}));
  EXPECT_EQ(env.equilibria, (std::vector<std::size_t>{1, 8, 12}));
  EXPECT_EQ(env.ramp, (std::vector<std::size_t>{1, 4}));
  EXPECT_TRUE(stressStrainEnvelope({"start", "", "final"}).peaks.empty());
  EXPECT_TRUE(stressStrainEnvelope({"start", "", "final"}).ramp.empty());
}

TEST_F(OutputTest, BuiltInStressStrainFigureDrawsTheEnvelope) {
  auto history = [](const std::vector<std::string>& ev) {
    const std::vector<double> e{1e-5, 1e-5, 1e-4, 1.5e-4, 2e-4, 1.8e-4, 1.8e-4, 3e-4};
    const std::vector<double> s{0.02, 0.02, 0.2, 0.3, 0.4, 0.25, 0.2, 0.0};
    HistorySeries h;
    for (std::size_t i = 0; i < ev.size(); ++i) h.add(e[i], s[i], ev[i]);
    return h;
  };
  // A snap-back run, and an event-solver run (breaks under rising load, avalanches).
  const HistorySeries snapback =
      history({"start", "equilibrium", "elastic_jump", "", "snapback", "", "equilibrium", "final"});
  const HistorySeries event = history({"start", "break", "break", "break", "break", "snapback", "snapback", "final"});
  for (bool event_solver : {false, true}) {
    const std::string png = path(event_solver ? "event.png" : "snapback.png");
    drawStressStrainPng(png, event_solver ? event : snapback, event_solver, "t");
    ASSERT_TRUE(hasPngSignature(png));
    const Png img = loadPng(png);
    int red = 0;  // the envelope's colour, matplotlib's tab:red
    for (int y = 0; y < img.height; ++y)
      for (int x = 0; x < img.width; ++x) red += img.at(x, y) == Rgb{214, 39, 40};
    EXPECT_GT(red, 100) << png;
  }
}

// ---- the ETA's steps left -----------------------------------------------------------------

// A synthetic snap-back history: loading to a peak at step 1000, then equilibria whose
// load falls by a constant factor per step to 1% of the peak at step 3000. Halfway
// down, the steps left are about those to the end (within the calibration).
TEST(RemainingSteps, ExtrapolatesTheFallOfTheLoadAtRest) {
  RemainingSteps left(/*event_solver=*/false);
  EXPECT_FALSE(left.at(0).has_value());
  auto row = [&](std::int64_t step, double strain, double stress, const char* event) {
    HistoryRow r;
    r.step = step;
    r.strain = strain;
    r.stress = stress;
    r.event = event;
    left.onRow(r);
  };
  row(0, 1e-5, 0.01, "start");
  row(500, 1e-4, 0.1, "equilibrium");
  row(1000, 4e-4, 0.4, "snapback");
  EXPECT_FALSE(left.at(1000).has_value()) << "at the peak the end cannot be told yet";
  const double fall = std::log(0.01) / 2000.0;  // ln(stress / peak) per step
  for (std::int64_t step = 1100; step <= 2000; step += 100)
    row(step, 4e-4, 0.4 * std::exp(fall * static_cast<double>(step - 1000)), "equilibrium");
  const std::optional<double> at_2000 = left.at(2000);
  ASSERT_TRUE(at_2000.has_value());
  EXPECT_GT(*at_2000, 0.5 * 1000);
  EXPECT_LT(*at_2000, 1.5 * 1000);
  // No "0 s" while the run goes on: at least the steps since the last state at rest.
  const std::optional<double> much_later = left.at(9000);
  ASSERT_TRUE(much_later.has_value());
  EXPECT_GE(*much_later, 7000);
}
