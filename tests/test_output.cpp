// Output layer: atomic small files, the HDF5/XDMF field writer and reader, the ETA's
// steps left.
#include <gtest/gtest.h>
#include <hdf5.h>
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
#include "harness/run/progress_eta.hpp"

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
