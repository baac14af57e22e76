// Checkpoint format (harness/io/checkpoint.hpp): a checkpoint written from any layout
// restores into any layout and the continued run is bitwise identical to the
// uninterrupted one; every kind of damaged or foreign file is refused with a
// CheckpointError naming the file and the problem (never a crash).
#include <gtest/gtest.h>
#include <omp.h>
#include <unistd.h>

#include <bit>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "harness/io/checkpoint.hpp"
#include "kernel/checksum.hpp"
#include "kernel/force_kernel.hpp"
#include "kernel/time_step.hpp"
#include "layouts/csr_layout.hpp"
#include "layouts/grid_stencil_layout.hpp"
#include "layouts/horizon_mask_layout.hpp"
#include "tests/sample_builder.hpp"

namespace perigrain {
namespace {

namespace fs = std::filesystem;

using Stencil = GridStencilLayout;
using Mask = HorizonMaskLayout;

testing::TestSampleOptions pullOptions() {
  return {.nx = 40, .ny = 32, .dx = 0.05, .m = 3.0, .disks = 5, .notch_fraction = 0.3, .grips = true, .holes = 4,
          .seed = 99};
}

constexpr std::uint64_t kHash = 0x1234abcd5678ef01ULL;

// The pull of test_equivalence: grips moved apart from near the critical stretch,
// bonds of every class break. One object = one run, any layout.
template <class Layout>
struct Pull {
  testing::TestSample s = testing::makeTestSample(pullOptions());
  BondPhysics physics{testing::testMaterials(0.5, 2.0), s.sd.dx, s.horizon.horizon()};
  Layout layout{LayoutInputs{s.sd, s.horizon, s.nodes, s.notch}};
  BondState state = makeInitialBondState(layout, s.nodes, s.notch);
  double s0 = physics.constants(BondClass::Matrix).s0;
  double height = s.sd.ny * s.sd.dx;
  double strain = 0.8 * s0;
  double dt = 0;
  std::int64_t step = 0;
  BreakCounts broken;

