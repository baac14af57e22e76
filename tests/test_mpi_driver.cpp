// `perigrain run` end to end under mpiexec: -n 2 and -n 3 (oversubscribed) must
// write byte-identical history.csv and summary checksum to the serial run, and a
// fields.h5 (written collectively by parallel HDF5) with identical datasets.
#include <algorithm>
#include <gtest/gtest.h>
#include <hdf5.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "support/run_process.hpp"

namespace fs = std::filesystem;

namespace {

const bool kMpiAllowed = perigrain_test::allowMpiAsRootAndOversubscribed();

using perigrain_test::readFile;
using perigrain_test::summaryValue;

herr_t collect(hid_t, const char* name, const H5O_info_t* info, void* data) {
  if (info->type == H5O_TYPE_DATASET) static_cast<std::vector<std::string>*>(data)->push_back(name);
  return 0;
}

// Every dataset of the file, read back as raw bytes of its native type.
std::map<std::string, std::string> datasets(const fs::path& path) {
  std::map<std::string, std::string> out;
  const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (file < 0) return out;
  std::vector<std::string> names;
  H5Ovisit(file, H5_INDEX_NAME, H5_ITER_INC, collect, &names);
  for (const auto& n : names) {
    const hid_t d = H5Dopen2(file, n.c_str(), H5P_DEFAULT);
    const hid_t t = H5Dget_type(d);
    const hid_t nt = H5Tget_native_type(t, H5T_DIR_ASCEND);
    const hid_t s = H5Dget_space(d);
    const auto count = static_cast<std::size_t>(H5Sget_simple_extent_npoints(s));
    std::string bytes(count * H5Tget_size(nt), '\0');
    H5Dread(d, nt, H5S_ALL, H5S_ALL, H5P_DEFAULT, bytes.data());
    out[n] = bytes;
    H5Sclose(s);
    H5Tclose(nt);
    H5Tclose(t);
    H5Dclose(d);
  }
  H5Fclose(file);
  return out;
}

// 36 x 36 nodes, stopped after 1500 steps (exit code 4, outputs written): several
// snap-backs and about 500 broken bonds, a few seconds per run even oversubscribed.
const char* kScene =
    " --set sample.width=3 --set sample.height=3 --set sample.nodes_per_diameter=12 --set output.snapshots=3"
    " --set solver.max_steps=1500";

int runCommand(const std::string& cmd) {
  const int rc = std::system(cmd.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

class MpiDriver : public ::testing::TestWithParam<int> {};

TEST_P(MpiDriver, MatchesSerialRunByteForByte) {
  const int ranks = GetParam();
  const fs::path base = fs::temp_directory_path() / ("perigrain_mpi_driver_" + std::to_string(::getpid()));
  fs::remove_all(base);
  const fs::path serial = base / "serial", mpi = base / ("n" + std::to_string(ranks));
  fs::create_directories(base);
  ASSERT_EQ(runCommand(std::string(PERIGRAIN_BIN) + " run" + kScene + " --quiet --out " + serial.string()), 4);
  const fs::path log = base / "mpi.log";
  ASSERT_EQ(runCommand(std::string(MPIEXEC) + " -n " + std::to_string(ranks) + " " + PERIGRAIN_BIN + " run" + kScene +
                       " --out " + mpi.string() + " 2> " + log.string()),
            4)
      << readFile(log);
  const std::string h_serial = readFile(serial / "history.csv"), h_mpi = readFile(mpi / "history.csv");
  EXPECT_GT(h_serial.size(), 200u);
  EXPECT_EQ(h_mpi, h_serial) << "history.csv differs at " << ranks << " ranks";
  const std::string s_serial = readFile(serial / "summary.json"), s_mpi = readFile(mpi / "summary.json");
  EXPECT_EQ(summaryValue(s_mpi, "state_checksum"), summaryValue(s_serial, "state_checksum"));
  EXPECT_EQ(summaryValue(s_mpi, "ranks"), std::to_string(ranks));
  EXPECT_EQ(summaryValue(s_mpi, "full_failure"), "false");
  EXPECT_EQ(summaryValue(s_mpi, "steps"), "1500");
  EXPECT_EQ(readFile(mpi / "fields.xmf"), readFile(serial / "fields.xmf"));
  EXPECT_FALSE(fs::exists(mpi / "fields.h5.partial"));
  const auto d_serial = datasets(serial / "fields.h5"), d_mpi = datasets(mpi / "fields.h5");
  EXPECT_GE(d_serial.size(), 5u);  // coordinates, phase, grain_id, >= 1 snapshot (damage, displacement)
  EXPECT_EQ(d_mpi.size(), d_serial.size());
  for (const auto& [name, bytes] : d_serial) {
    auto it = d_mpi.find(name);
    ASSERT_NE(it, d_mpi.end()) << name;
    EXPECT_TRUE(it->second == bytes) << name << " differs at " << ranks << " ranks";
  }
  // Only rank 0 prints: the banner and the closing line once each, and each
  // regime warning (scene-dependent, see sceneRegimeWarnings) once.
  std::istringstream lines(readFile(log));
  int said = 0;
  std::vector<std::string> warnings;
  for (std::string l; std::getline(lines, l);) {
    if (l.rfind("perigrain run: warning: ", 0) == 0) warnings.push_back(l);
    else said += l.rfind("perigrain run: ", 0) == 0;
  }
  EXPECT_EQ(said, 2) << readFile(log);
  std::sort(warnings.begin(), warnings.end());
  EXPECT_EQ(std::adjacent_find(warnings.begin(), warnings.end()), warnings.end()) << "a warning printed twice";
  fs::remove_all(base);
}

INSTANTIATE_TEST_SUITE_P(Ranks, MpiDriver, ::testing::Values(2, 3));

}  // namespace