  void impose() {
    for (int ly = 0; ly < s.sd.ny; ++ly)
      for (int lx = 0; lx < s.sd.nx; ++lx) {
        const std::size_t i = s.sd.index(lx, ly);
        if (s.nodes.constraint[i] == kFree) continue;
        s.nodes.ux[i] = 0.0;
        s.nodes.uy[i] = (s.nodes.constraint[i] == kGripTop ? 0.5 : -0.5) * strain * height;
      }
  }
  void start() {
    for (int ly = 0; ly < s.sd.ny; ++ly)
      for (int lx = 0; lx < s.sd.nx; ++lx) s.nodes.uy[s.sd.index(lx, ly)] = strain * (s.sd.positionY(ly) - 0.5 * height);
    impose();
    broken += computeForcesAndDamage(layout, physics, s.nodes, state, NodeBox::owned(s.sd));
    dt = 0.7 * criticalTimeStep(layout, physics, s.nodes, state);
  }
  void advance(int steps) {
    for (int n = 0; n < steps; ++n, ++step) {
      strain += 2e-3 * s0;
      impose();
      broken += advanceOneStep(layout, physics, s.nodes, state, {dt, 0.02 / dt});
    }
  }
  CheckpointData checkpoint() const {
    CheckpointData d = makeCheckpoint(layout, s.nodes, state, kHash);
    d.solver["strain"] = strain;
    d.solver["dt"] = dt;
    d.solver["step"] = step;
    d.solver["broken_total"] = static_cast<std::int64_t>(broken.total());
    d.solver["history"] = std::string("step,strain\n0,0.1\n");
    return d;
  }
  void restore(const CheckpointData& d) {
    importNodeFields(s.sd, d, s.nodes);
    importBondBits(layout, d.bond_bits, state);
    strain = std::get<double>(d.solver.at("strain"));
    dt = std::get<double>(d.solver.at("dt"));
    step = std::get<std::int64_t>(d.solver.at("step"));
  }
  std::uint64_t checksum() const { return stateChecksum(layout, s.nodes, state); }
};

template <class T>
bool bitwiseEqual(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0;
}

template <class A, class B>
void expectSameState(const Pull<A>& a, const Pull<B>& b, const std::string& what) {
  const CheckpointData ca = makeCheckpoint(a.layout, a.s.nodes, a.state, kHash);
  const CheckpointData cb = makeCheckpoint(b.layout, b.s.nodes, b.state, kHash);
  EXPECT_TRUE(bitwiseEqual(ca.ux, cb.ux)) << what << ": ux";
  EXPECT_TRUE(bitwiseEqual(ca.uy, cb.uy)) << what << ": uy";
  EXPECT_TRUE(bitwiseEqual(ca.vx, cb.vx)) << what << ": vx";
  EXPECT_TRUE(bitwiseEqual(ca.vy, cb.vy)) << what << ": vy";
  EXPECT_TRUE(bitwiseEqual(ca.fx, cb.fx)) << what << ": fx";
  EXPECT_TRUE(bitwiseEqual(ca.fy, cb.fy)) << what << ": fy";
  EXPECT_EQ(ca.damage, cb.damage) << what << ": n(x)";
  EXPECT_EQ(ca.bond_bits, cb.bond_bits) << what << ": bond state";
  EXPECT_EQ(a.checksum(), b.checksum()) << what << ": state_checksum";
}

// Most bonds break in the first ~150 steps of this pull: the checkpoint is taken
// while they are breaking, so the continued interval breaks hundreds of bonds.
constexpr int kBefore = 40, kAfter = 120;

// Reference: layout A, uninterrupted; its checkpoint bytes at kBefore.
template <class A>
struct Reference {
  Pull<A> run;
  std::string bytes;
  Reference() {
    run.start();
    run.advance(kBefore);
    bytes = serializeCheckpoint(run.checkpoint());
    run.advance(kAfter);
  }
};

template <class A, class B>
void restartAcross() {
  omp_set_num_threads(2);
  static Reference<A> ref;
  // The interval after the checkpoint breaks bonds (else the test proves little).
  Pull<A> probe;
  probe.start();
  probe.advance(kBefore);
  const auto before = probe.broken.total();
  EXPECT_GT(ref.run.broken.total(), before + 100) << "no bonds broke after the checkpoint";

  Pull<B> b;  // fresh sample, no start(): everything comes from the file
  b.restore(parseCheckpoint(ref.bytes, "ref.ckpt", {kHash, b.s.sd.nx, b.s.sd.ny, b.s.horizon.forwardCount()}));
  EXPECT_EQ(b.step, kBefore);
  b.advance(kAfter);
  expectSameState(ref.run, b, std::string(A::kName) + " -> " + std::string(B::kName));
  omp_set_num_threads(1);
}

TEST(CheckpointRestart, StencilToStencil) { restartAcross<Stencil, Stencil>(); }
TEST(CheckpointRestart, StencilToMask) { restartAcross<Stencil, Mask>(); }
TEST(CheckpointRestart, StencilToCsr) { restartAcross<Stencil, CsrLayout>(); }
TEST(CheckpointRestart, MaskToStencil) { restartAcross<Mask, Stencil>(); }
TEST(CheckpointRestart, MaskToCsr) { restartAcross<Mask, CsrLayout>(); }
TEST(CheckpointRestart, CsrToMask) { restartAcross<CsrLayout, Mask>(); }
TEST(CheckpointRestart, CsrToStencil) { restartAcross<CsrLayout, Stencil>(); }

// The same state through any layout gives the same file, byte for byte.
TEST(CheckpointFormat, SameStateSameBytesInEveryLayout) {
  Pull<Stencil> a;
  a.start();
  a.advance(60);
  const std::string bytes = serializeCheckpoint(a.checkpoint());
  const CheckpointData d = parseCheckpoint(bytes, "a");
  EXPECT_EQ(serializeCheckpoint(d), bytes);
  Pull<Mask> m;
  m.restore(d);
  Pull<CsrLayout> c;
  c.restore(d);
  m.broken = c.broken = a.broken;
  EXPECT_EQ(serializeCheckpoint(m.checkpoint()), bytes);
  EXPECT_EQ(serializeCheckpoint(c.checkpoint()), bytes);
  // And the solver blob survives exactly (values of all three types).
  EXPECT_EQ(std::bit_cast<std::uint64_t>(std::get<double>(d.solver.at("strain"))), std::bit_cast<std::uint64_t>(a.strain));
  EXPECT_EQ(std::get<std::string>(d.solver.at("history")), "step,strain\n0,0.1\n");
  EXPECT_EQ(std::get<std::int64_t>(d.solver.at("step")), 60);
}

TEST(CheckpointFormat, SpecialDoublesRoundTripAsBits) {
  CheckpointData d;
  d.nx = 3;
  d.ny = 1;
  d.forward_count = 5;
  d.ux = {-0.0, std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity()};
  d.uy = {std::numeric_limits<double>::denorm_min(), -1e308, 1.0};
  d.vx = d.vy = d.fx = d.fy = {0.0, 0.0, 0.0};
  d.damage = {0, 65535, 7};
  d.bond_bits = {0x7fff};  // 15 bits = 3 nodes x 5
  d.solver["x"] = -0.0;
  d.solver["n"] = std::int64_t{-1};
  const std::string bytes = serializeCheckpoint(d);
  const CheckpointData r = parseCheckpoint(bytes, "special");
  EXPECT_TRUE(sameBits(d, r));
  EXPECT_TRUE(std::signbit(r.ux[0]));
  EXPECT_TRUE(std::isnan(r.ux[1]));
  EXPECT_EQ(std::get<std::int64_t>(r.solver.at("n")), -1);
}

// ------------------------------------------------------------------ corruption

// A small but complete checkpoint (a few kB) so that every length / every byte can be tried.
std::string smallCheckpointBytes() {
  testing::TestSampleOptions o{.nx = 7, .ny = 6, .dx = 0.1, .m = 3.0, .disks = 1, .notch_fraction = 0.3, .grips = true};
  auto s = testing::makeTestSample(o);
  GridStencilLayout layout(LayoutInputs{s.sd, s.horizon, s.nodes, s.notch});
  BondState state = makeInitialBondState(layout, s.nodes, s.notch);
  std::mt19937_64 rng(5);
  for (std::size_t i = 0; i < s.nodes.size(); ++i) {
    s.nodes.ux[i] = static_cast<double>(rng()) * 1e-20;
    s.nodes.vy[i] = -static_cast<double>(rng() % 1000);
    s.nodes.damage[i] = static_cast<std::uint16_t>(rng() % 5);
  }
  state.breakBond(layout.slotOf(s.sd.index(2, 2), 3));
  CheckpointData d = makeCheckpoint(layout, s.nodes, state, kHash);
  d.solver["a"] = 1.5;
  d.solver["b"] = std::int64_t{42};
  d.solver["c"] = std::string("text");
  return serializeCheckpoint(d);
}

CheckpointProblem problemOf(const std::string& bytes, const std::string& name = "x.ckpt") {
  try {
    parseCheckpoint(bytes, name, {kHash, 7, 6, 14});
  } catch (const CheckpointError& e) {
    EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
    return e.problem();
  }
  ADD_FAILURE() << "accepted";
  return CheckpointProblem::kIo;
}

// Fix the size and the checksum after editing the bytes, so that a check BEHIND the
// checksum is exercised (a crafted, not a damaged, file).
std::string reseal(std::string b) {
  b.resize(b.size() - 8);
  const std::uint64_t total = b.size() + 8;
  for (int i = 0; i < 8; ++i) b[16 + i] = static_cast<char>((total >> (8 * i)) & 0xff);
  std::uint64_t h = 0xcbf29ce484222325ULL;
  for (unsigned char c : b) h = (h ^ c) * 0x100000001b3ULL;
  for (int i = 0; i < 8; ++i) b.push_back(static_cast<char>((h >> (8 * i)) & 0xff));
  return b;
}

TEST(CheckpointCorruption, SmallFileIsAccepted) {
  const std::string b = smallCheckpointBytes();
  EXPECT_NO_THROW(parseCheckpoint(b, "small", {kHash, 7, 6, 14}));
  EXPECT_EQ(reseal(b), b);
}

TEST(CheckpointCorruption, EveryTruncationIsRefused) {
  const std::string b = smallCheckpointBytes();
  for (std::size_t len = 0; len < b.size(); ++len) {
    const CheckpointProblem p = problemOf(b.substr(0, len));
    EXPECT_TRUE(p == CheckpointProblem::kTruncated) << "length " << len << ": " << checkpointProblemName(p);
  }
}

TEST(CheckpointCorruption, AppendedBytesAreRefused) {
  const std::string b = smallCheckpointBytes();
  EXPECT_EQ(problemOf(b + std::string(1, '\0')), CheckpointProblem::kTrailingData);
  EXPECT_EQ(problemOf(b + b), CheckpointProblem::kTrailingData);
}

TEST(CheckpointCorruption, EveryFlippedByteIsRefused) {
  const std::string b = smallCheckpointBytes();
  for (std::size_t at = 0; at < b.size(); ++at)
    for (unsigned char mask : {0x01, 0x80, 0xff}) {
      std::string c = b;
      c[at] = static_cast<char>(c[at] ^ mask);
      const CheckpointProblem p = problemOf(c);
      // Past the header a damaged byte can only be seen by the checksum.
      if (at >= 24 || (at >= 12 && at < 16)) {
        EXPECT_EQ(p, CheckpointProblem::kChecksum) << "byte " << at << " ^ " << int(mask);
      }
    }
}

TEST(CheckpointCorruption, HeaderFieldsNameTheirProblem) {
  const std::string b = smallCheckpointBytes();
  std::string c = b;
  c[0] = 'X';
  EXPECT_EQ(problemOf(c), CheckpointProblem::kNotCheckpoint);
  EXPECT_EQ(problemOf("[sample]\nwidth = 4\n"), CheckpointProblem::kNotCheckpoint);
  c = b;
  c[8] = 2;  // version 2, resealed: a valid file of another version
  try {
    parseCheckpoint(reseal(c), "v2.ckpt");
    ADD_FAILURE() << "version 2 accepted";
  } catch (const CheckpointError& e) {
    EXPECT_EQ(e.problem(), CheckpointProblem::kVersion);
    EXPECT_NE(std::string(e.what()).find("version 2"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("reads version 1"), std::string::npos) << e.what();
  }
  c = b;
  c[16] = static_cast<char>(c[16] + 1);  // size field says one byte more
  EXPECT_EQ(problemOf(c), CheckpointProblem::kTruncated);
  c = b;
  c[16] = static_cast<char>(c[16] - 1);
  EXPECT_EQ(problemOf(c), CheckpointProblem::kTrailingData);
}

TEST(CheckpointCorruption, OtherSceneAndOtherGridAreRefused) {
  const std::string b = smallCheckpointBytes();
  try {
    parseCheckpoint(b, "run/ckpt.bin", {kHash + 1, 7, 6, 14});
    ADD_FAILURE();
  } catch (const CheckpointError& e) {
    EXPECT_EQ(e.problem(), CheckpointProblem::kOtherScene);
    EXPECT_NE(std::string(e.what()).find("run/ckpt.bin"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("another scene"), std::string::npos) << e.what();
  }
  for (const CheckpointExpect& ex : {CheckpointExpect{kHash, 8, 6, 14}, CheckpointExpect{kHash, 7, 5, 14},
                                     CheckpointExpect{kHash, 7, 6, 24}}) {
    try {
      parseCheckpoint(b, "g", ex);
      ADD_FAILURE();
    } catch (const CheckpointError& e) {
      EXPECT_EQ(e.problem(), CheckpointProblem::kOtherGrid) << e.what();
    }
  }
  EXPECT_EQ(sceneHash("a = 1\n"), sceneHash("a = 1\n"));
  EXPECT_NE(sceneHash("a = 1\n"), sceneHash("a = 2\n"));
}

// Crafted files with a valid checksum but inconsistent content (what a fuzzer makes).
TEST(CheckpointCorruption, CraftedContentIsRefused) {
  const std::string b = smallCheckpointBytes();
  auto setU32 = [](std::string& s, std::size_t at, std::uint32_t v) {
    for (int i = 0; i < 4; ++i) s[at + i] = static_cast<char>((v >> (8 * i)) & 0xff);
  };
  for (std::uint32_t nx : {0u, 8u, 0x7fffffffu, 0x80000000u, 1000000u}) {
    std::string c = b;
    setU32(c, 32, nx);
    EXPECT_EQ(problemOf(reseal(c)), CheckpointProblem::kMalformed) << nx;
  }
  std::string c = b;
  setU32(c, 12, 1);  // flags
  EXPECT_EQ(problemOf(reseal(c)), CheckpointProblem::kMalformed);
  c = b;
  setU32(c, 44, 3);  // reserved
  EXPECT_EQ(problemOf(reseal(c)), CheckpointProblem::kMalformed);
  // Solver entries start after 48 + 42·(6·8 + 2) + ceil(42·14/64)·8 bytes.
  const std::size_t blob = 48 + 42 * 50 + ((42 * 14 + 63) / 64) * 8;
  ASSERT_EQ(static_cast<unsigned char>(b[blob]), 3u);  // three entries
  for (std::uint32_t count : {0u, 2u, 4u, 0xffffffffu}) {
    c = b;
    setU32(c, blob, count);
    EXPECT_EQ(problemOf(reseal(c)), CheckpointProblem::kMalformed) << count;
  }
  c = b;
  c[blob + 8] = 'b';  // first key "a" -> "b": repeated key
  EXPECT_EQ(problemOf(reseal(c)), CheckpointProblem::kMalformed);
  c = b;
  c[blob + 9] = 7;  // type of "a"
  EXPECT_EQ(problemOf(reseal(c)), CheckpointProblem::kMalformed);
  c = b;
  setU32(c, blob + 4, 0);  // key length 0
  EXPECT_EQ(problemOf(reseal(c)), CheckpointProblem::kMalformed);
  c = b;
  c[blob + 8] = '\n';  // unprintable key
  EXPECT_EQ(problemOf(reseal(c)), CheckpointProblem::kMalformed);
  // Bits past the last bond set: 42·14 = 588 bits, the last word holds 12 of them.
  c = b;
  c[blob - 1] = static_cast<char>(0x80);
  EXPECT_EQ(problemOf(reseal(c)), CheckpointProblem::kMalformed);
  // A huge "bytes" length.
  c = b;
  const std::size_t c_len = b.size() - 8 - 4 - 8;  // length field of "c"'s 4 bytes value
  for (int i = 0; i < 8; ++i) c[c_len + i] = static_cast<char>(0xff);
  EXPECT_EQ(problemOf(reseal(c)), CheckpointProblem::kMalformed);
}

TEST(CheckpointCorruption, BondTheLayoutLacksIsRefused) {
  testing::TestSampleOptions o{.nx = 7, .ny = 6, .dx = 0.1, .m = 3.0, .notch_fraction = 0.5};
  auto s = testing::makeTestSample(o);
  GridStencilLayout stencil(LayoutInputs{s.sd, s.horizon, s.nodes, s.notch});
  CsrLayout csr(LayoutInputs{s.sd, s.horizon, s.nodes, s.notch});
  BondState st(stencil.slotCount());
  for (std::size_t k = 0; k < st.slotCount(); ++k) st.setIntact(k);  // also the bonds that do not exist
  const auto bits = exportBondBits(stencil, st);
  BondState cs;
  try {
    importBondBits(csr, bits, cs);
    ADD_FAILURE();
  } catch (const CheckpointError& e) {
    EXPECT_EQ(e.problem(), CheckpointProblem::kLayout);
    EXPECT_NE(std::string(e.what()).find("csr"), std::string::npos) << e.what();
  }
  EXPECT_THROW(importBondBits(csr, std::vector<std::uint64_t>(3), cs), CheckpointError);
}

// ------------------------------------------------------------------ files

class CheckpointFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("perigrain_ckpt_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

TEST_F(CheckpointFiles, KeepsThePreviousOneAndLeavesNoTemporary) {
  const CheckpointExpect ex{kHash, 7, 6, 14};
  CheckpointData got;
  EXPECT_FALSE(readLatestCheckpoint(dir_.string(), ex, got));  // killed before the first checkpoint
  CheckpointData d1 = parseCheckpoint(smallCheckpointBytes(), "s");
  CheckpointData d2 = d1;
  d2.solver["b"] = std::int64_t{43};
  writeCheckpoint(dir_.string(), d1);
  EXPECT_FALSE(fs::exists(dir_ / kCheckpointPrevName));
  writeCheckpoint(dir_.string(), d2);
  EXPECT_EQ(slurp(dir_ / kCheckpointName), serializeCheckpoint(d2));
  EXPECT_EQ(slurp(dir_ / kCheckpointPrevName), serializeCheckpoint(d1));
  for (const auto& e : fs::directory_iterator(dir_))
    EXPECT_FALSE(e.path().string().ends_with(".tmp")) << e.path();
  ASSERT_TRUE(readLatestCheckpoint(dir_.string(), ex, got));
  EXPECT_EQ(std::get<std::int64_t>(got.solver.at("b")), 43);
  writeCheckpoint(dir_.string(), d1);  // third: prev is now d2
  EXPECT_EQ(slurp(dir_ / kCheckpointPrevName), serializeCheckpoint(d2));
  // Only the previous one left (e.g. removed by hand): it is used.
  fs::remove(dir_ / kCheckpointName);
  ASSERT_TRUE(readLatestCheckpoint(dir_.string(), ex, got));
  EXPECT_EQ(std::get<std::int64_t>(got.solver.at("b")), 43);
}

TEST_F(CheckpointFiles, DamagedFileIsAnErrorNamingIt) {
  const CheckpointExpect ex{kHash, 7, 6, 14};
  const std::string b = smallCheckpointBytes();
  std::ofstream(dir_ / kCheckpointName, std::ios::binary) << b.substr(0, b.size() / 2);
  CheckpointData got;
  try {
    readLatestCheckpoint(dir_.string(), ex, got);
    ADD_FAILURE();
  } catch (const CheckpointError& e) {
    EXPECT_EQ(e.problem(), CheckpointProblem::kTruncated);
    EXPECT_NE(std::string(e.what()).find((dir_ / kCheckpointName).string()), std::string::npos) << e.what();
  }
  try {
    readCheckpointFile((dir_ / "missing.bin").string(), ex);
    ADD_FAILURE();
  } catch (const CheckpointError& e) {
    EXPECT_EQ(e.problem(), CheckpointProblem::kIo);
    EXPECT_NE(std::string(e.what()).find("does not exist"), std::string::npos) << e.what();
  }
  EXPECT_THROW(readCheckpointFile(dir_.string(), ex), CheckpointError);  // a directory
  writeCheckpointFile((dir_ / "one.bin").string(), parseCheckpoint(b, "s"));
  EXPECT_EQ(slurp(dir_ / "one.bin"), b);
  EXPECT_FALSE(fs::exists(dir_ / "one.bin.tmp"));
}

TEST(CheckpointFormat, SerializeRefusesInconsistentData) {
  CheckpointData d = parseCheckpoint(smallCheckpointBytes(), "s");
  CheckpointData e = d;
  e.ux.pop_back();
  EXPECT_THROW(serializeCheckpoint(e), std::invalid_argument);
  e = d;
  e.bond_bits.push_back(0);
  EXPECT_THROW(serializeCheckpoint(e), std::invalid_argument);
  e = d;
  e.solver["bad key"] = 1.0;
  EXPECT_THROW(serializeCheckpoint(e), std::invalid_argument);
}

}  // namespace
}  // namespace perigrain
